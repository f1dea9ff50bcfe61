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
The prosody channels for live models: syllable nuclei found as the audio arrives.

:mod:`gesture_node.audio.prosody_features` hears 2 s blocks with 1 s of context on either
side, so its rows wait up to 3 s for their audio. A live model cannot wait, so it reads the
same four channels (``nucleus``, ``emphatic``, ``emphasis``, ``speech``) from a detector that
never looks past a frame's deadline: the row of frame k uses only the audio up to its MFCC
window's end, c_k + 1024 samples (:func:`features.mfcc_latency_samples` with backward
deltas), so the channels add no latency to the live front end.

* Intensity: the 300-3000 Hz band level (dB) of 25 ms Hann windows centred every 10 ms on an
  absolute grid (sample 160 j), as :func:`prosody.intensity` measures it, smoothed by
  (1/4, 1/2, 1/4) over hops j-1..j+1 (one hop of delay instead of a centred Gaussian).
* Syllables: a causal peak picker with hysteresis (peaks and valleys that differ by at least
  ``DIP_DB``). ``nucleus`` counts *rises*: the hop where the level has climbed DIP_DB over the
  valley before it while within ``NUCLEUS_DB`` of the loud end (the highest level of the last
  3 s), ``NUCLEUS_GAP_HOPS`` after the last rise. That is where a syllable's sound begins, as
  soon as it can be told (on a synthetic syllable train, 0-33 ms after its start with frame
  rounding), so a live model learns of a syllable before its peak, which is what a stroke
  that ends on it needs. Every value lands in the row of the frame whose deadline first covers
  its hop. There is no voicing test (a pitch tracker per hop would cost more than the rest
  together), so noise bursts can pass for syllables.
* Emphasis, ``EMPHASIS_WAIT_HOPS`` (30 ms) after the rise: the highest level since the rise
  over the mean level of the speech of the last 1 s, as a z-score among the syllables of the
  last 4 s (0 until there are 3); ``emphatic`` when it is above ``PROMINENT_Z`` and above the
  previous syllable's if that came within 0.3 s (the next one is not heard yet). The first
  syllables of an utterance, rising out of silence, stand far over the speech before them and
  weigh on the z-scores of the next 4 s. It does not
  wait for the peak: the default model, run at 133 ms of lookahead on these channels, kept
  its arm speed within 3 % of its exact output with emphasis 30 ms after the rise, and lost
  6 % with emphasis at the peak's confirmation (40-100 ms after the peak); see the README.
* Speech: a hop within ``ACTIVITY_DB`` of the loud end in the last 0.3 s and a nucleus in the
  last 1 s.

The thresholds are those of the offline detector (:mod:`gesture_node.audio.prosody`), kept
here so that a live source does not import it (and scipy.signal: 60 MB per process).

One detector serves both paths: :func:`channels` pushes the whole clip through a
:class:`StreamingLiveProsody` and flushes it, so a stream cut into any blocks gives the same
rows. Every hop's level depends only on its own 400 samples, whatever the block.
"""

from collections import deque

import numpy as np

from gesture_node.audio import features
from gesture_node.audio import prosody_features

HOP = 160                      # samples: 10 ms
WINDOW = 400                   # samples: 25 ms
HALF = WINDOW // 2
LOUD_END_HOPS = 300            # the loud end: the highest level of the last 3 s
SPEECH_HOPS = 100              # a syllable's level is taken over the speech of the last 1 s
BAND_HZ = (300.0, 3000.0)
DIP_DB = 2.0                   # peaks and valleys differ by this
NUCLEUS_DB = 25.0              # a syllable's rise is within this of the loud end
ACTIVITY_DB = 35.0             # speech is within this of the loud end
PROMINENT_Z = 0.5
NUCLEUS_GAP_HOPS = 8           # 80 ms between rises
EMPHASIS_WAIT_HOPS = 3         # emphasis: the highest level in the 30 ms after the rise
Z_HISTORY_S = 4.0
NEIGHBOUR_S = 0.3
ACTIVE_HOLD_HOPS = 30          # speech: active within the last 0.3 s ...
NUCLEUS_HOLD_S = 1.0           # ... and a nucleus within the last 1 s
SILENCE_DB = -70.0
_WEIGHTS = np.hanning(WINDOW)
_HZ = np.fft.rfftfreq(WINDOW, 1.0 / features.SAMPLE_RATE)
_BAND = (_HZ >= BAND_HZ[0]) & (_HZ <= BAND_HZ[1])
_SCALE = 2.0 / (_WEIGHTS.sum() ** 2)


def config():
    """Return the settings a model card records for a live model that reads these channels."""
    return {'channels': list(prosody_features.CHANNELS), 'causal': True, 'nucleus': 'rise',
            'hop_s': HOP / features.SAMPLE_RATE, 'dip_db': DIP_DB, 'nucleus_db': NUCLEUS_DB,
            'emphasis_wait_s': EMPHASIS_WAIT_HOPS * HOP / features.SAMPLE_RATE}


def last_hop(frame):
    """Return the last hop whose smoothed level frame ``frame``'s deadline covers."""
    deadline = int(features.frame_centres(frame + 1, frame)[0]) + features.HALF_WINDOW
    # the smoothed level of hop j needs the window of hop j + 1: 160 (j + 1) + 200 <= deadline
    return (deadline - HOP - HALF) // HOP


