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

"""`gesture emulate`: each emulator as its own process, driven by the real drivers."""

import os
import pathlib
import select
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState
import usb.core

from gesture_node.drivers.dynamixel import DynamixelBus
from gesture_node.drivers.dynamixel_table import JointConfig
from gesture_node.drivers.emulate import RemoteUsbBackend
from gesture_node.drivers.maestro import MaestroChannel, MaestroSerial
from gesture_node.drivers.maestro_usb import MaestroUsb
from gesture_node.errors import GestureError
from gesture_node.ros import messages
from gesture_node.ros.nodes.servo_controller import ServoControllerNode
from robot_node_helpers import overrides, probe_node, spinning, wait_until

REPO = pathlib.Path(__file__).resolve().parents[1]


class Emulator:
    """``python -m gesture_node.drivers.emulate ARGS`` in a child process; ``path`` = its line."""

    def __init__(self, *args):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            filter(None, [str(REPO), os.environ.get('PYTHONPATH')])))
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'gesture_node.drivers.emulate', *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        ready, _, _ = select.select([self.process.stdout], [], [], 20.0)
        self.path = self.process.stdout.readline().strip() if ready else ''

    def stop(self, sig=signal.SIGTERM):
        """Send ``sig``; return (exit status, stderr)."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            code = self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        return code, self.process.stderr.read()


@pytest.fixture
def emulators():
    """Yield a function that starts an emulator process; those still running stop after."""
    started = []

    def start(*args):
        started.append(Emulator(*args))
        assert started[-1].path, started[-1].stop()[1]
        return started[-1]
    yield start
    for emulator in started:
        emulator.stop()


def test_dynamixel_bus_process_serves_until_sigterm(emulators):
    """One line (the port); dynamixel_sdk finds the three servos; SIGTERM: exit 0, link gone."""
    emulator = emulators('dynamixel', '--ids', '1-3', '--baud', '57600')
    joints = [JointConfig(f'j{i}', i) for i in (1, 2, 3)]
    with DynamixelBus(emulator.path, 57600, joints) as bus:
        bus.torque(True)
        bus.write_goals({'j2': 0.3})
        assert wait_until(lambda: abs(bus.read_state().joints['j2'].position - 0.3) < 0.01,
                          5.0)
    assert emulator.stop(signal.SIGTERM) == (0, '')
    assert not os.path.lexists(emulator.path)


def test_maestro_command_port_process_serves_until_sigint(emulators):
    """The pty path works with MaestroSerial; Ctrl-C ends the process cleanly."""
    emulator = emulators('maestro', '--channels', '6')
    with MaestroSerial(emulator.path, [MaestroChannel('pan', 0)]) as maestro:
        maestro.write_goals({'pan': 1500.0})
        assert maestro.read_pulse_widths() == {'pan': 1500.0}
    assert emulator.stop(signal.SIGINT) == (0, '')


def test_maestro_usb_process_reaches_real_pyusb(emulators):
    """Real pyusb on RemoteUsbBackend: find, descriptors, control transfers; then unplug."""
    emulator = emulators('maestro', '--usb', '--channels', '12', '--serial-number', '00424242')
    backend = RemoteUsbBackend(emulator.path)
    device = usb.core.find(idVendor=0x1FFB, backend=backend)
    assert device.idProduct == 0x008A and device.serial_number == '00424242'
    maestro = MaestroUsb([MaestroChannel('wrist', 11)], backend=backend).open()
    maestro.write_goals({'wrist': 1500.0})
    assert maestro.read_pulse_widths() == {'wrist': 1500.0}
    assert maestro.get_errors() == []
    assert emulator.stop() == (0, '')
    with pytest.raises(GestureError, match='disconnected'):
        maestro.read_pulse_widths()          # the process is gone: unplugged
    assert not maestro.connected
    with pytest.raises(GestureError, match='no Maestro found on USB'):
        MaestroUsb([MaestroChannel('wrist', 11)], backend=backend).open()


def test_servo_controller_drives_the_usb_emulator_process(ros_context, emulators):
    """usb_emulator = the socket path: the node's joint_commands reach the emulated channel."""
    emulator = emulators('maestro', '--usb', '--channels', '12')
    node = ServoControllerNode(context=ros_context, parameter_overrides=overrides(
        usb=True, usb_emulator=emulator.path, watchdog_s=10.0))
    probe = probe_node(ros_context)
    commands = probe.create_publisher(JointState, 'joint_commands', 10)
    check = MaestroUsb([MaestroChannel('jaw', 2)],
                       backend=RemoteUsbBackend(emulator.path)).open()
    wanted = node.driver.bindings['jaw'].pulse_us(0.3)
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: probe.count_subscribers('joint_commands') > 0, 5.0)
        commands.publish(messages.joint_state(['jaw'], [0.3], 0.0))
        assert wait_until(lambda: abs(check.read_pulse_widths()['jaw'] - wanted) <= 0.25, 5.0)
    time.sleep(0.1)
    assert check.read_pulse_widths()['jaw'] == 0.0     # relaxed when the node went


def test_bad_arguments_are_one_line(tmp_path):
    """Bad IDs or a link path that is a real file: exit 1 with one line on stderr."""
    for args in (['dynamixel', '--ids', '5-300'],
                 ['dynamixel', '--link', str(tmp_path)]):
        result = subprocess.run([sys.executable, '-m', 'gesture_node.drivers.emulate', *args],
                                capture_output=True, text=True, timeout=30, cwd=REPO)
        assert result.returncode == 1
        assert result.stderr.startswith('gesture emulate: error: ')
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
