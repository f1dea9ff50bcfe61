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
``gesture make-live``: a windowed live model from an offline (symmetric) one, no training.

The network and its weights stay as they are (the ONNX file is copied byte for byte). What
changes is the card, and with it how the model runs (card ``windowed``):

* every output frame t is computed from its own window, from the pooling grid at least R
  frames before t to ``lookahead`` frames after it, so no frame depends on audio past its
  lookahead, and a stream computes the same frames as the offline run;
* the rows are the live front end's: backward-delta MFCC (no wait past the 64 ms analysis
  window), and for a network that reads the prosody channels the causal ones of
  :mod:`gesture_node.audio.live_prosody`. Inside each window the deltas are made centred again
  (:func:`gesture_node.audio.features.centred_deltas_in_window`): the window's last frame is
  treated as the end of a clip, as the network has seen at the end of every training clip.

A frame is due lookahead + 64 ms after its audio (197 ms at the bundled 2 frames). Each frame
is one network run on a window of R + lookahead + 1 to R + lookahead + P frames.

The card may carry a stroke emphasis (``emphasis``): ``--emphasis G`` gives its gain,
``--match-speed SPEECH`` chooses it on that speech so that the live model moves as fast as its
source (:mod:`gesture_node.evaluate.live_emphasis`, which runs ``gesture make-live``).
"""

import datetime
import os
import shutil

from gesture_node import frames
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime

DEFAULT_LOOKAHEAD_MS = 2000.0 / 15     # 2 frames: 133 ms
EMPHASIS_TIME_CONSTANT_S = 0.6         # about one stroke (preparation, stroke, retraction)


def windowed_card(card, lookahead, name):
    """Return the card of the windowed live model made from ``card`` with ``lookahead`` frames."""
    where = card.get('name', 'model')
    if card_mod.is_live(card):
        raise GestureError(f'make-live: {where} is already a live model (lookahead '
                           f'{card_mod.card_lookahead(card)} of {card["receptive_field"]} '
                           f'frames); start from an offline model')
    if card_mod.card_deltas(card) != 'centered':
        raise GestureError(f'make-live: {where} reads {card_mod.card_deltas(card)} deltas; '
                           f'a windowed model needs a network trained on centred deltas')
    receptive_field = int(card['receptive_field'])
    if not 0 <= lookahead < receptive_field:
        raise GestureError(f'make-live: the lookahead must be 0 to {receptive_field - 1} '
                           f'frames ({(receptive_field - 1) * 1000 / frames.FPS:.0f} ms) for '
                           f'{where}, not {lookahead}')
    prosody = 'prosody' in card['features']
    new = {k: v for k, v in card.items() if k != 'emphasis'}    # a live model chooses its own
    new.update({
        'name': str(name),
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'features': card_mod.feature_config('backward', prosody),
        'lookahead': int(lookahead),
        'windowed': True,
        'training': {**card['training'],
                     'windowed_from': {'model': card['name'], 'onnx_sha256': card['onnx_sha256'],
                                       'lookahead_frames': int(lookahead)}},
        'metrics': {},
    })
    card_mod.check_card(new, f'{name}.json')
    return new


def windowed_model(model, lookahead):
    """Return the windowed live variant of a loaded offline GestureModel, in memory."""
    card, data = card_mod.load_model_files(model.path)
    return runtime.GestureModel(windowed_card(card, int(lookahead), card['name']),
                                data, where=f'{model.path} (windowed, lookahead {lookahead})')


def make_live(source, output, lookahead_ms=DEFAULT_LOOKAHEAD_MS, name=None, emphasis=None):
    """
    Write ``output`` (NAME.onnx + NAME.json), the windowed live model of ``source``.

    ``emphasis``: None, a stroke-emphasis gain, or a whole card ``emphasis`` entry (as
    :func:`gesture_node.evaluate.live_emphasis.match_speed` returns it).
    """
    output = check_output(source, output)
    card, _ = card_mod.load_model_files(source)
    new = live_card(card, lookahead_ms, name or os.path.splitext(os.path.basename(output))[0])
    if isinstance(emphasis, dict):
        new['emphasis'] = dict(emphasis)
    elif emphasis:
        if not 0.0 <= emphasis <= card_mod.MAX_EMPHASIS_GAIN:
            raise GestureError(f'make-live: --emphasis must be 0 to '
                               f'{card_mod.MAX_EMPHASIS_GAIN:g}, not {emphasis:g}')
        new['emphasis'] = {'gain': float(emphasis), 'time_constant_s': EMPHASIS_TIME_CONSTANT_S,
                           'note': 'given with make-live --emphasis'}
    card_mod.check_card(new, f'{new["name"]}.json')
    os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
    tmp = f'{output}.tmp'
    shutil.copyfile(source, tmp)
    os.replace(tmp, output)
    card_mod.write_card(card_mod.card_path(output), new)
    return new


def check_output(source, output):
    """Return ``output`` as a path, or raise GestureError if make-live cannot write there."""
    output = os.fspath(output)
    if not output.endswith('.onnx'):
        raise GestureError(f'make-live: the output must end in .onnx, not {output!r}')
    if os.path.abspath(output) == os.path.abspath(os.fspath(source)):
        raise GestureError('make-live: the output would overwrite its source')
    return output


def live_card(card, lookahead_ms, name):
    """Return the windowed card of ``card`` at ``lookahead_ms`` (rounded up to whole frames)."""
    return windowed_card(card, frames.frames_from_ms(lookahead_ms), name)


def add_arguments(parser):
    """Options of ``gesture make-live``."""
    parser.add_argument('model', help='offline model (NAME.onnx with its card) to run live')
    parser.add_argument('-o', '--output', required=True, help='the live model, NAME.onnx')
    parser.add_argument('--lookahead-ms', type=float, default=DEFAULT_LOOKAHEAD_MS,
                        help='future audio each frame waits for, rounded up to whole frames '
                             '(default 133 ms: 2 frames; a frame is due this + 64 ms after '
                             'its audio)')
    parser.add_argument('--name', help="the card's name (default: the output's file name)")
    parser.add_argument('--emphasis', type=float,
                        help='stroke-emphasis gain to record instead (0 = none, the default): '
                             'the motion faster than 0.6 s is scaled by 1 + gain')


def describe(card, source, output):
    """Return the line gesture make-live prints for the live model it wrote."""
    ms = card['lookahead'] * 1000.0 / frames.FPS
    front_end_ms = card_mod.card_front_end(card).latency_samples * 1000.0 / features.SAMPLE_RATE
    emphasis = card.get('emphasis')
    return (f'{output}: windowed live model of {source}, lookahead {card["lookahead"]} '
            f'frames ({ms:.0f} ms; due {ms + front_end_ms:.0f} ms after its audio), '
            + (f'stroke emphasis {emphasis["gain"]:g}, ' if emphasis else '')
            + f'card {card_mod.card_path(output)}')
