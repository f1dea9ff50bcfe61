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
``gesture train DATA -o RUN`` and ``gesture export RUN -o MODEL.onnx`` (needs torch).

The objective is the paper's (Habibie et al. 2021)::

    L = 0.37 L2(face) + 600 L1(body) + 840 L1(hands) + 5 L_adv

each regression term a mean over the valid entries, weighted by the per-frame confidence masks
of the dataset (a lost hand weighs 0). The weights live in the config (``loss``). The network
works in normalised units, but with ``loss.units: physical`` (the default) the errors are
measured in the data's own units (metres, radians, blendshape weights), where the paper's
weights were tuned: (prediction - target) x std. ``units: normalised`` takes the errors in
standard deviations instead (the weights then need retuning: every dimension counts alike).

L_adv is the standard GAN loss with BCE on logits: the discriminator minimises
BCE(D(real), 1) + BCE(D(fake), 0), the generator the non-saturating BCE(D(fake), 1). Real and
fake windows pair the same MFCC with target or predicted body and hands (normalised units);
entries of a real window that the masks mark as lost are filled with the generator's own
(detached) output, so tracking gaps are neither realistic nor a tell.

Adam, lr 5e-4, betas (0.5, 0.999) (the usual GAN setting, DCGAN: the paper gives the learning
rate only) for generator and discriminator alike and for every method, so that the baselines
differ from the paper only in what they name. Batch 25 windows of 64 frames.

The run folder RUN holds ``config.yaml`` (the resolved config), ``stats.json`` (normalisation,
train split only), ``split.json`` (the clip segments of train / val / test), ``log.csv``
(TensorBoard events in ``tensorboard/`` when the tensorboard package is installed) and
``checkpoints/last.pt`` and ``checkpoints/best.pt`` (lowest validation loss). Checkpoints are
written atomically every ``checkpoint_every`` iterations, at the end and on SIGINT / SIGTERM;
``--resume`` continues exactly: the data order is a function of (seed, iteration), and the
models, optimisers, RNG states and iteration are restored (bit-for-bit on CPU).

