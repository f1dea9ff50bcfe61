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

"""Dynamixel X-series control tables and servo models (ROBOTIS e-manual), for the emulator."""

from dataclasses import dataclass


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
