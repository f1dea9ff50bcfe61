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

"""The Dynamixel driver core (real dynamixel_sdk) against the emulated bus."""

import math
import os
import threading
import time

from hypothesis import given, settings, strategies as st
import pytest

from gesture_node.drivers.dynamixel import DynamixelBus
from gesture_node.drivers.dynamixel_table import JointConfig
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.dynamixel_tables import ERROR_OVERLOAD
from gesture_node.drivers.realtime import realtime
from gesture_node.drivers.servo_drivers import CycleThread
from gesture_node.errors import GestureError

IDS = (1, 2, 3, 4)


def make_bus(*args, **kwargs):
    """
    Make a DynamixelBus with timeouts that a loaded test machine does not trip.

    The emulator answers from a thread of this process: with two CPU hogs beside the suite its
    reply came later than the 82 ms packet timeout of a 40 ms latency timer. 150 ms gives 302 ms;
    only the tests of a silent servo wait it out.
    """
    kwargs.setdefault('latency_timer_ms', 150.0)
    return DynamixelBus(*args, **kwargs)


def joints(ids=IDS, **kwargs):
    return [JointConfig(f'j{i}', i, **kwargs) for i in ids]


@pytest.fixture
def emulator():
    with DynamixelBusEmulator(ids=IDS) as emu:
        yield emu


@pytest.fixture
def bus(emulator):
    with make_bus(emulator.port, 1_000_000, joints(), probe_interval_s=0.2) as dxl:
        yield dxl


def wait_for(condition, timeout=3.0):
    deadline = time.monotonic() + 3 * timeout        # x3: a loaded machine still gets there
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


# -- units -----------------------------------------------------------------------------------

def test_rad_ticks_with_offset_and_direction():
    plain = JointConfig('a', 1)
    assert plain.to_ticks(0.0) == 2048
    assert plain.to_ticks(math.pi / 2) == 3072
    shifted = JointConfig('b', 2, offset_rad=math.pi / 4, direction=-1)
    assert shifted.to_ticks(0.0) == 2560
    assert shifted.to_ticks(math.pi / 4) == 2048
    assert shifted.to_rad(2560) == pytest.approx(0.0)
    assert shifted.tick_range() == (1536, 3584)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.sampled_from([1, -1]))
def test_rad_ticks_round_trip(rad, offset, direction):
    joint = JointConfig('a', 1, offset_rad=offset, direction=direction)
    assert joint.to_rad(joint.to_ticks(rad)) == pytest.approx(rad, abs=math.pi / 4096 + 1e-9)


def test_bad_joint_configs():
    with pytest.raises(GestureError, match='unique'):
        DynamixelBus('/dev/null', 1_000_000, [JointConfig('a', 1), JointConfig('a', 2)])
    with pytest.raises(GestureError, match='direction'):
        DynamixelBus('/dev/null', 1_000_000, [JointConfig('a', 1, direction=2)])
    with pytest.raises(GestureError, match='unknown model'):
        DynamixelBus('/dev/null', 1_000_000, [JointConfig('a', 1, model='AX-12')])


# -- open ------------------------------------------------------------------------------------

def test_open_configures_the_servos(bus, emulator):
    assert wait_for(lambda: emulator.value(4, 'profile_velocity') == bus.profile_velocity)
    assert bus.profile_velocity == round(3.0 / (0.229 * 2 * math.pi / 60))
    assert emulator.value(1, 'profile_acceleration') == bus.profile_acceleration
    assert emulator.value(2, 'return_delay_time') == 0
    assert not bus.torque_enabled


def test_absent_port():
    bus = DynamixelBus('/tmp/gesture_no_such_port', 1_000_000, joints())
    with pytest.raises(GestureError, match='cannot open serial port /tmp/gesture_no_such_port: '
                                           'no such file or directory'):
        bus.connect()


def test_busy_port(bus, emulator):
    with pytest.raises(GestureError, match='busy'):
        make_bus(emulator.port, 1_000_000, joints()).connect()


def test_missing_id_is_named(emulator):
    bus = make_bus(emulator.port, 1_000_000, joints((1, 2, 9)))
    with pytest.raises(GestureError, match=r'servo ID 9 \(j9\) did not answer'):
        bus.connect()
    assert bus.port is None


def test_wrong_baud_rate_suggests_a_baud_check(emulator):
    with pytest.raises(GestureError, match='no servo answered .* check the baud rate'):
        make_bus(emulator.port, 57600, joints()).connect()


def test_limits_outside_the_servo_range(emulator):
    with emulator.lock:
        emulator.servo(3).store('max_position_limit', 3000)  # about +1.46 rad
    bus = make_bus(emulator.port, 1_000_000, joints(max_rad=1.6))
    with pytest.raises(GestureError, match=r'joint j3 \(ID 3\).*outside the servo position '
                                           r'limits \[0, 3000\]'):
        bus.connect()


def test_wrong_model(emulator):
    config = joints((1, 2)) + [JointConfig('j3', 3, model='XL430-W250')]
    with pytest.raises(GestureError, match='joint j3 .* is a XM430-W350, the config says '
                                           'XL430-W250'):
        make_bus(emulator.port, 1_000_000, config).connect()


