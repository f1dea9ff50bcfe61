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
BEAT2 importer: SMPL-X motion capture + speech -> training clips (``gesture import beat2``).

A BEAT2 take (``2_scott_0_1_1.npz`` + ``.wav``) holds ``poses`` (T, 165): SMPL-X axis-angle of
55 joints at ``mocap_frame_rate`` (30 fps), plus ``trans``, ``betas`` (300) and FLAME
``expressions`` (100). The import:

1. Resampling to 15 Hz: every joint rotation is low-passed with a [1, 2, 1] / 4 kernel (weighted
   quaternion mean) and every second frame kept, so the result is still an exact pose.
2. Forward kinematics on the canonical SMPL-X skeleton (:mod:`.smplx_skeleton`). ``trans`` and
   ``betas`` are ignored: positions are relative to the pelvis and every take gets the neutral
   shape. Finger rotations are taken as absolute (flat hand = zero pose).
3. REP-103 axes; the whole take is turned about the vertical so that the chest (spine3) faces
   +x on average (its turns relative to that mean stay in the motion, lean stays too).
4. Bone lengths set to the canonical skeleton's (:data:`gesture_node.skeleton.REST_BONE_LENGTHS`)
   along the FK bone directions, the hands moved with their wrists (``canonical_lengths``), so
   BEAT2 clips and the rest of the corpus share one body. Either way every bone length is
   constant over time.
5. ``head_rotation``: the head's rotation relative to the chest (spine3), axis-angle, REP axes.
6. Face: only ``jawOpen`` is imported, from the jaw's opening pitch / :data:`JAW_OPEN_MAX`
   clipped to [0, 1]; the other 51 weights are zero. The FLAME expressions do not map onto ARKit
   blendshapes without the FLAME model, so ``confidence_face`` is 0: no face loss is trained on
   BEAT2, and ``jawOpen`` is kept for evaluation and display.
7. Audio: the take's .wav, loudness-normalised mono 16 kHz
(:func:`gesture_node.audio.io.load_audio`),
   trimmed with the motion to their common length (frame k <-> sample round(k * 16000 / 15)).

Licence: BEAT2 is CC BY-NC 4.0. Every clip says so in ``meta['licence']`` (:data:`LICENCE`): use
it for evaluation and pipeline tests only, never for weights that ship.
"""

import json
import os
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.data import clips
from gesture_node.data.importers import smplx_skeleton as sk
from gesture_node.errors import GestureError

LICENCE = 'CC BY-NC 4.0 (BEAT2): evaluation only, never in shipped weights'
SOURCE_FPS = 30           # BEAT2's rate when a file has no mocap_frame_rate
JAW_OPEN_MAX = 0.35       # rad of jaw opening pitch that counts as jawOpen = 1 (~20 degrees)
MAX_AV_MISMATCH_S = 1.0   # audio and motion lengths may differ by at most this much


def read_take(npz_path):
    """Read a BEAT2 motion file; return (pose (T, 55, 3) float64, fps)."""
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise GestureError(f'{npz_path}: no such file') from None
    except Exception as e:
        raise GestureError(f'{npz_path}: not a readable BEAT2 .npz ({e})') from None
    if 'poses' not in data:
        raise GestureError(f'{npz_path}: no "poses" array: not a BEAT2/SMPL-X motion file')
    pose = np.asarray(data['poses'], np.float64)
    if pose.ndim != 2 or pose.shape[1] != sk.N_JOINTS * 3:
        raise GestureError(f'{npz_path}: poses has shape {pose.shape}, expected (T, 165) '
                           f'(SMPL-X axis-angle of 55 joints)')
    if not np.all(np.isfinite(pose)):
        raise GestureError(f'{npz_path}: poses has NaN or inf values')
    fps = float(data.get('mocap_frame_rate', SOURCE_FPS))
    factor = fps / frames.FPS
    if factor < 1 or abs(factor - round(factor)) > 1e-6:
        raise GestureError(f'{npz_path}: mocap_frame_rate {fps:g} is not a multiple of '
                           f'{frames.FPS} fps')
    return pose.reshape(-1, sk.N_JOINTS, 3), fps


def resample_pose(pose, factor):
    """
    Low-pass every joint rotation and keep every ``factor``-th frame.

    The low-pass is a triangular kernel of 2 * factor - 1 taps (weighted quaternion mean):
    (T, 55, 3) -> (ceil(T / factor), 55, 3) axis-angle.
    """
    factor = int(factor)
    t = pose.shape[0]
    quat = Rotation.from_rotvec(pose.reshape(-1, 3)).as_quat().reshape(t, -1, 4)
    keep = np.arange(0, t, factor)
    centre = quat[keep]
    acc = np.zeros_like(centre)
    for shift in range(1 - factor, factor):
        q = quat[np.clip(keep + shift, 0, t - 1)]
        sign = np.where(np.sum(q * centre, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        acc += (factor - abs(shift)) * sign * q
    acc /= np.linalg.norm(acc, axis=-1, keepdims=True)
    return Rotation.from_quat(acc.reshape(-1, 4)).as_rotvec().reshape(len(keep), -1, 3)


def facing_yaw(rotations):
    """Yaw (rad) of the chest's forward axis, per frame, in REP axes."""
    forward = sk.to_rep(rotations[:, sk.JOINT['spine3'], :, 2])
    return np.arctan2(forward[:, 1], forward[:, 0])


