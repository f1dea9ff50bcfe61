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

"""Training data for torch: the split windows, normalisation, the seeded batch order."""

import functools
import json
import os

import numpy as np
import torch

from gesture_node import frames
from gesture_node.audio import features
from gesture_node.data import clips
from gesture_node.data import dataset as dataset_mod
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime

PARTS = dataset_mod.PARTS                      # ('face', 'body', 'hands')


# -- data -------------------------------------------------------------------------------------

def _clip_lengths(folders):
    paths = [p for folder in folders for p in clips.clip_paths(folder)]
    return [(p, dataset_mod.clip_length(p)) for p in paths]


def feature_name(cfg):
    """Return the dataset features a config's network reads (dataset.FEATURES' keys)."""
    if cfg['method'] == 'lstm':
        return 'mfcc'
    live = cfg['model'].get('lookahead', -1) >= 0
    if cfg['model'].get('prosody', False):
        name = 'mfcc_live_prosody' if live else 'mfcc_prosody'
    else:
        name = 'mfcc_live' if live else 'mfcc'
    return name + (dataset_mod.CHANNEL_MEAN if cfg['model'].get('channel_mean') else '')


def teacher_model_path(name):
    """
    Resolve ``data.teacher_model``: '' (none), a model file, or a bundled model's name.

    Return the absolute path or ''; GestureError when there is no such model.
    """
    if not name:
        return ''
    if os.path.isfile(name):
        return os.path.abspath(name)
    try:
        return runtime.default_model_path(os.path.basename(name))
    except GestureError:
        raise GestureError(f'data.teacher_model {name!r}: no such model file, and no bundled '
                           f'model of that name') from None


def teacher_targets(name):
    """Return speech -> the teacher's offline GestureSequence, or None without a teacher."""
    path = teacher_model_path(name)
    if not path:
        return None
    teacher = runtime.GestureModel.load(path)
    return lambda speech: teacher.generate(teacher.features(speech))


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
    audio = feature_name(cfg)
    teacher = teacher_targets(d.get('teacher_model', ''))
    conditioning = (tuple(cfg['model'].get('styles', ())), bool(cfg['model'].get('energy')))
    if cfg['method'] == 'lstm':
        conditioning = ((), False)
    train = dataset_mod.WindowDataset(splits['train'], window, d['stride'], features=audio,
                                      min_coverage=d['min_coverage'], targets_fn=teacher,
                                      conditioning=conditioning)
    val = (dataset_mod.WindowDataset(splits['val'], window, d['val_stride'], features=audio,
                                     min_coverage=d['min_coverage'], targets_fn=teacher,
                                     conditioning=conditioning)
           if splits['val'] else None)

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
        'teacher_model': teacher_model_path(d.get('teacher_model', '')) or None,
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


def normalizers(stats, channel=None):
    """(FeatureNormalizer, {part: TargetNormalizer}) of the run's stats (and channel mean)."""
    input_norm = features.FeatureNormalizer(stats['mfcc']['mean'], stats['mfcc']['std'],
                                            channel)
    output_norm = {p: card_mod.TargetNormalizer(stats[p]['mean'], stats[p]['std'], p)
                   for p in PARTS}
    return input_norm, output_norm


@functools.lru_cache(maxsize=2)
def epoch_order(n_windows, seed, epoch):
    """Return the window order of ``epoch``: a permutation seeded by (seed, epoch)."""
    return np.random.default_rng([seed, epoch]).permutation(n_windows)


def batch_indices(n_windows, batch_size, seed, iteration):
    """Window indices of the batch of ``iteration``: a seeded permutation per epoch."""
    per_epoch = max(1, n_windows // batch_size)
    epoch, k = divmod(iteration, per_epoch)
    return epoch_order(n_windows, seed, epoch)[k * batch_size:(k + 1) * batch_size]


def to_tensors(batch, device, dtype=None):
    """Turn a normalised numpy batch of (B, T, C) arrays into (B, C, T) tensors on ``device``."""
    return {k: torch.from_numpy(v).to(device, dtype).transpose(1, 2).contiguous()
            for k, v in batch.items()}
