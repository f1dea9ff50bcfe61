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

"""The head boost: the head's phrase-scale motion given back, causal, keypoints turned with it."""

import numpy as np
import pytest

from audio_helpers import noise_bursts
from gesture_node import cli
from gesture_node import frames
from gesture_node import head_boost
from gesture_node import skeleton
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.evaluate import head_boost_fit
from gesture_node.geometry import axis_angle_matrices
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.stream import streamer
from model_fixtures import load_with_card, make_model, tiny_config


def _posed_rows(head, chest_rotvec=(0.05, -0.08, 0.3)):
    """Body rows of the rest pose with the chest turned by ``chest_rotvec``, head by ``head``."""
    head = np.asarray(head, float).reshape(-1, 3)
    rest = skeleton.rest_body().astype(float)
    chest = axis_angle_matrices(np.asarray(chest_rotvec, float)[None])[0]
    neck = rest[frames.BODY['neck']]
    points = np.repeat((neck + (rest - neck) @ chest.T)[None], len(head), axis=0)
    for name in ('head_center', 'head_top'):
        offset = rest[frames.BODY[name]] - neck
        points[:, frames.BODY[name]] = neck + np.einsum(
            'nij,j->ni', chest @ axis_angle_matrices(head), offset)
    return np.concatenate([points.reshape(len(head), -1), head], axis=1)


def _wandering_head(n, seed=0):
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 0.01, (n, 3))
    return np.cumsum(steps, axis=0) - np.cumsum(steps, axis=0).mean(axis=0)


def test_a_still_head_passes_unchanged_and_blocks_give_one_push():
    still = _posed_rows(np.tile([0.02, -0.05, 0.1], (40, 1)))
    np.testing.assert_allclose(head_boost.HeadBoost([2, 2, 2]).push(still), still, atol=1e-12)
    rows = _posed_rows(_wandering_head(300))
    whole = head_boost.HeadBoost([3.0, 1.5, 4.0]).push(rows)
    blocks = head_boost.HeadBoost([3.0, 1.5, 4.0])
    got = np.concatenate([blocks.push(rows[i:i + k]) for i, k in
                          zip(range(0, 300, 7), [7] * 43)])
    np.testing.assert_allclose(got, whole, rtol=0, atol=1e-12)
    blocks.flush()
    np.testing.assert_allclose(blocks.push(rows), whole, rtol=0, atol=1e-12)


def test_the_band_has_no_gain_at_rest_and_widens_slow_head_motion():
    """A step of the head settles back on the step (no DC gain); a slow sway grows, a nod less."""
    step = np.zeros((15 * 60, 3))
    step[15:] = [0.0, 0.1, 0.0]
    out = head_boost.HeadBoost([3, 3, 3]).push(_posed_rows(step))[:, head_boost.HEAD_COLUMNS]
    assert out[:, 1].max() > 0.15                          # the turn itself is boosted
    assert out[-1, 1] == pytest.approx(0.1, abs=1e-4)      # and it settles where the head is
    t = np.arange(15 * 40) / 15.0

    def growth(hz):
        head = np.zeros((len(t), 3))
        head[:, 2] = 0.05 * np.sin(2 * np.pi * hz * t)
        got = head_boost.HeadBoost([3, 3, 3]).push(_posed_rows(head))[15 * 10:, -1]
        return got.std() / head[15 * 10:, 2].std()

    slow, nod = growth(0.1), growth(2.0)
    assert slow > 1.5 and nod < 1.15 and slow > nod


def test_a_head_coming_back_to_rest_is_not_swung_past_it():
    """When speech stops the network brings the head back: the boost adds nothing on the way."""
    head = np.zeros((15 * 30, 3))
    head[15:15 * 12] = [0.03, -0.05, 0.08]                 # a turn held over a phrase, then rest
    out = head_boost.HeadBoost([4, 4, 4]).push(_posed_rows(head))[:, head_boost.HEAD_COLUMNS]
    assert np.abs(out[15:15 * 12, 2]).max() > 0.12           # the turn away from rest is larger
    assert np.abs(out[15 * 12]).max() < 0.01                 # back within a frame, then the
    np.testing.assert_allclose(out[15 * 12 + 1:], 0.0, atol=1e-12)     # input's own rest


