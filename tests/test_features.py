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

"""The 28-dim MFCC features: framing, reference agreement, streaming == offline, stats."""

from fractions import Fraction
import json
import time

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import python_speech_features as psf
import scipy.fft
from scipy.signal import get_window

from conftest import shared_file
from gesture_node.audio import features
from gesture_node.audio.features import (
    compute_stats, FEATURE_DIM, FeatureNormalizer, frame_centres, mfcc, num_frames,
    SAMPLE_RATE, static_features, StreamingMFCC, WINDOW,
)
from gesture_node.audio.io import load_audio
from gesture_node.errors import GestureError
from gesture_node.frames import FPS

LJ_CLIPS = ('LJ001-0001.wav', 'LJ001-0009.wav', 'LJ001-0010.wav')
PSF_STEP = 1067   # python_speech_features rounds the 1/15 s step to whole samples


def _speech(name):
    x, rate = load_audio(shared_file(f'speech/lj/{name}'), normalize=False)
    assert rate == SAMPLE_RATE
    return x.astype(np.float64)


def _noise(seconds, seed=0):
    return np.random.default_rng(seed).standard_normal(int(seconds * SAMPLE_RATE)) * 0.1


def _psf_mfcc(x):
    """python_speech_features with our parameters (its framing: start 0, 1067-sample step)."""
    return psf.mfcc(x, SAMPLE_RATE, winlen=WINDOW / SAMPLE_RATE, winstep=1 / FPS, numcep=13,
                    nfilt=40, nfft=2048, lowfreq=0, highfreq=8000, preemph=0, ceplifter=0,
                    appendEnergy=False, winfunc=lambda n: get_window('hann', n))


def _frames_at_psf_positions(x, count):
    padded = np.concatenate([x, np.zeros(count * PSF_STEP + WINDOW)])
    return np.stack([padded[i * PSF_STEP:i * PSF_STEP + WINDOW] for i in range(count)])


def _stream(x, sizes):
    s = StreamingMFCC()
    out, pos, i = [], 0, 0
    while pos < len(x):
        n = sizes[i % len(sizes)] if i < 2000 else len(x) - pos
        out.append(s.push(x[pos:pos + n]))
        pos += n
        i += 1
    out.append(s.flush())
    return np.concatenate(out), s


def test_layout_constants():
    assert FEATURE_DIM == 28 and features.N_MFCC == 13 and features.FPS == FPS == 15
    assert mfcc(_noise(1)).shape[1] == 28 and mfcc(_noise(1)).dtype == np.float32


def test_frame_centres_are_exact_rounding():
    k = np.arange(3000)
    expected = [round(Fraction(int(i) * SAMPLE_RATE, FPS)) for i in k]
    assert frame_centres(3000).tolist() == expected
    assert frame_centres(20, 10).tolist() == expected[10:20]


@pytest.mark.parametrize('n', [0, 1, 2, 1066, 1067, 1068, 2133, 2134, 2135, 16000, 16001,
                               123457])
def test_num_frames_counts_centres_inside_audio(n):
    assert num_frames(n) == int(np.count_nonzero(frame_centres(n + 1) < n))
    assert mfcc(np.zeros(n)).shape == (num_frames(n), 28)


@pytest.mark.parametrize('seconds', [0.1, 0.5, 1.0, 2.37, 3.0, 10.01, 61.3])
def test_frame_count_matches_duration(seconds):
    n = int(round(seconds * SAMPLE_RATE))
    assert abs(num_frames(n) - round(seconds * FPS)) <= 1


def test_static_rows_use_windows_centred_on_frame_centres():
    x = _noise(1.3, seed=1)
    padded = np.concatenate([np.zeros(5000), x, np.zeros(5000)])
    windows = [padded[5000 + c - 1024:5000 + c + 1024] for c in frame_centres(num_frames(x.size))]
    expected = static_features(np.stack(windows))
    np.testing.assert_allclose(mfcc(x)[:, :14], expected, atol=1e-4, rtol=1e-6)


def test_filterbank_and_dct():
    fb = features.mel_filterbank()
    assert fb.shape == (40, 1025) and np.all(fb >= 0) and np.all(fb.max(axis=1) > 0.5)
    assert features.hz_to_mel(700.0) == pytest.approx(2595 * np.log10(2))
    assert features.mel_to_hz(features.hz_to_mel(1234.5)) == pytest.approx(1234.5)
    peaks = np.argmax(fb, axis=1) * SAMPLE_RATE / 2048
    assert np.all(np.diff(peaks) > 0) and peaks[-1] < 8000
    np.testing.assert_allclose(features.dct_matrix(),
                               scipy.fft.dct(np.eye(40), norm='ortho', axis=0)[:13], atol=1e-12)


