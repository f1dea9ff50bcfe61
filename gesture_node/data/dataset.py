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
Training data: clips cut into aligned windows, leak-free splits, statistics, folder info.

:class:`WindowDataset` turns clips (:mod:`gesture_node.data.clips`) into the paper's 64-frame
windows:
per window ``mfcc`` (64, 28), the decoder targets ``face`` (64, 52), ``body`` (64, 42) and
``hands`` (64, 126), and the loss masks ``face_mask``, ``body_mask``, ``hands_mask`` of the same
shapes, expanded from the clip's per-frame confidences. Everything is numpy (float32); a torch
adapter belongs to the training code.

:func:`split_clips` splits by clip and, where there are too few clips, by time with a gap of one
window, so no window of one split overlaps a window of another; with very little data the
splits come off the ends of the longest clips. :func:`compute_stats` gives the
masked mean / std for normalisation: compute it on the train split only.
"""

from collections import Counter
from dataclasses import dataclass
import json
import logging
import os

import numpy as np

from gesture_node import frames
from gesture_node.audio import channel_mean
from gesture_node.audio import features
from gesture_node.audio import front_end
from gesture_node.audio import io
from gesture_node.data import clips
from gesture_node.errors import GestureError

WINDOW = 64               # frames per training window (the paper's 4.3 s)
MAX_MISMATCH = 2          # motion and audio feature frame counts may differ by this much
MIN_COVERAGE = 0.5        # keep a window if at least one part's mask mean reaches this
DEFAULT_ENERGY = 1.0      # the teacher energy of a clip that records none
PARTS = ('face', 'body', 'hands')
ARRAYS = ('mfcc',) + PARTS + tuple(f'{p}_mask' for p in PARTS)
FRONT_ENDS = {'mfcc': front_end.FrontEnd(), 'mfcc_live': front_end.FrontEnd('backward'),
              'mfcc_prosody': front_end.FrontEnd(prosody=True),
              'mfcc_live_prosody': front_end.FrontEnd('backward', prosody=True)}
CHANNEL_MEAN = '+channel_mean'    # a FEATURES name with it: the rows moved by their channel mean


def _moved(fe):
    moved = channel_mean.ChannelMean(fe.speech_column)
    return lambda audio: moved.apply(fe.compute(audio))


FEATURES = {**{name: fe.compute for name, fe in FRONT_ENDS.items()},
            **{name + CHANNEL_MEAN: _moved(fe) for name, fe in FRONT_ENDS.items()}}

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Segment:
    """Frames [start, stop) of the clip at ``path`` (``stop`` None: to the end)."""

    path: str
    start: int = 0
    stop: int = None


def clip_length(path):
    """Return the number of motion frames of the clip at ``path`` (reads only its body)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return int(z['body'].shape[0])
    except FileNotFoundError:
        raise GestureError(f'{path}: no such file') from None
    except Exception as e:
        raise GestureError(f'{path}: not a readable clip ({e})') from None


def _deal_whole_clips(usable, wanted, needed, seed):
    """
    Deal whole clips in seeded random order to val / test until each has its share.

    Return None if a requested split would stay empty.
    """
    total = sum(n for _, n in usable)
    order = [usable[i] for i in np.random.default_rng(seed).permutation(len(usable))]
    splits = {'train': [], 'val': [], 'test': []}
    for split in needed:
        taken = 0
        while len(order) > 1 and (taken == 0 or taken < wanted[split] * total):
            path, n = order.pop()
            splits[split].append(Segment(path, 0, n))
            taken += n
    splits['train'] = [Segment(p, 0, n) for p, n in order]
    return splits if all(splits[s] for s in needed) else None


def _cut_clips_in_time(usable, wanted, needed, window):
    """Each clip as train | gap | val | gap | test (gaps of one window); too short: all train."""
    splits = {'train': [], 'val': [], 'test': []}
    for path, n in usable:
        room = n - window * len(needed)
        size = {s: int(round(wanted[s] * room)) for s in needed}
        train = room - sum(size.values())
        if any(v < window for v in size.values()) or train < window:
            splits['train'].append(Segment(path, 0, n))
            continue
        _cut(splits, path, train, size, window)
    return splits


