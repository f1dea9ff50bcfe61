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
Live microphone capture: sound card -> (MFCC rows, audio time of the first row) blocks.

Row k of a stream is centred on 16 kHz sample c_k (features.frame_centres), so its audio time
is ``t0 + c_k / 16000`` where t0 is the audio time of sample 0; the node only publishes them.

``LiveCapture``: sounddevice input -> downmix -> fixed gain -> ``StreamingResampler``
to 16 kHz -> ``VoiceActivityDetector`` -> optional ``RunningLoudness`` (AGC) ->
``StreamingMFCC``. t0, the clock time of the first captured sample, is the latest time it
can have been captured: min over the first second's blocks of (arrival - samples so far /
rate), since a block's samples all precede its callback. Where PortAudio's inputBufferAdcTime
gives a consistent delivery delay (currentTime - inputBufferAdcTime - block, varying by at
most 10 ms) that delay is subtracted per block; ALSA's PulseAudio plugin reports drifting
nonsense there, so it is ignored (``adc_time_used`` tells which). During its first second a
stream's t0 can still move earlier by a few ms. Lost input (PortAudio overflows, or a
timeline that falls more than ``LOST_AUDIO_S`` behind the clock) is replaced by silence so
the stamps stay on the clock. A device that fails to open, reports the stream finished, or
delivers nothing for ``stall_s`` is "lost": the capture closes it and reopens it with
exponential backoff until it is back.
"""

from collections import deque
from dataclasses import dataclass
import functools
import threading
import time

import numpy as np

from gesture_node.audio import features
from gesture_node.audio import front_end as front_end_mod
from gesture_node.audio.devices import resolve_device
from gesture_node.audio.dsp import db_to_gain
from gesture_node.audio.dsp import RunningLoudness
from gesture_node.audio.dsp import StreamingResampler
from gesture_node.audio.dsp import VoiceActivityDetector
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE
LOST_AUDIO_S = 0.25      # timeline behind the clock by more than this: samples were lost
SETTLE_S = 1.0           # the first second of a stream refines its start time
MAX_ADC_DELAY_S = 0.5    # PortAudio ADC delays beyond this are not believed,
MAX_ADC_SPREAD_S = 0.01  # nor ones that vary by more than this within the first second
DEFAULT_LATENCY_MS = 60.0  # PortAudio input latency: 30-100 ms had no overrun in the node bench


@dataclass
class _Block:
    generation: int
    arrival: float       # clock when the callback ran
    samples: np.ndarray  # (frames, channels)
    delay: float         # PortAudio: capture of its last sample -> callback, or None
    overflow: bool


class LiveCapture:
    """
    Microphone -> (MFCC rows, audio time of the first row), surviving device loss.

    Call ``poll()`` regularly (every block or so): it processes what the PortAudio callback
    queued, watches the device and reopens it when due, and returns the finished blocks.
    ``clock`` gives the time the stamps are in (the node passes the ROS clock).
    """

    def __init__(self, device='', sample_rate=48000, channels=1, block_ms=20.0, gain_db=0.0,
                 agc=False, vad_threshold_db=-40.0, latency_ms=DEFAULT_LATENCY_MS, reconnect_s=1.0,
                 reconnect_max_s=8.0, stall_s=1.0, start_timeout_s=5.0, clock=time.time,
                 stream_class=None, deltas='centered', front_end=None):
        """
        Set the capture up; ``start()`` (or the first ``poll()``) opens the device.

        ``stream_class`` replaces sounddevice.InputStream (same constructor and callback), for
        tests that emulate a sound card. ``deltas``: the MFCC delta variant ('centered', or
        'backward' for a live model: 64 ms instead of 197 ms of feature latency).
        ``front_end`` (a :class:`front_end.FrontEnd`) replaces ``deltas`` where the rows should
        carry more than the MFCC (a live model that reads the live prosody channels).
        """
        for name, value, lo, hi in (('sample_rate', sample_rate, 8000, 192000),
                                    ('channels', channels, 1, 32),
                                    ('block_ms', block_ms, 2.0, 500.0),
                                    ('gain_db', gain_db, -60.0, 60.0),
                                    ('latency_ms', latency_ms, 1.0, 2000.0),
                                    ('reconnect_s', reconnect_s, 0.05, 600.0),
                                    ('stall_s', stall_s, 0.1, 60.0)):
            if not lo <= value <= hi:
                raise GestureError(f'microphone: {name} must be in [{lo}, {hi}], got {value!r}')
        self.device = str(device)
        self.sample_rate = int(sample_rate)
        self.channels = int(channels)
        self.blocksize = max(1, int(round(block_ms / 1000.0 * self.sample_rate)))
        self.gain = db_to_gain(gain_db)
        self.latency = latency_ms / 1000.0
        self.reconnect_s, self.reconnect_max_s = float(reconnect_s), float(reconnect_max_s)
        self.stall_s, self.start_timeout_s = float(stall_s), float(start_timeout_s)
        self.clock = clock
        self.stream_class = stream_class
        self.vad = VoiceActivityDetector(vad_threshold_db)
        self.agc = RunningLoudness() if agc else None
        self.resampler = StreamingResampler(self.sample_rate, SAMPLE_RATE)
        self.mfcc = (front_end or front_end_mod.FrontEnd(deltas)).streaming()
        self._queue = deque()
        self._arrived = threading.Event()   # set by the PortAudio callback, cleared by wait()
        self._lock = threading.Lock()
        self._stream = None
        self._generation = 0
        self.state = 'closed'       # closed, opening, running, lost
        self.last_error = ''
        self.overruns = 0           # PortAudio input overflows
        self.dropouts = 0           # stretches of lost input replaced by silence
        self.reconnects = 0
        self.frames_out = 0
        self._failures = 0          # failed attempts since audio last flowed (the backoff)
        self._next_retry = 0.0
        self._ended = False
        self._rate_window = deque()
        self._reset_segment()

    # -- device handling ----------------------------------------------------------------------
    def _reset_segment(self):
        self._t0 = None              # clock time of capture sample 0 of this segment
        self._captured = 0           # capture-rate samples of this segment (incl. fill)
        self._min_lag = None
        self._settle = []            # (bound, PortAudio delay) of the first second's blocks
        self.adc_time_used = False
        self._opened_at = None
        self._last_arrival = None
        self.resampler.reset()
        self.mfcc.reset()

    def _callback(self, indata, frames, time_info, status, generation=None):
        now = self.clock()
        adc = time_info.inputBufferAdcTime
        delay = time_info.currentTime - adc - frames / self.sample_rate if adc > 0 else None
        if delay is not None and not 0.0 <= delay < MAX_ADC_DELAY_S:
            delay = None    # implausible: some host APIs (ALSA via PulseAudio) misreport it
        self._queue.append(_Block(generation, now, indata.copy(), delay,
                                  bool(status.input_overflow)))
        self._arrived.set()

    def _finished(self, generation):
        if generation == self._generation:
            self._ended = True      # poll() reports it: device handling stays in one thread

    def start(self):
        """Open and start the input stream; on failure the capture is 'lost' and will retry."""
        import sounddevice
        now = self.clock()
        with self._lock:
            self._close_stream()
            self._generation += 1
            generation = self._generation
            self._reset_segment()
            self._ended = False
            try:
                if self.stream_class is None:
                    device, stream_class = self._find_device(), sounddevice.InputStream
                else:
                    device, stream_class = self.device, self.stream_class
                stream = stream_class(
                    device=device, samplerate=self.sample_rate, channels=self.channels,
                    blocksize=self.blocksize, dtype='float32', latency=self.latency,
                    callback=functools.partial(self._callback, generation=generation),
                    finished_callback=functools.partial(self._finished, generation))
                stream.start()
            except (GestureError, sounddevice.PortAudioError, ValueError) as e:
                self._mark_lost(f'cannot open input device {self.device or "(default)"}: '
                                f'{str(e).splitlines()[0]}', now)
                return False
            self._stream = stream
            self.state = 'opening'
            self._opened_at = now
            return True

    def _find_device(self):
        """
        Resolve the device parameter; if it is missing, rescan PortAudio's list once.

        PortAudio lists devices when it starts, so a USB microphone plugged in (again) later
        is found only after restarting it (which would also stop other streams of this
        process: the capture is the only sounddevice user of the microphone node).
        """
        import sounddevice
        try:
            return resolve_device(self.device, 'input')
        except GestureError:
            if self._generation <= 1:
                raise
            sounddevice._terminate()
            sounddevice._initialize()
            return resolve_device(self.device, 'input')

    def _mark_lost(self, reason, now=None):
        now = self.clock() if now is None else now
        self.state = 'lost'
        self.last_error = reason
        delay = min(self.reconnect_s * (2 ** self._failures), self.reconnect_max_s)
        self._failures += 1
        self._next_retry = now + delay

    def _close_stream(self):
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                stream.abort()
                stream.close()
            except Exception:  # a vanished device may refuse even to close; it is gone anyway
                pass

    def set_agc(self, enabled):
        """Switch the running loudness normaliser on (a fresh estimate) or off."""
        self.agc = RunningLoudness() if enabled else None

    @property
    def retry_in(self):
        """Return seconds until the next reopen attempt (0 unless lost)."""
        return max(0.0, self._next_retry - self.clock()) if self.state == 'lost' else 0.0

    def close(self):
        """Stop capturing."""
        with self._lock:
            self._generation += 1
            self._close_stream()
            self.state = 'closed'

    # -- processing -----------------------------------------------------------------------------
    def wait(self, timeout):
        """
        Block until audio has been queued since the last wait, or ``timeout`` s have passed.

        Return whether audio was queued. The thread that calls :meth:`poll` waits here between
        polls: it wakes once per capture block while audio flows, and every ``timeout`` s to
        watch the device when none does. A block queued before the flag is cleared is still in
        the queue for the next poll.
        """
        arrived = self._arrived.wait(timeout)
        self._arrived.clear()
        return arrived

    def poll(self):
        """Process queued audio, watch the device; return [(rows (k, 28), first-row time)]."""
        out = []
        while self._queue:
            block = self._queue.popleft()
            if block.generation == self._generation:
                out += self._process(block)
        now = self.clock()
        if self.state == 'closed' and self._generation == 0:
            self.start()
        elif self.state in ('opening', 'running') and self._ended:
            self._lose('the audio stream ended', out)
        elif self.state == 'opening' and now - self._opened_at > self.start_timeout_s:
            self._lose(f'no audio from the device within {self.start_timeout_s:g} s', out)
        elif self.state == 'running' and now - self._last_arrival > self.stall_s:
            self._lose(f'no audio from the device for {self.stall_s:g} s', out)
        elif self.state == 'lost' and now >= self._next_retry:
            if self.start():
                self.reconnects += 1
        self._count_rate(now, sum(len(r) for r, _ in out))
        return out

    def _lose(self, reason, out):
        with self._lock:
            self._generation += 1
            self._close_stream()
            out += self._end_segment()
            self._mark_lost(reason)

    def _end_segment(self):
        """Flush the resampler and the MFCC of the current segment."""
        if self._t0 is None:
            return []
        rows = [self._emit(self.mfcc.push(self.resampler.flush()))]
        start = self.mfcc.frames_emitted
        rows.append((self.mfcc.flush(), self._t0 + features.frame_centres(start + 1, start)[0]
                     / SAMPLE_RATE))
        self._reset_segment()
        return [(r, t) for r, t in rows if len(r)]

    def _emit(self, rows):
        first = self.mfcc.frames_emitted - len(rows)
        centre = features.frame_centres(first + 1, first)[0]
        return rows, self._t0 + centre / SAMPLE_RATE

    def _timeline(self, block, n):
        """Update the audio time of sample 0; return how many lost samples to fill in."""
        rate = self.sample_rate
        # every sample of the block was captured before the block arrived: t0 <= bound
        bound = block.arrival - (self._captured + n) / rate
        if self._t0 is None or self._captured < SETTLE_S * rate:
            self._settle.append((bound, block.delay))
            bounds = np.array([b for b, _ in self._settle])
            delays = np.array([np.nan if d is None else d for _, d in self._settle])
            self.adc_time_used = bool(np.all(np.isfinite(delays))
                                      and np.ptp(delays) <= MAX_ADC_SPREAD_S)
            self._t0 = float(np.min(bounds - delays if self.adc_time_used else bounds))
            return 0
        lag = bound - self._t0       # steady delivery delay; grows when samples are lost
        self._min_lag = lag if self._min_lag is None else min(self._min_lag, lag)
        missing = lag - self._min_lag
        if missing > LOST_AUDIO_S or (block.overflow and missing > n / rate):
            self.dropouts += 1
            return int(round(missing * rate))
        return 0

    def _process(self, block):
        x = block.samples.mean(axis=1, dtype=np.float64).astype(np.float32) * self.gain
        n = x.size
        if self._t0 is None:
            self.state = 'running'
            self._failures = 0
            self.last_error = ''
        if block.overflow:
            self.overruns += 1
        fill = np.zeros(self._timeline(block, n), np.float32)
        self._last_arrival = block.arrival
        x16 = self.resampler.push(np.concatenate([fill, x]))
        self._captured += fill.size + n
        speech = self.vad.push(x16)
        agc = self.agc              # one read: set_agc may replace it from another thread
        if agc is not None:
            x16 = agc.process(x16, speech)
        rows = self.mfcc.push(x16)
        return [self._emit(rows)] if len(rows) else []

    def _count_rate(self, now, rows):
        self.frames_out += rows
        self._rate_window.append((now, self.frames_out))
        while len(self._rate_window) > 2 and now - self._rate_window[1][0] > 2.0:
            self._rate_window.popleft()

    @property
    def frame_rate(self):
        """Return the MFCC rows per second over the last ~2 s."""
        if len(self._rate_window) < 2:
            return 0.0
        (t0, n0), (t1, n1) = self._rate_window[0], self._rate_window[-1]
        return (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0

    @property
    def vad_active(self):
        """Return whether speech is being heard."""
        return self.vad.active

    def stats(self):
        """Return the state for diagnostics: a dict of plain values."""
        return {'device': self.device or '(default)', 'state': self.state,
                'overruns': self.overruns, 'dropouts': self.dropouts,
                'reconnects': self.reconnects, 'vad_active': self.vad.active,
                'level_dbfs': round(self.vad.level_db, 1),
                'agc_gain_db': round(self.agc.gain_db, 1) if self.agc else 0.0,
                'adc_time_used': self.adc_time_used,
                'frame_rate_hz': round(self.frame_rate, 2), 'frames': self.frames_out,
                'last_error': self.last_error}
