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
The generator's audio input: 28 MFCC-based features per frame at 15 Hz from 16 kHz audio.

Per frame, in this column order: 13 MFCC (c0..c12), log energy, then the first temporal
derivative of each of those 14 = 28 (the paper's input).

* Frame rate 15 Hz, the paper's motion rate, so one feature row per gesture frame. The hop,
  16000 / 15 = 1066.67 samples, is fractional: frame k is centred on sample
  c_k = round(k * 16000 / 15), computed in integers, so the offline and the streaming
  extractor put every frame on exactly the same samples. A clip of n samples has one frame
  per centre inside it (all k with c_k < n): about round(seconds * 15) frames.
* Window 2048 samples (128 ms, periodic Hann) covering [c_k - 1024, c_k + 1024); samples
  outside the audio are zeros. 2048 ≈ 2 hops, so the windows overlap by half and every
  sample weighs in (a 25 ms speech window at a 67 ms hop would skip most of the audio).
  FFT size 2048, power spectrum |X|² (no 1/N scaling).
* Filterbank: 40 triangular filters (peak 1, unnormalised) with centres evenly spaced on
  the HTK mel scale 2595 log10(1 + f / 700) between 0 and 8000 Hz, evaluated at the exact
  FFT bin frequencies; log of the filter energies floored at 1e-10.
* MFCC: orthonormal DCT-II of the 40 log energies, first 13 coefficients; no pre-emphasis,
  no liftering (the network normalises each column anyway).
* Log energy: log of the sum of squares of the *un-windowed* frame samples (floor 1e-10), a
  plain loudness track that the window shape does not colour.
* Centred deltas (``deltas='centered'``, the paper's): regression over ±2 frames,
  d_k = sum_i i (s_{k+i} - s_{k-i}) / 10, with the first and last frame replicated at the edges
  (as HTK and python_speech_features do). A frame waits two hops (133 ms) for its deltas.
* Deltas (``deltas='backward'``, the live models'): the same least-squares slope over the five
  frames k-4..k, d_k = sum_i i (s_{k-2+i} - s_{k-2-i}) / 10 (the first frame replicated before
  the audio): a frame needs no audio after its own window, so it is ready 1024 samples (64 ms)
  after its centre. The card of a model records which deltas it was trained on.

``mfcc`` is the offline, vectorised version; ``StreamingMFCC`` takes blocks of any size and
returns the same rows (within 1e-5) as they complete. ``FeatureNormalizer`` holds the
per-column mean/std that travel with a model.
"""

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from gesture_node.audio import channel_mean
from gesture_node.errors import GestureError
from gesture_node.frames import FPS

SAMPLE_RATE = 16000
N_MFCC = 13
N_STATIC = N_MFCC + 1           # 13 MFCC + log energy
FEATURE_DIM = 2 * N_STATIC      # 28
WINDOW = 2048
HALF_WINDOW = WINDOW // 2
N_FFT = 2048
N_MELS = 40
FMIN = 0.0
FMAX = 8000.0
LOG_FLOOR = 1e-10
DELTA_WIDTH = 2                 # regression over ±2 frames
DELTAS = ('centered', 'backward')
STD_FLOOR = 1e-3
_CHUNK_FRAMES = 512             # offline: frames per FFT batch (bounded memory on long audio)


def hz_to_mel(f):
    """HTK mel scale: 2595 log10(1 + f / 700)."""
    return 2595.0 * np.log10(1.0 + np.asarray(f, dtype=np.float64) / 700.0)


def mel_to_hz(m):
    """Inverse of ``hz_to_mel``."""
    return 700.0 * (10.0 ** (np.asarray(m, dtype=np.float64) / 2595.0) - 1.0)


def mel_filterbank():
    """(N_MELS, N_FFT // 2 + 1) triangular filters, peak 1, on the HTK mel scale."""
    edges = mel_to_hz(np.linspace(hz_to_mel(FMIN), hz_to_mel(FMAX), N_MELS + 2))
    freqs = np.arange(N_FFT // 2 + 1) * SAMPLE_RATE / N_FFT
    left, centre, right = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    rising = (freqs - left) / (centre - left)
    falling = (right - freqs) / (right - centre)
    return np.maximum(0.0, np.minimum(rising, falling))


def dct_matrix():
    """(N_MFCC, N_MELS) orthonormal DCT-II rows (as scipy.fft.dct(norm='ortho'))."""
    k = np.arange(N_MFCC)[:, None]
    m = np.arange(N_MELS)[None, :]
    d = np.sqrt(2.0 / N_MELS) * np.cos(np.pi * k * (2 * m + 1) / (2 * N_MELS))
    d[0] /= np.sqrt(2.0)
    return d


_HANN = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(WINDOW) / WINDOW)   # periodic
_MEL_DCT = (mel_filterbank(), dct_matrix())


def frame_centres(stop, start=0):
    """Centre sample of frames start..stop-1: round(k * 16000 / 15), exact integer arithmetic."""
    k = np.arange(start, stop, dtype=np.int64)
    return (2 * k * SAMPLE_RATE + FPS) // (2 * FPS)


def num_frames(n_samples):
    """Frames in a clip of ``n_samples``: the number of k with frame_centres(k) < n_samples."""
    if n_samples <= 0:
        return 0
    # c_k >= n  <=>  2 k SR + FPS >= 2 FPS n  <=>  k >= (2 FPS n - FPS) / (2 SR)
    return int(-(-(2 * FPS * n_samples - FPS) // (2 * SAMPLE_RATE)))


def static_features(frames):
    """(K, WINDOW) un-windowed frame samples -> (K, 14): 13 MFCC then log energy (float64)."""
    frames = np.asarray(frames, dtype=np.float64)
    fbank, dct = _MEL_DCT
    spectrum = np.fft.rfft(frames * _HANN, n=N_FFT, axis=1)
    power = spectrum.real ** 2 + spectrum.imag ** 2
    log_mel = np.log(np.maximum(power @ fbank.T, LOG_FLOOR))
    log_energy = np.log(np.maximum(np.einsum('ij,ij->i', frames, frames), LOG_FLOOR))
    return np.concatenate([log_mel @ dct.T, log_energy[:, None]], axis=1)


def _deltas(padded):
    """Regression deltas of the rows of ``padded`` (edge rows already replicated, 2 each side)."""
    return ((padded[3:-1] - padded[1:-3]) + 2.0 * (padded[4:] - padded[:-4])) / 10.0


def check_deltas(deltas):
    """Return ``deltas`` if it names a delta variant (DELTAS); GestureError otherwise."""
    if deltas not in DELTAS:
        raise GestureError(f'deltas must be one of {", ".join(DELTAS)}, not {deltas!r}')
    return deltas


def _delta_reach(deltas):
    """(frames before, frames after) frame k that its delta reads."""
    return (DELTA_WIDTH, DELTA_WIDTH) if deltas == 'centered' else (2 * DELTA_WIDTH, 0)


def _with_deltas(static, base, first, stop, deltas='centered'):
    """
    Feature rows [first, stop): static rows and their deltas.

    ``static[i]`` is the static row of frame ``base + i``; ``static[-1]`` is the last frame
    there is, and it and frame 0 are replicated past the edges for the deltas.
    """
    last = base + len(static) - 1
    before, after = _delta_reach(deltas)
    rows = np.clip(np.arange(first - before, stop + after), 0, last) - base
    delta = _deltas(static[rows])
    return np.concatenate([static[first - base:stop - base], delta], axis=1).astype(np.float32)


def centred_deltas_in_window(rows):
    """
    Backward-delta rows of consecutive frames -> the same rows with centred deltas.

    A backward delta is the centred one two frames later (the same slope over the same five
    frames), so row j takes the delta of row j + 2. The window's last two rows have no such
    row: their deltas are computed from the static columns with the window's last frame
    replicated past its end, as the offline features do at the end of a clip. Columns after
    the 28 MFCC columns (the prosody channels) pass through. This is the input of a windowed
    live model (:mod:`gesture_node.model.runtime`): the paper's centred deltas, from rows that
    never waited for future audio. The rows equal the offline centred features of the audio
    heard up to the window's last frame, if the window starts at frame 0 or has at least four
    rows (its windows have R + lookahead + 1 or more).
    """
    rows = np.asarray(rows, np.float32)
    out = rows.copy()
    n = len(rows)
    first = max(0, n - DELTA_WIDTH)
    out[:first, N_STATIC:FEATURE_DIM] = rows[DELTA_WIDTH:, N_STATIC:FEATURE_DIM]
    if n:
        static = rows[:, :N_STATIC].astype(np.float64)
        edge = np.clip(np.arange(first - DELTA_WIDTH, n + DELTA_WIDTH), 0, n - 1)
        out[first:, N_STATIC:FEATURE_DIM] = _deltas(static[edge])
    return out


def _check_audio(x, what='audio'):
    x = np.asarray(x)
    if x.ndim != 1:
        raise GestureError(f'{what}: expected mono samples of shape (n,), got {x.shape}')
    if not np.issubdtype(x.dtype, np.number):
        raise GestureError(f'{what}: expected numeric samples, got dtype {x.dtype}')
    x = x.astype(np.float64)
    bad = int(np.count_nonzero(~np.isfinite(x)))
    if bad:
        raise GestureError(f'{what}: {bad} of {x.size} samples are NaN or inf')
    return x


def mfcc(audio_16k, deltas='centered'):
    """Offline features of mono 16 kHz audio: (num_frames(n), 28) float32."""
    check_deltas(deltas)
    x = _check_audio(audio_16k)
    count = num_frames(x.size)
    if count == 0:
        return np.zeros((0, FEATURE_DIM), np.float32)
    padded = np.concatenate([np.zeros(HALF_WINDOW), x, np.zeros(HALF_WINDOW)])
    windows = sliding_window_view(padded, WINDOW)   # row s covers samples [s - 1024, s + 1024)
    centres = frame_centres(count)
    static = np.concatenate([
        static_features(windows[centres[i:i + _CHUNK_FRAMES]])
        for i in range(0, count, _CHUNK_FRAMES)
    ])
    return _with_deltas(static, 0, 0, count, deltas)


def live_mfcc(audio_16k):
    """Offline features with backward deltas (the live models' input)."""
    return mfcc(audio_16k, deltas='backward')


def mfcc_latency_samples(deltas='centered'):
    """
    Return how many samples after frame k's centre its feature row waits for.

    1024 + two hops (3158, 197 ms) with centred deltas, 1024 (64 ms) with backward deltas.
    """
    after = _delta_reach(check_deltas(deltas))[1]
    hops = int(np.max(frame_centres(FPS + after, after) - frame_centres(FPS))) if after else 0
    return HALF_WINDOW + hops


class StreamingMFCC:
    """
    Incremental ``mfcc``: push blocks of any size, get the frames as they complete.

    Static frame k is computed once sample c_k + 1023 has arrived; its row (with deltas) is
    returned once static frame k + 2 exists (``deltas='backward'``: at once). ``flush`` ends the
    stream (zero padding and edge replication exactly as offline) and resets the extractor for
    a new stream. Only one window of samples and the last few static rows are kept, so memory
    and the cost of a push do not grow with the stream.

    ``latency_samples``: frame k is returned at the latest when c_k + latency_samples samples
    have arrived (1024 for the window's second half + two hops for centred deltas): 3158 =
    197 ms, or 1024 = 64 ms with backward deltas (:func:`mfcc_latency_samples`).
    """

    latency_samples = mfcc_latency_samples('centered')

    def __init__(self, deltas='centered'):
        """Start a fresh stream computing ``deltas`` ('centered' or 'backward') deltas."""
        self.deltas = check_deltas(deltas)
        self.latency_samples = mfcc_latency_samples(deltas)
        self._keep, self._wait = _delta_reach(deltas)   # rows kept before / awaited after
        self.reset()

    def reset(self):
        """Forget the current stream."""
        self._buffer = np.zeros(HALF_WINDOW)    # samples from absolute index self._start on
        self._start = -HALF_WINDOW              # (the zeros before the audio begins)
        self._received = 0
        self._static = np.zeros((0, N_STATIC))  # static rows of frames self._base...
        self._base = 0
        self.frames_emitted = 0

    @property
    def n_static(self):
        """Return the number of static frames computed so far."""
        return self._base + len(self._static)

    def push(self, block):
        """Add samples (any count, including 0); return the newly completed (k, 28) rows."""
        x = _check_audio(block, 'audio block')
        self._buffer = np.concatenate([self._buffer, x])
        self._received += x.size
        # static frame k is ready when c_k + 1024 <= received, i.e. c_k < received - 1023
        self._compute_static(num_frames(self._received - HALF_WINDOW + 1))
        return self._emit(self.n_static - self._wait)

    def flush(self):
        """End the stream: return the remaining rows as offline ``mfcc`` would, then reset."""
        total = num_frames(self._received)
        self._buffer = np.concatenate([self._buffer, np.zeros(WINDOW)])
        self._compute_static(total)
        rows = self._emit(total)
        self.reset()
        return rows

    def _compute_static(self, upto):
        done = self.n_static
        if upto > done:
            offsets = frame_centres(upto, done) - HALF_WINDOW - self._start
            windows = sliding_window_view(self._buffer, WINDOW)[offsets]
            self._static = np.concatenate([self._static, static_features(windows)])
        # drop the samples before the window of the next frame
        drop = int(frame_centres(upto + 1, upto)[0]) - HALF_WINDOW - self._start
        if drop > 0:
            self._buffer = self._buffer[drop:]
            self._start += drop

    def _emit(self, stop):
        """Return rows [frames_emitted, stop) and forget static rows no later delta needs."""
        first = self.frames_emitted
        if stop <= first:
            return np.zeros((0, FEATURE_DIM), np.float32)
        rows = _with_deltas(self._static, self._base, first, stop, self.deltas)
        self.frames_emitted = stop
        keep_from = max(self._base, stop - self._keep)
        self._static = self._static[keep_from - self._base:]
        self._base = keep_from
        return rows


class FeatureNormalizer:
    """
    Per-column standardisation (x - mean) / std of (T, D) features; std floored at 1e-3.

    D is 28 (MFCC) or, for a model that also reads the prosody channels, 32. With a
    ``channel`` (:class:`gesture_node.audio.channel_mean.ChannelMean`) the static MFCC are
    first moved by their recent channel mean: a row then depends on the ``history`` rows
    before it too, which a stream passes as ``context``.
    """

    def __init__(self, mean, std, channel=None):
        """Hold ``mean`` and ``std``, each of shape (D,), and the channel mean (or None)."""
        mean = np.asarray(mean, dtype=np.float64)
        std = np.asarray(std, dtype=np.float64)
        if mean.ndim != 1 or mean.size < FEATURE_DIM or std.shape != mean.shape:
            raise GestureError(f'feature normaliser: mean and std must be of one shape '
                               f'(D,), D >= {FEATURE_DIM}; got {mean.shape} and {std.shape}')
        for name, v in (('mean', mean), ('std', std)):
            if not np.all(np.isfinite(v)):
                raise GestureError(f'feature normaliser: {name} has NaN or inf values')
        self.mean = mean.astype(np.float32)
        self.std = np.maximum(std, STD_FLOOR).astype(np.float32)
        self.channel = channel

    @property
    def history(self):
        """Return the rows before a row that its normalised value depends on (0: none)."""
        return self.channel.history if self.channel is not None else 0

    def apply(self, x, context=0):
        """Normalise (T, D) features; return float32 rows ``x[context:]`` (the rest: history)."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != len(self.mean):
            raise GestureError(f'features have shape {x.shape}, expected (T, {len(self.mean)})')
        x = self.channel.apply(x, context) if self.channel is not None else x[context:]
        return (x - self.mean) / self.std

    def to_dict(self):
        """JSON-ready {'mean': [...], 'std': [...][, 'channel_mean': {...}]} (for the card)."""
        d = {'mean': [float(v) for v in self.mean], 'std': [float(v) for v in self.std]}
        if self.channel is not None:
            d['channel_mean'] = self.channel.to_dict()
        return d

    @classmethod
    def from_dict(cls, d):
        """Inverse of ``to_dict``; GestureError if keys are missing or the shapes are wrong."""
        if not isinstance(d, dict) or 'mean' not in d or 'std' not in d:
            raise GestureError('feature normaliser: expected a dict with "mean" and "std"')
        channel = (channel_mean.ChannelMean.from_dict(d['channel_mean'])
                   if d.get('channel_mean') is not None else None)
        try:
            return cls(np.asarray(d['mean'], dtype=np.float64),
                       np.asarray(d['std'], dtype=np.float64), channel)
        except (TypeError, ValueError) as e:
            raise GestureError(f'feature normaliser: mean/std are not numbers ({e})') from None


def compute_stats(feature_arrays):
    """Return a FeatureNormalizer with the mean and std over all rows of (T, D) arrays."""
    arrays = [np.asarray(a, dtype=np.float64) for a in feature_arrays]
    dim = arrays[0].shape[-1] if arrays and arrays[0].ndim == 2 else FEATURE_DIM
    for i, a in enumerate(arrays):
        if a.ndim != 2 or a.shape[1] != dim:
            raise GestureError(f'feature array {i} has shape {a.shape}, '
                               f'expected (T, {dim})')
    rows = sum(a.shape[0] for a in arrays)
    if rows == 0:
        raise GestureError('cannot compute feature statistics from zero frames')
    total = sum(a.sum(axis=0) for a in arrays)
    mean = total / rows
    var = sum(((a - mean) ** 2).sum(axis=0) for a in arrays) / rows
    return FeatureNormalizer(mean, np.sqrt(var))
