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
Where audio/mfcc comes from: a live microphone, or audio known ahead played on a schedule.

Both turn audio into (MFCC rows, audio time of the first row) blocks; the ROS node shells only
publish them. Row k of a stream is centred on 16 kHz sample c_k (features.frame_centres), so
its audio time is ``t0 + c_k / 16000`` where t0 is the audio time of sample 0.

Live (``LiveCapture``): sounddevice input -> downmix -> fixed gain -> ``StreamingResampler``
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

Scheduled (``ScheduledFeed``): a file, a TTS utterance or bag audio, whose MFCC is computed
once, offline (loudness-normalised as ``audio.load_audio`` does), and handed out ``lead_s``
ahead of an audio clock that runs at ``rate`` times the node clock from the start time on.
``AudioOutput`` plays the same audio through sounddevice so that sample 0 leaves the sound
card at the start time. ``StartGate`` says when a scheduled source may fix that start time: once
enough subscribers are there (a graph started by ``ros2 launch`` discovers its nodes over
seconds, and best-effort blocks sent before then are lost).
"""

from collections import deque
from dataclasses import dataclass
import functools
from math import gcd
import threading
import time

import numpy as np
from scipy.signal import firwin

from gesture_node.audio import features
from gesture_node.audio.io import load_audio, normalize_loudness, resample
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE
LOST_AUDIO_S = 0.25      # timeline behind the clock by more than this: samples were lost
SETTLE_S = 1.0           # the first second of a stream refines its start time
MAX_ADC_DELAY_S = 0.5    # PortAudio ADC delays beyond this are not believed,
MAX_ADC_SPREAD_S = 0.01  # nor ones that vary by more than this within the first second
AGC_TARGET_DBFS = -20.0  # as audio.normalize_loudness
AGC_MAX_GAIN_DB = 40.0
SUBSCRIBER_SETTLE_S = 0.3  # StartGate: subscriber there this long = matched on its side too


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

    def __init__(self, target_dbfs=AGC_TARGET_DBFS, time_constant_s=3.0,
                 max_gain_db=AGC_MAX_GAIN_DB, sample_rate=SAMPLE_RATE):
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


def _resolve_device(device, kind='input'):
    """Device parameter ('' = default, an index as text, or a name) -> sounddevice device."""
    import sounddevice
    device = str(device).strip()
    if not device:
        return None
    if device.isdigit():
        device = int(device)
    try:
        sounddevice.query_devices(device, kind)
    except ValueError:
        names = ', '.join(repr(d['name']) for d in sounddevice.query_devices()
                          if d[f'max_{kind}_channels'] > 0) or 'none'
        raise GestureError(f'no {kind} device {device!r} (available: {names})') from None
    return device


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
                 agc=False, vad_threshold_db=-40.0, latency_ms=100.0, reconnect_s=1.0,
                 reconnect_max_s=8.0, stall_s=1.0, start_timeout_s=5.0, clock=time.time,
                 stream_class=None):
        """
        Set the capture up; ``start()`` (or the first ``poll()``) opens the device.

        ``stream_class`` replaces sounddevice.InputStream (same constructor and callback), for
        tests that emulate a sound card.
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
        self.mfcc = features.StreamingMFCC()
        self._queue = deque()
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
            return _resolve_device(self.device, 'input')
        except GestureError:
            if self._generation <= 1:
                raise
            sounddevice._terminate()
            sounddevice._initialize()
            return _resolve_device(self.device, 'input')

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
        if self.agc is not None:
            x16 = self.agc.process(x16, speech)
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


