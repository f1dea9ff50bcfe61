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
Prosody input channels: the teacher's hearing as four more features per 15 Hz frame.

The motion teacher (:mod:`gesture_node.data.synth.motion`) times its beats by the syllable
nuclei and emphasis that :mod:`gesture_node.audio.prosody` finds in the waveform. A network that
reads MFCC alone has to find those syllables again in 67 ms frames, and on a voice it was not
trained on it mostly does not. A model whose card has ``features.prosody`` reads these channels
after its 28 MFCC columns:

0. ``nucleus``: how many syllable onsets (:attr:`prosody.Nucleus.onset`) are nearest this frame;
1. ``emphatic``: 1 if one of them is emphatic;
2. ``emphasis``: the largest emphasis score among them, clipped to ±3 and divided by 3;
3. ``speech``: 1 inside speech activity (:attr:`prosody.Prosody.intervals`).

Bounded context, so that a stream gives the same rows as the whole file: frames are dealt to
blocks of :data:`BLOCK_FRAMES` (30 frames = 2 s) on a fixed grid from the first sample, and
each block is heard (:func:`prosody.analyse`) on its own 2 s of audio plus :data:`CONTEXT_S`
on either side, cut at the ends of the audio. The emphasis z-scores are therefore taken over
about 4 s of speech, not over the whole clip. A block's rows are known once the audio has
reached one context past its end: frame k waits for at most 3 s of audio after its own time
(:data:`LATENCY_SAMPLES`). That is no cost where the audio is known ahead (files, TTS, bags:
the player sends the features seconds early) and the reason live models do not read them.
"""

import numpy as np

from gesture_node.audio import features

CHANNELS = ('nucleus', 'emphatic', 'emphasis', 'speech')
N_CHANNELS = len(CHANNELS)
BLOCK_FRAMES = 30
BLOCK_SAMPLES = 32000           # 2 s: BLOCK_FRAMES frames at 15 Hz, exactly
CONTEXT_S = 1.0
CONTEXT_SAMPLES = int(CONTEXT_S * features.SAMPLE_RATE)
MIN_SEGMENT_SAMPLES = 1600      # 0.1 s: shorter audio has no syllable to hear
EMPHASIS_CLIP = 3.0
# the last frame of a block has its centre just before the block's end: its rows wait for
# the block's end plus the context
LATENCY_SAMPLES = BLOCK_SAMPLES + CONTEXT_SAMPLES


def config():
    """Return the settings a model card records for a model that reads these channels."""
    return {'channels': list(CHANNELS), 'block_frames': BLOCK_FRAMES, 'context_s': CONTEXT_S}


def _segment(block, n_samples):
    """Return the [start, stop) samples block ``block`` is heard on, in audio of n_samples."""
    start = max(0, block * BLOCK_SAMPLES - CONTEXT_SAMPLES)
    return start, min(n_samples, (block + 1) * BLOCK_SAMPLES + CONTEXT_SAMPLES)


def block_rows(segment, start, block, n_frames):
    """
    Rows of the frames of ``block`` (at most BLOCK_FRAMES, none at or past ``n_frames``).

    ``segment``: the block's audio (16 kHz, from absolute sample ``start``), as
    :func:`_segment` cuts it.
    """
    first = block * BLOCK_FRAMES
    count = max(0, min(BLOCK_FRAMES, n_frames - first))
    rows = np.zeros((count, N_CHANNELS), np.float32)
    if count == 0 or len(segment) < MIN_SEGMENT_SAMPLES:
        return rows
    # imported on first use: every model's runtime imports this module for its constants, and
    # the detector's scipy.signal cost each node process 60 MB and 0.6 s at start
    from gesture_node.audio import prosody
    heard = prosody.analyse(segment, features.SAMPLE_RATE)
    offset = start / features.SAMPLE_RATE
    times = (first + np.arange(count)) / features.FPS
    for a, b in heard.intervals:
        rows[(times >= a + offset) & (times <= b + offset), 3] = 1.0
    for nucleus in heard.nuclei:
        k = int(round((nucleus.onset + offset) * features.FPS)) - first
        if not 0 <= k < count:
            continue
        emphasis = float(np.clip(nucleus.emphasis, -EMPHASIS_CLIP, EMPHASIS_CLIP)) / EMPHASIS_CLIP
        rows[k, 2] = emphasis if rows[k, 0] == 0 else max(rows[k, 2], emphasis)
        rows[k, 0] += 1.0
        rows[k, 1] = max(rows[k, 1], float(nucleus.emphatic))
    return rows


def channels(audio_16k, n_frames=None):
    """Offline channels of mono 16 kHz audio: (n_frames, 4) float32 (default: its frames)."""
    x = np.asarray(audio_16k, np.float64).reshape(-1)
    n = features.num_frames(x.size) if n_frames is None else int(n_frames)
    blocks = -(-n // BLOCK_FRAMES)
    parts = [np.zeros((0, N_CHANNELS), np.float32)]
    for block in range(blocks):
        start, stop = _segment(block, x.size)
        parts.append(block_rows(x[start:stop], start, block, n))
    return np.concatenate(parts)


class StreamingProsody:
    """
    Incremental :func:`channels`: push audio blocks of any size, get the rows of whole blocks.

    Block b's rows come once (b + 1) x 2 s + 1 s of audio has arrived; ``flush`` hears the
    rest with the end of the audio known, as the offline function does, and resets. Only the
    samples that a later block still needs are kept (at most 4 s).
    """

    latency_samples = LATENCY_SAMPLES

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget the current stream."""
        self._buffer = np.zeros(0)
        self._start = 0          # absolute index of self._buffer[0]
        self._received = 0
        self._block = 0          # next block to hear

    def push(self, block):
        """Add samples; return the (k, 4) rows of the blocks that became complete."""
        x = np.asarray(block, np.float64).reshape(-1)
        self._buffer = np.concatenate([self._buffer, x])
        self._received += x.size
        parts = [np.zeros((0, N_CHANNELS), np.float32)]
        while (self._block + 1) * BLOCK_SAMPLES + CONTEXT_SAMPLES <= self._received:
            parts.append(self._hear(self._block, features.num_frames(self._received)))
        return np.concatenate(parts)

    def flush(self):
        """End the stream: return the remaining rows as :func:`channels` would, then reset."""
        n = features.num_frames(self._received)
        parts = [np.zeros((0, N_CHANNELS), np.float32)]
        while self._block * BLOCK_FRAMES < n:
            parts.append(self._hear(self._block, n))
        self.reset()
        return np.concatenate(parts)

    def _hear(self, block, n_frames):
        start, stop = _segment(block, self._received)
        rows = block_rows(self._buffer[start - self._start:stop - self._start], start, block,
                          n_frames)
        self._block += 1
        keep_from = _segment(self._block, self._received)[0]
        if keep_from > self._start:
            self._buffer = self._buffer[keep_from - self._start:]
            self._start = keep_from
        return rows
