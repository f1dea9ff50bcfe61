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
``gesture evaluate ... --speech PATH ...``: the models on real speech that has no motion capture.

Held-out speech *with* motion is scarce (12.7 s of BEAT2 take 1), while beat consistency is a
mean over motion beats - a few dozen of them on such a clip, so its sampling error (±0.07) is as
large as the differences the table is read for. Real speech alone is plentiful (BEAT2 takes
2-5, LJ Speech), and the reference-free metrics need no motion: BC, beats/s, L1div, arm speed,
jaw with loudness, rest after pauses, bone lengths. So ``--speech`` adds one table over those
files, with a 95 % percentile-bootstrap interval of BC (:func:`metrics.bootstrap_ci`, over
the pooled motion beats), and rows

* each model (the same generation as in the main tables),
* ``mean pose`` (no motion beats, so no BC: it never moves),
* ``teacher``: the training corpus's audio teacher (gesture_node.data.synth.motion, style
  ``right_handed``) performing the speech itself: what the models were taught to do,
* ``wrong audio``: real motion (the ground truth of the first DATA folder's clips whose arms
  are tracked, joined and repeated cyclically) laid under each speech file: how real motion
  that ignores this speech scores - the chance level of BC for this speech.

Head and gesture space: ``head°`` is the standard deviation of the head's rotation per axis
(degrees, the files pooled) and ``head°/s`` its mean angular speed; ``front`` the share of
speech time (the teacher's speech activity) x hands with the wrist 10 cm or more above the
hips, in front of the torso (:func:`metrics.hand_space`; the row keeps the height and
lateral distributions).

With a style / energy (``gesture evaluate --style S --energy E``) the conditioned models and
the teacher row perform that style and energy.

Every row but the teacher's also gets its share of the teacher's margin over chance on the
same speech, ``(r - 1) / (r_teacher - 1)`` of the self-shift ratios (column ``share``: 100 %
is the teacher's timing, 0 % chance), with a bootstrap interval that resamples the row's and
the teacher's motion beats independently (:func:`metrics.margin_share`). It is what a student
keeps of what it was taught, on speech it never heard; None where the teacher is at chance.
"""

import os

import numpy as np

from gesture_node import frames
from gesture_node.audio import analysis
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.audio import prosody
from gesture_node.data.synth import motion
from gesture_node.errors import GestureError
from gesture_node.evaluate import metrics
from gesture_node.evaluate import tables

AUDIO_EXTENSIONS = ('.wav', '.flac', '.mp3', '.ogg')
TEACHER = 'teacher'          # the row of the audio teacher's own motion on the speech
TEACHER_STYLE = 'right_handed'
TEACHER_SEED = 0
COLUMNS = (
    ('bc', 'BC', '{:.3f}', 'beat consistency, sigma 0.1 s (pooled over motion beats)'),
    ('bc_ci', 'BC 95 % CI', '[{:.3f}, {:.3f}]', 'bootstrap interval of BC'),
    ('self_shift', 'BC/shift', '{:.3f}',
     'BC with its own speech / BC with the speech 1-5.5 s away (1 = chance)'),
    ('self_shift_ci', 'BC/shift 95 % CI', '[{:.3f}, {:.3f}]',
     'bootstrap interval of the self-shift ratio (over motion beats)'),
    ('teacher_share', 'share', '{:.0%}',
     "share of the teacher's margin: (BC/shift - 1) / (the teacher's BC/shift - 1)"),
    ('teacher_share_ci', 'share 95 % CI', '[{:.0%}, {:.0%}]',
     "bootstrap interval of the share (the row's and the teacher's beats resampled)"),
    ('motion_beats', 'beats', '{:d}', 'motion beats the BC averages over'),
    ('beats_per_s', 'beats/s', '{:.2f}', 'motion beats per second'),
    ('arm_speed', 'arm m/s', '{:.3f}', 'mean speed of the arm joints and hand keypoints'),
    ('l1div', 'L1div', '{:.4f}', 'L1 diversity (m), mean over files'),
    ('jaw_r_loudness', 'jaw~dB', '{:+.2f}', 'Pearson r of jawOpen with loudness, mean'),
    ('rest_reached', 'rested', '{:.0%}', 'fraction of pauses > 0.5 s that reach rest'),
    ('rest_in_time', 'rest<=0.5s', '{:.0%}',
     'fraction of pauses > 0.5 s at rest within 0.5 s of their start (the target)'),
    ('bone_frames_over_20', 'bone>20%', '{:.1%}', 'frames with a bone more than 20 % off'),
    ('head_std', 'head°', '{:.1f}/{:.1f}/{:.1f}',
     "std of the head's rotation per axis (degrees, x/y/z of the axis-angle)"),
    ('head_speed', 'head°/s', '{:.1f}', 'mean angular speed of the head (degrees/s)'),
    ('head_self_shift', 'head BC/shift', '{:.3f}',
     "the self-shift ratio of the head's beats (angular-speed minima, metrics.head_beats)"),
    ('hands_front', 'front', '{:.0%}',
     'share of speech time x hands with the wrist >= 10 cm above the hips, in front'),
)


def speech_files(paths):
    """Audio files named by ``paths`` (files, or folders searched one level); sorted, unique."""
    found = []
    for path in paths:
        path = os.fspath(path)
        if os.path.isdir(path):
            found += [os.path.join(path, f) for f in sorted(os.listdir(path))
                      if f.lower().endswith(AUDIO_EXTENSIONS)]
        elif os.path.isfile(path):
            found.append(path)
        else:
            raise GestureError(f'--speech {path}: no such file or folder')
    if not found:
        raise GestureError(f'--speech {" ".join(map(str, paths))}: no audio files '
                           f'({", ".join(AUDIO_EXTENSIONS)})')
    return sorted(set(found))


class SpeechClip:
    """One speech file: 16 kHz samples (loudness-normalised), its MFCC and loudness."""

    def __init__(self, path, audio=None):
        """Load ``path``, or take ``audio`` (16 kHz samples; ``path`` then only names it)."""
        self.path = path
        self.name = os.path.splitext(os.path.basename(path))[0]
        if audio is None:
            self.audio, _ = io.load_audio(path, features.SAMPLE_RATE)
        else:
            self.audio = np.asarray(audio, np.float32)
        self.mfcc = features.mfcc(self.audio)
        if len(self.mfcc) < 4:
            raise GestureError(f'{path}: {len(self.mfcc)} frames of speech is too short')
        self.loudness = analysis.loudness_db(self.audio, len(self.mfcc))
        self._speaking = None

    @property
    def speaking(self):
        """Return the (T,) frames inside the teacher's speech activity (computed once)."""
        if self._speaking is None:
            t = np.arange(len(self.mfcc)) / frames.FPS
            mask = np.zeros(len(t), bool)
            for a, b in prosody.analyse(self.audio, features.SAMPLE_RATE).intervals:
                mask |= (t >= a) & (t < b)
            self._speaking = mask
        return self._speaking


def teacher_motion(clip, index, style=TEACHER_STYLE, energy=motion.DEFAULT_ENERGY):
    """Return the audio teacher's own motion for a speech clip (gesture_node.data.synth.motion)."""
    rng = np.random.default_rng([TEACHER_SEED, index])
    return motion.perform(clip.audio, features.SAMPLE_RATE, len(clip.mfcc),
                          motion.STYLES[style or TEACHER_STYLE], 1.0, rng,
                          energy=motion.DEFAULT_ENERGY if energy is None else energy).sequence


def wrong_audio_motion(real_sequences, lengths):
    """Cut real motion (joined, cyclic) into sequences of ``lengths`` frames, one after another."""
    joined = {k: np.concatenate([s.arrays()[k] for s in real_sequences])
              for k in real_sequences[0].arrays()}
    total = len(joined['body'])
    out, start = [], 0
    for n in lengths:
        index = (start + np.arange(n)) % total
        out.append(frames.GestureSequence(**{k: v[index] for k, v in joined.items()}))
        start += n
    return out


def sequence_metrics(sequences, speech):
    """Score ``sequences`` (one per speech clip) on ``speech``: the COLUMNS of one row."""
    return scored_metrics(sequences, speech)[0]


def scored_metrics(sequences, speech):
    """
    Return (the COLUMNS of one row, (own, shifted) per-beat self-shift scores) of ``sequences``.

    The row's ``teacher_share`` is None here: :func:`add_teacher_shares` fills it in.
    """
    scores, beats, speed, div, jaw, bones, timelines = [], 0, [], [], [], [], []
    rested, pauses = [], 0
    heads, head_speeds, head_steps, placed, head_timelines = [], [], [], [], []
    seconds = 0.0
    for seq, clip in zip(sequences, speech):
        t = min(len(seq), len(clip.loudness))
        seq = seq.frames_between(0, t)
        times = metrics.motion_beats(seq)
        beats += len(times)
        onsets = analysis.audio_onsets(clip.audio)
        scores.append(metrics.beat_scores(times, onsets))
        timelines.append((times, onsets, t / seq.fps))
        head_timelines.append((metrics.head_beat_times(seq), onsets, t / seq.fps))
        seconds += t / seq.fps
        speed.append(metrics.arm_speed(seq).mean())
        div.append(metrics.l1_diversity(metrics.keypoints(seq)))
        r = analysis.pearson(seq.face[:, frames.FACE['jawOpen']], clip.loudness[:t])
        if r is not None:
            jaw.append(r)
        found, n = metrics.rest_times(seq.body, clip.loudness[:t])
        rested, pauses = rested + found, pauses + n
        bones.append(metrics.bone_length_error(seq.body))
        heads.append(np.asarray(seq.head_rotation, np.float64))
        _, head_speed = metrics.head_motion(seq)
        head_speeds.append(head_speed * (t - 1))
        head_steps.append(t - 1)
        placed.append(seq)
    pooled = np.concatenate(scores)
    joined = frames.GestureSequence(**{k: np.concatenate([p.arrays()[k] for p in placed])
                                       for k in placed[0].arrays()})
    space = metrics.hand_space(joined, np.concatenate([c.speaking[:len(p)]
                                                       for c, p in zip(speech, placed)]))
    shift_scores = metrics.pooled_self_shift_scores(timelines)
    ratio, ratio_ci = metrics.self_shift_ratio(*shift_scores)
    head_ratio, _ = metrics.self_shift_ratio(*metrics.pooled_self_shift_scores(head_timelines))
    return {
        'self_shift': ratio,
        'self_shift_ci': ratio_ci,
        'teacher_share': None,
        'teacher_share_ci': None,
        'bc': float(pooled.mean()) if pooled.size else None,
        'bc_ci': metrics.bootstrap_ci(pooled),
        'motion_beats': int(pooled.size),
        'beats_per_s': beats / seconds,
        'arm_speed': float(np.mean(speed)),
        'l1div': float(np.mean(div)),
        'jaw_r_loudness': float(np.mean(jaw)) if jaw else None,
        'rest_reached': len(rested) / pauses if pauses else None,
        'rest_in_time': metrics.rest_in_time(rested, pauses),
        'bone_frames_over_20': metrics.frames_over(np.concatenate(bones)),
        'head_std': [float(v) for v in np.degrees(np.concatenate(heads).std(axis=0))],
        'head_speed': float(sum(head_speeds) / max(1, sum(head_steps))),
        'head_self_shift': head_ratio,
        'hands_front': space['front'] if space else None,
        'hand_space': space,
    }, shift_scores


def add_teacher_shares(rows, scores, teacher=TEACHER):
    """Fill in every row's share of the ``teacher`` row's margin (``scores``: row -> scores)."""
    for name, row in rows.items():
        if name == teacher or teacher not in scores:
            continue
        row['teacher_share'], row['teacher_share_ci'] = metrics.margin_share(
            scores[name], scores[teacher])
    return rows


def evaluate_speech(rows_models, paths, real_sequences, mean_pose, log=None, style=None,
                    energy=None):
    """
    Score the models on speech files; return the report (data, files, seconds, rows).

    ``rows_models``: [(row name, runtime.GestureModel)]; ``real_sequences``: real motion for
    the wrong-audio row (empty: no such row); ``mean_pose(n_frames)`` -> GestureSequence.
    ``style`` / ``energy``: what the teacher row performs (the caller sets the models');
    None: the teacher's right_handed style at its default energy.
    """
    speech = [SpeechClip(p) for p in speech_files(paths)]
    seconds = sum(len(c.mfcc) for c in speech) / frames.FPS
    if log:
        log(f'speech: {len(speech)} files, {seconds:.1f} s')
    rows, scores = {}, {}
    for name, model in rows_models:
        rows[name], scores[name] = scored_metrics(
            [model.generate(model.features_like(c.audio, c.mfcc)) for c in speech], speech)
        if log:
            log(f'speech: {name} done')
    rows['mean pose'], scores['mean pose'] = scored_metrics(
        [mean_pose(len(c.mfcc)) for c in speech], speech)
    rows[TEACHER], scores[TEACHER] = scored_metrics(
        [teacher_motion(c, i, style, energy) for i, c in enumerate(speech)], speech)
    if real_sequences:
        real = wrong_audio_motion(real_sequences, [len(c.mfcc) for c in speech])
        rows['wrong audio'], scores['wrong audio'] = scored_metrics(real, speech)
    add_teacher_shares(rows, scores)
    return {'data': [os.fspath(p) for p in paths], 'files': [c.name for c in speech],
            'seconds': round(seconds, 2),
            'style': style or TEACHER_STYLE,
            'energy': motion.DEFAULT_ENERGY if energy is None else float(energy),
            'columns': {key: desc for key, _, _, desc in COLUMNS}, 'rows': rows}


def format_table(report):
    """Format a speech report as a fixed-width table."""
    def cell(key, fmt, value):
        if value is None:
            return '-'
        return (fmt.format(*value) if key.endswith('_ci') or key == 'head_std'
                else fmt.format(value))
    lines = tables.text_table(
        [header for _, header, _, _ in COLUMNS],
        [(name, [cell(key, fmt, row.get(key)) for key, _, fmt, _ in COLUMNS])
         for name, row in report['rows'].items()])
    lines.append(f'real speech without motion: {len(report["files"])} file(s), '
                 f'{report["seconds"]:.1f} s from {", ".join(report["data"])}')
    lines.append(f"share: (BC/shift - 1) / ({TEACHER}'s BC/shift - 1), the part of the "
                 f"teacher's margin over chance a row keeps on this speech")
    return '\n'.join(lines)
