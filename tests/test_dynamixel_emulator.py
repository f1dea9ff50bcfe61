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

"""The Dynamixel bus emulator, driven by the real dynamixel_sdk 4.1 over its pty."""

import argparse
import math
import os
import sys
import time

import dynamixel_sdk
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS
from dynamixel_sdk import GroupBulkRead, GroupBulkWrite, GroupSyncRead, GroupSyncWrite
from dynamixel_sdk import PacketHandler, PortHandler
from hypothesis import given, settings, strategies as st
import pytest
import serial

from gesture_node.drivers.emulators import dynamixel_process as bus_process
from gesture_node.drivers.emulators import dynamixel_tables as tables
from gesture_node.drivers.emulators import protocol2 as p2
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.dynamixel_servo import EmulatedServo
from gesture_node.errors import GestureError

PH = PacketHandler(2.0)


@pytest.fixture(autouse=True)
def patient_sdk(monkeypatch):
    """
    Make round trips robust on a busy test machine.

    The SDK's PortHandler polls the port in a tight loop; with the emulator's threads in the
    same process the default 5 ms switch interval would stretch every round trip, so the lock
    is handed over sooner. And the SDK's latency-timer constant (16 ms, which the e-manual
    tells users to edit) is raised so that a loaded CPU does not turn replies into timeouts.
    """
    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    monkeypatch.setattr(dynamixel_sdk.port_handler, 'LATENCY_TIMER', 100)
    yield
    sys.setswitchinterval(interval)


@pytest.fixture
def emulator():
    with DynamixelBusEmulator(ids=[1, 2, 3]) as emu:
        yield emu


@pytest.fixture
def port(emulator):
    handler = PortHandler(emulator.port)
    assert handler.openPort() and handler.setBaudRate(1_000_000)
    yield handler
    handler.closePort()


def wait_for(condition, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


# -- packet codec ----------------------------------------------------------------------------

@settings(max_examples=50, deadline=None)
@given(st.binary(min_size=0, max_size=64))
def test_crc_matches_the_sdk_table(data):
    assert p2.crc16(data) == PH.updateCRC(0, list(data), len(data))


def test_crc_table_is_the_robotis_table():
    assert p2.CRC_TABLE[:8] == (0x0000, 0x8005, 0x800F, 0x000A, 0x801B, 0x001E, 0x0014, 0x8011)
    assert p2.CRC_TABLE[-1] == 0x0202


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55]), max_size=24))
def test_stuffing_matches_the_sdk_and_round_trips(params):
    packet = [0, 0, 0, 0, 7, (len(params) + 3) & 0xFF, (len(params) + 3) >> 8, p2.WRITE]
    packet += params + [0, 0]
    sdk = PH.addStuffing(packet)
    sdk[:4] = list(p2.HEADER)
    crc = PH.updateCRC(0, sdk, len(sdk) - 2)
    sdk[-2:] = [crc & 0xFF, crc >> 8]
    ours = p2.encode(7, p2.WRITE, bytes(params))
    assert ours == bytes(sdk)
    decoded = p2.decode(ours)
    assert decoded.crc_ok and decoded.params == bytes(params) and decoded.servo_id == 7


def test_stuffing_inserts_fd_after_a_header_pattern():
    assert p2.stuff(b'\x03\xff\xff\xfd\x01') == b'\x03\xff\xff\xfd\xfd\x01'
    assert p2.unstuff(b'\x03\xff\xff\xfd\xfd\x01') == b'\x03\xff\xff\xfd\x01'


def test_reader_skips_noise_reassembles_and_flags_bad_crc():
    good = p2.encode(1, p2.PING)
    bad = bytearray(p2.encode(2, p2.READ, b'\x84\x00\x04\x00'))
    bad[-1] ^= 0x01
    stream = b'\x00\xff\x12' + good + bytes(bad)
    reader = p2.PacketReader()
    packets = [pk for i in range(len(stream)) for pk in reader.feed(stream[i:i + 1])]
    assert [(pk.servo_id, pk.instruction, pk.crc_ok) for pk in packets] == [
        (1, p2.PING, True), (2, p2.READ, False)]


# -- instructions over the pty ---------------------------------------------------------------