def test_log_energy_is_unwindowed_sum_of_squares():
    x = np.full(3 * SAMPLE_RATE, 0.5)
    f = mfcc(x)
    assert f[20, 13] == pytest.approx(np.log(2048 * 0.25), rel=1e-6)
    assert f[0, 13] == pytest.approx(np.log(1024 * 0.25), rel=1e-6)   # half the window is pad


@pytest.mark.parametrize('name', LJ_CLIPS)
def test_agrees_with_python_speech_features_on_speech(name):
    x = _speech(name)
    ref = _psf_mfcc(x)
    ours = static_features(_frames_at_psf_positions(x, len(ref)))
    for j in range(1, 13):
        assert np.corrcoef(ours[:, j], ref[:, j])[0, 1] > 0.99, f'c{j}'
    # python_speech_features' power spectrum is |X|^2 / NFFT: every log-mel band is ln(2048)
    # lower, which the orthonormal DCT puts into c0 only, as sqrt(40) * ln(2048) = 48.22.
    # The rest is its filterbank, whose edges are rounded down to whole FFT bins: c0 within
    # 0.2, and c1..c12 within 2-15 % (RMS, relative to each coefficient's spread); with its
    # filterbank plugged in the two agree to 1e-6 (next test).
    offset = ours[:, 0] - ref[:, 0]
    assert np.median(offset) == pytest.approx(np.sqrt(40) * np.log(2048), abs=0.2)
    diff = ours[:, 1:13] - ref[:, 1:13]
    assert np.all(np.sqrt((diff ** 2).mean(axis=0)) < 0.2 * ref[:, 1:13].std(axis=0))


def test_identical_to_python_speech_features_with_its_filterbank(monkeypatch):
    x = _speech(LJ_CLIPS[0])
    ref = _psf_mfcc(x)
    monkeypatch.setattr(features, '_MEL_DCT',
                        (psf.get_filterbanks(40, 2048, SAMPLE_RATE, 0, 8000),
                         features.dct_matrix()))
    ours = static_features(_frames_at_psf_positions(x, len(ref)))
    np.testing.assert_allclose(ours[:, 1:13], ref[:, 1:13], atol=1e-6)
    np.testing.assert_allclose(ours[:, 0] - ref[:, 0], np.sqrt(40) * np.log(2048), atol=1e-6)


@pytest.mark.parametrize('name', LJ_CLIPS[:2])
def test_deltas_match_python_speech_features(name):
    f = mfcc(_speech(name))
    np.testing.assert_allclose(f[:, 14:], psf.delta(f[:, :14].astype(np.float64), 2),
                               atol=1e-4, rtol=1e-5)


def test_silence_and_tiny_inputs():
    silent = mfcc(np.zeros(SAMPLE_RATE))
    assert np.all(np.isfinite(silent))
    assert silent[5, 0] == pytest.approx(np.sqrt(40) * np.log(1e-10), rel=1e-5)
    # Every frame of silence has the same static features, up to the rounding of the BLAS
    # kernel (which differs between CPUs): the deltas, differences of them, vanish to that.
    assert np.abs(silent[:, 14:]).max() <= 1e-9 * np.abs(silent[:, :14]).max()
    one = mfcc(np.array([0.3], np.float32))
    assert one.shape == (1, 28) and np.all(np.isfinite(one))
    assert np.abs(one[:, 14:]).max() <= 1e-9 * np.abs(one[:, :14]).max()
    assert mfcc(np.zeros(0)).shape == (0, 28)


