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


"""onnxruntime inference, the model card's refusals and the smoothing filters."""

import json
import os
import shutil
import subprocess
import sys

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import scipy.ndimage

from gesture_node import frames
from gesture_node import smoothing
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from model_fixtures import tiny_model  # noqa: F401


@pytest.fixture(scope='module')
def model(tiny_model):  # noqa: F811
    return runtime.GestureModel.load(tiny_model)


def _features(t, seed=0):
    return np.random.default_rng(seed).standard_normal((t, 28)).astype(np.float32)


# -- inference ---------------------------------------------------------------------------


def test_model_attributes(model):
    assert model.receptive_field == 66 and model.pooling_factor == 8 and model.input_dim == 28
    assert model.chunk_frames == runtime.DEFAULT_CHUNK_FRAMES
    assert {k: len(v) for k, v in model.output_normalizers.items()} == {
        'face': 52, 'body': 42, 'hands': 126}
    assert model.card['name'] == 'tiny'


@pytest.mark.parametrize('t', [1, 7, 8, 9, 63, 64, 1000])
def test_run_normalized_any_length_physical_units(model, t):
    face, body, hands = model.run_normalized(_features(t, t))
    assert face.shape == (t, 52) and body.shape == (t, 42) and hands.shape == (t, 126)
    assert face.dtype == body.dtype == hands.dtype == np.float32
    assert face.min() >= 0.0 and face.max() <= 1.0
    raw = model._run_window(_features(t, t))
    np.testing.assert_allclose(body, model.output_normalizers['body'].invert(raw[1]), rtol=1e-6)


def test_chunked_long_input_equals_a_single_run(model):
    x = _features(20000, 1)
    single = model.run_normalized(x, chunk_frames=20000)
    for chunk in (4096, 1000, 64):
        chunked = model.run_normalized(x, chunk_frames=chunk)
        for a, b in zip(chunked, single):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_chunk_size_must_sit_on_the_pooling_grid(model):
    with pytest.raises(GestureError, match='multiple of 8'):
        model.run_normalized(_features(100), chunk_frames=100)


def test_generate_normalises_and_smooths_body_and_hands_not_face(model):
    mfcc = 3.0 * _features(300, 2) + 1.0
    seq = model.generate(mfcc, on_skeleton=False)
    assert isinstance(seq, frames.GestureSequence) and len(seq) == 300
    face, body, hands = model.run_normalized(model.input_normalizer.apply(mfcc))
    out_face, out_body, out_hands = seq.decoder_vectors()
    np.testing.assert_array_equal(out_face, face)
    np.testing.assert_allclose(out_body, smoothing.smooth_offline(body, 1.5), atol=1e-6)
    np.testing.assert_allclose(out_hands, smoothing.smooth_offline(hands, 1.5), atol=1e-6)
    assert np.abs(np.diff(out_body, axis=0)).mean() < np.abs(np.diff(body, axis=0)).mean()


def test_generate_one_frame(model):
    assert len(model.generate(np.zeros((1, 28), np.float32))) == 1


@pytest.mark.parametrize('bad, message', [
    (np.zeros((0, 28)), 'no frames'),
    (np.zeros((10, 13)), r'expected \(T, 28\)'),
    (np.zeros(28), r'expected \(T, 28\)'),
    (np.full((5, 28), np.nan), 'NaN or inf'),
])
def test_bad_features_are_refused(model, bad, message):
    with pytest.raises(GestureError, match=message):
        model.generate(bad)


def test_session_options(tiny_model):  # noqa: F811
    m = runtime.GestureModel.load(tiny_model, threads=2)
    options = m.session.get_session_options()
    assert options.intra_op_num_threads == 2
    assert options.execution_mode == runtime.ort.ExecutionMode.ORT_SEQUENTIAL
    assert options.graph_optimization_level == runtime.ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    for pool in ('intra_op', 'inter_op'):      # an idle node must not spin a thread pool
        assert options.get_session_config_entry(f'session.{pool}.allow_spinning') == '0'
    with pytest.raises(GestureError, match='threads'):
        runtime.GestureModel.load(tiny_model, threads=0)


def test_default_model_path(tmp_path, monkeypatch):
    empty, full = tmp_path / 'a', tmp_path / 'b'
    monkeypatch.setattr(runtime, '_model_dirs', lambda: [str(empty), str(full)])
    with pytest.raises(GestureError, match='no model at .*train one with `gesture train` or '
                                           'pass --model'):
        runtime.default_model_path()
    full.mkdir()
    (full / 'default.onnx').write_bytes(b'')
    assert runtime.default_model_path() == str(full / 'default.onnx')


