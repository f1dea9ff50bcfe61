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
Streaming inference: the offline generator, run incrementally on a ring buffer of MFCC frames.

The generator is non-causal with a receptive-field half-width of ``R`` frames. The streamer keeps
the recent normalised MFCC frames and, each time new frames arrive, re-runs the network on a
window that starts on the pooling grid (a multiple of the pooling factor, as in the offline run)
and emits every frame ``t`` with ``t + lookahead`` frames of audio available. When
``lookahead >= R`` every emitted frame sees exactly the inputs the offline run sees, so the raw
output equals :meth:`GestureModel.generate`'s to float precision; a shorter lookahead trades that
exactness for latency (the frames near the window's end see zero padding instead of future audio).
A live model (its card's ``lookahead`` far below its past context R) is exact from its own
lookahead on, and refuses a shorter one, naming its minimum. A windowed live model computes
every frame from its own window ending its card's lookahead after it
(:meth:`GestureModel.run_windowed`), whatever the stream's lookahead and however the rows
arrive; the buffer then keeps the raw rows, which each window turns into its input.

Smoothing (the model card's σ, 1.5 frames unless it says otherwise, on body, head rotation and
hands; never the face):

* ``'centered'``: the offline Gaussian, which waits ``ceil(3σ)`` more frames (5 = 333 ms at
  σ 1.5) and then equals the offline smoothing;
* ``'causal'``: a half-Gaussian over past frames only, no added delay, a small lag instead
  (see :class:`gesture_node.smoothing.CausalSmoother`);
* ``'none'``: raw network frames.

Then the card's motion filters where it has them (stroke emphasis, head boost; causal, so the
frames equal the offline run's: :meth:`GestureModel.motion_filters`), before the bones are set
to the skeleton.

Latency of a frame = lookahead + smoothing delay + the MFCC window and delta look-ahead
(:attr:`StreamingMFCC.latency_samples`) + compute + transport; :meth:`StreamingGenerator.latency`
reports the algorithmic part, and the streamer times every hop.
"""

from collections import deque
from dataclasses import dataclass
import time

import numpy as np

from gesture_node import frames
from gesture_node import skeleton
from gesture_node import smoothing
from gesture_node.errors import GestureError

SMOOTHING_MODES = ('centered', 'causal', 'none')


@dataclass
class StreamedFrames:
    """Frames ``start .. start + len(face) - 1`` of the stream, physical units, float32."""

    start: int
    face: np.ndarray    # (n, 52)
    body: np.ndarray    # (n, 42): 13 x 3 keypoints then head rotation
    hands: np.ndarray   # (n, 126)

    def __len__(self):
        return self.face.shape[0]

    def sequence(self, fps=frames.FPS):
        """Return these frames as a GestureSequence."""
        return frames.GestureSequence.from_decoder_vectors(self.face, self.body, self.hands, fps)


def _on_skeleton(block):
    """Set the bones of a block of frames to the canonical lengths (as the offline run does)."""
    n = len(block)
    body = block.body[:, :frames.N_BODY * 3].reshape(n, frames.N_BODY, 3)
    hands = block.hands.reshape(n, 2, frames.N_HAND, 3)
    body, hands = skeleton.constrain_to_skeleton(body, hands)
    new_body = np.concatenate([body.reshape(n, -1), block.body[:, frames.N_BODY * 3:]], axis=1)
    return StreamedFrames(block.start, block.face, new_body.astype(np.float32),
                          hands.reshape(n, -1))


def _empty(start=0):
    return StreamedFrames(start, np.zeros((0, frames.FACE_DIM), np.float32),
                          np.zeros((0, frames.BODY_DIM), np.float32),
                          np.zeros((0, frames.HANDS_DIM), np.float32))


class StreamingGenerator:
    """Feed raw MFCC frames with :meth:`push`, receive gesture frames; :meth:`flush` at the end."""

    def __init__(self, model, lookahead_frames=None, smoothing_mode='centered', sigma=None,
                 on_skeleton=True):
        if smoothing_mode not in SMOOTHING_MODES:
            raise GestureError(f'smoothing must be one of {", ".join(SMOOTHING_MODES)}, '
                               f'not {smoothing_mode!r}')
        self.model = model
        self.receptive_field = int(model.receptive_field)
        self.pooling = int(model.pooling_factor)
        self.model_lookahead = int(model.lookahead)
        self.lookahead = (self.model_lookahead if lookahead_frames is None
                          else int(lookahead_frames))
        if self.lookahead < 0:
            raise GestureError(f'lookahead must be >= 0 frames, not {self.lookahead}')
        if model.live and self.lookahead < self.model_lookahead:
            raise GestureError(minimum_lookahead_message(model, self.lookahead))
        self.smoothing_mode = smoothing_mode
        self.sigma = float(model.smoothing_sigma if sigma is None else sigma)
        sigma = self.sigma
        self.on_skeleton = on_skeleton
        self._buffer = np.zeros((0, model.input_dim), np.float32)  # normalised (windowed: raw)
        self._history = np.zeros((0, model.input_dim), np.float32)  # raw rows before the last
        self._buffer_start = 0       # absolute index of _buffer[0], a multiple of self.pooling
        self._available = 0          # features received so far
        self._next = 0               # next raw frame to compute
        self._emitted = 0            # next frame to hand out (after smoothing)
        self._finished = False
        motion_dim = frames.BODY_DIM + frames.HANDS_DIM
        if smoothing_mode == 'centered':
            self._smoother = smoothing.CenteredStreamingSmoother(motion_dim, sigma)
            self.smoothing_delay = self._smoother.radius
        elif smoothing_mode == 'causal':
            self._smoother = smoothing.CausalSmoother(motion_dim, sigma)
            self.smoothing_delay = 0
        else:
            self._smoother = None
            self.smoothing_delay = 0
        self._filters = model.motion_filters()       # the card's, after the smoothing
        self._flags = deque()        # speech flags of the rows not yet emitted (prosody models)
        self._faces = deque()        # raw face rows waiting for their smoothed motion
        self.hop_seconds = []        # wall time of every network run

    # -- the public interface -------------------------------------------------------------

    def push(self, mfcc_rows):
        """Add raw (unnormalised) MFCC rows (k, 28); return the frames that became ready."""
        if self._finished:
            raise GestureError('streaming generator: push() after flush()')
        rows = np.asarray(mfcc_rows, np.float32).reshape(-1, self.model.input_dim)
        if not np.all(np.isfinite(rows)):
            raise GestureError('streaming generator: NaN or inf in the audio features')
        if len(rows):
            flags = self.model.speaking(rows) if self._filters is not None else None
            if flags is not None:
                self._flags.extend(flags.tolist())
            if not self.model.windowed:
                rows = self._normalise(rows)
            self._buffer = np.concatenate([self._buffer, rows])
            self._available += len(rows)
        return self._advance(self._available - self.lookahead, final=False)

    def flush(self):
        """End of the stream: return every remaining frame (the offline edge handling)."""
        if self._finished:
            return _empty(self._emitted)
        self._finished = True
        return self._advance(self._available, final=True)

    def latency(self, mfcc_latency_samples=0, sample_rate=16000):
        """Algorithmic latency in seconds: lookahead + smoothing delay + MFCC look-ahead."""
        frames_delay = self.lookahead + self.smoothing_delay
        return frames_delay / frames.FPS + mfcc_latency_samples / sample_rate

    @property
    def exact(self):
        """Tell whether streamed frames equal the offline output (lookahead >= the model's)."""
        return self.lookahead >= self.model_lookahead

    # -- internals ------------------------------------------------------------------------

    def _advance(self, emit_end, final):
        emit_end = min(max(emit_end, self._next), self._available)
        if emit_end > self._next:
            raw = self._compute(self._next, emit_end, final)
        else:
            raw = None
        out = self._filter(self._smooth(raw, final))
        self._trim()
        if self.on_skeleton and len(out):
            out = _on_skeleton(out)
        return out

    def _normalise(self, rows):
        """Normalise new raw rows, with the raw rows before them the card's history needs."""
        normalizer = self.model.input_normalizer
        if not normalizer.history:
            return normalizer.apply(rows).astype(np.float32)
        joined = np.concatenate([self._history, rows])
        self._history = joined[-normalizer.history:]
        return normalizer.apply(joined, len(joined) - len(rows)).astype(np.float32)

    def _compute(self, start, end, final):
        """Run the network on the window covering raw frames [start, end)."""
        r, p = self.receptive_field, self.pooling
        if self.model.windowed:
            t0 = time.perf_counter()
            face, body, hands = self.model.run_windowed(self._buffer, start, end,
                                                        self._buffer_start)
            self.hop_seconds.append(time.perf_counter() - t0)
            self._next = end
            return StreamedFrames(start, face, body, hands)
        window_start = max(0, start - r) // p * p
        window_end = self._available if final else min(self._available, end + r)
        x = self._buffer[window_start - self._buffer_start:window_end - self._buffer_start]
        t0 = time.perf_counter()
        face, body, hands = self.model.run_normalized(x)
        self.hop_seconds.append(time.perf_counter() - t0)
        a, b = start - window_start, end - window_start
        self._next = end
        return StreamedFrames(start, face[a:b], body[a:b], hands[a:b])

    def _smooth(self, raw, final):
        if self._smoother is None:
            if raw is None:
                return _empty(self._emitted)
            self._emitted += len(raw)
            return raw
        if raw is not None:
            self._faces.extend(raw.face)
            motion = self._smoother.push(np.concatenate([raw.body, raw.hands], axis=1))
        else:
            motion = np.zeros((0, frames.BODY_DIM + frames.HANDS_DIM), np.float32)
        if final:
            motion = np.concatenate([motion, self._smoother.flush()])
        n = len(motion)
        face = np.array([self._faces.popleft() for _ in range(n)], np.float32).reshape(
            n, frames.FACE_DIM)
        out = StreamedFrames(self._emitted, face, motion[:, :frames.BODY_DIM].astype(np.float32),
                             motion[:, frames.BODY_DIM:].astype(np.float32))
        self._emitted += n
        return out

    def _filter(self, out):
        """Apply the model card's motion filters (none: the frames as they are)."""
        if self._filters is None or not len(out):
            return out
        speaking = None
        if self._flags:
            speaking = np.array([self._flags.popleft() for _ in range(len(out))], bool)
        return StreamedFrames(out.start, out.face,
                              *self._filters.push_parts(out.body, out.hands, speaking))

    def _trim(self):
        """Drop features no future window needs (keeps the buffer bounded)."""
        if self.model.windowed:      # raw rows: the window and its normalisation's history
            keep_from = self.model.first_row_needed(self._next) // self.pooling * self.pooling
        else:
            keep_from = max(0, self._next - self.receptive_field) // self.pooling * self.pooling
        if keep_from > self._buffer_start:
            self._buffer = self._buffer[keep_from - self._buffer_start:]
            self._buffer_start = keep_from


def frames_to_ms(n_frames):
    """Milliseconds of ``n_frames`` frames at 15 fps."""
    return n_frames * 1000.0 / frames.FPS


def minimum_lookahead_message(model, lookahead_frames):
    """Explain why a live model cannot stream with less future than it was built to see."""
    least = int(model.lookahead)
    return (f'{model.path}: a live model that sees {least} frames '
            f'({frames_to_ms(least):.0f} ms) of future audio cannot stream with a lookahead of '
            f'{lookahead_frames} frames ({frames_to_ms(lookahead_frames):.0f} ms): its minimum '
            f'is {frames_to_ms(least):.0f} ms')


def lookahead_frames_from_ms(lookahead_ms):
    """Convert a lookahead in milliseconds to whole frames (rounded up)."""
    return None if lookahead_ms is None else frames.frames_from_ms(lookahead_ms)


def stream_features(model, mfcc, block_frames=1, lookahead_frames=None,
                    smoothing_mode='centered'):
    """Stream a (T, 28) MFCC matrix through a StreamingGenerator; return (sequence, streamer)."""
    gen = StreamingGenerator(model, lookahead_frames, smoothing_mode)
    parts = [gen.push(mfcc[i:i + block_frames]) for i in range(0, len(mfcc), block_frames)]
    parts.append(gen.flush())
    face = np.concatenate([p.face for p in parts])
    body = np.concatenate([p.body for p in parts])
    hands = np.concatenate([p.hands for p in parts])
    return frames.GestureSequence.from_decoder_vectors(face, body, hands), gen