def _cut(splits, path, train, size, window):
    """Append [0, train) to train, then per split a gap of ``window`` and ``size[split]``."""
    splits['train'].append(Segment(path, 0, train))
    start = train
    for split, n in size.items():
        start += window
        splits[split].append(Segment(path, start, start + n))
        start += n


def _cut_longest_clips(usable, wanted, needed, window):
    """
    Cut val / test off the ends of the longest clips, each at least one window.

    Clips are cut until val and test hold their share of all frames; the others stay whole
    in train.

    For a little data (one 40 s video: 600 frames) where a proportional cut of every clip
    would give no split a whole window. A clip needs one train window, and per split a gap
    and a window: 5 windows (21 s) for val and test.
    """
    total = sum(n for _, n in usable)
    remaining = {s: max(window, int(round(wanted[s] * total))) for s in needed}
    splits = {'train': [], 'val': [], 'test': []}
    for path, n in sorted(usable, key=lambda item: (-item[1], item[0])):
        room = n - window * (len(needed) + 1)          # the gaps and one train window
        todo = [s for s in needed if remaining[s] > 0]
        if not todo or room < window * len(todo):
            splits['train'].append(Segment(path, 0, n))
            continue
        size = {s: max(window, min(remaining[s], room // len(todo))) for s in todo}
        _cut(splits, path, n - sum(size.values()) - window * len(todo), size, window)
        for split in todo:
            remaining[split] -= size[split]
    return splits


def split_lengths(lengths, val=0.1, test=0.1, seed=0, window=WINDOW):
    """
    Split clips given as [(path, n_frames)] into {'train', 'val', 'test': [Segment]}.

    With enough clips (each requested split gets one and one is left for train) whole clips are
    dealt out in a seeded random order until val and test each hold their share of the frames.
    Otherwise every clip is cut in time as train | gap | val | gap | test, each gap one window
    long, so no window of one split overlaps another; a clip too short for that stays whole in
    train. Clips shorter than a window go to train (the dataset skips them). GestureError when a
    requested split ends up without a single window.
    """
    if not (0 <= val < 1 and 0 <= test < 1 and val + test < 1):
        raise GestureError(f'val ({val}) and test ({test}) must be fractions with a sum below 1')
    wanted = {'val': val, 'test': test}
    needed = [s for s in ('val', 'test') if wanted[s] > 0]
    usable = [(p, n) for p, n in lengths if n >= window]
    splits = None
    if len(usable) > len(needed) and all(wanted[s] * len(usable) >= 1 for s in needed):
        splits = _deal_whole_clips(usable, wanted, needed, seed)
    if splits is None:
        splits = _cut_clips_in_time(usable, wanted, needed, window)
        if not all(splits[s] for s in needed):
            splits = _cut_longest_clips(usable, wanted, needed, window)
    splits['train'] += [Segment(p, 0, n) for p, n in lengths if n < window]
    for split in needed + ['train']:
        if not any(s.stop - s.start >= window for s in splits[split]):
            frames_total = sum(n for _, n in lengths)
            longest = max((n for _, n in lengths), default=0)
            need = window * (2 * len(needed) + 1)
            raise GestureError(
                f'not enough data for a {split} split: {len(lengths)} clips, {frames_total} '
                f'frames (longest {longest}); each split needs a {window}-frame window plus '
                f'a gap, so a clip of at least {need} frames ({need / frames.FPS:.1f} s) or '
                f'{len(needed) + 1} clips of {window}+ frames would do; or give a '
                'validation folder (--val-data) and --test 0')
    return splits


def split_clips(paths, val=0.1, test=0.1, seed=0, window=WINDOW):
    """Split clip files (or a dataset folder) into train / val / test segments, leak-free."""
    if isinstance(paths, (str, os.PathLike)):
        paths = clips.clip_paths(paths)
    if not paths:
        raise GestureError('no clips to split')
    return split_lengths([(str(p), clip_length(p)) for p in paths], val, test, seed, window)


def _masks(confidence):
    """Per-frame coverage (T,) of each part, from a clip's confidence arrays."""
    body = confidence['confidence_body']
    head = body[:, frames.BODY['head_center']]
    return {
        'face': confidence['confidence_face'],
        'body': (3 * body.sum(axis=1) + 3 * head) / frames.BODY_DIM,
        'hands': confidence['confidence_hands'].mean(axis=1),
    }


def _expand_masks(confidence, start, stop):
    """Expand confidences to the loss masks of frames [start, stop): (n, 52), (n, 42), (n, 126)."""
    body = confidence['confidence_body'][start:stop]
    head = body[:, frames.BODY['head_center']:frames.BODY['head_center'] + 1]
    n_hand = frames.HANDS_DIM // 2
    return {
        'face_mask': np.repeat(confidence['confidence_face'][start:stop, None],
                               frames.FACE_DIM, axis=1),
        'body_mask': np.concatenate([np.repeat(body, 3, axis=1), np.repeat(head, 3, axis=1)],
                                    axis=1),
        'hands_mask': np.repeat(confidence['confidence_hands'][start:stop], n_hand, axis=1),
    }


def conditioning_columns(meta, styles=(), energy=False, n_frames=1):
    """
    Return a clip's constant conditioning columns (n_frames, len(styles) + energy), float32.

    One-hot of the clip's teacher style (``meta['style']``; all zero for a style not among
    ``styles`` or none), then its teacher energy (``meta['energy']``, 1.0 where the clip does
    not record one: the default teacher).
    """
    row = [1.0 if meta.get('style') == s else 0.0 for s in styles]
    if energy:
        row.append(float(meta.get('energy', DEFAULT_ENERGY)))
    return np.tile(np.asarray(row, np.float32), (n_frames, 1))


class _ClipArrays:
    """One loaded clip: aligned features, targets and confidences (float32, T frames)."""

    def __init__(self, path, feature_fn, targets_fn=None, conditioning=((), False)):
        clip = clips.load_clip(path)
        speech = io.resample(clip.audio, clip.sample_rate, features.SAMPLE_RATE)
        feats = np.asarray(feature_fn(speech), np.float32)
        if conditioning[0] or conditioning[1]:
            feats = np.concatenate([feats, conditioning_columns(clip.meta, *conditioning,
                                                                n_frames=len(feats))], axis=1)
        if targets_fn is not None:      # distillation: a teacher's motion, complete everywhere
            clip = clips.Clip(targets_fn(speech), speech, features.SAMPLE_RATE, meta=clip.meta)
        t_motion, t_audio = len(clip.sequence), feats.shape[0]
        if abs(t_motion - t_audio) > MAX_MISMATCH:
            raise GestureError(
                f'{path}: motion has {t_motion} frames but its audio gives {t_audio} feature '
                f'frames (more than {MAX_MISMATCH} apart: audio and motion are not aligned)')
        t = min(t_motion, t_audio)
        face, body, hands = clip.sequence.decoder_vectors()
        self.path = path
        self.meta = clip.meta
        self.length = t
        self.arrays = {'mfcc': feats[:t], 'face': face[:t], 'body': body[:t],
                       'hands': hands[:t]}
        self.confidence = {k: v[:t] for k, v in clip.confidence.items()}


class WindowDataset:
    """
    Windows of ``window`` frames every ``stride`` frames over clips or clip segments.

    ``source``: a dataset folder, or a list of clip paths and/or :class:`Segment` s (e.g. one
    split of :func:`split_clips`). ``features``: the audio features, 'mfcc' (28 per frame) or
    'mfcc_live' (the same with backward deltas, for live models). ``targets_fn``: 16 kHz speech
    -> GestureSequence, replacing each clip's motion (distillation from a teacher model; its
    targets have full confidence).
    Windows where no part's mask averages ``min_coverage`` are dropped. Clips (segments) shorter
    than a window are skipped with a warning; GestureError if no window is left.
    """

    def __init__(self, source, window=WINDOW, stride=1, features='mfcc',
                 min_coverage=MIN_COVERAGE, targets_fn=None, conditioning=((), False)):
        if isinstance(source, (str, os.PathLike)):
            source = clips.clip_paths(source)
        segments = [s if isinstance(s, Segment) else Segment(str(s)) for s in source]
        if not segments:
            raise GestureError('no clips given')
        if int(window) != window or window < 1:
            raise GestureError(f'window must be a positive number of frames, got {window}')
        if int(stride) != stride or not 1 <= stride <= window:
            raise GestureError(f'stride must be 1..{window} frames, got {stride}')
        if features not in FEATURES:
            raise GestureError(f'unknown features {features!r} (known: {", ".join(FEATURES)})')
        self.window, self.stride = int(window), int(stride)
        loaded = {}
        self.clips, self.ranges, index = [], [], []
        self.skipped_short = self.dropped_masked = 0
        for seg in segments:
            if seg.path not in loaded:
                loaded[seg.path] = len(self.clips)
                self.clips.append(_ClipArrays(seg.path, FEATURES[features], targets_fn,
                                              conditioning))
            c = loaded[seg.path]
            length = self.clips[c].length
            start, stop = seg.start, length if seg.stop is None else min(length, seg.stop)
            if stop - start < self.window:
                self.skipped_short += 1
                continue
            self.ranges.append((c, start, stop))
            starts = np.arange(start, stop - self.window + 1, self.stride)
            cover = np.stack(list(_masks(self.clips[c].confidence).values()), axis=1)
            csum = np.concatenate([np.zeros((1, 3)), np.cumsum(cover, axis=0)])
            mean = (csum[starts + self.window] - csum[starts]) / self.window
            keep = mean.max(axis=1) >= min_coverage
            self.dropped_masked += int(np.count_nonzero(~keep))
            index += [(c, s) for s in starts[keep]]
        if self.skipped_short:
            log.warning('%d of %d clips/segments are shorter than a window (%d frames) and were '
                        'skipped', self.skipped_short, len(segments), self.window)
        if not self.ranges:
            raise GestureError(f'all {len(segments)} clips/segments are shorter than a window '
                               f'({self.window} frames = {self.window / frames.FPS:.1f} s)')
        if not index:
            raise GestureError(f'every window has masks mostly zero (no part reaches a mean '
                               f'confidence of {min_coverage}): nothing to train on')
        self.index = np.array(index, np.int64)

    @property
    def feature_dim(self):
        """Return the feature columns per frame (28, or 32 with the prosody channels)."""
        return self.clips[0].arrays['mfcc'].shape[1] if self.clips else 0

    def __len__(self):
        return len(self.index)

    def __getitem__(self, i):
        """Window ``i``: dict of the :data:`ARRAYS` arrays, each (window, dim) float32."""
        c, start = self.index[i]
        clip, stop = self.clips[c], start + self.window
        out = {k: v[start:stop] for k, v in clip.arrays.items()}
        out.update(_expand_masks(clip.confidence, start, stop))
        return out

    def batch(self, indices, stats=None):
        """Stack windows ``indices``: dict of (B, window, dim) arrays, normalised by ``stats``."""
        items = [self[i] for i in indices]
        out = {k: np.stack([item[k] for item in items]) for k in ARRAYS}
        return normalise(out, stats) if stats is not None else out

    def batches(self, batch_size, shuffle=True, seed=0, drop_last=False, stats=None):
        """Yield the whole dataset once, batch by batch, shuffled by ``seed`` (new per epoch)."""
        order = (np.random.default_rng(seed).permutation(len(self)) if shuffle
                 else np.arange(len(self)))
        stop = len(order) - len(order) % batch_size if drop_last else len(order)
        for i in range(0, stop, batch_size):
            yield self.batch(order[i:i + batch_size], stats)


def _weighted_stats(blocks, floor):
    """Mean and std over rows of (values, weights) blocks; std floored; zero weight -> 0 / 1."""
    total = sum(w.sum(axis=0) for _, w in blocks)
    safe = np.maximum(total, 1e-12)
    mean = sum((x * w).sum(axis=0) for x, w in blocks) / safe
    var = sum((w * (x - mean) ** 2).sum(axis=0) for x, w in blocks) / safe
    std = np.maximum(np.sqrt(var), floor)
    empty = total <= 0
    mean[empty], std[empty] = 0.0, 1.0
    return {'mean': mean.astype(np.float32), 'std': std.astype(np.float32)}


def compute_stats(dataset):
    """
    Masked mean / std of every array of ``dataset`` (use the train split only).

    Each frame of the dataset's clip ranges counts once; target dimensions are weighted by their
    masks. Returns {'mfcc' | 'face' | 'body' | 'hands': {'mean': (dim,), 'std': (dim,)}}; a
    dimension without any weight gets mean 0, std 1.
    """
    blocks = {k: [] for k in ('mfcc',) + PARTS}
    for c, start, stop in dataset.ranges:
        clip = dataset.clips[c]
        masks = _expand_masks(clip.confidence, start, stop)
        for key, rows in blocks.items():
            x = clip.arrays[key][start:stop].astype(np.float64)
            w = masks[f'{key}_mask'] if key != 'mfcc' else np.ones_like(x)
            rows.append((x, w))
    return {k: _weighted_stats(v, features.STD_FLOOR) for k, v in blocks.items()}


def normalise(batch, stats):
    """Copy of ``batch`` with mfcc and targets standardised by ``stats`` (masks unchanged)."""
    out = dict(batch)
    for key, s in stats.items():
        out[key] = ((batch[key] - s['mean']) / s['std']).astype(np.float32)
    return out


def dataset_info(folder, window=WINDOW):
    """
    Summary of a dataset folder: size, subjects, per-part coverage, sources and licences.

    Unreadable clips are listed under 'unreadable' rather than stopping the survey.
    """
    paths = clips.clip_paths(folder)
    info = {'folder': str(folder), 'window': window, 'clips': 0, 'frames': 0, 'minutes': 0.0,
            'too_short': 0,
            'subjects': {}, 'sources': {}, 'licences': {}, 'unreadable': []}
    subjects, sources, licences = Counter(), Counter(), Counter()
    covered = {p: 0.0 for p in PARTS}
    for path in paths:
        try:
            clip = clips.load_clip(path)
        except GestureError as e:
            info['unreadable'].append([path, str(e)])
            continue
        t = len(clip.sequence)
        minutes = clip.duration / 60.0
        info['clips'] += 1
        info['frames'] += t
        info['minutes'] += minutes
        info['too_short'] += int(t < window)
        subjects[str(clip.meta.get('subject', 'unknown'))] += minutes
        sources[str(clip.meta.get('corpus', clip.meta.get('source', 'unknown')))] += minutes
        licences[str(clip.meta.get('licence', 'unknown'))] += minutes
        for part, per_frame in _masks(clip.confidence).items():
            covered[part] += float(per_frame.sum())
    for key, counter in (('subjects', subjects), ('sources', sources), ('licences', licences)):
        info[key] = dict(counter.most_common())
    info['coverage'] = {p: (v / info['frames'] if info['frames'] else 0.0)
                        for p, v in covered.items()}
    description = os.path.join(folder, 'dataset.json')
    if os.path.isfile(description):
        try:
            with open(description) as f:
                info['description'] = json.load(f)
        except ValueError as e:
            info['unreadable'].append([description, f'not valid JSON ({e})'])
    return info


def format_info(info, top=10):
    """Human-readable lines of a :func:`dataset_info` dict."""
    lines = [f'{info["folder"]}: {info["clips"]} clips, {info["minutes"]:.1f} min '
             f'({info["frames"]} frames at {frames.FPS} Hz)']
    cov = info['coverage']
    lines.append('coverage (mean confidence): ' + ', '.join(f'{p} {cov[p]:.2f}' for p in PARTS))
    for key in ('subjects', 'sources', 'licences'):
        items = list(info[key].items())
        lines.append(f'{key} ({len(items)}):')
        lines += [f'  {name}: {minutes:.1f} min' for name, minutes in items[:top]]
        if len(items) > top:
            lines.append(f'  ... and {len(items) - top} more')
    if info['too_short']:
        lines.append(f'{info["too_short"]} clips are shorter than a {info["window"]}-frame '
                     f'window and give no training windows')
    if 'description' in info:
        lines.append('dataset.json: ' + json.dumps(info['description']))
    for path, message in info['unreadable']:
        lines.append(f'unreadable: {message}' if path in message else f'unreadable: {path}: '
                     f'{message}')
    return '\n'.join(lines)


def add_arguments(parser):
    """Add the ``gesture dataset info DIR`` arguments to ``parser``."""
    parser.add_argument('folder', help='dataset folder of .npz clips')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')


def main(args):
    """Run ``gesture dataset info`` with parsed ``args``; GestureError if a clip is unreadable."""
    info = dataset_info(args.folder)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    if info['unreadable']:
        raise GestureError(f'{len(info["unreadable"])} unreadable file(s) in {args.folder}')
