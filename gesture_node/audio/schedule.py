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
Audio known ahead (a file, TTS, a bag) as MFCC blocks handed out on an audio clock.

Row k of a stream is centred on 16 kHz sample c_k (features.frame_centres), so its audio time
is ``t0 + c_k / 16000`` where t0 is the audio time of sample 0; the node only publishes them.

``ScheduledFeed``: a file, a TTS utterance or bag audio, whose MFCC is computed once, offline
(loudness-normalised as ``io.load_audio`` does), and handed out ``lead_s`` ahead of an audio
clock that runs at ``rate`` times the node clock from the start time on
(:class:`gesture_node.audio.playback.AudioOutput` plays the same audio so that sample 0 leaves
the sound card at the start time). ``StartGate`` says when a scheduled source may fix that
start time: once enough subscribers are there (a graph started by ``ros2 launch`` discovers its
nodes over seconds, and best-effort blocks sent before then are lost).
"""

from dataclasses import dataclass

import numpy as np

from gesture_node.audio import features
from gesture_node.audio.front_end import FrontEnd
from gesture_node.audio.io import load_audio
from gesture_node.audio.io import normalize_loudness
from gesture_node.audio.io import resample
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE
SUBSCRIBER_SETTLE_S = 0.3  # StartGate: subscriber there this long = matched on its side too


@dataclass
class SourceAudio:
    """Audio known ahead: mono float32 at 16 kHz, as recorded (not yet normalised)."""

    audio: np.ndarray
    kind: str           # 'file', 'tts' or 'bag'
    name: str           # path, text or bag topic
    detail: str = ''    # e.g. the bag's describe() line
    gaps: int = 0       # bag: gaps in the stamps, filled with silence

    def describe(self):
        """Return one line about the source."""
        line = f'{self.kind} {self.name}: {self.audio.size / SAMPLE_RATE:.2f} s'
        return f'{line} ({self.detail})' if self.detail else line


def load_source(file='', say='', voice='en-us', bag='', bag_topic='', bag_format=None):
    """
    Load exactly one of a file, a text to speak or a bag topic as a ``SourceAudio``.

    ``bag_format``: dict of read_audio_bag's sample_rate/channels/sample_format/coding for
    bags without an AudioInfo topic (values None or 0/'' = not given).
    """
    given = [name for name, value in (('file', file), ('say', say), ('bag', bag)) if value]
    if len(given) != 1:
        raise GestureError('audio source: give exactly one of file, say and bag '
                           f'({", ".join(given) if given else "none"} given)')
    if file:
        audio, _ = load_audio(file, SAMPLE_RATE, normalize=False)
        return SourceAudio(audio, 'file', str(file))
    if say:
        from gesture_node.audio.tts import speak
        return SourceAudio(speak(say, voice=voice), 'tts', repr(say))
    from gesture_node.audio.bags import read_audio_bag
    fmt = {k: v for k, v in (bag_format or {}).items() if v}
    recording = read_audio_bag(bag, topic=bag_topic or None, **fmt)
    audio = resample(recording.audio, recording.sample_rate, SAMPLE_RATE)
    return SourceAudio(audio, 'bag', f'{bag} {recording.topic}', recording.describe(),
                       recording.gaps)


class ScheduledFeed:
    """
    Audio known ahead -> MFCC blocks stamped with audio time, released ``lead_s`` early.

    The rows are computed once (offline, loudness-normalised: the same rows ``load_audio`` +
    the model's front end give: plain MFCC, or MFCC + prosody channels for a model that reads
    them, :mod:`gesture_node.audio.front_end`). With ``start(t)``, audio time 0 is clock time
    t and the audio clock runs at ``rate`` times the node clock:
    ``audio_clock(now) = t + (now - t) * rate``.
    Row k has stamp ``t + c_k / 16000``; ``due(now)`` returns the rows whose stamp is at most
    ``audio_clock(now) + lead_s`` that were not returned before, as blocks of at most
    ``max_block`` rows. With ``loop`` the source repeats every ``period`` seconds: c_K / 16000
    for K rows (the audio padded with silence to where its next row would be centred), so row
    spacing stays 1/15 s across the seam.
    """

    def __init__(self, audio, rate=1.0, loop=False, lead_s=0.5, max_block=15, front_end=None):
        """Compute the features of 16 kHz mono ``audio`` (``front_end``: plain MFCC if None)."""
        audio = np.asarray(audio, np.float32).reshape(-1)
        if audio.size == 0:
            raise GestureError('audio source: no samples')
        if not 0.05 <= rate <= 20.0:
            raise GestureError(f'rate must be in [0.05, 20], got {rate!r}')
        if not 0.0 <= lead_s <= 60.0:
            raise GestureError(f'lead_s must be in [0, 60] s, got {lead_s!r}')
        self.audio = audio
        self.rows = (front_end or FrontEnd()).compute(normalize_loudness(audio, SAMPLE_RATE))
        self.count = len(self.rows)
        if self.count == 0:
            raise GestureError('audio source: shorter than one MFCC frame')
        self.rate, self.loop, self.lead_s = float(rate), bool(loop), float(lead_s)
        self.max_block = int(max_block)
        self.centres = features.frame_centres(self.count)
        self.period_samples = int(features.frame_centres(self.count + 1, self.count)[0])
        self.period = self.period_samples / SAMPLE_RATE
        self.duration = audio.size / SAMPLE_RATE
        self.start_time = None
        self.next_row = 0   # rows handed out so far (across loops)

    def start(self, start_time):
        """Make ``start_time`` (node clock seconds) audio time 0 and rewind."""
        self.start_time = float(start_time)
        self.next_row = 0

    def audio_clock(self, now):
        """Return the audio clock at node clock time ``now`` (the value for /clock)."""
        return self.start_time + (now - self.start_time) * self.rate

    def row_time(self, index):
        """Return the stamp of row ``index`` of the stream (index counts across loops)."""
        lap, k = divmod(int(index), self.count)
        return self.start_time + lap * self.period + self.centres[k] / SAMPLE_RATE

    def position(self, now):
        """Return seconds into the source at ``now`` (within the current loop)."""
        t = max(0.0, self.audio_clock(now) - self.start_time)
        return t % self.period if self.loop else min(t, self.duration)

    def due(self, now):
        """Return the new blocks [(rows, stamp of the first row)] due at ``now``."""
        if self.start_time is None:
            raise GestureError('ScheduledFeed.due before start()')
        horizon = self.audio_clock(now) + self.lead_s
        blocks = []
        while self.loop or self.next_row < self.count:
            lap, k = divmod(self.next_row, self.count)
            t = self.row_time(self.next_row)
            if t > horizon:
                break
            stop = k
            # rows of this lap up to the horizon, at most max_block
            limit = min(self.count, k + self.max_block)
            lap_start = self.start_time + lap * self.period
            while stop < limit and lap_start + self.centres[stop] / SAMPLE_RATE <= horizon:
                stop += 1
            blocks.append((self.rows[k:stop], t))
            self.next_row += stop - k
        return blocks

    @property
    def all_sent(self):
        """Return True once a non-looping feed has handed out every row."""
        return not self.loop and self.next_row >= self.count

    def finished(self, now):
        """Return True once a non-looping source has been sent and has played to its end."""
        return self.all_sent and self.audio_clock(now) >= self.start_time + self.duration


class StartGate:
    """
    Hold a scheduled source until ``count`` subscribers are there, at most ``timeout_s``.

    ``ready(now, subscribers)`` turns True, and stays True, once ``subscribers`` has been at least
    ``count`` for ``settle_s``, or ``timeout_s`` after the first call (``timed_out`` then tells
    so). ``count`` 0 opens at once. The settle time is there because a publisher counts a
    subscriber of another participant before that subscriber has matched it on its side, and
    data sent in between is dropped there.
    """

    def __init__(self, count=1, timeout_s=10.0, settle_s=SUBSCRIBER_SETTLE_S):
        """Check and keep the settings; the first ``ready`` call starts the timeout."""
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= 1000:
            raise GestureError(f'wait_for_subscribers must be an integer in [0, 1000], '
                               f'got {count!r}')
        if not 0.0 <= timeout_s <= 3600.0:
            raise GestureError(f'wait_for_subscribers_timeout_s must be in [0, 3600] s, '
                               f'got {timeout_s!r}')
        self.count, self.timeout_s, self.settle_s = count, float(timeout_s), float(settle_s)
        self.opened = count == 0
        self.timed_out = False
        self.subscribers = 0
        self._first_call = None
        self._enough_since = None

    def ready(self, now, subscribers):
        """Return whether the source may start at clock time ``now`` with ``subscribers``."""
        if self.opened:
            return True
        now = float(now)
        self.subscribers = int(subscribers)
        if self._first_call is None:
            self._first_call = now
        if self.subscribers < self.count:
            self._enough_since = None
        elif self._enough_since is None:
            self._enough_since = now
        if self._enough_since is not None and now - self._enough_since >= self.settle_s:
            self.opened = True
        elif now - self._first_call >= self.timeout_s:
            self.opened = self.timed_out = True
        return self.opened

    def waited(self, now):
        """Return how long the gate has been waiting at ``now`` (s)."""
        return 0.0 if self._first_call is None else float(now) - self._first_call
