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
The training format: one clip = one ``.npz`` file in a dataset folder.

A clip is a gesture sequence (the frame layout of docs/design.md, 15 Hz) plus the speech it goes
with and per-frame confidence masks:

* the sequence arrays and name lists of :mod:`gesture_node.frames` (``body``, ``head_rotation``,
  ``hands``, ``face``, ``fps``, ``body_joints``, ``hand_joints``, ``face_blendshapes``),
* ``audio`` (mono float32) and ``sample_rate`` (int), the speech of the clip, frame 0 at sample 0,
* ``confidence_body`` (T, 13), ``confidence_hands`` (T, 2) and ``confidence_face`` (T,):
  weights in [0, 1]; 0 marks a frame part the trackers lost (excluded from losses),
* ``meta``: a JSON string with at least ``subject``, ``source`` and ``licence``.

A dataset folder holds ``*.npz`` clips (sub-folders allowed) and may hold a ``dataset.json``
describing how it was made.
"""

from dataclasses import dataclass, field
import json
import os

import numpy as np

from gesture_node import frames
from gesture_node.errors import GestureError

CONFIDENCE_SHAPES = {
    'confidence_body': (frames.N_BODY,),
    'confidence_hands': (2,),
    'confidence_face': (),
}


@dataclass
class Clip:
    """One training clip: motion, its speech and per-frame confidences."""

    sequence: frames.GestureSequence
    audio: np.ndarray
    sample_rate: int
    confidence: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        t = len(self.sequence)
        self.audio = np.ascontiguousarray(self.audio, np.float32).reshape(-1)
        for key, shape in CONFIDENCE_SHAPES.items():
            c = self.confidence.get(key)
            c = np.ones((t,) + shape, np.float32) if c is None else np.asarray(c, np.float32)
            if c.shape != (t,) + shape:
                raise GestureError(f'clip: {key} has shape {c.shape}, expected {(t,) + shape}')
            if not np.all(np.isfinite(c)) or c.min(initial=0) < 0 or c.max(initial=0) > 1:
                raise GestureError(f'clip: {key} must be finite weights in [0, 1]')
            self.confidence[key] = c
        if not np.all(np.isfinite(self.audio)):
            raise GestureError('clip: audio has NaN or inf samples')
        if int(self.sample_rate) <= 0:
            raise GestureError(f'clip: bad sample rate {self.sample_rate}')

    @property
    def duration(self):
        """Length of the motion in seconds."""
        return len(self.sequence) / self.sequence.fps


def save_clip(path, clip):
    """Write ``clip`` to ``path`` (.npz) atomically."""
    frames.save_npz(path, clip.sequence, audio=clip.audio,
                    sample_rate=np.int32(clip.sample_rate),
                    meta=np.array(json.dumps(clip.meta)), **clip.confidence)


def load_clip(path):
    """Read a clip written by :func:`save_clip`; GestureError if it is not one."""
    seq, extra = frames.load_npz(path)
    if 'audio' not in extra or 'sample_rate' not in extra:
        raise GestureError(f'{path}: not a training clip (no audio / sample_rate)')
    try:
        meta = json.loads(str(extra.get('meta', '{}')))
    except ValueError:
        raise GestureError(f'{path}: meta is not valid JSON') from None
    confidence = {k: extra[k] for k in CONFIDENCE_SHAPES if k in extra}
    try:
        return Clip(seq, extra['audio'], int(extra['sample_rate']), confidence, meta)
    except GestureError as e:
        raise GestureError(f'{path}: {e}') from None


def clip_paths(folder):
    """All clip files under ``folder``, sorted; GestureError when there are none."""
    if not os.path.isdir(folder):
        raise GestureError(f'{folder}: no such dataset folder')
    paths = sorted(
        os.path.join(root, name)
        for root, _, names in os.walk(folder) for name in names if name.endswith('.npz'))
    if not paths:
        raise GestureError(f'{folder}: no .npz clips in this dataset folder')
    return paths