def test_ping_and_missing_id(port):
    assert PH.ping(port, 2) == (1020, COMM_SUCCESS, 0)
    assert PH.ping(port, 9)[1] == COMM_RX_TIMEOUT
    found, result = PH.broadcastPing(port)
    assert result == COMM_SUCCESS and found == {1: [1020, 48], 2: [1020, 48], 3: [1020, 48]}


def test_other_model_reports_its_number_and_load():
    with DynamixelBusEmulator(ids=[5], model='XL430-W250', baud_rate=57600) as emu:
        handler = PortHandler(emu.port)
        assert handler.openPort() and handler.setBaudRate(57600)
        assert PH.ping(handler, 5)[:2] == (1060, COMM_SUCCESS)
        assert PH.read1ByteTxRx(handler, 5, 31)[0] == 72  # XL430 temperature limit
        handler.closePort()
        assert emu.servo(5).has('present_load') and not emu.servo(5).has('current_limit')


def test_read_write_round_trip(port):
    assert PH.write1ByteTxRx(port, 1, 65, 1) == (COMM_SUCCESS, 0)
    assert PH.read1ByteTxRx(port, 1, 65) == (1, COMM_SUCCESS, 0)
    assert PH.read2ByteTxRx(port, 3, 0) == (1020, COMM_SUCCESS, 0)
    assert PH.read4ByteTxRx(port, 2, 48) == (4095, COMM_SUCCESS, 0)
    assert PH.read2ByteTxRx(port, 2, 144)[0] == 120  # 12.0 V


def test_byte_stuffing_on_the_wire(port, emulator):
    value = 0xFFFDFFFF  # little-endian FF FF FD FF, -131073 as a signed goal
    assert b'\xff\xff\xfd\xfd' in p2.encode(1, p2.WRITE, b'\x74\x00' + value.to_bytes(4, 'little'))
    assert PH.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)  # extended position mode
    assert PH.write4ByteTxRx(port, 1, 116, value) == (COMM_SUCCESS, 0)
    assert emulator.value(1, 'goal_position') == -131073
    assert PH.read4ByteTxRx(port, 1, 116) == (value, COMM_SUCCESS, 0)


def test_sync_write_and_sync_read(port):
    write = GroupSyncWrite(port, PH, 116, 4)
    goals = {1: 1000, 2: 4095, 3: 0}
    for servo_id, goal in goals.items():
        assert write.addParam(servo_id, list(goal.to_bytes(4, 'little')))
    assert write.txPacket() == COMM_SUCCESS
    read = GroupSyncRead(port, PH, 116, 4)
    for servo_id in goals:
        read.addParam(servo_id)
    assert read.txRxPacket() == COMM_SUCCESS
    assert {i: read.getData(i, 116, 4) for i in goals} == goals


def test_fast_sync_read(port):
    read = GroupSyncRead(port, PH, 132, 4)
    for servo_id in (1, 2, 3):
        read.addParam(servo_id)
    assert read.fastSyncRead() == COMM_SUCCESS
    assert [read.getData(i, 132, 4) for i in (1, 2, 3)] == [2048, 2048, 2048]


def test_bulk_write_and_bulk_read(port):
    write = GroupBulkWrite(port, PH)
    assert write.addParam(1, 65, 1, [1])
    assert write.addParam(2, 116, 4, list((1234).to_bytes(4, 'little')))
    assert write.txPacket() == COMM_SUCCESS
    read = GroupBulkRead(port, PH)
    assert read.addParam(1, 65, 1) and read.addParam(2, 116, 4) and read.addParam(3, 0, 2)
    assert read.txRxPacket() == COMM_SUCCESS
    assert read.getData(1, 65, 1) == 1
    assert read.getData(2, 116, 4) == 1234
    assert read.getData(3, 0, 2) == 1020


def test_reg_write_waits_for_action(port, emulator):
    assert PH.regWriteTxRx(port, 2, 65, 1, [1]) == (COMM_SUCCESS, 0)
    assert emulator.value(2, 'led') == 0 and emulator.value(2, 'registered_instruction') == 1
    PH.action(port, 254)
    assert wait_for(lambda: emulator.value(2, 'led') == 1)
    assert emulator.value(2, 'registered_instruction') == 0