# -- audio known ahead ---------------------------------------------------------------------------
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

    The MFCC is computed once (offline, loudness-normalised: the same rows ``load_audio`` +
    ``features.mfcc`` give). With ``start(t)``, audio time 0 is clock time t and the audio
    clock runs at ``rate`` times the node clock: ``audio_clock(now) = t + (now - t) * rate``.
    Row k has stamp ``t + c_k / 16000``; ``due(now)`` returns the rows whose stamp is at most
    ``audio_clock(now) + lead_s`` that were not returned before, as blocks of at most
    ``max_block`` rows. With ``loop`` the source repeats every ``period`` seconds: c_K / 16000
    for K rows (the audio padded with silence to where its next row would be centred), so row
    spacing stays 1/15 s across the seam.
    """

    def __init__(self, audio, rate=1.0, loop=False, lead_s=0.5, max_block=15):
        """Compute the features of 16 kHz mono ``audio``."""
        audio = np.asarray(audio, np.float32).reshape(-1)
        if audio.size == 0:
            raise GestureError('audio source: no samples')
        if not 0.05 <= rate <= 20.0:
            raise GestureError(f'rate must be in [0.05, 20], got {rate!r}')
        if not 0.0 <= lead_s <= 60.0:
            raise GestureError(f'lead_s must be in [0, 60] s, got {lead_s!r}')
        self.audio = audio
        self.rows = features.mfcc(normalize_loudness(audio, SAMPLE_RATE))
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
    so). ``count`` 0 opens at once. The settle time is needed: a publisher counts a subscriber
    of another participant about 70 ms before that subscriber has matched the publisher on its
    side, and data sent in between is dropped there (measured with Fast DDS on loopback: without
    it a subscriber 0.3 s late got nothing in 6 of 10 runs; with 0.2 s it got every block in
    10 of 10).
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


class AudioOutput:
    """
    Play a feed's audio through sounddevice, sample 0 leaving the sound card at the start time.

    The output stream runs at 16 kHz x ``rate`` (faster playback = higher pitch, as a bag
    played fast). PortAudio's outputBufferDacTime, mapped onto ``clock`` at the first
    callback, places the first sample; after that the stream plays contiguously and
    ``drift_s`` reports how far the sound card has drifted from the clock; beyond ``resync_s``
    (an underrun, a suspended device) playback jumps back onto the clock. The suggested output
    latency (200 ms: at 100 ms the ALSA PulseAudio plugin underran on a loaded machine) costs
    no sync, since the DAC time includes it; audio due before the stream could play it is
    skipped, so the start delay should exceed it. ``start()`` without a start time opens the
    device (its errors come at once) and plays silence until ``schedule(start_time)``.
    """

    def __init__(self, audio, rate=1.0, loop=False, period_samples=None, device='',
                 clock=time.time, latency_ms=200.0, resync_s=0.1):
        """Hold the 16 kHz ``audio``; ``period_samples`` pads each loop (ScheduledFeed.period)."""
        audio = np.asarray(audio, np.float32).reshape(-1)
        if loop and period_samples:
            audio = np.concatenate([audio, np.zeros(max(0, period_samples - audio.size),
                                                    np.float32)])
        self.audio, self.loop, self.rate = audio, bool(loop), float(rate)
        self.device, self.clock = device, clock
        self.latency, self.resync_s = latency_ms / 1000.0, resync_s
        self.samplerate = int(round(SAMPLE_RATE * self.rate))
        self.stream = None
        self.position = None        # next sample index to play
        self.drift_s = 0.0
        self.underruns = 0
        self.start_time = None      # clock time at which sample 0 plays (None: silence)
        self._offset = None

    def start(self, start_time=None):
        """Open the output stream; sample 0 plays at clock ``start_time`` (see ``schedule``)."""
        import sounddevice
        if start_time is not None:
            self.schedule(start_time)
        try:
            self.stream = sounddevice.OutputStream(
                device=_resolve_device(self.device, 'output'), samplerate=self.samplerate,
                channels=1, dtype='float32', latency=self.latency, callback=self._callback)
            self.stream.start()
        except (sounddevice.PortAudioError, ValueError) as e:
            raise GestureError(f'audio output {self.device or "(default)"}: '
                               f'{str(e).splitlines()[0]}') from None

    def schedule(self, start_time):
        """Make sample 0 play at clock ``start_time``."""
        self.position = None
        self.start_time = float(start_time)

    def _expected(self, dac_clock):
        return int(round((dac_clock - self.start_time) * self.samplerate))

    def _callback(self, outdata, frames, time_info, status):
        if status.output_underflow:
            self.underruns += 1
        if self._offset is None:
            self._offset = self.clock() - time_info.currentTime
        if self.start_time is None:
            outdata.fill(0.0)
            return
        dac = time_info.outputBufferDacTime or time_info.currentTime
        expected = self._expected(dac + self._offset)
        if self.position is None:
            self.position = expected
        self.drift_s = (self.position - expected) / self.samplerate
        if abs(self.drift_s) > self.resync_s:
            self.position = expected
        outdata[:, 0] = self._samples(self.position, frames)
        self.position += frames

    def _samples(self, start, frames):
        idx = np.arange(start, start + frames)
        valid = idx >= 0
        if self.loop:
            idx = idx % self.audio.size
        else:
            valid &= idx < self.audio.size
        out = np.zeros(frames, np.float32)
        out[valid] = self.audio[idx[valid]]
        return out

    @property
    def done(self):
        """Return True once a non-looping output has played everything."""
        return not self.loop and self.position is not None and self.position >= self.audio.size

    def close(self):
        """Stop playing."""
        stream, self.stream = self.stream, None
        if stream is not None:
            try:
                stream.abort()
                stream.close()
            except Exception:  # a vanished device may refuse even to close
                pass
