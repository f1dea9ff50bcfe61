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
The channel mean of the cepstrum: what a microphone, a room or a telephone line adds to MFCC.

A fixed linear filter on the audio (a channel) adds a constant to every log mel energy and so
to every cepstral coefficient: cepstral mean normalisation, the standard remedy of speech
recognition, subtracts it. Here each row's 13 static MFCC (c0..c12; log energy and the deltas
are left alone) lose the mean of the rows of the ``FRAMES`` frames before it and itself,
speech rows weighted 1 and the others ``NON_SPEECH_WEIGHT`` (the speech flag of the prosody
channels, ``speech_column``; without one every row weighs 1), and gain ``REFERENCE``, the
mean of the bundled corpus, so that a network fine-tuned from a model without it reads rows in
the range it knows. Rows before the first are absent (weight 0), not replicated.

Each row depends only on itself and the ``FRAMES`` rows before it, summed in one fixed order,
so a stream that keeps that many rows of history computes what the whole clip does
(:meth:`ChannelMean.apply` with ``context``). A model card records it in
``input_normalization.channel_mean`` (:class:`gesture_node.audio.features.FeatureNormalizer`).
Measured in docs/experiments.md: at 8 kHz with noise the arms moved +39 % against full band on
the AMI test speech without it.
"""

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from gesture_node.errors import GestureError

COLUMNS = 13                  # c0..c12 (not the log energy, column 13, nor the deltas)
FRAMES = 45                   # 3 s of history at 15 Hz
NON_SPEECH_WEIGHT = 0.05
REFERENCE = (-34.669193267822266, 7.586446285247803, -0.4000188708305359, 2.141469717025757,
             -2.4363276958465576, -2.2183640003204346, -1.0404903888702393, -2.1414198875427246,
             -0.19380906224250793, -0.5855227708816528, -0.24469198286533356,
             -0.5198520421981812, -0.637582540512085)   # the bundled corpus' mean c0..c12


class ChannelMean:
    """Move each row's static MFCC by its recent speech mean to ``reference``."""

    def __init__(self, speech_column=None, frames=FRAMES, non_speech_weight=NON_SPEECH_WEIGHT,
                 reference=REFERENCE):
        """``speech_column``: the column of the speech flag (1 while speaking), or None."""
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
            raise GestureError(f'channel mean: frames must be an integer >= 0, not {frames!r}')
        weight = float(non_speech_weight)
        if not 0.0 < weight <= 1.0:
            raise GestureError(f'channel mean: non_speech_weight must be in (0, 1], not '
                               f'{non_speech_weight!r}')
        reference = np.asarray(reference, np.float64)
        if reference.shape != (COLUMNS,) or not np.all(np.isfinite(reference)):
            raise GestureError(f'channel mean: reference must be {COLUMNS} finite numbers')
        if speech_column is not None and (isinstance(speech_column, bool)
                                          or not isinstance(speech_column, int)
                                          or speech_column < COLUMNS):
            raise GestureError(f'channel mean: speech_column must be a column after the '
                               f'{COLUMNS} static MFCC, not {speech_column!r}')
        self.speech_column = speech_column
        self.frames = frames
        self.non_speech_weight = weight
        self.reference = reference

    @property
    def history(self):
        """Return the rows before a row that its value depends on."""
        return self.frames

    def apply(self, rows, context=0):
        """
        Return float32 ``rows[context:]`` with their static MFCC moved (see the module).

        The first ``context`` rows are history only: the rows the stream had before.
        """
        x = np.asarray(rows, np.float64)
        if x.ndim != 2 or x.shape[1] < COLUMNS:
            raise GestureError(f'channel mean: rows have shape {x.shape}, expected (T, >= '
                               f'{COLUMNS})')
        if self.speech_column is not None and x.shape[1] <= self.speech_column:
            raise GestureError(f'channel mean: rows have {x.shape[1]} columns, the speech flag '
                               f'is column {self.speech_column}')
        if not 0 <= context <= len(x):
            raise GestureError(f'channel mean: context {context} of {len(x)} rows')
        if self.speech_column is None:
            weight = np.ones(len(x))
        else:
            weight = np.where(x[:, self.speech_column] > 0.5, 1.0, self.non_speech_weight)
        n = self.frames + 1
        pad = np.zeros((n - 1, COLUMNS))
        weighted = np.concatenate([pad, x[:, :COLUMNS] * weight[:, None]])
        weights = np.concatenate([np.zeros(n - 1), weight])
        new = slice(context, len(x))
        sums = sliding_window_view(weighted, n, axis=0)[new].sum(axis=-1)
        totals = sliding_window_view(weights, n)[new].sum(axis=-1)
        out = x[new].copy()
        out[:, :COLUMNS] += self.reference - sums / totals[:, None]
        return out.astype(np.float32)

    def to_dict(self):
        """Return the card's ``input_normalization.channel_mean`` entry."""
        return {'columns': COLUMNS, 'frames': self.frames,
                'non_speech_weight': self.non_speech_weight,
                'speech_column': self.speech_column,
                'reference': [float(v) for v in self.reference]}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; GestureError for a malformed entry."""
        if not isinstance(d, dict) or d.get('columns') != COLUMNS:
            raise GestureError(f'channel mean: expected a dict with columns {COLUMNS}, frames, '
                               f'non_speech_weight, speech_column and reference, not {d!r}')
        try:
            return cls(d.get('speech_column'), d['frames'], d['non_speech_weight'],
                       d['reference'])
        except (KeyError, TypeError, ValueError) as e:
            raise GestureError(f'channel mean: malformed entry ({e})') from None
