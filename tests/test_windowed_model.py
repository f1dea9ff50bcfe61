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

"""Windowed live models (gesture make-live): one window per frame, nothing past the lookahead."""

import numpy as np
import pytest

from audio_helpers import noise_bursts
from gesture_node import cli
from gesture_node.audio import features
from gesture_node.audio import live_prosody
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.model import windowed
from gesture_node.stream import gesture_stream
from gesture_node.stream import streamer
from model_fixtures import load_with_card, make_model, tiny_config, tiny_model  # noqa: F401


@pytest.fixture(scope='module')
def offline_path(tmp_path_factory):
    """Export a tiny symmetric model that reads the prosody channels (as the default does)."""
    return make_model(tmp_path_factory.mktemp('offline'), 'tiny_prosody',
                      tiny_config(prosody=True), seed=5)


@pytest.fixture(scope='module')
def windowed_path(offline_path, tmp_path_factory):
    out = tmp_path_factory.mktemp('windowed') / 'live.onnx'
    windowed.make_live(offline_path, out)
    return out


@pytest.fixture(scope='module')
def model(windowed_path):
    return runtime.GestureModel.load(windowed_path)


# -- the features -----------------------------------------------------------------------------

@pytest.mark.parametrize('first, stop', [(0, 60), (16, 40), (0, 3), (0, 1), (8, 12), (24, 75)])
def test_window_deltas_are_the_offline_ones_of_the_audio_heard_so_far(first, stop):
    x = noise_bursts(5.0, seed=1)
    backward = features.mfcc(x, 'backward')
    assert len(backward) == 75
    got = features.centred_deltas_in_window(backward[first:stop])
    heard = x[:int(features.frame_centres(stop, stop - 1)[0]) + features.HALF_WINDOW]
    want = features.mfcc(heard, 'centered')[first:stop]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    inside = max(0, stop - first - 2)          # rows whose future frames are in the window
    np.testing.assert_array_equal(got[:inside], features.mfcc(x, 'centered')[first:first + inside])


def test_window_deltas_leave_the_prosody_columns_alone():
    rows = np.random.default_rng(2).standard_normal((12, 32)).astype(np.float32)
    out = features.centred_deltas_in_window(rows)
    np.testing.assert_array_equal(out[:, :features.N_STATIC], rows[:, :features.N_STATIC])
    np.testing.assert_array_equal(out[:, features.FEATURE_DIM:], rows[:, features.FEATURE_DIM:])
    np.testing.assert_array_equal(out[:10, features.N_STATIC:features.FEATURE_DIM],
                                  rows[2:, features.N_STATIC:features.FEATURE_DIM])


# -- making one -------------------------------------------------------------------------------

def test_make_live_copies_the_network_and_writes_a_windowed_card(offline_path, windowed_path,
                                                                 model):
    source, source_onnx = card_mod.load_model_files(offline_path)
    card, onnx = card_mod.load_model_files(windowed_path)
    assert onnx == source_onnx and card['onnx_sha256'] == source['onnx_sha256']
    assert card['windowed'] is True and card['lookahead'] == 2
    assert card['receptive_field'] == source['receptive_field'] == 66
    assert card['features']['deltas'] == 'backward'
    assert card['features']['prosody'] == live_prosody.config()
    assert card['input_normalization'] == source['input_normalization']
    assert card['training']['windowed_from'] == {
        'model': 'tiny_prosody', 'onnx_sha256': source['onnx_sha256'], 'lookahead_frames': 2}
    assert model.live and model.windowed and model.lookahead == 2 and model.name == 'live'
    assert model.front_end.live_prosody and runtime.card_live_features_of(windowed_path) == (
        'mfcc+prosody')


def test_make_live_on_the_command_line(offline_path, tmp_path, capsys):
    out = tmp_path / 'w200.onnx'
    assert cli.main(['make-live', str(offline_path), '-o', str(out), '--lookahead-ms', '200',
                     '--name', 'w']) == 0
    assert 'lookahead 3 frames (200 ms; due 264 ms after its audio)' in capsys.readouterr().out
    card, _ = card_mod.load_model_files(out)
    assert card['lookahead'] == 3 and card['name'] == 'w'


@pytest.mark.parametrize('args, words', [
    (['--lookahead-ms', '4400'], 'the lookahead must be 0 to 65 frames'),
    (['--lookahead-ms', '-5'], 'must be a number >= 0'),
    ([], 'is already a live model'),
])
def test_make_live_refuses_what_it_cannot_do(offline_path, windowed_path, tmp_path, capsys,
                                             args, words):
    source = windowed_path if not args else offline_path
    assert cli.main(['make-live', str(source), '-o', str(tmp_path / 'x.onnx')] + args) == 1
    err = capsys.readouterr().err
    assert words in err and err.count('\n') == 1
    assert not (tmp_path / 'x.onnx').exists()


