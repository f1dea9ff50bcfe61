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
Prosody from the waveform alone: speech activity, syllable nuclei, prominence, pitch accents.

What the motion teacher listens to, so that any recording (any voice, engine or language)
can become a training clip. All times are seconds on the audio's own time line.

* Intensity: the level (dB) of the 300-3000 Hz band (where vowels carry their energy) in
  25 ms Hann windows every 10 ms, smoothed by a 15 ms Gaussian.
* Speech activity: frames within ``ACTIVITY_DB`` of the loud end of the intensity (its 99th
  percentile) and at least ``NOISE_MARGIN_DB`` above the noise floor (its 5th percentile: in a
  noisy room or on a telephone line the floor is less than ``ACTIVITY_DB`` down, and every
  frame would pass the first test), merged across gaps shorter than ``MERGE_GAP_S``; runs
  shorter than 0.1 s, and runs without a syllable nucleus (noise, a door), drop.
* Syllable nuclei (after de Jong & Wempe 2009): intensity peaks at least ``DIP_DB`` above the
  dips on both sides, no closer than ``NUCLEUS_GAP_S``, louder than the clip's median active
  intensity minus 6 dB and ``NUCLEUS_DB`` of the loud end, and voiced within 30 ms. A
  nucleus's ``onset`` is where its syllable's sound begins: the last acoustic onset
  (spectral-flux peak picking, analysis.audio_onsets) in the 150 ms before its peak, else the
  strongest spectral-flux rise there.
* Prominence (the acoustic correlates of accent: pitch, loudness, duration): z-scores within
  the clip of the f0 (semitones over the speaker's median, highest voiced value within ±50
  ms), of the peak intensity relative to the mean of its ±1 s neighbourhood, and of the
  nucleus's length (time between the dips around it); prominence = z_f0 + z_level +
  0.5 z_length. A nucleus is *prominent* when it scores above ``PROMINENT_Z`` and above both
  neighbours within 0.3 s (accents do not come on adjacent syllables).
* Emphasis: the same score without the pitch, z_level + 0.5 z_length, with the level taken
  over the speech of the ±1 s neighbourhood only (a syllable next to a pause is not loud for
  that), and *emphatic* nuclei by the same rule. The arms beat on these: the gesture model
  hears MFCC, which carry loudness and length but hardly any pitch, so a teacher that timed
  its strokes by pitch would follow something its student cannot hear.
* Pitch: an autocorrelation tracker (Boersma 1993), voiced where the normalised correlation
  exceeds 0.5 and the level is within 35 dB of the loudest frame; pitch accents are f0
  maxima more than ``ACCENT_SEMITONES`` over the median.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from gesture_node import frames
from gesture_node.audio import analysis
from gesture_node.audio import features
from gesture_node.audio import io as audio_io

HOP_S = 0.01
WINDOW_S = 0.025
BAND_HZ = (300.0, 3000.0)
SMOOTH_S = 0.015
ACTIVITY_DB = 35.0        # active speech: within this of the loud end of the intensity
MERGE_GAP_S = 0.6         # pauses shorter than this do not end a phrase
NOISE_FLOOR_PERCENTILE = 5.0
NOISE_MARGIN_DB = 3.0     # active speech: at least this above the noise floor
MIN_RUN_S = 0.1
DIP_DB = 2.0              # a nucleus stands this far above the dips on both sides
NUCLEUS_GAP_S = 0.08
NUCLEUS_DB = 25.0         # nuclei are within this of the loud end
ONSET_SEARCH_S = 0.15
PROMINENT_Z = 0.5
ACCENT_SEMITONES = 2.0


@dataclass(frozen=True)
class Nucleus:
    """One syllable nucleus: intensity peak, vowel onset, prominence score and its parts."""

    peak: float           # s, the intensity maximum
    onset: float          # s, the steepest rise before it
    level_db: float
    f0_semitones: float   # over the clip's median f0 (nan if unvoiced around the peak)
    length: float         # s, between the dips around the peak
    prominence: float     # z_f0 + z_level + 0.5 z_length
    prominent: bool
    emphasis: float       # z_level + 0.5 z_length (no pitch)
    emphatic: bool