def test_control_table_rules(port, emulator):
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    # EEPROM is locked while torque is on.
    assert PH.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, p2.ERR_ACCESS)
    # A goal beyond the position limits is refused and ignored.
    assert PH.write4ByteTxRx(port, 1, 52, 0)[0] == COMM_SUCCESS
    assert PH.write4ByteTxRx(port, 1, 116, 5000) == (COMM_SUCCESS, p2.ERR_DATA_LIMIT)
    assert emulator.value(1, 'goal_position') == 2048
    # Profile velocity above the velocity limit (200) is refused.
    assert PH.write4ByteTxRx(port, 1, 112, 201) == (COMM_SUCCESS, p2.ERR_DATA_LIMIT)
    # Read-only items, out-of-range values, undefined instructions, partial items.
    assert PH.write4ByteTxRx(port, 1, 132, 7) == (COMM_SUCCESS, p2.ERR_ACCESS)
    assert PH.write1ByteTxRx(port, 1, 65, 2) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
    assert PH.write1ByteTxRx(port, 1, 116, 1) == (COMM_SUCCESS, p2.ERR_DATA_LENGTH)
    assert PH.write1ByteTxRx(port, 1, 64, 0) == (COMM_SUCCESS, 0)
    assert PH.write1ByteTxRx(port, 1, 11, 2) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
    assert PH.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)
    assert PH.clearMultiTurn(port, 1) == (COMM_SUCCESS, 0)
    assert PH.readTxRx(port, 1, 168, 2)[1:] == (COMM_SUCCESS, p2.ERR_ACCESS)


def test_factory_reset_keeps_id_and_baud_on_request(port, emulator):
    assert PH.write1ByteTxRx(port, 2, 9, 0) == (COMM_SUCCESS, 0)
    assert PH.factoryReset(port, 2, 0x02) == (COMM_SUCCESS, 0)
    assert wait_for(lambda: time.monotonic() > emulator.servo(2).booting_until)
    assert PH.read1ByteTxRx(port, 2, 9)[0] == 250
    PH.factoryReset(port, 254, 0xFF)  # Reset All is refused on the broadcast ID
    time.sleep(0.05)
    assert PH.ping(port, 3)[1] == COMM_SUCCESS


def test_bad_instruction_crc_gets_a_crc_error(emulator):
    with serial.Serial(emulator.port, 1_000_000, timeout=0.5) as raw:
        packet = bytearray(p2.encode(3, p2.READ, b'\x84\x00\x04\x00'))
        packet[-2] ^= 0x5A
        raw.write(packet)
        reply = p2.PacketReader().feed(raw.read(11))
    assert len(reply) == 1 and reply[0].servo_id == 3 and reply[0].error == p2.ERR_CRC


def test_corrupted_status_crc_is_detected(port, emulator):
    emulator.corrupt_crc(2, 1)
    assert PH.ping(port, 2)[1] == COMM_RX_CORRUPT
    assert PH.ping(port, 2)[1] == COMM_SUCCESS


def test_status_return_level(port, emulator):
    assert PH.write1ByteTxRx(port, 1, 68, 1) == (COMM_SUCCESS, 0)
    # Level 1: PING and READ are answered, WRITE is applied but gets no status.
    assert PH.write1ByteTxRx(port, 1, 65, 1)[0] == COMM_RX_TIMEOUT
    assert PH.read1ByteTxRx(port, 1, 65) == (1, COMM_SUCCESS, 0)
    assert PH.ping(port, 1)[1] == COMM_SUCCESS
    PH.write1ByteTxOnly(port, 1, 68, 0)
    assert wait_for(lambda: emulator.value(1, 'status_return_level') == 0)
    # Level 0: only PING.
    assert PH.read1ByteTxRx(port, 1, 65)[1] == COMM_RX_TIMEOUT
    assert PH.ping(port, 1)[1] == COMM_SUCCESS


def fastest_ms(call, n=15):
    """Best of `n` round trips: scheduling noise only ever adds time."""
    times = []
    for _ in range(n):
        start = time.perf_counter()
        assert call()[1] == COMM_SUCCESS
        times.append((time.perf_counter() - start) * 1000)
    return min(times)


