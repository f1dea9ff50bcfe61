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
Gaussian smoothing of motion over time (σ = 1.5 frames in the paper), offline and streaming.

* :func:`smooth_offline`: a Gaussian over ``[t - r, t + r]``, ``r = ceil(truncate * σ)`` (5 frames
  for σ = 1.5), edge frames replicated ('nearest', as scipy.ndimage).
* :class:`CenteredStreamingSmoother`: the same filter fed frames one block at a time; frame t is
  emitted once frame t + r has arrived (a delay of r frames) and the output equals
  :func:`smooth_offline` of the whole stream.
* :class:`CausalSmoother`: the low-latency approximation, a normalised half-Gaussian over the
  current and past frames only. No added delay, but the output lags the input: its group delay is
  ``sum_k k w_k`` frames (0.91 frames = 61 ms for σ = 1.5; :attr:`CausalSmoother.group_delay`).
* :class:`StrokeEmphasis`: the causal form of the cartoon animation filter (Wang et al.,
  SIGGRAPH 2006): y = x + gain (x - b), b an exponential moving average of x with a time
  constant of about a stroke. It scales the fast part of the motion (strokes, nods) by
  1 + gain and leaves the slow part (holds, rest) where it is; a live model that cannot see an
  emphasis coming moves less than its offline source, and its card's ``emphasis`` gives that
  back. Causal and stateful, so offline (one push) and streamed output are the same.

Arrays are (T, D), time first. Work is done in float64; float32 input gives float32 output.
"""

import math

import numpy as np

from gesture_node import frames
from gesture_node.errors import GestureError

DEFAULT_SIGMA = 1.5


def kernel_radius(sigma, truncate=3.0):
    """Half-width of the Gaussian kernel: ceil(truncate * sigma) frames (0 for sigma 0)."""
    if not math.isfinite(sigma) or sigma < 0:
        raise GestureError(f'smoothing sigma must be a number >= 0, not {sigma}')
    return int(math.ceil(truncate * sigma - 1e-9))


def gaussian_kernel(sigma=DEFAULT_SIGMA, truncate=3.0):
    """Normalised Gaussian weights over offsets -r..r, r = ceil(truncate * sigma)."""
    r = kernel_radius(sigma, truncate)
    if r == 0:
        return np.ones(1)
    k = np.arange(-r, r + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    return w / w.sum()


def _as_frames(x, dim=None):
    x = np.asarray(x)
    if x.ndim != 2 or (dim is not None and x.shape[1] != dim):
        want = f'(T, {dim})' if dim is not None else '(T, D)'
        raise GestureError(f'smoothing: expected frames of shape {want}, got {x.shape}')
    return x


def _valid_convolve(padded, weights):
    """out[t] = sum_k weights[k] padded[t + k] for every complete window (float64)."""
    n = padded.shape[0] - len(weights) + 1
    out = np.zeros((max(n, 0), padded.shape[1]))
    if n <= 0:
        return out
    for k, w in enumerate(weights):
        out += w * padded[k:k + n]
    return out


def _out_dtype(x):
    return x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64


def smooth_offline(x, sigma=DEFAULT_SIGMA, truncate=3.0):
    """Gaussian-smooth (T, D) frames along time, replicating the edge frames."""
    x = _as_frames(x)
    w = gaussian_kernel(sigma, truncate)
    r = len(w) // 2
    if len(x) == 0 or r == 0:
        return x.astype(_out_dtype(x), copy=True)
    padded = np.pad(x.astype(np.float64), ((r, r), (0, 0)), mode='edge')
    return _valid_convolve(padded, w).astype(_out_dtype(x))


def smooth_sequence(seq, sigma=DEFAULT_SIGMA):
    """Smooth a GestureSequence's body, head rotation and hands (never the face)."""
    face, body, hands = seq.decoder_vectors()
    return frames.GestureSequence.from_decoder_vectors(
        face, smooth_offline(body, sigma), smooth_offline(hands, sigma), fps=seq.fps)


class CenteredStreamingSmoother:
    """Streaming :func:`smooth_offline`: ``push`` blocks of frames, ``flush`` at the end."""

    def __init__(self, dim, sigma=DEFAULT_SIGMA, truncate=3.0):
        self.dim = int(dim)
        self.weights = gaussian_kernel(sigma, truncate)
        self.radius = len(self.weights) // 2
        self._reset()

    def _reset(self):
        self._buffer = np.zeros((0, self.dim))   # the last 2r frames (edge-padded at the start)
        self._started = False
        self._dtype = np.float64

    def push(self, x):
        """Add (n, dim) frames; return the (m, dim) smoothed frames that became ready."""
        x = _as_frames(x, self.dim)
        if len(x) == 0:
            return np.zeros((0, self.dim), self._dtype)
        if not self._started:
            self._dtype = _out_dtype(x)
            self._buffer = np.repeat(x[:1].astype(np.float64), self.radius, axis=0)
            self._started = True
        padded = np.concatenate([self._buffer, x.astype(np.float64)])
        out = _valid_convolve(padded, self.weights)
        self._buffer = padded[max(0, len(padded) - 2 * self.radius):]
        return out.astype(self._dtype)

    def flush(self):
        """Emit the last r frames (the final frame replicated) and reset for a new stream."""
        if not self._started:
            return np.zeros((0, self.dim), self._dtype)
        dtype = self._dtype
        tail = np.repeat(self._buffer[-1:], self.radius, axis=0)
        padded = np.concatenate([self._buffer, tail])
        out = _valid_convolve(padded, self.weights).astype(dtype)
        self._reset()
        return out