def hop_levels(windows):
    """Band level (dB) of (n, WINDOW) sample windows, as :func:`prosody.intensity` measures it."""
    x = (windows - windows.mean(axis=1, keepdims=True)) * _WEIGHTS
    power = (np.abs(np.fft.rfft(x, axis=1)) ** 2)[:, _BAND].sum(axis=1) * _SCALE
    return 10.0 * np.log10(np.maximum(power, 1e-12))


class _Detector:
    """The causal rise picker and running statistics, fed one smoothed hop level at a time."""

    def __init__(self):
        self.levels = deque(maxlen=LOUD_END_HOPS)
        self.rising = True
        self.peak = (-np.inf, -1)          # (level, hop) of the highest level since the valley
        self.valley = np.inf
        self.last_nucleus = -10 ** 9       # hop of the last nucleus
        self.last_rise = -10 ** 9          # hop of the last syllable rise
        self.rise_marked = True            # the rise since the last valley has been counted
        self.last_active = -10 ** 9
        self.history = deque()             # (hop, level over speech, z) of recent syllables
        self.pending = None                # [rise hop, highest level since] awaiting emphasis

    def step(self, j, s):
        """
        Take hop j's smoothed level; return (rise, emphasis).

        ``rise``: a syllable's level has just risen DIP_DB over the valley before it (loud
        enough, NUCLEUS_GAP_HOPS after the last rise); ``emphasis``: (z, emphatic) of the
        syllable that rose EMPHASIS_WAIT_HOPS ago, or None.
        """
        self.levels.append(s)
        loud_end = max(self.levels)
        if s > loud_end - ACTIVITY_DB and loud_end > SILENCE_DB:
            self.last_active = j
        rise = False
        if self.rising and not self.rise_marked and s - self.valley >= DIP_DB:
            rise = self.step_rise(j, s, loud_end)
        if self.rising:
            if s > self.peak[0]:
                self.peak = (s, j)
            if self.peak[0] - s >= DIP_DB and self.peak[0] - self.valley >= DIP_DB:
                self.rising, self.valley = False, s
        else:
            self.valley = min(self.valley, s)
            if s - self.valley >= DIP_DB:
                self.rising, self.peak, self.rise_marked = True, (s, j), False
                rise = self.step_rise(j, s, loud_end)
        if self.rising and not np.isfinite(self.valley):
            self.valley, self.rise_marked = s, False
        if rise:
            self.pending = [j, s]
        found = None
        if self.pending is not None:
            self.pending[1] = max(self.pending[1], s)
            if j - self.pending[0] >= EMPHASIS_WAIT_HOPS:
                found = self._emphasis(self.pending[0], self.pending[1], loud_end)
                self.pending = None
        return rise, found

    def step_rise(self, j, s, loud_end):
        """Count a rise at hop j once its level is loud enough too (see :meth:`step`)."""
        if s < loud_end - NUCLEUS_DB or s <= SILENCE_DB:
            return False          # rising out of silence: counted where it gets loud enough
        self.rise_marked = True
        if j - self.last_rise < NUCLEUS_GAP_HOPS:
            return False
        self.last_rise = self.last_nucleus = j
        return True

    def _emphasis(self, at, level, loud_end):
        recent = list(self.levels)[-SPEECH_HOPS:]
        speech = [v for v in recent if v > loud_end - ACTIVITY_DB]
        over = level - (float(np.mean(speech)) if speech else level)
        self.history.append([at, over, 0.0])
        while self.history and self.history[0][0] < at - Z_HISTORY_S * 100:
            self.history.popleft()
        values = np.array([h[1] for h in self.history])
        z = 0.0
        if values.size >= 3 and values.std() > 1e-9:
            z = float((over - values.mean()) / values.std())
        self.history[-1][2] = z
        previous = self.history[-2] if len(self.history) >= 2 else None
        emphatic = z > PROMINENT_Z and (
            previous is None or at - previous[0] >= NEIGHBOUR_S * 100 or z > previous[2])
        return z, emphatic

    def speaking(self, j):
        """Tell whether hop j is inside speech (see the module doc)."""
        return (j - self.last_active < ACTIVE_HOLD_HOPS
                and j - self.last_nucleus < NUCLEUS_HOLD_S * 100)