def test_status_return_level_1_and_0(emulator):
    with emulator.lock:
        emulator.servo(2).store('status_return_level', 1)
    with make_bus(emulator.port, 1_000_000, joints()) as bus:
        assert emulator.value(2, 'return_delay_time') == 0  # written without a status packet
        bus.torque(True)
        emulator.set_hardware_error(2, 0x20)
        assert bus.read_state().joints['j2'].hardware_error == 0x20
        bus.reboot('j2')
        assert bus.status_levels[2] == 2  # RAM is back at its initial values
        assert bus.read_state().errors == {}
    with emulator.lock:
        emulator.servo(3).store('status_return_level', 0)
    with pytest.raises(GestureError, match=r'ID 3\) answers PING but not READ .* Status '
                                           r'Return Level \(68\) 0'):
        make_bus(emulator.port, 1_000_000, joints()).connect()


def test_profile_above_the_velocity_limit(emulator):
    with pytest.raises(GestureError, match='exceeds the servo velocity limit'):
        make_bus(emulator.port, 1_000_000, joints(), profile_velocity_rad_s=6.0).connect()


# -- commands and state ----------------------------------------------------------------------

def test_goals_move_the_joints(bus, emulator):
    bus.torque(True)
    goals = {'j1': 0.5, 'j2': -0.5, 'j3': 0.0, 'j4': 1.0}
    bus.write_goals(goals)

    def arrived():
        state = bus.read_state()
        return all(abs(state.joints[n].position - g) < 0.01 for n, g in goals.items())
    assert wait_for(arrived)
    state = bus.read_state()
    assert state.errors == {}
    j1 = state.joints['j1']
    assert j1.voltage == pytest.approx(12.0) and j1.temperature >= 25
    assert math.isfinite(j1.current) and math.isnan(j1.load)
    assert emulator.value(4, 'goal_position') == 2048 + 652


def test_mixed_models_on_one_bus():
    """XM540, XM430, XL430 and XL330 on one bus: each checked and decoded in its own units."""
    models = {1: 'XM540-W270', 2: 'XM430-W350', 5: 'XL430-W250', 6: 'XL330-M288',
              7: 'XL330-M077'}
    config = [JointConfig(f'j{i}', i, model=name) for i, name in models.items()]
    with DynamixelBusEmulator(model=models) as emulator:
        with make_bus(emulator.port, 1_000_000, config) as bus:
            bus.torque(True)
            bus.write_goals({'j1': 0.2, 'j6': 0.4, 'j7': -0.4})
            assert wait_for(lambda: abs(bus.read_state().joints['j7'].position + 0.4) < 0.01)
            for i in models:
                emulator.overload(i, after_s=60.0)  # stalled: current at its limit
            time.sleep(0.05)
            state = bus.read_state().joints
    assert state['j6'].current == pytest.approx(1.750)  # Current Limit 1750 x 1 mA
    assert state['j7'].current == pytest.approx(1.750)
    assert state['j1'].current == pytest.approx(2047 * 0.00269)  # XM540: 2047 x 2.69 mA
    assert state['j2'].current == pytest.approx(1193 * 0.00269)
    assert math.isnan(state['j5'].current) and state['j5'].load == pytest.approx(1.0)
    assert state['j6'].voltage == pytest.approx(5.0) and state['j1'].voltage == pytest.approx(12)
    assert state['j6'].position == pytest.approx(0.4, abs=0.01)


def test_goals_are_clamped_and_checked(bus, emulator):
    bus.torque(True)
    bus.write_goals({'j1': 5.0})
    assert bus.clamped == 1
    assert wait_for(lambda: emulator.value(1, 'goal_position') == 3072)
    with pytest.raises(GestureError, match="unknown joint 'elbow'"):
        bus.write_goals({'elbow': 0.1})
    with pytest.raises(GestureError, match='not a finite number'):
        bus.write_goals({'j2': float('nan')})


def test_velocity_sign_follows_direction(emulator):
    config = [JointConfig('a', 1, direction=-1), JointConfig('b', 2)]
    with make_bus(emulator.port, 1_000_000, config) as bus:
        bus.torque(True)
        bus.write_goals({'a': 0.8, 'b': 0.8})
        time.sleep(0.15)
        state = bus.read_state().joints
        assert state['a'].velocity > 1.0 and state['b'].velocity > 1.0
        assert emulator.value(1, 'present_velocity') < 0


def test_close_turns_torque_off(emulator):
    bus = make_bus(emulator.port, 1_000_000, joints())
    bus.connect()
    bus.torque(True)
    assert wait_for(lambda: all(emulator.value(i, 'torque_enable') == 1 for i in IDS))
    bus.close()
    assert wait_for(lambda: all(emulator.value(i, 'torque_enable') == 0 for i in IDS))
    bus.close()  # twice is fine
    with pytest.raises(GestureError, match='not open'):
        bus.read_state()


# -- faults ----------------------------------------------------------------------------------

