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
What every servo bus on one serial port shares, whatever its protocol: :class:`SerialServoBus`.

The Protocol 2.0 bus (:class:`gesture_node.drivers.dynamixel.DynamixelBus`, on dynamixel_sdk)
and the Protocol 1.0 / Feetech buses (:mod:`gesture_node.drivers.small_servo_bus`) differ in
their packets, tables and reads; they share the port's life (an SDK call that fails marks the
port lost and becomes one GestureError line), closing with torque off, the goal check (a
known joint, a finite angle, clamped to its limits and counted), the health bookkeeping after
a reconnect and the per-joint diagnostics. A subclass sets ``bus_name`` (for messages) and
implements ``torque``, ``_open_port``, ``_restore`` and ``_hardware_error_text``.
"""

import math
import os
import termios
import threading
import time

import serial

from gesture_node.drivers.dynamixel_table import JointState
from gesture_node.drivers.dynamixel_table import ServoHealth
from gesture_node.errors import GestureError


def serial_reason(exc):
    """One short line for a serial/OS error: 'no such file or directory', 'busy', ..."""
    text = str(exc)
    if 'exclusively lock' in text:
        return 'busy (another program has it open)'
    errno = exc.errno if isinstance(exc, OSError) else (exc.args or [None])[0]
    if isinstance(errno, int) and errno > 0:
        return os.strerror(errno).lower()
    return text


class SerialServoBus:
    """The servos on one serial port: the state and steps every protocol's bus shares."""

    bus_name = 'servo'          # 'the <bus_name> bus on <port>' in messages

    def _init_bus(self, port, baud_rate, joints, return_delay_us, latency_timer_ms,
                  probe_interval_s):
        """Set what every bus holds; nothing is opened (connect() does)."""
        self.port_name = str(port)
        self.baud_rate = int(baud_rate)
        self.joints = list(joints)
        self.return_delay_us = return_delay_us
        self.latency_timer_ms = float(latency_timer_ms)
        self.probe_interval_s = float(probe_interval_s)
        self.warnings = []
        self.clamped = 0
        self.torque_enabled = False
        self.status_levels = {}
        self.port = None
        self.port_lost = False
        # Set by a shutdown: a cycle in progress skips its per-servo retries and probes (each
        # may wait a packet timeout), so the torque-off that waits for it comes at once.
        self.stopping = threading.Event()

    def _index_joints(self):
        """Index the (checked) joints by name, with fresh health and state for each."""
        self.by_name = {j.name: j for j in self.joints}
        self.health = {j.servo_id: ServoHealth() for j in self.joints}
        self.states = {j.name: JointState(j.name, j.servo_id) for j in self.joints}

    # -- port ------------------------------------------------------------------------------

    def _setup_port(self, port):
        """Open ``port`` (an SDK port handler) at the bus's baud rate and take it."""
        port.baudrate = self.baud_rate
        try:
            port.setupPort(self.baud_rate)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise GestureError(f'cannot open serial port {self.port_name}: '
                               f'{serial_reason(exc)}') from None
        self.port = port
        self.port_lost = False

    def _io(self, call, *args):
        """Run one SDK call; a port that fails becomes a GestureError."""
        try:
            return call(self.port, *args)
        except (serial.SerialException, OSError, termios.error) as exc:
            self.port.is_using = False
            self.port_lost = True
            raise GestureError(f'serial port {self.port_name} lost: '
                               f'{serial_reason(exc)}') from None

    def _close_port(self):
        if self.port is not None:
            try:
                self.port.closePort()
            except (serial.SerialException, OSError, AttributeError):
                pass
            self.port = None

    def close(self):
        """Turn torque off (best effort) and close the port. Safe to call twice."""
        if self.port is None:
            return
        try:
            self.torque(False)
        except GestureError:
            pass
        self._close_port()

    def __enter__(self):
        """Open the bus (connect())."""
        self.connect()
        return self

    def __exit__(self, *exc):
        """Close the bus (torque off)."""
        self.close()

    # -- commands --------------------------------------------------------------------------

    def _require_open(self):
        if self.port is None:
            raise GestureError(f'the {self.bus_name} bus on {self.port_name} is not open')

    def _goal(self, name, rad):
        """Return (joint, angle within its limits) of one goal; clamping is counted."""
        joint = self.by_name.get(name)
        if joint is None:
            raise GestureError(f'unknown joint {name!r} for the {self.bus_name} bus on '
                               f'{self.port_name} (joints: {", ".join(self.by_name)})')
        rad = float(rad)
        if not math.isfinite(rad):
            raise GestureError(f'goal for joint {name} is not a finite number: {rad}')
        if not joint.min_rad <= rad <= joint.max_rad:
            self.clamped += 1
            rad = min(max(rad, joint.min_rad), joint.max_rad)
        return joint, rad

    # -- recovery --------------------------------------------------------------------------

    def _mark_answered(self, answered):
        """After a reconnect's pings: mark who answered; return the joints that did."""
        now = time.monotonic()
        for j in self.joints:
            ok = j.servo_id in answered
            self.health[j.servo_id].stale = self.states[j.name].stale = not ok
            self.health[j.servo_id].last_probe = now
            if not ok:
                self.health[j.servo_id].last_error = 'no reply after reconnect'
        return [j for j in self.joints if j.servo_id in answered]

    def diagnostics(self):
        """Per-joint health as plain values, for /diagnostics."""
        out = {}
        for j in self.joints:
            h = self.health[j.servo_id]
            out[j.name] = {'id': j.servo_id, 'stale': h.stale, 'missed': h.missed,
                           'timeouts': h.timeouts, 'corrupt': h.corrupt,
                           'hardware_error': self._hardware_error_text(h.hardware_error)
                           if h.hardware_error else '', 'last_error': h.last_error}
        return out
