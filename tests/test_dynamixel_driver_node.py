# Copyright 2026 gesture_node contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The dynamixel_driver lifecycle node and its core against the Protocol 2.0 bus emulator.

Lifecycle transitions, torque on and off, commands that move the emulated servos, a silent
servo reported on /diagnostics while the others keep moving, reconnecting after the cable is
pulled, and the torque-off latency after SIGTERM (the node in a child process, the emulator in
this one).
"""

import os
import pathlib
import select
import signal
import subprocess
import sys
import time

from lifecycle_msgs.msg import State
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from sensor_msgs.msg import JointState

from gesture_node.drivers.dynamixel_table import RAD_PER_TICK
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.dynamixel_process import servos_of_joint_map
from gesture_node.drivers.servo_drivers import CommandFollower, CycleThread, DynamixelDriver, ERROR
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.robot.safety import JointLimits
from gesture_node.ros import messages
from gesture_node.ros.nodes.dynamixel_driver import DynamixelDriverNode, PARAMS
from gesture_node.share import package_roots
from robot_node_helpers import Collector, config_parameters, declared_defaults
from robot_node_helpers import DiagnosticsCollector, overrides
from robot_node_helpers import probe_node, spinning, values, wait_until

REPO = pathlib.Path(__file__).resolve().parents[1]
IDS = (1, 2, 3)
JOINT_MAP = """\
robot: {urdf}
rate_hz: 50
joints:
  head_pan:
    feature: head_yaw
    max_acceleration: 20.0
    dynamixel: {{id: 1, model: XM430-W350}}
  head_tilt:
    feature: head_pitch
    limits: [-0.5, 0.6]
    max_acceleration: 20.0
    dynamixel: {{id: 2, model: XM430-W350}}
  jaw:
    feature: jaw_open
    max_acceleration: 60.0
    dynamixel: {{id: 3, model: XM430-W350}}