def test_make_live_never_overwrites_its_source(offline_path):
    with pytest.raises(GestureError, match='would overwrite its source'):
        windowed.make_live(offline_path, offline_path)


@pytest.fixture(scope='module')
def speech_wav(tmp_path_factory):
    from gesture_node.audio import io
    wav = tmp_path_factory.mktemp('speech') / 'speech.wav'
    io.write_wav(wav, noise_bursts(6.0, seed=8).astype(np.float32), features.SAMPLE_RATE)
    return wav


def _still_card(windowed_path, **extra):
    """Return the windowed card without smoothing (generate() then runs as a stream) + extra."""
    card, data = card_mod.load_model_files(windowed_path)
    return {**card, 'smoothing': {'sigma': 0.0}, **extra}, data


def test_match_speed_finds_the_emphasis_that_made_a_speed(windowed_path, speech_wav, tmp_path):
    """A source that is the live model with a known emphasis: the match recovers that gain."""
    from gesture_node.evaluate import live_emphasis
    card, data = _still_card(windowed_path, emphasis={'gain': 0.8, 'time_constant_s': 0.6})
    source = load_with_card(card, data, tmp_path)
    live = runtime.GestureModel(_still_card(windowed_path)[0], data, where='live')
    speech = live_emphasis.load_speech([speech_wav])
    lines = []
    entry = live_emphasis.match_speed(source, live, speech, log=lines.append)
    assert entry['gain'] == pytest.approx(0.8, abs=2e-3)
    assert entry['time_constant_s'] == 0.6 and entry['chosen_on'] == '1 file(s), 6.0 s'
    assert entry['speech'] == [str(speech_wav.parent)]
    speeds = entry['arm_speed']
    assert speeds['live_without'] < speeds['source_exact']
    assert speeds['live'] == pytest.approx(speeds['source_exact'], rel=2e-3)
    assert len(lines) == 3 and 'emphasis gain 0.8' in lines[-1]
    no_gain = runtime.GestureModel({**card, 'emphasis': {'gain': 0.0, 'time_constant_s': 0.6}},
                                   data, where='gain 0')
    assert no_gain.emphasis is None and no_gain.stroke_emphasis() is None   # gain 0: no filter


def test_make_live_match_speed_records_the_emphasis_and_the_stream_uses_it(
        offline_path, speech_wav, tmp_path, capsys):
    out = tmp_path / 'matched.onnx'
    assert cli.main(['make-live', str(offline_path), '-o', str(out), '--emphasis', '0.6']) == 0
    assert 'stroke emphasis 0.6' in capsys.readouterr().out
    model = runtime.GestureModel.load(out)
    assert model.emphasis == (0.6, 0.6)
    card, data = card_mod.load_model_files(out)
    card['smoothing'] = {'sigma': 0.0}
    model = load_with_card(card, data, tmp_path)
    rows = model.features(noise_bursts(6.0, seed=9))
    want = model.generate(rows)
    gen = streamer.StreamingGenerator(model, smoothing_mode='none')
    parts = [gen.push(rows[i:i + 4]) for i in range(0, len(rows), 4)] + [gen.flush()]
    got = np.concatenate([p.body for p in parts])
    np.testing.assert_allclose(got[:, :39].reshape(-1, 13, 3), want.body, rtol=0, atol=1e-5)
    (tmp_path / 'plain').mkdir()
    plain = load_with_card({k: v for k, v in card.items() if k != 'emphasis'}, data,
                           tmp_path / 'plain')
    assert not np.allclose(plain.generate(rows).body, want.body, atol=1e-3)
    assert cli.main(['make-live', str(offline_path), '-o', str(tmp_path / 'm.onnx'),
                     '--match-speed', str(speech_wav)]) == 0
    printed = capsys.readouterr().out
    assert 'make-live: matching the arm speed' in printed and 'emphasis gain' in printed
    assert 'emphasis' in card_mod.load_model_files(tmp_path / 'm.onnx')[0]


@pytest.mark.parametrize('args, words', [
    (['--emphasis', '0.5', '--match-speed', 'x.wav'], 'not both'),
    (['--match-speed', 'x.wav', '-o', 'same.txt'], 'must end in .onnx'),
    (['--emphasis', '7'], '--emphasis must be 0 to 5'),
    (['--match-speed', '/no/such/speech'], 'no such file or folder'),
])
def test_make_live_refuses_a_bad_emphasis(offline_path, tmp_path, capsys, args, words):
    assert cli.main(['make-live', str(offline_path), '-o', str(tmp_path / 'x.onnx')] + args) == 1
    err = capsys.readouterr().err
    assert words in err and err.count('\n') == 1
    assert not (tmp_path / 'x.onnx').exists()


