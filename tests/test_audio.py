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

"""load_audio on real formats and broken files; resampling; loudness normalisation."""

import shutil
import subprocess

import numpy as np
import pytest
import soundfile

from conftest import shared_file
from gesture_node.audio.io import load_audio, normalize_loudness, resample, write_wav
from gesture_node.errors import GestureError

HAS_FFMPEG = shutil.which('ffmpeg') is not None


def _tone(freq, rate, seconds, amp=0.3):
    t = np.arange(int(round(seconds * rate))) / rate
    return (amp * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def _dominant_hz(x, rate):
    spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    return np.argmax(spectrum) * rate / x.size


def _dbfs(x):
    return 20 * np.log10(np.sqrt(np.mean(np.asarray(x, np.float64) ** 2)))


def test_8k_stereo_wav_becomes_16k_mono(tmp_path):
    left, right = _tone(440, 8000, 1.5), _tone(440, 8000, 1.5, amp=0.1)
    path = tmp_path / 'stereo.wav'
    write_wav(path, np.stack([left, right], axis=1), 8000)
    x, rate = load_audio(path, normalize=False)
    assert rate == 16000 and x.dtype == np.float32 and x.shape == (2 * left.size,)
    assert _dominant_hz(x, rate) == pytest.approx(440, abs=2)
    # downmix is the mean of the channels: amplitude (0.3 + 0.1) / 2
    assert np.abs(x[1000:-1000]).max() == pytest.approx(0.2, abs=0.005)


@pytest.mark.parametrize('ext, rate, subtype', [
    ('flac', 44100, 'PCM_16'), ('ogg', 22050, 'VORBIS'), ('mp3', 48000, 'MPEG_LAYER_III'),
    ('wav', 16000, 'FLOAT'),
])
def test_formats_and_rates(tmp_path, ext, rate, subtype):
    tone = _tone(523.25, rate, 2.0)
    path = tmp_path / f'tone.{ext}'
    soundfile.write(path, tone, rate, subtype=subtype)
    x, out_rate = load_audio(path, normalize=False)
    assert out_rate == 16000
    expected = int(np.ceil(tone.size * 16000 / rate))
    tolerance = 0 if ext in ('flac', 'wav') else 0.1 * 16000   # lossy codecs pad/delay
    assert abs(x.size - expected) <= tolerance
    assert _dominant_hz(x, out_rate) == pytest.approx(523.25, abs=2)
    assert np.sqrt(np.mean(x[4000:-4000] ** 2)) == pytest.approx(0.3 / np.sqrt(2), rel=0.05)


@pytest.mark.skipif(not HAS_FFMPEG, reason='ffmpeg not on PATH (apt-get install ffmpeg)')
def test_ffmpeg_fallback_for_formats_libsndfile_cannot_read(tmp_path):
    path = tmp_path / 'tone.m4a'
    subprocess.run(['ffmpeg', '-nostdin', '-v', 'error', '-f', 'lavfi', '-i',
                    'sine=frequency=330:duration=2:sample_rate=22050', '-c:a', 'aac', str(path)],
                   check=True)
    with pytest.raises(soundfile.LibsndfileError):
        soundfile.info(path)
    x, rate = load_audio(path, normalize=False)
    assert rate == 16000 and abs(x.size - 32000) < 1600
    assert _dominant_hz(x, rate) == pytest.approx(330, abs=2)


def test_real_speech_is_normalised_to_minus_20_dbfs():
    x, rate = load_audio(shared_file('speech/lj/LJ001-0001.wav'))
    raw, _ = load_audio(shared_file('speech/lj/LJ001-0001.wav'), normalize=False)
    assert rate == 16000 and x.size == raw.size
    assert np.abs(x).max() <= 1.0
    # the level over the raw file's active 50 ms blocks (RMS > -50 dBFS) is -20 dBFS
    n = x.size // 800 * 800
    raw_blocks = raw[:n].reshape(-1, 800).astype(np.float64)
    active = np.sqrt((raw_blocks ** 2).mean(axis=1)) > 10 ** (-50 / 20)
    assert 0.3 < active.mean() < 1.0                   # the clip has pauses
    level = _dbfs(x[:n].reshape(-1, 800)[active])
    assert level == pytest.approx(-20.0, abs=0.1)
    assert _dbfs(x) < level - 0.1                       # the pauses did not count


def test_one_sample_and_target_rate(tmp_path):
    path = tmp_path / 'one.wav'
    write_wav(path, np.array([0.5]), 8000)
    x, rate = load_audio(path)
    assert rate == 16000 and x.shape == (2,) and np.all(np.isfinite(x))
    write_wav(tmp_path / 'long.wav', _tone(200, 48000, 1.0), 48000)
    y, rate = load_audio(tmp_path / 'long.wav', target_rate=24000, normalize=False)
    assert rate == 24000 and y.size == 24000
    with pytest.raises(GestureError, match='positive integer'):
        load_audio(tmp_path / 'long.wav', target_rate=0)


def _write_bad(tmp_path, kind):
    path = tmp_path / f'bad_{kind}.wav'
    good = tmp_path / 'good.wav'
    write_wav(good, _tone(440, 16000, 1.0), 16000)
    data = good.read_bytes()
    if kind == 'empty':
        path.write_bytes(b'')
    elif kind == 'truncated_header':
        path.write_bytes(data[:20])
    elif kind == 'truncated_data':
        path.write_bytes(data[:len(data) // 2])
    elif kind == 'random_bytes':
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == 'text':
        path = tmp_path / 'notes.txt'
        path.write_text('this is not audio\n' * 50)
    elif kind == 'png':
        path = tmp_path / 'picture.png'
        path.write_bytes(b'\x89PNG\r\n\x1a\n' + np.random.default_rng(1).bytes(2000))
    elif kind == 'no_samples':
        soundfile.write(path, np.zeros(0, np.float32), 16000)
    elif kind == 'nan':
        x = _tone(440, 16000, 0.5)
        x[[10, 20, 30]] = np.nan
        x[40] = np.inf
        soundfile.write(path, x, 16000, subtype='FLOAT')
    elif kind == 'truncated_flac':
        path = tmp_path / 'cut.flac'
        soundfile.write(path, np.random.default_rng(2).standard_normal(48000) * 0.1, 16000)
        path.write_bytes(path.read_bytes()[:path.stat().st_size // 2])
    elif kind == 'missing':
        pass
    elif kind == 'directory':
        path = tmp_path / 'a_folder'
        path.mkdir()
    return path


@pytest.mark.parametrize('kind, message', [
    ('empty', 'empty file'),
    ('truncated_header', 'not a readable audio file'),
    ('truncated_data', r'truncated WAV \(header declares 32000 bytes'),
    ('random_bytes', 'not a readable audio file'),
    ('text', 'not a readable audio file'),
    ('png', 'not a readable audio file'),
    ('no_samples', 'contains no audio samples'),
    ('nan', '4 of 8000 samples are NaN or inf'),
    ('truncated_flac', 'corrupt or truncated'),
    ('missing', 'no such file'),
    ('directory', 'is a directory'),
])
def test_bad_files_raise_one_line_naming_the_file(tmp_path, kind, message):
    path = _write_bad(tmp_path, kind)
    with pytest.raises(GestureError, match=message) as err:
        load_audio(path)
    text = str(err.value)
    assert text.startswith(str(path)) and '\n' not in text


def test_without_ffmpeg_the_error_says_how_to_get_more_formats(tmp_path, monkeypatch):
    path = _write_bad(tmp_path, 'random_bytes')
    monkeypatch.setenv('PATH', str(tmp_path))
    with pytest.raises(GestureError, match='install ffmpeg'):
        load_audio(path)


def test_resample_lengths_and_content():
    x = _tone(1000, 44100, 1.0)
    y = resample(x, 44100, 16000)
    assert y.dtype == np.float32 and y.size == 16000
    assert _dominant_hz(y, 16000) == pytest.approx(1000, abs=2)
    np.testing.assert_array_equal(resample(x, 44100, 44100), x)
    assert resample(np.array([0.5]), 8000, 16000).size == 2
    with pytest.raises(GestureError, match='positive'):
        resample(x, 0, 16000)


def test_normalize_loudness():
    rate = 16000
    speech_like = _tone(300, rate, 1.0, amp=0.01)
    y = normalize_loudness(speech_like, rate)
    assert _dbfs(y) == pytest.approx(-20.0, abs=0.01)
    # pauses do not lower the level: same gain with one second of silence appended
    paused = np.concatenate([speech_like, np.zeros(rate, np.float32)])
    z = normalize_loudness(paused, rate)
    np.testing.assert_allclose(z[:rate], y, rtol=1e-5, atol=1e-7)
    # silence (and anything below -50 dBFS in every block) is returned unchanged
    silence = np.zeros(rate, np.float32)
    assert np.array_equal(normalize_loudness(silence, rate), silence)
    hiss = _tone(300, rate, 1.0, amp=1e-3)        # -63 dBFS
    assert np.array_equal(normalize_loudness(hiss, rate), hiss)
    # gain is at most +40 dB: a -45 dBFS signal ends at -5 dBFS, not at the -20 target
    quiet = _tone(300, rate, 1.0, amp=10 ** (-45 / 20) * np.sqrt(2))
    assert _dbfs(normalize_loudness(quiet, rate, target_dbfs=-3)) == pytest.approx(-5, abs=0.05)
    assert _dbfs(normalize_loudness(quiet, rate, target_dbfs=-8)) == pytest.approx(-8, abs=0.05)
    # a loud click in quiet speech: scaled down so the peak stays within [-1, 1]
    clicky = speech_like.copy()
    clicky[500] = 0.9
    w = normalize_loudness(clicky, rate)
    assert np.abs(w).max() == pytest.approx(1.0) and np.all(np.isfinite(w))
    assert normalize_loudness(np.zeros(0, np.float32), rate).size == 0


def test_write_wav(tmp_path):
    x = _tone(440, 16000, 0.25)
    write_wav(tmp_path / 'sub' / 'a.wav', x * 5, 16000)
    back, rate = soundfile.read(tmp_path / 'sub' / 'a.wav', dtype='float32')
    assert rate == 16000 and back.size == x.size and np.abs(back).max() <= 1.0
    write_wav(tmp_path / 'f.wav', x, 16000, subtype='FLOAT')
    np.testing.assert_array_equal(soundfile.read(tmp_path / 'f.wav', dtype='float32')[0], x)
    with pytest.raises(GestureError, match='NaN or inf'):
        write_wav(tmp_path / 'n.wav', np.array([0.0, np.nan]), 16000)
    with pytest.raises(GestureError, match='expected'):
        write_wav(tmp_path / 'n.wav', np.zeros((2, 2, 2)), 16000)
