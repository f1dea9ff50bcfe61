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

"""GestureStream: stamped MFCC blocks -> stamped frames equal to gesture generate; utterances."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from conftest import shared_file
from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.stream import generate
from gesture_node.stream import streamer
from gesture_node.stream.gesture_stream import GestureStream, smoothstep
from model_fixtures import tiny_model  # noqa: F401

T0 = 1000.0   # audio time of the first row


@pytest.fixture(scope='module')
def model(tiny_model):  # noqa: F811
    return runtime.GestureModel.load(tiny_model)


@pytest.fixture(scope='module')
def speech_mfcc():
    """MFCC of a real speech clip when available, else of a synthetic voiced signal."""
    try:
        path = shared_file('speech/lj/LJ001-0009.wav')
        samples, _ = io.load_audio(path, target_rate=features.SAMPLE_RATE)
    except pytest.skip.Exception:
        t = np.arange(int(features.SAMPLE_RATE * 12.0)) / features.SAMPLE_RATE   # >= 150 frames
        envelope = (np.sin(2 * np.pi * 1.3 * t) > -0.2).astype(float)
        samples = (0.3 * np.sin(2 * np.pi * 180 * t * (1 + 0.1 * np.sin(5 * t))) * envelope)
        samples = io.normalize_loudness(samples.astype(np.float32), features.SAMPLE_RATE)
    return features.mfcc(samples)


def feed(stream, mfcc, sizes, t0=T0, now=0.0):
    """Push mfcc in blocks of the given sizes (cycled); return all frames (flushed at the end)."""
    out, i, k = [], 0, 0
    while i < len(mfcc):
        n = sizes[k % len(sizes)]
        out += stream.push(mfcc[i:i + n], t0 + i / frames.FPS, now)
        i, k = i + n, k + 1
    out += stream.end_utterance()
    return out


def speech_frames(parts):
    """Concatenate the network frames (not the ease to rest) of ``parts``."""
    net = [p for p in parts if not p.easing]
    stamps = np.concatenate([p.stamps for p in net])
    seq = frames.GestureSequence.from_decoder_vectors(
        *(np.concatenate([getattr(p, name) for p in net]) for name in ('face', 'body', 'hands')))
    return stamps, seq


def assert_sequences_close(a, b, tol=1e-4):
    assert len(a) == len(b)
    for part in frames.SHAPES:
        np.testing.assert_allclose(getattr(a, part), getattr(b, part), rtol=tol, atol=tol)


def test_scheduled_equals_offline_for_any_blocks(model, speech_mfcc):
    offline = model.generate(speech_mfcc)
    for sizes in ([1], [15], [7, 3, 22], [len(speech_mfcc)]):
        stream = GestureStream(model, mode='scheduled')
        assert stream.exact and stream.smoothing_mode == 'centered'
        stamps, seq = speech_frames(feed(stream, speech_mfcc, sizes))
        assert_sequences_close(seq, offline)
        np.testing.assert_allclose(stamps, T0 + np.arange(len(offline)) / frames.FPS, atol=1e-9)
        assert stream.utterances == 1 and stream.gaps == 0


def test_live_equals_generate_streaming(model, speech_mfcc):
    reference, _ = streamer.stream_features(
        model, speech_mfcc, block_frames=1,
        lookahead_frames=streamer.lookahead_frames_from_ms(300), smoothing_mode='causal')
    for sizes in ([1], [4], [15, 1, 2]):
        stream = GestureStream(model, mode='live', lookahead_ms=300)
        assert not stream.exact and stream.smoothing_mode == 'causal'
        assert stream.lookahead_frames == 5
        _, seq = speech_frames(feed(stream, speech_mfcc, sizes))
        assert_sequences_close(seq, reference)


def test_live_matches_the_generate_function(model, speech_mfcc):
    """The same frames as gesture generate's own code path on the same samples."""
    t = np.arange(features.SAMPLE_RATE * 2) / features.SAMPLE_RATE
    samples = (0.2 * np.sin(2 * np.pi * 150 * t)).astype(np.float32)
    expected = generate.generate_from_audio(model, samples, streaming_mode=True,
                                            lookahead_frames=2, smoothing_mode='none')
    stream = GestureStream(model, mode='live', lookahead_ms=2000 / 15, smoothing='none')
    _, seq = speech_frames(feed(stream, features.mfcc(samples), [3]))
    assert_sequences_close(seq, expected)


