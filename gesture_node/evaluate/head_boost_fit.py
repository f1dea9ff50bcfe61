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
``gesture boost-head``: a model whose card gives its head the spread it was trained towards.

The head boost (:class:`gesture_node.head_boost.HeadBoost`) adds ``gain * b`` to the head
rotation r, b the band of r's own phrase-scale motion. With ``--match-teacher SPEECH`` (validation
speech, never a test set) this module runs the model (without any head boost it had) and the
motion teacher (:func:`gesture_node.evaluate.speech_eval.teacher_motion`, the default style and
energy) on the same audio and chooses, per axis, the gain at which the head's spread (the
standard deviation of each rotation component, pooled over the speech) is the teacher's. That
spread is var(r + g b) = var r + 2 g cov(r, b) + g^2 var b (b the band, gated by the speech
flag where the model reads one), so each axis is solved in closed form;
an axis already as spread as the teacher's gets 0. A model trained on video matches its own
held-out clips instead (``--match-clips FOLDER``: the spread of the clips' head rotation where
the face was tracked). ``--gain R P Y`` records gains directly.
"""

import os
import shutil

import numpy as np

from gesture_node import head_boost
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.evaluate import evaluation
from gesture_node.evaluate import speech_eval
from gesture_node.model import card as card_mod
from gesture_node.model import runtime

AXES = ('roll', 'pitch', 'yaw')


def without_boost(path):
    """Return the GestureModel at ``path`` with its card's head boost (if any) left out."""
    card, data = card_mod.load_model_files(path)
    card = {k: v for k, v in card.items() if k != 'head_boost'}
    return runtime.GestureModel(card, data, where=f'{path} (without head boost)')


def solve_gain(head, band, target_std):
    """
    Return the (3,) gains g >= 0 at which std(head + g band) per axis is ``target_std``.

    ``head``, ``band``: (N, 3) rotations and their band, pooled; ``target_std``: (3,) rad. An axis
    whose head already spreads that far gets 0; one whose band is still cannot be boosted.
    """
    head, band = np.asarray(head, np.float64), np.asarray(band, np.float64)
    var_head, var_band = head.var(axis=0), band.var(axis=0)
    cov = ((head - head.mean(axis=0)) * (band - band.mean(axis=0))).mean(axis=0)
    target = np.asarray(target_std, np.float64) ** 2
    gain = np.zeros(3)
    for k in range(3):
        if target[k] <= var_head[k]:
            continue
        if var_band[k] <= 1e-16:
            raise GestureError(f'boost-head: the {AXES[k]} axis has no phrase-scale motion to '
                               f'boost on this speech')
        gain[k] = (-cov[k] + np.sqrt(cov[k] ** 2 + var_band[k] * (target[k] - var_head[k]))
                   ) / var_band[k]
    return gain


def match_teacher(model, speech, band_s=head_boost.BAND_S, log=print):
    """
    Return the ``head_boost`` card entry that gives ``model``'s head the teacher's spread.

    ``model``: a GestureModel without head boost; ``speech``: audio files or folders. The
    teacher performs each file with the default style and energy, as ``gesture evaluate`` runs it.
    """
    clips = [speech_eval.SpeechClip(p) for p in speech_eval.speech_files(speech)]
    if not clips:
        raise GestureError('boost-head --match-teacher: no speech to match on')
    material = [(clip.path, clip.audio, speech_eval.teacher_motion(clip, i).head_rotation)
                for i, clip in enumerate(clips)]
    return _match(model, material, band_s, log, 'teacher', "the motion teacher's")


def match_clips(model, folders, band_s=head_boost.BAND_S, log=print):
    """
    Return the ``head_boost`` card entry that gives ``model``'s head the spread of real clips.

    ``folders``: clip folders (``gesture annotate`` / ``gesture import`` output) held out from
    training: the model performs each clip's audio, the target is the spread of the clip's own
    head rotation in the frames where its face was tracked.
    """
    material = []
    for folder in folders:
        for clip in evaluation.load_eval_clips(folder):
            tracked = clip.confidence['confidence_face'] > 0
            material.append((os.path.join(folder, clip.name), clip.audio,
                             clip.sequence.head_rotation[tracked]))
    if not any(len(target) for _, _, target in material):
        raise GestureError('boost-head --match-clips: no clip with a tracked face (head) to '
                           'match on')
    return _match(model, material, band_s, log, 'clips', "these clips' own")


