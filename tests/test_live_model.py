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

"""The live model: bounded lookahead by construction, backward deltas, its card and limits."""

import numpy as np
import pytest

from audio_helpers import noise_bursts
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.stream import gesture_stream
from gesture_node.stream import streamer
from model_fixtures import load_with_card, make_model, tiny_config, tiny_model  # noqa: F401

torch = pytest.importorskip('torch', reason='torch (the training extra) builds the models')
from gesture_node.model import unet  # noqa: E402,I100  (needs torch)

T0 = 1000.0


@pytest.fixture(scope='module')
def live_model_path(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp('live'), 'live', tiny_config(lookahead=2), seed=3)


@pytest.fixture(scope='module')
def live_model(live_model_path):
    return runtime.GestureModel.load(live_model_path)


# -- features ---------------------------------------------------------------------------------

def test_backward_deltas_are_the_centred_slope_two_frames_later():
    x = noise_bursts(3.0)
    centred, backward = features.mfcc(x), features.mfcc(x, deltas='backward')
    assert backward.shape == centred.shape
    np.testing.assert_array_equal(backward[:, :14], centred[:, :14])
    np.testing.assert_allclose(backward[4:, 14:], centred[2:-2, 14:], atol=1e-6)
    with pytest.raises(GestureError, match='deltas must be one of centered, backward'):
        features.mfcc(x, deltas='forward')


@pytest.mark.parametrize('block', [1, 160, 1067, 5000])
def test_backward_streaming_equals_offline_and_waits_only_for_the_window(block):
    x = noise_bursts(2.5, seed=1)
    stream = features.StreamingMFCC('backward')
    assert stream.latency_samples == features.HALF_WINDOW == 1024
    rows, emitted_at = [], []
    for i in range(0, len(x), block):
        got = stream.push(x[i:i + block])
        emitted_at += [min(len(x), i + block)] * len(got)
        rows.append(got)
    rows.append(stream.flush())
    np.testing.assert_allclose(np.concatenate(rows), features.mfcc(x, 'backward'), atol=1e-5)
    # each row comes out with the block that completes its window, never later
    lag = np.array(emitted_at) - features.frame_centres(len(emitted_at))
    assert lag.min() >= features.HALF_WINDOW and lag.max() < features.HALF_WINDOW + block


# -- the network ------------------------------------------------------------------------------

@pytest.mark.parametrize('lookahead', [0, 1, 2, 3])
def test_live_network_never_reads_past_its_lookahead(lookahead):
    config = tiny_config(lookahead=lookahead)
    past, future = unet.context(config)
    assert future == lookahead == unet.lookahead_frames(config)
    assert unet.receptive_field(config) == past > 100
    g = unet.Generator(config).eval()
    for block in g.modules():             # linear twin: nothing cancels, supports are exact
        if isinstance(block, torch.nn.Sequential):
            block[2] = torch.nn.Identity()
    g.encoder.pool = torch.nn.AvgPool2d((1, 2))
    with torch.no_grad():
        for conv in g.modules():
            if isinstance(conv, torch.nn.Conv2d):
                conv.weight.abs_()
    x = torch.zeros(1, 28, 400, requires_grad=True)
    out = g(x)
    for t in range(200, 208):
        grad, = torch.autograd.grad(sum(o[0, :, t].sum() for o in out), x, retain_graph=True)
        support = (grad[0].abs().sum(0) > 0).nonzero()[:, 0]
        assert (int(support.min()), int(support.max())) == unet.dependency_span(config, t)
        assert int(support.max()) - t <= lookahead


def test_make_live_keeps_the_symmetric_kernels_and_folds_the_causal_ones():
    symmetric = unet.Generator(tiny_config()).eval()
    live = unet.make_live(symmetric, 2)
    assert live.config.lookahead == 2 and live.config.deltas == 'backward'
    pairs = [(a, b) for a, b in zip(symmetric.modules(), live.modules())
             if isinstance(b, unet.TimeConv)]
    kept = [b for _, b in pairs if b.pads == (1, 1)]
    assert len(kept) == 2 and len(pairs) == 8 + 3 * 7
    for a, b in pairs:
        w, v = a.weight.detach(), b.weight.detach()
        if b.pads == (1, 1):
            assert torch.equal(w, v)
        else:
            assert torch.equal(v[..., 0], torch.zeros_like(v[..., 0]))
            assert torch.equal(v[..., 1], w[..., 0])
            assert torch.allclose(v[..., 2], w[..., 1] + w[..., 2])
    with pytest.raises(GestureError, match='already a live model'):
        unet.make_live(live, 1)


@pytest.mark.parametrize('bad', [-2, 4, 1.5, True])
def test_lookahead_must_be_symmetric_or_a_few_frames(bad):
    with pytest.raises(GestureError, match='lookahead must be -1'):
        tiny_config(lookahead=bad)


# -- the card ---------------------------------------------------------------------------------

def test_live_card_records_its_lookahead_and_deltas(live_model_path, live_model):
    card, _ = card_mod.load_model_files(live_model_path)
    assert card['lookahead'] == 2 and card['receptive_field'] == 130
    assert card['features']['deltas'] == 'backward'
    assert live_model.live and live_model.lookahead == 2 and live_model.deltas == 'backward'
    assert runtime.card_deltas_of(live_model_path) == 'backward'


def test_a_card_from_before_live_models_reads_as_centred_and_symmetric(tiny_model):  # noqa: F811
    card, _ = card_mod.load_model_files(tiny_model)
    card = dict(card)
    card.pop('lookahead')
    card['features'] = {k: v for k, v in card['features'].items() if k != 'deltas'}
    card_mod.check_card(card, 'old card')
    assert card_mod.card_lookahead(card) == card['receptive_field'] == 66
    assert card_mod.card_deltas(card) == 'centered' and not card_mod.is_live(card)


