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
Rosbag2 audio without a ROS install: read and write audio_common topics with ``rosbags``.

The message types are those of ros-drivers/audio_common (Humble/Jazzy), registered from their
text definitions:

* ``audio_common_msgs/msg/AudioData``: ``uint8[] data`` (stamp = the bag's receive time),
* ``audio_common_msgs/msg/AudioDataStamped``: ``std_msgs/Header header``, ``AudioData audio``
  (stamp = header.stamp; the receive time where the header was left at zero),
* ``audio_common_msgs/msg/AudioInfo``: channels, sample_rate, sample_format (``S16LE`` ...),
  bitrate, coding_format (``wave`` = raw interleaved PCM, or ``mp3``).

The format comes from the bag's AudioInfo topic where it has one; arguments fill in what it
lacks (a conflict between the two is an error, not a guess). Without either, chunks are read
as mono S16LE wave and the sample rate must be given. mp3 chunks are concatenated and decoded
as one stream (soundfile, ffmpeg as fallback).

Gaps: chunk i is expected at ``t_first + samples_so_far / rate``. When its stamp is later than
that (lost messages, a paused recorder) by more than half its own duration for header stamps,
or more than its whole duration for AudioData's receive times (which jitter), the gap is filled
with silence so the audio stays on its stamps, and counted in ``BagAudio.gaps``. Smaller
differences are jitter and ignored.

PCM conversion: integer samples are divided by 2^(bits-1) (what soundfile does reading a WAV),
and ``write_audio_bag`` quantises with the inverse (round(x * 2^(bits-1)), clipped), so audio
read from a PCM WAV goes into a bag and comes back bit-identical.
"""

from dataclasses import dataclass
import functools
import io
import os
import pathlib
import shutil
import subprocess

import numpy as np
import soundfile

from gesture_node.errors import GestureError

AUDIO_DATA = 'audio_common_msgs/msg/AudioData'
AUDIO_DATA_STAMPED = 'audio_common_msgs/msg/AudioDataStamped'
AUDIO_INFO = 'audio_common_msgs/msg/AudioInfo'
AUDIO_TYPES = (AUDIO_DATA, AUDIO_DATA_STAMPED)
MSG_DEFINITIONS = {
    AUDIO_DATA: 'uint8[] data\n',
    AUDIO_DATA_STAMPED: 'std_msgs/Header header\naudio_common_msgs/AudioData audio\n',
    AUDIO_INFO: ('uint8 channels\nuint32 sample_rate\nstring sample_format\nuint32 bitrate\n'
                 'string coding_format\n'),
}
STORAGES = ('mcap', 'sqlite3')
STAMPED_TOLERANCE = 0.5     # header stamps (the audio clock): a gap is > half a chunk late
RECEIVED_TOLERANCE = 1.0    # receive times jitter: a gap is > a whole chunk late
CODINGS = ('wave', 'mp3')
# sample_format -> (numpy dtype of one sample, full scale); S24 is unpacked by hand.
SAMPLE_FORMATS = {
    'U8': ('u1', 128.0), 'S8': ('i1', 128.0),
    'S16LE': ('<i2', 32768.0), 'S16BE': ('>i2', 32768.0),
    'S24LE': ('S24LE', 8388608.0), 'S24BE': ('S24BE', 8388608.0),
    'S32LE': ('<i4', 2147483648.0), 'S32BE': ('>i4', 2147483648.0),
    'F32LE': ('<f4', 1.0), 'F32BE': ('>f4', 1.0), 'F64LE': ('<f8', 1.0), 'F64BE': ('>f8', 1.0),
}


@functools.lru_cache(maxsize=1)
def typestore():
    """Return a rosbags Typestore (ROS 2 Jazzy types) with the audio_common types registered."""
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in MSG_DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@dataclass
class AudioFormat:
    """How a bag's audio chunks are coded."""

    sample_rate: int
    channels: int = 1
    sample_format: str = 'S16LE'
    coding: str = 'wave'
    bitrate: int = 0

    @property
    def frame_bytes(self):
        """Bytes of one interleaved frame (all channels) of wave-coded audio."""
        return self.channels * _sample_bytes(self.sample_format)


@dataclass
class BagAudio:
    """The audio of one bag topic, decoded: mono float32 at ``sample_rate``."""

    audio: np.ndarray
    sample_rate: int
    audio_format: AudioFormat
    format_source: str      # 'AudioInfo on /topic' or 'parameters'
    topic: str
    msgtype: str
    messages: int
    start_time: float       # stamp of the first chunk, seconds
    gaps: int               # gaps filled with silence
    gap_seconds: float      # total silence inserted

    @property
    def duration(self):
        """Return the length in seconds."""
        return self.audio.size / self.sample_rate

    def describe(self):
        """Return one line about the bag audio (for logs and diagnostics)."""
        f = self.audio_format
        return (f'{self.topic} ({self.msgtype.rsplit("/", 1)[-1]}, {self.messages} messages, '
                f'{f.coding} {f.sample_format} {f.channels} ch {f.sample_rate} Hz from '
                f'{self.format_source}): {self.duration:.2f} s, {self.gaps} gaps '
                f'({self.gap_seconds:.2f} s of silence filled)')


def _sample_bytes(sample_format):
    dtype = SAMPLE_FORMATS[sample_format][0]
    return 3 if dtype.startswith('S24') else np.dtype(dtype).itemsize


def _check_sample_format(sample_format):
    name = str(sample_format).upper()
    if name not in SAMPLE_FORMATS:
        raise GestureError(f'unsupported sample_format {sample_format!r}; expected one of '
                           f'{", ".join(SAMPLE_FORMATS)}')
    return name


def _check_coding(coding):
    name = str(coding).lower()
    if name == 'wav':
        name = 'wave'
    if name not in CODINGS:
        raise GestureError(f'unsupported coding_format {coding!r}; expected wave or mp3')
    return name


def pcm_to_float(data, sample_format, channels):
    """Interleaved PCM bytes -> (frames, channels) float32 in [-1, 1]."""
    dtype, scale = SAMPLE_FORMATS[sample_format]
    if dtype.startswith('S24'):
        b = np.frombuffer(data, np.uint8).reshape(-1, 3).astype(np.int32)
        if dtype == 'S24BE':
            b = b[:, ::-1]
        values = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        values = np.where(values >= 1 << 23, values - (1 << 24), values)
    else:
        values = np.frombuffer(data, np.dtype(dtype))
    if sample_format == 'U8':
        x = (values.astype(np.float32) - 128.0) / scale
    else:
        x = (values / scale).astype(np.float32)
    return x.reshape(-1, channels)


def float_to_pcm(x, sample_format):
    """Float samples (any shape, interleave first) -> PCM bytes; the inverse of pcm_to_float."""
    dtype, scale = SAMPLE_FORMATS[sample_format]
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if dtype[1] == 'f':
        return x.astype(dtype).tobytes()
    ints = np.clip(np.round(x * scale), -scale, scale - 1).astype(np.int64)
    if sample_format == 'U8':
        return (ints + 128).astype(np.uint8).tobytes()
    if dtype.startswith('S24'):
        ints &= 0xFFFFFF
        b = np.stack([ints & 0xFF, (ints >> 8) & 0xFF, ints >> 16], axis=1).astype(np.uint8)
        return (b[:, ::-1] if dtype == 'S24BE' else b).tobytes()
    return ints.astype(dtype).tobytes()


def decode_mp3(data, what='mp3 audio'):
    """Decode mp3 bytes; return ((frames, channels) float32, sample rate)."""
    try:
        return soundfile.read(io.BytesIO(data), dtype='float32', always_2d=True)
    except (soundfile.LibsndfileError, RuntimeError) as e:
        reason = getattr(e, 'error_string', str(e))
    if shutil.which('ffmpeg') is None:
        raise GestureError(f'{what}: cannot decode mp3 ({reason}; install ffmpeg)')
    proc = subprocess.run(['ffmpeg', '-nostdin', '-v', 'error', '-f', 'mp3', '-i', 'pipe:0',
                           '-f', 'wav', '-acodec', 'pcm_f32le', '-'],
                          input=data, capture_output=True, check=False)
    try:
        return soundfile.read(io.BytesIO(proc.stdout), dtype='float32', always_2d=True)
    except soundfile.LibsndfileError:
        raise GestureError(f'{what}: cannot decode mp3 ({reason}; ffmpeg failed too)') from None


def _bag_folder(path):
    """Return the rosbag2 folder of ``path`` (itself, or the folder of its .mcap/.db3)."""
    p = pathlib.Path(os.fspath(path))
    if not p.exists():
        raise GestureError(f'{p}: no such bag')
    if p.is_file() and (p.parent / 'metadata.yaml').is_file():
        p = p.parent
    if not (p.is_dir() and (p / 'metadata.yaml').is_file()):
        raise GestureError(f'{p}: not a rosbag2 bag (a folder with metadata.yaml)')
    return p


def _choose_topic(connections, topic, path):
    audio = {c.topic: c for c in connections if c.msgtype in AUDIO_TYPES}
    if topic:
        if topic not in audio:
            found = ', '.join(f'{c.topic} ({c.msgtype})' for c in connections) or 'no topics'
            raise GestureError(f'{path}: no audio_common AudioData/AudioDataStamped topic '
                               f'{topic!r} (the bag has {found})')
        return audio[topic]
    if not audio:
        found = ', '.join(f'{c.topic} ({c.msgtype})' for c in connections) or 'no topics'
        raise GestureError(f'{path}: no audio_common AudioData/AudioDataStamped topic '
                           f'(the bag has {found})')
    if len(audio) == 1:
        return next(iter(audio.values()))
    stamped = [c for c in audio.values() if c.msgtype == AUDIO_DATA_STAMPED]
    if len(stamped) == 1 and len(audio) == 2:   # audio_capture records both of one stream
        return stamped[0]
    raise GestureError(f'{path}: several audio topics ({", ".join(sorted(audio))}); '
                       f'choose one (bag_topic)')


def _choose_info(connections, audio_topic):
    infos = [c for c in connections if c.msgtype == AUDIO_INFO]
    if len(infos) <= 1:
        return infos[0] if infos else None
    namespace = audio_topic.rsplit('/', 1)[0]
    near = [c for c in infos if c.topic.rsplit('/', 1)[0] == namespace]
    return near[0] if len(near) == 1 else None


def _resolve_format(info, info_topic, sample_rate, channels, sample_format, coding, path):
    """Merge the AudioInfo message (if any) with the explicit arguments (None = not given)."""
    given = {'sample_rate': sample_rate, 'channels': channels,
             'sample_format': _check_sample_format(sample_format) if sample_format else None,
             'coding': _check_coding(coding) if coding else None}
    if info is not None:
        from_info = {'sample_rate': int(info.sample_rate), 'channels': int(info.channels),
                     'sample_format': _check_sample_format(info.sample_format or 'S16LE'),
                     'coding': _check_coding(info.coding_format or 'wave')}
        for key, value in given.items():
            if value is not None and value != from_info[key]:
                raise GestureError(f'{path}: {key} {value!r} contradicts the bag AudioInfo on '
                                   f'{info_topic} ({from_info[key]!r})')
        fmt = AudioFormat(bitrate=int(info.bitrate), **from_info)
        source = f'AudioInfo on {info_topic}'
    else:
        fmt = AudioFormat(sample_rate=given['sample_rate'] or 0, channels=given['channels'] or 1,
                          sample_format=given['sample_format'] or 'S16LE',
                          coding=given['coding'] or 'wave')
        source = 'parameters'
    if fmt.coding == 'wave' and not fmt.sample_rate > 0:
        raise GestureError(f'{path}: no AudioInfo topic in the bag; give the sample rate '
                           f'(and channels, sample_format if not 1 x S16LE)')
    if not 1 <= fmt.channels <= 64:
        raise GestureError(f'{path}: channels must be 1..64, got {fmt.channels}')
    return fmt, source


def _read_messages(path, topic, sample_rate, channels, sample_format, coding):
    """Return (connection, info message or None, info topic, [(stamp_s, bytes)])."""
    from rosbags.rosbag2 import Reader
    folder = _bag_folder(path)
    store = typestore()
    try:
        with Reader(folder) as reader:
            audio = _choose_topic(reader.connections, topic, folder)
            info_conn = _choose_info(reader.connections, audio.topic)
            info = None
            if info_conn is not None:
                for _, _, raw in reader.messages(connections=[info_conn]):
                    info = store.deserialize_cdr(raw, AUDIO_INFO)
                    break
            chunks = []
            for _, timestamp, raw in reader.messages(connections=[audio]):
                msg = store.deserialize_cdr(raw, audio.msgtype)
                stamp = timestamp * 1e-9
                if audio.msgtype == AUDIO_DATA_STAMPED:
                    s = msg.header.stamp
                    if s.sec or s.nanosec:
                        stamp = s.sec + s.nanosec * 1e-9
                    msg = msg.audio
                chunks.append((stamp, np.asarray(msg.data, np.uint8).tobytes()))
    except GestureError:
        raise
    except Exception as e:  # rosbags, sqlite3 and mcap raise many types on a damaged bag
        raise GestureError(f'{folder}: unreadable bag ({type(e).__name__}: {e})') from None
    fmt, source = _resolve_format(info, info_conn.topic if info_conn else None, sample_rate,
                                  channels, sample_format, coding, folder)
    if not chunks:
        raise GestureError(f'{folder}: topic {audio.topic} has no messages')
    return audio, fmt, source, chunks


def _gaps(stamps, durations, rate, tolerance):
    """Silence to insert before each chunk: (count, inserted samples per chunk)."""
    inserted = np.zeros(len(stamps), np.int64)
    expected = stamps[0]
    for i, (stamp, duration) in enumerate(zip(stamps, durations)):
        gap = stamp - expected
        if i and gap > max(tolerance * duration, 1.0 / rate):
            inserted[i] = int(round(gap * rate))
            expected += inserted[i] / rate
        expected += duration
    return int(np.count_nonzero(inserted)), inserted


def read_audio_bag(path, topic=None, sample_rate=None, channels=None, sample_format=None,
                   coding=None):
    """
    Read one audio topic of a rosbag2 bag (MCAP or sqlite3) into mono float32.

    ``topic`` may be omitted when the bag has one audio topic. ``sample_rate``, ``channels``,
    ``sample_format`` and ``coding`` are needed only where the bag has no AudioInfo topic.
    """
    conn, fmt, source, chunks = _read_messages(path, topic, sample_rate, channels,
                                               sample_format, coding)
    stamps = [s for s, _ in chunks]
    sizes = np.array([len(b) for _, b in chunks], np.int64)
    data = b''.join(b for _, b in chunks)
    if fmt.coding == 'mp3':
        samples, rate = decode_mp3(data, f'{path}: {conn.topic}')
        if fmt.sample_rate and rate != fmt.sample_rate:
            raise GestureError(f'{path}: mp3 stream is {rate} Hz, AudioInfo says '
                               f'{fmt.sample_rate} Hz')
        fmt.sample_rate, fmt.channels = rate, samples.shape[1]
        # Samples per byte: from AudioInfo's bit rate when given, else from the decoded
        # length (a decoder that stops early at a lost chunk would then shrink every chunk).
        per_byte = (rate / (fmt.bitrate / 8.0) if fmt.bitrate
                    else len(samples) / max(len(data), 1))
        chunk_samples = sizes * per_byte
    else:
        bad = np.flatnonzero(sizes % fmt.frame_bytes)
        if bad.size:
            raise GestureError(f'{path}: message {int(bad[0])} on {conn.topic} holds '
                               f'{int(sizes[bad[0]])} bytes, not whole {fmt.frame_bytes}-byte '
                               f'frames of {fmt.channels} x {fmt.sample_format} (wrong format?)')
        samples = pcm_to_float(data, fmt.sample_format, fmt.channels)
        rate = fmt.sample_rate
        chunk_samples = sizes // fmt.frame_bytes
    tolerance = STAMPED_TOLERANCE if conn.msgtype == AUDIO_DATA_STAMPED else RECEIVED_TOLERANCE
    count, inserted = _gaps(stamps, chunk_samples / rate, rate, tolerance)
    mono = samples.mean(axis=1, dtype=np.float64).astype(np.float32)
    if count:
        starts = np.round(np.concatenate([[0], np.cumsum(chunk_samples)[:-1]])).astype(np.int64)
        pieces, previous = [], 0
        for i in np.flatnonzero(inserted):
            at = min(int(starts[i]), mono.size)
            pieces += [mono[previous:at], np.zeros(int(inserted[i]), np.float32)]
            previous = at
        mono = np.concatenate(pieces + [mono[previous:]])
    return BagAudio(audio=mono, sample_rate=int(rate), audio_format=fmt, format_source=source,
                    topic=conn.topic, msgtype=conn.msgtype, messages=len(chunks),
                    start_time=stamps[0], gaps=count, gap_seconds=float(inserted.sum()) / rate)


def _encode(audio, rate, fmt, chunk):
    """Split audio into message payloads; return [(offset seconds, bytes)] and the bitrate."""
    frames = audio.reshape(len(audio), -1)
    if fmt.coding == 'wave':
        payloads = [(i / rate, float_to_pcm(frames[i:i + chunk], fmt.sample_format))
                    for i in range(0, len(frames), chunk)]
        return payloads, rate * fmt.frame_bytes * 8
    buffer = io.BytesIO()
    # Constant bit rate: every chunk's duration then follows from its byte count, as the
    # reader assumes (libsndfile's default, variable bit rate, breaks that on pauses).
    soundfile.write(buffer, frames.astype(np.float32), rate, format='MP3',
                    subtype='MPEG_LAYER_III', bitrate_mode='CONSTANT')
    data = buffer.getvalue()
    byte_rate = len(data) / (len(frames) / rate)
    step = max(1, int(round(chunk / rate * byte_rate)))
    payloads = [(i / byte_rate, data[i:i + step]) for i in range(0, len(data), step)]
    return payloads, int(round(byte_rate * 8))


def write_audio_bag(path, audio, rate, storage='mcap', msgtype=AUDIO_DATA_STAMPED, chunk=1024,
                    coding='wave', topic='/audio', info_topic='/audio_info',
                    sample_format='S16LE', start_time=1_700_000_000.0, drop_chunks=()):
    """
    Write ``audio`` ((n,) or (n, channels) floats in [-1, 1]) as an audio_common bag.

    One message per ``chunk`` frames (mp3: the bytes of that much audio), stamped
    ``start_time`` + its audio offset; an AudioInfo message on ``info_topic`` first (None: no
    info topic). ``drop_chunks`` leaves those message indices out (a bag with gaps).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    if storage not in STORAGES:
        raise GestureError(f'storage must be one of {", ".join(STORAGES)}, got {storage!r}')
    if msgtype not in AUDIO_TYPES:
        raise GestureError(f'msgtype must be {AUDIO_DATA} or {AUDIO_DATA_STAMPED}')
    audio = np.asarray(audio, dtype=np.float32)
    if audio.ndim not in (1, 2) or audio.size == 0:
        raise GestureError(f'write_audio_bag: expected (n,) or (n, channels) samples, got '
                           f'{audio.shape}')
    if not np.all(np.isfinite(audio)):
        raise GestureError('write_audio_bag: refusing to write NaN or inf samples')
    if int(chunk) != chunk or chunk < 1:
        raise GestureError(f'write_audio_bag: chunk must be a positive integer, got {chunk!r}')
    channels = 1 if audio.ndim == 1 else audio.shape[1]
    fmt = AudioFormat(int(rate), channels, _check_sample_format(sample_format),
                      _check_coding(coding))
    payloads, fmt.bitrate = _encode(audio, fmt.sample_rate, fmt, int(chunk))
    store = typestore()
    types = store.types
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    try:
        writer = Writer(os.fspath(path), version=9, storage_plugin=plugin)
    except WriterError as e:
        raise GestureError(f'{path}: {e}') from None
    with writer:
        if info_topic:
            conn = writer.add_connection(info_topic, AUDIO_INFO, typestore=store)
            info = types[AUDIO_INFO](channels=channels, sample_rate=fmt.sample_rate,
                                     sample_format=fmt.sample_format, bitrate=fmt.bitrate,
                                     coding_format=fmt.coding)
            writer.write(conn, int(round(start_time * 1e9)),
                         store.serialize_cdr(info, AUDIO_INFO))
        conn = writer.add_connection(topic, msgtype, typestore=store)
        dropped = {int(i) for i in drop_chunks}
        for i, (offset, payload) in enumerate(payloads):
            if i in dropped:
                continue
            ns = int(round((start_time + offset) * 1e9))
            data = types[AUDIO_DATA](data=np.frombuffer(payload, np.uint8))
            if msgtype == AUDIO_DATA_STAMPED:
                stamp = types['builtin_interfaces/msg/Time'](sec=ns // 10**9,
                                                             nanosec=ns % 10**9)
                header = types['std_msgs/msg/Header'](stamp=stamp, frame_id='audio')
                data = types[AUDIO_DATA_STAMPED](header=header, audio=data)
            writer.write(conn, ns, store.serialize_cdr(data, msgtype))
    return fmt
