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
Pololu Maestro hobby-servo controller: the ROS-free driver core.

Goals are pulse widths (the joint map's MaestroBinding turns joint positions into them),
clamped to each MaestroChannel's range, and reach the Maestro one of two ways that share one
interface:

* MaestroSerial: the compact or Pololu serial protocol (optionally with CRC-7) on the Maestro's
  Command Port (/dev/ttyACM0 over USB, or its TTL serial pins), via pyserial;
* MaestroUsb (:mod:`.maestro_usb`): the native USB interface's vendor control requests, via pyusb.

Units, from the Pololu Maestro User's Guide (0J40) and Pololu's USB SDK (Maestro/protocol.h):
targets and positions in quarter-microseconds (0 = no pulses, the servo goes limp); speed limit
in 0.25 us / 10 ms; acceleration limit in 0.25 us / 10 ms / 80 ms (0..255); 0 = unlimited.
The us/s conversions assume the default 20 ms servo period (a Mini Maestro set to another
period scales speed and acceleration units with it).
"""

import dataclasses
import errno
import math
import os

import serial

from gesture_node.errors import GestureError


VENDOR_ID = 0x1FFB
PRODUCTS = {0x0089: 6, 0x008A: 12, 0x008B: 18, 0x008C: 24}   # USB product id -> channels
PRODUCT_NAMES = {6: 'Micro Maestro 6', 12: 'Mini Maestro 12', 18: 'Mini Maestro 18',
                 24: 'Mini Maestro 24'}

# The error register, bit by bit (user's guide 4.e; protocol.h ERROR_*).
ERROR_NAMES = ('serial_signal', 'serial_overrun', 'serial_buffer_full', 'serial_crc',
               'serial_protocol', 'serial_timeout', 'script_stack', 'script_call_stack',
               'script_program_counter')

# Compact-protocol command bytes (user's guide 5.e).
SET_TARGET = 0x84
SET_SPEED = 0x87
SET_ACCELERATION = 0x89
GET_POSITION = 0x90
GET_MOVING_STATE = 0x93
GET_ERRORS = 0xA1
POLOLU_PROTOCOL = 0xAA

# Native USB vendor requests (pololu-usb-sdk Maestro/protocol.h, Usc.cs).
REQUEST_GET_VARIABLES = 0x83
REQUEST_SET_SERVO_VARIABLE = 0x84      # wIndex = channel (speed) or channel | 0x80 (accel.)
REQUEST_SET_TARGET = 0x85              # wValue = target, wIndex = channel
REQUEST_CLEAR_ERRORS = 0x86
REQUEST_GET_SERVO_SETTINGS = 0x87      # Mini Maestros only
VENDOR_OUT = 0x40
VENDOR_IN = 0xC0
MICRO_SERVO_OFFSET = 98                # servo settings in the Micro Maestro's variables block
SERVO_STATUS_BYTES = 7                 # position u16, target u16, speed u16, acceleration u8

MAX_TARGET = 0x3FFF                    # 14 bits: two 7-bit data bytes
MAX_ACCELERATION = 255
SPEED_UNIT_US_PER_S = 0.25 / 0.010             # one speed unit = 25 us/s
ACCEL_UNIT_US_PER_S2 = 0.25 / 0.010 / 0.080    # one acceleration unit = 312.5 us/s^2


def crc7(data):
    """CRC-7 of a packet as the Maestro checks it (polynomial 0x91, LSB first; guide 5.d)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            if crc & 1:
                crc ^= 0x91
            crc >>= 1
    return crc


def decode_errors(bits):
    """Names of the bits set in a Maestro error register, lowest bit first."""
    return [ERROR_NAMES[i] if i < len(ERROR_NAMES) else f'bit_{i}'
            for i in range(16) if bits >> i & 1]


@dataclasses.dataclass(frozen=True)
class MaestroChannel:
    """
    One servo on a Maestro channel and the pulse widths (us) it may be sent.

    The driver commands pulse widths; the joint angle <-> pulse mapping is the joint map's
    (:class:`gesture_node.robot.joint_map.MaestroBinding`). The default range suits a standard
    hobby servo.
    """

    name: str
    channel: int
    min_us: float = 1000.0
    max_us: float = 2000.0

    def __post_init__(self):
        """Refuse a channel that could command a wrong or impossible pulse."""
        where = f'Maestro channel {self.name!r}'
        if not isinstance(self.name, str) or not self.name:
            raise GestureError(f'Maestro channel name must be a non-empty string, not '
                               f'{self.name!r}')
        if isinstance(self.channel, bool) or not isinstance(self.channel, int) \
                or not 0 <= self.channel < 24:
            raise GestureError(f'{where}: channel must be an integer 0..23, not '
                               f'{self.channel!r}')
        numbers = (self.min_us, self.max_us)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in numbers):
            raise GestureError(f'{where}: min_us and max_us must be finite numbers')
        if not 0 < self.min_us or not self.max_us <= MAX_TARGET / 4 \
                or not self.max_us - self.min_us >= 0.25:
            raise GestureError(f'{where}: need 0 < min_us < max_us <= {MAX_TARGET / 4} us '
                               f'(got {self.min_us}..{self.max_us})')

    def to_target(self, us):
        """Maestro target in quarter-us for a pulse width, never outside [min_us, max_us]."""
        target = round(min(max(us, self.min_us), self.max_us) * 4)
        return min(max(target, math.ceil(self.min_us * 4)), math.floor(self.max_us * 4))


