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
The sync / off-sync experiment of Habibie et al. (IVA 2021, Table S1); needs torch.

Can the discriminator architecture tell speech and motion that belong together from the same
motion shifted in time? A :class:`gesture_node.model.unet.Discriminator` (6 conv blocks over MFCC ⊕
body ⊕ hands, here with narrow widths) is trained as a binary classifier:

* in sync: audio features and motion of frames [s, s + w),
* off sync: the audio of [s, s + w) with the motion of [s + d, s + d + w) of the same clip,
  |d| > w drawn at random (the paper's protocol: shifted by more than the window, so the two
  never overlap); where a clip is too short for that, the motion of another clip.

Training draws fresh balanced batches from the training clips (BCE with logits, Adam 1e-3);
inputs are standardised with the training clips' per-channel mean / std. The reported number is
the accuracy on held-out clips: every 4 frames one in-sync pair and one off-sync pair (seeded
offset), so chance is 0.5. It is measured for 16, 32 and 64-frame windows (1.1, 2.1, 4.3 s).

The same trained classifier also scores any other motion for the held-out audio
(:func:`accuracy` with generated motion): high accuracy means the motion is locked to the
speech the way real motion is; motion that ignores the audio scores near 0.5.

A clip here is a dict of aligned (T, 28) ``mfcc``, (T, 42) ``body`` (keypoints then head
rotation) and (T, 126) ``hands`` float arrays.
"""

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

from gesture_node.errors import GestureError
from gesture_node.model import unet as model_mod

WINDOWS = (16, 32, 64)
WIDTHS = (32, 32, 64, 64, 64, 64)
STEPS = 600
BATCH = 32
LR = 1e-3
EVAL_STRIDE = 4
KEYS = ('mfcc', 'body', 'hands')


def _offset_start(rng, s, length, window):
    """Draw a start s' in [0, length - window] with |s' - s| > window; None if none exists."""
    last = length - window
    choices = np.concatenate([np.arange(0, max(0, s - window)),
                              np.arange(s + window + 1, last + 1)])
    return int(rng.choice(choices)) if choices.size else None


def _pair(clips, c, s, window, rng):
    """Off-sync motion source for audio [s, s + w) of clip c: (clip index, start) or None."""
    s2 = _offset_start(rng, s, len(clips[c]['mfcc']), window)
    if s2 is not None:
        return c, s2
    others = [i for i, x in enumerate(clips) if i != c and len(x['mfcc']) >= window]
    if not others:
        return None
    o = others[int(rng.integers(len(others)))]
    return o, int(rng.integers(0, len(clips[o]['mfcc']) - window + 1))


def make_pairs(clips, window, rng, count=None, stride=EVAL_STRIDE):
    """
    Balanced in-sync / off-sync windows: (mfcc (N,28,w), body (N,42,w), hands, labels (N,)).

    ``count`` None: every ``stride`` frames of every clip one pair of each kind (evaluation);
    otherwise ``count`` random positions (training batches), half of each kind.
    """
    usable = [c for c, x in enumerate(clips) if len(x['mfcc']) >= window]
    if not usable:
        return None
    if count is None:
        positions = [(c, s) for c in usable
                     for s in range(0, len(clips[c]['mfcc']) - window + 1, stride)]
    else:
        weights = np.array([len(clips[c]['mfcc']) - window + 1 for c in usable], float)
        picks = rng.choice(usable, size=max(1, count // 2), p=weights / weights.sum())
        positions = [(int(c), int(rng.integers(0, len(clips[c]['mfcc']) - window + 1)))
                     for c in picks]
    rows = {k: [] for k in KEYS}
    labels = []
    for c, s in positions:
        off = _pair(clips, c, s, window, rng)
        if off is None:
            continue
        for label, (m, ms) in ((1.0, (c, s)), (0.0, off)):
            rows['mfcc'].append(clips[c]['mfcc'][s:s + window].T)
            rows['body'].append(clips[m]['body'][ms:ms + window].T)
            rows['hands'].append(clips[m]['hands'][ms:ms + window].T)
            labels.append(label)
    if not labels:
        return None
    return tuple(np.stack(rows[k]).astype(np.float32) for k in KEYS) + (
        np.array(labels, np.float32),)


def channel_stats(clips):
    """Per-channel mean / std (std >= 1e-3) of each array over all frames of ``clips``."""
    stats = {}
    for key in KEYS:
        x = np.concatenate([c[key] for c in clips]).astype(np.float64)
        stats[key] = (x.mean(axis=0).astype(np.float32),
                      np.maximum(x.std(axis=0), 1e-3).astype(np.float32))
    return stats


class SyncClassifier:
    """A discriminator trained to tell in-sync from off-sync windows of ``window`` frames."""

    def __init__(self, window, stats, widths=WIDTHS):
        self.window = window
        self.stats = stats
        self.net = model_mod.Discriminator(model_mod.ModelConfig(discriminator_widths=widths))

    def _tensors(self, batch):
        out = []
        for key, x in zip(KEYS, batch):
            mean, std = self.stats[key]
            out.append(torch.from_numpy((x - mean[None, :, None]) / std[None, :, None]))
        return out

    def logits(self, batch):
        """Logits (N,) for (mfcc, body, hands) windows; eval mode, no gradients."""
        self.net.eval()
        with torch.no_grad():
            return torch.cat([self.net(*self._tensors([b[i:i + 512] for b in batch]))
                              for i in range(0, len(batch[0]), 512)]).numpy()

    def fit(self, clips, steps=STEPS, batch=BATCH, lr=LR, seed=0, threads=1):
        """Train on fresh random balanced batches of ``clips``; return the last loss."""
        previous = torch.get_num_threads()
        torch.set_num_threads(int(threads))   # a small net: more threads only add contention
        try:
            return self._fit(clips, steps, batch, lr, seed)
        finally:
            torch.set_num_threads(previous)

    def _fit(self, clips, steps, batch, lr, seed):
        rng = np.random.default_rng([seed, self.window])
        torch.manual_seed(seed * 1000 + self.window)
        optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.net.train()
        loss = None
        for _ in range(int(steps)):
            pairs = make_pairs(clips, self.window, rng, count=batch)
            *x, y = pairs
            loss = F.binary_cross_entropy_with_logits(self.net(*self._tensors(x)),
                                                      torch.from_numpy(y))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        return None if loss is None else loss.item()


def accuracy(classifier, clips, seed=0):
    """Held-out accuracy on ``clips`` (chance 0.5) and the number of pairs; (None, 0) if none."""
    pairs = make_pairs(clips, classifier.window, np.random.default_rng([seed, 7]))
    if pairs is None:
        return None, 0
    *x, y = pairs
    return float(np.mean((classifier.logits(x) > 0) == (y > 0.5))), len(y)


def sync_experiment(train, heldout, windows=WINDOWS, steps=STEPS, seed=0):
    """
    Train one classifier per window on ``train`` clips, test on ``heldout``.

    Returns ({window: {'accuracy', 'pairs', 'train_loss'}}, {window: SyncClassifier}); windows
    longer than every training clip get accuracy None.
    """
    if not train or not heldout:
        raise GestureError('sync test: needs training clips and held-out clips')
    stats = channel_stats(train)
    results, classifiers = {}, {}
    for window in windows:
        if make_pairs(train, window, np.random.default_rng(0), count=2) is None:
            results[window] = {'accuracy': None, 'pairs': 0, 'train_loss': None}
            continue
        classifier = SyncClassifier(window, stats)
        loss = classifier.fit(train, steps=steps, seed=seed)
        acc, n = accuracy(classifier, heldout, seed)
        results[window] = {'accuracy': acc, 'pairs': n, 'train_loss': loss}
        classifiers[window] = classifier
    return results, classifiers
