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

"""Streaming audio DSP for live input: gain in dB, level, resampler, voice activity, AGC."""

from math import gcd

import numpy as np
from scipy.signal import firwin

from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE


def db_to_gain(db):
    """Decibels -> linear amplitude factor."""
    return 10.0 ** (db / 20.0)


def rms_dbfs(x):
    """RMS level of ``x`` in dBFS (-inf for digital silence)."""
    x = np.asarray(x, dtype=np.float64)
    ms = float(np.mean(x * x)) if x.size else 0.0
    return 10.0 * np.log10(ms) if ms > 0 else float('-inf')


class StreamingResampler:
    """
    Blockwise ``audio.resample`` (scipy resample_poly, same filter): push any block sizes.

    Output sample j is sum_i x[i] h[j * down + half_len - i * up]; it is returned once its
    last input sample has arrived, i.e. ``latency_in`` input samples late. ``flush`` returns
    the rest (zero padding after the end, as resample_poly), so pushes + flush equal
    resample_poly of the whole signal to float precision.
    """

    def __init__(self, rate_in, rate_out=SAMPLE_RATE):
        """Prepare the polyphase filter for ``rate_in`` -> ``rate_out`` Hz."""
        rate_in, rate_out = int(rate_in), int(rate_out)
        if rate_in <= 0 or rate_out <= 0:
            raise GestureError(f'sample rates must be positive, got {rate_in} -> {rate_out}')
        g = gcd(rate_in, rate_out)
        self.up, self.down = rate_out // g, rate_in // g
        max_rate = max(self.up, self.down)
        self.half_len = 10 * max_rate if max_rate > 1 else 0
        if max_rate == 1:       # same rate: push returns its input
            self.taps, self.latency_in = 0, 0
            self.reset()
            return
        h = firwin(2 * self.half_len + 1, 1.0 / max_rate, window=('kaiser', 5.0)) * self.up
        self.taps = -(-h.size // self.up)
        padded = np.zeros(self.taps * self.up)
        padded[:h.size] = h
        self._poly = padded.reshape(self.taps, self.up).T    # [phase, tap] = h[phase + up*tap]
        self.latency_in = -(-self.half_len // self.up)
        self.reset()

    def reset(self):
        """Start a new signal."""
        self._buffer = np.zeros(self.taps)   # input samples from index self._base on
        self._base = -self.taps
        self._received = 0
        self._emitted = 0

    def _outputs(self, stop):
        j = np.arange(self._emitted, stop, dtype=np.int64)
        m = j * self.down + self.half_len
        last = m // self.up
        idx = last[:, None] - np.arange(self.taps)[None, :] - self._base
        y = np.einsum('ij,ij->i', self._buffer[idx], self._poly[m - last * self.up])
        self._emitted = stop
        keep = int((stop * self.down + self.half_len) // self.up) - self.taps + 1 - self._base
        if keep > 0:
            self._buffer = self._buffer[keep:]
            self._base += keep
        return y.astype(np.float32)

    def push(self, x):
        """Add input samples; return the output samples that are now complete (float32)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if self.up == self.down == 1:
            return x.astype(np.float32)
        self._buffer = np.concatenate([self._buffer, x])
        self._received += x.size
        # output j is complete when (j * down + half_len) // up < received
        stop = max(0, -(-(self._received * self.up - self.half_len) // self.down))
        if stop <= self._emitted:
            return np.zeros(0, np.float32)
        return self._outputs(stop)

    def flush(self):
        """End the signal: return the remaining outputs of resample_poly, then reset."""
        if self.up == self.down == 1:
            return np.zeros(0, np.float32)
        total = -(-self._received * self.up // self.down)
        self._buffer = np.concatenate([self._buffer, np.zeros(self.taps + 1)])
        y = self._outputs(total) if total > self._emitted else np.zeros(0, np.float32)
        self.reset()
        return y


class VoiceActivityDetector:
    """
    Energy VAD with hysteresis in level and time, on 20 ms frames.

    Speech starts when the frame level stays above ``threshold_db`` for ``attack_s``; it ends
    when the level stays below ``threshold_db - hysteresis_db`` for ``release_s`` (so short
    pauses between words do not switch it off).
    """

    def __init__(self, threshold_db=-40.0, hysteresis_db=6.0, attack_s=0.06, release_s=0.4,
                 frame_s=0.02, sample_rate=SAMPLE_RATE):
        """Set the thresholds (dBFS) and times (s)."""
        if not -120.0 <= threshold_db <= 0.0:
            raise GestureError(f'vad_threshold_db must be in [-120, 0] dBFS, got {threshold_db}')
        self.threshold_db = float(threshold_db)
        self.hysteresis_db = float(hysteresis_db)
        self.frame = max(1, int(round(frame_s * sample_rate)))
        self.attack_frames = max(1, int(round(attack_s / frame_s)))
        self.release_frames = max(1, int(round(release_s / frame_s)))
        self.active = False
        self.level_db = float('-inf')
        self._pending = np.zeros(0)
        self._count = 0

    def push(self, x):
        """Feed samples; return the speech state after them."""
        self._pending = np.concatenate([self._pending, np.asarray(x, np.float64).reshape(-1)])
        n = self._pending.size // self.frame
        for f in self._pending[:n * self.frame].reshape(n, self.frame):
            self.level_db = rms_dbfs(f)
            if self.active:
                quiet = self.level_db < self.threshold_db - self.hysteresis_db
                self._count = self._count + 1 if quiet else 0
                if self._count >= self.release_frames:
                    self.active, self._count = False, 0
            else:
                loud = self.level_db > self.threshold_db
                self._count = self._count + 1 if loud else 0
                if self._count >= self.attack_frames:
                    self.active, self._count = True, 0
        self._pending = self._pending[n * self.frame:]
        return self.active


class RunningLoudness:
    """
    A slow AGC: the live counterpart of ``audio.normalize_loudness``.

    A whole-file normalisation needs the whole file; live audio has only its past. This keeps
    a running mean square of the *speech* blocks only (the VAD says which), with time
    constant ``time_constant_s``, and scales the signal so that it is at ``target_dbfs``
    (-20 dBFS, as offline), with at most +40 dB gain. Pauses neither pull the estimate down
    nor get amplified. The gain ramps linearly across each block (no steps), except that it
    drops at once to what keeps a block's peak within 1. Until speech has been heard the gain
    is 1.
    """

    def __init__(self, target_dbfs=io.TARGET_DBFS, time_constant_s=3.0,
                 max_gain_db=io.MAX_GAIN_DB, sample_rate=SAMPLE_RATE):
        """Set the target level, the averaging time and the gain limit."""
        self.target = db_to_gain(target_dbfs)
        self.tau = float(time_constant_s)
        self.max_gain = db_to_gain(max_gain_db)
        self.rate = sample_rate
        self.mean_square = None
        self.gain = 1.0

    @property
    def gain_db(self):
        """Return the current gain in dB."""
        return 20.0 * np.log10(self.gain)

    def process(self, x, speech):
        """Scale block ``x``; ``speech`` says whether it holds speech (updates the estimate)."""
        x = np.asarray(x, np.float32)
        if x.size == 0:
            return x
        if speech:
            ms = float(np.mean(x.astype(np.float64) ** 2))
            if self.mean_square is None:
                self.mean_square = ms
            else:
                alpha = 1.0 - np.exp(-x.size / self.rate / self.tau)
                self.mean_square += alpha * (ms - self.mean_square)
        target_gain = self.gain
        if self.mean_square:
            target_gain = min(self.target / np.sqrt(self.mean_square), self.max_gain)
        peak = float(np.max(np.abs(x)))
        limit = 1.0 / peak if peak > 0 else self.max_gain
        target_gain = min(target_gain, limit)
        ramp = np.linspace(min(self.gain, limit), target_gain, x.size, endpoint=False,
                           dtype=np.float32)
        self.gain = target_gain
        return x * ramp
