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
The robot-stack outputs on held-out speech (``gesture bench``, section ``robot_stacks``).

One run, the same speech for every figure (``--speech``, else the BEAT2 takes 2-5 of the
shared data folder, audio the bundled models were not trained on, else a sentence of espeak-ng
speech). The bundled offline model generates each clip exactly (scheduled mode, as the
audio_player runs it), then:

**Reachy Mini** (gesture_node.robot.reachy_mini at 50 Hz) against the RE-IMPLEMENTATION of
Pollen's SwayRollRT (gesture_node/bench/sway_roll_reimpl.py, from its documented constants):

* ``*_head_self_shift``: the self-shift beat ratio (gesture_node.evaluate.metrics) applied to
  head angular speed: motion beats are the local minima of |d(roll, pitch, yaw)/dt| (both
  series on one 50 Hz grid; metrics.head_beats: a minimum counts when its prominence is at
  least 10 % of the series' 95th-percentile speed, so both are judged on their own scale; the
  model's own head is scored the same way by gesture evaluate), audio beats
  the spectral-flux onsets; BC against the clip's own speech over the mean BC against speech
  shifted 1-5.5 s (1 = chance), clips pooled, with its bootstrap interval;
* ``*_head_std_deg`` (per axis, speech only) and ``*_speed_speech_dps`` /
  ``*_speed_pause_dps``: mean head angular speed in speech and in pauses (frames quieter than
  -45 dBFS in runs of >= 0.5 s);
* ``reachy_head_self_shift_margin`` (ours minus SwayRollRT's, target >= 0) and
  ``reachy_head_std_min_deg`` (target >= 3 deg, a person's size): the issue's targets for the
  head itself, which depend on the model's head motion;
* ``reachy_head_range_ratio``: the robot's head range (5-95 % per axis, pitch and roll) over
  the model's (the mapping's targets before the limits): the mapping must not lose the
  model's motion; ``reachy_limit_violations``: targets outside Pollen's limits (0);
* ``reachy_head_gain2_*``: the same figures with the node's ``head_gain`` at 2 (default 1),
  what a team that wants a livelier head than the model's gets today;
* latency from audio to target: SwayRollRT's output needs its 50 ms hop; the Reachy Mini
  node plays frames at stamp + delay_s (0.1 s) on the audio clock, so with audio known
  ahead (scheduled) motion and sound are in sync 0.1 s after the audio is handed over; from a
  microphone (live) add the live model's algorithmic latency.

**NAO / Pepper**: the retarget stream of the Pepper joint map (config/robots/pepper.yaml, or
the head-and-arms map of tests/test_naoqi_output.py on ../shared/robots/pepper.urdf), sent as
JointAnglesWithSpeed at 20 Hz with the automatic speed fraction to an emulated ALMotion:
``nao_lag_median_ms`` (target <= 100 ms), ``nao_lag_max_ms``, ``nao_speed``.
"""

import math
import os
import pathlib

import numpy as np

from gesture_node import frames
from gesture_node.audio import analysis
from gesture_node.audio import features
from gesture_node.bench import sway_roll_reimpl
from gesture_node.errors import GestureError
from gesture_node.evaluate import metrics
from gesture_node.robot import naoqi
from gesture_node.robot import reachy_mini as rm

GRID_HZ = 50.0
SHOWN_HEAD_GAIN = 2.0   # the third column: the reachy_mini node's head_gain parameter at 2
DEG = 180.0 / math.pi
TARGETS = {'nao_lag_median_ms': ('<=', 100.0), 'reachy_limit_violations': ('<=', 0.0),
           'reachy_head_range_ratio': ('>=', 0.8),
           # the targets for the head itself (the model's work: real-voices issue)
           'reachy_head_self_shift_margin': ('>=', 0.0), 'reachy_head_std_min_deg': ('>=', 3.0)}
PEPPER_TEST_MAP = {     # a head-and-arms feature map of Pepper (also tests/test_naoqi_output.py)
    'HeadYaw': {'feature': 'head_yaw'},
    'HeadPitch': {'feature': 'head_pitch', 'limits': [-0.5, 0.5]},
    'LShoulderPitch': {'feature': 'left_shoulder_pitch', 'offset': 1.5},
    'LShoulderRoll': {'feature': 'left_shoulder_roll', 'offset': 0.15},
    'LElbowYaw': {'feature': 'left_elbow_yaw', 'offset': -1.2},
    'LElbowRoll': {'feature': 'left_elbow_roll', 'direction': -1, 'offset': -0.4},
    'LHand': {'feature': 'left_hand_close', 'direction': -1, 'gain': 0.8, 'offset': 0.9},
    'RShoulderPitch': {'feature': 'right_shoulder_pitch', 'offset': 1.5},
    'RShoulderRoll': {'feature': 'right_shoulder_roll', 'offset': -0.15},
    'RElbowYaw': {'feature': 'right_elbow_yaw', 'offset': 1.2},
    'RElbowRoll': {'feature': 'right_elbow_roll', 'offset': 0.4},
    'RHand': {'feature': 'right_hand_close', 'direction': -1, 'gain': 0.8, 'offset': 0.9},
}


def shared_folder():
    """Return the shared folder (``GESTURE_SHARED_DATA``'s parent, else ../shared)."""
    if os.environ.get('GESTURE_SHARED_DATA'):
        return pathlib.Path(os.environ['GESTURE_SHARED_DATA']).parent
    return pathlib.Path(__file__).resolve().parents[3] / 'shared'


def default_speech():
    """Return the BEAT2 takes 2-5 of the shared data, or [] when absent."""
    folder = shared_folder() / 'data' / 'beat2'
    return sorted(str(p) for p in folder.glob('2_scott_0_[2-5]_*.wav'))


def _clips(speech):
    from gesture_node.evaluate import speech_eval
    if speech:
        return [speech_eval.SpeechClip(p) for p in speech_eval.speech_files(speech)]
    from gesture_node.bench import ros_graph
    samples, description = ros_graph.speech_clip(None)
    return [speech_eval.SpeechClip(description, samples)]


def _pause_mask(clip_audio, grid):
    n = max(1, int(len(clip_audio) / features.SAMPLE_RATE * frames.FPS))
    loud = analysis.loudness_db(clip_audio, n)
    quiet = loud < metrics.SILENCE_DB
    pause = np.zeros(n, bool)
    run = int(metrics.MIN_PAUSE_S * frames.FPS)
    start = None
    for i, q in enumerate(np.append(quiet, False)):
        if q and start is None:
            start = i
        elif not q and start is not None:
            if i - start >= run:
                pause[start:i] = True
            start = None
    index = np.clip((grid * frames.FPS).astype(int), 0, n - 1)
    return pause[index]


def _motion_figures(prefix, series, clips):
    """Return the self-shift, std and speeds of [(grid, angles)], one per clip."""
    pooled, std, speech_speed, pause_speed = [], [], [], []
    for (grid, angles), clip in zip(series, clips):
        beats, speed = metrics.head_beats(grid, angles, GRID_HZ)
        duration = len(clip.audio) / features.SAMPLE_RATE
        pooled.append((beats, analysis.audio_onsets(clip.audio), duration))
        pause = _pause_mask(clip.audio, grid)
        std.append(angles[~pause])
        speech_speed.append(speed[~pause])
        pause_speed.append(speed[pause])
    own, shifted = metrics.pooled_self_shift_scores(pooled)
    ratio, ci = metrics.self_shift_ratio(own, shifted)
    speaking = np.concatenate(std)
    paused = np.concatenate(pause_speed)
    return {f'{prefix}_head_self_shift': ratio,
            f'{prefix}_head_self_shift_ci': ci,
            f'{prefix}_head_beats': int(own.size),
            f'{prefix}_head_std_deg': [round(float(v) * DEG, 2) for v in speaking.std(axis=0)],
            f'{prefix}_head_range_deg': [round(float(v) * DEG, 2) for v in
                                         np.percentile(speaking, 95, 0)
                                         - np.percentile(speaking, 5, 0)],
            f'{prefix}_speed_speech_dps': float(np.concatenate(speech_speed).mean()) * DEG,
            f'{prefix}_speed_pause_dps': float(paused.mean()) * DEG if paused.size else None}


def reachy_series(seq, stream=None):
    """Run one sequence through a ReachyMiniStream; return (grid, robot, model) angles."""
    stream = stream or rm.ReachyMiniStream(delay_s=0.0)
    for k in range(len(seq)):
        stream.add_frame(k / frames.FPS, (seq.body[k], seq.head_rotation[k], seq.hands[k],
                                          seq.face[k]))
    grid = np.arange(0.0, len(seq) / frames.FPS, 1.0 / GRID_HZ)
    robot = np.array([stream.tick(t) for t in grid])
    model = np.array([[u[a] for a in rm.AXES] for _, u in stream.unlimited])
    model_t = np.array([s for s, _ in stream.unlimited])
    return grid, robot, metrics.resample(model_t, model, grid)


def _world_head(values):
    i = {a: rm.AXES.index(a) for a in rm.AXES}
    return np.stack([values[:, i['roll']], values[:, i['pitch']],
                     values[:, i['yaw_rel']] + values[:, i['body_yaw']]], axis=1)


def pepper_map():
    """Return the Pepper joint map: the bundled one, else the test map on pepper.urdf."""
    from gesture_node.robot.joint_map import bundled_joint_map, load_joint_map
    from gesture_node.robot.joint_map import parse_joint_map
    try:
        return load_joint_map(bundled_joint_map('pepper')), 'config/robots/pepper.yaml'
    except GestureError:
        pass
    urdf = shared_folder() / 'robots' / 'pepper.urdf'
    if not urdf.is_file():
        raise GestureError(f'no Pepper joint map (config/robots/pepper.yaml) and no {urdf}')
    joints = {n: {'max_velocity': 3.0, 'max_acceleration': 20.0, **e}
              for n, e in PEPPER_TEST_MAP.items()}
    return (parse_joint_map({'robot': str(urdf), 'rate_hz': 50, 'joints': joints},
                            str(urdf.with_suffix('.yaml'))),
            'the head-and-arms test map on ../shared/robots/pepper.urdf')


def nao_figures(sequences, rate_hz=20.0):
    """Emulated ALMotion lag of the Pepper map's retarget stream over the sequences."""
    from gesture_node.robot.retarget_stream import RetargetStream
    joint_map, source = pepper_map()
    vmax = naoqi.max_velocities(joint_map)
    speed = naoqi.speed_fraction(joint_map, vmax)
    lags = []
    for seq in sequences:
        stream = RetargetStream(joint_map, delay_s=0.0, watchdog_s=0.5)
        for k in range(len(seq)):
            for part, value in (('body', (seq.body[k], seq.head_rotation[k])),
                                ('hands', seq.hands[k]), ('face', seq.face[k])):
                stream.add(part, k / frames.FPS, value, now=0.0)
        times = np.arange(0.0, len(seq) / frames.FPS, 1.0 / joint_map.rate_hz)
        commands = np.array([stream.tick(t, 0.0)[0] for t in times])
        lag = naoqi.follow_lag(*naoqi.emulate(times, commands, stream.joint_names, vmax,
                                              rate_hz, speed))
        lags += lag['lags_s']
    return {'nao_map': source, 'nao_rate_hz': rate_hz, 'nao_speed': round(speed, 4),
            'nao_lag_median_ms': float(np.median(lags)) * 1e3 if lags else None,
            'nao_lag_max_ms': float(max(lags)) * 1e3 if lags else None,
            'nao_joints_measured': len(lags)}


def run_robot_stacks_bench(speech=None, model_path=None):
    """Return the section's figures (dict)."""
    from gesture_node.model import runtime
    from gesture_node.stream.gesture_stream import GestureStream
    paths = speech or default_speech() or None
    clips = _clips(paths)
    model = runtime.GestureModel.load(model_path or runtime.default_model_path())
    sequences = [model.generate(model.features(clip.audio)) for clip in clips]
    ours, model_head, sway, gained, violations = [], [], [], [], 0
    for seq, clip in zip(sequences, clips):
        grid, robot, unlimited = reachy_series(seq)
        for row in robot:
            t = rm.full_body_target(row)
            violations += bool(rm.limit_violations(t['target_head_pose'],
                                                   t['target_body_yaw'], t['target_antennas']))
        ours.append((grid, _world_head(robot)))
        model_head.append(_world_head(unlimited))
        grid, robot, _ = reachy_series(seq, rm.ReachyMiniStream(
            rm.ReachyMiniMapper(head_gain=SHOWN_HEAD_GAIN), delay_s=0.0))
        gained.append((grid, _world_head(robot)))
        times, angles = sway_roll_reimpl.sway(clip.audio)
        sway_grid = np.arange(times[0], times[-1], 1.0 / GRID_HZ)
        sway.append((sway_grid, metrics.resample(times, angles, sway_grid)))
    result = {'robot_stacks_speech': [c.path for c in clips],
              'robot_stacks_speech_s': round(sum(len(c.audio) for c in clips)
                                             / features.SAMPLE_RATE, 1),
              'reachy_rate_hz': GRID_HZ, 'reachy_limit_violations': violations}
    result.update(_motion_figures('reachy', ours, clips))
    result.update(_motion_figures(f'reachy_head_gain{SHOWN_HEAD_GAIN:g}', gained, clips))
    result.update(_motion_figures('swayroll_reimpl', sway, clips))
    robot_all = np.concatenate([h for _, h in ours])
    model_all = np.concatenate(model_head)
    spans = [(np.percentile(robot_all[:, j], 95) - np.percentile(robot_all[:, j], 5))
             / max(np.percentile(model_all[:, j], 95) - np.percentile(model_all[:, j], 5),
                   1e-9) for j in (0, 1)]
    result['reachy_head_range_ratio'] = float(min(spans))
    if result['reachy_head_self_shift'] is not None and \
            result['swayroll_reimpl_head_self_shift'] is not None:
        result['reachy_head_self_shift_margin'] = (result['reachy_head_self_shift']
                                                   - result['swayroll_reimpl_head_self_shift'])
    result['reachy_head_std_min_deg'] = min(result['reachy_head_std_deg'])
    live = runtime.GestureModel.load(runtime.default_model_path(runtime.LIVE_MODEL))
    live_latency = GestureStream(live, mode='live').algorithmic_latency_s
    result.update({'swayroll_reimpl_latency_ms': sway_roll_reimpl.LATENCY_S * 1e3,
                   'reachy_latency_scheduled_ms': 100.0,
                   'reachy_latency_live_ms': round((live_latency + 0.1) * 1e3, 1)})
    try:
        result.update(nao_figures(sequences))
    except GestureError as e:
        result['nao_reason'] = str(e)
    return result


def format_table(result):
    """Return the side-by-side as a Markdown table."""
    rows = [('head self-shift beat ratio (1 = chance)', 'head_self_shift', '{:.3f}'),
            ('head beats', 'head_beats', '{}'),
            ('head std in speech, roll/pitch/yaw (deg)', 'head_std_deg', '{}'),
            ('head range 5-95 % in speech (deg)', 'head_range_deg', '{}'),
            ('head speed in speech (deg/s)', 'speed_speech_dps', '{:.2f}'),
            ('head speed in pauses (deg/s)', 'speed_pause_dps', '{:.2f}')]
    gain = f'reachy_head_gain{SHOWN_HEAD_GAIN:g}'
    lines = ['| | gesture_node → Reachy Mini | the same, head_gain '
             f'{SHOWN_HEAD_GAIN:g} | SwayRollRT (re-implementation) |',
             '| --- | --- | --- | --- |']
    for label, key, fmt in rows:
        cells = []
        for prefix in ('reachy', gain, 'swayroll_reimpl'):
            value = result.get(f'{prefix}_{key}')
            ci = result.get(f'{prefix}_{key}_ci')
            text = '–' if value is None else fmt.format(value)
            if ci:
                text += f' ({ci[0]:.3f}–{ci[1]:.3f})'
            cells.append(text)
        lines.append(f'| {label} | {" | ".join(cells)} |')
    latency = (f'{result["reachy_latency_scheduled_ms"]:.0f} ms scheduled, '
               f'{result["reachy_latency_live_ms"]:.0f} ms live')
    lines.append(f'| latency audio → target | {latency} | {latency} | '
                 f'{result["swayroll_reimpl_latency_ms"]:.0f} ms |')
    return '\n'.join(lines)


def bench_keys(speech=None, model_path=None):
    """Return the section's figures, or ``robot_stacks_reason`` when it cannot run."""
    try:
        return {**run_robot_stacks_bench(speech, model_path), 'robot_stacks_reason': None}
    except GestureError as e:
        return {'robot_stacks_reason': str(e)}
