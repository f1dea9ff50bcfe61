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

"""Training configuration: the built-in defaults, a YAML config merged over them, checks."""

import copy
import math
import os

import yaml

from gesture_node.data import dataset as dataset_mod
from gesture_node.errors import GestureError
from gesture_node.model import baselines
from gesture_node.model import unet as model_mod


MODEL_KEYS = ('encoder_widths', 'decoder_widths', 'discriminator_widths', 'out_kernel',
              'lookahead', 'prosody', 'styles', 'energy', 'channel_mean')

DEFAULTS = {
    'method': 'paper',
    'model': {k: v for k, v in model_mod.ModelConfig().to_dict().items() if k in MODEL_KEYS},
    'lstm': {'hidden': 200, 'layers': 1, 'delay': 6},
    'data': {'window': dataset_mod.WINDOW, 'stride': 8, 'val_stride': 32, 'val': 0.1,
             'test': 0.1, 'split_seed': 0, 'min_coverage': dataset_mod.MIN_COVERAGE,
             'teacher_model': ''},
    'loss': {'units': 'physical', 'face': 0.37, 'body': 600.0, 'hands': 840.0,
             'adversarial': 5.0, 'speed': 0.0, 'motion': 0.0, 'head_speed': 0.0,
             'head_spread': 0.0},
    'optimizer': {'lr': 5e-4, 'betas': [0.5, 0.999], 'batch_size': 25},
    'iterations': 20000,
    'seed': 0,
    'log_every': 10,
    'validate_every': 500,
    'checkpoint_every': 500,
}


# -- configuration ----------------------------------------------------------------------------

def merge_config(base, new, where, prefix=''):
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
            out[key] = merge_config(base[key], value, where, f'{name}.')
        else:
            out[key] = value
    return out


def saved_config(cfg, where):
    """Return a checkpoint's config, with keys added since it was written at their defaults."""
    return merge_config(DEFAULTS, cfg, where)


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
    for key in ('face', 'body', 'hands', 'adversarial', 'speed', 'motion', 'head_speed',
                'head_spread'):
        _check_number(cfg, f'loss.{key}', low=0, where=where)
    _check_number(cfg, 'optimizer.lr', low=1e-12, where=where)
    betas = cfg['optimizer']['betas']
    if not (isinstance(betas, list) and len(betas) == 2 and all(
            isinstance(b, (int, float)) and 0 <= b < 1 for b in betas)):
        raise GestureError(f'{where}: optimizer.betas must be two numbers in [0, 1)')
    if not isinstance(cfg['data'].get('teacher_model', ''), str):
        raise GestureError(f"{where}: data.teacher_model must be a model path or name, or ''")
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
        cfg = merge_config(cfg, loaded or {}, where)
    cfg = merge_config(cfg, {k: v for k, v in overrides.items() if v is not None}, where)
    check_config(cfg, where)
    return cfg


def model_config(cfg):
    """Return the ModelConfig (U-Net and discriminator widths) of a training config."""
    m = cfg['model']   # runs from before live models have no lookahead: symmetric
    return model_mod.ModelConfig(**{k: tuple(v) if isinstance(v, list) else v
                                    for k, v in m.items()})


def lstm_config(cfg):
    """Return the LSTMConfig of a training config."""
    return baselines.LSTMConfig(**cfg['lstm'])