def test_the_speech_gate_fades_the_boost_within_half_a_second_of_silence():
    t = np.arange(15 * 20) / 15.0
    head = np.zeros((len(t), 3))
    head[:, 2] = 0.05 * np.sin(2 * np.pi * 0.12 * t)       # the network still turns, slowly
    speaking = t < 10.0
    gated = head_boost.HeadBoost([4, 4, 4]).term(head, speaking)
    ungated = head_boost.HeadBoost([4, 4, 4]).term(head)
    np.testing.assert_allclose(gated[:15 * 10 - 1], ungated[:15 * 10 - 1], atol=1e-12)
    after = slice(15 * 10 + 8, None)                           # 0.53 s into the silence on
    assert np.abs(gated[after]).max() < 0.15 * np.abs(ungated[after]).max()
    with pytest.raises(GestureError, match='speech flags for'):
        head_boost.HeadBoost([1, 1, 1]).term(head, speaking[:-1])


def test_head_points_turn_with_the_rotation_about_the_neck_in_the_chest_frame():
    old = np.array([[0.05, 0.1, -0.2], [0.0, 0.0, 0.0]])
    new = np.array([[0.15, -0.05, 0.25], [0.0, 0.2, 0.0]])
    points = _posed_rows(old)[:, :39].reshape(2, 13, 3)
    want = _posed_rows(new)[:, :39].reshape(2, 13, 3)
    got = head_boost.turn_head_points(points, old, new)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    rows = _posed_rows(np.column_stack([np.zeros(200), np.zeros(200),
                                        0.2 * np.sin(np.arange(200) / 10.0)]))
    boosted = head_boost.HeadBoost([2, 2, 2]).push(rows)
    lengths = [skeleton.bone_lengths(r[:, :39].reshape(-1, 13, 3)) for r in (rows, boosted)]
    np.testing.assert_allclose(lengths[1], lengths[0], rtol=0, atol=1e-9)
    assert not np.allclose(boosted[:, 39:], rows[:, 39:], atol=1e-3)


@pytest.mark.parametrize('gain, band, words', [
    ([1, 2], head_boost.BAND_S, 'three numbers from 0 to 6'),
    ([1, -1, 1], head_boost.BAND_S, 'three numbers from 0 to 6'),
    ([1, 7, 1], head_boost.BAND_S, 'three numbers from 0 to 6'),
    ([1, float('nan'), 1], head_boost.BAND_S, 'three numbers from 0 to 6'),
    ('abc', head_boost.BAND_S, 'three numbers from 0 to 6'),
    ([1, 1, 1], (4.0, 1.0), '0 < fast < slow <= 60'),
    ([1, 1, 1], (0.0, 1.0), '0 < fast < slow <= 60'),
    ([1, 1, 1], (1.0,), '0 < fast < slow <= 60'),
])
def test_bad_settings_are_one_clear_error(gain, band, words):
    with pytest.raises(GestureError, match=words):
        head_boost.HeadBoost(gain, band)


def test_solve_gain_reaches_the_target_spread_and_leaves_wide_axes_alone():
    rng = np.random.default_rng(3)
    head = rng.normal(0, 0.02, (3000, 3)) + 0.5 * _wandering_head(3000, seed=4)
    band = head_boost.HeadBoost(np.zeros(3)).band(head)
    target = head.std(axis=0) * np.array([2.0, 0.8, 1.3])
    gain = head_boost_fit.solve_gain(head, band, target)
    assert gain[1] == 0.0 and gain[0] > gain[2] > 0
    got = (head + gain * band).std(axis=0)
    np.testing.assert_allclose(got[[0, 2]], target[[0, 2]], rtol=1e-9)
    with pytest.raises(GestureError, match='no phrase-scale motion'):
        head_boost_fit.solve_gain(np.zeros((50, 3)) + head[:50], np.zeros((50, 3)), target)


# -- the model card, the runtime and the stream -------------------------------------------------

@pytest.fixture(scope='module')
def tiny_path(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp('boost'), 'tiny_boost',
                      tiny_config(prosody=True), seed=7)


