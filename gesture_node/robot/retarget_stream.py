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
Streamed gesture parts -> safe joint commands: the retarget node's ROS-free core.

The gesture node publishes each 15 Hz frame as three messages (body, hands, face) with the same
stamp. :class:`FrameAssembler` puts them back together by stamp; a frame whose hands or face do
not arrive within ``wait_s`` (or that a newer complete frame overtakes) goes on with the last
hands / face seen (rest hands and a neutral face before any). Hands or face without a body are
dropped. :class:`RetargetStream` turns assembled frames into joint targets (Retargeter), plays
them at their stamp + delay through a ServoLoop (jitter buffer, interpolation, watchdog, safety
filter) and can forecast the commands of the next ``horizon_s`` for a JointTrajectory.
"""

import bisect
import copy

import numpy as np

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.robot.retarget import Retargeter
from gesture_node.robot.safety import JointLimits
from gesture_node.robot.safety import ServoLoop

PARTS = ('body', 'hands', 'face')


def _key(stamp):
    """Stamps as integer microseconds: equal stamps match despite float rounding."""
    return int(round(float(stamp) * 1e6))


class FrameAssembler:
    """Body, hands and face parts -> whole frames, matched by stamp."""

    def __init__(self, wait_s=0.1):
        self.wait_s = float(wait_s)
        self.pending = {}    # stamp key -> {'stamp', 'arrived', part: value}
        self.held = {'hands': skeleton.rest_hands().astype(np.float32),
                     'face': np.zeros(frames.N_FACE, np.float32)}
        self.complete = 0    # frames with all three parts
        self.held_parts = {'hands': 0, 'face': 0}   # frames that went on with a held part
        self.orphans = 0     # hands / face parts that never got a body

    def add(self, part, stamp, value, now):
        """
        Add one part (body = (keypoints, head_rotation)) stamped ``stamp``, arrived at ``now``.

        Returns the frames that are ready, as a list of (stamp, frame dict), oldest first.
        """
        if part not in PARTS:
            raise ValueError(f'unknown gesture part {part!r}')
        key = _key(stamp)
        entry = self.pending.setdefault(key, {'stamp': float(stamp), 'arrived': now})
        entry[part] = value
        if all(p in entry for p in PARTS):
            ready = [k for k in sorted(self.pending) if k <= key]
            return [frame for k in ready for frame in self._emit(k)]
        return self.flush(now)

    def flush(self, now):
        """Frames whose missing parts waited longer than ``wait_s``: go on with held parts."""
        late = [k for k in sorted(self.pending) if now - self.pending[k]['arrived'] > self.wait_s]
        return [frame for k in late for frame in self._emit(k)]

    def _emit(self, key):
        entry = self.pending.pop(key)
        if 'body' not in entry:
            self.orphans += sum(p in entry for p in ('hands', 'face'))
            return []
        for part in ('hands', 'face'):
            if part in entry:
                self.held[part] = entry[part]
            else:
                self.held_parts[part] += 1
        if all(p in entry for p in PARTS):
            self.complete += 1
        body, head_rotation = entry['body']
        return [(entry['stamp'], {'body': body, 'head_rotation': head_rotation,
                                  'hands': self.held['hands'], 'face': self.held['face']})]


class RetargetStream:
    """Gesture parts in, safe joint commands out at the joint map's rate."""

    def __init__(self, joint_map, delay_s=0.1, watchdog_s=0.5, smoothing_s=0.0, wait_s=0.1):
        self.joint_map = joint_map
        self.retargeter = Retargeter(joint_map)
        self.limits = JointLimits.from_joint_map(joint_map)
        self.loop = ServoLoop(self.limits, joint_map.rate_hz, delay_s, watchdog_s, smoothing_s)
        self.assembler = FrameAssembler(wait_s)
        self.frames_in = 0

    @property
    def joint_names(self):
        """Names of the commanded joints, in joint-map order."""
        return list(self.limits.names)

    @property
    def rate_hz(self):
        """Command rate of the joint map."""
        return self.loop.filter.rate_hz

    def add(self, part, stamp, value, now):
        """Add one gesture part (see FrameAssembler.add); buffer the frames it completes."""
        self._push(self.assembler.add(part, stamp, value, now))

    def _push(self, ready):
        for stamp, frame in ready:
            self.loop.push(stamp, self.retargeter.targets(frame))
            self.frames_in += 1

    def tick(self, t, now):
        """Advance the playback clock to ``t``; return (positions, velocities) as arrays."""
        self._push(self.assembler.flush(now))
        self.loop.tick(t)
        return self.loop.filter.positions.copy(), self.loop.filter.velocities.copy()

    def forecast(self, t, horizon_s):
        """
        Predict the commands of the next ``horizon_s`` seconds from the buffered frames.

        Runs a copy of the ServoLoop ahead at the command rate, as if no new frame came, and
        returns a list of (seconds after ``t``, positions, velocities) at the play times of the
        buffered frames in (t, t + horizon_s], or one point at t + horizon_s when none plays.
        """
        loop = copy.copy(self.loop)
        loop.buffer = copy.copy(self.loop.buffer)
        loop.watchdog = copy.copy(self.loop.watchdog)
        loop.filter = copy.deepcopy(self.loop.filter)
        buffer = loop.buffer
        shown = bisect.bisect_right(buffer.stamps, t + horizon_s - buffer.delay_s) + 1
        buffer.stamps, buffer.frames = buffer.stamps[:shown], buffer.frames[:shown]
        times = [s + buffer.delay_s - t for s in buffer.stamps]
        times = [x for x in times if 0.0 < x <= horizon_s] or [horizon_s]
        dt = 1.0 / loop.filter.rate_hz
        points, now = [], 0.0
        for x in times:
            while now + dt < x:
                now += dt
                loop.tick(t + now)
            loop.tick(t + x)
            now = x
            points.append((x, loop.filter.positions.copy(), loop.filter.velocities.copy()))
        return points

    def stats(self):
        """Counters for diagnostics: buffer, dropped frames, faults, watchdog."""
        buffer, watchdog = self.loop.buffer, self.loop.watchdog
        return {
            'buffer_depth': len(buffer),
            'frames_in': self.frames_in,
            'frames_complete': self.assembler.complete,
            'frames_held_hands': self.assembler.held_parts['hands'],
            'frames_held_face': self.assembler.held_parts['face'],
            'parts_orphaned': self.assembler.orphans,
            'dropped_stale': buffer.stale,
            'dropped_duplicate': buffer.duplicates,
            'reordered': buffer.reordered,
            'dropped_overflow': buffer.overflow,
            'clock_resets': buffer.resets,
            'safety_faults': sum(self.loop.filter.faults.values()),
            'watchdog_trips': watchdog.trips,
        }

    def watchdog_expired(self, t):
        """Whether input has stopped for longer than the watchdog timeout at ``t``."""
        watchdog = self.loop.watchdog
        return watchdog.last_input is None or not 0.0 <= t - watchdog.last_input \
            <= watchdog.timeout_s