def test_default_model_dirs_include_the_source_tree():
    repo_models = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               'models')
    assert runtime._model_dirs()[0] == repo_models


# -- the model card ----------------------------------------------------------------------


@pytest.fixture
def model_copy(tiny_model, tmp_path):  # noqa: F811
    """Copy the tiny model to a private folder; return (onnx path, json path)."""
    onnx_path = tmp_path / 'copy.onnx'
    shutil.copy(tiny_model, onnx_path)
    shutil.copy(card_mod.card_path(tiny_model), tmp_path / 'copy.json')
    return onnx_path, tmp_path / 'copy.json'


def _edit_card(json_path, edit):
    card = json.loads(json_path.read_text())
    edit(card)
    json_path.write_text(json.dumps(card))


def test_card_fields(tiny_model):  # noqa: F811
    card, data = card_mod.load_model_files(tiny_model)
    assert set(card_mod.REQUIRED_FIELDS) <= set(card)
    assert card['frame_layout']['face_blendshapes'] == list(frames.FACE_BLENDSHAPES)
    assert card['fps'] == 15 and card['features']['feature_dim'] == 28
    assert card['features']['sample_rate'] == 16000
    assert card['onnx_sha256'] == card_mod.sha256_bytes(data)
    assert len(card['input_normalization']['mean']) == 28
    assert len(card['output_normalization']['hands']['std']) == 126


def test_refuses_missing_onnx(tmp_path):
    with pytest.raises(GestureError, match='no model at .*nothing.onnx'):
        runtime.GestureModel.load(tmp_path / 'nothing.onnx')


def test_refuses_onnx_without_card(model_copy):
    onnx_path, json_path = model_copy
    json_path.unlink()
    with pytest.raises(GestureError, match='copy.onnx has no model card copy.json beside it'):
        runtime.GestureModel.load(onnx_path)


def test_refuses_changed_onnx(model_copy):
    onnx_path, _ = model_copy
    data = bytearray(onnx_path.read_bytes())
    data[-10] ^= 0xFF
    onnx_path.write_bytes(bytes(data))
    with pytest.raises(GestureError, match='onnx_sha256 mismatch'):
        runtime.GestureModel.load(onnx_path)


def test_refuses_unreadable_json(model_copy):
    onnx_path, json_path = model_copy
    json_path.write_text(json_path.read_text()[:200])
    with pytest.raises(GestureError, match='unreadable model card'):
        runtime.GestureModel.load(onnx_path)


def _swap_first_joints(card):
    joints = card['frame_layout']['body_joints']
    joints[0], joints[1] = joints[1], joints[0]


@pytest.mark.parametrize('edit, message', [
    (lambda c: c.pop('receptive_field'), 'lacks receptive_field'),
    (lambda c: [c.pop('metrics'), c.pop('fps')], 'lacks fps, metrics'),
    (_swap_first_joints, 'frame layout differs .*body_joints'),
    (lambda c: c['frame_layout'].pop('hand_joints'), 'frame layout differs .*hand_joints'),
    (lambda c: c.update(fps=30), 'runs at 30 fps'),
    (lambda c: c['features'].update(n_mels=80), 'other audio features'),
    (lambda c: c.update(format_version=99), 'format_version 99'),
    (lambda c: c['input_normalization']['std'].pop(), 'input_normalization'),
    (lambda c: c['output_normalization']['face']['mean'].pop(), 'face output normalisation'),
    (lambda c: c['output_normalization'].pop('hands'), 'hands output normalisation'),
    (lambda c: c.update(receptive_field=-1), 'receptive_field'),
    (lambda c: c.update(training=[]), 'training must be a JSON object'),
    (lambda c: c.update(smoothing={'sigma': -1}), 'smoothing must be'),
    (lambda c: c.update(smoothing=1.5), 'smoothing must be'),
])
def test_refuses_bad_cards(model_copy, edit, message):
    onnx_path, json_path = model_copy
    _edit_card(json_path, edit)
    with pytest.raises(GestureError, match=message):
        runtime.GestureModel.load(onnx_path)


def test_refuses_a_corrupt_onnx_with_a_matching_card(model_copy):
    onnx_path, json_path = model_copy
    onnx_path.write_bytes(b'not an onnx graph')
    _edit_card(json_path, lambda c: c.update(onnx_sha256=card_mod.sha256_bytes(
        b'not an onnx graph')))
    with pytest.raises(GestureError, match='not a loadable ONNX model'):
        runtime.GestureModel.load(onnx_path)


def test_write_card_checks_before_writing(tmp_path, tiny_model):  # noqa: F811
    card, _ = card_mod.load_model_files(tiny_model)
    del card['pooling_factor']
    with pytest.raises(GestureError, match='lacks pooling_factor'):
        card_mod.write_card(tmp_path / 'x.json', card)
    assert not (tmp_path / 'x.json').exists()


