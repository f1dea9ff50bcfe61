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

"""Maestro driver core against the emulators: real pyserial on a pty, real pyusb on a backend."""

import errno
import math
import time

from hypothesis import given, settings, strategies as st
import pytest
import serial
import usb.core
import usb.util

from gesture_node.drivers.emulators.maestro import EmulatedMaestro, MaestroPty, SERIAL_OVERRUN
from gesture_node.drivers.emulators.maestro_usb import MaestroUsbBackend
from gesture_node.drivers.maestro import crc7, decode_errors, MaestroChannel, MaestroSerial
from gesture_node.drivers.maestro_usb import MaestroUsb
from gesture_node.errors import GestureError


class Clock:
    """A clock the test moves by hand."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def channels():
    return [MaestroChannel('head_pan', 0),
            MaestroChannel('jaw', 2, min_us=1200.0, max_us=1800.0)]


@pytest.fixture
def pty():
    with MaestroPty() as port:
        yield port


# -- the emulated firmware, byte for byte against the user's guide --

def test_crc7_matches_the_guide_example():
    assert crc7(bytes([0x83, 0x01])) == 0x17


def test_error_register_decodes_to_names():
    assert decode_errors(0) == []
    assert decode_errors(0x0211) == ['serial_signal', 'serial_protocol', 'bit_9']
    assert decode_errors(1 << 8) == ['script_program_counter']


def test_guide_examples_drive_the_emulated_firmware():
    maestro = EmulatedMaestro(channels=12)
    maestro.serial_bytes(bytes([0x84, 0x02, 0x70, 0x2E]))              # compact Set Target
    maestro.serial_bytes(bytes([0xAA, 0x0C, 0x04, 0x00, 0x70, 0x2E]))  # Pololu, device 12
    maestro.serial_bytes(bytes([0x87, 0x05, 0x0C, 0x01]))              # Set Speed 140
    maestro.serial_bytes(bytes([0x9F, 0x02, 0x03, 0x00, 0x00, 0x70, 0x2E]))
    assert maestro.target[:5] == [6000, 0, 6000, 0, 6000]
    assert maestro.speed[5] == 140
    maestro.serial_bytes(bytes([0xAA, 0x0B, 0x04, 0x01, 0x70, 0x2E]))  # for device 11
    assert maestro.target[1] == 0
    assert maestro.serial_bytes(bytes([0x90, 0x02])) == bytes([0x70, 0x17])   # 6000
    assert maestro.serial_bytes(bytes([0xA1])) == b'\x00\x00'


def test_malformed_packets_set_the_protocol_error_bit():
    cases = [bytes([0x84, 0x00, 0x70, 0x87, 0x00, 0x00, 0x00]),   # interrupted packet
             bytes([0x80]),                                       # unknown command
             bytes([0x05]),                                       # data byte, no command
             bytes([0x84, 0x06, 0x70, 0x2E]),                     # channel 6 on a Micro
             bytes([0x9F, 0x01, 0x00, 0x70, 0x2E])]               # Mini-only command
    for data in cases:
        maestro = EmulatedMaestro()
        maestro.serial_bytes(data)
        assert decode_errors(maestro.take_errors())[:1] == ['serial_protocol'], data.hex()
        assert maestro.errors == 0


def test_an_error_sends_every_channel_home():
    maestro = EmulatedMaestro(home_us=[1500.0, None, 0.0, 0.0, 0.0, 0.0])
    assert maestro.target[0] == 6000 and maestro.get_position(0) == 6000   # startup: go to
    maestro.set_target(0, 7000)
    maestro.set_target(1, 7000)
    maestro.set_target(2, 7000)
    reply = maestro.serial_bytes(bytes([0x84, 0x00, 0x70, 0xA1]))   # Get Errors interrupts
    assert maestro.target[:3] == [6000, 7000, 0]        # go to, ignore, off
    assert reply == bytes([1 << 4, 0]) and maestro.errors == 0


def test_targets_are_clamped_to_the_firmware_range_and_zero_is_off():
    maestro = EmulatedMaestro()
    maestro.set_target(0, 100)
    assert maestro.get_position(0) == 3968              # default min 992 us
    maestro.set_target(0, 16000)
    assert maestro.get_position(0) == 8000              # default max 2000 us
    maestro.set_target(0, 0)
    assert maestro.get_position(0) == 0


def test_speed_limit_matches_the_guide_example():
    # Speed 140 = 3.5 us/ms: 1000 us -> 1350 us takes 100 ms (5 servo periods).
    clock = Clock()
    maestro = EmulatedMaestro(clock=clock)
    maestro.set_target(0, 4000)                         # off -> on: jumps
    maestro.set_speed(0, 140)
    maestro.set_target(0, 5400)
    clock.now += 0.050
    assert maestro.get_position(0) == 4000 + 2 * 280 and maestro.moving()
    clock.now += 0.030
    assert maestro.get_position(0) == 4000 + 4 * 280 and maestro.moving()
    clock.now += 0.020
    assert maestro.get_position(0) == 5400 and not maestro.moving()


def test_acceleration_ramps_up_and_slows_down_onto_the_target():
    # Acceleration 4 = 1250 us/s^2 = 2 quarter-us per (20 ms)^2.
    clock = Clock()
    maestro = EmulatedMaestro(clock=clock)
    maestro.set_target(0, 4000)
    maestro.set_acceleration(0, 4)
    maestro.set_target(0, 8000)
    positions = [maestro.get_position(0)]
    while maestro.moving() and len(positions) < 200:
        clock.now += 0.020
        positions.append(maestro.get_position(0))
    steps = [b - a for a, b in zip(positions, positions[1:])]
    assert positions[-1] == 8000 and max(positions) == 8000
    assert min(steps) >= 0 and steps[:4] == [2, 4, 6, 8]
    # the last period lands on the target: at most 1.5 x the limit, plus integer rounding
    assert max(abs(b - a) for a, b in zip(steps, steps[1:])) <= 1.5 * 2 + 2
    assert abs(len(steps) - 2 * math.sqrt(4000 / 2)) <= 3               # t = 2 sqrt(d / a)


# -- channel range --

def test_channel_clamps_pulse_widths_to_its_range():
    jaw = channels()[1]
    assert jaw.to_target(1500.0) == 6000
    assert jaw.to_target(1436.25) == 5745
    assert jaw.to_target(10.0) == 4 * 1200 and jaw.to_target(1e9) == 4 * 1800


@pytest.mark.parametrize('kwargs, message', [
    ({'channel': 24}, 'channel must be an integer 0..23'),
    ({'min_us': 2000.0, 'max_us': 1000.0}, 'min_us < max_us'),
    ({'max_us': 5000.0}, 'max_us <= 4095.75'),
    ({'min_us': math.nan}, 'finite numbers'),
])
def test_channel_refuses_bad_settings(kwargs, message):
    with pytest.raises(GestureError, match=message):
        MaestroChannel(**{'name': 'pan', 'channel': 0, **kwargs})


@settings(max_examples=50, deadline=None)
@given(low=st.floats(100.0, 3000.0), width=st.floats(0.25, 1000.0), us=st.floats(-1e6, 1e6))
def test_targets_never_leave_the_channel_range(low, width, us):
    channel = MaestroChannel('j', 0, low, low + width)
    assert low * 4 <= channel.to_target(us) <= (low + width) * 4


# -- MaestroSerial: real pyserial on the pty emulator --

def test_serial_goals_positions_and_relax_on_close(pty):
    with MaestroSerial(pty.port, channels()) as maestro:
        commanded = maestro.write_goals({'head_pan': 1500.0, 'jaw': 1436.25})
        pty.drain()
        assert bytes([0x84, 0x00, 0x70, 0x2E]) in pty.received      # the guide's bytes
        assert pty.maestro.target[0] == 6000
        assert pty.maestro.target[2] == 5745
        widths = maestro.read_pulse_widths()
        assert widths == {'head_pan': 1500.0, 'jaw': 1436.25}
        assert commanded['jaw'] == widths['jaw']
        assert maestro.get_errors() == []
    pty.drain()
    assert pty.maestro.target[0] == 0 and pty.maestro.target[2] == 0   # relaxed
    assert maestro.diagnostics()['connected'] == 'false'


def test_serial_goals_are_clamped_to_the_channel_range(pty):
    with MaestroSerial(pty.port, channels()) as maestro:
        commanded = maestro.write_goals({'jaw': 10.0})
        pty.drain()
        assert pty.maestro.target[2] == 4 * 1200
        assert commanded['jaw'] == 1200.0
        maestro.write_goals({'jaw': 1e9})
        pty.drain()
        assert pty.maestro.target[2] == 4 * 1800
        with pytest.raises(GestureError, match="no Maestro channel named 'nose'"):
            maestro.write_goals({'nose': 1500.0})
        with pytest.raises(GestureError, match='finite pulse width'):
            maestro.write_goals({'jaw': math.nan})


def test_serial_speed_and_acceleration_limit_motion(pty):
    with MaestroSerial(pty.port, channels()) as maestro:
        maestro.write_goals({'head_pan': 1000.0})                          # jumps
        maestro.set_speed({'head_pan': 140 * 25.0})                        # 140 units
        pty.drain()
        assert pty.maestro.speed[0] == 140
        maestro.write_goals({'head_pan': 1350.0})                          # 100 ms
        assert maestro.is_moving()
        assert 1000.0 <= maestro.read_pulse_widths()['head_pan'] < 1350.0
        time.sleep(0.3)
        assert not maestro.is_moving()
        assert maestro.read_pulse_widths()['head_pan'] == 1350.0
        maestro.set_acceleration(4 * 312.5)                                # all channels
        pty.drain()
        assert pty.maestro.acceleration[0] == pty.maestro.acceleration[2] == 4
        maestro.set_acceleration({'jaw': 1e9})
        maestro.set_speed({'jaw': 1e-9})
        pty.drain()
        assert pty.maestro.acceleration[2] == 255 and pty.maestro.speed[2] == 1   # never 0
        maestro.set_speed(0.0)
        pty.drain()
        assert pty.maestro.speed[0] == pty.maestro.speed[2] == 0           # unlimited
        with pytest.raises(GestureError, match='must be a number >= 0'):
            maestro.set_speed(-1.0)


def test_serial_errors_on_malformed_bytes_are_decoded_and_cleared(pty):
    with MaestroSerial(pty.port, channels()) as maestro:
        maestro.write_goals({'head_pan': 1500.0})
        with serial.Serial(pty.port, timeout=0.1) as raw:
            raw.write(bytes([0x84, 0x00, 0x70, 0x87, 0x00, 0x00, 0x00]))
        assert maestro.get_errors() == ['serial_protocol']
        assert maestro.get_errors() == []
        assert maestro.read_pulse_widths()['head_pan'] == 0.0     # the error turned it off


def test_serial_pololu_protocol_with_crc():
    with MaestroPty(crc=True, home_us=None) as crc_pty:
        with MaestroSerial(crc_pty.port, channels(), device_number=12, crc=True) as maestro:
            maestro.write_goals({'head_pan': 1500.0})
            crc_pty.drain()
            assert crc_pty.maestro.target[0] == 6000
            assert maestro.read_pulse_widths()['head_pan'] == 1500.0
            with serial.Serial(crc_pty.port, timeout=0.1) as raw:
                raw.write(bytes([0x84, 0x00, 0x58, 0x36, 0x00]))    # 7000 with a bad CRC
            assert maestro.get_errors() == ['serial_crc']
            assert crc_pty.maestro.target[0] == 6000                 # packet ignored
        with pytest.raises(GestureError, match='no reply .* Get Errors'):
            MaestroSerial(crc_pty.port, channels()).open()           # CRC missing


def test_serial_absent_port():
    with pytest.raises(GestureError, match='cannot open Maestro serial port /nonexistent/'
                                           'ttyACM9: No such file or directory'):
        MaestroSerial('/nonexistent/ttyACM9', channels()).open()


def test_serial_port_held_by_another_driver(pty):
    with MaestroSerial(pty.port, channels()):
        with pytest.raises(GestureError, match='in use by another program'):
            MaestroSerial(pty.port, channels()).open()


def test_serial_silent_device(pty):
    pty.no_reply = True
    with pytest.raises(GestureError, match='no reply from the Maestro .* Command Port'):
        MaestroSerial(pty.port, channels()).open()
    pty.no_reply = False
    with MaestroSerial(pty.port, channels()) as maestro:
        pty.no_reply = True
        with pytest.raises(GestureError, match='no reply .* to Get Position'):
            maestro.read_pulse_widths()
        assert maestro.connected
        pty.no_reply = False


def test_serial_disconnect_mid_run(pty):
    maestro = MaestroSerial(pty.port, channels()).open()
    maestro.write_goals({'head_pan': 1600.0})
    pty.disconnect()
    with pytest.raises(GestureError, match=f'Maestro on {pty.port} disconnected'):
        maestro.write_goals({'head_pan': 1700.0})
    assert not maestro.connected
    assert 'disconnected' in maestro.diagnostics()['last_error']
    with pytest.raises(GestureError, match='is disconnected'):
        maestro.read_pulse_widths()
    maestro.close()                                       # nothing left to relax: quiet
    with pytest.raises(GestureError, match='is not open'):
        maestro.write_goals({'head_pan': 1500.0})


def test_driver_refuses_bad_channel_lists():
    with pytest.raises(GestureError, match='repeated channel'):
        MaestroSerial('/dev/null', [MaestroChannel('a', 1), MaestroChannel('b', 1)])
    with pytest.raises(GestureError, match='repeated name'):
        MaestroUsb([MaestroChannel('a', 1), MaestroChannel('a', 2)])
    with pytest.raises(GestureError, match='one or more'):
        MaestroUsb([])


# -- MaestroUsb: real pyusb on the emulated backend --

def test_real_pyusb_finds_and_talks_to_the_backend():
    maestro = EmulatedMaestro(serial_number='00123456')
    dev = usb.core.find(idVendor=0x1FFB, backend=MaestroUsbBackend(maestro))
    assert (dev.idVendor, dev.idProduct) == (0x1FFB, 0x0089)
    assert dev.serial_number == '00123456'
    assert 'Micro Maestro 6' in usb.util.get_string(dev, dev.iProduct)
    dev.set_configuration()
    assert [intf.bInterfaceClass for intf in dev.get_active_configuration()] == [0xFF]
    assert len(dev.ctrl_transfer(0x80, 6, 0x0100, 0, 18)) == 18     # device descriptor
    dev.ctrl_transfer(0x40, 0x85, 6000, 1)                           # REQUEST_SET_TARGET
    dev.ctrl_transfer(0x40, 0x84, 30, 1)                             # speed
    dev.ctrl_transfer(0x40, 0x84, 7, 1 | 0x80)                       # acceleration
    variables = dev.ctrl_transfer(0xC0, 0x83, 0, 0, 140)             # REQUEST_GET_VARIABLES
    assert len(variables) == 140
    assert list(variables[98 + 7:98 + 14]) == [0x70, 0x17, 0x70, 0x17, 30, 0, 7]
    with pytest.raises(usb.core.USBError) as stalled:
        dev.ctrl_transfer(0xC0, 0x87, 0, 0, 42)       # Mini-only request on a Micro
    assert stalled.value.errno == errno.EPIPE


def test_usb_goals_limits_positions_errors_and_relax():
    emulated = EmulatedMaestro()
    backend = MaestroUsbBackend(emulated)
    with MaestroUsb(channels(), backend=backend) as maestro:
        assert maestro.describe() == 'Micro Maestro 6 00012345 on USB'
        maestro.write_goals({'head_pan': 1691.0, 'jaw': 10.0})
        assert emulated.target[0] == 4 * 1691
        assert emulated.target[2] == 4 * 1200
        assert maestro.read_pulse_widths()['head_pan'] == 1691.0
        maestro.set_speed({'head_pan': 140 * 25.0})
        maestro.set_acceleration({'jaw': 4 * 312.5})
        assert emulated.speed[0] == 140 and emulated.acceleration[2] == 4
        maestro.write_goals({'head_pan': 1500.0})
        assert maestro.is_moving()
        time.sleep(0.3)
        assert not maestro.is_moving()
        emulated.flag_error(SERIAL_OVERRUN)
        assert maestro.get_errors() == ['serial_overrun']
        assert maestro.get_errors() == []
        maestro.write_goals({'head_pan': 1500.0})
    assert emulated.target[0] == emulated.target[2] == 0


def test_usb_mini_maestro_reads_servo_settings():
    emulated = EmulatedMaestro(channels=12, serial_number='00000012')
    with MaestroUsb([MaestroChannel('wrist', 11)], backend=MaestroUsbBackend(emulated)) as m:
        m.write_goals({'wrist': 1564.0})
        assert m.read_pulse_widths()['wrist'] == 1564.0
        assert m.describe().startswith('Mini Maestro 12')


def test_usb_maestro_not_found():
    with pytest.raises(GestureError, match=r'no Maestro found on USB \(vendor 0x1ffb\)$'):
        MaestroUsb(channels(), backend=MaestroUsbBackend()).open()
    backend = MaestroUsbBackend(EmulatedMaestro(serial_number='00000001'),
                                EmulatedMaestro(serial_number='00000002'))
    with pytest.raises(GestureError, match='with serial number 00000009 .*found 00000001, '
                                           '00000002'):
        MaestroUsb(channels(), serial_number='00000009', backend=backend).open()
    with pytest.raises(GestureError, match='2 Maestros on USB .* choose one'):
        MaestroUsb(channels(), backend=backend).open()
    with MaestroUsb(channels(), serial_number='00000002', backend=backend) as maestro:
        maestro.write_goals({'head_pan': 1500.0})
    assert backend.maestros[1].target[0] == 0
    with pytest.raises(GestureError, match="'wrist' is 7, but a Micro Maestro 6 has channels "
                                           '0..5'):
        MaestroUsb([MaestroChannel('wrist', 7)], serial_number='00000001',
                   backend=backend).open()


def test_usb_unplug_and_silence_mid_run():
    emulated = EmulatedMaestro()
    backend = MaestroUsbBackend(emulated)
    maestro = MaestroUsb(channels(), backend=backend).open()
    backend.no_reply = True
    with pytest.raises(GestureError, match='did not answer set target within 500 ms'):
        maestro.write_goals({'head_pan': 1500.0})
    backend.no_reply = False
    maestro.write_goals({'head_pan': 1500.0})
    backend.unplug()
    with pytest.raises(GestureError, match='00012345 on USB disconnected: .*No such device'):
        maestro.read_pulse_widths()
    assert maestro.diagnostics()['connected'] == 'false'
    maestro.close()
    assert emulated.target[0] == 6000        # unplugged: nothing could relax it
