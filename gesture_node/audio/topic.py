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
Live audio from a ROS topic -> (MFCC rows, audio time of the first row), as the microphone.

The audio comes as audio_common_msgs byte chunks (``AudioData``, or ``AudioDataStamped`` with
the capture time of each chunk) whose format an ``AudioInfo`` gives, as audio_common's
``audio_capture`` sends them: ``coding_format`` ``wave`` (raw PCM: ``sample_format`` S16LE by
default, interleaved ``channels``, ``sample_rate`` Hz, no WAV header) or ``mp3`` (an MPEG audio
stream, lamemp3enc). ``TopicAudio`` decodes them (``PcmDecoder``; ``Mp3Decoder``: an ffmpeg
child process, since a stream has no file for libsndfile to seek in), downmixes to mono and
feeds the microphone's path: gain -> ``StreamingResampler`` to 16 kHz ->
``VoiceActivityDetector`` -> ``StreamingMFCC``.

An utterance (a segment) starts with the first chunk after silence on the topic. Its audio
time t0 is the first chunk's header stamp (stamped audio) or its arrival time (plain audio,
the latest its capture can have started). Row k of a segment is stamped t0 + c_k / 16000
(features.frame_centres), so nothing but the sample count moves the stamps: no frame is lost
or repeated however the chunks are cut. The segment ends (resampler and MFCC flushed, as
offline) when no chunk arrives for ``gap_s``, when a stamp is more than ``gap_s`` away from
where the samples so far put it, or when the format changes.
"""

from dataclasses import dataclass
import queue
import shutil
import subprocess
import threading

import numpy as np

from gesture_node.audio import features
from gesture_node.audio import front_end as front_end_mod
from gesture_node.audio.dsp import db_to_gain
from gesture_node.audio.dsp import StreamingResampler
from gesture_node.audio.dsp import VoiceActivityDetector
from gesture_node.errors import GestureError

SAMPLE_RATE = features.SAMPLE_RATE
# PCM sample formats (GStreamer names, as AudioInfo.sample_format) -> numpy dtype, full scale
PCM_FORMATS = {
    'S16LE': ('<i2', 32768.0), 'S16BE': ('>i2', 32768.0),
    'S32LE': ('<i4', 2147483648.0), 'S32BE': ('>i4', 2147483648.0),
    'F32LE': ('<f4', 1.0), 'F32BE': ('>f4', 1.0),
    'S8': ('i1', 128.0), 'U8': ('u1', 128.0),
}
CODINGS = ('wave', 'mp3')
RATES = (8000, 192000)
MAX_CHANNELS = 32
DEFAULT_GAP_S = 0.5      # no audio this long ends a segment: its MFCC is flushed
FLUSH_TIMEOUT_S = 10.0   # ffmpeg's last samples after the end of its input


def supported():
    """Return the one-line list of what the topic input decodes."""
    return (f'coding_format wave ({", ".join(PCM_FORMATS)}) or mp3, 1..{MAX_CHANNELS} channels, '
            f'{RATES[0]}..{RATES[1]} Hz')


@dataclass(frozen=True)
class AudioFormat:
    """What AudioInfo says about the chunks: coding, PCM sample format, channels, rate."""

    coding_format: str
    sample_format: str
    channels: int
    sample_rate: int

    @classmethod
    def checked(cls, coding_format, sample_format, channels, sample_rate):
        """Return the format (coding lower-cased, sample format upper-cased) or GestureError."""
        coding = str(coding_format).strip().lower()
        sample = str(sample_format).strip().upper()
        fmt = cls(coding, sample, int(channels), int(sample_rate))
        problem = None
        if coding not in CODINGS:
            problem = f'coding_format {coding_format!r}'
        elif coding == 'wave' and sample not in PCM_FORMATS:
            problem = f'sample_format {sample_format!r}'
        elif not 1 <= fmt.channels <= MAX_CHANNELS:
            problem = f'{channels} channels'
        elif not RATES[0] <= fmt.sample_rate <= RATES[1]:
            problem = f'sample_rate {sample_rate} Hz'
        if problem:
            raise GestureError(f'unsupported audio: {problem} (supported: {supported()})')
        return fmt

    def describe(self):
        """Return e.g. 'wave S16LE 1 ch 16000 Hz'."""
        sample = f' {self.sample_format}' if self.coding_format == 'wave' else ''
        return f'{self.coding_format}{sample} {self.channels} ch {self.sample_rate} Hz'


class PcmDecoder:
    """Raw interleaved PCM bytes -> mono float32; keeps a sample split across chunks."""

    def __init__(self, fmt):
        """Decode ``fmt`` (an AudioFormat with coding_format wave)."""
        dtype, self.scale = PCM_FORMATS[fmt.sample_format]
        self.dtype = np.dtype(dtype)
        self.channels = fmt.channels
        self.offset = 128.0 if fmt.sample_format == 'U8' else 0.0
        self._rest = b''

    def push(self, data):
        """Add bytes; return the complete frames, averaged to mono."""
        data = self._rest + bytes(data)
        frame = self.dtype.itemsize * self.channels
        usable = len(data) - len(data) % frame
        self._rest = data[usable:]
        x = np.frombuffer(data[:usable], self.dtype).astype(np.float32)
        x = (x - self.offset) / self.scale
        return x.reshape(-1, self.channels).mean(axis=1, dtype=np.float64).astype(np.float32)

    def take(self):
        """Return nothing: push returns every sample at once."""
        return np.zeros(0, np.float32)

    def flush(self):
        """End the stream (a partial frame is dropped)."""
        self._rest = b''
        return np.zeros(0, np.float32)

    def close(self):
        """Nothing to release."""


class Mp3Decoder:
    """An MP3 byte stream -> mono float32 at its rate, decoded by an ffmpeg child process."""

    def __init__(self, fmt):
        """Start ffmpeg for ``fmt`` (an AudioFormat with coding_format mp3)."""
        ffmpeg = shutil.which('ffmpeg')
        if ffmpeg is None:
            raise GestureError('mp3 audio needs ffmpeg (apt-get install ffmpeg)')
        self.rate = fmt.sample_rate
        self._proc = subprocess.Popen(
            [ffmpeg, '-hide_banner', '-loglevel', 'error', '-probesize', '32',
             '-analyzeduration', '0', '-fflags', 'nobuffer', '-f', 'mp3', '-i', 'pipe:0',
             '-ac', '1', '-ar', str(self.rate), '-f', 'f32le', '-flush_packets', '1', 'pipe:1'],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self._decoded = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True, name='mp3-decoder')
        self._reader.start()
        self._rest = b''

    def _read(self):
        while True:
            chunk = self._proc.stdout.read1(65536)
            if not chunk:
                self._decoded.put(None)
                return
            self._decoded.put(chunk)

    def _take(self, wait=False):
        """Return the samples decoded so far (``wait``: until ffmpeg ends) and whether it did."""
        parts, ended = [self._rest], False
        while True:
            try:
                chunk = (self._decoded.get(timeout=FLUSH_TIMEOUT_S) if wait
                         else self._decoded.get_nowait())
            except queue.Empty:
                break
            if chunk is None:
                ended = True
                break
            parts.append(chunk)
        data = b''.join(parts)
        usable = len(data) - len(data) % 4
        self._rest = data[usable:]
        return np.frombuffer(data[:usable], '<f4').copy(), ended

    def push(self, data):
        """Send bytes to the decoder; return the samples it has decoded so far."""
        try:
            self._proc.stdin.write(bytes(data))
            self._proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise GestureError('the mp3 decoder (ffmpeg) stopped: not an MP3 stream?') from None
        return self._take()[0]

    def take(self):
        """Return the samples decoded since the last push or take."""
        return self._take()[0]

    def flush(self):
        """End the stream: return the rest of the decoded samples."""
        try:
            self._proc.stdin.close()
        except BrokenPipeError:
            pass
        samples, _ = self._take(wait=True)
        self.close()
        return samples

    def close(self):
        """Stop ffmpeg."""
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()


def decoder(fmt):
    """Return the decoder of ``fmt``."""
    return Mp3Decoder(fmt) if fmt.coding_format == 'mp3' else PcmDecoder(fmt)


class TopicAudio:
    """
    Audio chunks of one topic -> [(MFCC rows (k, 28), audio time of the first row)].

    ``push`` a chunk with its arrival time (and its stamp, for AudioDataStamped); ``poll``
    regularly, which ends a segment after ``gap_s`` without audio.
    """

    def __init__(self, gain_db=0.0, vad_threshold_db=-40.0, gap_s=DEFAULT_GAP_S,
                 deltas='centered', front_end=None):
        """
        Set gain (dB), VAD threshold (dBFS), segment-ending silence and MFCC ``deltas``.

        ``front_end`` (a :class:`front_end.FrontEnd`) replaces ``deltas`` where the rows should
        carry more than the MFCC (a live model that reads the live prosody channels).
        """
        self.gain = db_to_gain(gain_db)
        self.vad = VoiceActivityDetector(vad_threshold_db)
        self.gap_s = float(gap_s)
        self.mfcc = (front_end or front_end_mod.FrontEnd(deltas)).streaming()
        self.format = None
        self._decoder = None
        self._resampler = None
        self._t0 = None              # audio time of sample 0 of the segment
        self._samples = 0            # source-rate samples of the segment so far
        self._last_arrival = None
        self.frames_out = 0
        self.segments = 0
        self.chunks = 0

    def set_format(self, fmt):
        """Use AudioFormat ``fmt`` from now on; return the rows of a segment it ends."""
        if fmt == self.format:
            return []
        out = self.end_segment()
        if self._decoder is not None:
            self._decoder.close()
        self.format = fmt
        self._decoder = decoder(fmt)
        self._resampler = StreamingResampler(fmt.sample_rate, SAMPLE_RATE)
        return out

    def push(self, data, arrival, stamp=None):
        """Add one chunk (bytes) that arrived at ``arrival``; return the finished rows."""
        if self.format is None:
            raise GestureError('audio arrived before its format is known')
        out = []
        if self._t0 is not None:
            expected = self._t0 + self._samples / self.format.sample_rate
            late = arrival - self._last_arrival > self.gap_s
            if late or (stamp is not None and abs(stamp - expected) > self.gap_s):
                out += self.end_segment()
        if self._t0 is None:
            self._t0 = arrival if stamp is None else stamp
            self.segments += 1
        self._last_arrival = arrival
        self.chunks += 1
        x = self._decoder.push(data)
        return out + self._process(x)

    def poll(self, now):
        """Return the rows of audio decoded since (mp3), and end the segment after gap_s."""
        if self._t0 is None:
            return []
        out = self._process(self._decoder.take())
        if now - self._last_arrival > self.gap_s:
            out += self.end_segment()
        return out

    def _process(self, x, flush=False):
        self._samples += x.size
        x16 = self._resampler.push(x * np.float32(self.gain))
        if flush:
            x16 = np.concatenate([x16, self._resampler.flush()])
        self.vad.push(x16)
        rows = self.mfcc.push(x16)
        out = [self._stamped(rows)] if len(rows) else []
        if flush:
            start = self.mfcc.frames_emitted
            rows = self.mfcc.flush()
            if len(rows):
                out.append((rows, self._t0 + features.frame_centres(start + 1, start)[0]
                            / SAMPLE_RATE))
        self.frames_out += sum(len(r) for r, _ in out)
        return out

    def _stamped(self, rows):
        first = self.mfcc.frames_emitted - len(rows)
        return rows, self._t0 + features.frame_centres(first + 1, first)[0] / SAMPLE_RATE

    def end_segment(self):
        """Flush the decoder, resampler and MFCC of the segment; return its last rows."""
        if self._t0 is None:
            return []
        out = self._process(self._decoder.flush(), flush=True)
        if self.format.coding_format == 'mp3':       # a fresh decoder for the next stream
            self._decoder = decoder(self.format)
        self._t0, self._samples = None, 0
        return out

    def close(self):
        """Stop the decoder."""
        if self._decoder is not None:
            self._decoder.close()
