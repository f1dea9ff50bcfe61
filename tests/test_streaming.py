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


"""Streaming inference equals the offline generator (docs/design.md, "Audio and the network")."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from gesture_node import frames, skeleton
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.stream import streamer
from model_fixtures import make_model


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    return runtime.GestureModel.load(make_model(tmp_path_factory.mktemp('stream')))


def _features(model, n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, model.input_dim)).astype(np.float32)
    return (x * model.input_normalizer.std + model.input_normalizer.mean).astype(np.float32)


def _raw_offline(model, mfcc):
    """Return the offline output without smoothing, on the skeleton as the streamer puts it."""
    face, body, hands = model.run_normalized(model.input_normalizer.apply(mfcc))
    seq = frames.GestureSequence.from_decoder_vectors(face, body, hands)
    seq.body, seq.hands = skeleton.constrain_to_skeleton(seq.body, seq.hands)
    return seq


def _max_error(a, b):
    return max(float(np.abs(getattr(a, k) - getattr(b, k)).max()) for k in frames.SHAPES)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 400), block=st.integers(1, 80), mode=st.sampled_from(['centered', 'none']))
def test_stream_equals_offline(model, n, block, mode):
    mfcc = _features(model, n, seed=n)
    reference = model.generate(mfcc) if mode == 'centered' else _raw_offline(model, mfcc)
    streamed, gen = streamer.stream_features(model, mfcc, block_frames=block,
                                             smoothing_mode=mode)
    assert len(streamed) == n
    assert gen.exact
    scale = max(1.0, float(np.abs(reference.body).max()))
    assert _max_error(streamed, reference) <= 1e-4 * scale


def test_frames_come_out_after_the_lookahead(model):
    mfcc = _features(model, 200)
    gen = streamer.StreamingGenerator(model, lookahead_frames=10, smoothing_mode='none')
    emitted = 0
    for i in range(len(mfcc)):
        out = gen.push(mfcc[i:i + 1])
        assert out.start == emitted
        emitted += len(out)
        assert emitted == max(0, i + 1 - 10)
    assert len(gen.flush()) == 10
    assert not gen.exact
    assert gen.latency() == pytest.approx(10 / frames.FPS)


def test_short_lookahead_is_close_but_not_exact(model):
    mfcc = _features(model, 300)
    reference = _raw_offline(model, mfcc)
    streamed, _ = streamer.stream_features(model, mfcc, lookahead_frames=4, smoothing_mode='none')
    error = np.abs(streamed.body - reference.body).max()
    assert 0 < error < 0.5


def test_causal_smoothing_has_no_added_delay(model):
    mfcc = _features(model, 150)
    gen = streamer.StreamingGenerator(model, lookahead_frames=0, smoothing_mode='causal')
    assert len(gen.push(mfcc[:20])) == 20
    assert gen.smoothing_delay == 0


def test_buffer_stays_bounded(model):
    mfcc = _features(model, 2000)
    gen = streamer.StreamingGenerator(model)
    for i in range(0, len(mfcc), 3):
        gen.push(mfcc[i:i + 3])
        assert len(gen._buffer) <= 2 * model.receptive_field + 3 + 2 * model.pooling_factor


def test_frames_are_on_the_skeleton(model):
    mfcc = _features(model, 120)
    for seq in (model.generate(mfcc), streamer.stream_features(model, mfcc)[0]):
        lengths = skeleton.bone_lengths(seq.body)
        assert np.abs(lengths - skeleton.REST_BONE_LENGTHS).max() < 1e-5
        assert np.abs(seq.hands[:, 0, 0] - seq.body[:, frames.BODY['left_wrist']]).max() < 1e-6
    free = model.generate(mfcc, on_skeleton=False)
    assert np.abs(skeleton.bone_lengths(free.body) - skeleton.REST_BONE_LENGTHS).max() > 1e-3


def test_the_skeleton_keeps_each_bones_direction_and_sets_its_length():
    rng = np.random.default_rng(3)
    body = rng.standard_normal((4, frames.N_BODY, 3))
    hands = rng.standard_normal((4, 2, frames.N_HAND, 3))
    elbow, wrist = frames.BODY['left_elbow'], frames.BODY['left_wrist']
    body[1, wrist] = body[1, elbow]                      # a bone of length 0
    new_body, new_hands = skeleton.constrain_to_skeleton(body, hands)
    assert np.abs(skeleton.bone_lengths(new_body) - skeleton.REST_BONE_LENGTHS).max() < 1e-6
    for child, parent in (('left_elbow', 'left_shoulder'), ('head_top', 'head_center')):
        c, p = frames.BODY[child], frames.BODY[parent]
        want = body[:, c] - body[:, p]
        got = (new_body[:, c] - new_body[:, p]).astype(np.float64)
        cos = (want * got).sum(-1) / np.linalg.norm(want, axis=-1) / np.linalg.norm(got, axis=-1)
        assert np.all(cos > 1 - 1e-6)
    rest = skeleton.rest_body()
    np.testing.assert_allclose(new_body[1, wrist] - new_body[1, elbow], rest[wrist] - rest[elbow],
                               atol=1e-6)                # it takes the rest pose's direction
    np.testing.assert_array_equal(new_hands[:, 1, 0], new_body[:, frames.BODY['right_wrist']])
    single = skeleton.constrain_to_skeleton(body[2], hands[2])
    np.testing.assert_allclose(single[0], new_body[2], rtol=0, atol=1e-6)   # per frame = batched


def test_bad_input(model):
    gen = streamer.StreamingGenerator(model)
    bad = _features(model, 3)
    bad[1, 4] = np.nan
    with pytest.raises(GestureError, match='NaN'):
        gen.push(bad)
    with pytest.raises(GestureError, match='smoothing'):
        streamer.StreamingGenerator(model, smoothing_mode='gaussian')
    with pytest.raises(GestureError, match='lookahead'):
        streamer.lookahead_frames_from_ms(-5)
    assert streamer.lookahead_frames_from_ms(200) == 3
    gen.flush()
    with pytest.raises(GestureError, match='after flush'):
        gen.push(bad[:1])