def test_return_delay_time_and_line_speed_set_the_timing(port, emulator):
    slow = fastest_ms(lambda: PH.ping(port, 1))  # factory Return Delay Time 250 = 500 us
    assert PH.write1ByteTxRx(port, 1, 9, 0) == (COMM_SUCCESS, 0)
    fast = fastest_ms(lambda: PH.ping(port, 1))
    assert slow - fast > 0.4
    fast_read = fastest_ms(lambda: PH.readTxRx(port, 1, 0, 140), n=3)
    with DynamixelBusEmulator(ids=[1], baud_rate=57600) as slow_bus:
        handler = PortHandler(slow_bus.port)
        assert handler.openPort() and handler.setBaudRate(57600)
        slow_read = fastest_ms(lambda: PH.readTxRx(handler, 1, 0, 140), n=3)
        handler.closePort()
    # 165 bytes on the wire: 1.65 ms at 1 Mbaud, 28.6 ms at 57600 baud.
    assert slow_read > 28.0 and fast_read < 10.0


def test_servo_at_another_baud_rate_stays_silent():
    with DynamixelBusEmulator(ids=[1], baud_rate=57600) as emu:
        handler = PortHandler(emu.port)
        assert handler.openPort() and handler.setBaudRate(1_000_000)
        assert PH.ping(handler, 1)[1] == COMM_RX_TIMEOUT
        assert handler.setBaudRate(57600)
        assert PH.ping(handler, 1)[1] == COMM_SUCCESS
        handler.closePort()


def test_motion_follows_the_profile_over_the_bus(port, emulator):
    assert PH.write4ByteTxRx(port, 1, 108, 50)[0] == COMM_SUCCESS
    assert PH.write4ByteTxRx(port, 1, 112, 100)[0] == COMM_SUCCESS
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    start = time.monotonic()
    assert PH.write4ByteTxRx(port, 1, 116, 3048) == (COMM_SUCCESS, 0)
    speeds = []
    while time.monotonic() - start < 3.0:
        data, result, _ = PH.readTxRx(port, 1, 122, 14)  # Moving .. Present Position
        if result != COMM_SUCCESS or len(data) != 14:
            continue
        moving = data[0]
        speeds.append(int.from_bytes(bytes(data[6:10]), 'little', signed=True))
        if int.from_bytes(bytes(data[10:14]), 'little') == 3048 and not moving:
            break
        time.sleep(0.02)
    elapsed = time.monotonic() - start
    # 1000 ticks at 100 x 0.229 rpm (1563 ticks/s) with 50 x 214.577 rpm/min ramps: 0.77 s;
    # not sooner by the physics, later only by this loop's polling on a loaded machine.
    assert 0.6 < elapsed < 3.0
    assert max(speeds) == 100
    assert PH.read2ByteTxRx(port, 2, 126)[0] == 0  # torque off: no current


def test_trapezoid_shape_step_by_step():
    servo = EmulatedServo(tables.MODELS['XM430-W350'], 1, 3)
    now = 0.0
    servo.write(108, (40).to_bytes(4, 'little'), now)
    servo.write(112, (200).to_bytes(4, 'little'), now)
    servo.write(64, b'\x01', now)
    servo.write(116, (4000).to_bytes(4, 'little'), now)
    dt, speeds, t = 0.004, [], 0.0
    while servo.profile_active and t < 10:
        servo.step(dt, t)
        speeds.append(servo.vel)
        t += dt
    vmax, amax = 200 * tables.VELOCITY_UNIT_TICKS, 40 * tables.ACCELERATION_UNIT_TICKS
    expected = 1952 / vmax + vmax / amax  # cruise + one ramp's worth
    assert max(speeds) == pytest.approx(vmax)
    assert speeds[10] - speeds[9] == pytest.approx(amax * dt)
    assert t == pytest.approx(expected, rel=0.03)
    assert servo.get('present_position') == 4000 and servo.get('moving') == 0


def test_time_based_profile_arrives_on_time():
    servo = EmulatedServo(tables.MODELS['XM430-W350'], 1, 3)
    servo.write(10, b'\x04', 0.0)  # Drive Mode bit 2: time-based profile
    servo.write(108, (200).to_bytes(4, 'little'), 0.0)  # 200 ms ramps
    servo.write(112, (1000).to_bytes(4, 'little'), 0.0)  # 1000 ms per move
    servo.write(64, b'\x01', 0.0)
    servo.write(116, (2548).to_bytes(4, 'little'), 0.0)
    t = 0.0
    while servo.profile_active and t < 5:
        servo.step(0.002, t)
        t += 0.002
    assert t == pytest.approx(1.0, abs=0.02)


