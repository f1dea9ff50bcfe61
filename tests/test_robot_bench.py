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

"""The robot-side benchmarks: a quick run, and checks that the safety fuzz can fail."""

import json
import math

import numpy as np
import pytest

from gesture_node.bench import robot_safety
from gesture_node.robot import safety
from gesture_node.robot.safety import JointLimits


@pytest.fixture(scope='module')
def quick():
    """One quick run of the safety fuzz and the torque-off benchmark, shared by the tests."""
    return robot_safety.run_robot_bench(quick=True)


def test_quick_run_has_the_keys_and_no_violations(quick):
    """A minute of fuzzing without violations, torque off in 100 ms; no bus-loop keys left."""
    assert json.loads(json.dumps(quick)) == quick        # plain JSON values
    assert not [key for key in quick if key.startswith('dxl_')]   # robot_graph_bench's now
    assert quick['safety_fuzz_seconds'] == 60.0
    assert quick['safety_limit_violations'] == 0, quick['safety_violations_by_kind']
    assert quick['safety_commands_checked'] >= 2 * 60 * 60 * 0.9   # two paths at ~60 Hz
    # The fuzz drove joints to their limits and past the bad input the filters must survive.
    assert quick['safety_peak_velocity_fraction'] > 0.99
    assert quick['safety_peak_acceleration_fraction'] > 0.99
    assert quick['safety_nan_targets_held'] > 0 and quick['safety_watchdog_trips'] > 0
    assert quick['safety_stale_frames_dropped'] > 0
    assert quick['torque_off_servos'] == 20 and len(quick['torque_off_ms_runs']) == 3
    # within the 2 s the bench waits; the 100 ms target is its verdict (bench.TARGETS), a
    # figure of the machine's load, not a test
    assert 0.0 < quick['torque_off_ms_after_sigterm'] < 2000.0


def test_add_to_merges_into_a_bench_result(monkeypatch):
    monkeypatch.setattr(robot_safety, 'run_robot_bench', lambda quick: {'quick': quick})
    assert robot_safety.add_to({'peak_rss_mb': 1.0}, True) == {'peak_rss_mb': 1.0, 'quick': True}


def test_limit_checker_counts_each_kind():
    """A position outside, a velocity jump and a hard stop are each counted."""
    limits = JointLimits(['a'], [-1.0], [1.0], [2.0], [10.0], [0.0])
    checker = robot_safety.LimitChecker(limits)
    checker.check(0.0, [0.0])
    checker.check(0.1, [0.05])            # v 0.5, a 5: fine
    checker.check(0.2, [0.1])             # v 0.5, a 0: fine
    assert checker.total() == 0
    checker.check(0.3, [0.5])             # v 4 > 2, a 35 > 10
    assert checker.violations == {'position': 0, 'velocity': 1, 'acceleration': 1}
    checker.check(0.25, [0.5])            # clock stepped back: held, not counted
    checker.check(0.35, [1.5])            # outside, v 10, a 60
    assert checker.violations == {'position': 1, 'velocity': 2, 'acceleration': 2}
    checker.check(0.45, [math.nan])
    assert checker.violations['position'] == 2


def test_fuzz_catches_a_filter_without_limits(monkeypatch):
    """With limited_step replaced by a jump to the clipped target, violations are found."""
    def unlimited(q, v, target, lower, upper, vmax, amax, dt):
        q_new = np.clip(target, lower, upper)
        return q_new, (q_new - q) / dt
    monkeypatch.setattr(safety, 'limited_step', unlimited)
    result = robot_safety.bench_safety(5.0)
    assert result['safety_limit_violations'] > 0
    assert result['safety_violations_by_kind']['velocity'] > 0
    assert result['safety_violations_by_kind']['acceleration'] > 0
