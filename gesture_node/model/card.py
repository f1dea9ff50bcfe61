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
The model card: ``NAME.json`` beside ``NAME.onnx``, everything needed to use the network.

Fields (all required):

* ``format_version`` (int), ``name``, ``created`` (ISO 8601 UTC),
* ``frame_layout``: ``body_joints``, ``hand_joints``, ``face_blendshapes`` (frames.py's names),
* ``fps`` (15) and ``features``: the MFCC settings the network was trained on, ``deltas``
  included ('centered', or 'backward' for live models; a card without it is centred), and
  ``prosody`` (the settings of :mod:`gesture_node.audio.prosody_features`, or for a live model
  of :mod:`gesture_node.audio.live_prosody`) only for a network that reads the 4 prosody
  channels after the MFCC (``feature_dim`` 32; see :mod:`gesture_node.audio.front_end`),
* ``input_normalization``: ``mean``/``std`` of the 28 (or 32) features, and for a network
  trained with ``model_config.channel_mean`` the ``channel_mean`` its static MFCC are moved by
  first (:mod:`gesture_node.audio.channel_mean`: frames of history, weights, reference),
* ``output_normalization``: ``mean``/``std`` per decoder (``face`` 52, ``body`` 42, ``hands`` 126);
  the network predicts (x - mean) / std,
* ``model_config`` (model.ModelConfig.to_dict()), ``receptive_field``, ``pooling_factor``,
* ``lookahead`` (optional, default ``receptive_field``): the frames of future input an output
  frame depends on; a live model's is small and is the least lookahead it can stream with,
* ``windowed`` (optional, default false): a live model whose network is the symmetric one, run
  once per output frame on its own window that ends ``lookahead`` frames after it
  (:meth:`gesture_node.model.runtime.GestureModel.run_features`); it reads backward-delta rows
  and turns them into centred deltas inside each window
  (:func:`gesture_node.audio.features.centred_deltas_in_window`),
* ``conditioning`` (only for a network with style / energy inputs, ``model_config.styles`` and
  ``model_config.energy``): the styles it performs (one-hot input channels after the audio
  features), ``default_style``, and the energy channel's ``energy_range``, ``default_energy``
  and meaning (the teacher's, gesture_node.data.synth.motion.energy_gains); the input
  normalisation then covers those channels too,
* ``smoothing`` (optional, default ``{"sigma": 1.5}``): the Gaussian the model's motion gets
  (body, head rotation, hands; σ in frames, 0 = none), the one it was chosen with; offline,
  streaming and live runs all use it (centred offline and scheduled, causal live), and
  ``note`` may say how it was chosen,
* ``emphasis`` (optional, default none): ``{"gain": g, "time_constant_s": s}``, the stroke
  emphasis after the smoothing (:class:`gesture_node.smoothing.StrokeEmphasis`: the fast part of
  the motion x (1 + g)), in every run of the model; ``gesture make-live --match-speed`` chooses
  it so that a live model moves as fast as its offline source, and records on what,
* ``head_boost`` (optional, default none): ``{"gain": [roll, pitch, yaw], "band_s": [fast,
  slow]}``, the head's phrase-scale motion given back after the smoothing and emphasis
  (:class:`gesture_node.head_boost.HeadBoost`), in every run of the model; ``gesture
  boost-head --match-teacher`` (or ``--match-clips`` for a model trained on video) chooses it so
  that the head spreads as far as the teacher's (the clips'), and records on what (a live model
  made from the model keeps it),
* ``onnx_sha256``: the hash of the ONNX file this card describes,
* ``training`` (free-form: data and how it was made, iterations, wall time) and ``metrics``.

:func:`load_model_files` refuses anything that does not add up, with one clear line.
"""

import datetime
import hashlib
import json
import os

import numpy as np

from gesture_node import frames
from gesture_node import head_boost as head_boost_mod
from gesture_node import smoothing as smoothing_mod
from gesture_node.audio import features
from gesture_node.audio import front_end as front_end_mod
from gesture_node.errors import GestureError

FORMAT_VERSION = 1
DECODER_PARTS = ('face', 'body', 'hands')
REQUIRED_FIELDS = (
    'format_version', 'name', 'created', 'frame_layout', 'fps', 'features',
    'input_normalization', 'output_normalization', 'model_config', 'receptive_field',
    'pooling_factor', 'onnx_sha256', 'training', 'metrics',
)
TARGET_STD_FLOOR = 1e-4
MAX_EMPHASIS_GAIN = 5.0         # a card's stroke emphasis (smoothing.StrokeEmphasis) at most
ENERGY_RANGE = (0.0, 2.0)       # the teacher's (gesture_node.data.synth.motion.ENERGY_RANGE)
DEFAULT_ENERGY = 1.0
PREFERRED_DEFAULT_STYLE = 'right_handed'     # the style of the evaluation's teacher row
ENERGY_MEANING = ('how much the teacher moves, 0..2 (1 = default; '
                  'gesture_node.data.synth.motion.energy_gains): stroke amplitude x (0.3 + '
                  '0.85 e) up to 1, then + 0.25 per unit; hold height x (0.7 + 0.3 e); drift '
                  'x (0.4 + 0.6 e); gap between beats x (1.6 - 0.6 e) up to 1, then the '
                  'same; the hands leave rest for phrases of at least max(0, 1.2 - 0.8 e) s; '
                  'above 1 the arms swell with the slow loudness (flexion / abduction / '
                  'elbow 16 / 12 / 24 deg per std, x (e - 1)); head motion x (0.6 + 0.4 e); '
                  'the syllables that beat are the same at every energy')


def frame_layout():
    """Return the joint and blendshape names of this gesture_node (frames.py)."""
    return {'body_joints': list(frames.BODY_JOINTS), 'hand_joints': list(frames.HAND_JOINTS),
            'face_blendshapes': list(frames.FACE_BLENDSHAPES)}


def feature_config(deltas='centered', prosody=False):
    """Return the front end's settings (MFCC, and prosody if read), as recorded in a card."""
    front_end = front_end_mod.FrontEnd(deltas, prosody)
    config = {'sample_rate': features.SAMPLE_RATE, 'window': features.WINDOW,
              'n_fft': features.N_FFT, 'n_mels': features.N_MELS, 'n_mfcc': features.N_MFCC,
              'fmin': features.FMIN, 'fmax': features.FMAX, 'feature_dim': front_end.dim,
              'deltas': front_end.deltas}
    if front_end.prosody:
        config['prosody'] = front_end.prosody_config
    return config


def card_front_end(card):
    """Return the :class:`front_end.FrontEnd` whose rows a card's network reads."""
    return front_end_mod.FrontEnd(card_deltas(card), 'prosody' in card['features'])


def card_deltas(card):
    """Return the MFCC delta variant a card's network reads ('centered' when unrecorded)."""
    return card['features'].get('deltas', 'centered')


def card_lookahead(card):
    """Return the frames of future input a card's network depends on (its minimum lookahead)."""
    return int(card.get('lookahead', card['receptive_field']))


def conditioning_entry(model_config):
    """Return the card's ``conditioning`` entry for a model config dict (None: unconditioned)."""
    styles = list(model_config.get('styles', ()))
    energy = bool(model_config.get('energy', False))
    if not styles and not energy:
        return None
    entry = {'styles': styles,
             'default_style': (PREFERRED_DEFAULT_STYLE if PREFERRED_DEFAULT_STYLE in styles
                               else styles[0] if styles else None)}
    if energy:
        entry.update(energy_range=list(ENERGY_RANGE), default_energy=DEFAULT_ENERGY,
                     energy=ENERGY_MEANING)
    return entry


def card_conditioning(card):
    """Return (styles tuple, default style or None, energy (low, high, default) or None)."""
    config = card['model_config']
    styles = tuple(config.get('styles', ()))
    entry = card.get('conditioning') or conditioning_entry(config) or {}
    energy = None
    if config.get('energy', False):
        low, high = entry.get('energy_range', ENERGY_RANGE)
        energy = (float(low), float(high), float(entry.get('default_energy', DEFAULT_ENERGY)))
    return styles, entry.get('default_style'), energy


def conditioning_dim(card):
    """Return the conditioning input channels of a card's network (0 for an unconditioned one)."""
    config = card['model_config']
    return len(config.get('styles', ())) + int(bool(config.get('energy', False)))


def card_smoothing_sigma(card):
    """Return the σ (frames) of the Gaussian a card's motion is smoothed with (default 1.5)."""
    return float(card.get('smoothing', {}).get('sigma', smoothing_mod.DEFAULT_SIGMA))


def card_emphasis(card):
    """Return (gain, time constant in s) of a card's stroke emphasis; None for none or gain 0."""
    entry = card.get('emphasis')
    if not entry or not entry['gain']:
        return None
    return float(entry['gain']), float(entry['time_constant_s'])


def card_head_boost(card):
    """Return (gain (3,), band (fast, slow) s) of a card's head boost; None for none or gain 0."""
    entry = card.get('head_boost')
    if not entry:
        return None
    gain = head_boost_mod.check_gain(entry['gain'])
    if not gain.any():
        return None
    return gain, head_boost_mod.check_band(entry.get('band_s', head_boost_mod.BAND_S))


def is_live(card):
    """Tell whether a card describes a live model (it sees less future than its past)."""
    return card_lookahead(card) < int(card['receptive_field'])


def is_windowed(card):
    """Tell whether a card's live model computes each frame from its own window."""
    return bool(card.get('windowed', False))


def output_dims():
    """Size of each decoder's output vector."""
    return {'face': frames.FACE_DIM, 'body': frames.BODY_DIM, 'hands': frames.HANDS_DIM}


class TargetNormalizer:
    """Standardisation of one decoder's output vectors: the network predicts (x - mean) / std."""

    def __init__(self, mean, std, name='target'):
        mean = np.asarray(mean, np.float64).reshape(-1)
        std = np.asarray(std, np.float64).reshape(-1)
        if mean.shape != std.shape:
            raise GestureError(f'{name} normalisation: mean has {mean.size} values, std '
                               f'{std.size}')
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))) or np.any(std < 0):
            raise GestureError(f'{name} normalisation: mean/std must be finite and std >= 0')
        self.mean = mean.astype(np.float32)
        self.std = np.maximum(std, TARGET_STD_FLOOR).astype(np.float32)

    def __len__(self):
        return self.mean.size

    def apply(self, x):
        """Physical (T, D) -> normalised, float32."""
        return ((np.asarray(x, np.float32) - self.mean) / self.std).astype(np.float32)

    def invert(self, x):
        """Normalised (T, D) -> physical, float32."""
        return (np.asarray(x, np.float32) * self.std + self.mean).astype(np.float32)

    def to_dict(self):
        """JSON-ready {'mean': [...], 'std': [...]}."""
        return {'mean': [float(v) for v in self.mean], 'std': [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d, name='target'):
        """Inverse of :meth:`to_dict`."""
        if not isinstance(d, dict) or 'mean' not in d or 'std' not in d:
            raise GestureError(f'{name} normalisation: expected "mean" and "std"')
        try:
            return cls(d['mean'], d['std'], name)
        except (TypeError, ValueError):
            raise GestureError(f'{name} normalisation: mean/std are not numbers') from None


def sha256_bytes(data):
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def card_path(onnx_path):
    """``X.json`` for ``X.onnx``."""
    return os.path.splitext(os.fspath(onnx_path))[0] + '.json'


def make_card(name, onnx_sha256, model_config, receptive_field, pooling_factor,
              input_normalization, output_normalization, training=None, metrics=None,
              lookahead=None, deltas='centered', prosody=False, smoothing=None):
    """
    Assemble a card dict (normalisations as to_dict() dicts or objects with one).

    ``smoothing``: the card's ``smoothing`` entry ({'sigma': frames[, 'note': text]}); None
    gives the default σ of 1.5 frames.
    """
    def as_dict(n):
        return n.to_dict() if hasattr(n, 'to_dict') else dict(n)
    return {
        'format_version': FORMAT_VERSION,
        'name': str(name),
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'frame_layout': frame_layout(),
        'fps': frames.FPS,
        'features': feature_config(deltas, prosody),
        'input_normalization': as_dict(input_normalization),
        'output_normalization': {part: as_dict(output_normalization[part])
                                 for part in DECODER_PARTS},
        'model_config': dict(model_config),
        'receptive_field': int(receptive_field),
        'pooling_factor': int(pooling_factor),
        'lookahead': int(receptive_field if lookahead is None else lookahead),
        'windowed': False,          # gesture make-live (model/windowed.py) sets it
        'smoothing': dict(smoothing or {'sigma': smoothing_mod.DEFAULT_SIGMA}),
        **({'conditioning': conditioning_entry(model_config)}
           if conditioning_entry(model_config) else {}),
        'onnx_sha256': str(onnx_sha256),
        'training': dict(training or {}),
        'metrics': dict(metrics or {}),
    }


def write_card(path, card):
    """Write ``card`` as JSON to ``path`` (atomically), after checking it."""
    check_card(card, path)
    tmp = f'{path}.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(card, f, indent=2, sort_keys=False)
        f.write('\n')
    os.replace(tmp, path)


def check_card(card, where):
    """Raise GestureError unless ``card`` is complete and fits this gesture_node."""
    if not isinstance(card, dict):
        raise GestureError(f'{where}: model card is not a JSON object')
    missing = [k for k in REQUIRED_FIELDS if k not in card]
    if missing:
        raise GestureError(f'{where}: model card lacks {", ".join(missing)}')
    if card['format_version'] != FORMAT_VERSION:
        raise GestureError(f'{where}: model card format_version {card["format_version"]!r} '
                           f'is not supported (this gesture_node reads {FORMAT_VERSION})')
    layout = card['frame_layout']
    if not isinstance(layout, dict) or layout != frame_layout():
        diff = [k for k, v in frame_layout().items()
                if not isinstance(layout, dict) or layout.get(k) != v]
        raise GestureError(f'{where}: model frame layout differs from this gesture_node '
                           f'({", ".join(diff) or "frame_layout"} do not match frames.py)')
    if card['fps'] != frames.FPS:
        raise GestureError(f'{where}: model runs at {card["fps"]} fps, gesture_node at '
                           f'{frames.FPS}')
    recorded = card['features']
    deltas = recorded.get('deltas', 'centered') if isinstance(recorded, dict) else None
    if deltas not in features.DELTAS:
        raise GestureError(f'{where}: features.deltas must be one of '
                           f'{", ".join(features.DELTAS)}, not {deltas!r}')
    try:
        expected = feature_config(deltas, 'prosody' in recorded)
    except GestureError as e:
        raise GestureError(f'{where}: features: {e}') from None
    if {'deltas': deltas, **recorded} != expected:
        raise GestureError(f'{where}: model was trained on other audio features '
                           f'({recorded}) than gesture_node computes ({expected})')
    try:
        normalizer = features.FeatureNormalizer.from_dict(card['input_normalization'])
    except GestureError as e:
        raise GestureError(f'{where}: input_normalization: {e}') from None
    if not isinstance(card['model_config'], dict):
        raise GestureError(f'{where}: model_config must be a JSON object')
    if bool(card['model_config'].get('channel_mean')) != (normalizer.channel is not None):
        raise GestureError(f'{where}: model_config.channel_mean is '
                           f'{bool(card["model_config"].get("channel_mean"))} but '
                           f'input_normalization has {"a" if normalizer.channel else "no"} '
                           f'channel_mean entry')
    extra = conditioning_dim(card)
    if len(normalizer.mean) != expected['feature_dim'] + extra:
        raise GestureError(f'{where}: input_normalization has {len(normalizer.mean)} features, '
                           f'the front end {expected["feature_dim"]}'
                           + (f' + {extra} conditioning channels' if extra else ''))
    _check_conditioning(card, where)
    out_norm = card['output_normalization']
    if not isinstance(out_norm, dict):
        raise GestureError(f'{where}: output_normalization must map face/body/hands to mean/std')
    for part, dim in output_dims().items():
        n = TargetNormalizer.from_dict(out_norm.get(part), name=f'{where}: {part} output')
        if len(n) != dim:
            raise GestureError(f'{where}: {part} output normalisation has {len(n)} values, '
                               f'expected {dim}')
    for key in ('receptive_field', 'pooling_factor'):
        if not isinstance(card[key], int) or card[key] < (1 if key == 'pooling_factor' else 0):
            raise GestureError(f'{where}: {key} must be a non-negative integer')
    lookahead = card.get('lookahead', card['receptive_field'])
    if (not isinstance(lookahead, int) or isinstance(lookahead, bool)
            or not 0 <= lookahead <= card['receptive_field']):
        raise GestureError(f'{where}: lookahead must be an integer in 0..receptive_field '
                           f'({card["receptive_field"]}), not {lookahead!r}')
    windowed = card.get('windowed', False)
    if not isinstance(windowed, bool):
        raise GestureError(f'{where}: windowed must be true or false, not {windowed!r}')
    if windowed and (lookahead >= card['receptive_field'] or deltas != 'backward'):
        raise GestureError(f'{where}: a windowed model is a live one: it needs a lookahead '
                           f'below receptive_field ({card["receptive_field"]}) and backward '
                           f'deltas, not lookahead {lookahead} and {deltas} deltas')
    _check_smoothing(card.get('smoothing', {}), where)
    _check_emphasis(card.get('emphasis'), where)
    _check_head_boost(card.get('head_boost'), where)
    for key in ('model_config', 'training', 'metrics'):
        if not isinstance(card[key], dict):
            raise GestureError(f'{where}: {key} must be a JSON object')


def _check_conditioning(card, where):
    """Raise GestureError unless a card's ``conditioning`` agrees with its model_config."""
    entry = card.get('conditioning')
    if entry is None:
        return
    styles = list(card['model_config'].get('styles', ()))
    if not isinstance(entry, dict) or list(entry.get('styles', [])) != styles:
        raise GestureError(f'{where}: conditioning.styles must be the model_config styles '
                           f'{styles}')
    default = entry.get('default_style')
    if styles and default not in styles:
        raise GestureError(f'{where}: conditioning.default_style {default!r} is not one of '
                           f'{styles}')
    if card['model_config'].get('energy', False):
        low, high = entry.get('energy_range', ENERGY_RANGE)
        if not low <= entry.get('default_energy', DEFAULT_ENERGY) <= high:
            raise GestureError(f'{where}: conditioning.default_energy is outside '
                               f'energy_range [{low}, {high}]')


def _check_smoothing(entry, where):
    """Raise GestureError unless a card's ``smoothing`` entry is {'sigma': 0..10 frames, ...}."""
    sigma = entry.get('sigma', smoothing_mod.DEFAULT_SIGMA) if isinstance(entry, dict) else None
    if (not isinstance(sigma, (int, float)) or isinstance(sigma, bool)
            or not 0.0 <= sigma <= 10.0):
        raise GestureError(f'{where}: smoothing must be {{"sigma": a number of frames in '
                           f'[0, 10]}}, not {entry!r}')


def _check_emphasis(entry, where):
    """Raise GestureError unless a card's ``emphasis`` is absent or {'gain', 'time_constant_s'}."""
    if entry is None:
        return
    values = [entry.get(k) for k in ('gain', 'time_constant_s')] if isinstance(entry, dict) else []
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if (len(numbers) != 2 or not 0.0 <= numbers[0] <= MAX_EMPHASIS_GAIN
            or not 0.0 < numbers[1] <= 10.0):
        raise GestureError(f'{where}: emphasis must be {{"gain": 0..{MAX_EMPHASIS_GAIN:g}, '
                           f'"time_constant_s": 0..10 s}}, not {entry!r}')


def _check_head_boost(entry, where):
    """Raise GestureError unless a card's ``head_boost`` is absent or {'gain', 'band_s'}."""
    if entry is None:
        return
    if not isinstance(entry, dict) or 'gain' not in entry:
        raise GestureError(f'{where}: head_boost must be {{"gain": [roll, pitch, yaw], '
                           f'"band_s": [fast, slow]}}, not {entry!r}')
    head_boost_mod.check_gain(entry['gain'], f'{where}: head_boost')
    head_boost_mod.check_band(entry.get('band_s', head_boost_mod.BAND_S), f'{where}: head_boost')


def load_model_files(onnx_path):
    """Return (card dict, ONNX bytes) for ``onnx_path``, refusing a missing or mismatched card."""
    onnx_path = os.fspath(onnx_path)
    if not os.path.isfile(onnx_path):
        raise GestureError(f'no model at {onnx_path}')
    json_path = card_path(onnx_path)
    if not os.path.isfile(json_path):
        raise GestureError(f'{onnx_path} has no model card {os.path.basename(json_path)} '
                           f'beside it')
    try:
        with open(json_path, encoding='utf-8') as f:
            card = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GestureError(f'{json_path}: unreadable model card ({e})') from None
    check_card(card, json_path)
    with open(onnx_path, 'rb') as f:
        data = f.read()
    if sha256_bytes(data) != card['onnx_sha256']:
        raise GestureError(f'{json_path} does not describe {os.path.basename(onnx_path)} '
                           f'(onnx_sha256 mismatch: the ONNX file was changed or replaced)')
    return card, data