def test_frames_come_out_after_the_lookahead(model, speech_mfcc):
    stream = GestureStream(model, mode='live', lookahead_ms=300)
    out = stream.push(speech_mfcc[:4], T0, 0.0)
    assert sum(len(p) for p in out) == 0
    out = stream.push(speech_mfcc[4:10], T0 + 4 / frames.FPS, 0.0)
    stamps = np.concatenate([p.stamps for p in out])
    np.testing.assert_allclose(stamps, T0 + np.arange(5) / frames.FPS)   # 10 rows - 5 ahead


def test_timeout_flushes_and_eases_to_rest(model, speech_mfcc):
    stream = GestureStream(model, mode='scheduled', rest_ease_s=0.5, stream_timeout_s=0.3)
    mfcc = speech_mfcc[:80]
    out = []
    for i in range(0, len(mfcc), 10):      # each block arrives 0.1 s after its audio
        out += stream.push(mfcc[i:i + 10], T0 + i / frames.FPS, now=T0 + (i + 10) / frames.FPS)
    last_input = T0 + len(mfcc) / frames.FPS
    assert stream.poll(last_input + 0.29) == []
    tail = stream.poll(last_input + 0.31)
    assert stream.timeouts == 1 and not stream.streaming_now
    out += tail
    stamps, seq = speech_frames(out)
    assert_sequences_close(seq, model.generate(mfcc))
    ease = [p for p in out if p.easing]
    assert len(ease) == 1 and len(ease[0]) == 7        # floor(0.5 s * 15)
    np.testing.assert_allclose(ease[0].stamps, stamps[-1] + np.arange(1, 8) / frames.FPS)
    assert ease[0].stamps[-1] - stamps[-1] <= 0.5 + 1e-9
    body, head, hands, face = ease[0].frame(-1)
    rest_body, rest_head, rest_hands, rest_face = skeleton.rest_frame()
    np.testing.assert_allclose(body, rest_body, atol=1e-6)
    np.testing.assert_allclose(hands, rest_hands, atol=1e-6)
    np.testing.assert_allclose(head, rest_head, atol=1e-6)
    np.testing.assert_allclose(face, rest_face, atol=1e-6)
    # monotone ease: the distance to rest never grows
    d = np.linalg.norm(ease[0].body - ease[0].body[-1], axis=1)
    assert np.all(np.diff(d) <= 1e-6)
    assert stream.poll(last_input + 5.0) == []          # nothing more until new audio


def test_rows_that_continue_an_eased_utterance_go_no_further_back(model, speech_mfcc):
    """
    Rows that come after the timeout but continue the utterance are dropped up to the ease.

    A source that flushes its last rows late (audio_topic's gap_s 0.5 s against
    stream_timeout_s 0.3 s): those rows are counted, the rest start an utterance, and the
    published stamps never go back.
    """
    stream = GestureStream(model, mode='live', rest_ease_s=0.5, stream_timeout_s=0.3)
    mfcc = speech_mfcc[:60]
    out = stream.push(mfcc[:40], T0, now=T0 + 40 / frames.FPS)
    assert stream.last_event == f'utterance 1 at {T0:.3f} s'
    out += stream.poll(T0 + 40 / frames.FPS + 0.31)
    assert stream.timeouts == 1
    eased_to = out[-1].stamps[-1]                     # 7 ease frames after the last frame
    out += stream.push(mfcc[40:43], T0 + 40 / frames.FPS, now=T0 + 3.0)    # all before it
    assert stream.tail_rows_dropped == 3 and stream.utterances == 1
    assert 'dropped 3 audio/mfcc rows' in stream.last_event
    assert 'stream_timeout_s (0.3 s)' in stream.last_event
    out += stream.push(mfcc[43:60], T0 + 43 / frames.FPS, now=T0 + 3.1)
    assert stream.tail_rows_dropped == 3 + 4 and stream.utterances == 2   # rows 43-46 still late
    out += stream.end_utterance()
    stamps = np.concatenate([p.stamps for p in out])
    assert np.all(np.diff(stamps) > 0) and stamps[np.argmax(stamps > eased_to)] > eased_to
    assert stream.stats()['tail_rows_dropped'] == 7
    stream.push(mfcc[:10], T0 + 100.0, now=T0 + 4.0)   # not a continuation: a new utterance
    assert stream.tail_rows_dropped == 7 and stream.last_event == 'utterance 3 at 1100.000 s'


