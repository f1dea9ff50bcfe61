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
Audio in: load any speech file as loudness-normalised mono float32 at 16 kHz.

``load_audio`` reads WAV/FLAC/OGG/MP3 (and the other libsndfile formats) with soundfile and
falls back to ffmpeg, when it is on PATH, for anything else (m4a, opus, video files...).
Channels are averaged, the rate is converted with a polyphase filter (``resample``) and the
level is set by ``normalize_loudness``. Every way a file can be unusable (missing, empty,
truncated, not audio, NaN samples) is a GestureError naming the file.
"""

from math import gcd
import os
import shutil
import struct
import subprocess

import numpy as np
from scipy.signal import resample_poly
import soundfile

from gesture_node.errors import GestureError

DEFAULT_RATE = 16000
LOUDNESS_BLOCK_S = 0.05     # 50 ms blocks for the active-speech RMS
ACTIVE_BLOCK_DBFS = -50.0   # a block louder than this counts as active
MAX_GAIN_DB = 40.0          # never amplify by more than this (noise floor of quiet recordings)
TARGET_DBFS = -20.0         # the loudness every input is brought to, offline and live (AGC)


def load_audio(path, target_rate=DEFAULT_RATE, normalize=True):
    """
    Read an audio file; return (mono float32 samples at ``target_rate``, ``target_rate``).

    With ``normalize`` the active-speech level is set to -20 dBFS (see ``normalize_loudness``).
    """
    path = os.fspath(path)
    if int(target_rate) != target_rate or target_rate <= 0:
        raise GestureError(f'target_rate must be a positive integer, got {target_rate!r}')
    target_rate = int(target_rate)
    if not os.path.exists(path):
        raise GestureError(f'{path}: no such file')
    if os.path.isdir(path):
        raise GestureError(f'{path}: is a directory, expected an audio file')
    if os.path.getsize(path) == 0:
        raise GestureError(f'{path}: empty file')
    try:
        sound = soundfile.SoundFile(path)
    except soundfile.LibsndfileError as e:
        reason = e.error_string.rstrip('.')
        if shutil.which('ffmpeg') is None:
            raise GestureError(f'{path}: not a readable audio file ({reason}; '
                               f'install ffmpeg for more formats)') from None
        x, rate = _read_ffmpeg(path, target_rate, reason)
    else:
        x, rate = _read_soundfile(path, sound)
    if x.size == 0:
        raise GestureError(f'{path}: contains no audio samples')
    bad = int(np.count_nonzero(~np.isfinite(x)))
    if bad:
        raise GestureError(f'{path}: {bad} of {x.size} samples are NaN or inf')
    x = resample(x, rate, target_rate)
    if normalize:
        x = normalize_loudness(x, target_rate)
    return x.astype(np.float32, copy=False), target_rate


def _read_soundfile(path, sound):
    """Decode an opened soundfile.SoundFile; return mono float32 and the file's rate."""
    with sound as f:
        declared = f.frames
        rate = f.samplerate
        try:
            data = f.read(dtype='float32', always_2d=True)
        except soundfile.LibsndfileError as e:
            reason = e.error_string.rstrip('.')
            raise GestureError(f'{path}: corrupt or truncated audio ({reason})') from None
    if len(data) < declared:
        raise GestureError(f'{path}: truncated file ({len(data)} of {declared} frames decodable)')
    _check_riff_size(path)
    return data.mean(axis=1, dtype=np.float64).astype(np.float32), rate


def _check_riff_size(path):
    """
    Raise GestureError if a WAV's data chunk is shorter than its header says.

    libsndfile silently shortens such files; a cut-off recording should be noticed instead.
    Sizes 0 and 0xFFFFFFFF are the placeholders streaming writers leave, and are accepted.
    """
    with open(path, 'rb') as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b'RIFF' or head[8:12] != b'WAVE':
            return
        size = os.path.getsize(path)
        while True:
            chunk = f.read(8)
            if len(chunk) < 8:
                return
            cid, length = chunk[:4], struct.unpack('<I', chunk[4:])[0]
            if cid == b'data':
                available = size - f.tell()
                if length not in (0, 0xFFFFFFFF) and available < length:
                    raise GestureError(f'{path}: truncated WAV (header declares {length} bytes of '
                                       f'audio, file holds {available})')
                return
            f.seek(length + (length & 1), os.SEEK_CUR)