"""
SUCCESS = TransitionCallbackReturn.SUCCESS


@pytest.fixture
def joint_map_path(tmp_path):
    """Write a three-servo joint map of the social robot's head (the emulator's model)."""
    urdf = package_roots()[0] / 'urdf' / 'social_robot.urdf'
    path = tmp_path / 'head.yaml'
    path.write_text(JOINT_MAP.format(urdf=urdf))
    return path


@pytest.fixture
def emulator():
    """Run an emulated bus of XM430-W350 servos 1..3 at 1 Mbaud."""
    with DynamixelBusEmulator(ids=IDS) as emu:
        yield emu


def angle(emulator, servo_id):
    """Return the present position of an emulated servo in rad (2048 ticks = 0)."""
    return (emulator.value(servo_id, 'present_position') - 2048) * RAD_PER_TICK


def torque(emulator):
    """Return Torque Enable of every emulated servo."""
    return [emulator.value(i, 'torque_enable') for i in IDS]


def driver_node(context, emulator, joint_map_path, **params):
    """
    Create a DynamixelDriverNode on the emulator's port.

    The emulator answers from a thread of the test process, late when the machine is loaded:
    a 150 ms latency timer (302 ms packet timeout) keeps a late reply from reading as silence.
    """
    params = dict(port=emulator.port, joint_map=str(joint_map_path), **params)
    params.setdefault('latency_timer_ms', 150.0)
    return DynamixelDriverNode(context=context, parameter_overrides=overrides(**params))


# -- core ----------------------------------------------------------------------------------


def test_follower_holds_then_eases_to_rest():
    """Commands are held while they come; after the timeout the goals ease back to rest."""
    joint_map = load_joint_map('social_robot')
    follower = CommandFollower(JointLimits.from_specs(joint_map.joints.values()), 60.0, 0.3)
    follower.command({'head_pan': 0.5, 'camera': 1.0}, t=0.0)
    goals = [follower.tick(k / 60.0)['head_pan'] for k in range(1, 18)]
    assert goals[-1] == pytest.approx(0.5, abs=0.02)
    assert all(b >= a for a, b in zip(goals, goals[1:]))
    assert follower.filter.ignored == {'camera'}
    later = [follower.tick(k / 60.0)['head_pan'] for k in range(18, 120)]
    assert later[0] >= goals[-1] - 0.05 and later[-1] == pytest.approx(0.0, abs=1e-6)
    assert follower.idle(2.0) and follower.watchdog.trips == 1


def test_cycle_thread_runs_until_stopped_or_a_cycle_fails():
    """The cycle thread calls the cycle with its start time, stops on stop() and on False."""
    calls = []
    loop = CycleThread(200.0, lambda t: calls.append(t) or len(calls) < 5, 'test')
    loop.start()
    assert wait_until(lambda: not loop.running, 5.0)
    assert len(calls) == 5 and calls == sorted(calls) and loop.cycles == 5
    endless = CycleThread(200.0, lambda t: True, 'endless')
    endless.start()
    assert wait_until(lambda: endless.cycles >= 5, 5.0) and endless.running
    endless.stop()
    assert not endless.running
    timing = endless.timing()
    assert timing['cycle_rate_hz'] > 0 and timing['cycle_jitter_ms_p99'] >= 0
    with pytest.raises(GestureError, match='rate must be > 0'):
        CycleThread(0.0, lambda t: True)


def test_cycle_thread_counts_overruns_and_restarts_its_deadlines():
    """A cycle longer than the period: the next starts at once, counted as an overrun."""
    def slow(t):
        time.sleep(0.025)                     # two and a half periods of 100 Hz
        return True
    loop = CycleThread(100.0, slow, 'slow')
    loop.start()
    assert wait_until(lambda: loop.cycles >= 4, 5.0)
    loop.stop()
    starts = list(loop.starts)
    assert loop.overruns >= len(starts) - 1
    assert min(b - a for a, b in zip(starts, starts[1:])) >= 0.025   # never two at once


def test_driver_cycle_moves_the_servos(emulator, joint_map_path):
    """The core alone: enable, command, cycle at 50 Hz; the servo follows; close = torque off."""
    driver = DynamixelDriver(load_joint_map(joint_map_path), emulator.port, 1_000_000,
                             watchdog_s=5.0)
    driver.connect()
    try:
        driver.enable()
        assert wait_until(lambda: torque(emulator) == [1, 1, 1], 2.0)
        t0 = time.monotonic()
        driver.command(['head_pan', 'jaw'], [0.4, 0.3], t0)
        while time.monotonic() - t0 < 1.0:
            driver.cycle(time.monotonic())
            time.sleep(0.02)
        assert angle(emulator, 1) == pytest.approx(0.4, abs=0.01)
        assert angle(emulator, 3) == pytest.approx(0.3, abs=0.01)
        level, message, status = driver.status(time.monotonic())
        assert message == '3 servos answering' and status['head_pan.state'] == 'ok'
    finally:
        driver.close()
    assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)


# -- node ----------------------------------------------------------------------------------


def test_lifecycle_transitions_against_the_emulator(ros_context, emulator, joint_map_path):
    """Fail configure cleanly on a bad port, then configure, activate, deactivate, clean up."""
    node = driver_node(ros_context, emulator, joint_map_path, autostart=False)
    probe = probe_node(ros_context)
    commands = probe.create_publisher(JointState, 'joint_commands', 10)
    states = Collector(probe, JointState, 'joint_states')
    with spinning(ros_context, node, probe):
        assert node._state_machine.current_state[1] == 'unconfigured'
        node.set_parameters(overrides(port=emulator.port + '.missing'))
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED
        assert 'cannot open serial port' in node.diagnostics.message
        node.set_parameters(overrides(port=emulator.port))
        assert node.trigger_configure() == SUCCESS
        assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)
        assert node.trigger_activate() == SUCCESS
        assert wait_until(lambda: torque(emulator) == [1, 1, 1], 2.0)
        assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
        commands.publish(messages.joint_state(['head_pan'], [0.5], 0.0))
        assert wait_until(lambda: abs(angle(emulator, 1) - 0.5) < 0.01, 5.0)
        assert wait_until(lambda: states.last() is not None and abs(
            states.last().position[0] - 0.5) < 0.01, 5.0)
        assert states.last().name == ['head_pan', 'head_tilt', 'jaw']
        assert node.trigger_deactivate() == SUCCESS
        assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)
        assert node.trigger_cleanup() == SUCCESS
        assert node.driver is None
        assert node._state_machine.current_state[1] == 'unconfigured'
    assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)


def test_silent_servo_is_an_error_while_the_others_keep_moving(ros_context, emulator,
                                                               joint_map_path):
    """Servo 2 stops answering: /diagnostics says ERROR naming it; servo 1 still follows."""
    node = driver_node(ros_context, emulator, joint_map_path, watchdog_s=10.0)
    probe = probe_node(ros_context)
    commands = probe.create_publisher(JointState, 'joint_commands', 10)
    states = Collector(probe, JointState, 'joint_states')
    diagnostics = DiagnosticsCollector(probe, 'dynamixel_driver: bus')
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: torque(emulator) == [1, 1, 1], 2.0)   # autostart
        assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
        emulator.set_no_reply(2)
        assert wait_until(lambda: (diagnostics.last_status() is not None
                                   and diagnostics.last_status().level == bytes([ERROR])), 5.0)
        status = diagnostics.last_status()
        for target in (0.3, -0.3):
            commands.publish(messages.joint_state(['head_pan', 'head_tilt'], [target, 0.2],
                                                  0.0))
            assert wait_until(lambda: abs(angle(emulator, 1) - target) < 0.01, 5.0)
        assert states.last().name == ['head_pan', 'jaw']   # the stale servo is left out
        emulator.set_no_reply(2, False)
        assert wait_until(lambda: abs(angle(emulator, 2) - 0.2) < 0.01, 5.0)  # probed back
    assert 'head_tilt (ID 2): no reply' in status.message
    assert values(status)['head_tilt.state'] == 'stale'
    assert values(status)['head_pan.state'] == 'ok'
    assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)   # destroy_node


def test_reconnects_after_the_cable_is_pulled(ros_context, emulator, joint_map_path):
    """The port vanishes: ERROR on /diagnostics; it comes back: torque and commands resume."""
    node = driver_node(ros_context, emulator, joint_map_path, reconnect_interval_s=0.2,
                       watchdog_s=10.0)
    probe = probe_node(ros_context)
    commands = probe.create_publisher(JointState, 'joint_commands', 10)
    diagnostics = DiagnosticsCollector(probe, 'dynamixel_driver: bus')
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
        emulator.disconnect()
        assert wait_until(lambda: node.driver.lost is not None, 5.0)
        assert wait_until(lambda: any('lost' in s.message and s.level == bytes([ERROR])
                                      for s in diagnostics.statuses()), 5.0)
        emulator.reconnect()
        assert wait_until(lambda: node.driver.lost is None and node.driver.reconnects == 1,
                          5.0)
        commands.publish(messages.joint_state(['jaw'], [0.4], 0.0))
        assert wait_until(lambda: abs(angle(emulator, 3) - 0.4) < 0.01, 5.0)
        assert wait_until(lambda: torque(emulator) == [1, 1, 1], 2.0)


def test_a_failing_cycle_turns_torque_off(ros_context, emulator, joint_map_path):
    """An unexpected exception in the bus cycle: torque off, loop stopped, ERROR reported."""
    node = driver_node(ros_context, emulator, joint_map_path)
    assert wait_until(lambda: torque(emulator) == [1, 1, 1], 2.0)

    def broken_read_state():
        raise RuntimeError('bug in a callback')
    node.driver.bus.read_state = broken_read_state    # a software fault, not a hardware one
    with spinning(ros_context, node):
        assert wait_until(lambda: not node.cycling, 5.0)
        assert wait_until(lambda: torque(emulator) == [0, 0, 0], 2.0)
    assert node.diagnostics.level == ERROR
    assert 'RuntimeError: bug in a callback' in node.diagnostics.message


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_signal_turns_torque_off(tmp_path, emulator, joint_map_path, sig):
    """
    The node in a child process: SIGTERM or Ctrl-C -> every torque off, the node exits 0.

    How fast is a benchmark figure (``torque_off_ms_after_sigterm``, target 100 ms): on a
    loaded machine the test allows the 2 s it waits.
    """
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / 'ros_log'),
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO),
                                                        os.environ.get('PYTHONPATH')])))
    child = subprocess.Popen(
        [sys.executable, '-m', 'gesture_node.ros.nodes.dynamixel_driver', '--ros-args',
         '-p', f'port:={emulator.port}', '-p', f'joint_map:={joint_map_path}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_until(lambda: torque(emulator) == [1, 1, 1] or child.poll() is not None,
                          30.0), 'the node did not turn torque on'
        assert child.poll() is None, child.stdout.read()
        time.sleep(0.3)                       # the bus cycle is running
        latencies = []
        child.send_signal(sig)
        sent = time.monotonic()
        while time.monotonic() - sent < 2.0 and len(latencies) < len(IDS):
            off = [i for i in IDS if emulator.value(i, 'torque_enable') == 0]
            latencies += [time.monotonic() - sent] * (len(off) - len(latencies))
            time.sleep(0.0005)
        assert child.wait(timeout=10) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    output = child.stdout.read() if select.select([child.stdout], [], [], 0)[0] else ''
    assert len(latencies) == len(IDS), f'torque still on 2 s after {sig.name}: {output}'
    print(f'torque off {max(latencies) * 1000:.1f} ms after {sig.name}')


def test_default_map_drives_its_emulated_bus(ros_context):
    """Only the port set: the bundled social_robot map, 20 servos of 6 models, starts and moves."""
    servos = servos_of_joint_map('social_robot')
    with DynamixelBusEmulator(model=servos) as emu:
        node = DynamixelDriverNode(context=ros_context,
                                   parameter_overrides=overrides(port=emu.port, watchdog_s=10.0))
        probe = probe_node(ros_context)
        commands = probe.create_publisher(JointState, 'joint_commands', 10)
        states = Collector(probe, JointState, 'joint_states')
        everything = [i for i, _ in servos]

        def torque_of_all():
            return {emu.value(i, 'torque_enable') for i in everything}
        with spinning(ros_context, node, probe):
            assert wait_until(lambda: torque_of_all() == {1}, 5.0), node.diagnostics.message
            assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
            commands.publish(messages.joint_state(['torso_lean', 'jaw', 'left_eyelid'],
                                                  [0.1, 0.3, 0.4], 0.0))
            for servo_id, target in ((1, 0.1), (6, 0.3), (7, 0.4)):   # XM540, XL330s
                assert wait_until(lambda: abs(angle(emu, servo_id) - target) < 0.01, 5.0)
            assert wait_until(lambda: states.last() is not None, 2.0)
            # once the single command is older than the watchdog, the driver eases to rest
            # and says so after the bus summary (a slow machine gets there first)
            assert node.diagnostics.message.startswith('20 servos answering')
        assert states.last().name == [n for n, s in load_joint_map('social_robot').joints.items()
                                      if s.dynamixel is not None]
        assert wait_until(lambda: torque_of_all() == {0}, 2.0)   # destroy_node


def test_shipped_config_is_the_defaults():
    """config/dynamixel_driver.yaml holds exactly the declared defaults."""
    assert config_parameters('dynamixel_driver') == declared_defaults(PARAMS)