class StreamingLiveProsody:
    """Push audio blocks of any size; get each frame's (4,) row once its deadline has passed."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget the current stream."""
        self._start = -HALF            # absolute sample of self._buffer[0] (zeros before 0)
        self._buffer = np.zeros(HALF)
        self._received = 0
        self._next_hop = 0             # next hop whose raw level is to be measured
        self._raw = []                 # raw levels of the hops measured, not yet smoothed
        self._smoothed = 0             # next hop to smooth and detect on
        self._previous_raw = None
        self._detector = _Detector()
        self._frame = 0                # next frame to emit
        self._row = np.zeros(4, np.float32)
        self._scored = 0               # syllables whose emphasis is in the current row

    def push(self, block):
        """Add samples; return the (k, 4) rows of the frames whose deadline they reach."""
        x = np.asarray(block, np.float64).reshape(-1)
        self._buffer = np.concatenate([self._buffer, np.where(np.isfinite(x), x, 0.0)])
        self._received += x.size
        # hop j's window ends at sample 160 j + 200: hops j < ready have all their samples
        ready = (self._received - HALF) // HOP + 1 if self._received >= HALF else 0
        return self._advance(ready, None)

    def flush(self):
        """End the stream: return the rows of the frames left, the audio zero-padded; reset."""
        n = features.num_frames(self._received)
        rows = self._advance(last_hop(n - 1) + 2 if n else 0, n)
        self.reset()
        return rows

    def _advance(self, ready, n_frames):
        if ready > self._next_hop:
            need = (ready - 1) * HOP + HALF - self._start
            if self._buffer.size < need:
                self._buffer = np.pad(self._buffer, (0, need - self._buffer.size))
            starts = np.arange(self._next_hop, ready) * HOP - HALF - self._start
            windows = self._buffer[starts[:, None] + np.arange(WINDOW)]
            self._raw.extend(hop_levels(windows).tolist())
            self._next_hop = ready
            keep = self._next_hop * HOP - HALF
            self._buffer = self._buffer[keep - self._start:]
            self._start = keep
        rows = []
        while n_frames is None or self._frame < n_frames:
            target = last_hop(self._frame)
            while self._smoothed <= target and self._smoothed + 1 < self._next_hop:
                self._detect_hop()
            if self._smoothed <= target:
                break
            self._row[3] = float(self._detector.speaking(target))
            rows.append(self._row)
            self._row, self._scored = np.zeros(4, np.float32), 0
            self._frame += 1
        return np.array(rows, np.float32).reshape(-1, 4)

    def _detect_hop(self):
        j = self._smoothed
        first = j - (self._next_hop - len(self._raw))   # index of hop j in self._raw
        here, after = self._raw[first], self._raw[first + 1]
        before = here if self._previous_raw is None else self._previous_raw
        rise, found = self._detector.step(j, 0.25 * before + 0.5 * here + 0.25 * after)
        self._row[0] += float(rise)
        if found is not None:
            z, emphatic = found
            clip = prosody_features.EMPHASIS_CLIP
            emphasis = float(np.clip(z, -clip, clip)) / clip
            self._row[2] = emphasis if not self._scored else max(self._row[2], emphasis)
            self._scored += 1
            self._row[1] = max(self._row[1], float(emphatic))
        self._previous_raw = here
        del self._raw[:first + 1]
        self._smoothed += 1


def channels(audio_16k, n_frames=None):
    """Offline rows of mono 16 kHz audio: (n_frames, 4) float32, as a stream gives them."""
    x = np.asarray(audio_16k, np.float64).reshape(-1)
    stream = StreamingLiveProsody()
    rows = np.concatenate([stream.push(x), stream.flush()])
    n = features.num_frames(x.size) if n_frames is None else int(n_frames)
    if len(rows) < n:
        rows = np.concatenate([rows, np.zeros((n - len(rows), 4), np.float32)])
    return rows[:n]