@pytest.mark.parametrize('change, words', [
    ({'lookahead': 131}, 'lookahead must be an integer in 0..receptive_field'),
    ({'lookahead': -1}, 'lookahead must be an integer'),
    ({'features_deltas': 'forward'}, 'features.deltas must be one of centered, backward'),
])
def test_a_bad_live_card_is_one_clear_error(live_model_path, tmp_path, change, words):
    card, data = card_mod.load_model_files(live_model_path)
    if 'features_deltas' in change:
        card['features']['deltas'] = change['features_deltas']
    else:
        card.update(change)
    with pytest.raises(GestureError, match=words):
        load_with_card(card, data, tmp_path)


# -- streaming --------------------------------------------------------------------------------

@pytest.mark.parametrize('lookahead, block', [(None, 1), (2, 7), (5, 3)])
def test_live_model_streams_exactly_at_its_own_lookahead(live_model, lookahead, block):
    mfcc = live_model.features(noise_bursts(20.0, seed=2))     # longer than the past context
    raw = live_model.run_normalized(live_model.input_normalizer.apply(mfcc))
    gen = streamer.StreamingGenerator(live_model, lookahead, smoothing_mode='none',
                                      on_skeleton=False)
    assert gen.exact and gen.lookahead == (2 if lookahead is None else lookahead)
    parts = [gen.push(mfcc[i:i + block]) for i in range(0, len(mfcc), block)] + [gen.flush()]
    for name, want in zip(('face', 'body', 'hands'), raw):
        got = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_live_model_refuses_a_lookahead_below_its_minimum(live_model):
    with pytest.raises(GestureError, match='its minimum is 133 ms'):
        streamer.StreamingGenerator(live_model, 1)
    with pytest.raises(GestureError, match='its minimum is 133 ms'):
        gesture_stream.GestureStream(live_model, 'live', lookahead_ms=60.0)


def test_live_graph_setting_must_match_the_card(live_model):
    with pytest.raises(GestureError, match='streams with 133 ms of lookahead, but lookahead_ms '
                                           'is 300'):
        gesture_stream.GestureStream(live_model, 'live', lookahead_ms=300.0)
    auto = gesture_stream.GestureStream(live_model, 'live')
    assert auto.lookahead_frames == 2 and auto.exact
    assert auto.algorithmic_latency_s == pytest.approx(2 / 15 + 1024 / 16000)
    explicit = gesture_stream.GestureStream(live_model, 'live', lookahead_ms=133.0)
    assert explicit.lookahead_frames == 2
    with pytest.raises(GestureError, match='scheduled mode .* takes an offline model'):
        gesture_stream.GestureStream(live_model, 'scheduled')


def test_offline_model_in_live_mode_keeps_300_ms_by_default(tiny_model):  # noqa: F811
    model = runtime.GestureModel.load(tiny_model)
    stream = gesture_stream.GestureStream(model, 'live')
    assert stream.lookahead_frames == 5 and not stream.exact
    assert stream.algorithmic_latency_s == pytest.approx(5 / 15 + 3158 / 16000)
    assert gesture_stream.GestureStream(model, 'live', lookahead_ms=0.0).lookahead_frames == 0


def test_live_mode_picks_the_bundled_live_model():
    assert runtime.model_path_for('live').endswith('live.onnx')
    assert runtime.model_path_for('scheduled').endswith('default.onnx')
    assert runtime.model_path_for('live', 'x.onnx') == 'x.onnx'
    assert runtime.resolve_deltas('auto') == 'backward'
    assert runtime.resolve_deltas('centered') == 'centered'
    with pytest.raises(GestureError, match='deltas must be one of auto, centered, backward'):
        runtime.resolve_deltas('both')


# -- the lookahead curve ----------------------------------------------------------------------

def test_lookahead_curve_rows(tiny_model, live_model_path, tmp_path):  # noqa: F811
    from gesture_node.audio import io
    from gesture_node.bench import lookahead_curve
    wav = tmp_path / 'speech.wav'
    io.write_wav(wav, noise_bursts(4.0, seed=5).astype(np.float32), features.SAMPLE_RATE)
    curve = lookahead_curve.run_curve([tiny_model, live_model_path], [wav])
    rows = {(r['model'], r['lookahead_ms']): r for r in curve['rows']}
    assert len(curve['rows']) == 2 * (len(lookahead_curve.LOOKAHEADS) + 1)
    assert curve['speech_seconds'] == 4.0
    assert 'below the minimum of this live model (133 ms)' in rows[('live', 0.0)]['note']
    assert 'note' in rows[('live', 66.7)]
    for ms in (133.3, 200.0, 333.3, 666.7):
        live = rows[('live', ms)]
        assert live['exact'] and live['wrist_cm'] < 1e-3
    assert rows[('live', 133.3)]['algorithmic_ms'] == pytest.approx(133.33 + 64.0, abs=0.1)
    offline = rows[('tiny', 0.0)]
    assert not offline['exact'] and offline['wrist_cm'] > 0
    assert offline['algorithmic_ms'] == pytest.approx(3158 / 16.0, abs=0.1)
    for r in curve['rows']:
        if 'note' not in r and r['lookahead_ms'] != 'exact':
            assert r['latency_ms_p95'] >= r['latency_ms_p50'] >= r['algorithmic_ms']
    table = lookahead_curve.format_table(curve)
    assert table.count('\n') == len(curve['rows']) + 1 and '| live | exact |' in table
