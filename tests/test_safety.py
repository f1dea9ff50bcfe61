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

"""Safety filter, watchdog, jitter buffer: limits hold whatever the input."""

import math
import random

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.robot.safety import JitterBuffer, JointLimits, SafetyFilter, ServoLoop, Watchdog
from gesture_node.robot.urdf_model import RobotModel

TOL = 1e-6
NAMES = ('a', 'b', 'c')
WILD = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                 st.floats(-10.0, 10.0), st.sampled_from([math.nan, math.inf, -math.inf]))


def _limits():
    return JointLimits(NAMES, [-1.0, 0.0, -0.2], [1.0, 0.5, 3.0], [2.0, 0.7, 5.0],
                       [10.0, 3.0, 40.0], [0.0, 0.1, 2.9])


@st.composite
def limits_strategy(draw):
    n = draw(st.integers(1, 3))
    lower = [draw(st.floats(-3.0, 1.0)) for _ in range(n)]
    upper = [lo + draw(st.floats(0.01, 4.0)) for lo in lower]
    rest = [lo + draw(st.floats(0.0, 1.0)) * (hi - lo) for lo, hi in zip(lower, upper)]
    return JointLimits([f'j{i}' for i in range(n)], lower, upper,
                       [draw(st.floats(0.05, 10.0)) for _ in range(n)],
                       [draw(st.floats(0.5, 200.0)) for _ in range(n)], rest)


def _steps(names):
    target = st.dictionaries(st.sampled_from(names), WILD)
    return st.lists(st.tuples(st.one_of(st.none(), target), st.floats(1e-3, 0.2)),
                    min_size=1, max_size=60)


def check_run(limits, filt, steps):
    """Run ``steps`` through ``filt``; assert position, velocity and acceleration limits."""
    q = np.array([filt.positions[i] for i in range(len(limits))])
    v = np.zeros(len(limits))
    for targets, dt in steps:
        out = filt.step(targets, dt)
        q_new = np.array([out[n] for n in limits.names])
        assert np.all(np.isfinite(q_new))
        assert np.all(q_new >= limits.lower) and np.all(q_new <= limits.upper)
        v_new = (q_new - q) / dt
        assert np.all(np.abs(v_new) <= limits.max_velocity * (1 + TOL))
        assert np.all(np.abs(v_new - v) / dt <= limits.max_acceleration * (1 + TOL))
        q, v = q_new, v_new


@settings(max_examples=50, deadline=None)
@given(limits_strategy().flatmap(lambda lim: st.tuples(st.just(lim), _steps(lim.names))))
def test_limits_hold_for_any_input(case):
    limits, steps = case
    check_run(limits, SafetyFilter(limits, 60.0), steps)


@settings(max_examples=50, deadline=None)
@given(_steps(NAMES), st.floats(0.0, 0.3))
def test_limits_hold_with_smoothing(steps, smoothing_s):
    check_run(_limits(), SafetyFilter(_limits(), 100.0, smoothing_s=smoothing_s), steps)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([-5.0, 5.0, math.nan]), st.floats(1e-3, 0.05)),
                min_size=1, max_size=200))
def test_bang_bang_targets_at_full_speed_never_overshoot(steps):
    """Targets jumping between beyond-the-limits values: the braking-distance case."""
    limits = _limits()
    check_run(limits, SafetyFilter(limits, 60.0), [({n: x for n in NAMES}, dt)
                                                   for x, dt in steps])


SOCIAL_LIMITS = JointLimits.from_joint_map(load_joint_map('social_robot'))


@settings(max_examples=50, deadline=None)
@given(_steps(SOCIAL_LIMITS.names))
def test_social_robot_limits_hold(steps):
    check_run(SOCIAL_LIMITS, SafetyFilter(SOCIAL_LIMITS, 60.0), steps)