def test_input_ahead_of_its_audio_survives_a_delivery_stall(model, speech_mfcc):
    """Scheduled blocks 6.5 s early: 1.2 s without input is no end; the real end still is."""
    stream = GestureStream(model, mode='scheduled', rest_ease_s=0.5, stream_timeout_s=0.3)
    mfcc = speech_mfcc[:150]
    lead = 6.5

    def push(i, n):
        return stream.push(mfcc[i:i + n], T0 + i / frames.FPS, now=T0 + i / frames.FPS - lead)

    out = [part for i in range(0, 90) for part in push(i, 1)]
    stalled = T0 + 89 / frames.FPS - lead
    assert stream.poll(stalled + 1.2) == [] and stream.streaming_now    # 1.2 s: still held
    out += push(90, 18)                                                 # the backlog
    out += [part for i in range(108, len(mfcc)) for part in push(i, 1)]
    assert stream.timeouts == 0 and stream.utterances == 1
    last_input = T0 + (len(mfcc) - 1) / frames.FPS - lead
    due = T0 + (len(mfcc) - 71) / frames.FPS          # stamp of the first frame still to come
    assert due - last_input == pytest.approx(lead - 70 / frames.FPS)
    flush_at = due - 0.5                              # FLUSH_GUARD_S before it is due
    assert stream.poll(flush_at - 0.05) == [] and stream.streaming_now
    out += stream.poll(flush_at + 0.05)
    assert stream.timeouts == 1
    stamps, seq = speech_frames(out)
    assert_sequences_close(seq, model.generate(mfcc))    # one utterance, exactly offline
    np.testing.assert_allclose(stamps, T0 + np.arange(len(mfcc)) / frames.FPS, atol=1e-9)
    assert sum(len(p) for p in out if p.easing) == 7


def test_silence_is_held_at_most_max_hold(model, speech_mfcc):
    """Stamps far ahead of the clock (an audio clock that runs away): ended after 2 s."""
    stream = GestureStream(model, mode='scheduled', stream_timeout_s=0.3)
    stream.push(speech_mfcc[:100], T0 + 500.0, now=T0)
    assert stream.poll(T0 + 1.9) == [] and stream.streaming_now
    assert stream.poll(T0 + 2.1) and stream.timeouts == 1


def test_gap_and_backwards_jump_start_new_utterances(model, speech_mfcc):
    stream = GestureStream(model, mode='scheduled', rest_ease_s=0.5)
    a, b = speech_mfcc[:40], speech_mfcc[40:90]
    out = stream.push(a, T0, 0.0)
    gap_start = T0 + len(a) / frames.FPS + 0.3          # 0.3 s of missing audio
    out += stream.push(b, gap_start, 0.1)
    assert stream.gaps == 1 and stream.utterances == 2 and 'gap' in stream.last_event
    ease = [p for p in out if p.easing]
    assert len(ease) == 1 and np.all(ease[0].stamps < gap_start)
    out += stream.push(a, T0, 0.2)                      # a source that starts again
    assert stream.backward_jumps == 1 and stream.utterances == 3
    out += stream.end_utterance()
    stamps, seq = speech_frames(out)
    expected = [model.generate(a), model.generate(b), model.generate(a)]
    assert_sequences_close(seq, frames.GestureSequence(**{
        part: np.concatenate([getattr(e, part) for e in expected]) for part in frames.SHAPES}))
    np.testing.assert_allclose(stamps[len(a):len(a) + len(b)],
                               gap_start + np.arange(len(b)) / frames.FPS)


