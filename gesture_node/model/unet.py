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
The generator and discriminator of Habibie et al. (IVA 2021), in PyTorch (training/export only).

Generator: a 1D-convolutional U-Net over time. Input (B, 28, T) normalised MFCC; output the three
decoder vectors face (B, 52, T), body (B, 42, T) (13 x 3 keypoints then head rotation) and hands
(B, 126, T), in normalised target units.

* Encoder: 8 x [Conv1d(k=3)-BN-ReLU] with MaxPool1d(2) after blocks 2, 4 and 6, so the deepest
  features run at 1/8 of the frame rate (``POOLING_FACTOR``).
* Three decoders (face, body+head, hands), each 7 x [Conv1d(k=3)-BN-ReLU] with nearest x2
  upsampling after blocks 2, 4 and 6, then a final Conv1d to the output size. Decoder blocks
  3, 5 and 7 take the upsampled features concatenated with the encoder output at the same
  resolution (encoder blocks 6, 4 and 2).

Inside, time runs along the last axis of (B, C, 1, T) tensors and the convolutions are Conv2d
with (1, k) kernels: the same arithmetic as Conv1d, but onnxruntime's blocked (NCHWc) convolution
kernels, which take 2-D convolutions only, run the exported graph about 1.5x faster.

The network pads T with zero frames at the END to a multiple of 8 (zeros are the mean in
normalised units) and crops its outputs back to T, inside ``forward`` so the ONNX graph does the
same. Output frame t depends only on input frames [t - R, t + R], R = ``receptive_field(config)``,
for any window that starts on the pooling grid: that is what makes chunked and streamed inference
equal the single offline run.

