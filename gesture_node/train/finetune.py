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

"""Fine-tuning from an exported model: its weights back into a trainable generator."""

import os

import numpy as np
import torch

from gesture_node.data import dataset as dataset_mod
from gesture_node.errors import GestureError
from gesture_node.model import baselines
from gesture_node.model import card as card_mod
from gesture_node.model import export
from gesture_node.model import unet
from gesture_node.train.batches import batch_indices
from gesture_node.train.batches import PARTS
from gesture_node.train.batches import stats_from_json
from gesture_node.train.batches import to_tensors
from gesture_node.train.checkpoints import load_checkpoint
from gesture_node.train.config import merge_config
from gesture_node.train.config import model_config
from gesture_node.train.config import MODEL_KEYS


# -- fine-tuning from an exported model -------------------------------------------------------

def unfold_batchnorm(generator, mfcc_batches):
    """
    Make a generator rebuilt from ONNX (BN folded: identity BN + bias) trainable again.

    Each BatchNorm gets the mean m and variance v of its input over ``mfcc_batches`` as running
    statistics, weight sqrt(v + eps) and bias (bias + m): the same function in eval mode,
    exactly, and batch statistics in train mode that normalise as they did in the original.
    """
    norms = [m for m in generator.modules()
             if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    sums = {id(n): [0.0, 0.0, 0] for n in norms}

    def hook(module, inputs, output):
        z = inputs[0].double().transpose(0, 1).reshape(module.num_features, -1)
        s = sums[id(module)]
        s[0] = s[0] + z.sum(dim=1)
        s[1] = s[1] + (z * z).sum(dim=1)
        s[2] += z.shape[1]

    handles = [n.register_forward_hook(hook) for n in norms]
    generator.eval()
    try:
        with torch.no_grad():
            for x in mfcc_batches:
                generator(x)
    finally:
        for h in handles:
            h.remove()
    with torch.no_grad():
        for n in norms:
            total, squares, count = sums[id(n)]
            mean = total / count
            var = (squares / count - mean * mean).clamp_min(0.0)
            n.eps = 1e-5
            n.running_mean.copy_(mean.float())
            n.running_var.copy_(var.float())
            n.weight.copy_(torch.sqrt(var + n.eps).float())
            n.bias.add_(mean.float())
    generator.train()
    return generator


def _as_lookahead(generator, lookahead, init_model):
    """Make ``generator`` live with ``lookahead`` if the config asks; a live one must match."""
    have = generator.config.lookahead
    if lookahead == have:
        return generator
    if have == unet.SYMMETRIC:
        return unet.make_live(generator, lookahead)
    raise GestureError(f'--init-model {init_model}: a live model with lookahead {have} '
                       f'cannot start a run with model.lookahead {lookahead}')


def _run_checkpoint(run_dir):
    """Return the checkpoint a run folder starts a fine-tune from: best.pt, else last.pt."""
    folder = os.path.join(run_dir, 'checkpoints')
    path = os.path.join(folder, 'best.pt')
    return path if os.path.isfile(path) else os.path.join(folder, 'last.pt')


def _init_model_option(init_model, key):
    """Return ``model.<key>`` of --init-model (an exported model or a run folder), or False."""
    if os.path.isdir(init_model):
        config = load_checkpoint(_run_checkpoint(init_model), 'cpu')['config']
        return bool(config['model'].get(key, False))
    card, _ = card_mod.load_model_files(init_model)
    return bool(card['model_config'].get(key, False))


def moves_channel_mean(init_model):
    """Tell whether --init-model reads rows moved by their channel mean (model.channel_mean)."""
    return _init_model_option(init_model, 'channel_mean')


def reads_prosody(init_model):
    """Tell whether --init-model (an exported model or a run folder) reads the prosody channels."""
    return _init_model_option(init_model, 'prosody')


def _as_prosody(generator, prosody):
    """Widen ``generator`` for the prosody channels if asked; one that reads them keeps them."""
    if prosody and not generator.config.prosody:
        return unet.with_prosody(generator)
    return generator


def init_conditioning(init_model):
    """Return the (styles, energy) conditioning of --init-model (a model file or a run)."""
    if os.path.isdir(init_model):
        model = load_checkpoint(_run_checkpoint(init_model), 'cpu')['config']['model']
    else:
        model = card_mod.load_model_files(init_model)[0]['model_config']
    return tuple(model.get('styles', ())), bool(model.get('energy', False))


def _as_conditioned(generator, cfg_model, init_model):
    """Widen ``generator`` for the config's style / energy channels if asked."""
    styles, energy = tuple(cfg_model.get('styles', ())), bool(cfg_model.get('energy', False))
    have = (generator.config.styles, generator.config.energy)
    if have == (styles, energy) or not (styles or energy):
        return generator
    if have != ((), False):
        raise GestureError(f'--init-model {init_model}: it is conditioned on styles '
                           f'{list(have[0])} and energy {have[1]}, the config asks for '
                           f'{list(styles)} and {energy}')
    return unet.with_conditioning(generator, styles, energy)


def _prosody_stats(stats, train_data):
    """Extend 28-column MFCC statistics with those of the prosody channels in train_data."""
    have = len(stats['mfcc']['mean'])
    if have == train_data.feature_dim:
        return stats
    extra = dataset_mod.compute_stats(train_data)['mfcc']
    stats['mfcc'] = {k: np.concatenate([stats['mfcc'][k], extra[k][have:]]) for k in extra}
    return stats


def init_from(init_model, cfg, device, train_data, path_for_errors):
    """Load --init-model: (generator state dict, discriminator state or None, stats, cfg)."""
    if os.path.isdir(init_model):
        state = load_checkpoint(_run_checkpoint(init_model), device)
        old = state['config']
        if (old['method'] == 'lstm') != (cfg['method'] == 'lstm'):
            raise GestureError(f'--init-model {init_model}: a {old["method"]} run cannot start '
                               f'a {cfg["method"]} run (different networks)')
        wanted = cfg['model'].get('lookahead', unet.SYMMETRIC)
        prosody = cfg['model'].get('prosody', False)
        wanted_model = dict(cfg['model'])
        cfg = merge_config(cfg, {'model': old['model'], 'lstm': old['lstm']}, path_for_errors)
        same_disc = old['method'] == cfg['method']
        gen_state = state['generator']
        if cfg['method'] != 'lstm':
            generator = baselines.build_models(cfg['method'], model_config(cfg), None)[0]
            generator.load_state_dict(gen_state)
            generator = _as_prosody(_as_lookahead(generator, wanted, init_model), prosody)
            generator = _as_conditioned(generator, wanted_model, init_model)
            widened = (generator.config.in_dim
                       != model_config(merge_config(cfg, {'model': old['model']},
                                                    path_for_errors)).in_dim)
            same_disc = same_disc and not widened
            gen_state = generator.state_dict()
            cfg = merge_config(cfg, {'model': {'lookahead': generator.config.lookahead,
                                               'prosody': generator.config.prosody,
                                               'styles': list(generator.config.styles),
                                               'energy': generator.config.energy,
                                               'channel_mean': wanted_model['channel_mean']}},
                               path_for_errors)
        return (gen_state, state.get('discriminator') if same_disc else None,
                _prosody_stats(stats_from_json(state['stats']), train_data), cfg)
    card, _ = card_mod.load_model_files(init_model)
    if card['model_config'].get('type') == baselines.LSTM_TYPE:
        raise GestureError(f'--init-model {init_model}: fine-tuning an exported LSTM is not '
                           f'supported; pass its RUN folder instead')
    if cfg['method'] == 'lstm':
        raise GestureError(f'--init-model {init_model}: a U-Net model cannot start an lstm run')
    generator = _as_lookahead(export.load_generator_from_onnx(init_model),
                              cfg['model'].get('lookahead', unet.SYMMETRIC), init_model)
    generator = _as_prosody(generator, cfg['model'].get('prosody', False))
    generator = _as_conditioned(generator, cfg['model'], init_model)
    out = card['output_normalization']
    stats = _prosody_stats(stats_from_json({'mfcc': card['input_normalization'],
                                            **{p: out[p] for p in PARTS}}), train_data)
    batch_size = cfg['optimizer']['batch_size']
    calibration = [to_tensors(train_data.batch(batch_indices(len(train_data), batch_size, 0, i),
                                               stats), 'cpu')['mfcc'] for i in range(4)]
    unfold_batchnorm(generator, calibration)
    model_keys = {k: v for k, v in generator.config.to_dict().items() if k in MODEL_KEYS}
    model_keys['discriminator_widths'] = cfg['model']['discriminator_widths']
    model_keys['channel_mean'] = cfg['model']['channel_mean']      # the run's, not the card's
    cfg = merge_config(cfg, {'model': model_keys}, path_for_errors)
    return generator.state_dict(), None, stats, cfg
