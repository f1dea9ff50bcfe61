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
Test helper: a small random generator exported with its model card (needs torch).

Use from any test module::

    from model_fixtures import make_model, tiny_model  # noqa: F401

``tiny_model`` (session-scoped) is the path of ``tiny.onnx`` (its ``tiny.json`` beside it) with
seeded random weights and BatchNorm statistics; ``make_model(folder, ...)`` exports another.
Both skip the test when torch (the optional training extra) is not installed.
"""

import json
import os
import pathlib

import pytest

TINY_WIDTHS = {
    'encoder_widths': (8, 8, 16, 16, 16, 16, 32, 32),
    'decoder_widths': (16, 16, 16, 16, 8, 8, 8),
    'discriminator_widths': (8, 8, 16, 16, 16, 16),
}


def tiny_config(**overrides):
    """Return a narrow ModelConfig (same depth, pooling and receptive field as the default)."""
    pytest.importorskip('torch', reason='torch (the training extra) is needed to build models')
    from gesture_node.model import unet
    return unet.ModelConfig(**{**TINY_WIDTHS, **overrides})


def load_with_card(card, onnx_data, directory):
    """Write ``onnx_data`` with ``card`` (a dict) beside it in ``directory``; load them."""
    from gesture_node.model import runtime
    path = pathlib.Path(directory) / 'm.onnx'
    path.write_bytes(onnx_data)
    path.with_suffix('.json').write_text(json.dumps(card))
    return runtime.GestureModel.load(path)


def make_model(directory, name='tiny', config=None, seed=0):
    """Export a seeded random model to ``directory/NAME.onnx`` (+ card); return its path."""
    config = config or tiny_config()
    from gesture_node.model import export
    return export.export_random_model(config, os.path.join(os.fspath(directory), f'{name}.onnx'),
                                      seed=seed)


@pytest.fixture(scope='session')
def tiny_model(tmp_path_factory):
    """Path of a tiny random model with its card, exported once per test session."""
    return make_model(tmp_path_factory.mktemp('tiny_model'))