def test_small_stamp_jitter_is_not_a_gap(model, speech_mfcc):
    stream = GestureStream(model, mode='scheduled')
    stream.push(speech_mfcc[:10], T0, 0.0)
    stream.push(speech_mfcc[10:20], T0 + 10 / frames.FPS + 0.02, 0.0)   # < half a frame
    assert stream.gaps == 0 and stream.utterances == 1


@pytest.mark.parametrize('rows, words', [
    (np.zeros((3, 27), np.float32), 'shape'),
    (np.zeros(28, np.float32), 'shape'),
    (np.full((2, 28), np.nan, np.float32), 'NaN'),
    (np.zeros((2, 28), np.int32), 'dtype'),
])
def test_bad_blocks_are_rejected_and_counted(model, speech_mfcc, rows, words):
    stream = GestureStream(model, mode='live')
    stream.push(speech_mfcc[:10], T0, 0.0)
    with pytest.raises(GestureError, match=words):
        stream.push(rows, T0 + 10 / frames.FPS, 0.0)
    assert stream.rejected_blocks == 1 and words in stream.last_error
    stream.push(speech_mfcc[10:20], T0 + 10 / frames.FPS, 0.0)          # goes on unharmed
    assert stream.utterances == 1 and stream.gaps == 0


def test_latency_accounting(model, speech_mfcc):
    stream = GestureStream(model, mode='live', lookahead_ms=300)
    published = 0
    for i in range(60):
        arrival = T0 + i / frames.FPS + stream.mfcc_latency_s    # when row i can exist
        for part in stream.push(speech_mfcc[i:i + 1], T0 + i / frames.FPS, arrival):
            stream.published(part, arrival + 0.01)
            published += len(part)
    stats = stream.stats(now=T0 + 4.0)
    expected_ms = (5 / frames.FPS + stream.mfcc_latency_s + 0.01) * 1e3
    assert abs(stats['latency_p50_ms'] - expected_ms) < 1.0
    assert abs(stats['input_age_p50_ms'] - stream.mfcc_latency_s * 1e3) < 0.1
    assert stats['late_frames'] == 0 and stats['frames_published'] == published == 55
    assert 14.0 < stats['frame_rate_hz'] < 16.0
    assert stats['compute_ms_mean'] > 0 and stats['utterances'] == 1
    assert abs(stats['algorithmic_latency_ms'] - (5 / 15 + 3158 / 16000) * 1e3) < 0.2


def test_scheduled_frames_after_their_stamp_are_late(model, speech_mfcc):
    stream = GestureStream(model, mode='scheduled')
    parts = feed(stream, speech_mfcc[:30], [30])
    for part in parts:
        stream.published(part, now=T0 + 1.0)    # after the first 15 stamps
    assert stream.late_frames == 15


@pytest.mark.parametrize('kwargs, words', [
    ({'mode': 'offline'}, 'mode'), ({'smoothing': 'box'}, 'smoothing'),
    ({'lookahead_ms': -0.5}, 'lookahead_ms'), ({'rest_ease_s': float('nan')}, 'rest_ease_s'),
    ({'stream_timeout_s': 0.0}, 'stream_timeout_s'),
])
def test_bad_settings(model, kwargs, words):
    with pytest.raises(GestureError, match=words):
        GestureStream(model, **kwargs)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 1.0))
def test_smoothstep_is_a_monotone_ease(x):
    assert 0.0 <= smoothstep(x) <= 1.0
    assert smoothstep(min(1.0, x + 0.01)) >= smoothstep(x)
    assert smoothstep(0.0) == 0.0 and smoothstep(1.0) == 1.0
