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
Dynamixel Protocol 1.0 and Feetech STS/SCS driver cores, no ROS: the DynamixelBus interface.

Protocol1Bus speaks through dynamixel_sdk's PacketHandler(1.0), FeetechBus through scservo_sdk
(feetech-servo-sdk), both as they are; the port is dynamixel.py's _BusPort (exclusive lock,
1 ms read waits). Each cycle writes every goal in one SYNC WRITE and reads Present Position ..
Present Temperature (Feetech: .. Moving, and Present current on STS) of every live servo in as
few transactions as the servos allow: one BULK READ of the MX servos (Protocol 1.0 has no SYNC
READ; dynamixel_sdk 4.1's GroupBulkRead cannot send a 1.0 BULK READ, so the packet handler's
bulkReadTx and readRx are called directly), one SYNC READ of the STS servos, and one READ per
AX or SCS servo. The status byte of every reply carries the servo's faults (Dynamixel: input
voltage, overheating, overload; Feetech: Servo status), so no extra read is needed for them.

A servo that stops answering is found when its read fails: the rest of the group is read one
by one this cycle (a BULK or SYNC READ chain stops at a silent servo), it is marked stale, left
out of the group and pinged every `probe_interval_s` until it answers, when its profile and
torque are restored; the others keep their timing. ``cycle_estimate`` computes the time one
cycle takes on the wire for N servos at the baud rate (bytes at 10 bits each, return delays,
the USB latency timer and the host's turnaround per read transaction) and so the rate the bus
can hold; DynamixelDriver refuses a configured rate above it.

Positions: ``ServoJoint`` (servo_models): tick = center + (offset + direction * joint) /
rad_per_tick, center the middle of the model's range.
"""

import copy
import time

import dynamixel_sdk
import scservo_sdk

from gesture_node.drivers.dynamixel import _BusPort
from gesture_node.drivers.dynamixel_table import BusState
from gesture_node.drivers.dynamixel_table import PING_TRIES
from gesture_node.drivers.serial_bus import SerialServoBus
from gesture_node.errors import GestureError
from gesture_node.robot.servo_models import error_text
from gesture_node.robot.servo_models import FEETECH
from gesture_node.robot.servo_models import model_name
from gesture_node.robot.servo_models import MODELS
from gesture_node.robot.servo_models import PHASE_SPEED_UNIT_STEPS
from gesture_node.robot.servo_models import PROTOCOL1
from gesture_node.robot.servo_models import RPM
from gesture_node.robot.servo_models import STS_FAMILY_BYTE

HOST_TURNAROUND_S = 0.0005     # per read transaction: the host's side (syscalls, Python)
CYCLE_OVERHEAD_S = 0.001       # per cycle: decoding, the follower, joint_states (measured)
STATUS_BYTES = 6               # FF FF ID LEN ERR CHK around the data of a status packet


def _u16(data, i, big=False):
    return (data[i] << 8 | data[i + 1]) if big else (data[i] | data[i + 1] << 8)


def _signed(raw, bit):
    magnitude = raw & ((1 << bit) - 1)
    return -magnitude if raw & (1 << bit) else magnitude


def _word(value, big=False):
    value = int(value) & 0xFFFF
    return [value >> 8, value & 0xFF] if big else [value & 0xFF, value >> 8]


class _FeetechPort(_BusPort):
    """_BusPort with scservo_sdk's list of baud rates (128000, 250000 and others)."""

    def getCFlagBaud(self, baudrate):  # noqa: N802 (the SDK's name)
        return scservo_sdk.PortHandler.getCFlagBaud(self, baudrate)


class SmallServoBus(SerialServoBus):
    """The servos of one family on one serial port: open, torque, goals, state, reconnect."""

    family = None               # servo_models.Family
    port_class = _BusPort

    def __init__(self, port, baud_rate, joints, profile_velocity_rad_s=3.0,
                 profile_acceleration_rad_s2=20.0, return_delay_us=0, latency_timer_ms=16.0,
                 probe_interval_s=1.0, source=None):
        """
        Describe the bus; nothing is opened until connect().

        ``joints``: ServoJoint of this family; ``source``: the joint map's path, named in
        errors. ``return_delay_us`` is written to servos whose Return Delay Time differs (None
        leaves it alone).
        """
        self._init_bus(port, baud_rate, joints, return_delay_us, latency_timer_ms,
                       probe_interval_s)
        self.source = source
        self.profile_velocity = float(profile_velocity_rad_s)
        self.profile_acceleration = float(profile_acceleration_rad_s2)
        self._check_joints()
        self._index_joints()
        self.speed_units = {}           # Feetech: rad/s per speed unit (Phase bit 2)
        self.ph = self._packet_handler()
        sdk = dynamixel_sdk if self.family is PROTOCOL1 else scservo_sdk
        self.ok, self.timeout = sdk.COMM_SUCCESS, sdk.COMM_RX_TIMEOUT

    @property
    def bus_name(self):
        """Return the family's name, for messages ('the Protocol 1.0 bus on ...')."""
        return self.family.name

    def _packet_handler(self):
        raise NotImplementedError

    def where(self, joint):
        """Return 'joint NAME (ID n, MODEL, FILE)' for messages."""
        source = f', {self.source}' if self.source else ''
        return f'joint {joint.name} (ID {joint.servo_id}, {joint.model}{source})'

    def _check_joints(self):
        if not self.joints:
            raise GestureError(f'a {self.family.name} bus needs at least one joint')
        names, ids = [j.name for j in self.joints], [j.servo_id for j in self.joints]
        if len(set(names)) != len(names) or len(set(ids)) != len(ids):
            raise GestureError(f'joint names and servo IDs must be unique on {self.port_name}')
        probe = self.port_class(self.port_name, self.latency_timer_ms)
        for j in self.joints:
            if j.model not in MODELS or MODELS[j.model].family is not self.family:
                raise GestureError(f'{self.where(j)}: not a {self.family.name} model')
            if not 0 <= j.servo_id <= self.family.max_id:
                raise GestureError(f'{self.where(j)}: ID outside 0..{self.family.max_id}')
            if not j.min_rad < j.max_rad:
                raise GestureError(f'{self.where(j)}: min_rad must be below max_rad')
            low, high = j.tick_range()
            if low < 0 or high >= j.spec.ticks:
                raise GestureError(f'{self.where(j)}: limits [{j.min_rad:.3f}, '
                                   f'{j.max_rad:.3f}] rad are ticks [{low}, {high}], outside '
                                   f'the model range 0..{j.spec.ticks - 1}')
            if not j.spec.supports_baud(self.baud_rate):
                raise GestureError(f'{self.where(j)}: the {j.model} cannot run at '
                                   f'{self.baud_rate} baud')
            if probe.getCFlagBaud(self.baud_rate) <= 0:
                raise GestureError(f'{self.where(j)}: baud rate {self.baud_rate} is not one '
                                   f'{self.family.sdk} can set')
            speed = self.profile_velocity / j.spec.speed_unit_rad_s
            if self.family is PROTOCOL1 and speed > j.spec.speed_max:
                raise GestureError(f'{self.where(j)}: profile velocity '
                                   f'{self.profile_velocity:.2f} rad/s exceeds the '
                                   f'{j.model} maximum '
                                   f'{j.spec.speed_max * j.spec.speed_unit_rad_s:.2f} rad/s')

    # -- port ------------------------------------------------------------------------------

    def _open_port(self):
        self._setup_port(self.port_class(self.port_name, self.latency_timer_ms))

    def _drain(self):
        """After a failed read, wait until the bus is quiet (3 ms), then drop what arrived."""
        def drain(port):
            quiet, deadline = 0, time.monotonic() + 0.05
            while quiet < 3 and time.monotonic() < deadline:
                quiet = 0 if port.ser.read(4096) else quiet + 1
            port.ser.reset_input_buffer()
        self._io(drain)

    def _read(self, servo_id, address, length):
        """READ: (data, result, error); a short reply is a corrupt one."""
        data, result, error = self._io(self.ph.readTxRx, servo_id, address, length)
        if result == self.ok and len(data) != length:
            return data, self._corrupt, error
        return data, result, error

    @property
    def _corrupt(self):
        return dynamixel_sdk.COMM_RX_CORRUPT if self.family is PROTOCOL1 else \
            scservo_sdk.COMM_RX_CORRUPT

    def _explain(self, result, error=0):
        if result != self.ok:
            return self.ph.getTxRxResult(result).replace('[TxRxResult] ', '').rstrip('!')
        return f'servo error: {error_text(self.family.name, error)}'

    def _sync_write(self, address, length, items):
        """SYNC WRITE {id: bytes} at `address` (nothing sent when `items` is empty)."""
        if not items:
            return
        sdk = dynamixel_sdk if self.family is PROTOCOL1 else scservo_sdk
        group = sdk.GroupSyncWrite(self.port, self.ph, address, length)
        for servo_id, data in items.items():
            group.addParam(servo_id, list(data))
        result = self._io(lambda _port: group.txPacket())
        if result != self.ok:
            raise GestureError(f'serial port {self.port_name}: cannot send '
                               f'({self._explain(result)})')

    def _write_byte(self, joint, address, value, what):
        """WRITE one byte and make sure it took (read back where no status packet comes)."""
        if self.status_levels.get(joint.servo_id, 2) >= self._level_all:
            result, error = self._io(self.ph.write1ByteTxRx, joint.servo_id, address, value)
            bad = result != self.ok or error & ~self.family.reported_bits
        else:
            result = self._io(self.ph.write1ByteTxOnly, joint.servo_id, address, value)
            error = 0
            back, result, error = self._read(joint.servo_id, address, 1)
            bad = result != self.ok or back[0] != value
        if bad:
            raise GestureError(f'{self.where(joint)}: cannot set {what}: '
                               f'{self._explain(result, error)}')

    # -- open / close ----------------------------------------------------------------------

    def connect(self):
        """Open the port, find every servo, check models and limits, write the profile."""
        self._close_port()
        self._open_port()
        try:
            answered = self._ping_all()
            missing = [j for j in self.joints if j.servo_id not in answered]
            if len(missing) == len(self.joints):
                raise GestureError(
                    f'no servo answered on {self.port_name} at {self.baud_rate} baud (IDs '
                    f'{", ".join(str(j.servo_id) for j in self.joints)}): check the baud rate, '
                    f'power and wiring')
            if missing:
                raise GestureError(
                    f'{", ".join(self.where(j) for j in missing)} did not answer on '
                    f'{self.port_name} at {self.baud_rate} baud')
            torque = [self._check_servo(j) for j in self.joints]
            self._write_profile(self.joints)
            self.torque_enabled = all(torque)
        except GestureError:
            try:
                self.torque(False)
            except GestureError:
                pass
            self._close_port()
            raise

    def _ping_all(self):
        answered = set()
        for j in self.joints:
            for _ in range(PING_TRIES):
                if self._ping(j.servo_id):
                    answered.add(j.servo_id)
                    break
                self._drain()
        return answered

    def _ping(self, servo_id):
        """PING only (the SDKs' ping also reads the model number, in their byte order)."""
        packet = [0xFF, 0xFF, servo_id, 2, 1, 0]
        _, result, _ = self._io(self.ph.txRxPacket, packet)
        return result == self.ok

    def _model_number(self, joint):
        address, size = self.family.addresses['model_number']
        data, result, error = self._read(joint.servo_id, address, size)
        if result != self.ok:
            raise GestureError(f'{self.where(joint)} answers PING but not READ '
                               f'({self._explain(result, error)}): is its status return '
                               f'level 0?')
        return _u16(data, 0, joint.spec.big_endian)

    def _check_model(self, joint):
        number = self._model_number(joint)
        expected = joint.spec.number
        if expected is None:
            if number & 0xFF != STS_FAMILY_BYTE:
                raise GestureError(f'{self.where(joint)} is a '
                                   f'{model_name(self.family.name, number)}, the config says '
                                   f'{joint.model}; torque stays off')
            self.warnings.append(f'{self.where(joint)}: model number {number} accepted as a '
                                 f'{joint.model} (its number is not published)')
        elif number != expected:
            swapped = ((number & 0xFF) << 8) | (number >> 8)   # read in the other byte order
            found = model_name(self.family.name, number)
            if found not in MODELS and model_name(self.family.name, swapped) in MODELS:
                found = model_name(self.family.name, swapped)
            raise GestureError(f'{self.where(joint)} is a {found}, the config says '
                               f'{joint.model}; torque stays off')

    def _write_profile(self, joints):
        raise NotImplementedError

    # -- commands --------------------------------------------------------------------------

    def torque(self, on):
        """Enable or disable torque on every servo (one SYNC WRITE)."""
        self._require_open()
        address, _ = self.family.addresses['torque_enable']
        self._sync_write(address, 1, {j.servo_id: [1 if on else 0] for j in self.joints})
        self.torque_enabled = bool(on)

    def _goal_bytes(self, joint, ticks):
        return _word(ticks, joint.spec.big_endian)

    def write_goals(self, goals):
        """Send goal angles {joint name: rad} in one SYNC WRITE; clamps to the joint limits."""
        self._require_open()
        items = {}
        for name, rad in goals.items():
            joint, rad = self._goal(name, rad)
            items[joint.servo_id] = self._goal_bytes(joint, joint.to_ticks(rad))
        address, _ = self.family.addresses['goal_position']
        self._sync_write(address, 2, items)

    # -- state -----------------------------------------------------------------------------

    def _group_ids(self, live):
        """Return the IDs of `live` servos read by the group instruction (the others singly)."""
        raise NotImplementedError

    def _group_read(self, ids, address, length):
        raise NotImplementedError

    def read_state(self):
        """Read every live servo; return a BusState with per-joint states and per-ID errors."""
        self._require_open()
        now = time.monotonic()
        errors = {}
        address, _ = self.family.state
        live = [j for j in self.joints if not self.health[j.servo_id].stale]
        group = self._group_ids(live)
        replies, failed = {}, []
        if group:
            replies, failed, failure = self._group_read(group, address, group_length(self, live))
            if failed:
                if failure != self.timeout:
                    self.health[failed[0]].corrupt += 1
                    errors[failed[0]] = f'group read: {self._explain(failure)}'
                self._drain()
        singles = [j.servo_id for j in live if j.servo_id not in group] + failed
        for servo_id in singles:
            if self.stopping.is_set():
                break
            joint = next(j for j in self.joints if j.servo_id == servo_id)
            replies[servo_id] = self._read(servo_id, address, joint.spec.state_length)
            if replies[servo_id][1] != self.ok:
                self._drain()
        for j in self.joints:
            health, state = self.health[j.servo_id], self.states[j.name]
            if self.stopping.is_set() and (health.stale or j.servo_id not in replies):
                continue
            if health.stale:
                self._probe(j, now, errors)
                continue
            data, result, error = replies[j.servo_id]
            if result == self.ok and len(data) >= j.spec.state_length:
                self._decode(j, data, now)
                health.missed = state.missed = 0
                bits = (error | self._status_bits(j, data)) & self.family.reported_bits
                health.hardware_error = state.hardware_error = bits
                if bits:
                    errors[j.servo_id] = f'hardware error: {error_text(self.family.name, bits)}'
                continue
            health.missed += 1
            state.missed = health.missed
            if result == self.timeout:
                health.timeouts += 1
                health.last_error = 'no reply'
            else:
                health.corrupt += 1
                health.last_error = self._explain(result, error)
            if result == self.timeout or health.missed >= 3:
                health.stale = state.stale = True
                health.last_probe = now
            errors[j.servo_id] = f'{health.last_error} ({health.missed} in a row)'
        return BusState({name: copy.copy(s) for name, s in self.states.items()}, errors, now)

    def _status_bits(self, joint, data):
        return 0

    def _probe(self, joint, now, errors):
        health, state = self.health[joint.servo_id], self.states[joint.name]
        health.missed += 1
        state.missed = health.missed
        errors[joint.servo_id] = f'stale: {health.last_error} ({health.missed} in a row)'
        if now - health.last_probe < self.probe_interval_s:
            return
        health.last_probe = now
        if self._ping(joint.servo_id):
            health.stale = state.stale = False
            self._restore([joint])
        else:
            self._drain()

    def _restore(self, joints):
        """Bring servos that were away back: profile and (if it was on) torque."""
        for j in joints:
            address, _ = self.family.addresses['status_return_level']
            data, result, _ = self._read(j.servo_id, address, 1)
            if result == self.ok:
                self.status_levels[j.servo_id] = data[0]
        self._write_profile(joints)
        if self.torque_enabled:
            address, _ = self.family.addresses['torque_enable']
            self._sync_write(address, 1, {j.servo_id: [1] for j in joints})

    # -- recovery --------------------------------------------------------------------------

    def reconnect(self):
        """Re-open the port, re-ping, restore profile and (if it was on) torque."""
        self._close_port()
        self._open_port()
        answered = self._ping_all()
        live = self._mark_answered(answered)
        if live:
            self._restore(live)
        return sorted(answered)

    def _hardware_error_text(self, bits):
        return error_text(self.family.name, bits)

    # -- timing ----------------------------------------------------------------------------

    def cycle_estimate(self, joints=None):
        """
        Return the wire time of one cycle for `joints` (default all) and the rate it allows.

        A dict: seconds, rate_hz, bytes (both directions), reads (read transactions), and
        a one-line ``text``. Each read transaction adds the USB latency timer and
        HOST_TURNAROUND_S, each status packet its servo's Return Delay Time.
        """
        joints = self.joints if joints is None else list(joints)
        n = len(joints)
        goal = 4 + 4 + 3 * n                  # SYNC WRITE: FF FF FE LEN INS ADDR L .. CHK
        group = self._group_ids(joints)
        length = group_length(self, joints)
        reads, sent, received = 0, goal, 0
        if group:
            reads += 1
            sent += self._group_packet_bytes(len(group))
            received += len(group) * (STATUS_BYTES + length)
        singles = [j for j in joints if j.servo_id not in group]
        reads += len(singles)
        sent += 8 * len(singles)
        received += sum(STATUS_BYTES + j.spec.state_length for j in singles)
        delay = (self.return_delay_us or 0) * 1e-6 * (1 + len(singles))
        seconds = ((sent + received) * 10.0 / self.baud_rate + delay + CYCLE_OVERHEAD_S
                   + reads * (self.latency_timer_ms * 1e-3 + HOST_TURNAROUND_S))
        how = (f'1 {self._group_name} of {len(group)}' if group else '') + \
            (f'{" + " if group else ""}{len(singles)} READ' if singles else '')
        text = (f'{n} servos at {self.baud_rate} baud: 1 SYNC WRITE + {how}, {sent + received} '
                f'bytes, {seconds * 1e3:.2f} ms per cycle with a {self.latency_timer_ms:g} ms '
                f'latency timer: at most {1.0 / seconds:.1f} Hz')
        return {'seconds': seconds, 'rate_hz': 1.0 / seconds, 'bytes': sent + received,
                'reads': reads, 'text': text}

    _group_name = 'group read'

    def _group_packet_bytes(self, n):
        raise NotImplementedError


def group_length(bus, joints):
    """Return the state bytes the group read asks of each servo of `joints`."""
    return max((j.spec.state_length for j in joints), default=bus.family.state[1])


class Protocol1Bus(SmallServoBus):
    """AX-12A, AX-18A, MX-28/64/106 on Protocol 1.0 (dynamixel_sdk PacketHandler(1.0))."""

    family = PROTOCOL1
    _level_all = 2
    _group_name = 'BULK READ'

    def _packet_handler(self):
        return dynamixel_sdk.PacketHandler(1.0)

    def _check_servo(self, joint):
        """Check one servo against its joint config; return whether its torque is on."""
        self._check_model(joint)
        where = self.where(joint)
        data, result, error = self._read(joint.servo_id, 0, 25)
        if result != self.ok:
            raise GestureError(f'{where} answers PING but not READ ({self._explain(result)}): '
                               f'is its Status Return Level (16) 0?')
        self.status_levels[joint.servo_id] = data[16]
        cw, ccw = _u16(data, 6), _u16(data, 8)
        if cw == 0 and ccw == 0:
            raise GestureError(f'{where} is in wheel mode (CW and CCW Angle Limit 0): set '
                               f'them for joint mode')
        low, high = joint.tick_range()
        if low < cw or high > ccw:
            raise GestureError(f'{where}: configured range [{joint.min_rad:.3f}, '
                               f'{joint.max_rad:.3f}] rad is ticks [{low}, {high}], outside '
                               f'the servo angle limits [{cw}, {ccw}]')
        wanted = None if self.return_delay_us is None else round(self.return_delay_us / 2)
        if wanted is not None and data[5] != wanted:
            self._write_byte(joint, 5, wanted, 'Return Delay Time (5)')
        return bool(data[24])

    def _write_profile(self, joints):
        speeds, accelerations = {}, {}
        for j in joints:
            m = j.spec
            raw = max(1, min(m.speed_max, round(self.profile_velocity / m.speed_unit_rad_s)))
            speeds[j.servo_id] = _word(raw)
            if m.acceleration_unit_rad_s2:
                accelerations[j.servo_id] = [max(0, min(m.acceleration_max, round(
                    self.profile_acceleration / m.acceleration_unit_rad_s2)))]
        self._sync_write(PROTOCOL1.addresses['moving_speed'][0], 2, speeds)
        self._sync_write(PROTOCOL1.addresses['goal_acceleration'][0], 1, accelerations)

    def _group_ids(self, live):
        ids = [j.servo_id for j in live if j.spec.bulk_read]
        return ids if len(ids) >= 2 else []   # "this cannot be used to read a single module"

    def _group_packet_bytes(self, n):
        return 7 + 3 * n

    def _group_read(self, ids, address, length):
        param = []
        for servo_id in ids:
            param += [length, servo_id, address]
        result = self._io(self.ph.bulkReadTx, param, len(param))
        if result != self.ok:
            raise GestureError(f'serial port {self.port_name}: cannot send '
                               f'({self._explain(result)})')
        replies = {}
        for k, servo_id in enumerate(ids):
            data, result, error = self._io(self.ph.readRx, servo_id, length)
            if result != self.ok or len(data) != length:
                return replies, ids[k:], result if result != self.ok else self._corrupt
            replies[servo_id] = (data, result, error)
        return replies, [], self.ok

    def _decode(self, joint, data, now):
        state, m = self.states[joint.name], joint.spec
        speed = _u16(data, 2)
        load = _u16(data, 4)
        state.position = joint.to_rad(_u16(data, 0))
        state.velocity = joint.direction * _signed(speed, 10) * m.speed_unit_rad_s
        state.load = joint.direction * _signed(load, 10) / 1000.0
        state.voltage = data[6] / 10.0
        state.temperature = float(data[7])
        state.stamp = now
        state.stale = False


class FeetechBus(SmallServoBus):
    """STS3215, STS3032 (SYNC READ) and SCS0009 through scservo_sdk (feetech-servo-sdk)."""

    family = FEETECH
    port_class = _FeetechPort
    _level_all = 1
    _group_name = 'SYNC READ'

    def _packet_handler(self):
        # The SDK's byte order is a module global, used only by its word helpers, which this
        # bus does not call: STS (little-endian) and SCS (big-endian) servos can share a bus.
        return scservo_sdk.PacketHandler(0)

    def _check_servo(self, joint):
        """Check one servo against its joint config; return whether its torque is on."""
        self._check_model(joint)
        where, big = self.where(joint), joint.spec.big_endian
        data, result, error = self._read(joint.servo_id, 0, 41)
        if result != self.ok:
            raise GestureError(f'{where} answers PING but not READ ({self._explain(result)})')
        self.status_levels[joint.servo_id] = data[8]
        low_limit, high_limit = _u16(data, 9, big), _u16(data, 11, big)
        if low_limit == 0 and high_limit == 0:
            raise GestureError(f'{where} is in motor mode (angle limits 0): set its angle '
                               f'limits (9, 11) for position control')
        if joint.spec.sync_read and data[33] != 0:
            raise GestureError(f'{where} is in operating mode {data[33]}; set Operating mode '
                               f'(33) to 0 (position servo)')
        low, high = joint.tick_range()
        if low < low_limit or high > high_limit:
            raise GestureError(f'{where}: configured range [{joint.min_rad:.3f}, '
                               f'{joint.max_rad:.3f}] rad is ticks [{low}, {high}], outside '
                               f'the servo angle limits [{low_limit}, {high_limit}]')
        if joint.spec.speed_max == 1000:          # SCS: steps/s
            self.speed_units[joint.servo_id] = joint.spec.speed_unit_rad_s
        elif data[18] & PHASE_SPEED_UNIT_STEPS:
            self.speed_units[joint.servo_id] = 0.0146 * RPM
        else:
            self.speed_units[joint.servo_id] = joint.spec.speed_unit_rad_s
        wanted = None if self.return_delay_us is None else round(self.return_delay_us / 2)
        if wanted is not None and data[7] != wanted:
            # Lock flag 1 (the power-up value): the write takes effect and is not kept.
            self._write_byte(joint, 7, wanted, 'Return Delay Time (7)')
        return bool(data[40])

    def _write_profile(self, joints):
        speeds, accelerations = {}, {}
        for j in joints:
            m = j.spec
            unit = self.speed_units.get(j.servo_id, m.speed_unit_rad_s)
            raw = max(1, min(m.speed_max, round(self.profile_velocity / unit)))
            speeds[j.servo_id] = _word(raw, m.big_endian)
            if m.acceleration_unit_rad_s2:
                accelerations[j.servo_id] = [max(0, min(m.acceleration_max, round(
                    self.profile_acceleration / m.acceleration_unit_rad_s2)))]
        self._sync_write(FEETECH.addresses['goal_speed'][0], 2, speeds)
        self._sync_write(FEETECH.addresses['acceleration'][0], 1, accelerations)

    def _group_ids(self, live):
        return [j.servo_id for j in live if j.spec.sync_read]

    def _group_packet_bytes(self, n):
        return 8 + n

    def _group_read(self, ids, address, length):
        result = self._io(self.ph.syncReadTx, address, length, list(ids), len(ids))
        if result != self.ok:
            raise GestureError(f'serial port {self.port_name}: cannot send '
                               f'({self._explain(result)})')
        replies = {}
        for k, servo_id in enumerate(ids):
            data, result, error = self._io(self.ph.readRx, servo_id, length)
            if result != self.ok or len(data) != length:
                return replies, ids[k:], result if result != self.ok else self._corrupt
            replies[servo_id] = (data, result, error)
        return replies, [], self.ok

    def _status_bits(self, joint, data):
        return data[9]

    def _decode(self, joint, data, now):
        state, m = self.states[joint.name], joint.spec
        big = m.big_endian
        position = _u16(data, 0, big)
        speed, load = _u16(data, 2, big), _u16(data, 4, big)
        unit = self.speed_units.get(joint.servo_id, m.speed_unit_rad_s)
        state.position = joint.to_rad(position if big else _signed(position, 15))
        state.velocity = joint.direction * (speed if big else _signed(speed, 15)) * unit
        state.load = joint.direction * _signed(load, 10) / 1000.0
        state.voltage = data[6] / 10.0
        state.temperature = float(data[7])
        if m.current_unit_a and len(data) >= 15:
            state.current = _u16(data, 13) * m.current_unit_a
        state.stamp = now
        state.stale = False


BUSES = {'dynamixel1': Protocol1Bus, 'feetech': FeetechBus}