class Maestro:
    """
    What both transports share: pulse ranges, unit conversion, relax on close.

    Subclasses supply the transport: _open, _close, _set_targets, _set_speed,
    _set_acceleration, _positions, _moving and _error_bits.
    """

    def __init__(self, channels):
        """Drive the given MaestroChannels (unique names, unique channel numbers)."""
        channels = tuple(channels)
        if not channels or not all(isinstance(c, MaestroChannel) for c in channels):
            raise GestureError('a Maestro driver needs one or more MaestroChannel entries')
        for attribute in ('name', 'channel'):
            values = [getattr(c, attribute) for c in channels]
            repeated = sorted({v for v in values if values.count(v) > 1})
            if repeated:
                raise GestureError(f'Maestro channels: repeated {attribute} {repeated}')
        self.channels = {c.name: c for c in channels}
        self.connected = False
        self.last_error = ''
        self._is_open = False

    def describe(self):
        """Where this Maestro is, for messages."""
        raise NotImplementedError

    def open(self):  # noqa: A003 (open/close, as for a file)
        """Connect and check that a Maestro answers; GestureError with one line if not."""
        if not self._is_open:
            self._open()
            self._is_open = self.connected = True
            self.last_error = ''
        return self

    def close(self):
        """Turn every configured channel off (relax), then close; a failed relax is raised."""
        if not self._is_open:
            return
        try:
            if self.connected:
                self.relax()
        finally:
            self._is_open = self.connected = False
            self._close()

    def __enter__(self):
        """Open; close (relaxing the servos) on leaving the block."""
        return self.open()

    def __exit__(self, exc_type, exc, traceback):
        """Close; an error while closing does not hide the error that ended the block."""
        try:
            self.close()
        except GestureError:
            if exc_type is None:
                raise

    def write_goals(self, goals):
        """Send {name: us} as targets (clamped to each range); return the us commanded."""
        targets = {}
        for name, us in goals.items():
            channel = self._channel(name)
            try:
                us = float(us)
            except (TypeError, ValueError):
                raise GestureError(f'Maestro goal for {name!r} is not a number: {us!r}') \
                    from None
            if not math.isfinite(us):
                raise GestureError(f'Maestro goal for {name!r} is {us}; need a finite pulse '
                                   f'width')
            targets[channel.channel] = channel.to_target(us)
        self._require_open()
        self._set_targets(targets)
        return {name: targets[self.channels[name].channel] / 4 for name in goals}

    def relax(self):
        """Target 0 (no pulses: the servos go limp) on every configured channel."""
        self._require_open()
        self._set_targets({c.channel: 0 for c in self.channels.values()})

    def set_speed(self, limits):
        """Limit slew rate in the Maestro: us/s for all channels or {name: us/s}; 0 = none."""
        for channel, us_s in self._per_channel(limits, 'speed limit (us/s)'):
            self._set_speed(channel.channel, _units(us_s / SPEED_UNIT_US_PER_S, MAX_TARGET))

    def set_acceleration(self, limits):
        """Limit acceleration: us/s^2 for all channels or {name: us/s^2}; 0 = none."""
        for channel, us_s2 in self._per_channel(limits, 'acceleration limit (us/s^2)'):
            units = _units(us_s2 / ACCEL_UNIT_US_PER_S2, MAX_ACCELERATION)
            self._set_acceleration(channel.channel, units)

    def read_pulse_widths(self):
        """{name: us} of the pulses now being sent (0.0 = channel off)."""
        self._require_open()
        positions = self._positions([c.channel for c in self.channels.values()])
        return {c.name: positions[c.channel] / 4 for c in self.channels.values()}

    def is_moving(self):
        """
        Tell whether a speed or acceleration limit still holds a channel short of its target.

        Over serial this is the Get Moving State command, which Pololu documents as unreliable
        on the Micro Maestro 6 (it can answer 0 while a servo moves); over USB it compares
        positions with targets.
        """
        self._require_open()
        return self._moving()

    def get_errors(self):
        """Names of the errors the Maestro saw since the last call (reading clears them)."""
        self._require_open()
        return decode_errors(self._error_bits())

    def diagnostics(self):
        """Key/value strings for a diagnostic status (ROS-free)."""
        return {'device': self.describe(), 'connected': str(self.connected).lower(),
                'channels': ' '.join(f'{c.name}={c.channel}' for c in self.channels.values()),
                'last_error': self.last_error}

    def _channel(self, name):
        try:
            return self.channels[name]
        except KeyError:
            raise GestureError(f'no Maestro channel named {name!r} (have '
                               f'{", ".join(self.channels)})') from None

    def _per_channel(self, limits, what):
        self._require_open()
        if isinstance(limits, dict):
            pairs = [(self._channel(name), value) for name, value in limits.items()]
        else:
            pairs = [(channel, limits) for channel in self.channels.values()]
        for channel, value in pairs:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or math.isnan(value) or value < 0:
                raise GestureError(f'Maestro {what} for {channel.name!r} must be a number >= 0 '
                                   f'(0 = unlimited), not {value!r}')
        return pairs

    def _require_open(self):
        if not self._is_open:
            raise GestureError(f'{self.describe()} is not open')
        if not self.connected:
            raise GestureError(f'{self.describe()} is disconnected ({self.last_error})')

    def _lost(self, reason):
        self.connected = False
        self.last_error = f'{self.describe()} disconnected: {reason}'
        return GestureError(self.last_error)

    def _failed(self, message):
        self.last_error = message
        return GestureError(message)