@dataclass
class Prosody:
    """What the teacher hears in one clip."""

    duration: float
    intervals: list       # [(start, end)] speech activity, merged across short pauses
    nuclei: list          # [Nucleus] in time order
    accents: list         # [(time s, strength 0..1)] pitch accents
    f0: np.ndarray        # Hz per HOP_S
    voiced: np.ndarray    # bool per HOP_S

    @property
    def prominent(self):
        """Return the prominent nuclei."""
        return [n for n in self.nuclei if n.prominent]

    @property
    def emphatic(self):
        """Return the emphatic nuclei (loud and long, whatever their pitch)."""
        return [n for n in self.nuclei if n.emphatic]


def loudness_envelope(audio, rate, n_frames, fps=frames.FPS):
    """Return the RMS of ``audio`` in a 1/fps window centred on each frame time, (n_frames,)."""
    x = np.asarray(audio, np.float64)
    half = int(round(rate / fps / 2))
    centres = np.round(np.arange(n_frames) * rate / fps).astype(int)
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    lo = np.clip(centres - half, 0, x.size)
    hi = np.clip(centres + half, 0, x.size)
    return np.sqrt((c[hi] - c[lo]) / np.maximum(hi - lo, 1))


def _frames(x, rate, window_s, hop_s):
    """(n, win) frames of ``x`` centred on i * hop_s (zero-padded), and n."""
    win = int(round(window_s * rate))
    hop = int(round(hop_s * rate))
    n = max(1, int(np.ceil(x.size / hop)))
    padded = np.pad(x, (win // 2, win + n * hop - x.size))
    return np.lib.stride_tricks.sliding_window_view(padded, win)[::hop][:n], win


def intensity(audio, rate):
    """Band-limited level (dB re full scale) every HOP_S s, smoothed; (n,) float64."""
    x = np.asarray(audio, np.float64)
    windows, win = _frames(x, rate, WINDOW_S, HOP_S)
    w = np.hanning(win)
    spectrum = np.abs(np.fft.rfft((windows - windows.mean(axis=1, keepdims=True)) * w,
                                  axis=1)) ** 2
    hz = np.fft.rfftfreq(win, 1.0 / rate)
    band = (hz >= BAND_HZ[0]) & (hz <= BAND_HZ[1])
    power = spectrum[:, band].sum(axis=1) * 2.0 / (w.sum() ** 2)
    level = 10.0 * np.log10(np.maximum(power, 1e-12))
    return gaussian_filter1d(level, SMOOTH_S / HOP_S) if level.size > 1 else level


def pitch_track(audio, rate, hop_s=HOP_S, fmin=70.0, fmax=400.0, window_s=0.04):
    """
    Autocorrelation pitch tracker: return (f0 Hz, voiced mask), one value per ``hop_s``.

    Each 40 ms Hann-windowed frame's autocorrelation is normalised by the window's own
    (Boersma 1993); f0 is the peak of the shortest run of lags within [1/fmax, 1/fmin]
    whose correlation is at least 0.9 of the best (against octave errors), refined by
    parabolic interpolation. A frame is voiced when that correlation exceeds 0.5 and its
    level is within 35 dB of the loudest frame. Frame i is centred on i * hop_s.
    """
    x = np.asarray(audio, np.float64)
    frames_, win = _frames(x, rate, window_s, hop_s)
    n = len(frames_)
    frames_ = frames_ - frames_.mean(axis=1, keepdims=True)
    w = np.hanning(win)
    size = 1 << int(np.ceil(np.log2(2 * win)))
    acf = np.fft.irfft(np.abs(np.fft.rfft(frames_ * w, size)) ** 2, size)[:, :win]
    wacf = np.fft.irfft(np.abs(np.fft.rfft(w, size)) ** 2, size)[:win]
    energy = acf[:, 0]
    r = acf / np.maximum(energy[:, None], 1e-20) / (wacf / wacf[0])
    lo, hi = int(rate / fmax), min(win - 2, int(np.ceil(rate / fmin)))
    band = r[:, lo:hi + 1]
    best = band.max(axis=1)
    good = band >= 0.9 * best[:, None]
    # the peak of the first run of lags within 90 % of the best (not the run's rising edge)
    after = np.arange(band.shape[1]) >= np.argmax(good, axis=1)[:, None]
    run = after & good & ~(np.cumsum(after & ~good, axis=1) > 0)
    lag = np.argmax(np.where(run, band, -np.inf), axis=1)
    rows = np.arange(n)
    k = np.clip(lag + lo, 1, win - 2)
    a, b, c = r[rows, k - 1], r[rows, k], r[rows, k + 1]
    denominator = a - 2 * b + c
    shift = np.divide(0.5 * (a - c), denominator, out=np.zeros(n),
                      where=np.abs(denominator) > 1e-12)
    f0 = rate / (k + np.clip(shift, -0.5, 0.5))
    level = 10 * np.log10(np.maximum(energy, 1e-20) / max(energy.max(), 1e-20))
    voiced = (b > 0.5) & (level > -35.0)
    return f0, voiced


def pitch_accents(f0, voiced, hop_s=HOP_S, min_gap_s=0.5):
    """Return [(time s, strength 0..1)] of f0 peaks > ACCENT_SEMITONES over the median."""
    if voiced.sum() < 10:
        return []
    st = np.full(f0.shape, -np.inf)
    st[voiced] = 12 * np.log2(f0[voiced] / np.median(f0[voiced]))
    reach = int(round(0.15 / hop_s))
    padded = np.pad(st, reach, constant_values=-np.inf)
    local_max = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1).max(axis=1)
    peaks = np.flatnonzero(voiced & (st >= local_max) & (st > ACCENT_SEMITONES))
    accents, last = [], -np.inf
    for i in peaks:
        t = i * hop_s
        if t - last >= min_gap_s:
            accents.append((t, float(np.clip((st[i] - ACCENT_SEMITONES) / 4.0, 0.25, 1.0))))
            last = t
    return accents


def activity(level, hop_s=HOP_S, merge_gap=MERGE_GAP_S):
    """Return [(start, end)] s of speech activity in an intensity contour (see module doc)."""
    if level.size == 0:
        return []
    loud_end = np.percentile(level, 99)
    floor = np.percentile(level, NOISE_FLOOR_PERCENTILE)
    active = level > max(loud_end - ACTIVITY_DB, floor + NOISE_MARGIN_DB)
    if loud_end < -70.0:          # digital silence or a whisper of noise: nothing to hear
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(np.int8), [0]])))
    out = []
    for a, b in zip(edges[::2] * hop_s, edges[1::2] * hop_s):
        if out and a - out[-1][1] < merge_gap:
            out[-1][1] = b
        else:
            out.append([a, b])
    return [(float(a), float(b)) for a, b in out if b - a >= MIN_RUN_S]


