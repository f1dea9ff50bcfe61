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
Protocol 1.0 Dynamixels or Feetech servos on a bus on a pseudo-terminal.

AX-12A, AX-18A, MX-28/64/106 or STS3215, STS3032, SCS0009, as DynamixelBusEmulator is for
Protocol 2.0. A driver opens the symlink ``port`` as it would open /dev/ttyUSB0. One thread
reads instruction packets from the master end and answers as each servo would, byte for
byte, at the line speed (10 bits per byte) after each servo's Return Delay Time; another runs
the motion at 250 Hz.
A servo set to another baud rate (more than 3 % off) hears noise and stays silent.

Per family (sources: small_servo_tables):

* Dynamixel 1.0: PING, READ, WRITE, REG WRITE, ACTION, RESET (factory reset), SYNC WRITE;
  BULK READ on MX only, where each servo answers after the status packet of the one before it
  in the list (e-Manual, Protocol 1.0, Bulk Read), so a servo that stays silent also silences
  the ones after it. Status Return Level 0 (PING only), 1 (READ, BULK READ), 2 (all); a bad
  checksum is answered with the Checksum Error bit; an unknown instruction with the
  Instruction Error bit; the broadcast ID gets no status packet.
* Feetech: PING (answered on the broadcast ID too), READ, WRITE, REG WRITE, ACTION, SYNC
  WRITE, REBOOT; SYNC READ on STS only, answered in the order of the IDs in the packet, each
  after the one before it (as BULK READ: the wiki does not say what a missing servo does, this
  is the strict reading). Response status level 0 answers READ and PING only, 1 everything;
  a bad checksum gets no answer.

Faults on demand: set_no_reply (cut off), die (the next status packet stops halfway, then
silence: a servo whose supply fails), corrupt_checksum, overload (the shaft blocked: Overload
after `after_s`), set_voltage (Input Voltage error outside its limits), disconnect/reconnect
(the cable). ``goal_writes`` records every instruction that set Goal Position, as (arrival on
time.monotonic(), IDs), for the benchmarks.