@pytest.fixture(scope='module')
def speech_wav(tmp_path_factory):
    from gesture_node.audio import io
    wav = tmp_path_factory.mktemp('speech') / 'speech.wav'
    io.write_wav(wav, noise_bursts(8.0, seed=11).astype(np.float32), features.SAMPLE_RATE)
    return wav


@pytest.mark.parametrize('entry, words', [
    ({'gain': [1, 1]}, 'head_boost: gain must be'),
    ({'band_s': [1, 4]}, 'head_boost must be'),
    ({'gain': [1, 1, 1], 'band_s': [4, 1]}, 'head_boost: band must be'),
    ([1, 1, 1], 'head_boost must be'),
])
def test_a_bad_head_boost_in_a_card_is_one_clear_error(tiny_path, tmp_path, entry, words):
    card, data = card_mod.load_model_files(tiny_path)
    with pytest.raises(GestureError, match=words):
        load_with_card({**card, 'head_boost': entry}, data, tmp_path)


@pytest.fixture(scope='module')
def sentence_then_silence():
    """Return 16 kHz audio: two spoken sentences (espeak-ng), then 4 s of silence."""
    from gesture_node.audio import io
    from gesture_node.audio.tts import speak
    audio = io.normalize_loudness(speak('I move my head when I talk about the weather, and '
                                        'then I turn to the other side and go on talking.'),
                                  features.SAMPLE_RATE)
    return np.concatenate([audio, np.zeros(4 * features.SAMPLE_RATE, np.float32)])