def test_temperature_rises_with_current():
    servo = EmulatedServo(tables.MODELS['XM430-W350'], 1, 3)
    servo.write(64, b'\x01', 0.0)
    servo.stall_since, servo.stall_after_s = 0.0, 1e9
    for k in range(600):
        servo.step(0.1, k * 0.1)
    # 60 s at the 3.2 A current limit.
    assert servo.get('present_temperature') >= 50
    assert servo.get('present_current') == 1193
    assert servo.get('hardware_error_status') == 0


# -- faults ----------------------------------------------------------------------------------

def test_no_reply(port, emulator):
    emulator.set_no_reply(2)
    assert PH.ping(port, 2)[1] == COMM_RX_TIMEOUT
    assert PH.ping(port, 3)[1] == COMM_SUCCESS
    emulator.set_no_reply(2, False)
    assert PH.ping(port, 2)[1] == COMM_SUCCESS


def test_hardware_error_sets_alert_and_drops_torque_until_reboot(port, emulator):
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    emulator.set_hardware_error(1, tables.ERROR_ELECTRICAL_SHOCK)
    assert PH.ping(port, 1)[2] == p2.ERR_ALERT
    assert PH.read1ByteTxRx(port, 1, 70) == (0x10, COMM_SUCCESS, p2.ERR_ALERT)
    assert PH.read1ByteTxRx(port, 1, 64)[0] == 0
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS,
                                                 p2.ERR_ALERT | p2.ERR_RESULT_FAIL)
    assert PH.reboot(port, 1) == (COMM_SUCCESS, p2.ERR_ALERT)
    assert PH.ping(port, 1)[1] == COMM_RX_TIMEOUT  # still booting
    assert wait_for(lambda: time.monotonic() > emulator.servo(1).booting_until)
    assert PH.read1ByteTxRx(port, 1, 70) == (0, COMM_SUCCESS, 0)
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)


def test_overload_trips_after_a_persistent_stall(port, emulator):
    assert PH.write1ByteTxRx(port, 3, 64, 1) == (COMM_SUCCESS, 0)
    emulator.overload(3, after_s=0.2)
    time.sleep(0.05)
    assert PH.read2ByteTxRx(port, 3, 126)[0] == 1193  # at the current limit
    assert wait_for(lambda: PH.read1ByteTxRx(port, 3, 70)[0] == tables.ERROR_OVERLOAD)
    assert PH.read1ByteTxRx(port, 3, 64)[:2] == (0, COMM_SUCCESS)


def test_disconnect_and_reconnect_at_the_same_path(emulator):
    handler = PortHandler(emulator.port)
    assert handler.openPort() and handler.setBaudRate(1_000_000)
    assert PH.ping(handler, 1)[1] == COMM_SUCCESS
    emulator.disconnect()
    assert not os.path.lexists(emulator.port)
    with pytest.raises((serial.SerialException, OSError)):
        handler.writePort(p2.encode(1, p2.PING))
        handler.readPort(11)
    handler.ser.close()
    emulator.reconnect()
    handler = PortHandler(emulator.port)
    assert handler.openPort() and handler.setBaudRate(1_000_000)
    assert PH.ping(handler, 1)[1] == COMM_SUCCESS
    handler.closePort()


def test_bus_watchdog_stops_a_silent_controller(port, emulator):
    assert PH.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert PH.write4ByteTxRx(port, 1, 112, 20)[0] == COMM_SUCCESS
    assert PH.write1ByteTxRx(port, 1, 98, 5) == (COMM_SUCCESS, 0)  # 100 ms
    assert PH.write4ByteTxRx(port, 1, 116, 4000) == (COMM_SUCCESS, 0)
    assert wait_for(lambda: emulator.value(1, 'bus_watchdog') == -1, timeout=1.0)
    stopped = emulator.value(1, 'present_position')
    assert 2048 < stopped < 4000
    assert PH.write4ByteTxRx(port, 1, 116, 3000) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)