def _units(value, largest):
    """
    Convert a physical limit to Maestro units: 0 or inf -> 0 (none), else 1..largest.

    Rounded down so the limit is never exceeded, and never to 0, which would mean unlimited.
    """
    if value == 0 or math.isinf(value):
        return 0
    return min(max(math.floor(value * (1 + 1e-9)), 1), largest)   # 1e-9: float noise only


class MaestroSerial(Maestro):
    """
    A Maestro on a serial port: its USB Command Port (/dev/ttyACM0) or TTL serial.

    device_number selects the Pololu protocol (0xAA, device, command) for daisy chains; None
    uses the compact protocol. crc=True appends the CRC-7 byte the Maestro expects when
    "Enable CRC" is set. The baud rate matters only on TTL serial.
    """

    def __init__(self, port, channels, baud=115200, timeout=0.1, device_number=None,
                 crc=False):
        """Configure (nothing is opened until open())."""
        super().__init__(channels)
        if device_number is not None and not (isinstance(device_number, int)
                                              and 0 <= device_number <= 127):
            raise GestureError(f'Maestro device number must be 0..127, not {device_number!r}')
        if not timeout > 0:
            raise GestureError(f'Maestro serial timeout must be > 0 s, not {timeout!r}')
        self.port = str(port)
        self.baud = baud
        self.timeout = timeout
        self.device_number = device_number
        self.crc = bool(crc)
        self._serial = None

    def describe(self):
        """Where this Maestro is, for messages."""
        return f'Maestro on {self.port}'

    def _open(self):
        try:
            self._serial = serial.Serial(self.port, self.baud, timeout=self.timeout,
                                         write_timeout=self.timeout, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as e:
            code = getattr(e, 'errno', None)
            reason = os.strerror(code) if code else str(e)
            if code in (errno.EAGAIN, errno.EWOULDBLOCK):
                reason = 'in use by another program (it holds the port lock)'
            raise GestureError(f'cannot open Maestro serial port {self.port}: {reason}') from None
        self.connected = True
        try:
            self._error_bits()   # a Maestro answers Get Errors with two bytes
        except GestureError as e:
            self._serial.close()
            self.connected = False
            raise GestureError(f'{e}; is {self.port} the Maestro Command Port, and do '
                               f'device number and CRC match its serial settings?') from None

    def _close(self):
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass

    def _packet(self, command, *data):
        if self.device_number is None:
            packet = bytes([command, *data])
        else:
            packet = bytes([POLOLU_PROTOCOL, self.device_number, command & 0x7F, *data])
        return packet + bytes([crc7(packet)]) if self.crc else packet

    def _word(self, command, channel, value):
        return self._packet(command, channel, value & 0x7F, value >> 7 & 0x7F)

    def _write(self, data):
        try:
            self._serial.write(data)
        except (serial.SerialException, OSError) as e:
            raise self._lost(e) from None

    def _query(self, data, size, what):
        try:
            self._serial.reset_input_buffer()
            self._serial.write(data)
            reply = self._serial.read(size)
        except (serial.SerialException, OSError) as e:
            raise self._lost(e) from None
        if len(reply) < size:
            raise self._failed(f'no reply from the {self.describe()} to {what} within '
                               f'{self.timeout} s (got {len(reply)} of {size} bytes)')
        return reply

    def _set_targets(self, targets):
        self._write(b''.join(self._word(SET_TARGET, ch, t) for ch, t in targets.items()))

    def _set_speed(self, channel, units):
        self._write(self._word(SET_SPEED, channel, units))

    def _set_acceleration(self, channel, units):
        self._write(self._word(SET_ACCELERATION, channel, units))

    def _positions(self, channels):
        reply = self._query(b''.join(self._packet(GET_POSITION, ch) for ch in channels),
                            2 * len(channels), 'Get Position')
        return {ch: reply[2 * i] | reply[2 * i + 1] << 8 for i, ch in enumerate(channels)}

    def _moving(self):
        return self._query(self._packet(GET_MOVING_STATE), 1, 'Get Moving State')[0] == 1

    def _error_bits(self):
        reply = self._query(self._packet(GET_ERRORS), 2, 'Get Errors')
        return reply[0] | reply[1] << 8