def test_the_runtime_and_the_stream_apply_the_cards_head_boost_alike(
        tiny_path, tmp_path, sentence_then_silence):
    card, data = card_mod.load_model_files(tiny_path)
    card = {**card, 'smoothing': {'sigma': 0.0}, 'head_boost': {'gain': [3, 2, 4]}}
    model = load_with_card(card, data, tmp_path)
    assert model.head_boost[1] == head_boost.BAND_S
    rows = model.features(sentence_then_silence)
    speaking = model.speaking(rows)
    assert speaking[:len(rows) // 2].any() and not speaking[-45:].any()
    want = model.generate(rows)
    gen = streamer.StreamingGenerator(model, smoothing_mode='none')
    parts = [gen.push(rows[i:i + 5]) for i in range(0, len(rows), 5)] + [gen.flush()]
    body = np.concatenate([p.body for p in parts])
    np.testing.assert_allclose(body[:, 39:], want.head_rotation, rtol=0, atol=1e-5)
    (tmp_path / 'plain').mkdir()
    plain = load_with_card({k: v for k, v in card.items() if k != 'head_boost'}, data,
                           tmp_path / 'plain')
    assert plain.motion_filters() is None
    before = plain.generate(rows)
    assert not np.allclose(before.head_rotation, want.head_rotation, atol=1e-4)
    # half a second into the silence the head is the network's own again (the speech gate)
    quiet = np.flatnonzero(speaking)[-1] + 8
    np.testing.assert_allclose(want.head_rotation[quiet:], before.head_rotation[quiet:],
                               atol=0.2 * np.abs(before.head_rotation).max())
    np.testing.assert_allclose(before.face, want.face)              # jaw and gaze unchanged
    np.testing.assert_allclose(before.hands, want.hands, atol=1e-6)
    zero = runtime.GestureModel({**card, 'head_boost': {'gain': [0, 0, 0]}}, data, where='0')
    assert zero.head_boost is None and zero.motion_filters() is None


def test_boost_head_records_given_gains_and_a_live_model_keeps_them(tiny_path, tmp_path, capsys):
    out = tmp_path / 'boosted.onnx'
    assert cli.main(['boost-head', str(tiny_path), '-o', str(out),
                     '--gain', '1.5', '0.5', '2']) == 0
    assert 'head boost [1.5, 0.5, 2.0]' in capsys.readouterr().out
    card, _ = card_mod.load_model_files(out)
    assert card['head_boost']['gain'] == [1.5, 0.5, 2.0] and card['name'] == 'boosted'
    live = tmp_path / 'live.onnx'
    assert cli.main(['make-live', str(out), '-o', str(live)]) == 0
    assert runtime.GestureModel.load(live).head_boost[0].tolist() == [1.5, 0.5, 2.0]


def test_boost_head_match_teacher_gives_the_head_the_teachers_spread(
        tiny_path, speech_wav, tmp_path, capsys):
    out = tmp_path / 'matched.onnx'
    assert cli.main(['boost-head', str(tiny_path), '-o', str(out),
                     '--match-teacher', str(speech_wav)]) == 0
    printed = capsys.readouterr().out
    assert "the motion teacher's head" in printed and 'head boost [' in printed
    entry = card_mod.load_model_files(out)[0]['head_boost']
    spread = entry['head_std_deg']
    assert entry['matched'] == 'teacher'
    for k in range(3):
        if entry['gain'][k] > 0:
            assert spread['after'][k] == pytest.approx(spread['target'][k], abs=0.02)
        else:
            assert spread['before'][k] >= spread['target'][k]
    assert entry['speech'] == [str(speech_wav.parent)] and entry['chosen_on'].startswith('1 ')
    # in place: the card is rewritten and a second match measures without the first boost
    assert cli.main(['boost-head', str(out), '-o', str(out),
                     '--match-teacher', str(speech_wav)]) == 0
    again = card_mod.load_model_files(out)[0]['head_boost']
    assert again['gain'] == pytest.approx(entry['gain'], abs=2e-3)


def test_boost_head_match_clips_aims_at_the_clips_tracked_heads(
        tiny_path, tmp_path, capsys, sentence_then_silence):
    """A video-trained model matches its held-out clips' heads, where their face was tracked."""
    from gesture_node.data import clips
    folder = tmp_path / 'clips'
    folder.mkdir()
    audio = sentence_then_silence
    model = runtime.GestureModel.load(tiny_path)
    rows = model.features(audio)
    own = model.generate(rows).head_rotation.astype(np.float64)
    n = len(own)
    seq = skeleton.rest_sequence(n)
    term = head_boost.HeadBoost(np.zeros(3)).term(own, model.speaking(rows)[:n])
    seq.head_rotation = (own + 0.5 * term).astype(np.float32)     # a head the boost can reach
    face = np.ones(n, np.float32)
    face[: n // 4] = 0.0                                 # the first quarter: face lost
    seq.head_rotation[: n // 4] = 1.0                    # garbage where it was not tracked
    clip = clips.Clip(seq, audio, features.SAMPLE_RATE, {'confidence_face': face})
    clips.save_clip(str(folder / 'a.npz'), clip)
    out = tmp_path / 'm.onnx'
    assert cli.main(['boost-head', str(tiny_path), '-o', str(out),
                     '--match-clips', str(folder)]) == 0
    assert "these clips' own head" in capsys.readouterr().out
    entry = card_mod.load_model_files(out)[0]['head_boost']
    want = np.degrees(seq.head_rotation[n // 4:].astype(np.float64).std(axis=0))
    assert entry['matched'] == 'clips'
    np.testing.assert_allclose(entry['head_std_deg']['target'], want, atol=0.01)


@pytest.mark.parametrize('args, words', [
    (['--gain', '1', '9', '1'], 'gain must be three numbers from 0 to 6'),
    (['--gain', '1', '1', '1', '--match-teacher', 'x.wav'], 'give one of'),
    (['--match-clips', 'c', '--match-teacher', 'x.wav'], 'give one of'),
    ([], 'give one of'),
    (['--match-clips', '/no/such/clips'], 'no such dataset folder'),
    (['--gain', '1', '1', '1', '--band', '3', '2'], '0 < fast < slow'),
    (['--match-teacher', '/no/such/speech'], 'no such file or folder'),
    (['--gain', '1', '1', '1', '-o', 'x.txt'], 'must end in .onnx'),
])
def test_boost_head_refuses_bad_input_in_one_line(tiny_path, tmp_path, capsys, args, words):
    out = ['-o', str(tmp_path / 'x.onnx')] if '-o' not in args else []
    assert cli.main(['boost-head', str(tiny_path)] + out + args) == 1
    err = capsys.readouterr().err
    assert words in err and err.count('\n') == 1
    assert not (tmp_path / 'x.onnx').exists()
