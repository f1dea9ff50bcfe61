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
Dynamixel X-series driver core: Protocol 2.0 through dynamixel_sdk, no ROS.

One DynamixelBus owns one serial port and the servos on it. Each cycle it sends all goal
positions in one SYNC WRITE and reads present current, velocity, position, input voltage and
temperature (addresses 126..146) of every live servo in one SYNC READ: a FAST SYNC READ (one
status packet for all) when every servo's firmware has it (X series v45 and later), a SYNC
READ otherwise; either way the port sleeps through the reply's wire time and takes it in one
read, and the SDK parses it from memory (_BusPort.prefetch), instead of some 40 small serial
reads a cycle. The status packets of
that read carry the hardware-alert bit, so Hardware Error Status (70) is read only from servos
that raise it. A servo that stops answering is found by per-ID reads after a failed sync read,
marked stale and left out of the sync read (so the others keep their timing), and pinged once
per `probe_interval_s` until it answers again, when its profile and torque are restored.

Joint angles are radians in the robot's joint frame; the servo angle is
``offset_rad + direction * joint`` and 2048 ticks is servo angle 0 (4096 ticks per turn).
"""

import copy
import time

from dynamixel_sdk import BROADCAST_ID
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncWrite
from dynamixel_sdk import PacketHandler
from dynamixel_sdk import PortHandler
import serial

from gesture_node.drivers.dynamixel_table import ACCELERATION_UNIT_RAD_S2
from gesture_node.drivers.dynamixel_table import ADDR_FIRMWARE_VERSION
from gesture_node.drivers.dynamixel_table import ADDR_GOAL_POSITION
from gesture_node.drivers.dynamixel_table import ADDR_HARDWARE_ERROR_STATUS
from gesture_node.drivers.dynamixel_table import ADDR_MAX_POSITION_LIMIT
from gesture_node.drivers.dynamixel_table import ADDR_MIN_POSITION_LIMIT
from gesture_node.drivers.dynamixel_table import ADDR_OPERATING_MODE
from gesture_node.drivers.dynamixel_table import ADDR_PROFILE_ACCELERATION
from gesture_node.drivers.dynamixel_table import ADDR_RETURN_DELAY_TIME
from gesture_node.drivers.dynamixel_table import ADDR_STATE
from gesture_node.drivers.dynamixel_table import ADDR_STATUS_RETURN_LEVEL
from gesture_node.drivers.dynamixel_table import ADDR_TORQUE_ENABLE
from gesture_node.drivers.dynamixel_table import ADDR_VELOCITY_LIMIT
from gesture_node.drivers.dynamixel_table import ALERT_BIT
from gesture_node.drivers.dynamixel_table import BusState
from gesture_node.drivers.dynamixel_table import FAST_SYNC_READ_FIRMWARE
from gesture_node.drivers.dynamixel_table import hardware_error_text
from gesture_node.drivers.dynamixel_table import MODEL_NAMES
from gesture_node.drivers.dynamixel_table import MODELS
from gesture_node.drivers.dynamixel_table import PING_TRIES
from gesture_node.drivers.dynamixel_table import POSITION_MODES
from gesture_node.drivers.dynamixel_table import SETUP_LENGTH
from gesture_node.drivers.dynamixel_table import STATE_LENGTH
from gesture_node.drivers.dynamixel_table import VELOCITY_UNIT_RAD_S
from gesture_node.drivers.serial_bus import SerialServoBus
from gesture_node.errors import GestureError


class _BusPort(PortHandler):
    """
    dynamixel_sdk's PortHandler with two changes that do not touch the wire.

    The port is locked exclusively, so a second program gets a clear "busy" error instead of
    a corrupted bus; and reads wait up to 1 ms for data instead of spinning (the SDK polls a
    non-blocking port), which frees the CPU for the rest of the robot. The latency timer
    that enters every packet timeout is configurable: 16 ms is the FTDI default, a U2D2 set
    to 1 ms allows shorter timeouts.
    """

    def __init__(self, port_name, latency_timer_ms):
        super().__init__(port_name)
        self.latency_timer_ms = latency_timer_ms
        self._ahead = bytearray()     # bytes prefetch() took that the SDK has not read yet

    def setupPort(self, cflag_baud):  # noqa: N802 (the SDK's name)
        if self.is_open:
            self.closePort()
        self.ser = serial.Serial(port=self.port_name, baudrate=self.baudrate,
                                 bytesize=serial.EIGHTBITS, timeout=0.001, exclusive=True)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def setPacketTimeout(self, packet_length):  # noqa: N802 (the SDK's name)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length
                               + self.latency_timer_ms * 2.0 + 2.0)

    def clearPort(self):  # noqa: N802 (the SDK's name)
        self._ahead.clear()
        self.ser.reset_input_buffer()

    def readPort(self, length):  # noqa: N802 (the SDK's name)
        if self._ahead:
            out = bytes(self._ahead[:length])
            del self._ahead[:length]
            return out
        return self.ser.read(length)

    def prefetch(self, nbytes):
        """
        Take a reply of `nbytes` in as few reads as it allows, for the SDK to parse from memory.

        Sleeps through its wire time first (it cannot come sooner), then reads until it is all
        there or the packet timeout set by the last transmission runs out; returns the bytes.
        """
        wire_s = nbytes * self.tx_time_per_byte * 1e-3
        time.sleep(max(0.0, wire_s - 0.0002))
        while len(self._ahead) < nbytes:
            chunk = self.ser.read(nbytes - len(self._ahead))
            if chunk:
                self._ahead += chunk
            elif self.getTimeSinceStart() > self.packet_timeout:
                break
        return bytes(self._ahead)


def _s16(data, i):
    return int.from_bytes(bytes(data[i:i + 2]), 'little', signed=True)


def _s32(data, i):
    return int.from_bytes(bytes(data[i:i + 4]), 'little', signed=True)


def _le(value, size):
    return list((int(value) & ((1 << (8 * size)) - 1)).to_bytes(size, 'little'))


class DynamixelBus(SerialServoBus):
    """The servos on one serial port: open, torque, goals, state, faults, reconnect."""

    bus_name = 'Dynamixel'

    def __init__(self, port, baud_rate, joints, profile_velocity_rad_s=3.0,
                 profile_acceleration_rad_s2=20.0, return_delay_us=0, latency_timer_ms=16.0,
                 probe_interval_s=1.0, fast_sync_read=False):
        """
        Describe the bus; nothing is opened until connect().

        `fast_sync_read`: read the state with FAST SYNC READ where every servo's firmware has
        it (DynamixelDriver turns it on; the node's fast_sync_read parameter).

        `return_delay_us` is written to servos whose Return Delay Time differs (EEPROM, only
        while their torque is off; None leaves it alone): the factory 500 us per servo would
        not fit 13 servos in a 100 Hz cycle.
        """
        self._init_bus(port, baud_rate, joints, return_delay_us, latency_timer_ms,
                       probe_interval_s)
        self._check_joints()
        self.profile_velocity = round(profile_velocity_rad_s / VELOCITY_UNIT_RAD_S)
        self.profile_acceleration = round(profile_acceleration_rad_s2 / ACCELERATION_UNIT_RAD_S2)
        if not (0 <= self.profile_velocity <= 32767 and 0 <= self.profile_acceleration <= 32767):
            raise GestureError('profile velocity/acceleration must be >= 0 and within the '
                               'servo range (32767 units)')
        self._index_joints()
        self.firmware = {}            # firmware version by ID (FAST SYNC READ from v45)
        self.fast_sync_read = bool(fast_sync_read)
        self.ph = PacketHandler(2.0)

    def _check_joints(self):
        if not self.joints:
            raise GestureError('a Dynamixel bus needs at least one joint')
        names, ids = [j.name for j in self.joints], [j.servo_id for j in self.joints]
        if len(set(names)) != len(names) or len(set(ids)) != len(ids):
            raise GestureError(f'joint names and servo IDs must be unique on {self.port_name}')
        for j in self.joints:
            if not 0 <= j.servo_id <= 252:
                raise GestureError(f'joint {j.name}: servo ID {j.servo_id} is outside 0..252')
            if j.direction not in (1, -1):
                raise GestureError(f'joint {j.name}: direction must be 1 or -1')
            if not j.min_rad < j.max_rad:
                raise GestureError(f'joint {j.name}: min_rad must be below max_rad')
            if j.model not in MODELS:
                raise GestureError(f'joint {j.name}: unknown model {j.model!r} '
                                   f'(known: {", ".join(MODELS)})')

    # -- port ------------------------------------------------------------------------------

    def _open_port(self):
        port = _BusPort(self.port_name, self.latency_timer_ms)
        if port.getCFlagBaud(self.baud_rate) <= 0:
            raise GestureError(f'baud rate {self.baud_rate} is not supported by dynamixel_sdk')
        self._setup_port(port)

    def _read_byte(self, servo_id, address):
        """
        READ one byte: (value, result, error).

        Unlike the SDK's read1ByteTxRx this survives a late status packet without data.
        """
        data, result, error = self._io(self.ph.readTxRx, servo_id, address, 1)
        if result == COMM_SUCCESS and len(data) != 1:
            return 0, COMM_RX_CORRUPT, error
        return (data[0] if result == COMM_SUCCESS else 0), result, error

    def _drain(self):
        """After a failed read, wait until the bus is quiet (3 ms), then drop what arrived."""
        def drain(port):
            quiet, deadline = 0, time.monotonic() + 0.05
            while quiet < 3 and time.monotonic() < deadline:
                quiet = 0 if port.ser.read(4096) else quiet + 1
            port.clearPort()
        self._io(drain)

    # -- open / close ----------------------------------------------------------------------

    def connect(self):
        """Open the port, find every servo, check models and limits, write the profile."""
        self._close_port()
        self._open_port()
        try:
            models = self._ping_all()
            missing = [j for j in self.joints if j.servo_id not in models]
            if len(missing) == len(self.joints):
                raise GestureError(
                    f'no servo answered on {self.port_name} at {self.baud_rate} baud '
                    f'(IDs {", ".join(str(j.servo_id) for j in self.joints)}): check the baud '
                    f'rate (X-series factory default 57600), power and wiring')
            if missing:
                raise GestureError(
                    f'servo ID {", ".join(f"{j.servo_id} ({j.name})" for j in missing)} did not '
                    f'answer on {self.port_name} at {self.baud_rate} baud')
            torque = [self._check_servo(j, models[j.servo_id]) for j in self.joints]
            self._write_profile([j.servo_id for j in self.joints])
            self.torque_enabled = all(torque)
        except GestureError:
            self._close_port()
            raise

    def _ping_all(self):
        """Ping every servo, each up to PING_TRIES times; return {id: model number}."""
        models = {}
        for j in self.joints:
            for _ in range(PING_TRIES):
                number, result, _ = self._io(self.ph.ping, j.servo_id)
                if result == COMM_SUCCESS:
                    models[j.servo_id] = number
                    break
                self._drain()        # a late reply must not be taken for the next one's
        return models

    def _check_servo(self, joint, number):
        """Check one servo against its joint config; return whether its torque is on."""
        where = f'joint {joint.name} (ID {joint.servo_id})'
        if number != MODELS[joint.model].number:
            found = MODEL_NAMES.get(number, f'model number {number}')
            raise GestureError(f'{where} is a {found}, the config says {joint.model}')
        data, result, error = self._io(self.ph.readTxRx, joint.servo_id, 0, SETUP_LENGTH)
        if result != COMM_SUCCESS or len(data) < SETUP_LENGTH:
            raise GestureError(f'{where} answers PING but not READ '
                               f'({self._explain(result, error)}): is its Status Return '
                               f'Level (68) 0?')
        self.status_levels[joint.servo_id] = data[ADDR_STATUS_RETURN_LEVEL]
        self.firmware[joint.servo_id] = data[ADDR_FIRMWARE_VERSION]
        mode = data[ADDR_OPERATING_MODE]
        if mode not in POSITION_MODES:
            raise GestureError(f'{where} is in operating mode {mode}; set Operating Mode (11) '
                               f'to 3 (position control)')
        low, high = joint.tick_range()
        if mode == 3:
            servo_low = _s32(data, ADDR_MIN_POSITION_LIMIT)
            servo_high = _s32(data, ADDR_MAX_POSITION_LIMIT)
            if low < servo_low or high > servo_high:
                raise GestureError(
                    f'{where}: configured range [{joint.min_rad:.3f}, {joint.max_rad:.3f}] rad '
                    f'is ticks [{low}, {high}], outside the servo position limits '
                    f'[{servo_low}, {servo_high}]')
        velocity_limit = _s32(data, ADDR_VELOCITY_LIMIT)
        if self.profile_velocity > velocity_limit:
            raise GestureError(
                f'{where}: profile velocity {self.profile_velocity * VELOCITY_UNIT_RAD_S:.2f} '
                f'rad/s exceeds the servo velocity limit '
                f'{velocity_limit * VELOCITY_UNIT_RAD_S:.2f} rad/s')
        torque = bool(data[ADDR_TORQUE_ENABLE])
        wanted = None if self.return_delay_us is None else round(self.return_delay_us / 2)
        if wanted is not None and data[ADDR_RETURN_DELAY_TIME] != wanted:
            if torque:
                self.warnings.append(f'{where}: Return Delay Time left at '
                                     f'{2 * data[ADDR_RETURN_DELAY_TIME]} us (torque is on)')
            else:
                self._write_byte(joint, ADDR_RETURN_DELAY_TIME, wanted, 'Return Delay Time')
        return torque

    def _write_byte(self, joint, address, value, what):
        """WRITE one byte and make sure it took, at Status Return Level 2 or 1."""
        if self.status_levels.get(joint.servo_id, 2) == 2:
            result, error = self._io(self.ph.write1ByteTxRx, joint.servo_id, address, value)
        else:  # level 1: writes get no status packet; read the value back instead
            result = self._io(self.ph.write1ByteTxOnly, joint.servo_id, address, value)
            error = 0
            if result == COMM_SUCCESS:
                back, result, error = self._read_byte(joint.servo_id, address)
                if result == COMM_SUCCESS and back != value:
                    error = 1
        if result != COMM_SUCCESS or error & ~ALERT_BIT:
            raise GestureError(f'joint {joint.name} (ID {joint.servo_id}): cannot set {what}: '
                               f'{self._explain(result, error)}')

    def _write_profile(self, ids):
        group = GroupSyncWrite(self.port, self.ph, ADDR_PROFILE_ACCELERATION, 8)
        for servo_id in ids:
            group.addParam(servo_id, _le(self.profile_acceleration, 4)
                           + _le(self.profile_velocity, 4))
        self._check_tx(self._io(lambda _port: group.txPacket()))

    def _check_tx(self, result):
        if result != COMM_SUCCESS:
            raise GestureError(f'serial port {self.port_name}: cannot send '
                               f'({self.ph.getTxRxResult(result)})')

    def _explain(self, result, error):
        if result != COMM_SUCCESS:
            return self.ph.getTxRxResult(result)
        return self.ph.getRxPacketError(error & ~ALERT_BIT) or 'servo refused'

    # -- commands --------------------------------------------------------------------------

    def torque(self, on):
        """Enable or disable torque on every servo (one SYNC WRITE of address 64)."""
        self._require_open()
        group = GroupSyncWrite(self.port, self.ph, ADDR_TORQUE_ENABLE, 1)
        for j in self.joints:
            group.addParam(j.servo_id, [1 if on else 0])
        self._check_tx(self._io(lambda _port: group.txPacket()))
        self.torque_enabled = bool(on)

    def write_goals(self, goals):
        """Send goal angles {joint name: rad} in one SYNC WRITE; clamps to the joint limits."""
        self._require_open()
        group = GroupSyncWrite(self.port, self.ph, ADDR_GOAL_POSITION, 4)
        for name, rad in goals.items():
            joint, rad = self._goal(name, rad)
            group.addParam(joint.servo_id, _le(joint.to_ticks(rad), 4))
        if goals:
            self._check_tx(self._io(lambda _port: group.txPacket()))

    def reboot(self, name):
        """Reboot one servo (clears a hardware error), then restore its profile and torque."""
        self._require_open()
        joint = self.by_name[name]
        result, error = self._io(self.ph.reboot, joint.servo_id)
        if result == COMM_RX_TIMEOUT and self.status_levels.get(joint.servo_id, 2) < 2:
            result = COMM_SUCCESS  # no status packet at Status Return Level 1
        if result != COMM_SUCCESS:
            raise GestureError(f'joint {name} (ID {joint.servo_id}): reboot failed: '
                               f'{self._explain(result, error)}')
        deadline = time.monotonic() + 2.0
        while self._io(self.ph.ping, joint.servo_id)[1] != COMM_SUCCESS:
            if time.monotonic() > deadline:
                raise GestureError(f'joint {name} (ID {joint.servo_id}) did not come back after '
                                   f'reboot')
        self._restore([joint.servo_id])
        self.health[joint.servo_id].hardware_error = 0

    def _restore(self, ids):
        """Bring servos that were away (or rebooted) back: level, profile, torque."""
        for servo_id in ids:
            level, result, _ = self._read_byte(servo_id, ADDR_STATUS_RETURN_LEVEL)
            if result == COMM_SUCCESS:
                self.status_levels[servo_id] = level
        self._write_profile(ids)
        if self.torque_enabled:
            group = GroupSyncWrite(self.port, self.ph, ADDR_TORQUE_ENABLE, 1)
            for servo_id in ids:
                group.addParam(servo_id, [1])
            self._check_tx(self._io(lambda _port: group.txPacket()))

    # -- state -----------------------------------------------------------------------------

    def read_state(self):
        """Read every live servo; return a BusState with per-joint states and per-ID errors."""
        self._require_open()
        now = time.monotonic()
        errors = {}
        live = [j for j in self.joints if not self.health[j.servo_id].stale]
        replies, failed, failure = self._sync_read([j.servo_id for j in live])
        if failed:
            if failure not in (COMM_RX_TIMEOUT, None):
                self.health[failed[0]].corrupt += 1
                errors[failed[0]] = f'sync read: {self.ph.getTxRxResult(failure)}'
            self._drain()
            for servo_id in failed:
                if self.stopping.is_set():
                    break
                data, result, error = self._io(self.ph.readTxRx, servo_id, ADDR_STATE,
                                               STATE_LENGTH)
                replies[servo_id] = (data, result, error)
        for j in self.joints:
            health, state = self.health[j.servo_id], self.states[j.name]
            if self.stopping.is_set() and (health.stale or j.servo_id not in replies):
                continue                  # not read: shutting down
            if health.stale:
                self._probe(j, now, errors)
                continue
            data, result, error = replies[j.servo_id]
            if result == COMM_SUCCESS and len(data) == STATE_LENGTH:
                self._decode(j, data, now)
                health.missed = state.missed = 0
                if error & ALERT_BIT:
                    self._read_hardware_error(j, errors)
                else:
                    health.hardware_error = state.hardware_error = 0
                continue
            health.missed += 1
            state.missed = health.missed
            if result == COMM_RX_TIMEOUT:
                health.timeouts += 1
                health.last_error = 'no reply'
            elif result == COMM_SUCCESS:
                health.last_error = f'read refused: {self._explain(result, error)}'
            else:
                health.corrupt += 1
                health.last_error = self.ph.getTxRxResult(result)
            if result == COMM_RX_TIMEOUT or health.missed >= 3:
                health.stale = state.stale = True
                health.last_probe = now
            errors[j.servo_id] = f'{health.last_error} ({health.missed} in a row)'
        return BusState({name: copy.copy(s) for name, s in self.states.items()}, errors, now)

    def uses_fast_sync_read(self, ids):
        """Whether the state of `ids` is read with FAST SYNC READ (all firmware >= 45)."""
        return self.fast_sync_read and bool(ids) and all(
            self.firmware.get(i, 0) >= FAST_SYNC_READ_FIRMWARE for i in ids)

    def _sync_read(self, ids):
        """
        Read the state block of `ids`: {id: (data, result, error)}, failed ids, why.

        A FAST SYNC READ that fails (a servo missing leaves its packet short) fails for every
        ID, with COMM_RX_CORRUPT blamed on none of them (`why` None): they are read one by one.
        """
        if not ids:
            return {}, [], COMM_SUCCESS
        fast = self.uses_fast_sync_read(ids)
        result = self._io(self.ph.syncReadTx, ADDR_STATE, STATE_LENGTH, ids, len(ids), fast)
        self._check_tx(result)
        if fast:
            step = STATE_LENGTH + 4       # ERR ID DATA CRC_L CRC_H per servo
            raw = self._io(lambda port: port.prefetch(8 + len(ids) * step))
            data, result, _ = self._io(self.ph.fastSyncReadRx, BROADCAST_ID, len(ids) * step)
            replies = {}
            if result == COMM_SUCCESS and len(data) >= step * len(ids):
                for k, servo_id in enumerate(ids):
                    segment = data[k * step:(k + 1) * step]
                    if segment[1] != servo_id:
                        break
                    replies[servo_id] = (segment[2:2 + STATE_LENGTH], COMM_SUCCESS, segment[0])
                else:
                    return replies, [], COMM_SUCCESS
            replies = self._salvage(raw, ids, step)
            return replies, list(ids[len(replies):]), None
        self._io(lambda port: port.prefetch(len(ids) * (11 + STATE_LENGTH)))
        replies = {}
        for k, servo_id in enumerate(ids):
            data, result, error = self._io(self.ph.readRx, servo_id, STATE_LENGTH)
            if result != COMM_SUCCESS:
                return replies, ids[k:], result
            replies[servo_id] = (data, result, error)
        return replies, [], COMM_SUCCESS

    def _salvage(self, raw, ids, step):
        """
        Return the complete segments at the start of a FAST SYNC READ reply that came short.

        Each segment ends with the CRC of the packet up to there (checked with the SDK's
        updateCRC), so the servos before a silent one are still read this cycle.
        """
        replies, end = {}, 8
        if bytes(raw[:5]) != b'\xff\xff\xfd\x00\xfe':
            return replies
        for servo_id in ids:
            if len(raw) < end + step or raw[end + 1] != servo_id:
                break
            crc = raw[end + step - 2] | (raw[end + step - 1] << 8)
            if self.ph.updateCRC(0, list(raw[:end + step - 2]), end + step - 2) != crc:
                break
            replies[servo_id] = (list(raw[end + 2:end + 2 + STATE_LENGTH]), COMM_SUCCESS,
                                 raw[end])
            end += step
        return replies

    def _decode(self, joint, data, now):
        state = self.states[joint.name]
        raw_current = _s16(data, 0)
        unit = MODELS[joint.model].current_unit_a
        if unit:
            state.current = joint.direction * raw_current * unit
        else:
            state.load = joint.direction * raw_current / 1000.0
        state.velocity = joint.direction * _s32(data, 2) * VELOCITY_UNIT_RAD_S
        state.position = joint.to_rad(_s32(data, 6))
        state.voltage = (data[18] | (data[19] << 8)) / 10.0
        state.temperature = float(data[20])
        state.stamp = now
        state.stale = False

    def _read_hardware_error(self, joint, errors):
        bits, result, _ = self._read_byte(joint.servo_id, ADDR_HARDWARE_ERROR_STATUS)
        if result != COMM_SUCCESS:
            return
        self.health[joint.servo_id].hardware_error = self.states[joint.name].hardware_error = bits
        if bits:
            errors[joint.servo_id] = f'hardware error: {hardware_error_text(bits)}'

    def _probe(self, joint, now, errors):
        health, state = self.health[joint.servo_id], self.states[joint.name]
        health.missed += 1
        state.missed = health.missed
        errors[joint.servo_id] = f'stale: {health.last_error} ({health.missed} in a row)'
        if now - health.last_probe < self.probe_interval_s:
            return
        health.last_probe = now
        if self._io(self.ph.ping, joint.servo_id)[1] == COMM_SUCCESS:
            health.stale = state.stale = False
            self._restore([joint.servo_id])

    # -- recovery --------------------------------------------------------------------------

    def reconnect(self):
        """Re-open the port, re-ping, restore profile and (if it was on) torque."""
        self._close_port()
        self._open_port()
        models = self._ping_all()
        live = [j.servo_id for j in self._mark_answered(models)]
        if live:
            self._restore(live)
        return sorted(models)

    def _hardware_error_text(self, bits):
        return hardware_error_text(bits)