log.csv columns: iteration, wall_time (s of training), split (train | val), total, face, body,
hands, adversarial, discriminator. A val row's total is the weighted regression loss (no
adversarial term) over the whole validation split; it chooses ``best.pt``.
"""

import copy
import csv
import functools
import json
import math
import os
import signal
import sys
import threading
import time

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
import tqdm
import yaml

from gesture_node import baselines
from gesture_node import card as card_mod
from gesture_node import clips
from gesture_node import dataset as dataset_mod
from gesture_node import export
from gesture_node import features
from gesture_node import frames
from gesture_node import model as model_mod
from gesture_node.errors import GestureError

PARTS = dataset_mod.PARTS                      # ('face', 'body', 'hands')
CHECKPOINT_FORMAT = 'gesture_node training checkpoint'
CHECKPOINT_VERSION = 1
LOG_COLUMNS = ('iteration', 'wall_time', 'split', 'total', 'face', 'body', 'hands',
               'adversarial', 'discriminator')
SHORT_NAMES = {'adversarial': 'adv', 'discriminator': 'D'}    # progress bar labels
_MODEL_KEYS = ('encoder_widths', 'decoder_widths', 'discriminator_widths', 'out_kernel')

DEFAULTS = {
    'method': 'paper',
    'model': {k: v for k, v in model_mod.ModelConfig().to_dict().items() if k in _MODEL_KEYS},
    'lstm': {'hidden': 200, 'layers': 1, 'delay': 6},
    'data': {'window': dataset_mod.WINDOW, 'stride': 8, 'val_stride': 32, 'val': 0.1,
             'test': 0.1, 'split_seed': 0, 'min_coverage': dataset_mod.MIN_COVERAGE},
    'loss': {'units': 'physical', 'face': 0.37, 'body': 600.0, 'hands': 840.0,
             'adversarial': 5.0},
    'optimizer': {'lr': 5e-4, 'betas': [0.5, 0.999], 'batch_size': 25},
    'iterations': 20000,
    'seed': 0,
    'log_every': 10,
    'validate_every': 500,
    'checkpoint_every': 500,
}


# -- configuration ----------------------------------------------------------------------------

def _merge(base, new, where, prefix=''):
    """Deep copy of ``base`` updated by ``new``; a key ``base`` lacks is a GestureError."""
    out = copy.deepcopy(base)
    for key, value in new.items():
        name = f'{prefix}{key}'
        if key not in base:
            known = ', '.join(f'{prefix}{k}' for k in base)
            raise GestureError(f'{where}: unknown config key {name!r} (known: {known})')
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise GestureError(f'{where}: {name} must be a mapping')
            out[key] = _merge(base[key], value, where, f'{name}.')
        else:
            out[key] = value
    return out


def _check_number(cfg, dotted, integer=False, low=None, high=None, where='config'):
    value = cfg
    for key in dotted.split('.'):
        value = value[key]
    kind = (int,) if integer else (int, float)
    ok = isinstance(value, kind) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (low is None or value >= low)
    if not ok or (high is not None and value >= high):
        what = 'an integer' if integer else 'a number'
        bounds = (f' >= {low}' if low is not None else '') + (
            f' and < {high}' if high is not None else '')
        raise GestureError(f'{where}: {dotted} must be {what}{bounds}, not {value!r}')


def check_config(cfg, where='config'):
    """Raise GestureError unless ``cfg`` (a full config) is usable."""
    if cfg['method'] not in baselines.METHODS:
        raise GestureError(f'{where}: method must be one of {", ".join(baselines.METHODS)}, '
                           f'not {cfg["method"]!r}')
    model_config(cfg)
    lstm_config(cfg)
    for key in ('iterations', 'log_every', 'validate_every', 'checkpoint_every', 'data.window',
                'data.stride', 'data.val_stride', 'optimizer.batch_size'):
        _check_number(cfg, key, integer=True, low=1, where=where)
    _check_number(cfg, 'seed', integer=True, low=0, where=where)
    _check_number(cfg, 'data.split_seed', integer=True, low=0, where=where)
    for key in ('data.val', 'data.test', 'data.min_coverage'):
        _check_number(cfg, key, low=0, high=1 + (key == 'data.min_coverage'), where=where)
    for key in ('face', 'body', 'hands', 'adversarial'):
        _check_number(cfg, f'loss.{key}', low=0, where=where)
    _check_number(cfg, 'optimizer.lr', low=1e-12, where=where)
    betas = cfg['optimizer']['betas']
    if not (isinstance(betas, list) and len(betas) == 2 and all(
            isinstance(b, (int, float)) and 0 <= b < 1 for b in betas)):
        raise GestureError(f'{where}: optimizer.betas must be two numbers in [0, 1)')
    if cfg['loss']['units'] not in ('physical', 'normalised'):
        raise GestureError(f'{where}: loss.units must be physical or normalised')
    if cfg['data']['window'] < 16:
        raise GestureError(f'{where}: data.window must be at least 16 frames')
    for key in ('stride', 'val_stride'):
        if cfg['data'][key] > cfg['data']['window']:
            raise GestureError(f'{where}: data.{key} must not exceed data.window')


def load_config(path=None, **overrides):
    """
    Return the full config: DEFAULTS, updated by the YAML file ``path``, then ``overrides``.

    ``overrides`` are top-level keys (e.g. iterations=100, seed=1); None values are ignored.
    """
    cfg = copy.deepcopy(DEFAULTS)
    where = 'config'
    if path is not None:
        where = os.fspath(path)
        try:
            with open(path, encoding='utf-8') as f:
                loaded = yaml.safe_load(f)
        except OSError as e:
            raise GestureError(f'{path}: cannot read config ({e.strerror})') from None
        except yaml.YAMLError as e:
            raise GestureError(f'{path}: not valid YAML ({" ".join(str(e).split())})') from None
        if loaded is not None and not isinstance(loaded, dict):
            raise GestureError(f'{path}: a training config must be a YAML mapping')
        cfg = _merge(cfg, loaded or {}, where)
    cfg = _merge(cfg, {k: v for k, v in overrides.items() if v is not None}, where)
    check_config(cfg, where)
    return cfg


def model_config(cfg):
    """Return the ModelConfig (U-Net and discriminator widths) of a training config."""
    m = cfg['model']
    return model_mod.ModelConfig(**{k: tuple(v) if isinstance(v, list) else v
                                    for k, v in m.items()})


def lstm_config(cfg):
    """Return the LSTMConfig of a training config."""
    return baselines.LSTMConfig(**cfg['lstm'])


# -- data -------------------------------------------------------------------------------------

def _clip_lengths(folders):
    paths = [p for folder in folders for p in clips.clip_paths(folder)]
    return [(p, dataset_mod.clip_length(p)) for p in paths]


def prepare_data(folders, cfg, val_data=None):
    """
    Split the clips of ``folders`` and window them: (train, val or None, info, split).

    ``val_data``: folder(s) whose clips are the whole validation split; ``folders`` then give
    only train and test.
    """
    d = cfg['data']
    lengths = _clip_lengths(folders)
    window = d['window']
    if all(n < window for _, n in lengths):
        raise GestureError(f'all {len(lengths)} clips in {", ".join(folders)} are shorter than '
                           f'a training window ({window} frames = {window / frames.FPS:.1f} s)')
    if val_data:
        own = _clip_lengths(val_data)
        if not any(n >= window for _, n in own):
            raise GestureError(f'--val-data {" ".join(val_data)}: no clip of at least '
                               f'{window} frames ({window / frames.FPS:.1f} s)')
        splits = dataset_mod.split_lengths(lengths, 0.0, d['test'], d['split_seed'], window)
        splits['val'] = [dataset_mod.Segment(p, 0, n) for p, n in own]
    else:
        splits = dataset_mod.split_lengths(lengths, d['val'], d['test'], d['split_seed'],
                                           window)
    train = dataset_mod.WindowDataset(splits['train'], window, d['stride'],
                                      min_coverage=d['min_coverage'])
    val = (dataset_mod.WindowDataset(splits['val'], window, d['val_stride'],
                                     min_coverage=d['min_coverage']) if splits['val'] else None)

    def minutes(segments):
        return sum(s.stop - s.start for s in segments) / frames.FPS / 60.0

    descriptions = {}
    for folder in folders:
        path = os.path.join(folder, 'dataset.json')
        if os.path.isfile(path):
            try:
                with open(path, encoding='utf-8') as f:
                    descriptions[folder] = json.load(f)
            except ValueError:
                descriptions[folder] = 'dataset.json is not valid JSON'
    metas = [c.meta for c in train.clips]
    info = {
        'folders': [os.path.abspath(f) for f in folders],
        'val_folders': [os.path.abspath(f) for f in val_data or []],
        'clips': len(lengths),
        'minutes': sum(n for _, n in lengths) / frames.FPS / 60.0,
        'train_minutes': minutes(splits['train']),
        'val_minutes': minutes(splits['val']),
        'test_minutes': minutes(splits['test']),
        'train_windows': len(train),
        'val_windows': len(val) if val else 0,
        'subjects': sorted({str(m.get('subject', 'unknown')) for m in metas}),
        'licences': sorted({str(m.get('licence', 'unknown')) for m in metas}),
        'descriptions': descriptions,
    }
    split_json = {k: [[s.path, s.start, s.stop] for s in v] for k, v in splits.items()}
    return train, val, info, split_json


def stats_to_json(stats):
    """Normalisation stats (numpy) -> JSON-ready lists."""
    return {k: {'mean': [float(x) for x in v['mean']], 'std': [float(x) for x in v['std']]}
            for k, v in stats.items()}


def stats_from_json(d):
    """Inverse of :func:`stats_to_json` (float32 arrays)."""
    return {k: {'mean': np.asarray(v['mean'], np.float32), 'std': np.asarray(v['std'], np.float32)}
            for k, v in d.items()}


def normalizers(stats):
    """(FeatureNormalizer, {part: TargetNormalizer}) of the run's stats."""
    input_norm = features.FeatureNormalizer(stats['mfcc']['mean'], stats['mfcc']['std'])
    output_norm = {p: card_mod.TargetNormalizer(stats[p]['mean'], stats[p]['std'], p)
                   for p in PARTS}
    return input_norm, output_norm


