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
How far a video's sound is behind its picture, judged from the jaw and the speech loudness.

Picture and sound can be out of step even when every timestamp in the file is right (the
streams were cut or muxed apart before the file was made), so no container setting shows it;
the jaw and the loudness do (an example and its figures are in the README).

:func:`lag_curve` slides the loudness (RMS in 1/15 s, dB) against the per-video-frame jawOpen
over lags of +-:data:`MAX_LAG_S` in :data:`STEP_S` steps, on the frames that stay inside the
audio at every lag. :func:`estimate` reports the lag of the highest r, r there and at lag 0,
and flags the video *out of step* when at least :data:`MIN_SECONDS` of jaw track give r at lag
0 of at most :data:`MAX_R_AT_ZERO` and the best lag is :data:`MIN_GAIN` better, which speech in
step with its picture rarely does. It is a warning, not a correction: the lag of the peak is
only a hint (speech is rhythmic and the jaw opens ahead of a phrase, so the curve has side
peaks). The user checks the ``--preview`` and passes ``gesture annotate --av-offset SECONDS``.
"""

from dataclasses import dataclass

import numpy as np

from gesture_node import frames
from gesture_node.audio import analysis

MAX_LAG_S = 1.0
STEP_S = 0.01
WINDOW_S = 1.0 / frames.FPS      # loudness window, as analysis.loudness_db
MIN_SECONDS = 4.0
MAX_R_AT_ZERO = 0.0
MIN_GAIN = 0.3


@dataclass
class SyncEstimate:
    """Where jawOpen and loudness line up best: the sound is ``lag_s`` behind the picture."""

    lag_s: float            # None when there was nothing to measure
    r_at_lag: float
    r_at_zero: float
    seconds: float          # of jaw track the estimate rests on
    out_of_step: bool

    def record(self):
        """Return the estimate as JSON-ready numbers (rounded)."""
        def num(x, digits):
            return None if x is None or not np.isfinite(x) else round(float(x), digits)
        return {'measured_lag_s': num(self.lag_s, 3), 'r_at_lag': num(self.r_at_lag, 3),
                'r_at_0': num(self.r_at_zero, 3), 'seconds': num(self.seconds, 2),
                'out_of_step': self.out_of_step}

    def note(self):
        """One line for the summary when the video looks out of step, else ''."""
        if not self.out_of_step:
            return ''
        return (f'jaw and loudness disagree at lag 0 (r {self.r_at_zero:+.2f}; best r '
                f'{self.r_at_lag:+.2f} with the sound {self.lag_s:+.2f} s later): picture and '
                'sound may be out of step, check --preview and pass --av-offset')


def loudness_at(speech, rate, times, window=WINDOW_S):
    """RMS level (dBFS) of ``speech`` in a ``window``-second window centred on each time."""
    x = np.asarray(speech, np.float64)
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    half = window / 2.0
    lo = np.clip(np.round((np.asarray(times) - half) * rate).astype(np.int64), 0, x.size)
    hi = np.clip(np.round((np.asarray(times) + half) * rate).astype(np.int64), 0, x.size)
    rms = np.sqrt((c[hi] - c[lo]) / np.maximum(hi - lo, 1))
    return 20.0 * np.log10(np.maximum(rms, 10.0 ** (analysis.LOUDNESS_FLOOR_DB / 20.0)))


def lag_curve(times, jaw, speech, rate, max_lag=MAX_LAG_S, step=STEP_S):
    """
    Return (lags, r, frames used): Pearson r of ``jaw`` (N,) with the loudness at times + lag.

    ``times`` (N,) are seconds on the audio clock (sample 0 = 0 s); ``jaw`` is NaN where the
    face was lost. Only frames that stay inside the audio at every lag count, so every r is
    over the same frames. r is NaN where it is undefined (constant or fewer than 3 frames).
    """
    times, jaw = np.asarray(times, np.float64), np.asarray(jaw, np.float64)
    lags = np.round(np.arange(-max_lag, max_lag + step / 2, step), 6)
    duration = len(speech) / rate
    use = np.isfinite(jaw) & (times - max_lag >= 0.0) & (times + max_lag <= duration)
    r = np.full(len(lags), np.nan)
    for i, lag in enumerate(lags):
        value = analysis.pearson(jaw[use], loudness_at(speech, rate, times[use] + lag))
        if value is not None:
            r[i] = value
    return lags, r, use


def estimate(times, jaw, speech, rate):
    """Measure the sound's lag behind the picture of one video (see the module docstring)."""
    times = np.asarray(times, np.float64)
    lags, r, use = lag_curve(times, jaw, speech, rate)
    step = np.median(np.diff(times)) if len(times) > 1 else 0.0
    seconds = float(use.sum() * step)
    if not np.isfinite(r).any():
        return SyncEstimate(None, None, None, seconds, False)
    best = int(np.nanargmax(r))
    r_zero = float(r[np.argmin(np.abs(lags))])
    lag, r_lag = float(lags[best]), float(r[best])
    out_of_step = bool(seconds >= MIN_SECONDS and np.isfinite(r_zero)
                       and r_zero <= MAX_R_AT_ZERO and r_lag - r_zero >= MIN_GAIN)
    return SyncEstimate(lag, r_lag, r_zero, seconds, out_of_step)
