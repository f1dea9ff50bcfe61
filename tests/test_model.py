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


"""The generator, discriminator, receptive field, FLOPs and ONNX export (needs torch)."""

import json

import numpy as np
import onnx
import pytest

torch = pytest.importorskip('torch', reason='torch (the training extra) is not installed')

from gesture_node import frames  # noqa: E402
from gesture_node.errors import GestureError  # noqa: E402
from gesture_node.model import card as card_mod  # noqa: E402
from gesture_node.model import export  # noqa: E402
from gesture_node.model import runtime  # noqa: E402
from gesture_node.model import unet  # noqa: E402
from model_fixtures import make_model, tiny_config  # noqa: E402

LENGTHS = (1, 7, 8, 9, 63, 64, 1000)


@pytest.fixture(scope='module')
def default_export(tmp_path_factory):
    """Export the default configuration with random weights; return (torch module, path)."""
    config = unet.ModelConfig()
    path = str(tmp_path_factory.mktemp('default') / 'default_random.onnx')
    export.export_random_model(config, path, seed=3)
    return export.random_generator(config, seed=3), path


def test_config_round_trips_through_json():
    config = unet.ModelConfig.paper()
    again = unet.ModelConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
    assert config.out_dims() == {'face': frames.FACE_DIM, 'body': frames.BODY_DIM,
                                 'hands': frames.HANDS_DIM}


@pytest.mark.parametrize('bad, message', [
    ({'encoder_widths': [8] * 7}, 'encoder_widths must be 8'),
    ({'decoder_widths': [8] * 6 + [0]}, 'decoder_widths must be 7'),
    ({'out_kernel': 2}, 'out_kernel'),
    ({'depth': 3}, 'unknown keys'),
])
def test_bad_config_is_refused(bad, message):
    with pytest.raises(GestureError, match=message):
        unet.ModelConfig.from_dict({**unet.ModelConfig().to_dict(), **bad})


def test_pad_to_multiple_pads_zeros_at_the_end_only():
    x = torch.arange(1, 2 * 3 * 9 + 1, dtype=torch.float32).reshape(2, 3, 9)
    y = unet.pad_to_multiple(x, 8)
    assert y.shape == (2, 3, 16)
    assert torch.equal(y[..., :9], x) and not y[..., 9:].any()
    assert unet.pad_to_multiple(x[..., :8], 8).shape[-1] == 8


@pytest.mark.parametrize('t', LENGTHS[:-1])
def test_generator_output_shapes(t):
    g = unet.Generator(tiny_config()).eval()
    with torch.no_grad():
        face, body, hands = g(torch.randn(2, 28, t))
    assert face.shape == (2, 52, t) and body.shape == (2, 42, t) and hands.shape == (2, 126, t)


def test_flops_per_frame_matches_the_convolutions_actually_run():
    for config in (unet.ModelConfig(), tiny_config(out_kernel=3)):
        g = unet.Generator(config).eval()
        counted = []

        def hook(module, inputs, output):
            counted.append(2.0 * output.numel() * module.in_channels * module.kernel_size[-1])
        handles = [m.register_forward_hook(hook) for m in g.modules()
                   if isinstance(m, torch.nn.Conv2d)]
        t = 64
        with torch.no_grad():
            g(torch.randn(1, config.in_dim, t))
        for h in handles:
            h.remove()
        assert sum(counted) / t == pytest.approx(unet.flops_per_frame(config))


def test_default_is_slim_and_paper_is_wider():
    default, paper = unet.ModelConfig(), unet.ModelConfig.paper()
    assert 1e6 <= unet.flops_per_frame(default) <= 3e6
    assert unet.flops_per_frame(paper) > 4 * unet.flops_per_frame(default)
    assert unet.count_parameters(unet.Generator(paper)) > unet.count_parameters(
        unet.Generator(default))


def test_receptive_field_analytic_value():
    assert unet.receptive_field(unet.ModelConfig()) == 66
    assert unet.receptive_field(tiny_config(out_kernel=3)) == 67
    # Depends on the architecture only, never on the widths.
    assert unet.receptive_field(unet.ModelConfig.paper()) == 66


def _linear_twin(config):
    """
    Build the generator's graph with ReLU -> identity, max -> average pooling, weights > 0.

    Its input -> output support is exactly the architecture's (nothing cancels or is masked),
    so it shows whether the analytic spans are tight.
    """
    g = unet.Generator(config).eval()
    g.encoder.pool = torch.nn.AvgPool2d((1, 2))
    for block in g.modules():
        if isinstance(block, torch.nn.Sequential):
            block[2] = torch.nn.Identity()
    with torch.no_grad():
        for conv in g.modules():
            if isinstance(conv, torch.nn.Conv2d):
                conv.weight.abs_()
    return g


@pytest.mark.parametrize('out_kernel', [1, 3])
def test_receptive_field_spans_are_exact(out_kernel):
    config = tiny_config(out_kernel=out_kernel)
    g = _linear_twin(config)
    x = torch.zeros(1, 28, 400, requires_grad=True)
    out = g(x)
    reach = 0
    for t in range(128, 128 + unet.POOLING_FACTOR):
        grad, = torch.autograd.grad(sum(o[0, :, t].sum() for o in out), x, retain_graph=True)
        support = (grad[0].abs().sum(0) > 0).nonzero()[:, 0]
        assert (int(support.min()), int(support.max())) == unet.dependency_span(config, t)
        reach = max(reach, t - int(support.min()), int(support.max()) - t)
    assert reach == unet.receptive_field(config)


