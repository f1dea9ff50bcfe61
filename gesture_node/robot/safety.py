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
Motion safety in the core: limits, smoothing, jitter buffer, interpolation and watchdog.

:class:`SafetyFilter` turns any stream of joint targets (NaN, inf, jumps, gaps) into commands
that never leave the position limits and never exceed the velocity or acceleration limits,
where velocity is the change of the command over the step: ``v_k = (q_k - q_{k-1}) / dt_k``.

Position, velocity and acceleration limits together need braking distance: a joint moving at
``v`` needs ``v^2 / (2 a)`` to stop. Each step picks the velocity closest to the one that would
stop exactly at the target, subject to |dv| <= a dt, |v| <= vmax and the invariant that the
braking point ``q + v |v| / (2 a)`` stays inside the limits. Braking at full deceleration keeps
the invariant for any later step sizes (the discrete braking path is never longer than the
continuous one), so the joint can always stop in time, whatever the next target or dt.
"""

import bisect
import math

import numpy as np

from gesture_node.errors import GestureError

MIN_DT = 1e-4   # shorter steps are merged into the next one (float64 cannot resolve them)


class JointLimits:
    """Per-joint position, velocity and acceleration limits and the rest pose (arrays)."""

    def __init__(self, names, lower, upper, max_velocity, max_acceleration, rest):
        self.names = list(names)
        self.index = {name: i for i, name in enumerate(self.names)}
        arrays = [np.array(a, dtype=float).reshape(-1)
                  for a in (lower, upper, max_velocity, max_acceleration, rest)]
        if any(a.shape != (len(self.names),) for a in arrays):
            raise GestureError('joint limits: every array needs one value per joint')
        self.lower, self.upper, self.max_velocity, self.max_acceleration, self.rest = arrays
        for i, name in enumerate(self.names):
            values = [a[i] for a in arrays]
            if not all(math.isfinite(v) for v in values):
                raise GestureError(f'joint limits: {name!r} needs finite limits')
            if not self.lower[i] < self.upper[i]:
                raise GestureError(f'joint limits: {name!r} lower is not below upper')
            if self.max_velocity[i] <= 0 or self.max_acceleration[i] <= 0:
                raise GestureError(f'joint limits: {name!r} needs velocity and acceleration > 0')
            if not self.lower[i] <= self.rest[i] <= self.upper[i]:
                raise GestureError(f'joint limits: {name!r} rest is outside its limits')

    @classmethod
    def from_specs(cls, specs):
        """Limits of some JointSpecs of a joint map (already merged URDF + map), in order."""
        specs = list(specs)
        return cls([s.name for s in specs], [s.lower for s in specs], [s.upper for s in specs],
                   [s.max_velocity for s in specs], [s.max_acceleration for s in specs],
                   [s.rest for s in specs])

    @classmethod
    def from_joint_map(cls, joint_map):
        """Limits of the joints a JointMap drives."""
        return cls.from_specs(joint_map.joints.values())

    @classmethod
    def from_robot_model(cls, model, max_acceleration, joints=None):
        """URDF limits of ``joints`` (default: all movable ones), rest at 0 clipped in range."""
        names = list(joints) if joints is not None else model.movable_joints
        urdf = []
        for name in names:
            if name not in model.joints or model.joints[name].kind == 'fixed':
                raise GestureError(f'{model.source}: no movable joint {name!r}')
            urdf.append(model.joints[name])
        for j in urdf:
            if not (math.isfinite(j.lower) and math.isfinite(j.upper)) or j.velocity <= 0:
                raise GestureError(f'{model.source}: joint {j.name!r} needs finite lower/upper '
                                   'and a velocity limit')
        return cls(names, [j.lower for j in urdf], [j.upper for j in urdf],
                   [j.velocity for j in urdf], np.broadcast_to(max_acceleration, len(names)),
                   [min(max(0.0, j.lower), j.upper) for j in urdf])

    def __len__(self):
        return len(self.names)

    def rest_pose(self):
        """Return dict joint -> rest position."""
        return dict(zip(self.names, self.rest.tolist()))


def _stop_speed(distance, amax, dt):
    """Largest v >= 0 with v dt + v^2 / (2 amax) <= distance (distance clipped at 0)."""
    d = np.maximum(distance, 0.0)
    return 2.0 * d / (dt + np.sqrt(dt * dt + 2.0 * d / amax))


def limited_step(q, v, target, lower, upper, vmax, amax, dt):
    """
    Advance positions ``q`` with velocities ``v`` one step of ``dt`` towards ``target``.

    Time-optimal without overshoot, within all limits (arrays or scalars); returns the new
    (q, v) with v = (q_new - q) / dt exactly as a caller would measure it. ``target`` must be
    finite. Requires the invariant of the module docstring (true at rest) and keeps it.
    """
    x = np.clip(target, lower, upper)
    error = x - q
    wanted = np.sign(error) * _stop_speed(np.abs(error), amax, dt)
    low = np.maximum(np.maximum(v - amax * dt, -vmax), -_stop_speed(q - lower, amax, dt))
    high = np.minimum(np.minimum(v + amax * dt, vmax), _stop_speed(upper - q, amax, dt))
    braking = v - np.sign(v) * np.minimum(np.abs(v), amax * dt)
    v_new = np.where(low <= high, np.clip(wanted, low, np.maximum(low, high)), braking)
    q_new = np.clip(q + v_new * dt, lower, upper)
    return q_new, (q_new - q) / dt


class SafetyFilter:
    """
    Joint targets in, safe commands out, at the servo rate.

    ``step(targets, dt)`` takes a dict joint -> target (or None: keep the last targets) and
    returns dict joint -> command for every joint of ``limits``. Joints missing from the dict
    keep their last target; out-of-range targets are clipped; a NaN/inf target holds the joint
    (it brakes to a stop as fast as allowed) and counts a fault in ``faults``; unknown names are
    ignored and kept in ``ignored``. ``smoothing_s`` > 0 low-passes the targets first.
    """

    def __init__(self, limits, rate_hz, smoothing_s=0.0):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise GestureError(f'safety filter: rate_hz must be > 0, got {rate_hz!r}')
        if not (math.isfinite(smoothing_s) and smoothing_s >= 0):
            raise GestureError('safety filter: smoothing_s must be >= 0')
        self.limits = limits
        self.rate_hz = float(rate_hz)
        self.smoothing_s = float(smoothing_s)
        self.faults = {name: 0 for name in limits.names}
        self.clock_faults = 0
        self.ignored = set()
        self.reset()

    def reset(self, positions=None):
        """Start at rest (or at ``positions``, clipped into the limits), standing still."""
        lim = self.limits
        q = lim.rest.copy()
        for name, value in (positions or {}).items():
            if name in lim.index and math.isfinite(float(value)):
                q[lim.index[name]] = float(value)
        self.positions = np.clip(q, lim.lower, lim.upper)
        self.velocities = np.zeros(len(lim))
        self._target = self.positions.copy()
        self._smoothed = self.positions.copy()
        self._pending_dt = 0.0

    def commands(self):
        """Return the current commands as dict joint -> position."""
        return dict(zip(self.limits.names, self.positions.tolist()))

    def _hold(self, i):
        lim = self.limits
        q, v = self.positions[i], self.velocities[i]
        stop = q + v * abs(v) / (2.0 * lim.max_acceleration[i])
        return min(max(stop, lim.lower[i]), lim.upper[i])

    def _take(self, targets):
        lim = self.limits
        for name, value in targets.items():
            i = lim.index.get(name)
            if i is None:
                self.ignored.add(name)
                continue
            try:
                value = float(value)
            except (TypeError, ValueError):
                value = math.nan
            if math.isfinite(value):
                self._target[i] = min(max(value, lim.lower[i]), lim.upper[i])
            else:
                self.faults[name] += 1
                self._target[i] = self._hold(i)
                self._smoothed[i] = self._target[i]

    def step(self, targets=None, dt=None):
        """Advance by ``dt`` seconds (default 1 / rate_hz) towards ``targets``; return commands."""
        if targets is not None:
            if not hasattr(targets, 'items'):
                raise GestureError('safety filter: targets must be a dict joint -> value')
            self._take(targets)
        dt = 1.0 / self.rate_hz if dt is None else float(dt)
        if not (math.isfinite(dt) and dt >= 0.0):
            self.clock_faults += 1
            return self.commands()
        dt += self._pending_dt
        if dt < MIN_DT:
            self._pending_dt = dt
            return self.commands()
        self._pending_dt = 0.0
        lim = self.limits
        goal = self._target
        if self.smoothing_s > 0.0:
            self._smoothed += (1.0 - math.exp(-dt / self.smoothing_s)) * (goal - self._smoothed)
            goal = self._smoothed
        self.positions, self.velocities = limited_step(
            self.positions, self.velocities, goal, lim.lower, lim.upper,
            lim.max_velocity, lim.max_acceleration, dt)
        return self.commands()


class Watchdog:
    """Input timer: ``expired(t)`` once more than ``timeout_s`` passed since the last ``feed``."""

    def __init__(self, timeout_s):
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise GestureError(f'watchdog: timeout_s must be > 0, got {timeout_s!r}')
        self.timeout_s = float(timeout_s)
        self.last_input = None
        self.trips = 0          # how often input stopped for longer than the timeout
        self._tripped = True

    def feed(self, t):
        """Record input at time ``t`` (seconds, any clock)."""
        self.last_input = float(t)
        self._tripped = False

    def expired(self, t):
        """Whether no input came for more than ``timeout_s`` before ``t`` (True before any)."""
        late = self.last_input is None or t - self.last_input > self.timeout_s \
            or t < self.last_input
        if late and not self._tripped:
            self.trips += 1
            self._tripped = True
        return late


class JitterBuffer:
    """
    Stamped frames (dict name -> value) played at ``stamp + delay_s`` and interpolated.

    ``push`` accepts frames in any order: out-of-order ones are inserted (``reordered``),
    repeated stamps dropped (``duplicates``), frames whose play time has passed dropped
    (``stale``), non-finite stamps refused (``invalid``), frames beyond ``max_frames`` dropped
    (``overflow``). ``sample(t)`` interpolates linearly between the neighbouring frames at play
    time ``t - delay_s``, holds the last frame for one ``period_s``, and returns None when there
    is nothing to play (not started, ran out, or a gap longer than ``max_gap_s``). A clock that
    goes backwards (bag restart) clears the buffer and counts ``resets``.
    """

    def __init__(self, delay_s, period_s=1.0 / 15.0, max_gap_s=0.5, max_frames=4096):
        for name, value in (('delay_s', delay_s), ('period_s', period_s),
                            ('max_gap_s', max_gap_s)):
            if not (math.isfinite(value) and value >= 0):
                raise GestureError(f'jitter buffer: {name} must be >= 0, got {value!r}')
        self.delay_s, self.period_s, self.max_gap_s = float(delay_s), float(period_s), \
            float(max_gap_s)
        self.max_frames = int(max_frames)
        self.stamps, self.frames = [], []
        self.stale = self.duplicates = self.reordered = self.invalid = 0
        self.overflow = self.resets = 0
        self.last_sample = None

    def __len__(self):
        return len(self.stamps)

    def clear(self):
        """Drop every frame and forget the play position."""
        self.stamps, self.frames = [], []
        self.last_sample = None

    def push(self, stamp, frame):
        """Add ``frame`` (dict name -> value) stamped ``stamp`` (audio time, s); True if kept."""
        if not hasattr(frame, 'items'):
            raise GestureError('jitter buffer: a frame must be a dict name -> value')
        try:
            values = {str(k): float(v) for k, v in frame.items()}
            stamp = float(stamp)
        except (TypeError, ValueError):
            raise GestureError('jitter buffer: frame values and stamp must be numbers') from None
        if not math.isfinite(stamp):
            self.invalid += 1
            return False
        if self.last_sample is not None and stamp + self.delay_s < self.last_sample:
            self.stale += 1
            return False
        i = bisect.bisect_left(self.stamps, stamp)
        near = [j for j in (i - 1, i) if 0 <= j < len(self.stamps)]
        if any(abs(self.stamps[j] - stamp) < 1e-6 for j in near):
            self.duplicates += 1
            return False
        if i < len(self.stamps):
            self.reordered += 1
        self.stamps.insert(i, stamp)
        self.frames.insert(i, values)
        if len(self.stamps) > self.max_frames:
            self.stamps.pop()
            self.frames.pop()
            self.overflow += 1
            return i < self.max_frames
        return True

    def sample(self, t):
        """Return the frame to play at time ``t`` (interpolated dict), or None."""
        t = float(t)
        if self.last_sample is not None and t < self.last_sample:
            self.clear()
            self.resets += 1
        self.last_sample = t
        play = t - self.delay_s
        if not self.stamps or play < self.stamps[0]:
            return None
        i = bisect.bisect_right(self.stamps, play) - 1
        del self.stamps[:i], self.frames[:i]       # frames before the current one are done
        s0, f0 = self.stamps[0], self.frames[0]
        if len(self.stamps) == 1 or self.stamps[1] - s0 > self.max_gap_s:
            return dict(f0) if play < s0 + self.period_s else None
        s1, f1 = self.stamps[1], self.frames[1]
        w = (play - s0) / (s1 - s0)
        out = {k: v + w * (f1[k] - v) if k in f1 else v for k, v in f0.items()}
        out.update({k: v for k, v in f1.items() if k not in f0 and w >= 0.5})
        return out


class ServoLoop:
    """
    What a retarget or driver node runs at the servo rate, ROS-free.

    Stamped joint targets go into a JitterBuffer; each ``tick(t)`` plays the buffered frame,
    feeds the Watchdog while there is one, eases to the rest pose once it expires, and sends
    everything through the SafetyFilter. ``t`` is the clock the stamps are on.
    """

    def __init__(self, limits, rate_hz, delay_s=0.1, timeout_s=0.5, smoothing_s=0.0):
        self.limits = limits
        self.buffer = JitterBuffer(delay_s)
        self.watchdog = Watchdog(timeout_s)
        self.filter = SafetyFilter(limits, rate_hz, smoothing_s)
        self._last_tick = None

    def push(self, stamp, targets):
        """Buffer joint targets stamped with the audio time they belong to."""
        return self.buffer.push(stamp, targets)

    def tick(self, t):
        """Advance to time ``t``; return dict joint -> safe command."""
        dt = 1.0 / self.filter.rate_hz if self._last_tick is None else t - self._last_tick
        self._last_tick = t
        targets = self.buffer.sample(t)
        if targets is not None:
            self.watchdog.feed(t)
        elif self.watchdog.expired(t):
            targets = self.limits.rest_pose()
        return self.filter.step(targets, dt)
