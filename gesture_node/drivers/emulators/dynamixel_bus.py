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

import time

from gesture_node.drivers.emulators import protocol2 as p2
from gesture_node.drivers.emulators.dynamixel_process import bus_servos
from gesture_node.drivers.emulators.dynamixel_servo import EmulatedServo
from gesture_node.drivers.emulators.dynamixel_tables import BAUD_INDEX
from gesture_node.drivers.emulators.dynamixel_tables import BAUD_RATES
from gesture_node.drivers.emulators.dynamixel_tables import GOAL_POSITION
from gesture_node.drivers.emulators.dynamixel_tables import GOAL_RECORD
from gesture_node.drivers.emulators.dynamixel_tables import MODELS
from gesture_node.drivers.emulators.dynamixel_tables import TICKS_PER_REV
from gesture_node.drivers.emulators.pty_bus import PtyBus
from gesture_node.errors import GestureError


class DynamixelBusEmulator(PtyBus):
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
        super().__init__([EmulatedServo(MODELS[name], i, BAUD_INDEX[baud_rate], voltage_v,
                                        ambient_c, position) for i, name in servos],
                         'dxl', p2.PacketReader(), GOAL_POSITION, link, physics_hz, goal_record)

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
