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
Export a trained generator to ``NAME.onnx`` + its model card ``NAME.json`` (needs torch).

The graph: input ``mfcc`` (batch, 28, frames) normalised features, outputs ``face``, ``body``,
``hands`` (batch, C, frames) in normalised target units; opset 17, "frames" dynamic, the
pad-to-a-multiple-of-8 and the crop back inside the graph. BatchNorm is folded into the convs.
The export is checked with onnx.checker and against the torch model on onnxruntime before the
files are written.
"""

import os
import tempfile
import warnings

import numpy as np
import onnx
import onnxruntime as ort
import torch

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import unet as model_mod

OPSET = 17
INPUT_NAME = 'mfcc'
OUTPUT_NAMES = model_mod.DECODERS       # ('face', 'body', 'hands')
EXPORT_FRAMES = 64                      # length of the tracing input (any multiple of 8)
CHECK_FRAMES = 37                       # a length that is not a multiple of 8


def _onnx_bytes(generator, config):
    device = next(generator.parameters()).device
    dummy = torch.zeros(1, config.in_dim, EXPORT_FRAMES, device=device)
    dynamic = {name: {0: 'batch', 2: 'frames'} for name in (INPUT_NAME,) + OUTPUT_NAMES}
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter('ignore')     # the TorchScript exporter's deprecation chatter
        path = os.path.join(tmp, 'model.onnx')
        torch.onnx.export(generator, (dummy,), path, dynamo=False, opset_version=OPSET,
                          input_names=[INPUT_NAME], output_names=list(OUTPUT_NAMES),
                          dynamic_axes=dynamic, do_constant_folding=True)
        onnx.checker.check_model(path, full_check=True)
        with open(path, 'rb') as f:
            return f.read()


def _check_against_torch(generator, config, data):
    """Run both on one random input; raise if onnxruntime disagrees with torch."""
    x = np.random.default_rng(0).standard_normal((1, config.in_dim, CHECK_FRAMES))
    x = x.astype(np.float32)
    session = ort.InferenceSession(data, providers=['CPUExecutionProvider'])
    got = session.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
    device = next(generator.parameters()).device
    with torch.no_grad():
        want = [t.cpu().numpy() for t in generator(torch.from_numpy(x).to(device))]
    for name, a, b in zip(OUTPUT_NAMES, got, want):
        scale = max(1.0, float(np.abs(b).max()))
        if a.shape != b.shape or float(np.abs(a - b).max()) > 1e-3 * scale:
            raise GestureError(f'ONNX export: {name} output differs from torch')


def export_onnx(generator, config, path, input_norm, output_norm, training_info=None,
                metrics=None, name=None, receptive_field=None, pooling_factor=None,
                smoothing=None):
    """
    Write ``path`` (NAME.onnx) and its card NAME.json; return the card dict.

    ``input_norm``: a features.FeatureNormalizer (or its to_dict()); ``output_norm``: a dict
    face/body/hands -> card.TargetNormalizer (or its to_dict()). ``receptive_field`` and
    ``pooling_factor`` default to the U-Net's (model.receptive_field(config), POOLING_FACTOR);
    other networks with the same inputs and outputs (the LSTM baseline) pass their own.
    ``smoothing``: the card's smoothing entry (None: σ 1.5 frames).
    """
    path = os.fspath(path)
    if not path.endswith('.onnx'):
        raise GestureError(f'model path must end in .onnx, not {path!r}')
    was_training = generator.training
    generator.eval()
    try:
        data = _onnx_bytes(generator, config)
        _check_against_torch(generator, config, data)
    finally:
        generator.train(was_training)
    card = card_mod.make_card(
        name or os.path.splitext(os.path.basename(path))[0], card_mod.sha256_bytes(data),
        config.to_dict(),
        model_mod.receptive_field(config) if receptive_field is None else int(receptive_field),
        model_mod.POOLING_FACTOR if pooling_factor is None else int(pooling_factor),
        input_norm, output_norm, training=training_info, metrics=metrics,
        lookahead=model_mod.lookahead_frames(config) if receptive_field is None else None,
        deltas=getattr(config, 'deltas', 'centered'), prosody=getattr(config, 'prosody', False),
        smoothing=smoothing)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    card_mod.check_card(card, card_mod.card_path(path))
    tmp = f'{path}.tmp'
    with open(tmp, 'wb') as f:
        f.write(data)
    os.replace(tmp, path)
    card_mod.write_card(card_mod.card_path(path), card)
    return card


def randomize_batchnorm(module, seed=0):
    """Give every BatchNorm non-trivial affine parameters and running statistics."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                n = m.num_features
                m.running_mean.copy_(0.5 * torch.randn(n, generator=g))
                m.running_var.copy_(0.5 + 1.5 * torch.rand(n, generator=g))
                m.weight.copy_(0.5 + torch.rand(n, generator=g))
                m.bias.copy_(0.2 * torch.randn(n, generator=g))
    return module


