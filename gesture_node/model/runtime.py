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
Generator inference on onnxruntime (CPU, no torch): MFCC frames in, gesture frames out.

:meth:`GestureModel.generate` = normalise the features with the card's statistics -> run the
network -> denormalise (face clipped to [0, 1]) -> Gaussian smoothing of body, head rotation
and hands with the card's σ (``smoothing.sigma``, the one the model was chosen with; 1.5 frames
where a card does not say) -> the card's causal motion filters (stroke emphasis, head boost:
:meth:`GestureModel.motion_filters`) -> :class:`gesture_node.frames.GestureSequence`.

A model conditioned on style and energy (card ``conditioning``) reads constant channels after the
audio features: :meth:`GestureModel.set_condition` chooses them (the card's default style and
energy until then) and every later network run uses them, so a stream changes within one hop.
The rows callers feed stay the front end's (:attr:`GestureModel.input_dim`).

Any length works. Inputs longer than ``chunk_frames`` run in chunks: each chunk's window starts on
the pooling grid at least ``receptive_field`` frames before its first frame and ends
``receptive_field`` frames after its last, so every output frame sees exactly the inputs it sees
in a single run (equal to float precision) while memory stays bounded.
"""

import os

import numpy as np
import onnxruntime as ort

from gesture_node import frames
from gesture_node import head_boost as head_boost_mod
from gesture_node import share
from gesture_node import skeleton
from gesture_node import smoothing
from gesture_node.audio import features
from gesture_node.audio import front_end as front_end_mod
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod

DEFAULT_MODEL = 'default.onnx'
LIVE_MODEL = 'live.onnx'
DEFAULT_CHUNK_FRAMES = 4096
INPUT_NAME = 'mfcc'
OUTPUT_NAMES = ('face', 'body', 'hands')
SMOOTHING_SIGMA = smoothing.DEFAULT_SIGMA     # a card without a smoothing entry


def _model_dirs():
    """Folders that may hold the bundled model: the source tree's, then the installed share."""
    return [str(folder) for folder in share.shipped_dirs('models')]


def default_model_path(name=DEFAULT_MODEL):
    """Path of the bundled ``models/NAME`` (default.onnx); GestureError if there is none."""
    candidates = [os.path.join(d, name) for d in _model_dirs()]
    for path in candidates:
        if os.path.isfile(path):
            return path
    raise GestureError(f'no model at {" or ".join(candidates)}; train one with `gesture train` '
                       f'or pass --model')


def model_path_for(mode, path=''):
    """
    Return the model a gesture node in ``mode`` loads: ``path`` if given, else the bundled one.

    Live (a microphone): ``models/live.onnx``, the model made for a short lookahead, where it is
    installed, else ``models/default.onnx``; scheduled (audio known ahead): the default.
    """
    if path:
        return os.fspath(path)
    if mode == 'live':
        try:
            return default_model_path(LIVE_MODEL)
        except GestureError:
            pass
    return default_model_path()


DELTA_CHOICES = ('auto',) + features.DELTAS


def resolve_deltas(deltas):
    """
    Resolve an MFCC source's ``deltas`` setting to 'centered' or 'backward'.

    'auto' = those of the model a live gesture node loads by default (:func:`model_path_for`),
    'centered' where there is no model.
    """
    if deltas not in DELTA_CHOICES:
        raise GestureError(f'deltas must be one of {", ".join(DELTA_CHOICES)}, not {deltas!r}')
    if deltas != 'auto':
        return deltas
    try:
        return card_deltas_of(model_path_for('live'))
    except GestureError:
        return 'centered'


