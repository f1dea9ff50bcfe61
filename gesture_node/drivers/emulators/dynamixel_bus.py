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
A Dynamixel Protocol 2.0 bus of X-series servos on a pseudo-terminal.

The emulator opens a pty, keeps its slave end open and points a stable symlink
(``/tmp/gesture_dxl_...``) at the slave; a driver opens the symlink with dynamixel_sdk's
PortHandler as it would open ``/dev/ttyUSB0``. One thread reads instruction packets from the
master end and answers as each servo would; another runs the servos' motion at 250 Hz.

Models: XM430-W350, XM430-W210, XL430-W250, XM540-W270, XL330-M077 and XL330-M288, mixed on
one bus as a robot wires them (``models={1: 'XM540-W270', 6: 'XL330-M288'}``, or the servos of
a joint map: ``servos_of_joint_map('social_robot')``). Each runs on its own supply voltage
(12 V; 5 V for the XL330).

What is emulated, per servo: the control table of its model (addresses, sizes, access, ranges
and initial values from the ROBOTIS e-manual), EEPROM locked while torque is on (Access Error),
out-of-range values refused (Data Range Error) and goals beyond the limits ignored (Data Limit
Error), Status Return Level 0/1/2, Return Delay Time, the line speed (a servo set to another
baud rate sees noise and stays silent) and the transmission time of every byte at the line
speed. Motion: position, extended position and velocity modes follow the trapezoidal profile
of Profile Velocity / Profile Acceleration (velocity- or time-based, Drive Mode bit 2); present
velocity, current (load on the XL430) and PWM follow from it and the temperature rises with
the current. Hardware errors set the alert bit of every status packet and, when they are in
the Shutdown mask, drop the torque until REBOOT, as on the real servo. Bus Watchdog and the
secondary ID work as documented.

Recording: ``goal_writes`` holds one entry per instruction that set Goal Position (116), as
(arrival time on time.monotonic(), IDs of the servos that took it), so a benchmark can time the
bus cycles of a driver from the servos' side (``goal_write_record()`` copies it).

