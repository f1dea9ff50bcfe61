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

"""Simulated servos: trapezoidal profiles like a Dynamixel, lag, limits."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.robot.retarget import Retargeter
from gesture_node.robot.safety import JointLimits, SafetyFilter
from gesture_node.robot.sim_dynamics import SimulatedServos


def _limits():
    return JointLimits(['pan', 'tilt'], [-2.0, -0.5], [2.0, 0.5], [6.0, 6.0], [50.0, 50.0],
                       [0.0, 0.0])


def _run(servos, goal, dt, seconds):
    trace = [servos.step(goal, dt) for _ in range(int(round(seconds / dt)))]
    return (np.array([[p[n] for n in servos.names] for p, _ in trace]),
            np.array([[v[n] for n in servos.names] for _, v in trace]))


@pytest.mark.parametrize('distance, velocity, acceleration', [
    (1.5, 2.0, 8.0),     # trapezoid: accelerate, cruise, brake
    (0.2, 2.0, 8.0),     # triangle: never reaches the profile velocity
])
def test_trapezoidal_profile(distance, velocity, acceleration):
    servos = SimulatedServos(_limits(), profile_velocity=velocity,
                             profile_acceleration=acceleration)
    dt = 0.002
    q, v = _run(servos, {'pan': distance}, dt, 2.0)
    pan, speed = q[:, 0], v[:, 0]
    if distance > velocity ** 2 / acceleration:
        expected = distance / velocity + velocity / acceleration
        assert speed.max() == pytest.approx(velocity, rel=1e-6)
    else:
        expected = 2.0 * math.sqrt(distance / acceleration)
        assert speed.max() < velocity
    arrival = (np.argmax(np.abs(pan - distance) < 1e-6) + 1) * dt
    assert arrival == pytest.approx(expected, abs=0.01)
    assert np.all(pan <= distance + 1e-12)                              # no overshoot
    accel = np.diff(np.concatenate([[0.0], speed])) / dt
    assert np.abs(accel).max() <= acceleration * (1 + 1e-6)
    assert np.all(q[:, 1] == 0.0)                                        # untouched joint


def test_goals_outside_limits_are_clipped_and_bad_commands_ignored():
    servos = SimulatedServos(_limits())
    q, _ = _run(servos, {'tilt': 3.0, 'pan': math.nan, 'wheel': 1.0}, 0.01, 1.0)
    assert q[:, 1].max() == pytest.approx(0.5) and np.all(q[:, 1] <= 0.5)
    assert np.all(q[:, 0] == 0.0)
    assert servos.ignored == 200
    positions, velocities = servos.step(None, 0.0)
    assert positions['tilt'] == pytest.approx(0.5) and velocities['tilt'] == pytest.approx(0.0)
    with pytest.raises(GestureError, match='dt must be >= 0'):
        servos.step({}, -0.01)


def test_first_order_lag_trails_the_profile():
    fast = SimulatedServos(_limits(), 2.0, 8.0)
    lagging = SimulatedServos(_limits(), 2.0, 8.0, lag_s=0.05)
    q_fast, _ = _run(fast, {'pan': 1.0}, 0.01, 0.4)
    q_lag, _ = _run(lagging, {'pan': 1.0}, 0.01, 0.4)
    assert np.all(q_lag[:, 0] < q_fast[:, 0])
    # A lag of tau behind a ramp at v is about v * tau.
    assert q_fast[-1, 0] - q_lag[-1, 0] == pytest.approx(2.0 * 0.05, rel=0.2)
    q_lag, _ = _run(lagging, {'pan': 1.0}, 0.01, 1.5)
    assert q_lag[-1, 0] == pytest.approx(1.0, abs=1e-6)


def test_profiles_per_joint_capped_at_the_servo_top_speed():
    servos = SimulatedServos(_limits(), profile_velocity={'tilt': 100.0},
                             profile_acceleration={'pan': 4.0})
    assert servos.profile_velocity.tolist() == [6.0, 6.0]
    assert servos.profile_acceleration.tolist() == [4.0, 50.0]
    with pytest.raises(GestureError, match="unknown joint 'wheel'"):
        SimulatedServos(_limits(), profile_velocity={'wheel': 1.0})
    with pytest.raises(GestureError, match='must be > 0'):
        SimulatedServos(_limits(), profile_acceleration=0.0)
    start = SimulatedServos(_limits(), initial={'pan': 5.0, 'tilt': 0.2})
    assert start.positions == {'pan': 2.0, 'tilt': 0.2}


def test_simulated_robot_follows_safe_commands():
    """Retarget -> safety filter -> simulated servos of the whole social robot."""
    joint_map = load_joint_map('social_robot')
    limits = JointLimits.from_joint_map(joint_map)
    sim_limits = JointLimits.from_robot_model(joint_map.model, max_acceleration=60.0)
    servos = SimulatedServos(sim_limits, lag_s=0.01, initial=limits.rest_pose())
    safety = SafetyFilter(limits, joint_map.rate_hz)
    body, head, hands, face = skeleton.rest_frame()
    head = Rotation.from_euler('ZYX', [0.6, 0.2, 0.0]).as_rotvec()   # turn left, look down
    targets = Retargeter(joint_map).targets((body, head, hands, face))
    dt = 1.0 / joint_map.rate_hz
    errors = []
    for _ in range(int(2.0 / dt)):
        commands = safety.step(targets, dt)
        positions, _ = servos.step(commands, dt)
        errors.append(max(abs(positions[n] - commands[n]) for n in commands))
        assert set(positions) == set(joint_map.model.movable_joints)
    # It keeps up with the limited commands: behind by at most a step and the lag at top speed.
    assert max(errors) < 4.0 * (dt + 0.01) + 0.01
    assert positions['head_pan'] == pytest.approx(0.6, abs=1e-4)
    assert positions['head_tilt'] == pytest.approx(0.2, abs=1e-4)