Not emulated: wheel mode and multi-turn (the table accepts them; the shaft stays in joint
mode), compliance and PID (the shaft tracks its trapezoid exactly), MX torque control mode,
Feetech step/PWM modes, position calibration (0x0B) and parameter backup/recovery.
"""

import time

from gesture_node.drivers.emulators import protocol1 as p1
from gesture_node.drivers.emulators.pty_bus import PtyBus
from gesture_node.drivers.emulators.small_servo import SmallServo
from gesture_node.drivers.emulators.small_servo_tables import dxl1_baud
from gesture_node.drivers.emulators.small_servo_tables import FEETECH_BAUDS
from gesture_node.drivers.emulators.small_servo_tables import MODELS
from gesture_node.errors import GestureError

BAUD_TOLERANCE = 0.03     # UART tolerance (e-Manual: "less than 3 % ... will not affect")
GOAL_RECORD = 200_000


def baud_value(model, baud_rate):
    """Return the Baud Rate value that sets `model` to `baud_rate` (GestureError if none)."""
    for value in model.baud_values:
        speed = FEETECH_BAUDS[value] if model.family == 'feetech' else dxl1_baud(value, model)
        if abs(speed - baud_rate) <= BAUD_TOLERANCE * baud_rate:
            return value
    raise GestureError(f'the {model.name} cannot run at {baud_rate} baud')


def bus_servos(ids, model):
    """Return sorted (id, model name) pairs: `ids` all of `model`, or {id: model} / pairs."""
    if isinstance(model, str):
        servos = [(i, model) for i in (range(1, 8) if ids is None else ids)]
    else:
        pairs = model.items() if hasattr(model, 'items') else model
        servos = [(int(i), name) for i, name in pairs]
    numbers = [i for i, _ in servos]
    in_range = all(0 <= i <= 253 for i in numbers)
    if not servos or len(set(numbers)) != len(numbers) or not in_range:
        raise GestureError(f'servo IDs must be distinct and within 0..253, got {numbers}')
    for i, name in servos:
        if name not in MODELS:
            raise GestureError(f'unknown model {name!r} for ID {i} (emulated: '
                               f'{", ".join(MODELS)})')
    families = {MODELS[name].family for _, name in servos}
    if len(families) > 1:
        raise GestureError('one bus speaks one protocol: Dynamixel 1.0 and Feetech servos '
                           'cannot share it')
    return sorted(servos)


class SmallServoBusEmulator(PtyBus):
    """
    Protocol 1.0 Dynamixels or Feetech servos on a pty; `port` is the path a driver opens.

    Use as a context manager, or start() and close().
    """

    def __init__(self, ids=None, model='AX-12A', baud_rate=1_000_000, link=None,
                 physics_hz=250.0, voltage_v=None, ambient_c=25.0, position=None,
                 goal_record=GOAL_RECORD):
        """Set up servos `ids` (default 1..7) of `model` (or {id: model}) at `baud_rate`."""
        servos = bus_servos(ids, model)
        now = time.monotonic()
        emulated = [SmallServo(MODELS[name], i, baud_value(MODELS[name], baud_rate), voltage_v,
                               ambient_c, position, now) for i, name in servos]
        self.family = emulated[0].model.family
        super().__init__(emulated, self.family, p1.PacketReader(),
                         emulated[0].fields['goal_position'].address, link, physics_hz,
                         goal_record)

    # -- faults ----------------------------------------------------------------------------

    def set_no_reply(self, servo_id, on=True):
        """Cut servo `servo_id` off the bus (it neither hears nor answers) or restore it."""
        with self.lock:
            servo = self.servo(servo_id)
            servo.no_reply, servo.dying = bool(on), False

    def die(self, servo_id):
        """Kill the servo's supply: its next status packet stops halfway, then silence."""
        with self.lock:
            self.servo(servo_id).dying = True

    def corrupt_checksum(self, servo_id, count=1):
        """Send the next `count` status packets of `servo_id` with a wrong checksum."""
        with self.lock:
            self.servo(servo_id).checksum_faults += int(count)

    def overload(self, servo_id, after_s=0.2, on=True):
        """Block the shaft (Overload error after `after_s`), or free it again."""
        with self.lock:
            servo = self.servo(servo_id)
            servo.stall_since = time.monotonic() if on else None
            servo.stall_after_s = after_s

    def set_voltage(self, servo_id, volts):
        """Supply servo `servo_id` with `volts` (outside its limits: Input Voltage error)."""
        with self.lock:
            servo = self.servo(servo_id)
            servo.voltage_v = float(volts)
            servo.check_health()
            servo.refresh()

    # -- instructions ----------------------------------------------------------------------

    def _hearing(self, now, baud):
        return [s for s in self.servos if not s.no_reply and now >= s.booting_until
                and baud and abs(s.baud - baud) <= BAUD_TOLERANCE * baud]

    def _status(self, servo, extra=0, params=b''):
        """Return (delay, status packet) of `servo`, with its injected faults applied."""
        data = p1.encode(servo.servo_id, servo.error_byte(extra), params)
        if servo.checksum_faults > 0:
            servo.checksum_faults -= 1
            data = data[:-1] + bytes([data[-1] ^ 0xFF])
        if servo.dying:
            servo.dying, servo.no_reply = False, True
            data = data[:len(data) // 2]
        return servo.return_delay_s, data

    def _answer(self, packet, now, baud):
        """Apply one instruction packet; return the replies as (delay_s, bytes), in order."""
        hearing = self._hearing(now, baud)
        target = packet.servo_id
        broadcast = target == p1.BROADCAST_ID
        addressed = [s for s in hearing if s.servo_id == target or broadcast]
        feetech = self.family == 'feetech'
        if not packet.checksum_ok:
            if feetech or broadcast:
                return []
            return [self._status(s, p1.ERR_CHECKSUM) for s in addressed if s.status_level == 2]
        ins = packet.instruction
        if ins == p1.SYNC_WRITE:
            return self._sync_write(packet, hearing, now)
        if ins == p1.BULK_READ:
            return self._bulk_read(packet, hearing, now)
        if ins == p1.SYNC_READ:
            return self._sync_read(packet, hearing, now)
        handler = {p1.PING: self._ping, p1.READ: self._read, p1.WRITE: self._write,
                   p1.REG_WRITE: self._reg_write, p1.ACTION: self._action}.get(ins)
        if ins == p1.RESET and not feetech:
            handler = self._reset
        if ins == p1.REBOOT and feetech:
            handler = self._reboot
        replies = []
        for servo in addressed:
            level = servo.status_level
            if handler is None:
                if not feetech and not broadcast and level == 2:
                    replies.append(self._status(servo, p1.ERR_INSTRUCTION))
                continue
            extra, params = handler(servo, packet.params, now)
            if feetech:
                wanted = ins in (p1.PING, p1.READ) or level >= 1
                wanted = wanted and (not broadcast or ins == p1.PING)
            else:
                wanted = not broadcast and (ins == p1.PING or (ins == p1.READ and level >= 1)
                                            or level == 2)
            if extra is not None and wanted:
                replies.append(self._status(servo, extra, params))
            if servo.after_status is not None:
                servo.after_status(now)
                servo.after_status = None
        return replies

    # Per-servo handlers: (servo, params, now) -> (extra error bits | None, reply params)

    def _ping(self, servo, params, now):
        return 0, b''

    def _read(self, servo, params, now):
        if len(params) != 2:
            return (None if servo.feetech else p1.ERR_RANGE), b''
        extra, data = servo.read(params[0], params[1])
        return extra, data

    def _write(self, servo, params, now):
        if len(params) < 2:
            return (0 if servo.feetech else p1.ERR_RANGE), b''
        extra = servo.write(params[0], bytes(params[1:]), now)
        if not extra:
            self._note_goals(now, params[0], len(params) - 1, [servo.servo_id])
        return extra, b''

    def _reg_write(self, servo, params, now):
        if len(params) < 2:
            return (0 if servo.feetech else p1.ERR_RANGE), b''
        extra = servo.write(params[0], bytes(params[1:]), now, apply=False)
        if not extra:
            servo.registered = (params[0], bytes(params[1:]))
            servo.store('async_write_flag' if servo.feetech else 'registered', 1)
        return extra, b''

    def _action(self, servo, params, now):
        if servo.registered is None:
            return (0 if servo.feetech else p1.ERR_INSTRUCTION), b''
        address, data = servo.registered
        servo.registered = None
        servo.store('async_write_flag' if servo.feetech else 'registered', 0)
        extra = servo.write(address, data, now)
        if not extra:
            self._note_goals(now, address, len(data), [servo.servo_id])
        return extra, b''

    def _reset(self, servo, params, now):
        servo.after_status = servo.factory_reset
        return 0, b''

    def _reboot(self, servo, params, now):
        servo.after_status = servo.reboot
        return 0, b''

    # Group instructions: (packet, hearing, now) -> replies

    def _sync_write(self, packet, hearing, now):
        params = packet.params
        if len(params) < 2 or packet.servo_id != p1.BROADCAST_ID:
            return []
        address, length = params[0], params[1]
        took = []
        for i in range(2, len(params) - length, length + 1):
            for servo in hearing:
                if servo.servo_id == params[i] and \
                        not servo.write(address, bytes(params[i + 1:i + 1 + length]), now):
                    took.append(servo.servo_id)
        self._note_goals(now, address, length, took)
        return []

    def _chain(self, requests, hearing, instruction):
        """Answer (id, address, length) requests in order, each after the one before."""
        replies = []
        for k, (servo_id, address, length) in enumerate(requests):
            servo = next((s for s in hearing if s.servo_id == servo_id), None)
            if servo is None or servo.status_level < 1 and instruction == p1.BULK_READ:
                break                        # the next one waits for a packet that never comes
            supports = servo.model.bulk_read if instruction == p1.BULK_READ else \
                servo.model.sync_read
            if not supports:
                break
            extra, data = servo.read(address, length)
            delay, packet = self._status(servo, extra, data)
            replies.append((delay if k == 0 else 0.0, packet))
            if len(packet) < 6 + len(data):
                break                        # it died in the middle of its packet
        return replies

    def _bulk_read(self, packet, hearing, now):
        params = packet.params
        if packet.servo_id != p1.BROADCAST_ID or len(params) < 4 or (len(params) - 1) % 3:
            return []
        requests, seen = [], set()
        for i in range(1, len(params), 3):
            length, servo_id, address = params[i], params[i + 1], params[i + 2]
            if servo_id not in seen:           # "only the first designated parameter"
                seen.add(servo_id)
                requests.append((servo_id, address, length))
        return self._chain(requests, hearing, p1.BULK_READ)

    def _sync_read(self, packet, hearing, now):
        params = packet.params
        if packet.servo_id != p1.BROADCAST_ID or len(params) < 3:
            return []
        address, length = params[0], params[1]
        return self._chain([(i, address, length) for i in params[2:]], hearing, p1.SYNC_READ)


def servos_of_joint_map(joint_map, family):
    """Return the (id, model) pairs of a joint map's `family` joints (path or robot name)."""
    from gesture_node.robot.joint_map import load_joint_map
    loaded = load_joint_map(joint_map)
    servos = []
    for s in loaded.joints.values():
        if family == 'feetech' and s.feetech is not None:
            servos.append((s.feetech.servo_id, s.feetech.model))
        if family == 'dynamixel1' and s.dynamixel is not None and s.dynamixel.protocol == 1:
            servos.append((s.dynamixel.servo_id, s.dynamixel.model))
    if not servos:
        raise GestureError(f'{loaded.path}: no joint has a {family} binding')
    return bus_servos(None, servos)
