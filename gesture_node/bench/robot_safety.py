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
``gesture bench``, robot side: motion safety under fuzzed input, torque-off latency.

Everything runs against the package's emulators, no hardware. The bus timing of the drivers,
as their nodes run them in the real graphs, is gesture_node.bench.robot_graph's.

- ``safety_*``: the bundled social robot's retarget path (RetargetStream: Retargeter, jitter
  buffer, watchdog, SafetyFilter) and the Dynamixel driver's CommandFollower, fed fuzzed input
  (random and teleporting keypoints, NaN/inf, coincident points, face weights out of range,
  stale, future, duplicate and reordered stamps, missing parts, dropouts, bag restarts, bad
  joint_commands) for 10 minutes of simulated time at the map's rate (quick: 60 s). Every
  output command is checked against the joint map's position, velocity and acceleration
  limits, with velocity = change of the command over the step, as the filter's clock measures
  it (a clock step backwards holds the commands; the next step counts from there).
- ``torque_off_ms_after_sigterm``: the dynamixel_driver node in a subprocess with its default
  joint map against an emulated bus of that map; SIGTERM; the time until the emulator sees
  every torque off. Median of 3.
"""

import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from gesture_node import frames
from gesture_node import share
from gesture_node import skeleton
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.dynamixel_process import servos_of_joint_map
from gesture_node.drivers.servo_drivers import CommandFollower
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.robot.retarget_stream import RetargetStream
from gesture_node.robot.safety import JointLimits
from gesture_node.ros import environment

FUZZ_SECONDS = {True: 60.0, False: 600.0}
ROBOT = 'social_robot'
TORQUE_OFF_RUNS = 3
TOLERANCE = 1e-9                               # relative, for float rounding of the checks
TARGETS = {
    'safety_limit_violations': ('<=', 0),
    'torque_off_ms_after_sigterm': ('<=', 100.0),
}


def run_robot_bench(quick=True):
    """Run the safety fuzz and the torque-off benchmark; return one flat dict of results."""
    result = bench_safety(FUZZ_SECONDS[quick])
    result.update(bench_torque_off(TORQUE_OFF_RUNS))
    return result


def add_to(result, quick):
    """Add the robot-side results to a ``gesture bench`` result dict; return it."""
    result.update(run_robot_bench(quick))
    return result


# -- safety under fuzzed input ---------------------------------------------------------------

class LimitChecker:
    """Count commands outside the position, velocity and acceleration limits."""

    def __init__(self, limits):
        self.limits = limits
        self.violations = {'position': 0, 'velocity': 0, 'acceleration': 0}
        self.commands = 0
        self.peak = {'velocity': 0.0, 'acceleration': 0.0}   # largest fraction of a limit
        self.t = self.q = None
        self.v = np.zeros(len(limits))      # the filters start standing still

    def check(self, t, q):
        """Check the commands ``q`` (array in limits order) sent at time ``t``."""
        lim, q = self.limits, np.asarray(q, dtype=float)
        self.commands += 1
        margin = TOLERANCE * (1.0 + np.abs(q))
        outside = ~np.isfinite(q) | (q < lim.lower - margin) | (q > lim.upper + margin)
        self.violations['position'] += int(outside.sum())
        if self.t is not None and t - self.t <= 0.0:   # clock stepped back: commands held
            self.t = t
            return
        if self.t is not None:
            dt = t - self.t
            v = (q - self.q) / dt
            a = (v - self.v) / dt
            too_fast = np.abs(v) > lim.max_velocity * (1 + TOLERANCE) + TOLERANCE
            too_hard = np.abs(a) > lim.max_acceleration * (1 + TOLERANCE) + TOLERANCE / dt
            self.violations['velocity'] += int(too_fast.sum())
            self.violations['acceleration'] += int(too_hard.sum())
            self.peak['velocity'] = max(self.peak['velocity'],
                                        float(np.max(np.abs(v) / lim.max_velocity)))
            self.peak['acceleration'] = max(self.peak['acceleration'],
                                            float(np.max(np.abs(a) / lim.max_acceleration)))
            self.v = v
        self.t, self.q = t, q

    def total(self):
        """Return the number of violations of any kind."""
        return sum(self.violations.values())


def _sprinkle(rng, array, p):
    """Replace a fraction ``p`` of the entries of ``array`` with NaN, inf or -inf."""
    hit = rng.random(array.shape) < p
    array[hit] = rng.choice([math.nan, math.inf, -math.inf], size=int(hit.sum()))
    return array


def fuzzed_frame(rng):
    """Return a fuzzed gesture frame (body, head_rotation, hands, face), of many kinds."""
    kind = rng.choice(['near_rest', 'random', 'teleport', 'degenerate', 'huge'],
                      p=[0.45, 0.2, 0.2, 0.1, 0.05])
    body = skeleton.rest_body().astype(float)
    hands = skeleton.rest_hands().astype(float)
    if kind == 'near_rest':
        scale = rng.choice([0.01, 0.05, 0.2])
        body += rng.normal(0.0, scale, body.shape)
        hands += rng.normal(0.0, scale / 4, hands.shape)
    elif kind == 'random':
        body = rng.uniform(-1.0, 1.0, body.shape)
        hands = rng.uniform(-1.0, 1.0, hands.shape)
    elif kind == 'teleport':   # whole arms swinging to a far pose in one frame
        body[7:] += rng.uniform(-1.5, 1.5, (6, 3))
        hands += rng.uniform(-0.5, 0.5, (2, 1, 3))
    elif kind == 'degenerate':  # all points on one spot: zero-length bones
        body[:] = rng.uniform(-1, 1, 3)
        hands[:] = body[0]
    else:
        body *= 1e30
        hands *= -1e30
    head = rng.uniform(-math.pi, math.pi, 3) * rng.choice([0.1, 1.0, 10.0])
    face = rng.uniform(0.0, 1.0, frames.N_FACE)
    if rng.random() < 0.1:
        face = rng.uniform(-5.0, 5.0, frames.N_FACE)
    if rng.random() < 0.1:
        p = rng.choice([0.01, 0.3, 1.0])
        body, hands, face = (_sprinkle(rng, a, p) for a in (body, hands, face))
        # NaN only: retarget.axis_angle_to_matrix raises on an infinite rotation (math.sin),
        # which the topic cannot carry (the rotation comes from a quaternion).
        head[rng.random(3) < p] = math.nan
    return (body.astype(np.float32), head.astype(np.float32), hands.astype(np.float32),
            face.astype(np.float32))


def fuzzed_stamp(rng, stamp, previous):
    """Return the stamp of a frame due at ``stamp``: mostly right, sometimes stale or repeated."""
    u = rng.random()
    if u < 0.03:
        return stamp - rng.uniform(0.5, 30.0)     # stale
    if u < 0.05:
        return stamp + rng.uniform(0.5, 20.0)     # far future
    if u < 0.08 and previous is not None:
        return previous                           # duplicate
    if u < 0.2:
        return stamp + rng.normal(0.0, 0.05)      # jittery
    return stamp


def fuzzed_commands(rng, names, retargeted):
    """Return a joint_commands message as a dict: the retarget output, or a broken one."""
    u = rng.random()
    if u < 0.6:
        return dict(retargeted)
    chosen = [n for n in names if rng.random() < 0.7]
    values = rng.uniform(-10.0, 10.0, len(chosen))
    if u < 0.8:
        values = _sprinkle(rng, values, 0.3)
    elif u < 0.9:
        values *= 1e12
    out = dict(zip(chosen, values.tolist()))
    if rng.random() < 0.2:
        out['no_such_joint'] = 1.0
    return out


def _fuzz(rng, seconds, stream, follower, retarget_check, follower_check):
    """Run both paths for ``seconds`` of simulated time, checking every command."""
    period, frame_period = 1.0 / stream.rate_hz, 1.0 / frames.FPS
    names = follower.limits.names
    t = now = 0.0          # t: the retarget node's clock (ROS time); now: the steady clock
    next_frame, last_stamp, held_back = 0.0, None, None
    dropout_until = command_gap_until = -1.0
    while now < seconds:
        step = period * rng.uniform(0.7, 1.3)       # timer jitter
        now += step
        if rng.random() < 2e-4:                     # bag restart: ROS time jumps back
            t -= rng.uniform(1.0, 10.0)
            next_frame = t
        else:
            t += step
        if rng.random() < 1e-3:
            dropout_until = now + rng.uniform(0.2, 3.0)
        lead = rng.uniform(0.0, 1.0) if rng.random() < 0.05 else 0.0   # scheduled-mode burst
        while next_frame <= t + lead:
            stamp = fuzzed_stamp(rng, next_frame, last_stamp)
            next_frame += frame_period
            if now < dropout_until:
                continue
            parts = fuzzed_frame(rng)
            if held_back is None and rng.random() < 0.05:      # reordered: sent after the next
                held_back = (stamp, parts)
                continue
            for s, (body, head, hands, face) in [(stamp, parts)] + (
                    [held_back] if held_back else []):
                if rng.random() > 0.02:                         # else hands / face orphaned
                    stream.add('body', s, (body, head), now)
                if rng.random() > 0.1:
                    stream.add('hands', s, hands, now + rng.uniform(0.0, 0.2))
                if rng.random() > 0.1:
                    stream.add('face', s, face, now + rng.uniform(0.0, 0.2))
            held_back, last_stamp = None, stamp
        positions, _ = stream.tick(t, now)
        retarget_check.check(t, positions)
        if rng.random() < 1e-3:
            command_gap_until = now + rng.uniform(0.2, 3.0)
        if now >= command_gap_until and rng.random() < 0.95:
            retargeted = dict(zip(stream.joint_names, positions.tolist()))
            follower.command(fuzzed_commands(rng, names, retargeted), now)
        goals = follower.tick(now)
        follower_check.check(now, [goals[n] for n in names])


def bench_safety(seconds, seed=0, robot=ROBOT):
    """Fuzz the retarget path and the driver's follower for ``seconds``; count violations."""
    joint_map = load_joint_map(robot)
    stream = RetargetStream(joint_map, delay_s=0.1, watchdog_s=0.5, wait_s=0.1)
    specs = [s for s in joint_map.joints.values() if s.dynamixel is not None]
    follower = CommandFollower(JointLimits.from_specs(specs), joint_map.rate_hz, timeout_s=0.5)
    checks = (LimitChecker(stream.limits), LimitChecker(follower.limits))
    with np.errstate(all='ignore'):    # NaN/inf/1e30 input is the point here
        _fuzz(np.random.default_rng(seed), seconds, stream, follower, *checks)
    violations = {kind: sum(c.violations[kind] for c in checks) for kind in checks[0].violations}
    stats = stream.stats()
    return {
        'safety_fuzz_seconds': float(seconds),
        'safety_limit_violations': sum(violations.values()),
        'safety_violations_by_kind': violations,
        'safety_commands_checked': sum(c.commands for c in checks),
        'safety_peak_velocity_fraction': max(c.peak['velocity'] for c in checks),
        'safety_peak_acceleration_fraction': max(c.peak['acceleration'] for c in checks),
        'safety_nan_targets_held': stats['safety_faults'] + sum(
            follower.filter.faults.values()),
        'safety_frames_in': stats['frames_in'],
        'safety_stale_frames_dropped': stats['dropped_stale'],
        'safety_watchdog_trips': stats['watchdog_trips'] + follower.watchdog.trips,
    }