def test_bad_input_is_a_gesture_error():
    with pytest.raises(GestureError, match='mono'):
        mfcc(np.zeros((100, 2)))
    with pytest.raises(GestureError, match='1 of 3 samples are NaN or inf'):
        mfcc(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(GestureError, match='NaN or inf'):
        StreamingMFCC().push(np.array([np.inf]))


@settings(max_examples=40, deadline=None)
@given(n=st.one_of(st.integers(1, 3000), st.integers(1, 3 * SAMPLE_RATE)),
       sizes=st.lists(st.one_of(st.integers(0, 40), st.integers(1, 16000)),
                      min_size=1, max_size=12),
       seed=st.integers(0, 2 ** 16))
def test_streaming_equals_offline(n, sizes, seed):
    x = np.random.default_rng(seed).standard_normal(n) * 0.2
    sizes[0] = max(sizes[0], 1)                  # zero-size blocks, but never only those
    streamed, _ = _stream(x, sizes)
    offline = mfcc(x)
    assert streamed.shape == offline.shape
    assert np.max(np.abs(streamed - offline), initial=0) <= 1e-5


def test_streaming_one_sample_blocks_and_latency():
    x = _noise(0.6, seed=3)
    s = StreamingMFCC()
    arrived = []                      # samples received when each frame came out
    rows = []
    for i in range(x.size):
        out = s.push(x[i:i + 1])
        arrived += [i + 1] * len(out)
        rows.append(out)
    tail = s.flush()
    rows.append(tail)
    np.testing.assert_allclose(np.concatenate(rows), mfcc(x), atol=1e-5)
    centres = frame_centres(num_frames(x.size))
    k = np.arange(len(arrived))
    # frame k comes out exactly when sample c_{k+2} + 1023 arrives
    assert arrived == (frame_centres(len(arrived) + 2)[2:] + 1024).tolist()
    lag = np.array(arrived) - centres[k]
    assert lag.max() == StreamingMFCC.latency_samples == 1024 + 2134
    assert len(arrived) + len(tail) == num_frames(x.size)
    single = StreamingMFCC()
    assert single.push(np.array([0.3])).shape == (0, 28)
    np.testing.assert_allclose(single.flush(), mfcc(np.array([0.3])), atol=1e-6)


def test_streaming_memory_is_bounded_and_flush_resets():
    s = StreamingMFCC()
    x = _noise(10, seed=4)
    total = 0
    for i in range(0, x.size, 16000):
        total += len(s.push(x[i:i + 16000]))
        assert s._buffer.size <= WINDOW + 1067 and len(s._static) <= 5
    assert s.frames_emitted == total
    total += len(s.flush())
    assert total == num_frames(x.size) and s.frames_emitted == 0
    assert s.push(np.zeros(0)).shape == (0, 28) and s.flush().shape == (0, 28)
    again = np.concatenate([s.push(x[:20000]), s.flush()])
    np.testing.assert_allclose(again, mfcc(x[:20000]), atol=1e-5)


def test_offline_speed_at_least_300x_real_time():
    x = _noise(60, seed=5)
    best = min(_timed(mfcc, x) for _ in range(3))
    assert 60.0 / best >= 300, f'{60.0 / best:.0f}x real time'


def _timed(fn, x):
    t = time.perf_counter()
    fn(x)
    return time.perf_counter() - t


def test_normalizer_stats_roundtrip_and_floor():
    rng = np.random.default_rng(6)
    a = rng.normal(3.0, 2.0, (50, 28))
    b = rng.normal(3.0, 2.0, (70, 28))
    a[:, 5] = b[:, 5] = 7.0                      # constant column
    norm = compute_stats([a, b])
    both = np.concatenate([a, b])
    np.testing.assert_allclose(norm.mean, both.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(norm.std[np.arange(28) != 5],
                               both.std(axis=0)[np.arange(28) != 5], rtol=1e-5)
    assert norm.std[5] == pytest.approx(1e-3)
    z = norm.apply(both)
    assert z.dtype == np.float32 and np.all(np.isfinite(z))
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=1e-4)
    back = FeatureNormalizer.from_dict(json.loads(json.dumps(norm.to_dict())))
    np.testing.assert_array_equal(back.mean, norm.mean)
    np.testing.assert_array_equal(back.std, norm.std)


def test_normalizer_bad_input():
    with pytest.raises(GestureError, match=r'D >= 28'):
        FeatureNormalizer(np.zeros(27), np.ones(27))
    with pytest.raises(GestureError, match=r'of one shape'):
        FeatureNormalizer(np.zeros(32), np.ones(28))
    wide = FeatureNormalizer(np.zeros(32), np.ones(32))     # MFCC + the prosody channels
    with pytest.raises(GestureError, match=r'expected \(T, 32\)'):
        wide.apply(np.zeros((3, 28)))
    with pytest.raises(GestureError, match='NaN'):
        FeatureNormalizer(np.full(28, np.nan), np.ones(28))
    with pytest.raises(GestureError, match='"mean" and "std"'):
        FeatureNormalizer.from_dict({'mean': [0.0] * 28})
    with pytest.raises(GestureError, match='not numbers'):
        FeatureNormalizer.from_dict({'mean': ['a'] * 28, 'std': [1.0] * 28})
    with pytest.raises(GestureError, match='zero frames'):
        compute_stats([])
    with pytest.raises(GestureError, match=r'D >= 28'):
        compute_stats([np.zeros((4, 14))])
    with pytest.raises(GestureError, match=r'expected \(T, 28\)'):
        compute_stats([np.zeros((4, 28)), np.zeros((4, 32))])
    with pytest.raises(GestureError, match=r'expected \(T, 28\)'):
        FeatureNormalizer(np.zeros(28), np.ones(28)).apply(np.zeros(28))
