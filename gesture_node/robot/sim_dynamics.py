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
Servo-like joint dynamics for the simulated robot (the sim_robot node's core).

Each joint behaves like a Dynamixel in position mode with a velocity-based profile: on every
goal position it follows a trapezoidal profile from its current position and velocity,
accelerating at ``profile_acceleration`` up to ``profile_velocity`` and braking to stop on the
goal, inside its position limits. An optional first-order lag (``lag_s``) stands for the
servo's tracking error: the measured position follows the profile with that time constant.
"""

import math

import numpy as np

from gesture_node.errors import GestureError
from gesture_node.robot.safety import limited_step


def _per_joint(value, default, names, what):
    if value is None:
        return default.copy()
    if hasattr(value, 'items'):
        out = default.copy()
        for name, v in value.items():
            if name not in names:
                raise GestureError(f'simulated servos: {what} for unknown joint {name!r}')
            out[names.index(name)] = float(v)
    else:
        out = np.full(len(names), float(value))
    if not np.all(np.isfinite(out) & (out > 0)):
        raise GestureError(f'simulated servos: {what} must be > 0')
    return out


class SimulatedServos:
    """
    A set of position-controlled servos with trapezoidal profiles.

    ``urdf_limits`` is a gesture_node.robot.safety.JointLimits (positions, and the servo's top
    speed
    as max_velocity); ``profile_velocity`` / ``profile_acceleration`` are one number for all
    joints or a dict joint -> value (default: the limits' own), capped at the top speed.
    """

    def __init__(self, urdf_limits, profile_velocity=None, profile_acceleration=None,
                 lag_s=0.0, initial=None, substep_s=0.001):
        lim = urdf_limits
        self.limits = lim
        self.names = list(lim.names)
        self.profile_velocity = np.minimum(
            _per_joint(profile_velocity, lim.max_velocity, self.names, 'profile_velocity'),
            lim.max_velocity)
        self.profile_acceleration = _per_joint(profile_acceleration, lim.max_acceleration,
                                               self.names, 'profile_acceleration')
        if not (math.isfinite(lag_s) and lag_s >= 0) or not substep_s > 0:
            raise GestureError('simulated servos: lag_s must be >= 0 and substep_s > 0')
        self.lag_s = float(lag_s)
        self.substep_s = float(substep_s)
        start = lim.rest.copy()
        for name, value in (initial or {}).items():
            if name in lim.index:
                start[lim.index[name]] = float(value)
        start = np.clip(start, lim.lower, lim.upper)
        self.goals = start.copy()
        self._profile_q, self._profile_v = start.copy(), np.zeros(len(self.names))
        self._q, self._v = start.copy(), np.zeros(len(self.names))
        self.ignored = 0     # commands that were NaN/inf or named no joint

    @property
    def positions(self):
        """Measured positions, dict joint -> value."""
        return dict(zip(self.names, self._q.tolist()))

    @property
    def velocities(self):
        """Measured velocities, dict joint -> value."""
        return dict(zip(self.names, self._v.tolist()))

    def set_goals(self, commands):
        """Set goal positions from dict joint -> value (clipped to the position limits)."""
        for name, value in (commands or {}).items():
            i = self.limits.index.get(name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                value = math.nan
            if i is None or not math.isfinite(value):
                self.ignored += 1
                continue
            self.goals[i] = min(max(value, self.limits.lower[i]), self.limits.upper[i])

    def step(self, commands, dt):
        """
        Apply ``commands`` (a dict, may be partial or None) and run for ``dt`` seconds.

        Returns (positions, velocities), two dicts joint -> value.
        """
        self.set_goals(commands)
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0):
            raise GestureError(f'simulated servos: dt must be >= 0, got {dt!r}')
        if dt > 0:
            n = max(1, math.ceil(dt / self.substep_s - 1e-9))
            h = dt / n
            keep = math.exp(-h / self.lag_s) if self.lag_s > 0 else 0.0
            start = self._q.copy()
            lim = self.limits
            for _ in range(n):
                self._profile_q, self._profile_v = limited_step(
                    self._profile_q, self._profile_v, self.goals, lim.lower, lim.upper,
                    self.profile_velocity, self.profile_acceleration, h)
                self._q = keep * self._q + (1.0 - keep) * self._profile_q
            self._v = (self._q - start) / dt
        return self.positions, self.velocities