@pytest.mark.parametrize('change, words', [
    ({'emphasis': {'gain': 9, 'time_constant_s': 0.6}}, 'emphasis must be'),
    ({'emphasis': {'gain': 0.5}}, 'emphasis must be'),
    ({'windowed': 'yes'}, 'windowed must be true or false'),
    ({'lookahead': 66}, 'a windowed model is a live one'),
    ({'deltas': 'centered'}, 'a windowed model is a live one'),
])
def test_a_bad_windowed_card_is_one_clear_error(windowed_path, tmp_path, change, words):
    card, data = card_mod.load_model_files(windowed_path)
    if 'deltas' in change:
        card['features'] = card_mod.feature_config('centered', True)
    else:
        card.update(change)
    with pytest.raises(GestureError, match=words):
        load_with_card(card, data, tmp_path)


# -- running it -------------------------------------------------------------------------------

def test_a_frame_depends_on_no_audio_past_its_lookahead(model):
    x = noise_bursts(8.0, seed=3)
    rows = model.features(x)
    whole = model.run_features(rows)
    for t in (0, 5, 40, 77, 110):
        heard = x[:int(features.frame_centres(t + 3, t + 2)[0]) + features.HALF_WINDOW]
        early = model.run_features(model.features(heard))
        assert len(early[0]) == t + 3
        for got, want in zip(early, whole):
            np.testing.assert_allclose(got[t], want[t], rtol=0, atol=1e-5)
    other = rows.copy()
    other[61:] = rows[61:][::-1]                       # a different future after frame 60
    changed = model.run_features(other)
    for got, want in zip(changed, whole):
        np.testing.assert_array_equal(got[:59], want[:59])
        assert not np.allclose(got[59:], want[59:])


@pytest.mark.parametrize('lookahead, block', [(None, 1), (2, 7), (5, 3)])
def test_streamed_frames_equal_the_offline_run(model, lookahead, block):
    rows = model.features(noise_bursts(12.0, seed=4))
    want = model.run_features(rows)
    gen = streamer.StreamingGenerator(model, lookahead, smoothing_mode='none', on_skeleton=False)
    assert gen.exact
    parts = [gen.push(rows[i:i + block]) for i in range(0, len(rows), block)] + [gen.flush()]
    for name, w in zip(('face', 'body', 'hands'), want):
        np.testing.assert_allclose(np.concatenate([getattr(p, name) for p in parts]), w,
                                   rtol=0, atol=1e-6)


def test_generate_smooths_the_windowed_frames(model):
    rows = model.features(noise_bursts(4.0, seed=6))
    seq = model.generate(rows)
    face, body, hands = model.run_features(rows)
    np.testing.assert_allclose(seq.face, face, atol=1e-6)
    assert seq.body.shape == (len(rows), 13, 3) and np.all(np.isfinite(seq.hands))


def test_the_live_graph_uses_its_own_lookahead(model):
    stream = gesture_stream.GestureStream(model, 'live')
    assert stream.lookahead_frames == 2 and stream.exact
    assert stream.algorithmic_latency_s == pytest.approx(2 / 15 + 1024 / 16000)
    with pytest.raises(GestureError, match='its minimum is 133 ms'):
        streamer.StreamingGenerator(model, 1)
    with pytest.raises(GestureError, match='streams with 133 ms of lookahead'):
        gesture_stream.GestureStream(model, 'live', lookahead_ms=300.0)
    with pytest.raises(GestureError, match='audio_player publishes centred ones'):
        gesture_stream.GestureStream(model, 'scheduled')


def test_lookahead_curve_of_a_windowed_model(windowed_path, tmp_path):
    from gesture_node.audio import io
    from gesture_node.bench import lookahead_curve
    wav = tmp_path / 'speech.wav'
    io.write_wav(wav, noise_bursts(4.0, seed=7).astype(np.float32), features.SAMPLE_RATE)
    rows = {r['lookahead_ms']: r for r in lookahead_curve.run_curve([windowed_path],
                                                                    [wav])['rows']}
    assert 'below the minimum' in rows[0.0]['note']
    for ms in (133.3, 200.0, 333.3):
        assert rows[ms]['exact'] and rows[ms]['wrist_cm'] < 1e-4
    assert rows[133.3]['algorithmic_ms'] == pytest.approx(133.33 + 64.0, abs=0.1)


def test_lookahead_curve_of_an_emphasised_model_compares_like_with_like(offline_path, tmp_path):
    """The wrist error compares the stream with the exact frames after the same emphasis."""
    from gesture_node.audio import io
    from gesture_node.bench import lookahead_curve
    wav = tmp_path / 'speech.wav'
    io.write_wav(wav, noise_bursts(4.0, seed=7).astype(np.float32), features.SAMPLE_RATE)
    out = tmp_path / 'emphasised.onnx'
    windowed.make_live(offline_path, out, emphasis=0.8)
    rows = {r['lookahead_ms']: r for r in lookahead_curve.run_curve([out], [wav])['rows']}
    assert rows[133.3]['exact'] and rows[133.3]['wrist_cm'] < 1e-4
