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

"""The evaluation metrics on constructed signals whose answers are known."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import analysis
from gesture_node.evaluate import metrics

SR = 16000
FPS = frames.FPS


def bursts(times, seconds, seed=0, level=0.1):
    """Mono 16 kHz audio: exponentially decaying noise bursts starting at ``times``."""
    rng = np.random.default_rng(seed)
    x = np.zeros(int(seconds * SR))
    n = int(0.25 * SR)
    for t in times:
        i = int(round(t * SR))
        x[i:i + n] += level * rng.standard_normal(n)[:x.size - i] * np.exp(
            -np.arange(n) / (0.08 * SR))[:x.size - i]
    return x


def moving_sequence(n_frames, minima_at, period):
    """Rest pose whose arms and hands glide along x with speed minima (0) at minima_at + k P."""
    t = np.arange(n_frames) / FPS
    phase = 2 * np.pi * (t - minima_at) / period
    x = 0.3 * (t - period / (2 * np.pi) * np.sin(phase))      # dx/dt = 0.3 (1 - cos phase)
    seq = skeleton.rest_sequence(n_frames)
    body, hands = seq.body.copy(), seq.hands.copy()
    body[:, list(metrics.ARM_JOINTS), 0] += x[:, None]
    hands[..., 0] += x[:, None, None]
    return frames.GestureSequence(body=body, head_rotation=seq.head_rotation, hands=hands,
                                  face=seq.face)


def test_masked_l1_counts_only_confident_keypoints():
    true = np.zeros((4, 2, 3))
    pred = np.zeros((4, 2, 3))
    pred[:, 0] = 0.1                  # joint 0 off by 0.1 m in every coordinate
    pred[:, 1] = 5.0                  # joint 1 wildly off, but the tracker lost it
    w = np.array([[1.0, 0.0]] * 4)
    assert metrics.masked_l1(pred, true, w) == pytest.approx(0.1)
    assert metrics.masked_l1(pred, true, np.ones((4, 2))) == pytest.approx(2.55)
    assert metrics.masked_l1(pred, true, np.zeros((4, 2))) is None


def test_masked_l2_is_the_weighted_mse_of_face_frames():
    true = np.zeros((3, 52))
    pred = np.full((3, 52), 0.2)
    pred[2] = 1.0
    assert metrics.masked_l2(pred, true, np.array([1.0, 1.0, 0.0])) == pytest.approx(0.04)
    assert metrics.masked_l2(pred, true, np.zeros(3)) is None


def test_pearson_known_values_and_undefined_cases():
    a = np.arange(10.0)
    assert analysis.pearson(a, 3 * a + 1) == pytest.approx(1.0)
    assert analysis.pearson(a, -a) == pytest.approx(-1.0)
    assert analysis.pearson(np.array([1.0, -1, 1, -1]), np.array([1.0, 1, -1, -1])) == 0.0
    assert analysis.pearson(a, np.ones(10)) is None
    assert analysis.pearson(a[:2], a[:2]) is None


def test_loudness_of_a_sine_and_of_silence():
    t = np.arange(2 * SR) / SR
    x = 0.5 * np.sin(2 * np.pi * 300 * t)
    x[SR:] = 0.0
    db = analysis.loudness_db(x, 30)
    assert db[2:13] == pytest.approx(20 * np.log10(0.5 / np.sqrt(2)), abs=0.05)
    assert np.all(db[17:] == analysis.LOUDNESS_FLOOR_DB)


def test_onsets_of_noise_bursts_are_found_on_time():
    times = np.arange(0.4, 5.6, 0.8)
    onsets = analysis.audio_onsets(bursts(times, 6.0))
    assert len(onsets) == len(times)
    assert np.abs(onsets - times).max() <= 0.015
    assert analysis.audio_onsets(np.zeros(SR)).size == 0


@pytest.mark.parametrize('first', [0.4, 0.43])
def test_motion_beats_are_the_speed_minima(first):
    seq = moving_sequence(90, first, 0.8)
    beats = metrics.motion_beats(seq)
    expected = np.arange(first, 6.0, 0.8)
    expected = expected[(expected > 1 / FPS) & (expected < 89 / FPS)]
    assert len(beats) == len(expected)
    assert np.abs(beats - expected).max() < 0.012
    assert metrics.motion_beats(skeleton.rest_sequence(90)).size == 0


def test_head_beats_are_the_head_speed_minima():
    grid = np.arange(0.0, 4.0, 0.02)
    angles = np.stack([np.zeros_like(grid), 0.1 * np.sin(2 * np.pi * grid),
                       np.zeros_like(grid)], axis=1)
    beats, speed = metrics.head_beats(grid, angles, 50.0)
    assert np.allclose(np.sort(beats) % 0.5, 0.25, atol=0.03)    # the extremes of the nod
    assert speed.max() == pytest.approx(0.2 * np.pi, rel=0.01)   # rad/s
    still = metrics.head_beats(grid, np.zeros((len(grid), 3)), 50.0)[0]
    assert still.size == 0


def test_head_beat_times_of_a_sequence_follow_its_nods():
    """Nods whose still points come at given times: the beats are there, 15 fps or not."""
    n = 90
    t = np.arange(n) / FPS
    seq = skeleton.rest_sequence(n)
    head = np.zeros((n, 3), np.float32)
    head[:, 1] = 0.1 * np.sin(2 * np.pi * (t - 0.4) / 1.2 + np.pi / 2)   # extremes at 0.4 + 0.6 k
    seq.head_rotation = head
    beats = metrics.head_beat_times(seq)
    expected = 0.4 + 0.6 * np.arange(10)
    expected = expected[(expected > 0.1) & (expected < t[-1] - 0.1)]
    assert beats.size == expected.size
    assert np.abs(np.sort(beats) - expected).max() < 0.04


def test_beat_consistency_formula():
    a = np.array([1.0, 2.0, 3.0])
    assert metrics.beat_consistency(a, a) == 1.0
    assert metrics.beat_consistency(a + 0.1, a) == pytest.approx(np.exp(-0.5))
    assert metrics.beat_consistency([1.05], [0.0, 1.0, 5.0]) == pytest.approx(
        np.exp(-0.05 ** 2 / 0.02))
    assert metrics.beat_consistency([], a) is None
    assert metrics.beat_consistency(a, []) is None


def test_bc_is_one_when_motion_minima_coincide_with_onsets():
    onsets = np.arange(0.4, 5.6, 0.8)
    audio = bursts(onsets, 6.0)
    synced = metrics.motion_beats(moving_sequence(90, 0.4, 0.8))
    shifted = metrics.motion_beats(moving_sequence(90, 0.8, 0.8))   # half a period late
    on = analysis.audio_onsets(audio)
    assert metrics.beat_consistency(synced, on) > 0.98
    assert metrics.beat_consistency(shifted, on) < 0.01


def test_l1_diversity():
    constant = np.ones((20, 55, 3))
    assert metrics.l1_diversity(constant) == 0.0
    alternating = np.zeros((20, 55, 3))
    alternating[::2] = 0.1
    assert metrics.l1_diversity(alternating) == pytest.approx(0.05)
    assert metrics.l1_diversity(np.zeros((0, 55, 3))) is None


def test_jerk_of_a_cubic_is_six_times_its_coefficient():
    t = np.arange(30) / FPS
    x = np.zeros((30, 2, 3))
    x[:, 0, 0] = 2.0 * t ** 3 + t ** 2 - t          # x''' = 12 m/s^3
    x[:, 1, 2] = 0.5 * t ** 2                       # x''' = 0
    assert metrics.mean_jerk(x) == pytest.approx(6.0)
    assert metrics.mean_jerk(x[:, 1:]) == pytest.approx(0.0, abs=1e-6)
    assert metrics.mean_jerk(x[:3]) is None


def test_bone_length_error_of_a_scaled_skeleton():
    rest = skeleton.rest_body()
    assert metrics.bone_length_error(rest[None])[0] == pytest.approx(0.0, abs=1e-6)
    body = np.stack([rest, 1.3 * rest, 1.1 * rest])
    err = metrics.bone_length_error(body)
    assert err == pytest.approx([0.0, 0.3, 0.1], abs=1e-6)
    assert metrics.frames_over(err) == pytest.approx(1 / 3)
    stretched = rest.copy()
    stretched[frames.BODY['left_wrist']] += (0.0, 0.0, -0.115)   # forearm 0.25 -> ~0.36 m
    assert metrics.bone_length_error(stretched[None])[0] > 0.4


def test_rest_time_after_a_pause():
    n = 150                                     # 10 s
    loud = np.full(n, -20.0)
    loud[45:90] = -70.0                         # a 3 s pause from frame 45
    loud[120:125] = -70.0                       # 0.33 s: too short to count
    body = np.repeat(skeleton.rest_body()[None], n, 0).astype(np.float64)
    away = np.zeros(n)
    away[:45] = 0.3
    away[45:75] = np.linspace(0.3, 0.0, 30)     # eases to rest over 2 s
    body[:, :, 1] += away[:, None]
    times, count = metrics.rest_times(body, loud)
    assert count == 1
    # mean offset 0.3 (1 - k / 29) < 0.05 first at k = 25 -> 25 / 15 s
    assert times == [pytest.approx(25 / FPS)]
    assert metrics.rest_in_time(times, count) == 0.0            # 1.67 s: too slow
    assert metrics.rest_in_time(times, count, limit_s=2.0) == 1.0
    assert metrics.rest_in_time([0.2, 0.7], 4) == 0.25          # two pauses never rested
    assert metrics.rest_in_time([], 0) is None
    never = body + np.array([0.0, 0.2, 0.0])
    assert metrics.rest_times(never, loud) == ([], 1)
    leading = np.full(n, -20.0)
    leading[:30] = -70.0
    assert metrics.pauses(leading) == []


def test_frechet_distance_known_cases():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2000, 8))
    assert metrics.frechet_distance(x, x) == pytest.approx(0.0, abs=1e-8)
    shift = np.zeros(8)
    shift[3] = 2.0
    assert metrics.frechet_distance(x, x + shift) == pytest.approx(4.0, rel=1e-6)
    # b = 3 a: S_b = 9 S_a, so tr(S_a + S_b - 2 (S_a S_b)^(1/2)) = 4 tr S_a; mean term 4 |mu|^2
    assert metrics.frechet_distance(x, 3.0 * x) == pytest.approx(
        4.0 * np.trace(np.cov(x, rowvar=False)) + 4.0 * (x.mean(axis=0) ** 2).sum(), rel=1e-6)
    distances = [metrics.frechet_distance(x, x + s) for s in (0.1, 0.5, 1.0, 2.0)]
    assert distances == sorted(distances) and distances[0] > 0
    with pytest.raises(ValueError):
        metrics.frechet_distance(x[:1], x)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10 ** 6), st.integers(2, 6), st.integers(3, 40))
def test_frechet_distance_is_symmetric_and_non_negative(seed, dim, n):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, dim))
    b = rng.standard_normal((n + 3, dim)) * rng.uniform(0.1, 3) + rng.uniform(-1, 1, dim)
    ab, ba = metrics.frechet_distance(a, b), metrics.frechet_distance(b, a)
    assert ab >= 0 and ab == pytest.approx(ba, rel=1e-6, abs=1e-9)


def test_self_shift_ratio_is_one_for_motion_that_ignores_the_speech():
    rng = np.random.default_rng(4)
    duration = 60.0
    audio = np.sort(rng.uniform(0, duration, 240))            # 4 onsets per second
    on_time = audio[::3] + rng.normal(0, 0.02, audio[::3].size)
    own, shifted = metrics.self_shift_scores(on_time, audio, duration)
    ratio, (low, high) = metrics.self_shift_ratio(own, shifted)
    assert own.size == on_time.size and low <= ratio <= high
    assert ratio > 1.2 and low > 1.1
    in_time = ratio
    ignoring = rng.uniform(0, duration, 80)
    ratio, (low, high) = metrics.self_shift_ratio(*metrics.self_shift_scores(
        ignoring, audio, duration))
    assert low < 1.0 < high and 0.85 < ratio < 1.15
    # more motion beats everywhere does not help: both terms rise together
    dense = np.concatenate([on_time, rng.uniform(0, duration, 400)])
    dense_ratio = metrics.self_shift_ratio(*metrics.self_shift_scores(dense, audio, duration))[0]
    assert dense_ratio < 1.0 + 0.5 * (in_time - 1.0)
    assert metrics.self_shift_ratio(*metrics.self_shift_scores([], audio, duration)) == (None,
                                                                                         None)


def test_pooled_self_shift_shifts_short_clips_against_the_others():
    rng = np.random.default_rng(6)
    clips_ = []
    for _ in range(12):                                       # 3 s clips, motion on time
        audio = np.sort(rng.uniform(0.2, 2.8, 10))
        clips_.append((audio[::2] + rng.normal(0, 0.02, 5), audio, 3.0))
    ratio, (low, _) = metrics.self_shift_ratio(*metrics.pooled_self_shift_scores(clips_))
    assert ratio > 1.2 and low > 1.1
    own, shifted = metrics.pooled_self_shift_scores(clips_)
    assert own.size == 60 and shifted.size == 60
    assert metrics.pooled_self_shift_scores([]) == (pytest.approx(np.zeros(0)),
                                                    pytest.approx(np.zeros(0)))
