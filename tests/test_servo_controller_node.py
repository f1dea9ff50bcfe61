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

"""The servo_controller node against the Maestro pty emulator and the pyusb backend."""

import pytest
from sensor_msgs.msg import JointState

from gesture_node.drivers.emulators.maestro import EmulatedMaestro
from gesture_node.drivers.emulators.maestro import MaestroPty
from gesture_node.drivers.emulators.maestro_usb import MaestroUsbBackend
from gesture_node.drivers.servo_drivers import ERROR, MaestroDriver, OK
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.ros import messages
from gesture_node.ros.nodes.servo_controller import PARAMS, ServoControllerNode
from robot_node_helpers import Collector, config_parameters, declared_defaults
from robot_node_helpers import DiagnosticsCollector, overrides
from robot_node_helpers import probe_node, spinning, values, wait_until

SMALL = load_joint_map('small_servo_robot')
BINDINGS = {name: spec.maestro for name, spec in SMALL.joints.items()}


def emulated():
    """Return a Mini Maestro 12 whose channels allow the robot's whole 600..2400 us range."""
    return EmulatedMaestro(channels=12, min_us=500.0, max_us=2500.0)


def target_us(maestro, joint):
    """Return the pulse width (us) the emulated Maestro is sending on a joint's channel."""
    return maestro.servo_status(BINDINGS[joint].channel)[1] / 4.0


def position(msg, name):
    """Return the position of joint ``name`` in a JointState."""
    return msg.position[msg.name.index(name)]


def test_pulses_are_the_joint_maps_piecewise_mapping():
    """Goals go out as MaestroBinding.pulse_us: reversed servo, asymmetric neutral."""
    maestro = emulated()
    backend = MaestroUsbBackend(maestro)
    driver = MaestroDriver(SMALL, usb=True, backend=backend, watchdog_s=10.0)
    driver.connect()
    try:
        driver.follower.reset({'right_shoulder_pitch': 1.0, 'jaw': 0.3})
        driver.command(['right_shoulder_pitch', 'jaw'], [1.0, 0.3], 0.0)    # stay there
        driver.cycle(0.0)
        assert target_us(maestro, 'right_shoulder_pitch') == pytest.approx(
            BINDINGS['right_shoulder_pitch'].pulse_us(1.0), abs=0.25)
        assert BINDINGS['right_shoulder_pitch'].pulse_us(1.0) < 1500    # min_us > max_us
        assert target_us(maestro, 'jaw') == pytest.approx(BINDINGS['jaw'].pulse_us(0.3),
                                                          abs=0.25)
        assert driver.positions['jaw'] == pytest.approx(0.3, abs=1e-3)
        level, message, status = driver.status(0.0)
        assert level == OK and status['device'].startswith('Mini Maestro 12')
    finally:
        driver.close()
    assert all(maestro.servo_status(ch)[1] == 0 for ch in range(7))   # relaxed


def test_serial_node_follows_joint_commands_and_relaxes_on_shutdown(ros_context):
    """Over the Command Port pty: commands move the channels; joint_states reads them back."""
    maestro = emulated()
    with MaestroPty(maestro) as pty:
        node = ServoControllerNode(context=ros_context, parameter_overrides=overrides(
            port=pty.port, watchdog_s=10.0))
        probe = probe_node(ros_context)
        commands = probe.create_publisher(JointState, 'joint_commands', 10)
        states = Collector(probe, JointState, 'joint_states')
        diagnostics = DiagnosticsCollector(probe, 'servo_controller: maestro')
        with spinning(ros_context, node, probe):
            assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
            commands.publish(messages.joint_state(['head_pan', 'left_elbow'], [0.5, 1.0], 0.0))
            assert wait_until(lambda: target_us(maestro, 'head_pan') == pytest.approx(
                BINDINGS['head_pan'].pulse_us(0.5), abs=0.25), 5.0)
            assert wait_until(lambda: states.last() is not None and position(
                states.last(), 'left_elbow') == pytest.approx(1.0, abs=1e-3), 5.0)
            assert wait_until(lambda: diagnostics.last_status() is not None, 5.0)
        pty.drain()
        assert all(maestro.servo_status(ch)[1] == 0 for ch in range(7))   # relaxed
    assert states.last().name == list(SMALL.joints)
    assert diagnostics.last_status().level == bytes([OK])


def test_usb_node_reports_an_unplugged_maestro_and_reconnects(ros_context):
    """Unplugged: ERROR on /diagnostics; plugged back in: commands reach the servos again."""
    maestro = emulated()
    backend = MaestroUsbBackend(maestro)
    node = ServoControllerNode(context=ros_context, usb_backend=backend,
                               parameter_overrides=overrides(usb=True, watchdog_s=10.0,
                                                             reconnect_interval_s=0.2))
    probe = probe_node(ros_context)
    commands = probe.create_publisher(JointState, 'joint_commands', 10)
    diagnostics = DiagnosticsCollector(probe, 'servo_controller: maestro')
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
        backend.unplug()
        assert wait_until(lambda: any(s.level == bytes([ERROR]) and 'lost' in s.message
                                      for s in diagnostics.statuses()), 5.0)
        backend.maestros.append(maestro)
        assert wait_until(lambda: node.driver.lost is None and node.driver.reconnects == 1,
                          5.0)
        commands.publish(messages.joint_state(['jaw'], [0.4], 0.0))
        assert wait_until(lambda: target_us(maestro, 'jaw') == pytest.approx(
            BINDINGS['jaw'].pulse_us(0.4), abs=0.25), 5.0)
        assert wait_until(lambda: values(diagnostics.last_status())['reconnects'] == '1', 5.0)
    assert diagnostics.last_status().level == bytes([OK])


def test_bad_setups_are_one_clear_error(ros_context, tmp_path):
    """No such port, no Maestro on USB, a joint map without Maestro joints."""
    with pytest.raises(GestureError, match='cannot open Maestro serial port'):
        ServoControllerNode(context=ros_context, parameter_overrides=overrides(
            port=str(tmp_path / 'ttyACM9')))
    with pytest.raises(GestureError, match='no Maestro found on USB'):
        ServoControllerNode(context=ros_context, usb_backend=MaestroUsbBackend(),
                            parameter_overrides=overrides(usb=True))
    with pytest.raises(GestureError, match='no joint has a maestro binding'):
        ServoControllerNode(context=ros_context, parameter_overrides=overrides(
            joint_map='social_robot'))


def test_shipped_config_is_the_defaults():
    """config/servo_controller.yaml holds exactly the declared defaults."""
    assert config_parameters('servo_controller') == declared_defaults(PARAMS)