class CausalSmoother:
    """
    Zero-delay half-Gaussian smoothing: y_t = sum_{k=0..r} w_k x_{t-k}, sum w_k = 1.

    Every pushed frame is returned at once; the first frame is replicated into the past. The
    price is a lag (group delay) of :attr:`group_delay` frames on slow motion instead of the
    centred filter's fixed ``r``-frame wait.
    """

    def __init__(self, dim, sigma=DEFAULT_SIGMA, truncate=3.0):
        self.dim = int(dim)
        r = kernel_radius(sigma, truncate)
        lags = np.arange(r + 1, dtype=np.float64)
        w = np.exp(-0.5 * (lags / sigma) ** 2) if r else np.ones(1)
        self.lag_weights = w / w.sum()            # weight of x_{t - k}
        self.radius = r
        self.group_delay = float(np.sum(lags * self.lag_weights))
        self._history = None                      # the last r input frames

    def push(self, x):
        """Add (n, dim) frames; return their n smoothed frames."""
        x = _as_frames(x, self.dim)
        dtype = _out_dtype(x)
        if len(x) == 0:
            return np.zeros((0, self.dim), dtype)
        x = x.astype(np.float64)
        if self._history is None:
            self._history = np.repeat(x[:1], self.radius, axis=0)
        padded = np.concatenate([self._history, x])
        out = _valid_convolve(padded, self.lag_weights[::-1])
        self._history = padded[len(padded) - self.radius:]
        return out.astype(dtype)

    def flush(self):
        """Nothing is held back; reset for a new stream and return no frames."""
        self._history = None
        return np.zeros((0, self.dim))


class StrokeEmphasis:
    """
    y_t = x_t + gain (x_t - b_t), b_t = b_{t-1} + a (x_t - b_{t-1}), a = 1 - exp(-1 / tau).

    ``tau`` is ``time_constant_s`` in frames; b starts at the first frame, so a still input
    passes unchanged and the output of one push equals that of the same frames in any blocks.
    """

    def __init__(self, dim, gain, time_constant_s, fps=frames.FPS):
        if not math.isfinite(gain) or gain < 0:
            raise GestureError(f'emphasis gain must be a number >= 0, not {gain}')
        if not math.isfinite(time_constant_s) or time_constant_s <= 0:
            raise GestureError(f'emphasis time constant must be > 0 s, not {time_constant_s}')
        self.dim = int(dim)
        self.gain = float(gain)
        self.alpha = 1.0 - math.exp(-1.0 / (time_constant_s * fps))
        self._baseline = None                     # b_{t-1}

    def push(self, x):
        """Add (n, dim) frames; return their n emphasised frames."""
        x = _as_frames(x, self.dim)
        dtype = _out_dtype(x)
        x = x.astype(np.float64)
        if len(x) and self._baseline is None:
            self._baseline = x[0].copy()
        out = np.empty_like(x)
        for t, row in enumerate(x):           # a loop, not scipy.signal (the runtime avoids it)
            self._baseline += self.alpha * (row - self._baseline)
            out[t] = row + self.gain * (row - self._baseline)
        return out.astype(dtype)

    def push_parts(self, body, hands, speaking=None):
        """Emphasise (n, 42) body and (n, 126) hands frames together; return (body, hands)."""
        motion = self.push(np.concatenate([body, hands], axis=1))
        return motion[:, :np.shape(body)[1]], motion[:, np.shape(body)[1]:]

    def flush(self):
        """Nothing is held back; reset for a new stream."""
        self._baseline = None


class FilterChain:
    """Causal motion filters run one after another on (body, hands) rows, each with state."""

    def __init__(self, filters):
        self.filters = list(filters)

    def push_parts(self, body, hands, speaking=None):
        """
        Filter (n, 42) body and (n, 126) hands rows through every filter; return both.

        ``speaking``: the frames' (n,) speech flags where the model reads them, or None.
        """
        for f in self.filters:
            body, hands = f.push_parts(body, hands, speaking)
        return body, hands

    def flush(self):
        """Reset every filter for a new stream."""
        for f in self.filters:
            f.flush()