def _read_ffmpeg(path, rate, sf_reason):
    """Decode with ffmpeg straight to mono float32 at ``rate``."""
    cmd = ['ffmpeg', '-nostdin', '-v', 'error', '-xerror', '-i', path,
           '-f', 'f32le', '-ac', '1', '-ar', str(rate), '-']
    try:
        proc = subprocess.run(cmd, capture_output=True, check=False)
    except OSError as e:
        raise GestureError(f'{path}: could not run ffmpeg ({e})') from None
    if proc.returncode != 0:
        err = proc.stderr.decode(errors='replace').strip().splitlines()
        why = err[-1].replace(path + ': ', '') if err else f'exit code {proc.returncode}'
        raise GestureError(f'{path}: not a readable audio file ({sf_reason}; ffmpeg: {why})')
    usable = len(proc.stdout) // 4 * 4
    return np.frombuffer(proc.stdout[:usable], dtype='<f4').astype(np.float32), rate


def resample(x, rate_in, rate_out):
    """
    Convert mono ``x`` from ``rate_in`` to ``rate_out`` Hz (polyphase, scipy resample_poly).

    The output has ceil(len(x) * rate_out / rate_in) samples.
    """
    x = np.asarray(x, dtype=np.float32)
    rate_in, rate_out = int(rate_in), int(rate_out)
    if rate_in <= 0 or rate_out <= 0:
        raise GestureError(f'sample rates must be positive, got {rate_in} -> {rate_out}')
    if rate_in == rate_out or x.size == 0:
        return x
    g = gcd(rate_in, rate_out)
    return resample_poly(x, rate_out // g, rate_in // g).astype(np.float32)


def normalize_loudness(x, rate, target_dbfs=TARGET_DBFS, peak_limit=1.0):
    """
    Scale ``x`` so that its active-speech RMS is ``target_dbfs``; return float32.

    The signal is cut into 50 ms blocks; blocks with an RMS above -50 dBFS are "active" and
    the gain makes the RMS over all active samples equal ``target_dbfs``, so pauses do not
    pull the level down. If no block is active (silence, near-silence) ``x`` is returned
    unchanged. The gain is clipped to at most +40 dB (attenuation is unlimited). If the
    result would exceed ``peak_limit`` in magnitude, the whole signal is scaled down so its
    peak equals ``peak_limit`` (no clipping distortion; the level then ends below target).
    """
    x = np.asarray(x, dtype=np.float32)
    if x.size == 0:
        return x
    block = max(1, int(round(LOUDNESS_BLOCK_S * rate)))
    x64 = x.astype(np.float64)
    n_blocks = -(-x64.size // block)
    padded = np.zeros(n_blocks * block)
    padded[:x64.size] = x64
    energy = (padded.reshape(n_blocks, block) ** 2).sum(axis=1)
    lengths = np.full(n_blocks, block)
    lengths[-1] = x64.size - block * (n_blocks - 1)
    block_rms = np.sqrt(energy / lengths)
    active = block_rms > 10.0 ** (ACTIVE_BLOCK_DBFS / 20.0)
    if not active.any():
        return x
    rms = np.sqrt(energy[active].sum() / lengths[active].sum())
    gain = min(10.0 ** (target_dbfs / 20.0) / rms, 10.0 ** (MAX_GAIN_DB / 20.0))
    y = x64 * gain
    peak = np.abs(y).max()
    if peak > peak_limit:
        y *= peak_limit / peak
    return y.astype(np.float32)


def write_wav(path, x, rate, subtype='PCM_16'):
    """
    Write ``x`` ((n,) mono or (n, channels), floats in [-1, 1]) as a WAV file.

    ``subtype`` is a soundfile subtype: 'PCM_16' (default), 'PCM_24', 'FLOAT', ...
    PCM output is clipped to [-1, 1]; non-finite samples are refused.
    """
    x = np.asarray(x, dtype=np.float32)
    if x.ndim not in (1, 2):
        raise GestureError(f'write_wav: expected (n,) or (n, channels) samples, got {x.shape}')
    if not np.all(np.isfinite(x)):
        raise GestureError(f'{path}: refusing to write NaN or inf samples')
    if subtype.startswith('PCM'):
        x = np.clip(x, -1.0, 1.0)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    soundfile.write(path, x, int(rate), subtype=subtype, format='WAV')