def _zscore(x):
    x = np.asarray(x, np.float64)
    finite = np.isfinite(x)
    out = np.zeros_like(x)
    if finite.sum() >= 2 and x[finite].std() > 1e-9:
        out[finite] = (x[finite] - x[finite].mean()) / x[finite].std()
    return out


def nuclei(level, f0, voiced, intervals, audio_16k, hop_s=HOP_S):
    """Return the syllable nuclei [Nucleus] of an intensity contour (see the module doc)."""
    inside = np.zeros(level.size, bool)
    for a, b in intervals:
        inside[int(a / hop_s):int(np.ceil(b / hop_s)) + 1] = True
    if not inside.any():
        return []
    floor = max(np.median(level[inside]) - 6.0, np.percentile(level, 99) - NUCLEUS_DB)
    peaks, props = find_peaks(level, prominence=DIP_DB,
                              distance=max(1, int(round(NUCLEUS_GAP_S / hop_s))))
    reach = int(round(0.03 / hop_s))
    search = int(round(ONSET_SEARCH_S / hop_s))
    st = np.full(f0.shape, np.nan)
    if voiced.sum():
        st[voiced] = 12 * np.log2(f0[voiced] / np.median(f0[voiced]))
    flux = analysis.onset_strength(audio_16k)
    flux = np.pad(flux[:level.size], (0, max(0, level.size - flux.size)))
    acoustic = np.round(analysis.audio_onsets(audio_16k) / hop_s).astype(int)
    found = []
    for peak, left, right in zip(peaks, props['left_bases'], props['right_bases']):
        if not inside[peak] or level[peak] < floor:
            continue
        lo, hi = max(0, peak - reach), min(level.size, peak + reach + 1)
        if not voiced[lo:hi].any():
            continue
        first = max(left, peak - search)
        starts = acoustic[(acoustic >= first) & (acoustic <= peak + 2)]
        onset = starts[-1] if starts.size else first + int(np.argmax(flux[first:peak + 1]))
        near = st[max(0, peak - 5):peak + 6]
        pitch = np.nanmax(near) if np.isfinite(near).any() else np.nan
        around = slice(max(0, peak - 100), peak + 101)
        context, speech = level[around], level[around][inside[around]]
        found.append((peak * hop_s, onset * hop_s, level[peak], pitch,
                      (right - left) * hop_s, level[peak] - context.mean(),
                      level[peak] - speech.mean()))
    if not found:
        return []
    peak_s, onset_s, level_db, pitch, length, relative, over_speech = (
        np.array(c) for c in zip(*found))
    length_z = 0.5 * _zscore(np.minimum(length, 0.5))
    score = _zscore(pitch) + _zscore(relative) + length_z
    emphasis = _zscore(over_speech) + length_z
    out = []
    for i in range(len(found)):
        near = [j for j in range(len(found)) if j != i and abs(peak_s[j] - peak_s[i]) < 0.3]
        out.append(Nucleus(float(peak_s[i]), float(onset_s[i]), float(level_db[i]),
                           float(pitch[i]), float(length[i]), float(score[i]),
                           _stands_out(score, i, near), float(emphasis[i]),
                           _stands_out(emphasis, i, near)))
    return out


