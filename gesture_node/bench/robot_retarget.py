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
``gesture bench``, your robot: kinematic retargeting onto real URDFs.

For every URDF in the shared robots folder (``../shared/robots``: Pepper, Poppy Torso, Baxter,
iCub) and the bundled Pepper: ``gesture robot init`` (into a temporary folder), then
``gesture robot check`` on the built-in poses and on the default model's motion for held-out
real speech (``../shared/data/speech/real``: LibriSpeech and AMI clips no model was trained
on). Reported per robot (``retarget_ROBOT_*``) and as the worst over robots (the targets):

- direction error, upper arm and forearm (both sides), median and p90 over the frames no limit
  clips (a position limit, or in the speech the velocity limit: robot_check), and the share of
  frames clipped; head direction median where the head has pan and
  tilt (Baxter's only pans: reported, not a target);
- the commands after the safety filter at the map's rate: limit violations (position,
  velocity, acceleration) and the largest step over what the velocity limit allows;
- the cost of one 15 Hz frame of the Retargeter on one core, median and p99, on the 7-DOF
  Baxter arms + head;
- a 15 s render onto each robot (``gesture render``'s robot figure: the stills' path).
"""

import math
import pathlib
import tempfile
import time

import numpy as np

from gesture_node import share
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.blas_threads import limit_blas_threads
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.robot import robot_check
from gesture_node.robot import robot_init
from gesture_node.robot.retarget import Retargeter
from gesture_node.robot.safety import JointLimits
from gesture_node.robot.safety import SafetyFilter
from gesture_node.stream.generate import generate_from_audio

SHARED = share.PACKAGE_PARENT.parent / 'shared'
SPEECH = ('librispeech/2412-153948-0000.flac', 'librispeech/libri-1088-134315-0000.wav',
          'ami/ES2011a.Headset-0-40s-46s.wav', 'ami/ami_dev00.wav')
COST_ROBOT = 'baxter'
TARGETS = {
    'retarget_upper_arm_median_deg': ('<=', 5.0),
    'retarget_upper_arm_p90_deg': ('<=', 12.0),
    'retarget_forearm_median_deg': ('<=', 5.0),
    'retarget_forearm_p90_deg': ('<=', 12.0),
    'retarget_head_median_deg': ('<=', 3.0),
    'retarget_limit_violations': ('<=', 0),
    'retarget_step_over_velocity_limit': ('<=', 1.0),
    'retarget_frame_ms_median': ('<=', 1.0),
    'retarget_frame_ms_p99': ('<=', 3.0),
    'retarget_robots_failed': ('<=', 0),
}
TOLERANCE = 1e-9


def robots(shared=SHARED):
    """Return {name: URDF path} of the robots benchmarked: the shared ones, bundled Pepper."""
    out = {p.stem: p for p in sorted((shared / 'robots').glob('*.urdf'))}
    for root in share.package_roots():
        bundled = pathlib.Path(root) / 'urdf' / 'pepper.urdf'
        if bundled.is_file():
            out.setdefault('pepper_bundled', bundled)
            break
    return out


def speech_sequences(shared=SHARED, names=SPEECH):
    """Return the default model's motion (GestureSequences) for the held-out clips that exist."""
    model = runtime.GestureModel.load(runtime.default_model_path())
    out = []
    for name in names:
        path = shared / 'data' / 'speech' / 'real' / name
        if path.is_file():
            samples, _ = io.load_audio(path, target_rate=features.SAMPLE_RATE)
            out.append(generate_from_audio(model, samples))
    return out


def safety_check(jm, seq):
    """(limit violations, largest step / velocity-limit step) of the filtered commands."""
    targets = Retargeter(jm).sequence(seq)
    limits = JointLimits.from_joint_map(jm)
    rate = jm.rate_hz
    safety = SafetyFilter(limits, rate_hz=rate)
    dt = 1.0 / rate
    names = limits.names
    previous, velocity_previous = None, None
    violations, worst = 0, 0.0
    steps = int(len(seq) / seq.fps * rate)
    for k in range(steps):
        row = targets[min(int(k * seq.fps / rate), len(targets) - 1)]
        out = safety.step(dict(zip(names, row)))
        q = np.array([out[n] for n in names])
        violations += int(np.sum((q < limits.lower - TOLERANCE) | (q > limits.upper + TOLERANCE)))
        if previous is not None:
            v = (q - previous) / dt
            worst = max(worst, float(np.max(np.abs(v) / limits.max_velocity)))
            violations += int(np.sum(np.abs(v) > limits.max_velocity * (1 + 1e-6) + TOLERANCE))
            if velocity_previous is not None:
                a = (v - velocity_previous) / dt
                violations += int(np.sum(np.abs(a) > limits.max_acceleration * (1 + 1e-6)
                                         + 1e-6))
            velocity_previous = v
        previous = q
    return violations, worst