@pytest.mark.parametrize('model, number, velocity_limit, gains', [
    ('XL330-M288', 1200, 445, (1600, 180, 0, 400)),
    ('XL330-M077', 1190, 1620, (400, 40, 400, 400)),
])
def test_xl330_control_table_is_the_e_manuals(model, number, velocity_limit, gains):
    """The XL330 items that differ from the XM430: units, limits, supply, gains, PWM Slope."""
    with DynamixelBusEmulator(ids=[6], model=model) as emu:
        handler = PortHandler(emu.port)
        assert handler.openPort() and handler.setBaudRate(1_000_000)
        try:
            assert PH.ping(handler, 6)[:2] == (number, COMM_SUCCESS)
            eeprom, result, _ = PH.readTxRx(handler, 6, 0, 64)
            assert result == COMM_SUCCESS
            word = [int.from_bytes(bytes(eeprom[a:a + 2]), 'little') for a in range(64)]
            assert word[32] == 70 and word[34] == 35  # 7.0 / 3.5 V, range 3.1..7.0 V
            assert word[38] == 1750 and word[44] == velocity_limit and word[48] == 4095
            assert eeprom[31] == 70 and eeprom[62] == 140 and eeprom[63] == 53
            ram = [PH.read2ByteTxRx(handler, 6, a)[0] for a in (76, 78, 82, 84)]
            assert tuple(ram) == gains
            assert PH.read2ByteTxRx(handler, 6, 144)[0] == 50  # powered at 5.0 V
            assert PH.read1ByteTxRx(handler, 6, 70)[0] == 0  # no input-voltage error
            assert PH.write2ByteTxRx(handler, 6, 38, 1751) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
            assert PH.write4ByteTxRx(handler, 6, 44, 2047) == (COMM_SUCCESS, 0)  # XM430: 1023
            assert PH.write1ByteTxRx(handler, 6, 8, 7) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
            assert PH.write1ByteTxRx(handler, 6, 13, 1) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
            assert PH.write1ByteTxRx(handler, 6, 13, 19) == (COMM_SUCCESS, p2.ERR_DATA_RANGE)
            assert PH.write1ByteTxRx(handler, 6, 13, 22) == (COMM_SUCCESS, 0)  # RC-PWM
            assert PH.ping(handler, 6)[1] == COMM_SUCCESS  # no RC signal: still Protocol 2.0
            assert PH.write2ByteTxRx(handler, 6, 102, 1750) == (COMM_SUCCESS, 0)
        finally:
            handler.closePort()
        with emu.lock:
            servo = emu.servo(6)
            servo.current_a = 0.25
            servo.refresh(time.monotonic())
            assert servo.get('present_current') == 250  # 1 mA units (XM430: 2.69 mA)
    with pytest.raises(GestureError, match=f'the {model} does not support 4500000 baud'):
        DynamixelBusEmulator(ids=[6], model=model, baud_rate=4_500_000)


def test_mixed_models_on_one_bus():
    """Per-ID models, as a dict or as (id, model) pairs; each servo on its own supply."""
    models = {1: 'XM430-W350', 14: 'XL330-M288', 7: 'XL330-M077'}
    with DynamixelBusEmulator(model=models) as emu:
        handler = PortHandler(emu.port)
        assert handler.openPort() and handler.setBaudRate(1_000_000)
        found, result = PH.broadcastPing(handler)
        voltages = [PH.read2ByteTxRx(handler, i, 144)[0] for i in (1, 7, 14)]
        handler.closePort()
    assert result == COMM_SUCCESS
    assert found == {1: [1020, 48], 7: [1190, 48], 14: [1200, 48]}
    assert voltages == [120, 50, 50]
    pairs = DynamixelBusEmulator(ids=[14, 1], model=[(1, 'XM430-W350'), (14, 'XL330-M288')])
    assert [(s.servo_id, s.model.name) for s in pairs.servos] == [
        (1, 'XM430-W350'), (14, 'XL330-M288')]
    with pytest.raises(GestureError, match=r'servo IDs 1-3 do not match .*\(1,14\)'):
        DynamixelBusEmulator(ids=[1, 2, 3], model={1: 'XM430-W350', 14: 'XL330-M288'})
    with pytest.raises(GestureError, match="unknown Dynamixel model 'XL320' for ID 2"):
        DynamixelBusEmulator(model={1: 'XM430-W350', 2: 'XL320'})