def test_reaches_a_target_in_minimum_time_and_stays():
    limits = _limits()
    filt = SafetyFilter(limits, 100.0)
    dt, distance = 0.01, 0.9       # joint a: 0 -> 0.9 at vmax 2, amax 10
    steps = 0
    while abs(filt.step({'a': 0.9}, dt)['a'] - 0.9) > 1e-9:
        steps += 1
        assert steps < 1000
    vmax, amax = 2.0, 10.0
    optimal = distance / vmax + vmax / amax           # trapezoid: 0.65 s
    assert optimal - dt <= steps * dt <= optimal + 0.05
    for _ in range(100):
        assert filt.step(None, dt)['a'] == pytest.approx(0.9, abs=1e-12)
    assert abs(filt.velocities[0]) < 1e-9


def test_fast_joint_brakes_before_the_limit():
    limits = _limits()
    filt = SafetyFilter(limits, 100.0)
    filt.reset({'c': -0.2})
    positions = [filt.step({'c': 1e9}, 0.01)['c'] for _ in range(200)]
    assert max(positions) <= 3.0 and positions[-1] == pytest.approx(3.0, abs=1e-9)
    assert max(np.diff(positions)) == pytest.approx(0.01 * 5.0, rel=1e-6)   # it got to vmax


def test_nan_target_holds_and_counts_a_fault():
    limits = _limits()
    filt = SafetyFilter(limits, 100.0)
    for _ in range(20):
        filt.step({'a': 1.0}, 0.01)
    moving_at = filt.commands()['a']
    assert filt.velocities[0] > 1.0
    stops = [filt.step({'a': math.nan, 'b': 0.3}, 0.01)['a'] for _ in range(100)]
    assert filt.faults == {'a': 100, 'b': 0, 'c': 0}
    assert stops[-1] == pytest.approx(stops[-2], abs=1e-12)           # it stopped
    v = filt.velocities[0]
    assert abs(v) < 1e-12 and moving_at < stops[-1] < 1.0            # where braking ended
    assert filt.commands()['b'] == pytest.approx(0.3)
    filt.step({'a': 'not a number'}, 0.01)
    assert filt.faults['a'] == 101


def test_missing_joints_and_none_keep_their_targets():
    limits = _limits()
    filt = SafetyFilter(limits, 50.0)
    filt.step({'a': 0.5, 'b': 0.4, 'zz': 1.0})
    for _ in range(100):
        out = filt.step(None) if _ % 2 else filt.step({'c': 1.0})
    assert out == pytest.approx({'a': 0.5, 'b': 0.4, 'c': 1.0})
    assert filt.ignored == {'zz'}


def test_bad_clock_steps_change_nothing():
    limits = _limits()
    filt = SafetyFilter(limits, 50.0)
    start = filt.commands()
    for dt in (0.0, -0.1, math.nan, math.inf):
        assert filt.step({'a': 1.0}, dt) == start
    assert filt.clock_faults == 3
    for _ in range(5):
        assert filt.step({'a': 1.0}, 1e-5) == start       # too short: merged
    assert filt.step({'a': 1.0}, 0.01 - 5e-5)['a'] > 0.0   # ... into the next step
    with pytest.raises(GestureError, match='targets must be a dict'):
        filt.step([1.0, 2.0])


def test_reset_starts_from_measured_positions_clipped():
    filt = SafetyFilter(_limits(), 50.0)
    filt.reset({'a': 0.3, 'b': 9.0, 'c': math.nan, 'other': 1.0})
    assert filt.commands() == {'a': 0.3, 'b': 0.5, 'c': 2.9}