def frame_cost_ms(jm, seq, repeats=3):
    """Median and p99 of one Retargeter frame (ms), warm, one BLAS thread."""
    retargeter = Retargeter(jm)
    times = []
    for _ in range(repeats):
        retargeter.reset()
        for t in range(len(seq)):
            frame = (seq.body[t], seq.head_rotation[t], seq.hands[t], seq.face[t])
            start = time.perf_counter()
            retargeter.targets(frame)
            times.append(time.perf_counter() - start)
    times = np.array(times[5:]) * 1e3
    return float(np.median(times)), float(np.percentile(times, 99))


def render_ok(jm, seq):
    """Pose the robot figure (gesture render's) for every frame of ``seq``; True if all draw."""
    from gesture_node.render.robot import RobotFigure
    figure = RobotFigure.for_sequence(jm, seq, seq.fps, 1.0, 0.0)
    return all(len(figure.shapes(k)) > 0 for k in range(len(figure)))


def _worst(rows, key):
    values = [row[key] for row in rows if row.get(key) is not None]
    return max(values) if values else None


def bench_robot(name, urdf, sequences, folder):
    """Init, check, safety and render of one robot; a flat dict of ``retarget_NAME_*``."""
    prefix = f'retarget_{name}_'
    out = {}
    try:
        survey, jm = robot_init.init_robot(urdf, folder / f'{name}.yaml')
    except GestureError as e:
        return {f'{prefix}error': str(e)}
    checker = robot_check.Checker(jm)
    poses = robot_check.summarise(list(checker.poses().values()))
    rows = []
    for seq in sequences:
        rows += checker.sequence(seq)
    motion = robot_check.summarise(rows) if rows else {}
    for source, report in (('poses', poses), ('speech', motion)):
        for part in ('upper_arm', 'forearm'):
            entries = [report[f'{side}_{part}'] for side in ('left', 'right')
                       if f'{side}_{part}' in report]
            for stat in ('median', 'p90'):
                values = [e.get(f'unclipped_{stat}_deg') for e in entries]
                values = [v for v in values if v is not None]
                out[f'{prefix}{source}_{part}_{stat}_deg'] = max(values) if values else None
            out[f'{prefix}{source}_{part}_clipped_share'] = max(
                (e['clipped_share'] for e in entries), default=None)
        if 'head' in report:
            out[f'{prefix}{source}_head_median_deg'] = report['head']['median_deg']
    out[f'{prefix}head_joints'] = len(survey.head_joints)
    out[f'{prefix}kinematic_joints'] = len(jm.kinematic_joints)
    out[f'{prefix}not_placed'] = len(survey.notes)
    violations, worst = 0, 0.0
    for seq in sequences:
        v, w = safety_check(jm, seq)
        violations, worst = violations + v, max(worst, w)
    out[f'{prefix}limit_violations'] = violations
    out[f'{prefix}step_over_velocity_limit'] = round(worst, 4)
    long = max(sequences, key=len) if sequences else None
    if long is not None:
        out[f'{prefix}render_ok'] = render_ok(jm, long.frames_between(0, 15 * int(long.fps)))
    if name == COST_ROBOT and sequences:
        median, p99 = frame_cost_ms(jm, long)
        out['retarget_frame_ms_median'] = round(median, 4)
        out['retarget_frame_ms_p99'] = round(p99, 4)
    return out


def run_retarget_bench(shared=SHARED, log=None):
    """Run the section; return one flat dict (``retarget_reason`` when it cannot run)."""
    found = robots(shared)
    if not (shared / 'robots').is_dir():
        return {'retarget_reason': f'no shared robots in {shared / "robots"}'}
    limit_blas_threads()
    sequences = speech_sequences(shared)
    result = {'retarget_robots': sorted(found), 'retarget_speech_clips': len(sequences),
              'retarget_speech_seconds': round(sum(len(s) / s.fps for s in sequences), 2)}
    with tempfile.TemporaryDirectory() as tmp:
        for name, urdf in found.items():
            if log:
                log(f'retarget bench: {name}')
            result.update(bench_robot(name, urdf, sequences, pathlib.Path(tmp)))
    per_robot = [{k[len(f'retarget_{n}_'):]: v for k, v in result.items()
                  if k.startswith(f'retarget_{n}_')} for n in found]
    result['retarget_robots_failed'] = sum('error' in r or not r.get('render_ok', True)
                                           for r in per_robot)
    for part in ('upper_arm', 'forearm'):
        for stat in ('median', 'p90'):
            result[f'retarget_{part}_{stat}_deg'] = max(
                (v for v in (_worst(per_robot, f'{s}_{part}_{stat}_deg')
                             for s in ('poses', 'speech')) if v is not None), default=None)
    heads = [r for r in per_robot if r.get('head_joints', 0) >= 2]
    result['retarget_head_median_deg'] = max(
        (v for v in (_worst(heads, f'{s}_head_median_deg') for s in ('poses', 'speech'))
         if v is not None), default=None)
    result['retarget_limit_violations'] = sum(r.get('limit_violations', 0) for r in per_robot)
    result['retarget_step_over_velocity_limit'] = _worst(per_robot, 'step_over_velocity_limit')
    if not math.isfinite(result['retarget_step_over_velocity_limit'] or 0.0):
        result['retarget_step_over_velocity_limit'] = None
    return result
