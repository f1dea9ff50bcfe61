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
The motion encoder of the Fréchet gesture distance (FGD, Yoon et al. 2020).

FGD compares two sets of 64-frame motion windows through the bottleneck features of a motion
autoencoder (``metrics.frechet_distance``). The encoder is the project's own:

* Input: a window of 64 frames (4.3 s) of the 13 body and 42 hand keypoints, 165 values per
  frame in metres (``gesture_body``), channels first: (B, 165, 64). Head rotation and face are
  left out (FGD measures body language).
* Encoder: Conv1d(165->128, k5) - LeakyReLU(0.2), then 3 x [Conv1d(k4, stride 2) -
  LeakyReLU] (128, 128, 64 channels; 64 -> 32 -> 16 -> 8 frames), flatten (512), Linear -> 32
  features. Decoder: Linear(32 -> 512), 3 x [ConvTranspose1d(k4, stride 2) - LeakyReLU] back to
  64 frames, Conv1d(k5) -> 165.
* Recipe (:func:`train_fgd_encoder`): windows every 8 frames of every clip whose licence
  allows shipped weights (:func:`shippable`); windows where the body or hand confidence
  averages below 0.9 are left out. Clips are split leak-free (dataset.split_lengths, 10 %
  validation). Per-value standardisation (mean / std over the training frames, std >= 1 mm);
  loss = L1 of the reconstruction + L1 of its frame-to-frame differences (normalised units);
  Adam, lr 1e-3, batch 64, 4000 steps, seed 0. The standardisation is folded into the first
  convolution before export, so the ONNX encoder takes metres.
* Data policy (conservative): the encoder is a file that ships (``models/fgd_encoder.onnx``),
  so it is trained only on data whose licence allows that: the synthetic corpus and annotated
  video under a permissive licence. BEAT2 (CC BY-NC, evaluation only) and any clip without a
  licence, or with a non-commercial / evaluation-only / research-only one, are skipped and
  counted in the card. FGD values therefore say how far motion is from the *training
  distribution's* feature space, not from BEAT2's own.

The saved encoder is ``NAME.onnx`` plus its card ``NAME.json`` (window, layout, feature size,
normalisation that was folded in, training data and losses, ``onnx_sha256``). Inference
(:class:`FGDEncoder`) needs only onnxruntime; training needs torch, imported when called.
"""

import datetime
import json
import os
import re
import sys
import tempfile
import time
import warnings

import numpy as np
import onnxruntime as ort

from gesture_node import frames
from gesture_node.data import clips
from gesture_node.data import dataset
from gesture_node.errors import GestureError
from gesture_node.evaluate import metrics
from gesture_node.model import card as card_mod
from gesture_node.model import runtime

FORMAT = 'gesture_node fgd encoder'
FORMAT_VERSION = 1
ENCODER_FILE = 'fgd_encoder.onnx'
WINDOW = 64
STRIDE = 8
N_POINTS = frames.N_BODY + 2 * frames.N_HAND          # 55 keypoints
MOTION_DIM = 3 * N_POINTS                              # 165 values per frame
FEATURE_DIM = 32
WIDTHS = (128, 128, 128, 64)
MIN_CONFIDENCE = 0.9
STD_FLOOR = 1e-3
INPUT_NAME = 'motion'
OUTPUT_NAME = 'features'
NOT_SHIPPABLE = re.compile(
    r'\bnc\b|by-nc|non-?commercial|evaluation only|research only|never in shipped', re.I)
RECIPE = {'window': WINDOW, 'stride': STRIDE, 'feature_dim': FEATURE_DIM,
          'widths': list(WIDTHS), 'loss': 'L1 reconstruction + L1 of frame differences '
          '(standardised units)', 'optimizer': 'Adam', 'lr': 1e-3, 'batch': 64, 'steps': 4000,
          'val_fraction': 0.1, 'min_confidence': MIN_CONFIDENCE, 'seed': 0}


def default_encoder_path():
    """Path of the bundled ``models/fgd_encoder.onnx``, or None when there is none."""
    for folder in runtime._model_dirs():
        path = os.path.join(folder, ENCODER_FILE)
        if os.path.isfile(path):
            return path
    return None


def shippable(meta):
    """Return (True, '') if a clip's licence allows shipped weights, else (False, reason)."""
    licence = str(meta.get('licence', '')).strip()
    if not licence or licence.lower() == 'unknown':
        return False, 'no licence in the clip meta'
    if str(meta.get('corpus', '')).upper() == 'BEAT2' or NOT_SHIPPABLE.search(licence):
        return False, f'licence does not allow shipped weights ({licence})'
    return True, ''