def _stands_out(score, i, near):
    """Tell whether nucleus ``i`` scores above PROMINENT_Z and above its ``near`` neighbours."""
    return bool(score[i] > PROMINENT_Z and all(score[i] > score[j] for j in near))


def analyse(audio, rate):
    """Hear one clip: return its Prosody (speech activity, nuclei, accents, f0)."""
    x = np.asarray(audio, np.float64)
    if x.ndim != 1:
        raise ValueError(f'prosody.analyse: mono audio expected, got shape {x.shape}')
    x = np.where(np.isfinite(x), x, 0.0)
    level = intensity(x, rate)
    f0, voiced = pitch_track(x, rate)
    n = min(level.size, f0.size)
    level, f0, voiced = level[:n], f0[:n], voiced[:n]
    intervals = activity(level)
    found = nuclei(level, f0, voiced, intervals,
                   x if rate == features.SAMPLE_RATE
                   else audio_io.resample(x, rate, features.SAMPLE_RATE))
    # speech has syllables: activity without any (noise, a door) is not a phrase
    intervals = [(a, b) for a, b in intervals if any(a <= n.peak <= b for n in found)]
    return Prosody(x.size / rate, intervals, found, pitch_accents(f0, voiced), f0, voiced)


def match(detected, reference, tolerance=0.05):
    """
    Precision and recall of detected times against reference [(start, end)] intervals.

    A detection matches a reference interval when it lies within ``tolerance`` s of it (one
    detection per interval, greedily in time). Return (precision, recall, matched count).
    """
    detected = sorted(float(t) for t in detected)
    reference = sorted((float(a), float(b)) for a, b in reference)
    used = [False] * len(detected)
    hits = 0
    for a, b in reference:
        for i, t in enumerate(detected):
            if not used[i] and a - tolerance <= t <= b + tolerance:
                used[i] = True
                hits += 1
                break
    precision = hits / len(detected) if detected else None
    recall = hits / len(reference) if reference else None
    return precision, recall, hits
