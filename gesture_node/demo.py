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
``gesture demo``: the main job end to end, offline, on the bundled model.

Stages (one progress line each on stderr): load the model, speak the sentence with espeak-ng,
compute the features and generate the gestures, write ``DIR/demo.npz`` (the sequence with its
audio) and ``DIR/demo.wav``, and render ``DIR/demo.mp4``: the abstract character with the
simulated social robot beside it, with the speech as the sound track.
"""

import os
import sys
import time

import numpy as np

from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.audio import tts
from gesture_node.errors import GestureError
from gesture_node.model import runtime

DEFAULT_TEXT = ('Hello! I am a robot, and I talk with my hands. When I explain something, '
                'my arms move with the rhythm of my speech, and when I stop, I rest.')
DEMO_ROBOT = 'social_robot'


def _stage(number, total, text):
    print(f'[{number}/{total}] {text}', file=sys.stderr, flush=True)


def run_demo(text=None, out_dir='out', model_path=None, robot=DEMO_ROBOT, size=(1280, 720)):
    """Run the demo; return the paths written (npz, wav, mp4)."""
    from gesture_node.render import video
    text = DEFAULT_TEXT if text is None else text
    total = 5
    t0 = time.perf_counter()
    model = runtime.GestureModel.load(model_path or runtime.default_model_path())
    _stage(1, total, f'loaded the model {model.name} ({model.path})')
    _stage(2, total, f'speaking {len(text.split())} words with espeak-ng')
    samples = io.normalize_loudness(tts.speak(text), features.SAMPLE_RATE)
    _stage(3, total, f'generating gestures for {len(samples) / features.SAMPLE_RATE:.1f} s of '
                     f'speech with {model.name}')
    seq = model.generate(model.features(samples))
    os.makedirs(out_dir, exist_ok=True)
    npz, wav, mp4 = (os.path.join(out_dir, f'demo.{ext}') for ext in ('npz', 'wav', 'mp4'))
    _stage(4, total, f'writing {npz} and {wav}')
    seq.save(npz, audio=samples.astype(np.float32),
             sample_rate=np.int32(features.SAMPLE_RATE))
    io.write_wav(wav, samples, features.SAMPLE_RATE)
    beside = f' with the {robot} beside the character' if robot else ''
    _stage(5, total, f'rendering {mp4}{beside}')
    video.render_video(seq, mp4, (samples, features.SAMPLE_RATE), size=size, robot=robot)
    print(f'done in {time.perf_counter() - t0:.1f} s: {mp4}', file=sys.stderr)
    return npz, wav, mp4


def add_arguments(parser):
    """Add the ``gesture demo`` options to ``parser``."""
    parser.add_argument('text', nargs='?', default=None,
                        help='sentence to speak (default: a short self-introduction)')
    parser.add_argument('-o', '--output-dir', default='out', help='output folder (default out/)')
    parser.add_argument('--model', help='model .onnx (default: the bundled models/default.onnx)')
    parser.add_argument('--no-robot', action='store_true',
                        help='render the character alone, without the simulated robot')


def main(args):
    """Run ``gesture demo`` with parsed ``args``."""
    if args.text is not None and not args.text.strip():
        raise GestureError('nothing to say: the text is empty')
    run_demo(args.text, args.output_dir, args.model, robot=None if args.no_robot else DEMO_ROBOT)
