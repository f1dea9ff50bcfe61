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

"""Playback of scheduled audio through sounddevice, in step with the audio clock."""

import time

import numpy as np

from gesture_node.audio import features
from gesture_node.audio.devices import resolve_device
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE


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
                device=resolve_device(self.device, 'output'), samplerate=self.samplerate,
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