def motion_matrix(seq):
    """Per-frame encoder input of a GestureSequence: (T, 165) float32, metres."""
    return metrics.keypoints(seq).reshape(len(seq), MOTION_DIM).astype(np.float32)


def motion_windows(seq, stride=STRIDE, window=WINDOW):
    """(N, 165, 64) encoder inputs: ``window``-frame windows every ``stride`` frames."""
    x = motion_matrix(seq)
    if len(x) < window:
        return np.zeros((0, MOTION_DIM, window), np.float32)
    return np.stack([x[s:s + window].T for s in range(0, len(x) - window + 1, stride)])


class FGDEncoder:
    """A loaded FGD encoder (``NAME.onnx`` + ``NAME.json``): :meth:`features` of windows."""

    def __init__(self, card, onnx_data, where):
        self.card, self.path = card, where
        self.window = int(card['window'])
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(onnx_data, options,
                                                providers=['CPUExecutionProvider'])
        except Exception as e:  # onnxruntime has its own exception types
            raise GestureError(f'{where}: not a loadable ONNX encoder ({e})') from None

    @classmethod
    def load(cls, path):
        """Load ``path`` and the card beside it; GestureError if either does not fit."""
        path = os.fspath(path)
        json_path = card_mod.card_path(path)
        for p in (path, json_path):
            if not os.path.isfile(p):
                raise GestureError(f'FGD encoder: no file {p}')
        try:
            with open(json_path, encoding='utf-8') as f:
                card = json.load(f)
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise GestureError(f'{json_path}: unreadable FGD encoder card ({e})') from None
        if not isinstance(card, dict) or card.get('format') != FORMAT:
            raise GestureError(f'{json_path}: not an FGD encoder card')
        if card.get('format_version') != FORMAT_VERSION:
            raise GestureError(f'{json_path}: FGD encoder card version '
                               f'{card.get("format_version")!r} is not {FORMAT_VERSION}')
        if card.get('frame_layout') != card_mod.frame_layout() or card.get('fps') != frames.FPS:
            raise GestureError(f'{json_path}: encoder was trained on another frame layout')
        with open(path, 'rb') as f:
            data = f.read()
        if card_mod.sha256_bytes(data) != card.get('onnx_sha256'):
            raise GestureError(f'{json_path} does not describe {os.path.basename(path)} '
                               f'(onnx_sha256 mismatch)')
        return cls(card, data, path)

    def features(self, windows):
        """Encode (N, 165, 64) windows in metres; return their (N, 32) features, float64."""
        windows = np.ascontiguousarray(windows, np.float32)
        if windows.ndim != 3 or windows.shape[1:] != (MOTION_DIM, self.window):
            raise GestureError(f'FGD encoder: windows have shape {windows.shape}, expected '
                               f'(N, {MOTION_DIM}, {self.window})')
        out = [self.session.run([OUTPUT_NAME], {INPUT_NAME: windows[i:i + 256]})[0]
               for i in range(0, len(windows), 256)]
        return np.concatenate(out).astype(np.float64) if out else np.zeros((0, FEATURE_DIM))