# -- smoothing ---------------------------------------------------------------------------


def test_the_cards_smoothing_is_the_one_offline_streaming_and_live_use(model_copy):
    from gesture_node.stream import gesture_stream
    from gesture_node.stream import streamer
    onnx_path, json_path = model_copy
    plain = runtime.GestureModel.load(onnx_path)
    assert plain.smoothing_sigma == smoothing.DEFAULT_SIGMA == 1.5   # export records 1.5
    assert plain.card['smoothing'] == {'sigma': 1.5}
    _edit_card(json_path, lambda c: c.update(smoothing={'sigma': 0.75, 'note': 'chosen'}))
    sharp = runtime.GestureModel.load(onnx_path)
    assert sharp.smoothing_sigma == 0.75
    mfcc = _features(120, seed=3)
    np.testing.assert_allclose(sharp.generate(mfcc).body, plain.generate(mfcc, sigma=0.75).body)
    assert np.abs(sharp.generate(mfcc).body - plain.generate(mfcc).body).max() > 1e-4
    streamed, gen = streamer.stream_features(sharp, mfcc, block_frames=7)
    assert gen.sigma == 0.75 and gen.smoothing_delay == 3        # ceil(3 x 0.75)
    np.testing.assert_allclose(streamed.body, sharp.generate(mfcc).body, atol=1e-4)
    live = gesture_stream.GestureStream(sharp, 'live')          # causal, the card's sigma
    assert live.algorithmic_latency_s == pytest.approx(
        live.lookahead_frames / frames.FPS + live.mfcc_latency_s)
    scheduled = gesture_stream.GestureStream(sharp, 'scheduled')
    assert scheduled.algorithmic_latency_s == pytest.approx(
        (sharp.lookahead + 3) / frames.FPS + scheduled.mfcc_latency_s)
    assert gesture_stream.scheduled_lookahead_s(sharp.card) == pytest.approx(
        (sharp.lookahead + 3) / frames.FPS)
    causal = streamer.StreamingGenerator(sharp, 2, 'causal')
    assert causal._smoother.radius == 3                         # a half-Gaussian of 0.75


def test_gaussian_kernel():
    w = smoothing.gaussian_kernel(1.5)
    assert len(w) == 11 and w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w, w[::-1])
    assert np.argmax(w) == 5
    assert len(smoothing.gaussian_kernel(0.0)) == 1
    with pytest.raises(GestureError, match='sigma'):
        smoothing.gaussian_kernel(-1.0)


def test_offline_smoothing_matches_scipy_nearest():
    x = np.random.default_rng(0).standard_normal((200, 6))
    want = scipy.ndimage.gaussian_filter1d(x, 1.5, axis=0, mode='nearest', truncate=3.0)
    np.testing.assert_allclose(smoothing.smooth_offline(x, 1.5), want, atol=1e-12)
    assert smoothing.smooth_offline(x.astype(np.float32)).dtype == np.float32
    np.testing.assert_array_equal(smoothing.smooth_offline(x, 0.0), x)