@pytest.mark.parametrize('out_kernel', [1, 3])
def test_receptive_field_holds_for_a_trained_like_network(out_kernel):
    """Random weights, BN in eval mode with non-trivial running statistics."""
    config = tiny_config(out_kernel=out_kernel)
    r = unet.receptive_field(config)
    g = export.random_generator(config, seed=1)
    n = 4 * r + 40                                   # room for [t - R, t + R] for every phase
    base = torch.randn(1, 28, n)
    targets = [2 * r - 4 + phase for phase in range(unet.POOLING_FACTOR)]
    with torch.no_grad():
        ref = g(base)
        outside = base.repeat(len(targets), 1, 1)
        inside = base.repeat(len(targets), 1, 1)
        for i, t in enumerate(targets):
            mask = torch.ones(n, dtype=torch.bool)
            mask[t - r:t + r + 1] = False
            outside[i, :, mask] += 5.0 * torch.randn(28, int(mask.sum()))
            inside[i, :, t - r:t + r + 1] += 5.0 * torch.randn(28, 2 * r + 1)
        far, near = g(outside), g(inside)
        for i, t in enumerate(targets):
            for a, c, b in zip(far, near, ref):
                np.testing.assert_allclose(a[i, :, t], b[0, :, t], rtol=1e-5, atol=1e-5)
                assert float((c[i, :, t] - b[0, :, t]).abs().max()) > 1e-3


def test_aligned_windows_reproduce_the_full_run():
    """What chunked and streamed inference rely on: windows on the pooling grid."""
    config = tiny_config()
    r, p = unet.receptive_field(config), unet.POOLING_FACTOR
    g = export.random_generator(config, seed=2)
    x = torch.randn(1, 28, 400)
    with torch.no_grad():
        full = g(x)
        for a, b in ((0, 150), (40, 301), (96, 400), (200, 337)):
            assert a % p == 0
            part = g(x[..., a:b])
            keep = range(a + r if a else 0, b - r if b < 400 else 400)
            for u, v in zip(part, full):
                np.testing.assert_allclose(u[0, :, keep.start - a:keep.stop - a],
                                           v[0, :, keep.start:keep.stop], rtol=1e-5, atol=1e-5)


def test_discriminator_logits_and_probability():
    config = tiny_config()
    d = unet.Discriminator(config)
    mfcc, body, hands = torch.randn(4, 28, 64), torch.randn(4, 42, 64), torch.randn(4, 126, 64)
    logits = d(mfcc, body, hands)
    assert logits.shape == (4,)
    p = d.probability(mfcc, body, hands)
    assert torch.allclose(p, torch.sigmoid(logits)) and bool(((p > 0) & (p < 1)).all())
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, torch.ones(4))
    loss.backward()
    assert d.blocks[0][0].weight.grad.abs().sum() > 0


@pytest.mark.parametrize('t', LENGTHS)
def test_onnxruntime_matches_torch(default_export, t):
    g, path = default_export
    m = runtime.GestureModel.load(path)
    x = np.random.default_rng(t).standard_normal((t, 28)).astype(np.float32)
    with torch.no_grad():
        want = [o[0].numpy().T for o in g(torch.from_numpy(x.T[None].copy()))]
    got = m._run_window(x)
    for a, b in zip(got, want):
        assert a.shape == b.shape == (t, a.shape[1])
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(np.abs(b).max()))


def test_exported_graph_interface(default_export):
    _, path = default_export
    graph = onnx.load(path)
    onnx.checker.check_model(graph)
    assert graph.opset_import[0].version == export.OPSET
    assert [i.name for i in graph.graph.input] == ['mfcc']
    assert [o.name for o in graph.graph.output] == ['face', 'body', 'hands']
    for value in list(graph.graph.input) + list(graph.graph.output):
        dims = value.type.tensor_type.shape.dim
        assert dims[2].dim_param == 'frames'
    assert [d.dim_value for d in graph.graph.output[2].type.tensor_type.shape.dim][1] == 126
    card, data = card_mod.load_model_files(path)
    assert card['receptive_field'] == 66 and card['pooling_factor'] == 8
    assert card['model_config'] == unet.ModelConfig().to_dict()


def test_generator_loaded_back_from_onnx_computes_the_same(default_export):
    g, path = default_export
    back = export.load_generator_from_onnx(path)
    x = torch.randn(1, 28, 77)
    with torch.no_grad():
        for a, b in zip(back(x), g(x)):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)


def test_export_restores_training_mode_and_refuses_bad_paths(tmp_path):
    config = tiny_config()
    g = unet.Generator(config).train()
    input_norm, output_norm = export.plausible_normalization()
    card = export.export_onnx(g, config, tmp_path / 'm.onnx', input_norm, output_norm,
                              training_info={'iterations': 0}, metrics={'l1': 1.0})
    assert g.training
    assert card['training'] == {'iterations': 0} and card['metrics'] == {'l1': 1.0}
    assert json.loads((tmp_path / 'm.json').read_text())['onnx_sha256'] == card['onnx_sha256']
    with pytest.raises(GestureError, match='must end in .onnx'):
        export.export_onnx(g, config, tmp_path / 'm.pt', input_norm, output_norm)


def test_model_fixture_helper_is_usable(tmp_path):
    path = make_model(tmp_path, name='helper', seed=5)
    m = runtime.GestureModel.load(path)
    assert m.card['name'] == 'helper' and m.receptive_field == 66
    assert len(m.generate(np.zeros((10, 28), np.float32))) == 10