def build_autoencoder(widths=WIDTHS, feature_dim=FEATURE_DIM):
    """Return (encoder, decoder) torch modules (see the module docstring)."""
    from torch import nn
    w0, w1, w2, w3 = widths
    bottom = WINDOW // 8
    encoder = nn.Sequential(
        nn.Conv1d(MOTION_DIM, w0, 5, padding=2), nn.LeakyReLU(0.2),
        nn.Conv1d(w0, w1, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.Conv1d(w1, w2, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.Conv1d(w2, w3, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.Flatten(), nn.Linear(w3 * bottom, feature_dim))
    decoder = nn.Sequential(
        nn.Linear(feature_dim, w3 * bottom), nn.Unflatten(1, (w3, bottom)), nn.LeakyReLU(0.2),
        nn.ConvTranspose1d(w3, w2, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.ConvTranspose1d(w2, w1, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.ConvTranspose1d(w1, w0, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
        nn.Conv1d(w0, MOTION_DIM, 5, padding=2))
    return encoder, decoder


def _collect(folders, log):
    """Shippable clip paths with their lengths, and the skipped ones with reasons."""
    lengths, skipped = [], []
    for folder in folders:
        for path in clips.clip_paths(folder):
            clip = clips.load_clip(path)
            ok, reason = shippable(clip.meta)
            if ok:
                lengths.append((path, len(clip.sequence)))
            else:
                skipped.append([path, reason])
    if skipped:
        log(f'FGD encoder: skipped {len(skipped)} clip(s) whose licence does not allow shipped '
            f'weights (e.g. {skipped[0][1]})')
    if not lengths:
        raise GestureError('FGD encoder: no clip with a licence that allows shipped weights '
                           f'in {", ".join(map(str, folders))}')
    return lengths, skipped


def _describe(folder):
    """Return the scalar fields of a folder's dataset.json (how it was made), or {}."""
    try:
        with open(os.path.join(folder, 'dataset.json'), encoding='utf-8') as f:
            manifest = json.load(f)
    except (OSError, ValueError):
        return {}
    if not isinstance(manifest, dict):
        return {}
    return {k: v for k, v in manifest.items() if isinstance(v, (str, int, float, bool))}


def _segment_windows(segments, stride):
    """(N, 165, 64) windows of clip segments where body and hands are tracked."""
    out = []
    for seg in segments:
        clip = clips.load_clip(seg.path)
        stop = len(clip.sequence) if seg.stop is None else seg.stop
        seq = clip.sequence.frames_between(seg.start, stop)
        conf = np.minimum(clip.confidence['confidence_body'].mean(axis=1),
                          clip.confidence['confidence_hands'].mean(axis=1))[seg.start:stop]
        windows = motion_windows(seq, stride)
        keep = [conf[s:s + WINDOW].mean() >= MIN_CONFIDENCE
                for s in range(0, len(seq) - WINDOW + 1, stride)]
        out.append(windows[np.array(keep, bool)] if len(windows) else windows)
    return np.concatenate(out) if out else np.zeros((0, MOTION_DIM, WINDOW), np.float32)


def _fold_normalisation(encoder, mean, std):
    """Make ``encoder`` take metres: fold (x - mean) / std into its first convolution."""
    import torch
    conv = encoder[0]
    with torch.no_grad():
        m = torch.as_tensor(mean, dtype=conv.weight.dtype)
        s = torch.as_tensor(std, dtype=conv.weight.dtype)
        w = conv.weight / s[None, :, None]
        conv.bias -= (w * m[None, :, None]).sum(dim=(1, 2))
        conv.weight.copy_(w)


def _export(encoder, path):
    """ONNX bytes of ``encoder`` (dynamic batch), checked against torch; written to path."""
    import onnx
    import torch
    dummy = torch.zeros(1, MOTION_DIM, WINDOW)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter('ignore')
        onnx_path = os.path.join(tmp, 'encoder.onnx')
        torch.onnx.export(encoder, (dummy,), onnx_path, dynamo=False, opset_version=17,
                          input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: 'batch'}, OUTPUT_NAME: {0: 'batch'}})
        onnx.checker.check_model(onnx_path, full_check=True)
        with open(onnx_path, 'rb') as f:
            data = f.read()
    x = np.random.default_rng(0).normal(0.0, 0.3, (3, MOTION_DIM, WINDOW)).astype(np.float32)
    got = ort.InferenceSession(data, providers=['CPUExecutionProvider']).run(
        [OUTPUT_NAME], {INPUT_NAME: x})[0]
    with torch.no_grad():
        want = encoder(torch.from_numpy(x)).numpy()
    if float(np.abs(got - want).max()) > 1e-3 * max(1.0, float(np.abs(want).max())):
        raise GestureError('FGD encoder export: onnxruntime disagrees with torch')
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + '.tmp', 'wb') as f:
        f.write(data)
    os.replace(path + '.tmp', path)
    return data


def _loss(decoder, encoder, x):
    """L1 reconstruction + L1 of frame differences, standardised units."""
    y = decoder(encoder(x))
    return (y - x).abs().mean() + ((y[..., 1:] - y[..., :-1]) - (x[..., 1:] - x[..., :-1])
                                   ).abs().mean()


def _fit(train_x, val_x, mean, std, steps, batch, lr, seed, log):
    """Train the autoencoder on standardised windows; return (encoder, L1 errors in metres)."""
    import torch
    torch.manual_seed(seed)
    encoder, decoder = build_autoencoder()
    optimizer = torch.optim.Adam(list(encoder.parameters()) + list(decoder.parameters()), lr=lr)

    def standardised(x):
        return torch.from_numpy(((x - mean[:, None]) / std[:, None]).astype(np.float32))
    norm = standardised(train_x)
    rng = np.random.default_rng(seed)
    for step in range(1, steps + 1):
        idx = torch.from_numpy(rng.integers(0, len(norm), min(batch, len(norm))))
        loss = _loss(decoder, encoder, norm[idx])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 500 == 0 or step == steps:
            log(f'  step {step}: loss {loss.item():.4f}')
    encoder.eval()
    decoder.eval()
    errors = {}
    with torch.no_grad():
        for name, x in (('train', train_x), ('val', val_x)):
            if len(x):
                y = decoder(encoder(standardised(x))).numpy() * std[:, None] + mean[:, None]
                errors[f'{name}_l1_m'] = float(np.abs(y - x).mean())
    return encoder, errors


def train_fgd_encoder(data, out, steps=RECIPE['steps'], batch=RECIPE['batch'],
                      lr=RECIPE['lr'], seed=RECIPE['seed'], stride=STRIDE, threads=1,
                      progress=True):
    """
    Train the FGD autoencoder on the clips of ``data`` (folder or folders); write ``out``.

    ``out`` is NAME.onnx (the encoder) and NAME.json (its card) beside it. Returns the card.
    ``threads``: torch CPU threads while training (1: a small network gains little from more,
    and on a busy machine extra threads slow it down many times over).
    """
    try:
        import torch
    except ImportError as e:
        raise GestureError(f'training the FGD encoder needs torch ({e})') from None
    started = time.monotonic()
    out = os.fspath(out)
    folders = [data] if isinstance(data, (str, os.PathLike)) else list(data)
    if not out.endswith('.onnx'):
        raise GestureError(f'FGD encoder path must end in .onnx, not {out!r}')
    if int(steps) < 1 or int(batch) < 1:
        raise GestureError('FGD encoder: steps and batch must be positive')

    def log(message):
        if progress:
            print(message, file=sys.stderr)
    lengths, skipped = _collect(folders, log)
    try:
        splits = dataset.split_lengths(lengths, val=RECIPE['val_fraction'], test=0.0, seed=seed)
    except GestureError:      # too little data for a validation split: train on all of it
        splits = {'train': [dataset.Segment(p, 0, n) for p, n in lengths], 'val': []}
    train_x = _segment_windows(splits['train'], stride)
    val_x = _segment_windows(splits['val'], stride)
    if len(train_x) < 2:
        raise GestureError(f'FGD encoder: {len(train_x)} training windows of {WINDOW} frames '
                           f'(clips too short or not tracked); need at least 2')
    frames_x = train_x.transpose(0, 2, 1).reshape(-1, MOTION_DIM)
    mean = frames_x.mean(axis=0)
    std = np.maximum(frames_x.std(axis=0), STD_FLOOR)
    log(f'FGD encoder: {len(train_x)} train / {len(val_x)} val windows from '
        f'{len(lengths)} clip(s); {steps} steps')
    previous = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        encoder, errors = _fit(train_x, val_x, mean, std, int(steps), int(batch), float(lr),
                               int(seed), log)
    finally:
        torch.set_num_threads(previous)
    _fold_normalisation(encoder, mean, std)
    data_bytes = _export(encoder, out)
    card = {
        'format': FORMAT, 'format_version': FORMAT_VERSION,
        'name': os.path.splitext(os.path.basename(out))[0],
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'frame_layout': card_mod.frame_layout(), 'fps': frames.FPS, 'window': WINDOW,
        'input': f'{INPUT_NAME} (B, {MOTION_DIM}, {WINDOW}): per frame the 13 body then the '
                 f'2 x 21 hand keypoints (x, y, z), metres, gesture_body',
        'output': f'{OUTPUT_NAME} (B, {FEATURE_DIM}): bottleneck features',
        'feature_dim': FEATURE_DIM,
        'normalization_folded_in': {'mean': [float(v) for v in mean],
                                    'std': [float(v) for v in std]},
        'recipe': {**RECIPE, 'steps': int(steps), 'batch': int(batch), 'lr': float(lr),
                   'seed': int(seed), 'stride': int(stride)},
        'training': {
            'data': [str(f) for f in folders],
            'datasets': [_describe(f) for f in folders],
            'clips': len(lengths), 'frames': int(sum(n for _, n in lengths)),
            'windows': {'train': len(train_x), 'val': len(val_x)},
            'skipped_clips': len(skipped),
            'skipped_reasons': sorted({reason for _, reason in skipped}),
            'policy': 'only clips whose licence allows shipped weights (no BEAT2, no NC)',
            'torch': torch.__version__,
            'wall_time_s': round(time.monotonic() - started, 1),
        },
        'metrics': errors,
        'onnx_sha256': card_mod.sha256_bytes(data_bytes),
    }
    json_path = card_mod.card_path(out)
    with open(json_path + '.tmp', 'w', encoding='utf-8') as f:
        json.dump(card, f, indent=1)
        f.write('\n')
    os.replace(json_path + '.tmp', json_path)
    log(f'FGD encoder: wrote {out} ({errors})')
    return card