def test_silent_servo_goes_stale_while_others_move(bus, emulator):
    bus.torque(True)
    emulator.set_no_reply(3)
    bus.write_goals({'j1': 0.6, 'j2': 0.6, 'j3': 0.6, 'j4': 0.6})
    state = bus.read_state()
    assert state.joints['j3'].stale and not state.joints['j1'].stale
    assert 'no reply' in state.errors[3] and set(state.errors) == {3}
    timeouts = bus.health[3].timeouts
    for _ in range(10):
        state = bus.read_state()
    assert bus.health[3].timeouts == timeouts  # stale: left out of the reads, no more timeouts
    assert state.joints['j3'].missed >= 10
    assert wait_for(lambda: abs(bus.read_state().joints['j4'].position - 0.6) < 0.01)
    assert bus.health[3].timeouts >= 1
    emulator.set_no_reply(3, False)
    assert wait_for(lambda: not bus.read_state().joints['j3'].stale)
    # It missed the goal while cut off; torque came back holding where it was.
    assert wait_for(lambda: abs(bus.read_state().joints['j3'].position) < 0.01)
    assert bus.read_state().errors == {}
    assert emulator.value(3, 'torque_enable') == 1


def test_stopping_cuts_the_retries_of_a_cycle_short(bus, emulator):
    """Shutting down: a failed sync read is not followed by per-servo reads or probes."""
    bus.torque(True)
    emulator.set_no_reply(2)
    bus.stopping.set()
    state = bus.read_state()
    assert all(h.timeouts == 0 and not h.stale for h in bus.health.values())
    assert set(state.errors) <= {2} and state.joints['j1'].position == pytest.approx(0.0, abs=0.01)
    bus.stopping.clear()
    assert bus.read_state().joints['j2'].stale and bus.health[2].timeouts == 1


def test_corrupted_status_is_counted_and_retried(bus, emulator):
    emulator.corrupt_crc(2, 1)
    state = bus.read_state()
    assert 'corrupt' in state.errors[2].lower() or 'incorrect' in state.errors[2].lower()
    assert bus.health[2].corrupt == 1
    assert not state.joints['j2'].stale and state.joints['j2'].missed == 0
    assert bus.read_state().errors == {}


def test_hardware_error_is_reported_and_cleared_by_reboot(bus, emulator):
    bus.torque(True)
    emulator.set_hardware_error(4, 0x10)
    state = bus.read_state()
    assert state.joints['j4'].hardware_error == 0x10
    assert state.errors[4] == 'hardware error: electrical shock'
    assert emulator.value(4, 'torque_enable') == 0
    bus.reboot('j4')
    assert wait_for(lambda: emulator.value(4, 'torque_enable') == 1)
    state = bus.read_state()
    assert state.joints['j4'].hardware_error == 0 and state.errors == {}


def test_overload_is_reported(bus, emulator):
    bus.torque(True)
    emulator.overload(2, after_s=0.1)
    assert wait_for(lambda: bus.read_state().joints['j2'].hardware_error == ERROR_OVERLOAD)
    assert 'overload' in bus.read_state().errors[2]
    assert bus.diagnostics()['j2']['hardware_error'] == 'overload'


def test_disconnect_then_reconnect(bus, emulator):
    bus.torque(True)
    emulator.disconnect()
    with pytest.raises(GestureError, match='lost'):
        bus.read_state()
    with pytest.raises(GestureError, match='cannot open serial port'):
        bus.reconnect()
    emulator.reconnect()
    with emulator.lock:  # as if the servos had lost power too
        for i in IDS:
            emulator.servo(i).power_on(time.monotonic())
    assert bus.reconnect() == list(IDS)
    assert wait_for(lambda: all(emulator.value(i, 'torque_enable') == 1 for i in IDS))
    assert emulator.value(1, 'profile_velocity') == bus.profile_velocity
    assert bus.read_state().errors == {}


def test_a_cycle_thread_drives_the_bus_through_a_disconnect(bus, emulator):
    """The driver nodes' bus loop (CycleThread) around the bus: write, read, reconnect."""
    bus.torque(True)
    states, reconnects = [], []

    def cycle(t):
        try:
            if bus.port_lost:
                reconnects.append(bus.reconnect())
            bus.write_goals({'j1': 0.2})
            states.append(bus.read_state())
        except GestureError:
            if not bus.port_lost:
                raise
            states.append(None)
        return len(states) < 90 or states[-1] is None
    loop = CycleThread(50.0, cycle, 'bus test')
    cut = threading.Timer(0.3, emulator.disconnect)
    plug = threading.Timer(0.6, emulator.reconnect)
    loop.start()
    cut.start()
    plug.start()
    cut.join()
    plug.join()
    assert wait_for(lambda: not loop.running, timeout=20.0)
    loop.stop()
    assert len(reconnects) >= 1
    assert None in states and states[-1] is not None and states[-1].errors == {}


def test_realtime_priority_is_restored():
    before = os.sched_getscheduler(0)
    with realtime(None) as refused:
        assert refused is None and os.sched_getscheduler(0) == before
    with realtime(5) as refused:
        if refused is None:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        else:
            assert 'refused' in refused
    assert os.sched_getscheduler(0) == before