def jaw_open(rotations):
    """``jawOpen`` in [0, 1] from the jaw rotation relative to the head (T,)."""
    rel = np.swapaxes(rotations[:, sk.JOINT['head']], -1, -2) @ rotations[:, sk.JOINT['jaw']]
    chin = rel[:, :, 2]  # the jaw's forward axis in head coordinates (SMPL-X: y up, z forward)
    pitch = np.arctan2(-chin[:, 1], chin[:, 2])
    return np.clip(pitch / JAW_OPEN_MAX, 0.0, 1.0)


def fit_bone_lengths(body, hands, lengths=skeleton.REST_BONE_LENGTHS):
    """
    Rebuild (T, 13, 3) ``body`` outwards from the pelvis with new bone lengths.

    ``lengths`` are those of frames.BODY_BONES; every bone keeps its direction and each hand
    moves with its wrist. Returns (body, hands).
    """
    body = np.asarray(body, np.float64)
    out = body.copy()
    done = {'pelvis'}
    while len(done) < frames.N_BODY:
        for (a, b), length in zip(frames.BODY_BONES, lengths):
            for parent, child in ((a, b), (b, a)):
                if parent in done and child not in done:
                    i, j = frames.BODY[parent], frames.BODY[child]
                    d = body[:, j] - body[:, i]
                    d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
                    out[:, j] = out[:, i] + length * d
                    done.add(child)
    hands = np.asarray(hands, np.float64).copy()
    for h, side in enumerate(frames.HAND_SIDES):
        w = frames.BODY[f'{side}_wrist']
        hands[:, h] += (out[:, w] - body[:, w])[:, None]
    return out, hands


def pose_to_sequence(pose, fps=frames.FPS, canonical_lengths=True):
    """Convert SMPL-X ``pose`` (T, 55, 3), already at ``fps``, to a GestureSequence (steps 2-6)."""
    rotations, positions = sk.forward_kinematics(pose)
    positions = positions - positions[:, :1]
    body = sk.to_rep(sk.body_keypoints(rotations, positions))
    hands = sk.to_rep(sk.hand_keypoints(rotations, positions))
    forward = np.exp(1j * facing_yaw(rotations)).mean()
    yaw = np.angle(forward) if abs(forward) > 1e-6 else 0.0
    c, s = np.cos(-yaw), np.sin(-yaw)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    body, hands = body @ turn.T, hands @ turn.T
    if canonical_lengths:
        body, hands = fit_bone_lengths(body, hands)
    face = np.zeros((len(pose), frames.N_FACE))
    face[:, frames.FACE['jawOpen']] = jaw_open(rotations)
    head = sk.to_rep(sk.relative_rotation(rotations, 'head', 'spine3'))
    return frames.GestureSequence(body=body, head_rotation=head, hands=hands, face=face, fps=fps)


def take_subject(name):
    """Speaker name from a BEAT2 take name ('2_scott_0_1_1' -> 'scott')."""
    parts = name.split('_')
    return parts[1] if len(parts) >= 2 and parts[0].isdigit() else name