def test_every_model_of_the_bundled_joint_maps_is_emulated():
    """The emulator and the driver know the same models, and the bundled robots use them."""
    import gesture_node.drivers.dynamixel_table as driver
    assert set(tables.MODELS) <= set(driver.MODELS)
    for name, model in tables.MODELS.items():
        assert driver.MODELS[name].number == model.number
        assert driver.MODELS[name].current_unit_a * 1000 == pytest.approx(model.current_unit_ma)
    servos = bus_process.servos_of_joint_map('social_robot')
    assert {name for _, name in servos} <= set(tables.MODELS)
    assert bus_process.format_ids(i for i, _ in servos) == '1-15,21-25'


# -- command line ----------------------------------------------------------------------------

def test_parse_ids():
    assert bus_process.parse_ids('1-3,7') == [1, 2, 3, 7]
    for bad in ('x', '1-300', ''):
        with pytest.raises(GestureError):
            bus_process.parse_ids(bad)


def test_bad_emulator_settings_are_one_line_errors():
    with pytest.raises(GestureError, match='unknown Dynamixel model'):
        DynamixelBusEmulator(model='MX-28')
    with pytest.raises(GestureError, match='baud rate 1234'):
        DynamixelBusEmulator(baud_rate=1234)


def test_link_never_replaces_a_real_file(tmp_path):
    target = tmp_path / 'ttyUSB0'
    target.write_text('not a symlink')
    with pytest.raises(GestureError, match='refusing to replace'):
        DynamixelBusEmulator(ids=[1], link=str(target)).start()
    assert target.read_text() == 'not a symlink'


def test_joint_map_option_is_shorthand_for_its_ids_and_models(capsys):
    parser = bus_process.add_emulator_arguments(argparse.ArgumentParser())
    args = parser.parse_args(['--joint-map', 'social_robot', '--baud', '57600'])
    assert args.ids == '1-15,21-25' and args.model[6] == 'XL330-M288' and args.baud == 57600
    assert args.model == dict(bus_process.servos_of_joint_map('social_robot'))
    for wrong in (['--ids', '1-3', '--joint-map', 'social_robot'],
                  ['--model', 'XM430-W350', '--joint-map', 'social_robot'],
                  ['--joint-map', 'no_such_robot']):
        with pytest.raises(SystemExit):
            parser.parse_args(wrong)
    errors = capsys.readouterr().err
    assert 'give either --ids or --joint-map' in errors and "no bundled robot 'no_such_robot'" \
        in errors and 'not allowed with argument --model' in errors
    args = parser.parse_args(['--joint-map', 'social_robot', '--ids', '1-3'])  # ids after
    with pytest.raises(GestureError, match='do not match'):
        DynamixelBusEmulator(bus_process.parse_ids(args.ids), args.model)


def test_emulator_process_of_a_joint_map():
    with bus_process.EmulatorProcess(joint_map='social_robot') as proc:
        handler = PortHandler(proc.port)
        assert handler.openPort() and handler.setBaudRate(1_000_000)
        found, result = PH.broadcastPing(handler)
        handler.closePort()
    assert result == COMM_SUCCESS
    servos = bus_process.servos_of_joint_map('social_robot')
    assert {i: number for i, (number, _) in found.items()} == {
        i: tables.MODELS[name].number for i, name in servos}


def test_emulator_process_runs_like_the_cli():
    with bus_process.EmulatorProcess('4-5', 'XM430-W210') as proc:
        handler = PortHandler(proc.port)
        assert handler.openPort() and handler.setBaudRate(1_000_000)
        assert PH.ping(handler, 5)[:2] == (1030, COMM_SUCCESS)
        handler.closePort()
        process = proc.process
    assert process.returncode == 0
    assert not os.path.lexists(proc.port)


def test_velocity_mode_spins():
    servo = EmulatedServo(tables.MODELS['XM430-W350'], 1, 3)
    servo.write(11, b'\x01', 0.0)
    servo.write(64, b'\x01', 0.0)
    servo.write(104, (100).to_bytes(4, 'little'), 0.0)
    for k in range(250):
        servo.step(0.004, k * 0.004)
    assert servo.get('present_velocity') == 100
    assert servo.get('present_position') == pytest.approx(2048 + 100 * 15.633, rel=0.02)
    assert math.isclose(tables.VELOCITY_UNIT_TICKS, 15.633, rel_tol=1e-3)
