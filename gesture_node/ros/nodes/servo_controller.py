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
The ``servo_controller`` node: joint_commands -> hobby servos on a Pololu Maestro.

A thin shell around gesture_node.drivers.servo_drivers.MaestroDriver, the same shape as the
dynamixel_driver but a plain node: it opens the Maestro at start (serial Command Port, or the
native USB interface with ``usb: true``), then at the joint map's rate, in a thread of its own
(servo_drivers.CycleThread), sends the goals
(through the driver's safety filter and watchdog) as the joint map's pulse widths, reads them
back for joint_states, reconnects a lost device and relaxes every servo when it stops.
``usb_emulator`` names the socket of a ``gesture emulate maestro --usb`` process to use
instead of libusb.
"""

import math
import threading
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState

from gesture_node.drivers.servo_drivers import CycleThread, MaestroDriver
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.ros import messages
from gesture_node.ros.diagnostics import DiagnosticsPublisher, ERROR
from gesture_node.ros.shell import declare, Param, run_node

RELIABLE_DEPTH = 10

PARAMS = (
    Param('port', '/dev/ttyACM0', 'serial port: the Maestro Command Port (or TTL serial)',
          read_only=True),
    Param('usb', False, 'use the native USB interface (pyusb) instead of the serial port',
          read_only=True),
    Param('serial_number', '', 'USB: which Maestro (empty: the only one)', read_only=True),
    Param('usb_emulator', '', 'USB: socket of a `gesture emulate maestro --usb` process '
          '(empty: real devices through libusb)', read_only=True),
    Param('baud_rate', 115200, 'TTL serial baud rate (the USB Command Port ignores it)',
          integer=(300, 250000), read_only=True),
    Param('device_number', -1, 'Pololu protocol device number (-1: compact protocol)',
          integer=(-1, 127), read_only=True),
    Param('crc', False, 'append the CRC-7 byte (the Maestro "Enable CRC" setting)',
          read_only=True),
    Param('joint_map', 'small_servo_robot', 'joint map (bundled robot name or YAML path); '
          'its joints with a maestro binding are driven', read_only=True),
    Param('rate_hz', 0.0, "command rate; 0 = the joint map's rate_hz",
          floating=(0.0, 1000.0), read_only=True),
    Param('watchdog_s', 0.5, 'no joint_commands for this long: ease to the rest pose',
          floating=(0.05, 10.0)),
    Param('reconnect_interval_s', 1.0, 'how often a lost Maestro is re-opened',
          floating=(0.05, 60.0)),
    Param('realtime_priority', 50, 'SCHED_FIFO priority of the command thread where the '
          'system permits it, as ros2_control runs its control thread (0: normal scheduling)',
          integer=(0, 99), read_only=True),
)


class ServoControllerNode(Node):
    """Plain node driving the Maestro joints of a joint map."""

    def __init__(self, usb_backend=None, **kwargs):
        """Open the Maestro and start the command loop; ``usb_backend``: a pyusb backend."""
        super().__init__('servo_controller', **kwargs)
        self._lock = threading.Lock()
        self.driver = self.loop = None
        p = declare(self, PARAMS, self._apply)
        if usb_backend is None and p['usb_emulator']:
            from gesture_node.drivers.emulate import RemoteUsbBackend
            usb_backend = RemoteUsbBackend(p['usb_emulator'])
        self.driver = MaestroDriver(
            load_joint_map(p['joint_map']), p['port'], p['usb'], p['serial_number'],
            usb_backend, p['baud_rate'], None if p['device_number'] < 0 else p['device_number'],
            p['crc'], p['watchdog_s'], p['rate_hz'] or None, p['reconnect_interval_s'])
        self.driver.connect()
        self.states = self.create_publisher(JointState, 'joint_states', RELIABLE_DEPTH)
        self.create_subscription(JointState, 'joint_commands', self._on_commands,
                                 RELIABLE_DEPTH)
        self.diagnostics = DiagnosticsPublisher(self, 'maestro',
                                                hardware_id=self.driver.maestro.describe())
        self.loop = CycleThread(self.driver.rate_hz, self._cycle, 'maestro',
                                realtime_priority=p['realtime_priority'])
        self.loop.start()
        if self.loop.refused:
            self.get_logger().warning(f'command thread at normal priority: {self.loop.realtime}')
        self.get_logger().info(f'{len(self.driver.joint_names)} servos on '
                               f'{self.driver.maestro.describe()}')

    def _apply(self, name, value):
        with self._lock:
            if self.driver is None:
                return
            if name == 'watchdog_s':
                self.driver.follower.watchdog.timeout_s = float(value)
            elif name == 'reconnect_interval_s':
                self.driver.reconnect_interval_s = float(value)

    @property
    def cycling(self):
        """Whether the command loop is running."""
        return self.loop is not None and self.loop.running

    def _on_commands(self, msg):
        self.driver.command(msg.name, msg.position, time.monotonic())   # the follower locks

    def _cycle(self, t):
        """One command cycle, on the loop thread; False (the loop ends) after a failure."""
        try:
            positions = self.driver.cycle(t)
            due = self.diagnostics.due(t, urgent=positions is None)
            status = self.driver.status(t) if due else None
        except Exception as e:  # anything unexpected: relax rather than hold a pose
            self._fail(e)
            return False
        try:
            if positions is not None:
                live = [n for n in self.driver.joint_names if math.isfinite(positions[n])]
                self.states.publish(messages.joint_state(
                    live, [positions[n] for n in live],
                    self.get_clock().now().nanoseconds * 1e-9))
            if status is not None:
                level, message, values = status
                self.diagnostics.update(level, message, **values, **self.loop.timing())
        except Exception as e:  # the context shut down (Ctrl-C) under the loop thread: stop
            if self.context.ok():
                self._fail(e)
            return False
        return True

    def _fail(self, error):
        fault = f'{type(error).__name__}: {error}'
        self.get_logger().error(f'command loop failed, servos relaxed, loop stopped: {fault}')
        self.driver.close()
        self.diagnostics.update(ERROR, f'stopped after an error: {fault}', publish_now=True)

    def destroy_node(self):
        """Relax the servos and close the Maestro before the node goes."""
        with self._lock:
            if self.loop is not None:
                self.loop.stop()
            if self.driver is not None:
                self.driver.close()
        super().destroy_node()


def main(args=None):
    """Run the servo_controller node."""
    return run_node(ServoControllerNode, 'servo_controller', args)


if __name__ == '__main__':
    raise SystemExit(main())