@functools.lru_cache(maxsize=2)
def _epoch_order(n_windows, seed, epoch):
    return np.random.default_rng([seed, epoch]).permutation(n_windows)


def batch_indices(n_windows, batch_size, seed, iteration):
    """Window indices of the batch of ``iteration``: a seeded permutation per epoch."""
    per_epoch = max(1, n_windows // batch_size)
    epoch, k = divmod(iteration, per_epoch)
    return _epoch_order(n_windows, seed, epoch)[k * batch_size:(k + 1) * batch_size]


def to_tensors(batch, device):
    """Turn a normalised numpy batch of (B, T, C) arrays into (B, C, T) tensors on ``device``."""
    return {k: torch.from_numpy(v).to(device).transpose(1, 2).contiguous()
            for k, v in batch.items()}


# -- losses -----------------------------------------------------------------------------------

def loss_scales(stats, units, device):
    """Per-channel factors (1, C, 1) from normalised to loss units for each part."""
    return {p: (torch.tensor(stats[p]['std'], device=device) if units == 'physical'
                else torch.ones(len(stats[p]['std']), device=device)).view(1, -1, 1)
            for p in PARTS}


def reconstruction_losses(outputs, batch, scales):
    """Masked L2 (face) and L1 (body, hands) errors, each the mean over valid entries."""
    losses = {}
    for part, prediction in zip(PARTS, outputs):
        diff = (prediction - batch[part]) * scales[part]
        error = diff.pow(2) if part == 'face' else diff.abs()
        mask = batch[f'{part}_mask']
        losses[part] = (error * mask).sum() / mask.sum().clamp_min(1e-8)
    return losses


def weighted_total(losses, weights):
    """Sum of ``losses`` times their ``weights`` (config ``loss`` section)."""
    return sum(weights[k] * v for k, v in losses.items())


def _real_motion(batch, body, hands):
    """(body, hands) of the targets, the entries the masks mark lost filled with the fakes."""
    real = []
    for part, fake in (('body', body), ('hands', hands)):
        mask = batch[f'{part}_mask']
        real.append(mask * batch[part] + (1 - mask) * fake.detach())
    return real


def train_step(generator, discriminator, opt_g, opt_d, batch, scales, weights):
    """
    One iteration: a discriminator update (GAN methods), then a generator update.

    Returns the losses as floats: face, body, hands (unweighted), adversarial and
    discriminator (GAN methods) and total (what the generator minimised).
    """
    face, body, hands = generator(batch['mfcc'])
    rec = reconstruction_losses((face, body, hands), batch, scales)
    loss_g = weighted_total(rec, weights)
    losses = {k: v.item() for k, v in rec.items()}
    if discriminator is not None:
        mfcc = batch['mfcc']
        d_real = discriminator(mfcc, *_real_motion(batch, body, hands))
        d_fake = discriminator(mfcc, body.detach(), hands.detach())
        loss_d = (F.binary_cross_entropy_with_logits(d_real, torch.ones_like(d_real))
                  + F.binary_cross_entropy_with_logits(d_fake, torch.zeros_like(d_fake)))
        opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        opt_d.step()
        g_fake = discriminator(mfcc, body, hands)
        adversarial = F.binary_cross_entropy_with_logits(g_fake, torch.ones_like(g_fake))
        loss_g = loss_g + weights['adversarial'] * adversarial
        losses.update(adversarial=adversarial.item(), discriminator=loss_d.item())
    opt_g.zero_grad(set_to_none=True)
    loss_g.backward()
    opt_g.step()
    losses['total'] = loss_g.item()
    return losses


def validate(generator, data, stats, scales, weights, device, batch_size):
    """Mean weighted reconstruction losses over all windows of ``data`` (eval mode)."""
    generator.eval()
    sums, count = {p: 0.0 for p in PARTS}, 0
    with torch.no_grad():
        for batch in data.batches(batch_size, shuffle=False, stats=stats):
            b = to_tensors(batch, device)
            losses = reconstruction_losses(generator(b['mfcc']), b, scales)
            n = batch['mfcc'].shape[0]
            for p in PARTS:
                sums[p] += float(losses[p]) * n
            count += n
    generator.train()
    out = {p: sums[p] / count for p in PARTS}
    out['total'] = weighted_total(out, weights)
    return out


# -- checkpoints ------------------------------------------------------------------------------

def _atomic_write_text(path, text):
    tmp = f'{path}.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(text)
    os.replace(tmp, path)


def save_checkpoint(path, state):
    """torch.save ``state`` to ``path`` atomically (tmp file + os.replace)."""
    tmp = f'{path}.tmp'
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path, device='cpu'):
    """Read a training checkpoint; GestureError if it is missing, corrupt or not one."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise GestureError(f'{path}: no such checkpoint')
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # zip, pickle and storage errors all mean "unreadable"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise GestureError(f'{path}: corrupt or unreadable checkpoint ({first[:200]})') from None
    if not isinstance(state, dict) or state.get('format') != CHECKPOINT_FORMAT:
        raise GestureError(f'{path}: not a gesture_node training checkpoint')
    if state.get('version') != CHECKPOINT_VERSION:
        raise GestureError(f'{path}: checkpoint version {state.get("version")!r} is not '
                           f'supported (this gesture_node writes {CHECKPOINT_VERSION})')
    return state


def _load_state(module, state, what, path):
    try:
        module.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as e:
        first = str(e).strip().splitlines()[0]
        raise GestureError(f'{path}: {what} weights do not fit the config ({first})') from None


def _rng_state(device):
    state = {'torch': torch.get_rng_state()}
    if device.type == 'cuda':
        state['cuda'] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state, device):
    torch.set_rng_state(state['torch'].cpu())
    if device.type == 'cuda' and 'cuda' in state:
        torch.cuda.set_rng_state_all([s.cpu() for s in state['cuda']])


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


def _init_from(init_model, cfg, device, train_data, path_for_errors):
    """Load --init-model: (generator state dict, discriminator state or None, stats, cfg)."""
    if os.path.isdir(init_model):
        folder = os.path.join(init_model, 'checkpoints')
        path = os.path.join(folder, 'best.pt')
        if not os.path.isfile(path):
            path = os.path.join(folder, 'last.pt')
        state = load_checkpoint(path, device)
        old = state['config']
        if (old['method'] == 'lstm') != (cfg['method'] == 'lstm'):
            raise GestureError(f'--init-model {init_model}: a {old["method"]} run cannot start '
                               f'a {cfg["method"]} run (different networks)')
        cfg = _merge(cfg, {'model': old['model'], 'lstm': old['lstm']}, path_for_errors)
        same_disc = old['method'] == cfg['method']
        return (state['generator'], state.get('discriminator') if same_disc else None,
                stats_from_json(state['stats']), cfg)
    card, _ = card_mod.load_model_files(init_model)
    if card['model_config'].get('type') == baselines.LSTM_TYPE:
        raise GestureError(f'--init-model {init_model}: fine-tuning an exported LSTM is not '
                           f'supported; pass its RUN folder instead')
    if cfg['method'] == 'lstm':
        raise GestureError(f'--init-model {init_model}: a U-Net model cannot start an lstm run')
    generator = export.load_generator_from_onnx(init_model)
    out = card['output_normalization']
    stats = stats_from_json({'mfcc': card['input_normalization'],
                             **{p: out[p] for p in PARTS}})
    batch_size = cfg['optimizer']['batch_size']
    calibration = [to_tensors(train_data.batch(batch_indices(len(train_data), batch_size, 0, i),
                                               stats), 'cpu')['mfcc'] for i in range(4)]
    unfold_batchnorm(generator, calibration)
    model_keys = {k: v for k, v in generator.config.to_dict().items() if k in _MODEL_KEYS}
    model_keys['discriminator_widths'] = cfg['model']['discriminator_widths']
    cfg = _merge(cfg, {'model': model_keys}, path_for_errors)
    return generator.state_dict(), None, stats, cfg


# -- logging ----------------------------------------------------------------------------------

class RunLog:
    """log.csv (always) and TensorBoard events (when the tensorboard package is installed)."""

    def __init__(self, run_dir, start_iteration):
        self.path = os.path.join(run_dir, 'log.csv')
        rows = []
        if os.path.isfile(self.path):        # resume: drop rows after the checkpoint
            with open(self.path, newline='', encoding='utf-8') as f:
                rows = [r for r in csv.DictReader(f) if int(r['iteration']) <= start_iteration]
        with open(self.path, 'w', newline='', encoding='utf-8') as f:
            writer = csv.DictWriter(f, LOG_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        self.file = open(self.path, 'a', newline='', encoding='utf-8')
        self.csv = csv.DictWriter(self.file, LOG_COLUMNS)
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self.tensorboard = None
            print(f'tensorboard is not installed: logging to {self.path} only', file=sys.stderr)
        else:
            self.tensorboard = SummaryWriter(os.path.join(run_dir, 'tensorboard'),
                                             purge_step=start_iteration + 1)

    def write(self, iteration, wall_time, split, losses):
        """Append one row (missing losses empty) and the matching TensorBoard scalars."""
        row = {'iteration': iteration, 'wall_time': f'{wall_time:.3f}', 'split': split}
        row.update({k: f'{v:.6g}' for k, v in losses.items()})
        self.csv.writerow(row)
        self.file.flush()
        if self.tensorboard is not None:
            for key, value in losses.items():
                self.tensorboard.add_scalar(f'{split}/{key}', value, iteration)

    def close(self):
        """Close the files."""
        self.file.close()
        if self.tensorboard is not None:
            self.tensorboard.close()


class StopOnSignal:
    """Context manager: SIGINT / SIGTERM only set ``signal``; a second signal aborts at once."""

    def __init__(self):
        self.signal = None
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        return False


# -- the training loop ------------------------------------------------------------------------

def resolve_device(name):
    """torch.device for 'cpu' or 'cuda'; GestureError when CUDA is asked for but absent."""
    if name not in ('cpu', 'cuda'):
        raise GestureError(f'--device must be cpu or cuda, not {name!r}')
    if name == 'cuda' and not torch.cuda.is_available():
        raise GestureError(f'--device cuda: CUDA is not available (torch {torch.__version__}, '
                           f'{torch.cuda.device_count()} GPUs visible); use --device cpu')
    return torch.device(name)


def train(data, run_dir, config=None, resume=False, init_model=None, device='cpu', seed=None,
          iterations=None, progress=None, threads=None, val=None, test=None, val_data=None):
    """
    Train (or with ``resume`` continue) the run in ``run_dir`` on the dataset folders ``data``.

    ``config``: a YAML path or None (DEFAULTS); ``seed``, ``iterations`` and the split
    fractions ``val`` / ``test`` override it; ``val_data``: validation folder(s).
    ``threads``: torch CPU threads (None: torch's default). ``progress``: None shows the bar
    on a terminal only, True always, False never.
    Returns a dict: iteration, interrupted (a signal stopped it), losses (last train
    iteration), val (last validation), best_val, wall_time, checkpoint (path of last.pt).
    """
    data = [data] if isinstance(data, (str, os.PathLike)) else [os.fspath(d) for d in data]
    run_dir = os.fspath(run_dir)
    device = resolve_device(device)
    if threads is not None:
        if int(threads) < 1:
            raise GestureError(f'--threads must be >= 1, not {threads}')
        torch.set_num_threads(int(threads))
    ckpt_dir = os.path.join(run_dir, 'checkpoints')
    last_path, best_path = os.path.join(ckpt_dir, 'last.pt'), os.path.join(ckpt_dir, 'best.pt')
    state = None
    if resume:
        if config is not None or init_model is not None or seed is not None:
            raise GestureError('--resume continues RUN with its own config.yaml and seed: '
                               'drop --config / --init-model / --seed')
        state = load_checkpoint(last_path, device)
        cfg = _merge(state['config'], {'iterations': iterations} if iterations else {},
                     last_path)
        check_config(cfg, last_path)
    else:
        if os.path.isfile(last_path):
            raise GestureError(f'{run_dir} already holds a training run: pass --resume to '
                               f'continue it, or choose another -o')
        cfg = load_config(config, seed=seed, iterations=iterations)
        split = {k: v for k, v in (('val', val), ('test', test)) if v is not None}
        if split:
            cfg = _merge(cfg, {'data': split}, 'the command line')
            check_config(cfg, 'the command line')
    if resume and (val is not None or test is not None or val_data):
        raise GestureError('--resume continues RUN on its own split: drop --val / --test / '
                           '--val-data')
    val_folders = ([val_data] if isinstance(val_data, (str, os.PathLike))
                   else [os.fspath(v) for v in val_data or []])
    if resume:
        val_folders = state['data_info'].get('val_folders', [])
    train_data, val_data, data_info, split_json = prepare_data(data, cfg, val_folders)
    init_states = (None, None)
    if state is not None:
        stats = stats_from_json(state['stats'])
        if state['data_info']['train_windows'] != data_info['train_windows']:
            raise GestureError(
                f'{" ".join(data)} gives {data_info["train_windows"]} training windows, the '
                f'run was started on {state["data_info"]["train_windows"]}: resuming needs the '
                f'same data')
        data_info = state['data_info']
    elif init_model is not None:
        gen_state, disc_state, stats, cfg = _init_from(init_model, cfg, device, train_data,
                                                       config or 'config')
        init_states = (gen_state, disc_state)
    else:
        stats = dataset_mod.compute_stats(train_data)
    for part in ('mfcc',) + PARTS:
        for key in ('mean', 'std'):
            if not np.all(np.isfinite(stats[part][key])):
                raise GestureError(f'normalisation statistics of {part} are not finite: the '
                                   f'training data hold NaN or inf values')

    torch.manual_seed(cfg['seed'])
    generator, discriminator = baselines.build_models(cfg['method'], model_config(cfg),
                                                      lstm_config(cfg))
    generator.to(device).train()
    opt = cfg['optimizer']
    betas = tuple(opt['betas'])
    opt_g = torch.optim.Adam(generator.parameters(), lr=opt['lr'], betas=betas)
    opt_d = None
    if discriminator is not None:
        discriminator.to(device).train()
        opt_d = torch.optim.Adam(discriminator.parameters(), lr=opt['lr'], betas=betas)
    start, wall_time, best_val, val_losses, losses = 0, 0.0, math.inf, None, {}
    if state is not None:
        _load_state(generator, state['generator'], 'generator', last_path)
        _load_state(opt_g, state['opt_g'], 'generator optimiser', last_path)
        if discriminator is not None:
            _load_state(discriminator, state['discriminator'], 'discriminator', last_path)
            _load_state(opt_d, state['opt_d'], 'discriminator optimiser', last_path)
        start, wall_time, best_val = state['iteration'], state['wall_time'], state['best_val']
        val_losses, losses = state.get('val'), state.get('losses', {})
        _set_rng_state(state['rng'], device)
    else:
        if init_states[0] is not None:
            _load_state(generator, init_states[0], 'generator', init_model)
        if init_states[1] is not None and discriminator is not None:
            _load_state(discriminator, init_states[1], 'discriminator', init_model)
        os.makedirs(ckpt_dir, exist_ok=True)
        _atomic_write_text(os.path.join(run_dir, 'stats.json'),
                           json.dumps(stats_to_json(stats)) + '\n')
        _atomic_write_text(os.path.join(run_dir, 'split.json'), json.dumps(split_json) + '\n')
        data_info['init_model'] = os.path.abspath(init_model) if init_model else None
    _atomic_write_text(os.path.join(run_dir, 'config.yaml'),
                       yaml.safe_dump(cfg, sort_keys=False))

    total_iterations = cfg['iterations']
    weights = cfg['loss']
    scales = loss_scales(stats, weights['units'], device)
    batch_size = opt['batch_size']

    def checkpoint(path, iteration):
        save_checkpoint(path, {
            'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION,
            'iteration': iteration, 'config': cfg, 'stats': stats_to_json(stats),
            'data_info': data_info, 'wall_time': wall_time, 'best_val': best_val,
            'losses': losses, 'val': val_losses, 'rng': _rng_state(device),
            'generator': generator.state_dict(), 'opt_g': opt_g.state_dict(),
            'discriminator': discriminator.state_dict() if discriminator is not None else None,
            'opt_d': opt_d.state_dict() if opt_d is not None else None,
        })

    if start >= total_iterations:
        print(f'{run_dir}: already trained {start} iterations; pass --iterations N (> {start}) '
              f'to train further', file=sys.stderr)
        return {'iteration': start, 'interrupted': False, 'losses': losses, 'val': val_losses,
                'best_val': best_val, 'wall_time': wall_time, 'checkpoint': last_path}
    print(f'training {cfg["method"]} on {device}: {data_info["train_windows"]} train windows '
          f'({data_info["train_minutes"]:.1f} min), {data_info["val_windows"]} val windows, '
          f'{model_mod.count_parameters(generator)} generator parameters; iterations '
          f'{start} -> {total_iterations}; run folder {run_dir}', file=sys.stderr)
    log = RunLog(run_dir, start)
    bar = tqdm.tqdm(total=total_iterations, initial=start, dynamic_ncols=True, file=sys.stderr,
                    disable=None if progress is None else not progress)
    iteration, interrupted = start, False
    t_last = time.perf_counter()
    try:
        with StopOnSignal() as stop:
            while iteration < total_iterations:
                indices = batch_indices(len(train_data), batch_size, cfg['seed'], iteration)
                batch = to_tensors(train_data.batch(indices, stats), device)
                losses = train_step(generator, discriminator, opt_g, opt_d, batch, scales,
                                    weights)
                iteration += 1
                now = time.perf_counter()
                wall_time += now - t_last
                t_last = now
                if not math.isfinite(losses['total']):
                    raise GestureError(f'training diverged: the loss is {losses["total"]} at '
                                       f'iteration {iteration} (last checkpoint {last_path}); '
                                       f'try a lower optimizer.lr')
                if iteration % cfg['log_every'] == 0 or iteration == total_iterations:
                    log.write(iteration, wall_time, 'train', losses)
                if val_data is not None and (iteration % cfg['validate_every'] == 0
                                             or iteration == total_iterations):
                    val_losses = validate(generator, val_data, stats, scales, weights, device,
                                          batch_size)
                    log.write(iteration, wall_time, 'val', val_losses)
                    if val_losses['total'] < best_val:
                        best_val = val_losses['total']
                        checkpoint(best_path, iteration)
                bar.update(1)
                if iteration % cfg['log_every'] == 0:
                    shown = {SHORT_NAMES.get(k, k): f'{v:.3g}' for k, v in losses.items()}
                    if val_losses:
                        shown['val'] = f'{val_losses["total"]:.3g}'
                    bar.set_postfix(shown, refresh=False)
                if stop.signal is not None:
                    interrupted = True
                    break
                if iteration % cfg['checkpoint_every'] == 0 or iteration == total_iterations:
                    checkpoint(last_path, iteration)
            if interrupted:
                checkpoint(last_path, iteration)
    finally:
        bar.close()
        log.close()
    if interrupted:
        print(f'interrupted at iteration {iteration}: checkpoint {last_path}; continue with '
              f'gesture train {" ".join(data)} -o {run_dir} --resume', file=sys.stderr)
    return {'iteration': iteration, 'interrupted': interrupted, 'losses': losses,
            'val': val_losses, 'best_val': best_val, 'wall_time': wall_time,
            'checkpoint': last_path}


# -- export -----------------------------------------------------------------------------------

def export_run(run_dir, path, checkpoint='best', name=None):
    """Export RUN's best (or last) checkpoint to ``path`` (NAME.onnx + NAME.json); return card."""
    run_dir = os.fspath(run_dir)
    if checkpoint not in ('best', 'last'):
        raise GestureError(f'--checkpoint must be best or last, not {checkpoint!r}')
    if not os.path.isdir(run_dir):
        raise GestureError(f'{run_dir}: no such run folder')
    ckpt = os.path.join(run_dir, 'checkpoints', f'{checkpoint}.pt')
    if checkpoint == 'best' and not os.path.isfile(ckpt):
        last = os.path.join(run_dir, 'checkpoints', 'last.pt')
        if os.path.isfile(last):
            print(f'{run_dir}: no best.pt (no validation yet): exporting last.pt',
                  file=sys.stderr)
            ckpt, checkpoint = last, 'last'
    state = load_checkpoint(ckpt)
    cfg = state['config']
    generator, _ = baselines.build_models(cfg['method'], model_config(cfg), lstm_config(cfg))
    _load_state(generator, state['generator'], 'generator', ckpt)
    stats = stats_from_json(state['stats'])
    input_norm, output_norm = normalizers(stats)
    info = dict(state['data_info'])
    info.update({
        'method': cfg['method'], 'iterations': state['iteration'],
        'wall_time_s': round(state['wall_time'], 1), 'seed': cfg['seed'],
        'checkpoint': checkpoint, 'final_losses': state['losses'],
        'validation_losses': state['val'],
        'objective': dict(cfg['loss']),
        'optimizer': cfg['optimizer'], 'data_config': cfg['data'],
    })
    metrics = {}
    if state['val']:
        metrics['validation_loss'] = state['val']
    if cfg['method'] == 'lstm':
        return baselines.export_lstm(generator, path, input_norm, output_norm,
                                     receptive_field=cfg['data']['window'],
                                     training_info=info, metrics=metrics, name=name)
    return export.export_onnx(generator, model_config(cfg), path, input_norm, output_norm,
                              training_info=info, metrics=metrics, name=name)


# -- command line -----------------------------------------------------------------------------

def add_arguments(parser):
    """Add the ``gesture train DATA -o RUN`` arguments to ``parser``."""
    parser.add_argument('data', nargs='+', help='dataset folder(s) of .npz training clips')
    parser.add_argument('-o', '--output', required=True,
                        help='run folder (config.yaml, stats.json, checkpoints/, log.csv)')
    parser.add_argument('--config', help='training config YAML (default: the built-in '
                                         'config/train/default.yaml values)')
    parser.add_argument('--resume', action='store_true',
                        help='continue the run in -o from checkpoints/last.pt, exactly')
    parser.add_argument('--init-model', metavar='M.onnx|RUN',
                        help='fine-tune: start from an exported model or a run folder')
    parser.add_argument('--device', choices=('cpu', 'cuda'), default='cpu',
                        help='where to train (default cpu)')
    parser.add_argument('--seed', type=int, help='random seed (overrides the config)')
    parser.add_argument('--iterations', type=int,
                        help='total iterations (overrides the config; with --resume, extends)')
    parser.add_argument('--threads', type=int,
                        help="torch CPU threads (default: torch's choice, one per core)")
    parser.add_argument('--val', type=float, metavar='FRACTION',
                        help='share of the frames held out for validation (default 0.1)')
    parser.add_argument('--test', type=float, metavar='FRACTION',
                        help='share of the frames held out for testing (default 0.1; 0: none)')
    parser.add_argument('--val-data', nargs='+', metavar='FOLDER',
                        help='validation clips from these folders instead of a share of DATA')


def main(args):
    """Run ``gesture train`` with parsed ``args``; KeyboardInterrupt after a signal."""
    result = train(args.data, args.output, config=args.config, resume=args.resume,
                   init_model=args.init_model, device=args.device, seed=args.seed,
                   iterations=args.iterations, threads=args.threads, val=args.val,
                   test=args.test, val_data=args.val_data)
    if result['interrupted']:
        raise KeyboardInterrupt
    val = result['val']
    print(f'{args.output}: {result["iteration"]} iterations in {result["wall_time"]:.0f} s; '
          f'train loss {result["losses"].get("total", float("nan")):.4g}'
          + (f', val loss {val["total"]:.4g} (best {result["best_val"]:.4g})' if val else ''),
          file=sys.stderr)


def add_export_arguments(parser):
    """Add the ``gesture export RUN -o MODEL.onnx`` arguments to ``parser``."""
    parser.add_argument('run', help='training run folder (gesture train -o RUN)')
    parser.add_argument('-o', '--output', required=True,
                        help='model file NAME.onnx (its card NAME.json is written beside it)')
    parser.add_argument('--checkpoint', choices=('best', 'last'), default='best',
                        help='best validation loss (default) or the last checkpoint')
    parser.add_argument('--name', help='model name in the card (default: the file name)')


def export_main(args):
    """Run ``gesture export`` with parsed ``args``."""
    card = export_run(args.run, args.output, checkpoint=args.checkpoint, name=args.name)
    t = card['training']
    print(f'{args.output}: {t["method"]} model, {t["iterations"]} iterations '
          f'({t["checkpoint"]} checkpoint), card {card_mod.card_path(args.output)}',
          file=sys.stderr)
