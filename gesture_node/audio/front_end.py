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
The rows a network reads, per 15 Hz frame: the one owner of "which audio features".

* 28 MFCC columns (:mod:`gesture_node.audio.features`), with centred deltas, or backward ones
  for live models;
* then, for a model trained with them (``prosody``), 4 prosody channels: 32 columns. A model
  with centred deltas reads those of :mod:`gesture_node.audio.prosody_features` (heard in 2 s
  blocks, up to 3 s late: for audio known ahead); a live model (backward deltas) reads those
  of :mod:`gesture_node.audio.live_prosody`, which never wait past the MFCC window.

:meth:`FrontEnd.compute` is the offline computation; :meth:`FrontEnd.streaming` returns a
:class:`StreamingFrontEnd` whose rows equal it however the audio is split into blocks.
A model card records the front end (``features``; see :mod:`gesture_node.model.card`).
"""

import numpy as np

from gesture_node.audio import features
from gesture_node.audio import live_prosody
from gesture_node.audio import prosody_features

# what an audio source can be told to compute: 'auto' = what the model it feeds reads
CHOICES = ('auto', 'mfcc', 'mfcc+prosody')


class FrontEnd:
    """The features of one network: MFCC with ``deltas``, plus the prosody channels or not."""

    def __init__(self, deltas='centered', prosody=False):
        self.deltas = features.check_deltas(deltas)
        self.prosody = bool(prosody)
        self.dim = features.FEATURE_DIM + (prosody_features.N_CHANNELS if self.prosody else 0)
        mfcc_wait = features.mfcc_latency_samples(self.deltas)
        self.latency_samples = (max(mfcc_wait, prosody_features.LATENCY_SAMPLES)
                                if self.prosody and not self.live_prosody else mfcc_wait)

    @property
    def live_prosody(self):
        """Tell whether the prosody channels are the live ones (backward deltas: a live model)."""
        return self.prosody and self.deltas == 'backward'

    @property
    def prosody_config(self):
        """Return the settings of the prosody channels read, as a card records them (or None)."""
        if not self.prosody:
            return None
        return live_prosody.config() if self.live_prosody else prosody_features.config()

    @property
    def speech_column(self):
        """Return the column of the prosody channels' speech flag (1 while speaking), or None."""
        if not self.prosody:
            return None
        return features.FEATURE_DIM + prosody_features.CHANNELS.index('speech')

    def __eq__(self, other):
        return (isinstance(other, FrontEnd) and (self.deltas, self.prosody)
                == (other.deltas, other.prosody))

    def __repr__(self):
        return f'FrontEnd(deltas={self.deltas!r}, prosody={self.prosody})'

    @property
    def name(self):
        """Return a short description: 'mfcc', 'mfcc (backward deltas)', 'mfcc + prosody' ...."""
        if self.live_prosody:
            return 'mfcc (backward deltas) + live prosody'
        if self.prosody:
            return 'mfcc + prosody'
        return 'mfcc' if self.deltas == 'centered' else 'mfcc (backward deltas)'

    def compute(self, audio_16k):
        """Offline rows of mono 16 kHz audio: (features.num_frames(n), dim) float32."""
        rows = features.mfcc(audio_16k, self.deltas)
        if not self.prosody:
            return rows
        module = live_prosody if self.live_prosody else prosody_features
        return np.concatenate([rows, module.channels(audio_16k, len(rows))], axis=1)

    def streaming(self):
        """Return a fresh :class:`StreamingFrontEnd`."""
        return StreamingFrontEnd(self)


class StreamingFrontEnd:
    """
    Incremental :meth:`FrontEnd.compute`: ``push`` blocks, ``flush`` at the end, rows in order.

    The MFCC part is :class:`features.StreamingMFCC`; with prosody, a row is returned once its
    prosody block is heard too. ``frames_emitted`` counts the rows returned so far and
    ``latency_samples`` bounds how long after its centre a row waits for audio.
    """

    def __init__(self, front_end):
        self.front_end = front_end
        self.deltas = front_end.deltas
        self.latency_samples = front_end.latency_samples
        self._mfcc = features.StreamingMFCC(front_end.deltas)
        self._prosody = None
        if front_end.live_prosody:
            self._prosody = live_prosody.StreamingLiveProsody()
        elif front_end.prosody:
            self._prosody = prosody_features.StreamingProsody()
        self._pending = [np.zeros((0, features.FEATURE_DIM), np.float32),
                         np.zeros((0, prosody_features.N_CHANNELS), np.float32)]
        self.frames_emitted = 0

    def reset(self):
        """Forget the current stream."""
        self._mfcc.reset()
        if self._prosody is not None:
            self._prosody.reset()
        self._pending = [p[:0] for p in self._pending]
        self.frames_emitted = 0

    def push(self, block):
        """Add samples (any count, including 0); return the newly completed (k, dim) rows."""
        rows = self._mfcc.push(block)
        if self._prosody is None:
            self.frames_emitted += len(rows)
            return rows
        return self._join(rows, self._prosody.push(block))

    def flush(self):
        """End the stream: return the remaining rows as the offline computation would."""
        rows = self._mfcc.flush()
        if self._prosody is None:
            self.frames_emitted = 0
            return rows
        out = self._join(rows, self._prosody.flush())
        self.reset()
        return out

    def _join(self, mfcc_rows, prosody_rows):
        mfcc_rows = np.concatenate([self._pending[0], mfcc_rows])
        prosody_rows = np.concatenate([self._pending[1], prosody_rows])
        n = min(len(mfcc_rows), len(prosody_rows))
        self._pending = [mfcc_rows[n:], prosody_rows[n:]]
        self.frames_emitted += n
        return np.concatenate([mfcc_rows[:n], prosody_rows[:n]], axis=1)