def import_beat2(npz_path, wav_path=None, out_dir='.', split_last=0.2, canonical_lengths=True):
    """
    Import one BEAT2 take; return the paths of the clips written.

    With ``split_last`` = 0 the take becomes ``out_dir/NAME.npz``. Otherwise the last
    ``split_last`` of it (by frames) becomes the held-out evaluation clip
    ``out_dir/heldout/NAME.npz`` and the rest ``out_dir/train/NAME.npz``: two dataset folders
    that share no frame.
    """
    if not 0.0 <= split_last < 1.0:
        raise GestureError(f'split_last must be in [0, 1), got {split_last}')
    name = os.path.splitext(os.path.basename(npz_path))[0]
    wav_path = wav_path or os.path.splitext(npz_path)[0] + '.wav'
    pose, fps = read_take(npz_path)
    pose = resample_pose(pose, round(fps / frames.FPS))
    speech, rate = io.load_audio(wav_path, target_rate=features.SAMPLE_RATE)
    n_audio = features.num_frames(speech.size)
    if abs(n_audio - len(pose)) > MAX_AV_MISMATCH_S * frames.FPS:
        raise GestureError(f'{npz_path}: motion is {len(pose) / frames.FPS:.2f} s but '
                           f'{wav_path} is {speech.size / rate:.2f} s')
    n = min(n_audio, len(pose))
    cut = n - int(round(split_last * n))
    parts = [('all', 0, n)] if split_last == 0 else [('train', 0, cut), ('heldout', cut, n)]
    if any(stop - start < 1 for _, start, stop in parts):
        raise GestureError(f'{npz_path}: {n} frames are too few to split off {split_last:.0%}')
    seq = pose_to_sequence(pose[:n], canonical_lengths=canonical_lengths)
    centres = features.frame_centres(n + 1)
    written = []
    for part, start, stop in parts:
        meta = {
            'subject': take_subject(name),
            'source': f'BEAT2 take {name}, frames {start}-{stop} of {n} at 15 Hz '
                      f'({start / frames.FPS:.2f}-{stop / frames.FPS:.2f} s)',
            'licence': LICENCE,
            'corpus': 'BEAT2',
            'importer': 'gesture_node.data.importers.beat2',
            'take': name,
            'segment': part if part != 'all' else 'whole take',
            'face': 'jawOpen only (SMPL-X jaw pitch / 0.35 rad); confidence_face = 0',
            'skeleton': 'canonical SMPL-X neutral FK' + (
                ', canonical bone lengths' if canonical_lengths else ''),
        }
        t = stop - start
        clip = clips.Clip(
            sequence=seq.frames_between(start, stop),
            audio=speech[centres[start]:centres[stop]], sample_rate=rate,
            confidence={'confidence_face': np.zeros(t, np.float32)}, meta=meta)
        folder = out_dir if part == 'all' else os.path.join(out_dir, part)
        path = os.path.join(folder, name + '.npz')
        clips.save_clip(path, clip)
        _write_dataset_json(folder)
        written.append(path)
    return written


def _write_dataset_json(folder):
    with open(os.path.join(folder, 'dataset.json'), 'w') as f:
        json.dump({'made_by': 'gesture import beat2', 'source': 'BEAT2 (SMPL-X motion capture)',
                   'licence': LICENCE}, f, indent=2)


def add_arguments(parser):
    """Add the ``gesture import beat2 NPZ -o DIR`` arguments to ``parser``."""
    parser.add_argument('npz', help='BEAT2 SMPL-X motion file (e.g. 2_scott_0_1_1.npz)')
    parser.add_argument('-o', '--output', required=True, help='output dataset folder')
    parser.add_argument('--wav', help='speech of the take (default: NPZ with .wav)')
    parser.add_argument('--split-last', type=float, default=0.2, metavar='FRACTION',
                        help='hold out the last FRACTION of the take as heldout/ (default 0.2; '
                             '0 writes the whole take as one clip)')
    parser.add_argument('--smplx-lengths', action='store_true',
                        help="keep the SMPL-X skeleton's bone lengths instead of the canonical")


def main(args):
    """Run ``gesture import beat2`` with parsed ``args``."""
    paths = import_beat2(args.npz, args.wav, args.output, split_last=args.split_last,
                         canonical_lengths=not args.smplx_lengths)
    for path in paths:
        clip = clips.load_clip(path)
        print(f'{path}: {len(clip.sequence)} frames ({clip.duration:.2f} s), '
              f'{clip.meta["segment"]}', file=sys.stderr)