def resolve_live_front_end(deltas, choice):
    """
    Return the FrontEnd a live MFCC source (microphone, audio_topic) computes.

    ``deltas`` as :func:`resolve_deltas`; ``choice`` 'mfcc', 'mfcc+prosody' (backward deltas
    only: the live prosody channels), or 'auto' = what the model a live gesture node loads by
    default reads, where its deltas are the ones resolved.
    """
    deltas = resolve_deltas(deltas)
    if choice not in front_end_mod.CHOICES:
        raise GestureError(f'features must be one of {", ".join(front_end_mod.CHOICES)}, not '
                           f'{choice!r}')
    if choice == 'auto':
        try:
            live = card_mod.card_front_end(card_mod.load_model_files(model_path_for('live'))[0])
        except GestureError:
            live = front_end_mod.FrontEnd(deltas)
        choice = 'mfcc+prosody' if live.prosody and live.deltas == deltas else 'mfcc'
    if choice == 'mfcc+prosody' and deltas != 'backward':
        raise GestureError('features mfcc+prosody in a live source needs deltas backward (the '
                           'live prosody channels); with centred deltas they wait 3 s for their '
                           'audio, so only the audio_player computes them')
    return front_end_mod.FrontEnd(deltas, prosody=choice == 'mfcc+prosody')


def card_features_of(path):
    """Return 'mfcc+prosody' if the model at ``path`` reads the prosody channels, else 'mfcc'."""
    card, _ = card_mod.load_model_files(path)
    return 'mfcc+prosody' if card_mod.card_front_end(card).prosody else 'mfcc'


def card_live_features_of(path):
    """
    Return the ``features`` of a live source (microphone, audio_topic) feeding the model at path.

    'mfcc+prosody' only for a live model that reads the live prosody channels; a model that
    reads the offline ones runs in scheduled mode only, which its gesture node says.
    """
    card, _ = card_mod.load_model_files(path)
    return 'mfcc+prosody' if card_mod.card_front_end(card).live_prosody else 'mfcc'


def resolve_scheduled_front_end(choice):
    """
    Return the FrontEnd an audio player computes for a scheduled gesture node.

    ``choice``: 'mfcc', 'mfcc+prosody', or 'auto' = what the model a scheduled gesture node
    loads by default (models/default.onnx) reads; plain MFCC where there is no model.
    """
    if choice not in front_end_mod.CHOICES:
        raise GestureError(f'features must be one of {", ".join(front_end_mod.CHOICES)}, not '
                           f'{choice!r}')
    if choice == 'auto':
        try:
            choice = card_features_of(model_path_for('scheduled'))
        except GestureError:
            choice = 'mfcc'
    return front_end_mod.FrontEnd(prosody=choice == 'mfcc+prosody')


def card_deltas_of(path):
    """Return the MFCC delta variant the model at ``path`` reads (from its card)."""
    card, _ = card_mod.load_model_files(path)
    return card_mod.card_deltas(card)