def test_joint_limits_from_map_and_urdf():
    joint_map = load_joint_map('small_servo_robot')
    limits = JointLimits.from_joint_map(joint_map)
    assert limits.names == list(joint_map.joints)
    assert limits.rest_pose()['left_elbow'] == pytest.approx(0.416)
    assert limits.upper[limits.index['head_tilt']] == 0.5          # the map's tighter limit
    urdf = JointLimits.from_robot_model(joint_map.model, max_acceleration=20.0)
    assert urdf.upper[urdf.index['head_tilt']] == 0.7 and np.all(urdf.max_acceleration == 20)
    with pytest.raises(GestureError, match="no movable joint 'base_link'"):
        JointLimits.from_robot_model(joint_map.model, 20.0, joints=['base_link'])
    text = ('<robot name="t"><link name="a"/><link name="b"/><joint name="j" type="continuous">'
            '<parent link="a"/><child link="b"/></joint></robot>')
    with pytest.raises(GestureError, match='needs finite lower/upper'):
        JointLimits.from_robot_model(RobotModel.from_string(text), 20.0)
    for bad in ({'lower': [1.0]}, {'rest': [5.0]}, {'max_velocity': [0.0]}):
        args = {'lower': [-1.0], 'upper': [1.0], 'max_velocity': [1.0],
                'max_acceleration': [1.0], 'rest': [0.0]}
        args.update(bad)
        with pytest.raises(GestureError, match="joint limits: 'x'"):
            JointLimits(['x'], **args)


# --- watchdog -------------------------------------------------------------------------------

def test_watchdog_timing():
    dog = Watchdog(0.5)
    assert dog.expired(0.0)                       # no input yet
    dog.feed(10.0)
    assert not dog.expired(10.0) and not dog.expired(10.5)
    assert dog.expired(10.5001) and dog.expired(11.0)
    assert dog.trips == 1
    dog.feed(11.0)
    assert not dog.expired(11.2) and dog.expired(11.6) and dog.trips == 2
    dog.feed(12.0)
    assert dog.expired(11.0)                      # the clock went backwards: not trusted
    with pytest.raises(GestureError):
        Watchdog(0.0)


def test_servo_loop_plays_then_eases_to_rest_within_limits():
    limits = JointLimits.from_joint_map(load_joint_map('social_robot'))
    loop = ServoLoop(limits, rate_hz=60.0, delay_s=0.1, timeout_s=0.5)
    raised = dict(limits.rest_pose(), left_shoulder_pitch=-1.5, head_pan=0.8)
    for k in range(16):                           # 1 s of frames at 15 Hz, stamps 0 .. 1
        loop.push(k / 15.0, raised)
    q = np.array([limits.rest_pose()[n] for n in limits.names])
    v = np.zeros(len(limits))
    dt = 1.0 / 60.0
    times, pitch = [], []
    for k in range(1, 361):                       # 6 s at 60 Hz
        t = k * dt
        out = loop.tick(t)
        q_new = np.array([out[n] for n in limits.names])
        assert np.all(q_new >= limits.lower) and np.all(q_new <= limits.upper)
        v_new = (q_new - q) / dt
        assert np.all(np.abs(v_new) <= limits.max_velocity * (1 + TOL))
        assert np.all(np.abs(v_new - v) / dt <= limits.max_acceleration * (1 + TOL))
        q, v = q_new, v_new
        times.append(t)
        pitch.append(out['left_shoulder_pitch'])
    times, pitch = np.array(times), np.array(pitch)
    # Playing: the arm reaches the raised target while frames last (until 1 + 1/15 + 0.1 s).
    assert pitch[times < 1.15].min() == pytest.approx(-1.5, abs=1e-6)
    # The watchdog holds until 0.5 s without frames (from the last tick that had one), then
    # eases to rest.
    expires = 1.0 + 1.0 / 15.0 + 0.1 + 0.5 - dt
    assert np.all(np.abs(pitch[(times > 1.0) & (times <= expires)] + 1.5) < 1e-6)
    assert pitch[times > expires + 0.05].max() > -1.5
    assert np.allclose(q, [limits.rest_pose()[n] for n in limits.names], atol=1e-9)
    assert loop.watchdog.trips == 1


# --- jitter buffer --------------------------------------------------------------------------

def _interp(stamps, values, play):
    return float(np.interp(play, stamps, values))


