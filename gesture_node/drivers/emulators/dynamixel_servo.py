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

"""One emulated X-series servo: control table, motion profile, current, temperature, errors."""

import math
import struct
import time

from gesture_node.drivers.emulators import protocol2 as p2
from gesture_node.drivers.emulators.dynamixel_tables import _FORMATS
from gesture_node.drivers.emulators.dynamixel_tables import _sign
from gesture_node.drivers.emulators.dynamixel_tables import ACCELERATION_UNIT_TICKS
from gesture_node.drivers.emulators.dynamixel_tables import BAUD_RATES
from gesture_node.drivers.emulators.dynamixel_tables import BOOT_S
from gesture_node.drivers.emulators.dynamixel_tables import EEPROM_END
from gesture_node.drivers.emulators.dynamixel_tables import ERROR_INPUT_VOLTAGE
from gesture_node.drivers.emulators.dynamixel_tables import ERROR_OVERHEATING
from gesture_node.drivers.emulators.dynamixel_tables import ERROR_OVERLOAD
from gesture_node.drivers.emulators.dynamixel_tables import FRICTION_CURRENT_A
from gesture_node.drivers.emulators.dynamixel_tables import HEATING_C_PER_A2_S
from gesture_node.drivers.emulators.dynamixel_tables import HOLD_CURRENT_A
from gesture_node.drivers.emulators.dynamixel_tables import INERTIA_CURRENT_A_PER_RAD_S2
from gesture_node.drivers.emulators.dynamixel_tables import THERMAL_TAU_S
from gesture_node.drivers.emulators.dynamixel_tables import TICKS_PER_REV
from gesture_node.drivers.emulators.dynamixel_tables import VELOCITY_UNIT_TICKS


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
