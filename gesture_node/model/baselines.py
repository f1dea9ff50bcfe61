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
The training methods: the paper's model and the baselines it is compared with (needs torch).

The training config's ``method`` picks one:

* ``paper``: Habibie et al. (IVA 2021): the U-Net generator (model.py), L2/L1 regression plus a
  GAN whose discriminator sees the audio features with the body and hand motion.
* ``regression``: direct regression: the same generator, the same losses, no GAN.
* ``lstm``: after Shlizerman et al. (CVPR 2018, "Audio to body dynamics"): one LSTM per
  modality (face, body, hands) from the MFCC frames to that modality, each followed by a linear
  layer, with a time delay of ``delay`` frames: output frame t is read at LSTM step t + delay,
  so it has heard ``delay`` frames of future speech. Regression losses only.
* ``velocity_gan``: after Ginosar et al. (CVPR 2019, Speech2Gesture): the U-Net generator with
  a motion-only discriminator that judges the frame-to-frame velocities of body and hands (no
  audio).

Every generator maps (B, 28, T) normalised MFCC to face (B, 52, T), body (B, 42, T) and hands
(B, 126, T) in normalised target units; every discriminator takes (mfcc, body, hands) and
returns logits (B,). The LSTM exports to ONNX with a dynamic time axis like the U-Net.
"""

from dataclasses import asdict, dataclass, fields

from torch import nn
import torch.nn.functional as F  # noqa: N812

from gesture_node import frames
from gesture_node.errors import GestureError
from gesture_node.model import export
from gesture_node.model import unet as model_mod

METHODS = ('paper', 'regression', 'lstm', 'velocity_gan')
LSTM_TYPE = 'lstm'


@dataclass
class LSTMConfig:
    """Sizes of the LSTM baseline (one LSTM + linear layer per modality)."""

    hidden: int = 200
    layers: int = 1
    delay: int = 6
    in_dim: int = 28
    face_dim: int = frames.FACE_DIM
    body_dim: int = frames.BODY_DIM
    hands_dim: int = frames.HANDS_DIM

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            low = 0 if f.name == 'delay' else 1
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise GestureError(f'lstm config: {f.name} must be an integer >= {low}, '
                                   f'not {value!r}')

    def out_dims(self):
        """Output channels per modality: {'face': 52, 'body': 42, 'hands': 126}."""
        return {'face': self.face_dim, 'body': self.body_dim, 'hands': self.hands_dim}

    def to_dict(self):
        """Return a JSON-ready dict, tagged ``type: lstm`` (a model card's model_config)."""
        return {'type': LSTM_TYPE, **asdict(self)}


class LSTMGenerator(nn.Module):
    """Shlizerman-style baseline: (B, 28, T) -> face, body, hands (B, C, T), one LSTM each."""

    def __init__(self, config=None):
        super().__init__()
        self.config = config or LSTMConfig()
        c = self.config
        self.lstms = nn.ModuleDict({
            name: nn.LSTM(c.in_dim, c.hidden, c.layers, batch_first=True)
            for name in c.out_dims()})
        self.heads = nn.ModuleDict({
            name: nn.Linear(c.hidden, dim) for name, dim in c.out_dims().items()})

    def forward(self, mfcc):
        """Return (face, body, hands); frame t is read ``delay`` LSTM steps after frame t."""
        delay = self.config.delay
        x = F.pad(mfcc, (0, delay)).transpose(1, 2)         # zeros = the mean after the end
        outputs = []
        for name in model_mod.DECODERS:
            h, _ = self.lstms[name](x)
            outputs.append(self.heads[name](h[:, delay:]).transpose(1, 2))
        return tuple(outputs)


class VelocityDiscriminator(model_mod.Discriminator):
    """
    Ginosar-style discriminator: the paper's discriminator on body and hand velocities only.

    Same blocks as :class:`gesture_node.model.unet.Discriminator` except the first, which takes the
    42 + 126 velocity channels (frame differences, T - 1 frames) and no audio.
    """

    def __init__(self, config=None):
        super().__init__(config)
        c = self.config
        self.blocks[0] = model_mod.conv_block(c.body_dim + c.hands_dim, c.discriminator_widths[0])

    def forward(self, mfcc, body, hands):
        """Logits (B,) from the frame differences of (B, 42, T) body and (B, 126, T) hands."""
        no_audio = body.new_zeros(body.shape[0], 0, body.shape[-1] - 1)
        return super().forward(no_audio, body.diff(dim=-1), hands.diff(dim=-1))


def build_models(method, model_config, lstm_config):
    """Return (generator, discriminator or None) of ``method`` (see :data:`METHODS`)."""
    if method == 'paper':
        return model_mod.Generator(model_config), model_mod.Discriminator(model_config)
    if method == 'regression':
        return model_mod.Generator(model_config), None
    if method == 'lstm':
        return LSTMGenerator(lstm_config), None
    if method == 'velocity_gan':
        return model_mod.Generator(model_config), VelocityDiscriminator(model_config)
    raise GestureError(f'unknown method {method!r} (known: {", ".join(METHODS)})')


def export_lstm(generator, path, input_norm, output_norm, receptive_field, training_info=None,
                metrics=None, name=None):
    """
    Write an LSTM generator as ``path`` (NAME.onnx) + card; return the card dict.

    The graph has the same input and outputs as the U-Net's (dynamic batch and frames), and is
    checked against torch on onnxruntime. The card's ``model_config`` is tagged ``type: lstm``
    and its ``pooling_factor`` is 1. An LSTM depends on its whole past, so no finite
    ``receptive_field`` is exact: pass the training window, the past the network was trained
    to use; chunked (over 4096 frames) and streamed runs approximate the single offline run.
    """
    return export.export_onnx(generator, generator.config, path, input_norm, output_norm,
                              training_info=training_info, metrics=metrics, name=name,
                              receptive_field=receptive_field, pooling_factor=1)