def test_smooth_sequence_leaves_the_face_alone():
    rng = np.random.default_rng(1)
    seq = frames.GestureSequence(body=rng.standard_normal((30, 13, 3)),
                                 head_rotation=rng.standard_normal((30, 3)),
                                 hands=rng.standard_normal((30, 2, 21, 3)),
                                 face=rng.random((30, 52)))
    out = smoothing.smooth_sequence(seq)
    np.testing.assert_array_equal(out.face, seq.face)
    np.testing.assert_allclose(out.head_rotation, smoothing.smooth_offline(seq.head_rotation),
                               atol=1e-6)
    np.testing.assert_allclose(out.hands.reshape(30, -1),
                               smoothing.smooth_offline(seq.hands.reshape(30, -1)), atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(length=st.integers(1, 60), sizes=st.lists(st.integers(1, 13), min_size=1, max_size=20),
       sigma=st.sampled_from([0.0, 0.7, 1.5, 2.0]))
def test_centered_streaming_equals_offline(length, sizes, sigma):
    x = np.random.default_rng(length).standard_normal((length, 4)).astype(np.float32)
    s = smoothing.CenteredStreamingSmoother(4, sigma)
    out, i, k = [], 0, 0
    while i < length:
        n = sizes[k % len(sizes)]
        k += 1
        assert s.push(x[i:i]).shape == (0, 4)         # empty pushes are fine
        got = s.push(x[i:i + n])
        i += n
        # frame t is out exactly when frame t + radius has arrived
        assert sum(map(len, out)) + len(got) == max(0, min(i, length) - s.radius)
        out.append(got)
    out.append(s.flush())
    np.testing.assert_allclose(np.concatenate(out), smoothing.smooth_offline(x, sigma),
                               atol=1e-6)


def test_centered_streaming_flush_resets_and_empty_flush():
    s = smoothing.CenteredStreamingSmoother(2)
    assert s.flush().shape == (0, 2)
    a = np.arange(20, dtype=np.float64).reshape(10, 2)
    first = np.concatenate([s.push(a), s.flush()])
    second = np.concatenate([s.push(a), s.flush()])
    np.testing.assert_array_equal(first, second)
    with pytest.raises(GestureError, match=r'\(T, 2\)'):
        s.push(np.zeros((3, 5)))


def test_causal_smoother_zero_latency_and_causal():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((50, 3))
    s = smoothing.CausalSmoother(3)
    out = np.concatenate([s.push(x[i:i + 7]) for i in range(0, 50, 7)])
    assert out.shape == x.shape                       # every frame out as soon as it is in
    changed = x.copy()
    changed[30:] += 10.0
    s2 = smoothing.CausalSmoother(3)
    np.testing.assert_array_equal(s2.push(changed)[:30], out[:30])
    assert s.flush().shape == (0, 3)


def test_causal_smoother_passes_constants_and_lags_a_ramp_by_its_group_delay():
    s = smoothing.CausalSmoother(2)
    np.testing.assert_allclose(s.push(np.full((20, 2), 3.25)), 3.25)
    ramp = np.arange(40, dtype=np.float64)[:, None].repeat(2, axis=1)
    s = smoothing.CausalSmoother(2)
    y = s.push(ramp)
    assert 0.8 < s.group_delay < 1.0                  # 0.91 frames (61 ms) for sigma 1.5
    np.testing.assert_allclose(y[10:], ramp[10:] - s.group_delay, atol=1e-12)


def test_stroke_emphasis_is_causal_blockwise_and_keeps_still_and_slow_motion():
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.standard_normal((90, 4)), axis=0)
    whole = smoothing.StrokeEmphasis(4, 0.5, 0.6).push(x)
    blocks = smoothing.StrokeEmphasis(4, 0.5, 0.6)
    np.testing.assert_array_equal(
        np.concatenate([blocks.push(x[i:i + 7]) for i in range(0, 90, 7)]), whole)
    changed = x.copy()
    changed[50:] += 3.0
    np.testing.assert_array_equal(smoothing.StrokeEmphasis(4, 0.5, 0.6).push(changed)[:50],
                                  whole[:50])
    np.testing.assert_allclose(smoothing.StrokeEmphasis(2, 0.8, 0.6).push(np.full((30, 2), 1.5)),
                               1.5, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(smoothing.StrokeEmphasis(4, 0.0, 0.6).push(x), x)
    step = np.concatenate([np.zeros(10), np.ones(200)])[:, None]
    y = smoothing.StrokeEmphasis(1, 0.5, 0.6).push(step)[:, 0]
    assert y[10] == pytest.approx(1.0 + 0.5 * (1.0 - (1 - np.exp(-1 / 9))), abs=1e-12)
    assert abs(y[-1] - 1.0) < 1e-6                      # a hold ends where it was held


def test_stroke_emphasis_scales_fast_motion_and_not_slow_motion():
    t = np.arange(600) / 15.0

    def amplitude(hz):
        y = smoothing.StrokeEmphasis(1, 0.5, 0.6).push(np.sin(2 * np.pi * hz * t)[:, None])
        return np.abs(y[300:, 0]).max()
    assert amplitude(0.05) < 1.05                       # a slow drift is left as it is
    assert 1.4 < amplitude(3.0) < 1.5                   # a stroke of 3 Hz: about 1 + gain


@pytest.mark.parametrize('gain, seconds, words', [
    (-0.1, 0.6, 'gain must be a number >= 0'), (float('nan'), 0.6, 'gain must be'),
    (0.5, 0.0, 'time constant must be > 0 s'), (0.5, float('inf'), 'time constant')])
def test_stroke_emphasis_refuses_bad_settings(gain, seconds, words):
    with pytest.raises(GestureError, match=words):
        smoothing.StrokeEmphasis(3, gain, seconds)


def test_the_gesture_node_loads_no_prosody_detector_until_a_model_reads_it():
    """The runtime and gesture node import neither the detector nor scipy.signal (60 MB, 0.6 s)."""
    code = ('import sys\n'
            'import gesture_node.ros.nodes.gesture\n'
            'print(sorted(m for m in ("scipy.signal", "gesture_node.audio.prosody") '
            'if m in sys.modules))\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]'
