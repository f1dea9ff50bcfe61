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
What the speech itself shows, per frame or per onset: loudness, spectral-flux onsets, and r.

* ``loudness_db``: 20 log10 RMS of the audio in a 1/15 s window centred on each frame (frame k
  at sample round(k 16000 / 15)), floored at -60 dBFS (the audio is loudness-normalised to
  -20 dBFS of active speech, so the floor is deep silence).
* ``audio_onsets``: |STFT| (512-sample Hann window, 160-sample = 10 ms hop, frames centred),
  log-compressed log(1 + 1000 |X|); spectral flux = sum over bins of the positive increase from
  the previous frame, scaled to max 1; a frame is an onset when it is the maximum within
  ±30 ms, exceeds the mean within ±100 ms by 0.07, and is at least 100 ms after the previous
  onset (the peak picking of Böck et al. 2012, as librosa's onset_detect).
* ``pearson``: r = cov(a, b) / (std(a) std(b)) of two per-frame tracks (a jaw against the
  loudness, in evaluation and in the annotator's A/V check).
"""

import numpy as np

from gesture_node import frames
from gesture_node.audio import features

LOUDNESS_FLOOR_DB = -60.0
ONSET_N_FFT = 512
ONSET_HOP = 160                 # 10 ms at 16 kHz
ONSET_MAX_S = 0.03
ONSET_AVG_S = 0.1
ONSET_WAIT_S = 0.1
ONSET_DELTA = 0.07


def pearson(a, b):
    """Pearson correlation of two equal-length signals; None if shorter than 3 or constant."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f'pearson: shapes {a.shape} and {b.shape} differ or are not 1-D')
    if a.size < 3:
        return None
    a, b = a - a.mean(), b - b.mean()
    norm = np.sqrt((a * a).sum() * (b * b).sum())
    if norm <= 1e-12 * max(a.size, 1):
        return None
    return float((a * b).sum() / norm)


def loudness_db(audio_16k, n_frames):
    """RMS level (dBFS) of mono 16 kHz audio in a 1/15 s window on each of ``n_frames`` frames."""
    x = np.asarray(audio_16k, np.float64)
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    centres = features.frame_centres(n_frames)
    half = features.SAMPLE_RATE // (2 * frames.FPS)
    lo = np.clip(centres - half, 0, x.size)
    hi = np.clip(centres + half, 0, x.size)
    rms = np.sqrt((c[hi] - c[lo]) / np.maximum(hi - lo, 1))
    return 20.0 * np.log10(np.maximum(rms, 10.0 ** (LOUDNESS_FLOOR_DB / 20.0)))


def onset_strength(audio_16k):
    """Spectral flux of mono 16 kHz audio, one value per 10 ms hop (frame i at i * 10 ms)."""
    x = np.asarray(audio_16k, np.float64)
    half = ONSET_N_FFT // 2
    padded = np.concatenate([np.zeros(half), x, np.zeros(half)])
    n = 1 + x.size // ONSET_HOP
    starts = np.arange(n) * ONSET_HOP
    window = np.hanning(ONSET_N_FFT + 2)[1:-1]
    windows = padded[starts[:, None] + np.arange(ONSET_N_FFT)] * window
    spectrum = np.log1p(1000.0 * np.abs(np.fft.rfft(windows, axis=1)) / window.sum())
    flux = np.zeros(n)
    flux[1:] = np.maximum(spectrum[1:] - spectrum[:-1], 0.0).sum(axis=1)
    peak = flux.max(initial=0.0)
    return flux / peak if peak > 0 else flux


def audio_onsets(audio_16k):
    """Onset times (s) of mono 16 kHz audio: peak-picked spectral flux (see module docstring)."""
    flux = onset_strength(audio_16k)
    hop_s = ONSET_HOP / features.SAMPLE_RATE
    w_max, w_avg, wait = (int(round(s / hop_s))
                          for s in (ONSET_MAX_S, ONSET_AVG_S, ONSET_WAIT_S))
    onsets, last = [], -wait - 1
    for i in range(1, flux.size):
        if flux[i] <= 0 or i - last <= wait:
            continue
        lo, hi = max(0, i - w_max), min(flux.size, i + w_max + 1)
        if flux[i] < flux[lo:hi].max():
            continue
        avg = flux[max(0, i - w_avg):min(flux.size, i + w_avg + 1)].mean()
        if flux[i] >= avg + ONSET_DELTA:
            onsets.append(i * hop_s)
            last = i
    return np.array(onsets)