Not emulated: indirect addresses (168+) and the XM540's External Port Data (152+): they answer
Access Error; the XL330's RC protocols (Protocol Type 20..22 falls back to Protocol 2.0, as
the servo does when it finds no RC signal at boot); the PID gains (stored, but the
shaft tracks its profile exactly), any load on the shaft (current and PWM modes hold still).
"""

import argparse
import collections
from dataclasses import dataclass
import fcntl
import math
import os
import secrets
import select
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
import tty

from gesture_node import share
from gesture_node.drivers.emulators import protocol2 as p2
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map

EEPROM_END = 64
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
              6: 4_000_000, 7: 4_500_000}
BAUD_INDEX = {baud: index for index, baud in BAUD_RATES.items()}
TICKS_PER_REV = 4096
VELOCITY_UNIT_TICKS = 0.229 * TICKS_PER_REV / 60.0       # 0.229 rev/min in ticks/s
ACCELERATION_UNIT_TICKS = 214.577 * TICKS_PER_REV / 3600.0  # 214.577 rev/min^2 in ticks/s^2
BOOT_S = 0.3  # silence after REBOOT / FACTORY RESET (assumed; the e-manual gives no figure)
GOAL_POSITION = 116  # the address whose writes goal_writes records
GOAL_RECORD = 200_000  # entries goal_writes keeps (55 min of one SYNC WRITE at 60 Hz)

# Hardware Error Status (70) bits.
ERROR_INPUT_VOLTAGE = 0x01
ERROR_OVERHEATING = 0x04
ERROR_ENCODER = 0x08
ERROR_ELECTRICAL_SHOCK = 0x10
ERROR_OVERLOAD = 0x20

# Motor and heat model: enough to make current and temperature plausible, not a motor model.
HOLD_CURRENT_A = 0.02
FRICTION_CURRENT_A = 0.10
INERTIA_CURRENT_A_PER_RAD_S2 = 0.002
HEATING_C_PER_A2_S = 0.07
THERMAL_TAU_S = 300.0


@dataclass(frozen=True)
class Field:
    """One control-table item: address, size in bytes, access, initial value and range."""

    address: int
    size: int
    name: str
    access: str
    default: int = 0
    low: int = 0
    high: int = 0
    signed: bool = False


@dataclass(frozen=True)
class ServoModel:
    """What differs between X-series models."""

    name: str
    number: int
    fields: tuple
    operating_modes: tuple
    no_load_rpm: float  # at supply_v
    stall_current_a: float  # at supply_v
    supply_v: float  # what the emulator powers it with (inside its voltage limits)
    current_unit_ma: float = 0.0  # 0: the model reports Present Load (0.1 %) at 126
    protocol_types: tuple = (1, 2)  # values Protocol Type (13) takes; 2 is Protocol 2.0

    def field(self, name):
        """Return the Field called `name`, or None when the model has none."""
        return next((f for f in self.fields if f.name == name), None)

    @property
    def table_size(self):
        """Return the number of addresses up to the last emulated item."""
        return max(f.address + f.size for f in self.fields)


def _x_series(number, velocity_limit, *, current_limit=1193, velocity_high=1023,
              voltage=(160, 95, 95, 160), temperature_limit=80, baud_high=7,
              protocol=(1, 2), shutdown=52, gains=(1920, 100, 0, 800), extra=()):
    """
    Return the control table (sorted Fields) of an X-series model; the XM430-W350 by default.

    `current_limit` None: the model reports Present Load instead of current (XL430).
    `gains` = Velocity I, Velocity P, Position I, Position P initial values; `extra` = items
    only this model has.
    """
    max_v, min_v, v_low, v_high = voltage
    velocity_i, velocity_p, position_i, position_p = gains
    eeprom = [
        Field(0, 2, 'model_number', 'R', number),
        Field(2, 4, 'model_information', 'R', 0),
        Field(6, 1, 'firmware_version', 'R', 48),
        Field(7, 1, 'id', 'RW', 1, 0, 252),
        Field(8, 1, 'baud_rate', 'RW', 1, 0, baud_high),
        Field(9, 1, 'return_delay_time', 'RW', 250, 0, 254),
        Field(10, 1, 'drive_mode', 'RW', 0, 0, 13),
        Field(11, 1, 'operating_mode', 'RW', 3, 0, 16),
        Field(12, 1, 'secondary_id', 'RW', 255, 0, 255),
        Field(13, 1, 'protocol_type', 'RW', 2, min(protocol), max(protocol)),
        Field(20, 4, 'homing_offset', 'RW', 0, -1044479, 1044479, True),
        Field(24, 4, 'moving_threshold', 'RW', 10, 0, 1023),
        Field(31, 1, 'temperature_limit', 'RW', temperature_limit, 0, 100),
        Field(32, 2, 'max_voltage_limit', 'RW', max_v, v_low, v_high),
        Field(34, 2, 'min_voltage_limit', 'RW', min_v, v_low, v_high),
        Field(36, 2, 'pwm_limit', 'RW', 885, 0, 885),
        Field(44, 4, 'velocity_limit', 'RW', velocity_limit, 0, velocity_high),
        Field(48, 4, 'max_position_limit', 'RW', 4095, 0, 4095),
        Field(52, 4, 'min_position_limit', 'RW', 0, 0, 4095),
        Field(60, 1, 'startup_configuration', 'RW', 0, 0, 3),
        Field(63, 1, 'shutdown', 'RW', shutdown, 0, 255),
    ]
    ram = [
        Field(64, 1, 'torque_enable', 'RW', 0, 0, 1),
        Field(65, 1, 'led', 'RW', 0, 0, 1),
        Field(68, 1, 'status_return_level', 'RW', 2, 0, 2),
        Field(69, 1, 'registered_instruction', 'R', 0),
        Field(70, 1, 'hardware_error_status', 'R', 0),
        Field(76, 2, 'velocity_i_gain', 'RW', velocity_i, 0, 16383),
        Field(78, 2, 'velocity_p_gain', 'RW', velocity_p, 0, 16383),
        Field(80, 2, 'position_d_gain', 'RW', 0, 0, 16383),
        Field(82, 2, 'position_i_gain', 'RW', position_i, 0, 16383),
        Field(84, 2, 'position_p_gain', 'RW', position_p, 0, 16383),
        Field(88, 2, 'feedforward_2nd_gain', 'RW', 0, 0, 16383),
        Field(90, 2, 'feedforward_1st_gain', 'RW', 0, 0, 16383),
        Field(98, 1, 'bus_watchdog', 'RW', 0, 0, 127, True),
        Field(100, 2, 'goal_pwm', 'RW', 0, -885, 885, True),
        Field(104, 4, 'goal_velocity', 'RW', 0, -velocity_high, velocity_high, True),
        Field(108, 4, 'profile_acceleration', 'RW', 0, 0, 32767),
        Field(112, 4, 'profile_velocity', 'RW', 0, 0, 32767),
        Field(116, 4, 'goal_position', 'RW', 0, -1048575, 1048575, True),
        Field(120, 2, 'realtime_tick', 'R', 0),
        Field(122, 1, 'moving', 'R', 0),
        Field(123, 1, 'moving_status', 'R', 0),
        Field(124, 2, 'present_pwm', 'R', 0, signed=True),
        Field(128, 4, 'present_velocity', 'R', 0, signed=True),
        Field(132, 4, 'present_position', 'R', 0, signed=True),
        Field(136, 4, 'velocity_trajectory', 'R', 0, signed=True),
        Field(140, 4, 'position_trajectory', 'R', 0, signed=True),
        Field(144, 2, 'present_input_voltage', 'R', 0),
        Field(146, 1, 'present_temperature', 'R', 0),
        Field(147, 1, 'backup_ready', 'R', 0),
    ]
    if current_limit is not None:
        eeprom.append(Field(38, 2, 'current_limit', 'RW', current_limit, 0, current_limit))
        ram.append(Field(102, 2, 'goal_current', 'RW', 0, -current_limit, current_limit, True))
        ram.append(Field(126, 2, 'present_current', 'R', 0, signed=True))
    else:
        ram.append(Field(126, 2, 'present_load', 'R', 0, signed=True))
    return tuple(sorted(eeprom + ram + list(extra), key=lambda f: f.address))


# The XL330 differs from the XM430 in: 5 V supply (voltage limits 3.1..7.0 V), baud rates up to
# 4 Mbps (index 6), current in 1 mA units up to 1750 mA, velocity limit up to 2047, Protocol
# Type 2 or an RC protocol (20 S.BUS, 21 iBUS, 22 RC-PWM), PWM Slope (62), Shutdown 53 (the
# input-voltage error also drops torque), temperature limit 70 C, its own gains.
_XL330_PROTOCOLS = (2, 20, 21, 22)
_XL330 = {'current_limit': 1750, 'velocity_high': 2047, 'voltage': (70, 35, 31, 70),
          'temperature_limit': 70, 'baud_high': 6, 'protocol': _XL330_PROTOCOLS, 'shutdown': 53,
          'extra': (Field(62, 1, 'pwm_slope', 'RW', 140, 1, 255),)}
# The XM540 adds three External Port Mode items (56..58, 3 = digital input pull-up); its
# External Port Data (152..157) is not emulated.
_XM540_PORTS = tuple(Field(56 + k, 1, f'external_port_mode_{k + 1}', 'RW', 3, 0, 3)
                     for k in range(3))

MODELS = {
    'XM430-W350': ServoModel('XM430-W350', 1020, _x_series(1020, 200), (0, 1, 3, 4, 5, 16),
                             no_load_rpm=46.0, stall_current_a=2.3, supply_v=12.0,
                             current_unit_ma=2.69),
    'XM430-W210': ServoModel('XM430-W210', 1030, _x_series(1030, 330), (0, 1, 3, 4, 5, 16),
                             no_load_rpm=77.0, stall_current_a=2.3, supply_v=12.0,
                             current_unit_ma=2.69),
    'XL430-W250': ServoModel('XL430-W250', 1060,
                             _x_series(1060, 265, current_limit=None, voltage=(140, 60, 60, 140),
                                       temperature_limit=72, gains=(1000, 100, 0, 640)),
                             (1, 3, 4, 16), no_load_rpm=57.0, stall_current_a=1.4,
                             supply_v=12.0),
    'XM540-W270': ServoModel('XM540-W270', 1120,
                             _x_series(1120, 128, current_limit=2047, extra=_XM540_PORTS),
                             (0, 1, 3, 4, 5, 16), no_load_rpm=30.0, stall_current_a=4.4,
                             supply_v=12.0, current_unit_ma=2.69),
    'XL330-M077': ServoModel('XL330-M077', 1190,
                             _x_series(1190, 1620, gains=(400, 40, 400, 400), **_XL330),
                             (0, 1, 3, 4, 5, 16), no_load_rpm=383.0, stall_current_a=1.47,
                             supply_v=5.0, current_unit_ma=1.0, protocol_types=_XL330_PROTOCOLS),
    'XL330-M288': ServoModel('XL330-M288', 1200,
                             _x_series(1200, 445, gains=(1600, 180, 0, 400), **_XL330),
                             (0, 1, 3, 4, 5, 16), no_load_rpm=103.0, stall_current_a=1.47,
                             supply_v=5.0, current_unit_ma=1.0, protocol_types=_XL330_PROTOCOLS),
}


_FORMATS = {(1, False): '<B', (1, True): '<b', (2, False): '<H', (2, True): '<h',
            (4, False): '<I', (4, True): '<i'}


def _sign(x):
    return (x > 0) - (x < 0)


class EmulatedServo:
    """
    One servo: its control table, its motion and its injected faults.

    All methods are called with the bus lock held.
    """

    def __init__(self, model, servo_id, baud_index, voltage_v=None, ambient_c=25.0,
                 position=2048):
        """
        Power on a servo with factory settings, the given ID, baud index and position.

        `voltage_v` is its supply (None: the model's usual one, 12 V or 5 V for an XL330).
        """
        self.model = model
        self.fields = {f.name: f for f in model.fields}
        self.table_size = model.table_size
        self.field_at = [None] * self.table_size
        for f in model.fields:
            for a in range(f.address, f.address + f.size):
                self.field_at[a] = f
        self.table = bytearray(self.table_size)
        self.voltage_v = model.supply_v if voltage_v is None else float(voltage_v)
        self.ambient_c = ambient_c
        self.temperature = ambient_c
        self.pos = float(position)  # ticks, in Present Position units
        self.vel = 0.0  # ticks/s
        self.current_a = 0.0
        self.profile_active = False
        self.move_limits = None  # (vmax, amax) of a time-based profile move
        self.born = time.monotonic()
        self.last_packet = self.born
        self.booting_until = 0.0
        self.no_reply = False
        self.crc_faults = 0
        self.stall_since = None
        self.stall_after_s = 0.0
        self.registered = None
        self.after_status = None
        for f in model.fields:
            if f.address < EEPROM_END:
                self.store(f.name, f.default)
        self.store('id', servo_id)
        self.store('baud_rate', baud_index)
        self.power_on(self.born)

    # -- control table ---------------------------------------------------------------------

    def get(self, name):
        """Value of control-table item `name`."""
        f = self.fields[name]
        return struct.unpack_from(_FORMATS[f.size, f.signed], self.table, f.address)[0]

    def store(self, name, value):
        """Store `value` in item `name` (no checks: this is the servo's own side)."""
        f = self.fields[name]
        mask = (1 << (8 * f.size)) - 1
        struct.pack_into(_FORMATS[f.size, False], self.table, f.address, int(value) & mask)

    def has(self, name):
        """Whether the model has item `name`."""
        return name in self.fields

    @property
    def servo_id(self):
        """Return the current ID (address 7)."""
        return self.table[7]

    @property
    def baud(self):
        """Return the current line speed in bit/s."""
        return BAUD_RATES[self.table[8]]

    @property
    def return_delay_s(self):
        """Return the Return Delay Time in seconds (2 us units)."""
        return self.table[9] * 2e-6

    def shutdown_active(self):
        """Whether a hardware error in the Shutdown mask holds the torque off."""
        return bool(self.get('hardware_error_status') & self.get('shutdown'))

    def error_byte(self, error=0):
        """Status error byte: `error` plus the alert bit while a hardware error is set."""
        return error | (p2.ERR_ALERT if self.get('hardware_error_status') else 0)

    def power_on(self, now):
        """Reset RAM to its initial values, keep EEPROM, hold position."""
        for f in self.model.fields:
            if f.address >= EEPROM_END:
                self.store(f.name, f.default)
        self.vel = 0.0
        self.profile_active = False
        self.move_limits = None
        self.registered = None
        self.stall_since = None
        self.born = now
        self.store('goal_position', round(self.pos))
        self.refresh(now)

    def reboot(self, now):
        """REBOOT: clear errors, reset RAM, stay silent while booting."""
        self.power_on(now)
        self.booting_until = now + BOOT_S

    def factory_reset(self, option, now):
        """Reset to factory settings: 0xFF all, 0x01 all but ID, 0x02 all but ID and baud."""
        servo_id, baud = self.servo_id, self.table[8]
        for f in self.model.fields:
            if f.address < EEPROM_END:
                self.store(f.name, f.default)
        if option in (0x01, 0x02):
            self.store('id', servo_id)
        if option == 0x02:
            self.store('baud_rate', baud)
        self.reboot(now)

    def read(self, address, length, now):
        """READ: (error, data)."""
        if length <= 0:
            return p2.ERR_DATA_LENGTH, b''
        if address < 0 or address + length > self.table_size:
            return p2.ERR_ACCESS, b''
        self.store('realtime_tick', int((now - self.born) * 1000) % 32768)
        return 0, bytes(self.table[address:address + length])

    def check_write(self, address, data):
        """Return the status error a WRITE of `data` at `address` gets (0: accepted)."""
        end = address + len(data)
        if not data:
            return p2.ERR_DATA_LENGTH
        if address < 0 or end > self.table_size:
            return p2.ERR_ACCESS
        fields, a = [], address
        while a < end:
            f = self.field_at[a]
            if f is None:
                a += 1
                continue
            if f.address < address or f.address + f.size > end:
                return p2.ERR_DATA_LENGTH
            fields.append(f)
            a = f.address + f.size
        if not fields or any(f.access != 'RW' for f in fields):
            return p2.ERR_ACCESS
        if any(f.address < EEPROM_END for f in fields) and self.get('torque_enable'):
            return p2.ERR_ACCESS
        new = {f.name: p2.le_value(data[f.address - address:f.address - address + f.size],
                                   f.signed) for f in fields}
        for f in fields:
            if not f.low <= new[f.name] <= f.high:
                return p2.ERR_DATA_RANGE
        return self._check_values(new)

    def _check_values(self, new):
        def value(name):
            return new[name] if name in new else self.get(name)

        if 'drive_mode' in new and new['drive_mode'] & ~0x0D:
            return p2.ERR_DATA_RANGE
        if 'operating_mode' in new and new['operating_mode'] not in self.model.operating_modes:
            return p2.ERR_DATA_RANGE
        if 'secondary_id' in new and new['secondary_id'] in (253, 254):
            return p2.ERR_DATA_RANGE
        if 'protocol_type' in new and new['protocol_type'] not in self.model.protocol_types:
            return p2.ERR_DATA_RANGE
        if value('bus_watchdog') == -1 and any(n.startswith('goal_') for n in new):
            return p2.ERR_DATA_RANGE
        if new.get('torque_enable') == 1 and self.shutdown_active():
            return p2.ERR_RESULT_FAIL
        if 'goal_position' in new and value('operating_mode') == 3:
            if not value('min_position_limit') <= new['goal_position'] \
                    <= value('max_position_limit'):
                return p2.ERR_DATA_LIMIT
        velocity_based = not value('drive_mode') & 0x04
        if velocity_based and new.get('profile_velocity', 0) > value('velocity_limit'):
            return p2.ERR_DATA_LIMIT
        if abs(new.get('goal_velocity', 0)) > value('velocity_limit'):
            return p2.ERR_DATA_LIMIT
        if self.has('current_limit') and abs(new.get('goal_current', 0)) > \
                value('current_limit'):
            return p2.ERR_DATA_LIMIT
        if abs(new.get('goal_pwm', 0)) > value('pwm_limit'):
            return p2.ERR_DATA_LIMIT
        return 0

    def write(self, address, data, now):
        """WRITE: check, then apply with the side effects of the items written."""
        error = self.check_write(address, data)
        if error:
            return error
        old_torque, old_offset = self.get('torque_enable'), self.get('homing_offset')
        self.table[address:address + len(data)] = data
        torque, offset = self.get('torque_enable'), self.get('homing_offset')
        if offset != old_offset:
            self.pos += offset - old_offset
        if torque and not old_torque:
            # Enabling torque never jumps: the goal starts at the present position.
            self.store('goal_position', round(self.pos))
            self.vel = 0.0
        if not torque:
            self.vel = 0.0
            self.profile_active = False
        if address <= 116 < address + len(data) and torque:
            self._start_move()
        self.refresh(now)
        return 0

    def _start_move(self):
        self.profile_active = True
        self.move_limits = None
        if self.get('drive_mode') & 0x04:  # time-based profile: PV = total ms, PA = accel ms
            total = self.get('profile_velocity') / 1000.0
            accel = min(self.get('profile_acceleration') / 1000.0, total / 2.0)
            distance = abs(self.get('goal_position') - self.pos)
            if total > 0:
                vmax = distance / (total - accel)
                self.move_limits = (vmax, vmax / accel if accel > 0 else math.inf)

    # -- motion ----------------------------------------------------------------------------

    def step(self, dt, now):
        """Advance the motion, the current and the temperature by `dt` seconds."""
        if now < self.booting_until:
            return
        old_vel = self.vel
        torque = self.get('torque_enable')
        mode = self.get('operating_mode')
        max_speed = self.model.no_load_rpm * TICKS_PER_REV / 60.0
        if not torque:
            self.vel = 0.0
        elif self.stall_since is not None:
            self.vel = 0.0
            if now - self.stall_since >= self.stall_after_s:
                self.store('hardware_error_status',
                           self.get('hardware_error_status') | ERROR_OVERLOAD)
        elif mode in (3, 4, 5):
            self._track(dt, self.get('goal_position'), max_speed)
        elif mode == 1:
            target = self.get('goal_velocity') * VELOCITY_UNIT_TICKS
            amax = self._amax()
            self.vel = target if math.isinf(amax) else \
                self.vel + max(-amax * dt, min(amax * dt, target - self.vel))
            self.vel = max(-max_speed, min(max_speed, self.vel))
            self.pos += self.vel * dt
        else:
            self.vel = 0.0
        self._update_current(torque, (self.vel - old_vel) / dt if dt > 0 else 0.0)
        self.temperature += (HEATING_C_PER_A2_S * self.current_a ** 2
                             - (self.temperature - self.ambient_c) / THERMAL_TAU_S) * dt
        self.check_health()
        self._check_watchdog(now)
        self.refresh(now)

    def _amax(self):
        pa = self.get('profile_acceleration')
        return pa * ACCELERATION_UNIT_TICKS if pa else math.inf

    def _track(self, dt, goal, max_speed):
        if self.move_limits is not None:
            vmax, amax = self.move_limits
        else:
            pv = self.get('profile_velocity')
            vmax, amax = (pv * VELOCITY_UNIT_TICKS if pv else max_speed), self._amax()
        vmax = min(vmax, max_speed)
        distance = goal - self.pos
        direction = _sign(distance)
        if abs(distance) < 0.5 and abs(self.vel) <= amax * dt:
            self.pos, self.vel, self.profile_active = float(goal), 0.0, False
            return
        speed = self.vel * direction  # speed toward the goal
        if math.isinf(amax):
            speed = min(vmax, abs(distance) / dt)
        elif speed < 0 or speed * speed / (2 * amax) < abs(distance):
            speed = min(vmax, speed + amax * dt)
        else:
            speed = max(0.0, speed - amax * dt)
        self.vel = direction * speed
        self.pos += self.vel * dt
        if _sign(goal - self.pos) != direction:  # arrived within this step
            self.pos, self.vel, self.profile_active = float(goal), 0.0, False

    def _update_current(self, torque, accel):
        if not torque:
            self.current_a = 0.0
        elif self.stall_since is not None:
            limit = self.get('current_limit') * self.model.current_unit_ma / 1000.0 \
                if self.has('current_limit') else self.model.stall_current_a
            self.current_a = limit
        else:
            rad_s2 = accel * 2 * math.pi / TICKS_PER_REV
            friction = FRICTION_CURRENT_A * _sign(self.vel) if self.vel else HOLD_CURRENT_A
            self.current_a = friction + INERTIA_CURRENT_A_PER_RAD_S2 * rad_s2

    def check_health(self):
        """Raise error bits from temperature and voltage; drop torque on a shutdown error."""
        errors = self.get('hardware_error_status')
        if self.temperature > self.get('temperature_limit'):
            errors |= ERROR_OVERHEATING
        volts = round(self.voltage_v * 10)
        if not self.get('min_voltage_limit') <= volts <= self.get('max_voltage_limit'):
            errors |= ERROR_INPUT_VOLTAGE
        self.store('hardware_error_status', errors)
        if errors & self.get('shutdown') and self.get('torque_enable'):
            self.store('torque_enable', 0)
            self.vel, self.current_a, self.profile_active = 0.0, 0.0, False

    def _check_watchdog(self, now):
        limit = self.get('bus_watchdog')
        if limit > 0 and self.get('torque_enable') and now - self.last_packet > limit * 0.02:
            self.store('bus_watchdog', -1)
            self.store('goal_position', round(self.pos))
            self.vel, self.profile_active = 0.0, False

    def refresh(self, now):
        """Write the present-value items from the motion state."""
        self.store('present_position', round(self.pos))
        self.store('position_trajectory', round(self.pos))
        units = round(self.vel / VELOCITY_UNIT_TICKS)
        self.store('present_velocity', units)
        self.store('velocity_trajectory', units)
        max_speed = self.model.no_load_rpm * TICKS_PER_REV / 60.0
        self.store('present_pwm', round(885 * self.vel / max_speed))
        if self.has('present_current'):
            raw = round(self.current_a * 1000.0 / self.model.current_unit_ma)
            limit = self.get('current_limit')
            self.store('present_current', max(-limit, min(limit, raw)))
        else:
            raw = round(self.current_a / self.model.stall_current_a * 1000)
            self.store('present_load', max(-1000, min(1000, raw)))
        self.store('present_input_voltage', round(self.voltage_v * 10))
        self.store('present_temperature', max(0, min(255, round(self.temperature))))
        moving = self.profile_active or abs(units) > self.get('moving_threshold')
        self.store('moving', int(moving))
        pv, pa = self.get('profile_velocity'), self.get('profile_acceleration')
        profile_type = 0x30 if pv and pa else (0x10 if pv else 0x00)
        in_position = abs(self.get('goal_position') - self.pos) < 1.0
        self.store('moving_status', profile_type | (0x02 if self.profile_active else 0)
                   | (0x01 if in_position else 0))


def _line_baud(fd):
    """Return the line speed the driver set on the pty, in bit/s (0 when unknown)."""
    try:
        buf = bytearray(44)
        fcntl.ioctl(fd, 0x802C542A, buf)  # TCGETS2 (Linux): numeric c_ispeed / c_ospeed
        return struct.unpack_from('I', buf, 40)[0]
    except OSError:
        speed = termios.tcgetattr(fd)[5]
        names = {getattr(termios, f'B{b}', None): b for b in BAUD_RATES.values()}
        return names.get(speed, 0)


class _Pty:
    """A pseudo-terminal pair with the symlink `link` pointing at its slave end."""

    def __init__(self, link):
        if os.path.lexists(link) and not os.path.islink(link):
            raise GestureError(f'refusing to replace {link}: it exists and is not a symlink')
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.wake_r, self.wake_w = os.pipe()
        temporary = f'{link}.{secrets.token_hex(4)}'
        os.symlink(os.ttyname(self.slave), temporary)
        os.replace(temporary, link)
        self.link = link

    def close(self):
        os.write(self.wake_w, b'x')

    def release(self):
        for fd in (self.master, self.slave, self.wake_r, self.wake_w):
            os.close(fd)


class DynamixelBusEmulator:
    """
    A bus of emulated X-series servos on a pty; `port` is the path a driver opens.

    Use as a context manager, or call start() and close(). The fault-injection methods
    (set_no_reply, corrupt_crc, set_hardware_error, overload, disconnect, reconnect) act on the
    running bus.
    """

    def __init__(self, ids=None, model='XM430-W350', baud_rate=1_000_000, link=None,
                 physics_hz=250.0, voltage_v=None, ambient_c=25.0, position=2048,
                 goal_record=GOAL_RECORD):
        """
        Set up servos at `baud_rate` and raw `position` ticks: `ids` (default 1..13) of `model`.

        `model` may instead give each ID its model, as {id: model} or (id, model) pairs
        (``servos_of_joint_map`` makes them from a joint map); `ids` may then be left out.
        `voltage_v` None powers each servo with its model's usual supply. `goal_record`: how
        many goal writes ``goal_writes`` keeps (the oldest go first).
        """
        servos = bus_servos(ids, model)
        if baud_rate not in BAUD_INDEX:
            raise GestureError(f'baud rate {baud_rate} is not one an X-series servo supports '
                               f'({", ".join(str(b) for b in BAUD_RATES.values())})')
        for name in sorted({name for _, name in servos}):
            if BAUD_INDEX[baud_rate] > MODELS[name].field('baud_rate').high:
                raise GestureError(f'the {name} does not support {baud_rate} baud')
        self.servos = [EmulatedServo(MODELS[name], i, BAUD_INDEX[baud_rate], voltage_v,
                                     ambient_c, position) for i, name in servos]
        self.port = link or os.path.join(
            tempfile.gettempdir(), f'gesture_dxl_{os.getpid()}_{secrets.token_hex(3)}')
        self.physics_hz = physics_hz
        self.lock = threading.Lock()
        self.instructions = 0
        self.goal_writes = collections.deque(maxlen=goal_record)  # (monotonic time, IDs)
        self._reader = p2.PacketReader()
        self._bus_free_at = 0.0
        self._pty = None
        self._serve_thread = None
        self._running = False
        self._physics_thread = None

    def __enter__(self):
        """Start the bus."""
        self.start()
        return self

    def __exit__(self, *exc):
        """Stop the bus."""
        self.close()

    def start(self):
        """Create the pty, start the bus and physics threads; return the port path."""
        if self._running:
            return self.port
        self._running = True
        self._physics_thread = threading.Thread(target=self._physics, daemon=True,
                                                name='dxl-physics')
        self._physics_thread.start()
        try:
            self.reconnect()
        except BaseException:
            self.close()
            raise
        return self.port

    def close(self):
        """Stop everything and remove the port symlink."""
        self.disconnect()
        self._running = False
        if self._physics_thread is not None:
            self._physics_thread.join()
            self._physics_thread = None

    def servo(self, servo_id):
        """Return the emulated servo that currently has ID `servo_id`."""
        for servo in self.servos:
            if servo.servo_id == servo_id:
                return servo
        raise KeyError(f'no emulated servo with ID {servo_id}')

    def value(self, servo_id, name):
        """Read control-table item `name` of servo `servo_id` (thread-safe)."""
        with self.lock:
            return self.servo(servo_id).get(name)

    def goal_write_record(self):
        """Return a copy of ``goal_writes``: [(monotonic arrival time, IDs)], oldest first."""
        with self.lock:
            return list(self.goal_writes)

    def _note_goals(self, now, address, length, ids):
        """Record the servos `ids` that took a write of `length` bytes at `address` at `now`."""
        if ids and address <= GOAL_POSITION < address + length:
            self.goal_writes.append((now, tuple(ids)))

    # -- fault injection -------------------------------------------------------------------

    def set_no_reply(self, servo_id, on=True):
        """Cut servo `servo_id` off the bus (it neither hears nor answers) or restore it."""
        with self.lock:
            self.servo(servo_id).no_reply = bool(on)

    def corrupt_crc(self, servo_id, count=1):
        """Send the next `count` status packets of `servo_id` with a wrong CRC."""
        with self.lock:
            self.servo(servo_id).crc_faults += int(count)

    def set_hardware_error(self, servo_id, bits):
        """Set Hardware Error Status bits (0x20 overload, 0x10 shock, 0x04 heat, ...)."""
        with self.lock:
            servo = self.servo(servo_id)
            servo.store('hardware_error_status', servo.get('hardware_error_status') | bits)
            servo.check_health()
            servo.refresh(time.monotonic())

    def overload(self, servo_id, after_s=0.2):
        """Block the shaft: current at its limit, Overload error after `after_s` seconds."""
        with self.lock:
            servo = self.servo(servo_id)
            servo.stall_since = time.monotonic()
            servo.stall_after_s = after_s

    def disconnect(self):
        """Pull the cable: close the pty (the driver's port fails) and remove the symlink."""
        pty, thread = self._pty, self._serve_thread
        self._pty = self._serve_thread = None
        if pty is None:
            return
        pty.close()
        thread.join()
        pty.release()
        try:
            os.unlink(self.port)
        except FileNotFoundError:
            pass

    def reconnect(self):
        """Plug the cable back: a new pty behind the same symlink path."""
        if self._pty is not None:
            return
        self._reader.clear()
        self._pty = _Pty(self.port)
        self._serve_thread = threading.Thread(target=self._serve, args=(self._pty,),
                                              daemon=True, name='dxl-bus')
        self._serve_thread.start()

    # -- threads ---------------------------------------------------------------------------

    def _physics(self):
        period = 1.0 / self.physics_hz
        last = next_tick = time.monotonic()
        while self._running:
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_tick = time.monotonic()
            now = time.monotonic()
            with self.lock:
                for servo in self.servos:
                    servo.step(now - last, now)
            last = now

    def _serve(self, pty):
        while True:
            ready, _, _ = select.select([pty.master, pty.wake_r], [], [], 0.5)
            if pty.wake_r in ready:
                return
            if not ready:
                continue
            try:
                data = os.read(pty.master, 4096)
            except OSError:
                return
            arrived = time.monotonic()
            baud = _line_baud(pty.slave)
            for packet in self._reader.feed(data):
                self._transmit(pty, packet, arrived, baud)

    def _transmit(self, pty, packet, arrived, baud):
        byte_s = 10.0 / baud if baud else 0.0
        t = max(arrived, self._bus_free_at) + packet.size * byte_s
        with self.lock:
            self.instructions += 1
            replies = self._answer(packet, arrived, baud)
        for delay, data in replies:
            t += delay + len(data) * byte_s
            while time.monotonic() < t:
                time.sleep(max(0.0, t - time.monotonic()))
            view = memoryview(data)
            while view:
                view = view[os.write(pty.master, view):]
        self._bus_free_at = t

    # -- instructions ----------------------------------------------------------------------

    def _answer(self, packet, now, baud):
        """Apply one instruction packet; return the replies as (delay_s, bytes), in order."""
        hearing = [s for s in self.servos if not s.no_reply and now >= s.booting_until
                   and s.baud == baud and s.get('protocol_type') != 1]
        target = packet.servo_id
        addressed = sorted((s for s in hearing
                            if s.servo_id == target or target == p2.BROADCAST_ID),
                           key=lambda s: s.servo_id)
        silent = [s for s in hearing if s.get('secondary_id') == target and s.servo_id != target]
        if packet.crc_ok:
            for servo in hearing:
                servo.last_packet = now
        else:
            if target != p2.BROADCAST_ID:
                return [self._status(s, p2.ERR_CRC) for s in addressed
                        if s.get('status_return_level') == 2]
            return []
        handler = {
            p2.PING: self._ping, p2.READ: self._read, p2.WRITE: self._write,
            p2.REG_WRITE: self._reg_write, p2.ACTION: self._action,
            p2.FACTORY_RESET: self._factory_reset, p2.REBOOT: self._reboot,
            p2.CLEAR: self._clear, p2.SYNC_READ: self._sync_read,
            p2.FAST_SYNC_READ: self._sync_read, p2.SYNC_WRITE: self._sync_write,
            p2.BULK_READ: self._bulk_read, p2.FAST_BULK_READ: self._bulk_read,
            p2.BULK_WRITE: self._bulk_write,
        }.get(packet.instruction)
        if handler is None:
            return [self._status(s, p2.ERR_INSTRUCTION) for s in addressed
                    if target != p2.BROADCAST_ID and s.get('status_return_level') == 2]
        if packet.instruction in (p2.SYNC_READ, p2.FAST_SYNC_READ, p2.SYNC_WRITE,
                                  p2.BULK_READ, p2.FAST_BULK_READ, p2.BULK_WRITE):
            return handler(packet, hearing, now)
        replies = []
        for servo in addressed + silent:
            level = servo.get('status_return_level')  # the level the instruction met
            error, params = handler(servo, packet.params, now, target == p2.BROADCAST_ID)
            wanted = packet.instruction == p2.PING or \
                (packet.instruction == p2.READ and level >= 1) or level == 2
            if error is not None and servo not in silent and wanted and \
                    (target != p2.BROADCAST_ID or packet.instruction == p2.PING):
                replies.append(self._status(servo, error, params, packet.servo_id))
            if servo.after_status is not None:  # REBOOT / FACTORY RESET act after answering
                servo.after_status(now)
                servo.after_status = None
        return replies

    def _status(self, servo, error, params=b'', reply_id=None):
        """Return (delay, status packet) of `servo`; CRC corrupted while faults last."""
        reply_id = servo.servo_id if reply_id in (None, p2.BROADCAST_ID) else reply_id
        data = p2.encode_status(reply_id, servo.error_byte(error), params)
        if servo.crc_faults > 0:
            servo.crc_faults -= 1
            data = data[:-1] + bytes([data[-1] ^ 0xFF])
        return servo.return_delay_s, data

    # Per-servo handlers: (servo, params, now, broadcast) -> (error | None for no status, data)

    def _ping(self, servo, params, now, broadcast):
        return 0, p2.le_bytes(servo.get('model_number'), 2) + bytes(
            [servo.get('firmware_version')])

    def _read(self, servo, params, now, broadcast):
        if broadcast:
            return None, b''
        if len(params) != 4:
            return p2.ERR_DATA_LENGTH, b''
        return servo.read(p2.u16(params), p2.u16(params, 2), now)

    def _write(self, servo, params, now, broadcast):
        if len(params) < 3:
            return p2.ERR_DATA_LENGTH, b''
        address = p2.u16(params)
        error = servo.write(address, bytes(params[2:]), now)
        if not error:
            self._note_goals(now, address, len(params) - 2, [servo.servo_id])
        return error, b''

    def _reg_write(self, servo, params, now, broadcast):
        if len(params) < 3:
            return p2.ERR_DATA_LENGTH, b''
        error = servo.check_write(p2.u16(params), bytes(params[2:]))
        if not error:
            servo.registered = (p2.u16(params), bytes(params[2:]))
            servo.store('registered_instruction', 1)
        return error, b''

    def _action(self, servo, params, now, broadcast):
        if servo.registered is None:
            return p2.ERR_INSTRUCTION, b''
        address, data = servo.registered
        servo.registered = None
        servo.store('registered_instruction', 0)
        error = servo.write(address, data, now)
        if not error:
            self._note_goals(now, address, len(data), [servo.servo_id])
        return error, b''

    def _factory_reset(self, servo, params, now, broadcast):
        if len(params) != 1 or params[0] not in (0x01, 0x02, 0xFF):
            return p2.ERR_DATA_RANGE, b''
        if broadcast and params[0] == 0xFF:
            return None, b''  # the e-manual: Reset All is refused on the broadcast ID
        servo.after_status = lambda t: servo.factory_reset(params[0], t)
        return 0, b''

    def _reboot(self, servo, params, now, broadcast):
        servo.after_status = servo.reboot
        return 0, b''

    def _clear(self, servo, params, now, broadcast):
        if bytes(params) != b'\x01\x44\x58\x4c\x22':
            return p2.ERR_DATA_RANGE, b''
        if servo.get('moving'):
            return p2.ERR_RESULT_FAIL, b''
        servo.pos = float(round(servo.pos) % TICKS_PER_REV)
        servo.store('goal_position', round(servo.pos))
        servo.refresh(now)
        return 0, b''

    # Group handlers: (packet, hearing, now) -> replies

    def _sync_read(self, packet, hearing, now):
        params = packet.params
        if len(params) < 5:
            return []
        address, length = p2.u16(params), p2.u16(params, 2)
        requests = [(servo_id, address, length) for servo_id in params[4:]]
        return self._group_read(requests, hearing, now, packet.instruction == p2.FAST_SYNC_READ)

    def _bulk_read(self, packet, hearing, now):
        params = packet.params
        if len(params) % 5 or not params:
            return []
        requests = [(params[i], p2.u16(params, i + 1), p2.u16(params, i + 3))
                    for i in range(0, len(params), 5)]
        return self._group_read(requests, hearing, now, packet.instruction == p2.FAST_BULK_READ)

    def _group_read(self, requests, hearing, now, fast):
        answers = []
        for servo_id, address, length in requests:
            servo = next((s for s in hearing if s.servo_id == servo_id), None)
            if servo is None or servo.get('status_return_level') < 1:
                continue
            error, data = servo.read(address, length, now)
            answers.append((servo, error, data))
        if not fast:
            return [self._status(s, error, data) for s, error, data in answers]
        if not answers:
            return []
        segments = [(s.error_byte(error), s.servo_id, data) for s, error, data in answers]
        packet = p2.encode_fast_status(segments, [length for _, _, length in requests])
        corrupt = any(s.crc_faults > 0 for s, _, _ in answers)
        for s, _, _ in answers:
            s.crc_faults = max(0, s.crc_faults - 1)
        if corrupt:
            packet = packet[:-1] + bytes([packet[-1] ^ 0xFF])
        return [(answers[0][0].return_delay_s, packet)]

    def _sync_write(self, packet, hearing, now):
        params = packet.params
        if len(params) < 4:
            return []
        address, length = p2.u16(params), p2.u16(params, 2)
        took = []
        for i in range(4, len(params) - length, length + 1):
            for servo in hearing:
                if servo.servo_id == params[i] and \
                        not servo.write(address, bytes(params[i + 1:i + 1 + length]), now):
                    took.append(servo.servo_id)
        self._note_goals(now, address, length, took)
        return []

    def _bulk_write(self, packet, hearing, now):
        params, i = packet.params, 0
        took = []
        while i + 5 <= len(params):
            servo_id, address, length = params[i], p2.u16(params, i + 1), p2.u16(params, i + 3)
            for servo in hearing:
                if servo.servo_id == servo_id and \
                        not servo.write(address, bytes(params[i + 5:i + 5 + length]), now) \
                        and address <= GOAL_POSITION < address + length:
                    took.append(servo_id)
            i += 5 + length
        self._note_goals(now, GOAL_POSITION, 1, took)
        return []


def bus_servos(ids, model):
    """
    Return the (id, model name) pairs of a bus, checked: `ids` all of `model`, or per-ID models.

    `model` is one model name (then `ids` defaults to 1..13), or {id: model} / (id, model)
    pairs (then `ids`, when given, must list the same IDs).
    """
    if isinstance(model, str):
        servos = [(i, model) for i in (range(1, 14) if ids is None else ids)]
    else:
        try:
            pairs = model.items() if hasattr(model, 'items') else model
            servos = [(i, name) for i, name in pairs]
        except (TypeError, ValueError):
            raise GestureError('per-servo models must be {id: model} or (id, model) pairs') \
                from None
        if ids is not None and sorted(ids) != sorted(i for i, _ in servos):
            raise GestureError(f'servo IDs {format_ids(ids)} do not match the IDs that have a '
                               f'model ({format_ids(i for i, _ in servos)})')
    numbers = [i for i, _ in servos]
    if not servos or len(set(numbers)) != len(numbers) or not all(
            isinstance(i, int) and 0 <= i <= p2.MAX_ID for i in numbers):
        raise GestureError(f'servo IDs must be distinct and within 0..252, got {numbers}')
    for i, name in servos:
        if name not in MODELS:
            raise GestureError(f'unknown Dynamixel model {name!r} for ID {i} (emulated: '
                               f'{", ".join(MODELS)})')
    return sorted(servos)


def servos_of_joint_map(joint_map):
    """Return the (id, model) pairs of a joint map's Dynamixel joints (YAML path or robot name)."""
    loaded = load_joint_map(joint_map)
    servos = [(s.dynamixel.servo_id, s.dynamixel.model) for s in loaded.joints.values()
              if s.dynamixel is not None]
    if not servos:
        raise GestureError(f'{loaded.path}: no joint has a dynamixel binding')
    return bus_servos(None, servos)


def format_ids(ids):
    """Write IDs in the form parse_ids reads, with ranges: [1, 2, 3, 5] -> '1-3,5'."""
    runs = []
    for i in sorted(ids):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ','.join(str(a) if a == b else f'{a}-{b}' for a, b in runs)


def parse_ids(text):
    """Parse an ID list such as '1-13' or '1,2,5-7' into a sorted list of ints."""
    ids = set()
    try:
        for part in text.split(','):
            first, _, last = part.strip().partition('-')
            ids.update(range(int(first), int(last or first) + 1))
    except ValueError:
        raise GestureError(f'bad servo ID list {text!r}: use a form like 1-13 or 1,2,5-7')
    if not ids or min(ids) < 0 or max(ids) > p2.MAX_ID:
        raise GestureError(f'bad servo ID list {text!r}: IDs are 0..252')
    return sorted(ids)


class _JointMapServos(argparse.Action):
    """``--joint-map MAP``: shorthand for the IDs and per-ID models of that map's servos."""

    def __call__(self, parser, namespace, values, option_string=None):
        if namespace.ids != parser.get_default('ids'):
            raise argparse.ArgumentError(self, 'give either --ids or --joint-map')
        try:
            servos = servos_of_joint_map(values)
        except GestureError as e:
            raise argparse.ArgumentError(self, str(e)) from None
        namespace.joint_map = values
        namespace.ids = format_ids(i for i, _ in servos)
        namespace.model = dict(servos)


def add_emulator_arguments(parser):
    """Add the options of `gesture emulate dynamixel` to an argparse parser."""
    parser.add_argument('--ids', default='1-13', help='servo IDs, e.g. 1-13 or 1,2,5-7')
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--model', default='XM430-W350', choices=sorted(MODELS),
                       help='servo model of every ID (default XM430-W350)')
    which.add_argument('--joint-map', action=_JointMapServos, metavar='MAP',
                       help='the bus of a joint map (bundled robot name such as social_robot, '
                            'or a YAML path): the IDs and models of its servos, instead of '
                            '--ids and --model')
    parser.add_argument('--baud', type=int, default=1_000_000,
                        help='baud rate the servos are set to (default 1000000)')
    parser.add_argument('--link', default=None,
                        help='path of the port symlink (default /tmp/gesture_dxl_...)')
    return parser


class EmulatorProcess:
    """
    The emulator in a child process (as `gesture emulate dynamixel` runs it).

    A separate process keeps the emulator's threads off the driver's interpreter lock, which is
    what timing measurements need. `port` is the path to open; close() stops the child.
    """

    def __init__(self, ids='1-13', model='XM430-W350', baud_rate=1_000_000, timeout_s=20.0,
                 joint_map=None):
        """Start the child and wait until it prints its port path; `joint_map`: its bus."""
        env = dict(os.environ)
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(share.PACKAGE_PARENT),
                                                          env.get('PYTHONPATH')]))
        code = ('import sys; from gesture_node.drivers.emulate import main; '
                "sys.exit(main(['dynamixel', *sys.argv[1:]]))")
        servos = ['--joint-map', str(joint_map)] if joint_map is not None else [
            '--ids', str(ids), '--model', model]
        self.process = subprocess.Popen(
            [sys.executable, '-c', code, *servos, '--baud', str(baud_rate)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
        ready, _, _ = select.select([self.process.stdout], [], [], timeout_s)
        line = self.process.stdout.readline().strip() if ready else ''
        if not line:
            self.process.kill()
            err = self.process.stderr.read().strip().splitlines()
            raise GestureError('the Dynamixel emulator process did not start: '
                               + (err[-1] if err else 'no output'))
        self.port = line

    def __enter__(self):
        """Return self."""
        return self

    def __exit__(self, *exc):
        """Stop the child."""
        self.close()

    def close(self):
        """Stop the child with Ctrl-C (SIGINT), as a user would."""
        if self.process.poll() is None:
            self.process.send_signal(2)
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process.stdout.close()
        self.process.stderr.close()