# -- torque off after SIGTERM ----------------------------------------------------------------

def _node_environment(log_dir):
    env = dict(os.environ, ROS_LOG_DIR=str(log_dir))
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(share.PACKAGE_PARENT),
                                                      env.get('PYTHONPATH')]))
    domain = env.get('ROS_DOMAIN_ID') or environment.free_domain_id()
    environment.configure_ros_environment(domain_id=int(domain), environ=env)
    return env


def _wait(condition, timeout_s, step_s=0.0005):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step_s)
    return condition()


def _torque_off_once(emulator, ids, log_dir, start_timeout_s=60.0):
    """Start the node, wait for torque on, SIGTERM it; return seconds until all torque off."""
    def torque():
        return {emulator.value(i, 'torque_enable') for i in ids}
    with open(os.path.join(log_dir, 'node.log'), 'w+') as log:
        child = subprocess.Popen(
            [sys.executable, '-m', 'gesture_node.ros.nodes.dynamixel_driver', '--ros-args',
             '-p', f'port:={emulator.port}', '-p', f'joint_map:={ROBOT}'],
            env=_node_environment(log_dir), stdout=log, stderr=subprocess.STDOUT)
        try:
            if not _wait(lambda: torque() == {1} or child.poll() is not None,
                         start_timeout_s, 0.01) or child.poll() is not None:
                log.seek(0)
                lines = log.read().strip().splitlines()
                raise GestureError('bench: the dynamixel_driver node did not turn torque on'
                                   + (f': {lines[-1]}' if lines else ''))
            time.sleep(0.3)                     # the bus cycle is running
            child.send_signal(signal.SIGTERM)
            sent = time.monotonic()
            if not _wait(lambda: torque() == {0}, 2.0):
                raise GestureError('bench: torque still on 2 s after SIGTERM to the '
                                   'dynamixel_driver node')
            latency = time.monotonic() - sent
            child.wait(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    return latency


def bench_torque_off(runs=TORQUE_OFF_RUNS):
    """Median torque-off latency (ms) of the dynamixel_driver node after SIGTERM."""
    servos = servos_of_joint_map(ROBOT)
    ids = [i for i, _ in servos]
    with tempfile.TemporaryDirectory() as log_dir, DynamixelBusEmulator(model=servos) as emu:
        latencies = [_torque_off_once(emu, ids, log_dir) * 1000.0 for _ in range(runs)]
    return {'torque_off_ms_after_sigterm': float(np.median(latencies)),
            'torque_off_ms_runs': latencies, 'torque_off_servos': len(ids)}