def random_generator(config, seed=0):
    """Build a Generator with seeded random weights and BN statistics, in eval mode."""
    torch.manual_seed(seed)
    return randomize_batchnorm(model_mod.Generator(config), seed).eval()


def plausible_normalization(seed=0, feature_dim=features.FEATURE_DIM):
    """Input and output normalisers for a random model: rest pose means, small spreads."""
    rng = np.random.default_rng(seed)
    input_norm = features.FeatureNormalizer(rng.standard_normal(feature_dim),
                                            0.5 + rng.random(feature_dim))
    body, head, hands, _ = skeleton.rest_frame()
    output_norm = {
        'face': card_mod.TargetNormalizer(np.full(frames.FACE_DIM, 0.2),
                                          np.full(frames.FACE_DIM, 0.1), 'face'),
        'body': card_mod.TargetNormalizer(np.concatenate([body.reshape(-1), head]),
                                          np.full(frames.BODY_DIM, 0.05), 'body'),
        'hands': card_mod.TargetNormalizer(hands.reshape(-1),
                                           np.full(frames.HANDS_DIM, 0.03), 'hands'),
    }
    return input_norm, output_norm


def export_random_model(config, path, seed=0):
    """Export a seeded random model (for tests and benchmarks) with its card; return ``path``."""
    input_norm, output_norm = plausible_normalization(seed, config.in_dim)
    input_norm.channel = config.channel()
    export_onnx(random_generator(config, seed), config, path, input_norm, output_norm,
                training_info={'data': 'none: random weights (tests and benchmarks)',
                               'seed': seed},
                name=os.path.splitext(os.path.basename(os.fspath(path)))[0])
    return path


def load_generator_from_onnx(onnx_path, config=None):
    """
    Rebuild a torch Generator that computes what ``onnx_path`` does (BN folded into convs).

    ``config`` defaults to the card's; the Conv weights are taken in graph order, which is the
    order of the Generator's conv modules.
    """
    card, data = card_mod.load_model_files(onnx_path)
    config = config or model_mod.ModelConfig.from_dict(card['model_config'])
    graph = onnx.load_from_string(data).graph
    weights = {t.name: onnx.numpy_helper.to_array(t) for t in graph.initializer}
    convs = [n for n in graph.node if n.op_type == 'Conv']
    generator = model_mod.Generator(config).eval()
    modules = [m for m in generator.modules() if isinstance(m, torch.nn.Conv2d)]
    norms = {id(block[0]): block[1] for block in generator.modules()
             if isinstance(block, torch.nn.Sequential)}
    if len(convs) != len(modules) or any(n.op_type == 'BatchNormalization' for n in graph.node):
        raise GestureError(f'{onnx_path}: graph does not match model config {config}')
    with torch.no_grad():
        for node, conv in zip(convs, modules):
            w = weights.get(node.input[1])
            b = weights.get(node.input[2]) if len(node.input) > 2 else None
            if w is None or tuple(w.shape) != tuple(conv.weight.shape):
                raise GestureError(f'{onnx_path}: conv weights do not match model config')
            conv.weight.copy_(torch.from_numpy(w.copy()))
            bias = torch.from_numpy(b.copy()) if b is not None else torch.zeros(conv.out_channels)
            if id(conv) in norms:               # conv_block: BN becomes "+ bias"
                bn = norms[id(conv)]
                bn.eps = 0.0
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0)
                bn.weight.fill_(1.0)
                bn.bias.copy_(bias)
            else:
                conv.bias.copy_(bias)
    return generator
