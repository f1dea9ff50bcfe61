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


"""The channel mean of the static MFCC (audio/channel_mean.py): offline, streamed, in a card."""

import json

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from audio_helpers import speech_wav
from gesture_node.audio import channel_mean, front_end
from gesture_node.audio.io import load_audio
from gesture_node.data.synth import room
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.model import windowed
from gesture_node.stream import streamer
from model_fixtures import load_with_card, make_model, tiny_config

SPEECH = front_end.FrontEnd(prosody=True).speech_column


def _rows(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 32)).astype(np.float32) * 3.0
    x[:, SPEECH] = rng.random(n) < 0.6
    return x


def test_a_constant_channel_offset_vanishes_and_nothing_else_moves():
    moved = channel_mean.ChannelMean(SPEECH)
    x = _rows(200)
    tilted = x.copy()
    tilted[:, :channel_mean.COLUMNS] += np.linspace(-20.0, 15.0, channel_mean.COLUMNS)
    a, b = moved.apply(x), moved.apply(tilted)
    np.testing.assert_allclose(a, b, atol=1e-4)          # every row, even the first
    np.testing.assert_array_equal(a[:, channel_mean.COLUMNS:], x[:, channel_mean.COLUMNS:])
    # a row is moved by the weighted mean of itself and the FRAMES rows before it
    t, w = 120, np.where(x[:, SPEECH] > 0.5, 1.0, channel_mean.NON_SPEECH_WEIGHT)
    span = slice(t - channel_mean.FRAMES, t + 1)
    mean = (x[span, :13] * w[span, None]).sum(0) / w[span].sum()
    np.testing.assert_allclose(a[t, :13], x[t, :13] - mean + channel_mean.REFERENCE, atol=1e-3)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 160), cuts=st.lists(st.integers(1, 60), max_size=6))
def test_a_stream_with_its_history_computes_what_the_whole_clip_does(n, cuts):
    moved = channel_mean.ChannelMean(SPEECH)
    x = _rows(n, seed=n)
    whole = moved.apply(x)
    parts, start = [], 0
    for size in cuts + [n]:
        stop = min(n, start + size)
        h = max(0, start - moved.history)
        parts.append(moved.apply(x[h:stop], start - h))
        start = stop
        if start == n:
            break
    # the same sums over the same rows; their order inside numpy's reduction is not promised
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-4)


def test_a_telephone_line_moves_the_static_mfcc_less_than_half_as_far(tmp_path):
    audio, _ = load_audio(str(speech_wav(tmp_path)), 16000)
    fe = front_end.FrontEnd(prosody=True)
    clean, line = fe.compute(audio), fe.compute(room.telephone(audio, 16000).astype(np.float32))
    speaking = clean[:, SPEECH] > 0.5
    moved = channel_mean.ChannelMean(SPEECH)

    def gap(a, b):
        return float(np.abs(a[speaking, :13] - b[speaking, :13]).mean())
    raw, after = gap(clean, line), gap(moved.apply(clean), moved.apply(line))
    assert raw > 2.0 * after, (raw, after)          # 6.4 against 1.9 on the LJ clip


@pytest.mark.parametrize('kwargs, words', [
    ({'frames': -1}, 'frames must be an integer'),
    ({'non_speech_weight': 0.0}, 'non_speech_weight must be in (0, 1]'),
    ({'reference': [0.0] * 12}, 'reference must be 13 finite numbers'),
    ({'speech_column': 5}, 'speech_column must be a column after'),
])
def test_bad_settings_are_one_clear_error(kwargs, words):
    with pytest.raises(GestureError, match=words.replace('(', r'\(').replace(']', r'\]')):
        channel_mean.ChannelMean(**kwargs)


def test_rows_without_the_speech_column_are_refused():
    with pytest.raises(GestureError, match='the speech flag is column 31'):
        channel_mean.ChannelMean(SPEECH).apply(np.zeros((4, 28)))


# -- in a model -------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def moved_path(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp('moved'), 'moved',
                      tiny_config(prosody=True, channel_mean=True), seed=3)


def _features(model, n, seed=0):
    x = _rows(n, seed)
    x[:, :SPEECH] = x[:, :SPEECH] * model.input_normalizer.std[:SPEECH] \
        + model.input_normalizer.mean[:SPEECH]
    return x.astype(np.float32)


def test_the_card_records_it_and_the_runtime_applies_it(moved_path, tmp_path):
    card, onnx = card_mod.load_model_files(moved_path)
    assert card['model_config']['channel_mean']
    assert card['input_normalization']['channel_mean'] == channel_mean.ChannelMean(
        SPEECH).to_dict()
    model = runtime.GestureModel.load(moved_path)
    plain_card = json.loads(json.dumps(card))
    del plain_card['input_normalization']['channel_mean']
    plain_card['model_config']['channel_mean'] = False
    plain = load_with_card(plain_card, onnx, tmp_path)
    rows = _features(model, 120)
    rows[:, :13] += 6.0                                   # a channel the corpus never had
    assert np.abs(model.generate(rows).body - plain.generate(rows).body).max() > 1e-3


@pytest.mark.parametrize('change, words', [
    (lambda c: c['input_normalization'].pop('channel_mean'),
     'input_normalization has no channel_mean entry'),
    (lambda c: c['input_normalization']['channel_mean'].update(columns=14),
     'expected a dict with columns 13'),
    (lambda c: c['input_normalization']['channel_mean'].update(frames='many'),
     'frames must be an integer'),
])
def test_a_bad_channel_mean_card_is_one_clear_error(moved_path, tmp_path, change, words):
    card, onnx = card_mod.load_model_files(moved_path)
    change(card)
    with pytest.raises(GestureError, match=words):
        load_with_card(card, onnx, tmp_path)


@pytest.mark.parametrize('block', [1, 7, 40])
def test_a_channel_mean_model_streams_what_it_computes_offline(moved_path, block):
    model = runtime.GestureModel.load(moved_path)
    rows = _features(model, 300, seed=block)
    reference = model.generate(rows)
    streamed, gen = streamer.stream_features(model, rows, block_frames=block)
    assert gen.exact and len(streamed) == len(rows)
    for name in ('body', 'hands', 'face', 'head_rotation'):
        np.testing.assert_allclose(getattr(streamed, name), getattr(reference, name),
                                   atol=1e-4)


@pytest.mark.parametrize('block', [1, 9])
def test_made_live_it_keeps_the_channel_mean_and_streams_exactly(moved_path, tmp_path, block):
    out = tmp_path / 'live.onnx'
    windowed.make_live(moved_path, out)
    card, _ = card_mod.load_model_files(out)
    assert card['windowed'] and 'channel_mean' in card['input_normalization']
    model = runtime.GestureModel.load(out)
    rows = _features(model, 260, seed=block)
    raw = model.run_features(rows)
    gen = streamer.StreamingGenerator(model, smoothing_mode='none', on_skeleton=False)
    parts = [gen.push(rows[i:i + block]) for i in range(0, len(rows), block)] + [gen.flush()]
    for name, want in zip(('face', 'body', 'hands'), raw):
        np.testing.assert_allclose(np.concatenate([getattr(p, name) for p in parts]), want,
                                   atol=1e-4)