Live models (``ModelConfig.lookahead`` >= 0, this project's addition for microphones): the
same layers and weights, but every time convolution pads two frames before and none after
(causal), except the first ``lookahead`` full-rate convolutions (encoder blocks 1, 2, then
decoder block 7), which keep one frame after; the max pooling takes frames (2i - 1, 2i) instead
of (2i, 2i + 1). Nearest upsampling then never reaches ahead either, so output frame t depends
on input frames up to t + lookahead and on a longer past: ``dependency_span`` counts both, and
the card records them (``receptive_field`` = the larger side, ``lookahead``). :func:`make_live`
turns a symmetric generator into a live one as a starting point for fine-tuning: the causal
kernels get the weights (0, w_-1, w_0 + w_+1), which keep the layer's timing when the input
changes slowly.

Discriminator: 6 x [Conv1d(k=3)-BN-ReLU] with MaxPool1d(2) after every second block, global
average over time, Linear; input MFCC (28) + body (42) + hands (126) channels, no face.

Conditioning (``ModelConfig.styles``, ``ModelConfig.energy``; this project's addition): the
input gets one constant channel per teacher style (one-hot) and one for the teacher's energy
after the audio features, so one network performs every style at any energy.
:func:`with_conditioning` widens a trained generator for them with zero weights, so it starts
as what it was.
"""

from dataclasses import asdict, dataclass, fields, replace

import torch
from torch import nn
import torch.nn.functional as F  # noqa: N812

from gesture_node import frames
from gesture_node.audio import channel_mean
from gesture_node.audio import front_end
from gesture_node.errors import GestureError

POOLING_FACTOR = 8
ENCODER_BLOCKS = 8
DECODER_BLOCKS = 7
DISCRIMINATOR_BLOCKS = 6
POOL_AFTER = (2, 4, 6)       # encoder blocks followed by max pooling (x1/2 in time)
UPSAMPLE_AFTER = (2, 4, 6)   # decoder blocks followed by nearest x2 upsampling
SKIP_INTO = {3: 6, 5: 4, 7: 2}  # decoder block -> encoder block whose output it concatenates
DECODERS = ('face', 'body', 'hands')
SYMMETRIC = -1               # ModelConfig.lookahead of the paper's non-causal generator
MAX_LIVE_LOOKAHEAD = 3       # full-rate convolutions that can keep a frame of future


@dataclass
class ModelConfig:
    """Channel widths and sizes of the generator and discriminator (a model card field)."""

    in_dim: int = 28             # 28 MFCC columns, 32 with the prosody channels
    encoder_widths: tuple = (64, 64, 128, 128, 192, 192, 256, 256)
    decoder_widths: tuple = (192, 192, 128, 128, 96, 96, 64)
    discriminator_widths: tuple = (64, 64, 128, 128, 256, 256)
    out_kernel: int = 1
    lookahead: int = SYMMETRIC
    face_dim: int = frames.FACE_DIM
    body_dim: int = frames.BODY_DIM
    hands_dim: int = frames.HANDS_DIM
    prosody: bool = False        # reads the 4 prosody channels after the MFCC
    styles: tuple = ()           # conditioning: one constant one-hot channel per style, then
    energy: bool = False         # ... one channel of the teacher's energy
    channel_mean: bool = False   # static MFCC moved by their recent mean (audio/channel_mean.py)

    def __post_init__(self):
        for name, n in (('encoder_widths', ENCODER_BLOCKS), ('decoder_widths', DECODER_BLOCKS),
                        ('discriminator_widths', DISCRIMINATOR_BLOCKS)):
            widths = tuple(getattr(self, name))
            if len(widths) != n or not all(isinstance(w, int) and w > 0 for w in widths):
                raise GestureError(f'model config: {name} must be {n} positive integers, '
                                   f'not {list(widths)}')
            setattr(self, name, widths)
        for name in ('in_dim', 'face_dim', 'body_dim', 'hands_dim'):
            if not isinstance(getattr(self, name), int) or getattr(self, name) <= 0:
                raise GestureError(f'model config: {name} must be a positive integer')
        if self.out_kernel not in (1, 3):
            raise GestureError(f'model config: out_kernel must be 1 or 3, not {self.out_kernel}')
        if (not isinstance(self.lookahead, int) or isinstance(self.lookahead, bool)
                or not SYMMETRIC <= self.lookahead <= MAX_LIVE_LOOKAHEAD):
            raise GestureError(f'model config: lookahead must be {SYMMETRIC} (the symmetric '
                               f'paper model) or 0..{MAX_LIVE_LOOKAHEAD} frames, not '
                               f'{self.lookahead!r}')
        if self.live and self.out_kernel != 1:
            raise GestureError('model config: a live model (lookahead >= 0) needs out_kernel 1')
        if not isinstance(self.prosody, bool):
            raise GestureError(f'model config: prosody must be true or false, not '
                               f'{self.prosody!r}')
        self.styles = tuple(self.styles)
        if (not all(isinstance(x, str) and x for x in self.styles)
                or len(set(self.styles)) != len(self.styles)):
            raise GestureError(f'model config: styles must be distinct names, not '
                               f'{list(self.styles)}')
        if not isinstance(self.energy, bool):
            raise GestureError(f'model config: energy must be true or false, not '
                               f'{self.energy!r}')
        if not isinstance(self.channel_mean, bool):
            raise GestureError(f'model config: channel_mean must be true or false, not '
                               f'{self.channel_mean!r}')
        reads = front_end.FrontEnd(self.deltas, self.prosody).dim + self.conditioning_dim
        if self.in_dim == front_end.FrontEnd().dim and reads != self.in_dim:
            self.in_dim = reads      # the default width, widened for the prosody channels
        if self.in_dim != reads:
            raise GestureError(f'model config: in_dim {self.in_dim} does not match the '
                               f'{reads} features the network reads')

    @property
    def conditioning_dim(self):
        """Return the constant conditioning channels after the audio features."""
        return len(self.styles) + int(self.energy)

    @property
    def live(self):
        """Tell whether the future input is bounded (a model for microphones)."""
        return self.lookahead != SYMMETRIC

    def channel(self):
        """Return the ChannelMean the network's input goes through, or None."""
        if not self.channel_mean:
            return None
        speech = front_end.FrontEnd(self.deltas, self.prosody).speech_column
        return channel_mean.ChannelMean(speech)

    @property
    def deltas(self):
        """Return the MFCC delta variant the network reads: backward for live models."""
        return 'backward' if self.live else 'centered'

    @classmethod
    def paper(cls):
        """Paper-like widths (Speech2Gesture-style 256/512 channels), ~7x the default FLOPs."""
        return cls(encoder_widths=(256, 256, 256, 256, 512, 512, 512, 512),
                   decoder_widths=(512, 512, 256, 256, 256, 256, 256),
                   discriminator_widths=(128, 128, 256, 256, 512, 512))

    def out_dims(self):
        """Output channels per decoder: {'face': 52, 'body': 42, 'hands': 126}."""
        return {'face': self.face_dim, 'body': self.body_dim, 'hands': self.hands_dim}

    def to_dict(self):
        """Return a JSON-ready dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        if not isinstance(d, dict):
            raise GestureError('model config must be a JSON object')
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise GestureError(f'model config: unknown keys {unknown}')
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class TimeConv(nn.Conv2d):
    """A (1, 3) convolution over time padded ``left`` frames before and ``right`` after."""

    def __init__(self, in_channels, out_channels, pads=(1, 1)):
        left, right = pads
        if left + right != 2:
            raise ValueError(f'a k=3 time convolution pads 2 frames in all, not {pads}')
        super().__init__(in_channels, out_channels, (1, 3), padding=(0, 1) if left == 1 else 0,
                         bias=False)
        self.pads = (left, right)

    def forward(self, x):
        """Convolve (B, C, 1, T) to (B, out, 1, T)."""
        if self.pads != (1, 1):
            x = F.pad(x, self.pads)
        return super().forward(x)


def conv_block(in_channels, out_channels, pads=(1, 1)):
    """Conv over time (k=3, padded ``pads``) - BatchNorm - ReLU, on (B, C, 1, T)."""
    return nn.Sequential(TimeConv(in_channels, out_channels, pads),
                         nn.BatchNorm2d(out_channels), nn.ReLU())


def conv_pads(config):
    """
    (before, after) padding of every time convolution: {'encoder': [8], 'decoder': [7]}.

    Symmetric: (1, 1) everywhere. Live: (2, 0), except that the first ``lookahead`` of the
    full-rate convolutions (encoder 1, encoder 2, decoder 7) keep (1, 1).
    """
    if not config.live:
        return {'encoder': [(1, 1)] * ENCODER_BLOCKS, 'decoder': [(1, 1)] * DECODER_BLOCKS}
    encoder = [(2, 0)] * ENCODER_BLOCKS
    decoder = [(2, 0)] * DECODER_BLOCKS
    full_rate = [('encoder', 0), ('encoder', 1), ('decoder', DECODER_BLOCKS - 1)]
    pads = {'encoder': encoder, 'decoder': decoder}
    for part, i in full_rate[:config.lookahead]:
        pads[part][i] = (1, 1)
    return pads


def pad_to_multiple(x, multiple=POOLING_FACTOR):
    """
    Zero-pad (B, C, T) at the end of time to a multiple of ``multiple`` frames.

    Written as pad-then-slice so that the exported ONNX graph computes the amount from the
    dynamic input shape.
    """
    t = x.shape[-1]
    padded = F.pad(x, (0, multiple - 1))
    return padded[..., :(t + multiple - 1) // multiple * multiple]


class Encoder(nn.Module):
    """8 conv blocks with max pooling (x1/2 in time) after blocks 2, 4, 6; all outputs."""

    def __init__(self, config):
        super().__init__()
        widths = (config.in_dim,) + config.encoder_widths
        pads = conv_pads(config)['encoder']
        self.blocks = nn.ModuleList(conv_block(a, b, p)
                                    for a, b, p in zip(widths[:-1], widths[1:], pads))
        self.pool = nn.MaxPool2d((1, 2))
        self.live = config.live

    def forward(self, x):
        """Return [e1, ..., e8]; e_b at 1/2^(number of pools before b) of the frame rate."""
        outputs = []
        for i, block in enumerate(self.blocks, start=1):
            x = block(x)
            outputs.append(x)
            if i in POOL_AFTER:
                if self.live:       # pool frames (2i - 1, 2i): one frame later, never ahead
                    x = F.pad(x, (1, 0))[..., :-1]
                x = self.pool(x)
        return outputs


class Decoder(nn.Module):
    """7 conv blocks with x2 upsampling after blocks 2, 4, 6, skips, and a final conv."""

    def __init__(self, config, out_dim):
        super().__init__()
        blocks = []
        channels = config.encoder_widths[-1]
        pads = conv_pads(config)['decoder']
        for i, width in enumerate(config.decoder_widths, start=1):
            if i in SKIP_INTO:
                channels += config.encoder_widths[SKIP_INTO[i] - 1]
            blocks.append(conv_block(channels, width, pads[i - 1]))
            channels = width
        self.blocks = nn.ModuleList(blocks)
        k = config.out_kernel
        self.out = nn.Conv2d(channels, out_dim, (1, k), padding=(0, k // 2))

    def forward(self, skips):
        """Decode the encoder outputs ``skips`` (e1..e8) to (B, out_dim, 1, T)."""
        h = skips[-1]
        for i, block in enumerate(self.blocks, start=1):
            if i in SKIP_INTO:
                h = torch.cat([h, skips[SKIP_INTO[i] - 1]], dim=1)
            h = block(h)
            if i in UPSAMPLE_AFTER:
                h = F.interpolate(h, scale_factor=(1.0, 2.0), mode='nearest')
        return self.out(h)


class Generator(nn.Module):
    """The U-Net generator: (B, 28, T) normalised MFCC -> face, body, hands (B, C, T)."""

    def __init__(self, config=None):
        super().__init__()
        self.config = config or ModelConfig()
        self.encoder = Encoder(self.config)
        self.decoders = nn.ModuleDict(
            {name: Decoder(self.config, dim) for name, dim in self.config.out_dims().items()})

    def forward(self, mfcc):
        """Return (face, body, hands), each cropped back to the input's T frames."""
        t = mfcc.shape[-1]
        skips = self.encoder(pad_to_multiple(mfcc, POOLING_FACTOR).unsqueeze(2))
        return tuple(self.decoders[name](skips).squeeze(2)[..., :t] for name in DECODERS)


class Discriminator(nn.Module):
    """Judges (MFCC, body, hands) windows; ``forward`` returns logits (B,), use BCE-with-logits."""

    def __init__(self, config=None):
        super().__init__()
        self.config = config or ModelConfig()
        c = self.config
        widths = (c.in_dim + c.body_dim + c.hands_dim,) + c.discriminator_widths
        self.blocks = nn.ModuleList(conv_block(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.linear = nn.Linear(widths[-1], 1)

    def forward(self, mfcc, body, hands):
        """Logits (B,) for (B, 28, T), (B, 42, T), (B, 126, T); T >= 8."""
        h = torch.cat([mfcc, body, hands], dim=1).unsqueeze(2)
        for i, block in enumerate(self.blocks, start=1):
            h = block(h)
            if i % 2 == 0:
                h = F.max_pool2d(h, (1, 2))
        return self.linear(h.mean(dim=(2, 3))).squeeze(-1)

    def probability(self, mfcc, body, hands):
        """Sigmoid of the logits: the probability that the motion is real."""
        return torch.sigmoid(self(mfcc, body, hands))


def _encoder_span(config, block, lo, hi):
    """Input frames that positions [lo, hi] of encoder output ``block`` depend on."""
    before, after = conv_pads(config)['encoder'][block - 1]
    lo, hi = lo - before, hi + after              # the block's k=3 conv
    if block == 1:
        return lo, hi
    if block - 1 in POOL_AFTER:                   # max pool: i <- 2i, 2i + 1 (live: 2i - 1, 2i)
        shift = 1 if config.live else 0
        lo, hi = 2 * lo - shift, 2 * hi + 1 - shift
    return _encoder_span(config, block - 1, lo, hi)


def _decoder_span(config, block, lo, hi):
    """Input frames that positions [lo, hi] of decoder block ``block``'s output depend on."""
    before, after = conv_pads(config)['decoder'][block - 1]
    lo, hi = lo - before, hi + after              # the block's k=3 conv
    spans = []
    if block in SKIP_INTO:
        spans.append(_encoder_span(config, SKIP_INTO[block], lo, hi))
    if block - 1 in UPSAMPLE_AFTER:               # nearest upsampling: i <- i // 2
        lo, hi = lo // 2, hi // 2
    spans.append(_decoder_span(config, block - 1, lo, hi) if block > 1
                 else _encoder_span(config, ENCODER_BLOCKS, lo, hi))
    return min(s[0] for s in spans), max(s[1] for s in spans)


def dependency_span(config, t):
    """(first, last) input frame that output frame ``t`` can depend on (pooling-grid aligned)."""
    half = config.out_kernel // 2
    return _decoder_span(config, DECODER_BLOCKS, t - half, t + half)


def context(config):
    """(past, future): output frame t depends only on input frames [t - past, t + future]."""
    spans = [(t, dependency_span(config, t)) for t in range(POOLING_FACTOR)]
    return max(t - lo for t, (lo, _) in spans), max(hi - t for t, (_, hi) in spans)


def receptive_field(config):
    """Half-width R: output frame t depends only on input frames [t - R, t + R]."""
    return max(context(config))


def lookahead_frames(config):
    """Frames of future input an output frame depends on (= R for the symmetric model)."""
    return context(config)[1]


def make_live(generator, lookahead):
    """
    Return a live Generator (``lookahead`` frames) with the weights of the symmetric one.

    Convolutions that stay (1, 1) copy their kernel; causal ones get (0, w_-1, w_0 + w_+1), so
    each layer still weighs the present and the past as before and folds the frame it can no
    longer see into the present one. A starting point for fine-tuning, not a finished model.
    """
    if generator.config.live:
        raise GestureError('make_live: the generator is already a live model')
    live = Generator(replace(generator.config, lookahead=int(lookahead)))
    live.load_state_dict(generator.state_dict())
    with torch.no_grad():
        for conv in live.modules():
            if isinstance(conv, TimeConv) and conv.pads == (2, 0):
                w = conv.weight.clone()
                conv.weight.copy_(torch.stack(
                    [torch.zeros_like(w[..., 0]), w[..., 0], w[..., 1] + w[..., 2]], dim=-1))
    return live.train(generator.training)


def with_prosody(generator):
    """
    Return a Generator that reads the prosody channels too, with the weights of ``generator``.

    The first convolution gets zero weights on the 4 new input channels, so the widened network
    computes what the MFCC-only one did until training teaches it to use them.
    """
    if generator.config.prosody:
        raise GestureError('with_prosody: the generator already reads the prosody channels')
    if generator.config.conditioning_dim:
        raise GestureError('with_prosody: widen for the prosody channels before conditioning')
    wide = Generator(replace(generator.config, prosody=True, in_dim=front_end.FrontEnd().dim))
    return _widened(generator, wide)


def _widened(generator, wide):
    """Load ``generator``'s weights into ``wide``, the new input channels' weights zero."""
    state = generator.state_dict()
    key = 'encoder.blocks.0.0.weight'          # the first convolution: (64, in_dim, 1, 3)
    weight = torch.zeros_like(wide.state_dict()[key])
    weight[:, :state[key].shape[1]] = state[key]
    wide.load_state_dict({**state, key: weight})
    return wide.train(generator.training)


def with_conditioning(generator, styles, energy):
    """
    Return a Generator that also reads style (one-hot) and energy channels, with zero weights.

    The channels come after the audio features (``styles`` names, then energy if ``energy``);
    with zero weights on them the widened network computes what ``generator`` did, whatever
    the conditioning, until training teaches it to use them.
    """
    if generator.config.conditioning_dim:
        raise GestureError('with_conditioning: the generator is already conditioned')
    config = generator.config
    wide = Generator(replace(config, styles=tuple(styles), energy=bool(energy),
                             in_dim=front_end.FrontEnd(config.deltas, config.prosody).dim
                             + len(styles) + int(bool(energy))))
    return _widened(generator, wide)


def _conv_flops(scale, in_channels, out_channels, kernel):
    return 2.0 * kernel * in_channels * out_channels / scale


def flops_per_frame(config):
    """Count generator FLOPs per input frame: 2 x multiply-adds of every conv, per frame."""
    total, scale = 0.0, 1
    widths = (config.in_dim,) + config.encoder_widths
    for i in range(ENCODER_BLOCKS):
        total += _conv_flops(scale, widths[i], widths[i + 1], 3)
        if i + 1 in POOL_AFTER:
            scale *= 2
    for out_dim in config.out_dims().values():
        channels, s = config.encoder_widths[-1], scale
        for i, width in enumerate(config.decoder_widths, start=1):
            if i in SKIP_INTO:
                channels += config.encoder_widths[SKIP_INTO[i] - 1]
            total += _conv_flops(s, channels, width, 3)
            channels = width
            if i in UPSAMPLE_AFTER:
                s //= 2
        total += _conv_flops(s, channels, out_dim, config.out_kernel)
    return total


def count_parameters(module):
    """Count the trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