def _match(model, material, band_s, log, target_name, whose):
    """Return the entry whose gains give ``model`` the spread of the material's target rows."""
    seconds = sum(len(audio) for _, audio, _ in material) / features.SAMPLE_RATE
    log(f'boost-head: {model.path} on {len(material)} file(s), {seconds:.0f} s, against '
        f'{whose} head')
    heads, bands = [], []
    for _, audio, _ in material:
        rows = model.features(audio)
        head = np.asarray(model.generate(rows).head_rotation, np.float64)
        heads.append(head)
        bands.append(head_boost.HeadBoost(np.zeros(3), band_s).term(
            head, model.speaking(rows, len(head))))
    head, band = np.concatenate(heads), np.concatenate(bands)
    target = np.concatenate([t for _, _, t in material]).astype(np.float64).std(axis=0)
    gain = solve_gain(head, band, target)
    if np.any(gain > head_boost.MAX_GAIN):
        raise GestureError(f'boost-head: {whose} spread would need gains '
                           f'{np.round(gain, 2).tolist()}, more than {head_boost.MAX_GAIN:g}')
    gain = np.round(gain, 3)
    after = (head + gain * band).std(axis=0)
    degrees = {name: np.round(np.degrees(v), 2).tolist()
               for name, v in (('target', target), ('before', head.std(axis=0)),
                               ('after', after))}
    log(f'boost-head: gains roll/pitch/yaw {gain.tolist()}; head std {degrees["before"]} -> '
        f'{degrees["after"]} deg (target {degrees["target"]})')
    return {
        'gain': gain.tolist(), 'band_s': [float(v) for v in band_s],
        'matched': target_name,
        'chosen_on': f'{len(material)} file(s), {seconds:.1f} s',
        'speech': sorted({os.path.dirname(path) or '.' for path, _, _ in material}),
        'head_std_deg': degrees,
        'note': f"chosen so that the head's rotation spreads per axis as far as {whose} head "
                f'on this material (boost-head --match-{target_name})',
    }


def boost_head(source, output, entry):
    """Write ``output`` (NAME.onnx + card): ``source`` with the ``head_boost`` ``entry``."""
    source, output = os.fspath(source), os.fspath(output)
    if not output.endswith('.onnx'):
        raise GestureError(f'boost-head: the output must end in .onnx, not {output!r}')
    card, _ = card_mod.load_model_files(source)
    new = dict(card, head_boost=dict(entry))
    if os.path.abspath(output) != os.path.abspath(source):
        new['name'] = os.path.splitext(os.path.basename(output))[0]
        os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
        shutil.copyfile(source, f'{output}.tmp')
        os.replace(f'{output}.tmp', output)
    card_mod.write_card(card_mod.card_path(output), new)
    return new


def add_arguments(parser):
    """Options of ``gesture boost-head``."""
    parser.add_argument('model', help='model (NAME.onnx with its card) whose head to boost')
    parser.add_argument('-o', '--output', required=True,
                        help='the boosted model, NAME.onnx (the model itself: rewrite its card)')
    parser.add_argument('--match-teacher', action='append', default=[], metavar='SPEECH',
                        help='audio file or folder (repeatable): choose the gains at which the '
                             "head spreads as far as the teacher's on it (validation speech)")
    parser.add_argument('--match-clips', action='append', default=[], metavar='FOLDER',
                        help='clip folder (repeatable; held out from training): choose the gains '
                             "at which the head spreads as far as the clips' own heads (a model "
                             'trained on video)')
    parser.add_argument('--gain', type=float, nargs=3, metavar=('ROLL', 'PITCH', 'YAW'),
                        help=f'gains to record instead (0 to {head_boost.MAX_GAIN:g}; 0 0 0 = '
                             'none)')
    parser.add_argument('--band', type=float, nargs=2, metavar=('FAST', 'SLOW'),
                        default=list(head_boost.BAND_S),
                        help='time constants (s) of the band that is boosted (default 1 4)')


def main(args):
    """Run ``gesture boost-head``."""
    band = head_boost.check_band(args.band, 'boost-head --band')
    if not args.output.endswith('.onnx'):
        raise GestureError(f'boost-head: the output must end in .onnx, not {args.output!r}')
    if bool(args.match_teacher) + bool(args.match_clips) + (args.gain is not None) != 1:
        raise GestureError('boost-head: give one of --match-teacher SPEECH, --match-clips FOLDER '
                           'or --gain ROLL PITCH YAW')
    if args.gain is not None:
        entry = {'gain': head_boost.check_gain(args.gain, 'boost-head --gain').tolist(),
                 'band_s': list(band), 'note': 'given with boost-head --gain'}
    elif args.match_teacher:
        entry = match_teacher(without_boost(args.model), args.match_teacher, band)
    else:
        entry = match_clips(without_boost(args.model), args.match_clips, band)
    boost_head(args.model, args.output, entry)
    print(f'{args.output}: head boost {entry["gain"]} (roll, pitch, yaw) over a '
          f'{band[0]:g}-{band[1]:g} s band, card {card_mod.card_path(args.output)}')
    return 0