def _session(data, threads):
    """Return an onnxruntime CPU session on ``threads`` intra-op threads that never spin."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = 1
    # A node runs the network 15 times a second for a few ms: pool threads that spin between
    # runs (onnxruntime's default) would burn a core for nothing.
    options.add_session_config_entry('session.intra_op.allow_spinning', '0')
    options.add_session_config_entry('session.inter_op.allow_spinning', '0')
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    return ort.InferenceSession(data, options, providers=['CPUExecutionProvider'])


class GestureModel:
    """A loaded ``NAME.onnx`` + ``NAME.json``: run it with :meth:`generate`."""

    def __init__(self, card, onnx_data, threads=1, chunk_frames=DEFAULT_CHUNK_FRAMES,
                 where='model'):
        if int(threads) < 1:
            raise GestureError(f'threads must be >= 1, not {threads}')
        self.card = card
        self.path = where
        self.receptive_field = int(card['receptive_field'])
        self.pooling_factor = int(card['pooling_factor'])
        self.lookahead = card_mod.card_lookahead(card)
        self.deltas = card_mod.card_deltas(card)
        self.front_end = card_mod.card_front_end(card)
        self.live = card_mod.is_live(card)
        self.windowed = card_mod.is_windowed(card)
        self.smoothing_sigma = card_mod.card_smoothing_sigma(card)
        self.emphasis = card_mod.card_emphasis(card)
        self.head_boost = card_mod.card_head_boost(card)
        full = features.FeatureNormalizer.from_dict(card['input_normalization'])
        n_cond = card_mod.conditioning_dim(card)
        self.input_dim = len(full.mean) - n_cond       # the rows it is fed: audio features
        if self.input_dim != self.front_end.dim:
            raise GestureError(f'{where}: input_normalization has {len(full.mean)} features, '
                               f'its front end ({self.front_end.name}) {self.front_end.dim}'
                               + (f' + {n_cond} conditioning' if n_cond else ''))
        self.input_normalizer = features.FeatureNormalizer(full.mean[:self.input_dim],
                                                           full.std[:self.input_dim],
                                                           full.channel)
        self._condition_mean = full.mean[self.input_dim:]
        self._condition_std = full.std[self.input_dim:]
        self.styles, self.default_style, self.energy_range = card_mod.card_conditioning(card)
        self.style = self.energy = None
        self._condition = np.zeros(0, np.float32)
        self.set_condition()
        self.output_normalizers = {
            part: card_mod.TargetNormalizer.from_dict(card['output_normalization'][part], part)
            for part in OUTPUT_NAMES}
        self.chunk_frames = self._check_chunk(chunk_frames)
        try:
            self.session = _session(onnx_data, threads)
        except Exception as e:  # onnxruntime raises its own types for corrupt graphs
            raise GestureError(f'{where}: not a loadable ONNX model ({e})') from None
        inputs = [i.name for i in self.session.get_inputs()]
        outputs = [o.name for o in self.session.get_outputs()]
        if inputs != [INPUT_NAME] or outputs != list(OUTPUT_NAMES):
            raise GestureError(f'{where}: ONNX has inputs {inputs} and outputs {outputs}, '
                               f'expected [{INPUT_NAME!r}] and {list(OUTPUT_NAMES)}')

    @classmethod
    def load(cls, path=None, threads=1, chunk_frames=DEFAULT_CHUNK_FRAMES):
        """Load ``path`` (default: :func:`default_model_path`) and the card beside it."""
        path = os.fspath(path) if path is not None else default_model_path()
        card, data = card_mod.load_model_files(path)
        return cls(card, data, threads=threads, chunk_frames=chunk_frames, where=path)

    @property
    def name(self):
        """Return the card's model name."""
        return self.card['name']

    def features(self, audio_16k):
        """Compute the (T, 28 or 32) rows of mono 16 kHz audio that this network reads."""
        return self.front_end.compute(audio_16k)

    def features_like(self, audio_16k, centered_rows):
        """Return ``centered_rows`` (the MFCC of ``audio_16k``) if it reads them, else its own."""
        if self.front_end == front_end_mod.FrontEnd():
            return centered_rows
        return self.features(audio_16k)[:len(centered_rows)]

    def speaking(self, rows, n=None):
        """
        Return the speech flags of raw feature rows (their prosody channel), or None.

        ``n``: only the first n rows' flags (None: all of them).
        """
        column = self.front_end.speech_column
        if column is None:
            return None
        return np.asarray(rows)[:n, column] > 0.5

    def streaming_features(self):
        """Return a fresh :class:`gesture_node.audio.front_end.StreamingFrontEnd` for it."""
        return self.front_end.streaming()

    def _check_chunk(self, chunk_frames):
        chunk = int(chunk_frames)
        if chunk < self.pooling_factor or chunk % self.pooling_factor:
            raise GestureError(f'chunk_frames must be a positive multiple of '
                               f'{self.pooling_factor}, not {chunk_frames}')
        return chunk

    def _check_features(self, x, what):
        x = np.asarray(x)
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise GestureError(f'{what} have shape {x.shape}, expected (T, {self.input_dim})')
        if x.shape[0] == 0:
            raise GestureError(f'{what}: no frames (the audio is shorter than one frame)')
        if not np.all(np.isfinite(x)):
            raise GestureError(f'{what} contain NaN or inf values')
        return np.ascontiguousarray(x, dtype=np.float32)

    # -- style and energy ------------------------------------------------------------------

    @property
    def conditioned(self):
        """Tell whether the network has style or energy inputs."""
        return bool(self.styles) or self.energy_range is not None

    def condition_problem(self, style=None, energy=None):
        """
        Return why ``style`` / ``energy`` cannot be used with this model (one line), or None.

        None for either means "leave it"; a model without such inputs takes None only.
        """
        if style is not None and style != '':
            if not self.styles:
                return (f'{self.path} has no style input (its card lists no styles): --style / '
                        f'the style parameter need a model trained with styles, such as the '
                        f'bundled models/default.onnx')
            if style not in self.styles:
                return (f'unknown style {style!r}: {self.name} performs '
                        f'{", ".join(self.styles)}')
        if energy is not None:
            if self.energy_range is None:
                return (f'{self.path} has no energy input (its card has no energy channel): '
                        f'--energy / the energy parameter need a model trained with it, such '
                        f'as the bundled models/default.onnx')
            low, high, default = self.energy_range
            try:
                value = float(energy)
            except (TypeError, ValueError):
                value = float('nan')
            if not low <= value <= high:
                return (f'energy {energy!r} is out of range: {self.name} takes {low:g} to '
                        f'{high:g} ({default:g} = its default)')
        return None

    def set_condition(self, style=None, energy=None):
        """
        Choose the style and energy of every later network run (None: keep; '' style: default).

        GestureError (one line, :meth:`condition_problem`) for an unknown style, an energy out of
        range, or either for a model without that input. The first call (the constructor's)
        sets the card's defaults.
        """
        problem = self.condition_problem(style, energy)
        if problem:
            raise GestureError(problem)
        if self.styles:
            self.style = (self.default_style if style == '' or (style is None
                                                                and self.style is None)
                          else style if style is not None else self.style)
        if self.energy_range is not None:
            self.energy = (self.energy_range[2] if energy is None and self.energy is None
                           else float(energy) if energy is not None else self.energy)
        raw = [1.0 if self.style == s else 0.0 for s in self.styles]
        if self.energy_range is not None:
            raw.append(self.energy)
        self._condition = ((np.asarray(raw, np.float32) - self._condition_mean)
                           / self._condition_std).astype(np.float32)

    def network_input(self, x):
        """(T, C) normalised features -> the network's (T, C + conditioning) input rows."""
        if not self._condition.size:
            return x
        return np.concatenate(
            [x, np.broadcast_to(self._condition, (len(x), self._condition.size))], axis=1)

    def _run_window(self, x):
        """One network run on (T, 28) normalised frames; normalised (T, C) outputs."""
        x = self.network_input(x)
        out = self.session.run(list(OUTPUT_NAMES), {INPUT_NAME: np.ascontiguousarray(x.T[None])})
        return [o[0].T for o in out]

    def run_normalized(self, x, chunk_frames=None):
        """
        Network on (T, 28) normalised features -> face (T,52), body (T,42), hands (T,126).

        Outputs are float32 in physical units (metres, radians, blendshape weights in [0, 1]),
        not smoothed.
        """
        x = self._check_features(x, 'normalised features')
        chunk = self.chunk_frames if chunk_frames is None else self._check_chunk(chunk_frames)
        t, r, p = len(x), self.receptive_field, self.pooling_factor
        if t <= chunk:
            parts = self._run_window(x)
        else:
            pieces = []
            for start in range(0, t, chunk):
                end = min(t, start + chunk)
                a = max(0, start - r) // p * p
                b = min(t, end + r)
                pieces.append([o[start - a:end - a] for o in self._run_window(x[a:b])])
            parts = [np.concatenate(column) for column in zip(*pieces)]
        return self._physical(parts)

    def _physical(self, parts):
        """Normalised (T, C) face, body, hands outputs -> physical units, face in [0, 1]."""
        face, body, hands = (self.output_normalizers[name].invert(o)
                             for name, o in zip(OUTPUT_NAMES, parts))
        return np.clip(face, 0.0, 1.0), body, hands

    def run_features(self, rows, chunk_frames=None):
        """
        Raw feature rows (:meth:`features`) -> face, body, hands in physical units, unsmoothed.

        The network on the normalised rows (:meth:`run_normalized`), or for a windowed live
        model every frame from its own window (:meth:`run_windowed`).
        """
        rows = self._check_features(rows, 'audio features')
        if self.windowed:
            return self.run_windowed(rows, 0, len(rows))
        return self.run_normalized(self.input_normalizer.apply(rows), chunk_frames)

    def run_windowed(self, rows, first, stop, base=0):
        """
        Compute frames [first, stop) of a windowed live model from raw feature rows.

        ``rows[i]`` is frame ``base + i`` (``base`` on the pooling grid) and the last row is
        the newest there is; returns face, body, hands in physical units, unsmoothed.

        Frame t comes from one network run on the window that starts on the pooling grid at
        least ``receptive_field`` frames before it and ends ``lookahead`` frames after it (or
        at the last row), its deltas made centred (features.centred_deltas_in_window). The
        frame therefore depends on no audio past its lookahead, and a stream that has the
        rows up to t + lookahead computes the same frame as the offline run.
        """
        r, p, ahead = self.receptive_field, self.pooling_factor, self.lookahead
        if base % p or not base <= first <= stop <= base + len(rows):
            raise GestureError(f'run_windowed: frames [{first}, {stop}) are not in rows '
                               f'[{base}, {base + len(rows)}) starting on the pooling grid')
        if first < stop and self.first_row_needed(first) < base:
            raise GestureError(f'run_windowed: frame {first} needs rows from '
                               f'{self.first_row_needed(first)}, the first is {base}')
        end = base + len(rows)
        columns = ([], [], [])
        for t in range(first, stop):
            a = max(0, t - r) // p * p
            b = min(end, t + ahead + 1)
            h = self.first_row_needed(t)
            window = features.centred_deltas_in_window(rows[a - base:b - base])
            x = np.concatenate([rows[h - base:a - base], window]) if h < a else window
            outputs = self._run_window(self.input_normalizer.apply(x, a - h).astype(np.float32))
            for column, o in zip(columns, outputs):
                column.append(o[t - a])
        return self._physical([np.array(column, np.float32).reshape(
            len(column), len(self.output_normalizers[name]))
            for name, column in zip(OUTPUT_NAMES, columns)])

    def first_row_needed(self, t):
        """Return the first raw row a windowed model's frame ``t`` reads (window and history)."""
        a = max(0, t - self.receptive_field) // self.pooling_factor * self.pooling_factor
        return max(0, a - self.input_normalizer.history)

    def stroke_emphasis(self):
        """
        Return a fresh smoothing.StrokeEmphasis of the card's ``emphasis``, or None.

        It filters the body + hands columns (body and head rotation, then hands); a card
        without ``emphasis`` has none.
        """
        if self.emphasis is None:
            return None
        gain, seconds = self.emphasis
        return smoothing.StrokeEmphasis(frames.BODY_DIM + frames.HANDS_DIM, gain, seconds)

    def motion_filters(self):
        """
        Return fresh causal filters of the smoothed (body, hands) rows, or None for none.

        In order: the card's stroke emphasis (``emphasis``), then its head boost
        (``head_boost``, :class:`gesture_node.head_boost.HeadBoost`). Offline runs, streams and
        benchmarks all take them from here.
        """
        filters = [f for f in (self.stroke_emphasis(),
                               head_boost_mod.HeadBoost(*self.head_boost) if self.head_boost
                               else None) if f is not None]
        return smoothing.FilterChain(filters) if filters else None

    def filter_motion(self, rows, body, hands):
        """
        Return (body, hands) of one whole clip through fresh :meth:`motion_filters`.

        ``rows``: the clip's raw feature rows (their speech flags gate the head boost).
        """
        filters = self.motion_filters()
        if filters is None or not len(body):
            return body, hands
        return filters.push_parts(body, hands, self.speaking(rows, len(body)))

    def generate(self, mfcc, chunk_frames=None, sigma=None, on_skeleton=True):
        """
        Raw (T, 28) features (32 with prosody: :meth:`features`) -> a GestureSequence of T frames.

        Body, head rotation and hands get the Gaussian of ``sigma`` frames (None: the card's,
        :attr:`smoothing_sigma`), then the card's motion filters (:meth:`motion_filters`);
        then (``on_skeleton``) every bone is set to the canonical skeleton's length
        (skeleton.constrain_to_skeleton).
        """
        sigma = self.smoothing_sigma if sigma is None else sigma
        face, body, hands = self.run_features(mfcc, chunk_frames)
        body, hands = smoothing.smooth_offline(body, sigma), smoothing.smooth_offline(hands, sigma)
        body, hands = self.filter_motion(mfcc, body, hands)
        seq = frames.GestureSequence.from_decoder_vectors(face, body, hands)
        if on_skeleton:
            seq.body, seq.hands = skeleton.constrain_to_skeleton(seq.body, seq.hands)
        return seq
