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
``gesture make-live``, and with ``--match-speed`` the stroke emphasis that gives it its speed.

The live card and files are :mod:`gesture_node.model.windowed`'s; this module runs the command
because choosing the emphasis measures the motion (:mod:`gesture_node.evaluate.metrics`).

A live model hears 133 ms of the future where its offline source hears 4.4 s. It cannot see an
emphasis coming, so its strokes start late and stay small: the bundled one moved 27 % slower
than the default on the validation speech, while its holds, its rest in pauses and its hand
height stayed those of the default. A gain on the whole motion (about the rest pose) would raise
the holds too; the stroke emphasis (:class:`gesture_node.smoothing.StrokeEmphasis`) scales only
what changes faster than its time constant. This module finds the gain at which the live
model, as it streams (its own windowed frames, causal smoothing), has the source's mean arm
speed on the speech given: the speed grows monotonically with the gain, so a bisection finds it.
"""

import os

import numpy as np

from gesture_node import frames
from gesture_node import skeleton
from gesture_node import smoothing
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.errors import GestureError
from gesture_node.evaluate import metrics
from gesture_node.evaluate import speech_eval
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.model import windowed

BISECTIONS = 20


def mean_arm_speed(sequences):
    """Mean over clips of each clip's mean arm speed (m/s), as gesture evaluate reports it."""
    return float(np.mean([metrics.arm_speed(s).mean() for s in sequences]))


def _live_motion(live, audio):
    """Return the live model's streamed (face, body + hands), before emphasis and skeleton."""
    face, body, hands = live.run_features(live.features(audio))
    smoother = smoothing.CausalSmoother(frames.BODY_DIM + frames.HANDS_DIM, live.smoothing_sigma)
    return face, smoother.push(np.concatenate([body, hands], axis=1))


def _emphasised(face, motion, gain, seconds):
    """One clip's sequence with the emphasis of ``gain`` applied, bones on the skeleton."""
    motion = smoothing.StrokeEmphasis(motion.shape[1], gain, seconds).push(motion)
    seq = frames.GestureSequence.from_decoder_vectors(
        face, motion[:, :frames.BODY_DIM], motion[:, frames.BODY_DIM:])
    seq.body, seq.hands = skeleton.constrain_to_skeleton(seq.body, seq.hands)
    return seq


def load_speech(paths):
    """Return [(path, 16 kHz samples)] of the audio files named by ``paths``."""
    return [(p, io.load_audio(p, features.SAMPLE_RATE)[0])
            for p in speech_eval.speech_files(paths)]


def match_speed(source, live, speech, seconds=windowed.EMPHASIS_TIME_CONSTANT_S,
                log=print):
    """
    Return the ``emphasis`` card entry at which ``live`` streams at ``source``'s arm speed.

    ``source``: the offline GestureModel (its exact output is the target); ``live``: the
    windowed live GestureModel without emphasis; ``speech``: [(path, 16 kHz samples)].
    """
    if not speech:
        raise GestureError('make-live --match-speed: no speech to match on')
    seconds_of_speech = sum(len(a) for _, a in speech) / features.SAMPLE_RATE
    log(f'make-live: matching the arm speed of {source.path} on {len(speech)} file(s), '
        f'{seconds_of_speech:.0f} s of speech')
    target = mean_arm_speed([source.generate(source.features(a)) for _, a in speech])
    clips = [_live_motion(live, a) for _, a in speech]

    def speed(gain):
        return mean_arm_speed([_emphasised(f, m, gain, seconds) for f, m in clips])

    without = speed(0.0)
    log(f'make-live: arm speed {target:.3f} m/s exact, {without:.3f} m/s live without emphasis')
    low, high = 0.0, card_mod.MAX_EMPHASIS_GAIN
    if without >= target:
        gain = 0.0
    elif speed(high) < target:
        raise GestureError(f'make-live --match-speed: even an emphasis of {high:g} leaves '
                           f'the live model slower than {target:.3f} m/s')
    else:
        for _ in range(BISECTIONS):
            middle = 0.5 * (low + high)
            low, high = (middle, high) if speed(middle) < target else (low, middle)
        gain = round(0.5 * (low + high), 3)
    reached = speed(gain)
    log(f'make-live: emphasis gain {gain:g} (time constant {seconds:g} s): '
        f'{reached:.3f} m/s live')
    return {
        'gain': gain, 'time_constant_s': float(seconds),
        'chosen_on': f'{len(speech)} file(s), {seconds_of_speech:.1f} s',
        'speech': sorted({_folder(p) for p, _ in speech}),
        'arm_speed': {'source_exact': round(target, 4), 'live_without': round(without, 4),
                      'live': round(reached, 4)},
        'note': 'chosen so that the live model, streamed at its lookahead with causal '
                "smoothing, has its source's mean arm speed on this speech (make-live "
                '--match-speed)',
    }


def _folder(path):
    return os.path.dirname(os.fspath(path)) or '.'


def add_arguments(parser):
    """Options of ``gesture make-live``: windowed.add_arguments and ``--match-speed``."""
    windowed.add_arguments(parser)
    parser.add_argument('--match-speed', action='append', default=[], metavar='SPEECH',
                        help='audio file or folder (repeatable): choose the stroke emphasis '
                             "at which the live model streams at the source's arm speed on "
                             'it (validation speech, not a test set)')


def main(args):
    """Run ``gesture make-live``."""
    emphasis = args.emphasis
    if args.match_speed:
        if emphasis is not None:
            raise GestureError('make-live: give --emphasis or --match-speed, not both')
        windowed.check_output(args.model, args.output)
        speech = load_speech(args.match_speed)
        card, data = card_mod.load_model_files(args.model)
        live = runtime.GestureModel(windowed.live_card(card, args.lookahead_ms, 'live'), data,
                                    where=f'{args.output} (without emphasis)')
        emphasis = match_speed(runtime.GestureModel.load(args.model), live, speech)
    card = windowed.make_live(args.model, args.output, args.lookahead_ms, args.name, emphasis)
    print(windowed.describe(card, args.model, args.output))
    return 0