def test_jitter_buffer_reorders_and_interpolates_at_the_servo_rate():
    stamps = [k / 15.0 for k in range(30)]
    values = [math.sin(3 * s) for s in stamps]
    order = list(range(30))
    random.Random(3).shuffle(order)
    buffer = JitterBuffer(delay_s=0.2)
    for k in order:
        assert buffer.push(stamps[k], {'x': values[k]})
    assert buffer.reordered > 0
    assert buffer.sample(0.19) is None                 # before the first frame's play time
    for t in np.arange(0.2, 0.2 + stamps[-1], 0.01):  # 100 Hz
        assert buffer.sample(t)['x'] == pytest.approx(_interp(stamps, values, t - 0.2))
    assert buffer.sample(0.2 + stamps[-1] + 0.05)['x'] == pytest.approx(values[-1])
    assert buffer.sample(0.2 + stamps[-1] + 0.07) is None    # past one frame period


def test_jitter_buffer_drops_stale_and_duplicate_frames():
    buffer = JitterBuffer(delay_s=0.1, max_gap_s=2.0)
    assert buffer.push(0.0, {'x': 0.0}) and buffer.push(1.0, {'x': 1.0})
    assert not buffer.push(1.0, {'x': 5.0}) and buffer.duplicates == 1
    assert buffer.sample(0.6)['x'] == pytest.approx(0.5)
    assert not buffer.push(0.4, {'x': 9.0}) and buffer.stale == 1      # its time has passed
    assert buffer.push(0.7, {'x': 0.0})                                # still ahead: kept
    assert buffer.sample(0.7)['x'] == pytest.approx(0.0)              # 0.0 -> 0.7 -> 1.0
    assert buffer.sample(0.95)['x'] == pytest.approx(0.5)
    assert not buffer.push(math.nan, {'x': 1.0}) and buffer.invalid == 1
    with pytest.raises(GestureError, match='must be a dict'):
        buffer.push(2.0, [1.0])


def test_jitter_buffer_gaps_missing_keys_clock_reset_and_overflow():
    buffer = JitterBuffer(delay_s=0.0, max_gap_s=0.5)
    buffer.push(0.0, {'x': 0.0, 'y': 1.0})
    buffer.push(1.0, {'x': 1.0})
    assert buffer.sample(0.05) == {'x': 0.0, 'y': 1.0}     # held within one period
    assert buffer.sample(0.5) is None                      # a gap longer than max_gap_s
    buffer = JitterBuffer(delay_s=0.0)
    buffer.push(0.0, {'x': 0.0, 'y': 1.0})
    buffer.push(0.2, {'x': 1.0, 'z': 2.0})
    assert buffer.sample(0.05) == pytest.approx({'x': 0.25, 'y': 1.0})
    assert buffer.sample(0.15) == pytest.approx({'x': 0.75, 'y': 1.0, 'z': 2.0})
    buffer.sample(0.1)                                     # the clock went backwards
    assert buffer.resets == 1 and len(buffer) == 0
    small = JitterBuffer(delay_s=0.0, max_frames=3)
    assert [small.push(s, {'x': s}) for s in (0.0, 1.0, 2.0, 3.0, 0.5)] == \
        [True, True, True, False, True]
    assert small.overflow == 2 and small.stamps == [0.0, 0.5, 1.0]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 40), st.floats(-2.0, 2.0)), min_size=2, max_size=40),
       st.floats(0.0, 0.3))
def test_jitter_buffer_any_arrival_order(frames, delay):
    """Whatever the arrival order and repeats, playback is the interpolation of first arrivals."""
    buffer = JitterBuffer(delay_s=delay, max_gap_s=10.0)
    first = {}
    for k, value in frames:
        kept = buffer.push(k / 15.0, {'x': value})
        assert kept == (k not in first)
        first.setdefault(k, value)
    keys = sorted(first)
    stamps = [k / 15.0 for k in keys]
    values = [first[k] for k in keys]
    assert buffer.duplicates == len(frames) - len(keys)
    for t in np.arange(stamps[0] + 1e-9, stamps[-1], 1.0 / 60.0) + delay:
        assert buffer.sample(t)['x'] == pytest.approx(_interp(stamps, values, t - delay),
                                                      abs=1e-9)
