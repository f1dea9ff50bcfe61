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

"""``gesture evaluate``: the table on a tiny model and tiny clips, FGD encoder, sync test."""

import argparse
import functools
import json
import os
import shutil

import numpy as np
import pytest
import soundfile

from conftest import shared_file
from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import analysis
from gesture_node.audio import features
from gesture_node.data import clips
from gesture_node.errors import GestureError
from gesture_node.evaluate import evaluation
from gesture_node.evaluate import fgd
from gesture_node.evaluate import metrics
from gesture_node.evaluate import speech_eval
from gesture_node.model import card as card_mod
from model_fixtures import make_model, tiny_model  # noqa: F401

SR = features.SAMPLE_RATE
LICENCE = 'CC0 (test material made by tests/test_evaluate.py)'


def rotate_y(v, angle):
    """Rotate (..., 3) vectors by ``angle`` (T,) about the y axis, per frame."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    shape = (-1,) + (1,) * (v.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def speech_like_clip(seconds, seed, licence=LICENCE):
    """
    Make a clip whose forearms swing up while its noise-burst 'speech' is loud.

    Bursts start every 0.4-1.2 s, with pauses of 1-2 s now and then; the forearms (and hands)
    rotate about the elbows by an angle that follows the smoothed loudness, so bone lengths are
    exact and the motion is locked to the audio. jawOpen follows the loudness too.
    """
    rng = np.random.default_rng(seed)
    n = int(seconds * SR)
    audio = 1e-4 * rng.standard_normal(n)
    t = 0.3
    while t < seconds - 0.5:
        i, m = int(t * SR), int(0.3 * SR)
        audio[i:i + m] += 0.1 * rng.standard_normal(m)[:n - i] * np.exp(
            -np.arange(m) / (0.1 * SR))[:n - i]
        t += rng.uniform(0.4, 1.2) + (rng.uniform(1.0, 2.0) if rng.random() < 0.2 else 0.0)
    t_frames = features.num_frames(n)
    loud = np.clip((analysis.loudness_db(audio, t_frames) + 60.0) / 40.0, 0.0, 1.0)
    envelope = np.convolve(loud, np.ones(4) / 4, mode='same')
    seq = skeleton.rest_sequence(t_frames)
    body, hands, face = seq.body.copy(), seq.hands.copy(), seq.face.copy()
    angle = -1.2 * envelope
    for side in frames.HAND_SIDES:
        elbow = body[:, frames.BODY[f'{side}_elbow']][:, None]
        wrist = frames.BODY[f'{side}_wrist']
        body[:, wrist] = (rotate_y(body[:, [wrist]] - elbow, angle) + elbow)[:, 0]
        h = frames.HAND_SIDES.index(side)
        hands[:, h] = rotate_y(hands[:, h] - elbow, angle) + elbow
    face[:, frames.FACE['jawOpen']] = 0.8 * loud
    sequence = frames.GestureSequence(body=body, head_rotation=seq.head_rotation, hands=hands,
                                      face=face)
    return clips.Clip(sequence, audio.astype(np.float32), SR,
                      meta={'subject': 'test', 'source': 'test_evaluate', 'licence': licence})


def write_clips(folder, count, seconds=12.0, seed=0, licence=LICENCE):
    """Write ``count`` speech-like clips into ``folder``; return the folder."""
    os.makedirs(folder, exist_ok=True)
    for i in range(count):
        clips.save_clip(os.path.join(folder, f'clip_{i}.npz'),
                        speech_like_clip(seconds, seed + i, licence))
    return str(folder)


@pytest.fixture(scope='module')
def eval_data(tmp_path_factory):
    """Two 12 s evaluation clips."""
    return write_clips(tmp_path_factory.mktemp('eval'), 2, seed=100)


@pytest.fixture(scope='module')
def encoder(tmp_path_factory):
    """Train an FGD encoder briefly on six shippable clips and one BEAT2-like one."""
    pytest.importorskip('torch', reason='torch (the training extra) trains the FGD encoder')
    folder = tmp_path_factory.mktemp('fgd_train')
    write_clips(folder, 6, seconds=10.0, seed=10)
    clips.save_clip(os.path.join(folder, 'beat2_like.npz'),
                    speech_like_clip(10.0, 99, 'CC BY-NC 4.0 (BEAT2): evaluation only'))
    path = str(folder / 'enc' / 'fgd_encoder.onnx')
    card = fgd.train_fgd_encoder(str(folder), path, steps=40, progress=False)
    return path, card


def parse(argv):
    """Parse ``gesture evaluate`` arguments as the CLI does."""
    parser = argparse.ArgumentParser(prog='gesture evaluate')
    evaluation.add_arguments(parser)
    return parser.parse_args(argv)


def test_table_rows_and_reference_values(tiny_model, eval_data, tmp_path):  # noqa: F811
    baseline = make_model(tmp_path, name='other', seed=1)
    report = evaluation.evaluate(tiny_model, eval_data, [baseline], fgd_encoder=None,
                                 progress=False)
    rows = report['rows']
    assert list(rows) == ['ground truth', 'tiny', 'other', 'mean pose', 'wrong audio']
    gt = rows['ground truth']
    assert gt['body_l1'] == 0.0 and gt['hands_l1'] == 0.0 and gt['face_l2'] == 0.0
    assert gt['jaw_r_gt'] == pytest.approx(1.0)
    assert gt['jaw_r_loudness'] > 0.9                  # the test clips' jaw follows loudness
    assert gt['bone_error_max'] < 1e-5 and gt['bone_frames_over_20'] == 0.0
    assert 0 < gt['bc'] <= 1 and gt['l1div'] > 0.01 and gt['jerk'] > 0
    assert gt['rest_reached'] == 1.0 and gt['rest_s'] < 0.5
    assert rows['mean pose']['l1div'] == 0.0 and rows['mean pose']['jerk'] == 0.0
    assert rows['mean pose']['bc'] is None and rows['mean pose']['jaw_r_gt'] is None
    assert rows['mean pose']['beats_per_s'] == 0.0 and gt['beats_per_s'] > 0.5
    wrong = rows['wrong audio']
    assert wrong['l1div'] == pytest.approx(gt['l1div'], rel=1e-6)  # same motion, other audio
    assert wrong['body_l1'] > 0 and wrong['jaw_r_loudness'] < gt['jaw_r_loudness'] - 0.5
    for name in ('tiny', 'other'):
        assert rows[name]['body_l1'] > 0 and rows[name]['fgd'] is None
    assert report['frames'] == 2 * features.num_frames(12 * SR)
    assert any('FGD skipped: no encoder' in n for n in report['notes'])
    text = evaluation.format_table(report)
    assert 'ground truth' in text and 'FGD skipped: no encoder' in text
    assert len({len(line) for line in text.splitlines()[:6]}) == 1   # aligned columns


def test_one_clip_wrong_audio_is_a_half_cyclic_shift(eval_data, tmp_path):
    shutil.copy(os.path.join(eval_data, 'clip_0.npz'), tmp_path / 'only.npz')
    (clip,) = evaluation.load_eval_clips(str(tmp_path))
    (shifted,) = evaluation.wrong_audio_sequences([clip])
    t = len(clip.sequence)
    assert np.array_equal(shifted.body, np.roll(clip.sequence.body, -(t // 2), axis=0))


def test_cli_prints_the_table_and_writes_json(tiny_model, eval_data, tmp_path,  # noqa: F811
                                              capsys, encoder):
    out = tmp_path / 'report.json'
    evaluation.main(parse([tiny_model, eval_data, '--json', str(out),
                           '--fgd-encoder', encoder[0]]))
    captured = capsys.readouterr()
    assert 'ground truth' in captured.out and 'FGD' in captured.out
    assert 'clip_1' in captured.err                     # progress per clip on stderr
    report = json.loads(out.read_text())
    assert report['fgd_encoder'] == encoder[0]
    assert report['rows']['ground truth']['fgd'] == pytest.approx(0.0, abs=1e-6)
    assert report['rows']['tiny']['fgd'] > 0
    assert set(report['columns']) >= {'body_l1', 'bc', 'fgd', 'jerk', 'rest_s'}


def test_cli_trains_an_encoder_and_evaluates_with_it(
        tiny_model, eval_data, tmp_path, monkeypatch):  # noqa: F811
    train = functools.partial(fgd.train_fgd_encoder, steps=3, progress=False)  # a short run
    monkeypatch.setattr(fgd, 'train_fgd_encoder', train)
    out = tmp_path / 'enc.onnx'
    evaluation.main(parse(['--train-fgd-encoder', eval_data, '--fgd-encoder-out', str(out)]))
    assert out.is_file() and (tmp_path / 'enc.json').is_file()
    report = tmp_path / 'r.json'
    evaluation.main(parse([tiny_model, eval_data, '--train-fgd-encoder', eval_data,
                           '--fgd-encoder-out', str(out), '--json', str(report)]))
    assert json.loads(report.read_text())['fgd_encoder'] == str(out)


def test_fgd_encoder_card_and_licence_policy(encoder):
    path, card = encoder
    assert card['training']['clips'] == 6 and card['training']['skipped_clips'] == 1
    assert 'evaluation only' in card['training']['skipped_reasons'][0]
    assert card['training']['windows']['train'] > 0
    with open(fgd.card_mod.card_path(path)) as f:
        assert json.load(f)['onnx_sha256'] == card['onnx_sha256']


def test_fgd_is_zero_for_the_same_motion_and_grows_with_a_shift(encoder, eval_data):
    model = fgd.FGDEncoder.load(encoder[0])
    seqs = [evaluation.load_eval_clip(os.path.join(eval_data, f'clip_{i}.npz')).sequence
            for i in range(2)]
    real = model.features(np.concatenate([fgd.motion_windows(s, 4) for s in seqs]))
    assert real.shape[1] == fgd.FEATURE_DIM
    assert metrics.frechet_distance(real, real) == pytest.approx(0.0, abs=1e-9)
    distances = []
    for offset in (0.02, 0.1, 0.3):
        moved = [frames.GestureSequence(body=s.body + offset, head_rotation=s.head_rotation,
                                        hands=s.hands + offset, face=s.face) for s in seqs]
        fake = model.features(np.concatenate([fgd.motion_windows(s, 4) for s in moved]))
        distances.append(metrics.frechet_distance(real, fake))
    assert 0 < distances[0] < distances[1] < distances[2]


def test_fgd_encoder_refuses_a_changed_onnx(encoder, tmp_path):
    path = tmp_path / 'fgd_encoder.onnx'
    shutil.copy(encoder[0], path)
    shutil.copy(fgd.card_mod.card_path(encoder[0]), tmp_path / 'fgd_encoder.json')
    with open(path, 'ab') as f:
        f.write(b'\0')
    with pytest.raises(GestureError, match='onnx_sha256 mismatch'):
        fgd.FGDEncoder.load(path)
    with pytest.raises(GestureError, match='no file'):
        fgd.FGDEncoder.load(tmp_path / 'missing.onnx')


def test_fgd_encoder_needs_shippable_data(tmp_path):
    pytest.importorskip('torch', reason='torch (the training extra) trains the FGD encoder')
    write_clips(tmp_path, 1, seconds=6.0, licence='CC BY-NC 4.0')
    with pytest.raises(GestureError, match='no clip with a licence that allows shipped'):
        fgd.train_fgd_encoder(str(tmp_path), str(tmp_path / 'e.onnx'), steps=1, progress=False)


def test_shippable_licences():
    assert fgd.shippable({'licence': LICENCE})[0]
    assert fgd.shippable({'licence': 'Apache-2.0, as gesture_node'})[0]
    for meta in ({}, {'licence': 'unknown'}, {'licence': 'CC BY-NC-SA 4.0'},
                 {'licence': 'non-commercial research'}, {'licence': 'MIT', 'corpus': 'BEAT2'}):
        assert not fgd.shippable(meta)[0]


def test_sync_test_learns_audio_locked_motion(eval_data, tmp_path):
    pytest.importorskip('torch', reason='torch (the training extra) trains the sync test')
    train = write_clips(tmp_path / 'train', 4, seconds=20.0, seed=200)
    train_clips = [c.decoder_arrays(c.sequence) for c in evaluation.load_eval_clips(train)]
    held = [c.decoder_arrays(c.sequence) for c in evaluation.load_eval_clips(eval_data)]
    from gesture_node.evaluate import sync_test
    results, classifiers = sync_test.sync_experiment(train_clips, held, windows=(32,),
                                                     steps=150)
    assert results[32]['pairs'] > 50 and results[32]['accuracy'] > 0.75
    # motion that ignores the audio: the classifier cannot call it in sync
    frozen = [dict(c, body=np.roll(c['body'], 90, 0), hands=np.roll(c['hands'], 90, 0))
              for c in held]
    acc, _ = sync_test.accuracy(classifiers[32], frozen)
    assert acc < results[32]['accuracy'] - 0.15


def test_sync_columns_in_the_table(tiny_model, eval_data, tmp_path):  # noqa: F811
    train = write_clips(tmp_path / 'train', 2, seconds=10.0, seed=300)
    report = evaluation.evaluate(tiny_model, eval_data, fgd_encoder=None, sync_train=train,
                                 sync_steps=5, progress=False)
    assert set(report['sync_test']['results']) == {'16', '32', '64'}
    for row in report['rows'].values():
        assert all(0.0 <= row[f'sync_{w}'] <= 1.0 for w in (16, 32, 64))
    assert 'sync64' in evaluation.format_table(report)


@pytest.mark.parametrize('argv, message', [
    (['{model}', '{empty}'], 'no .npz clips'),
    (['{model}', '{missing}'], 'no such dataset folder'),
    (['{missing}/m.onnx', '{data}'], 'no model at'),
    (['{data}'], 'needs MODEL and DATA'),
])
def test_bad_input_is_one_clear_error(tiny_model, eval_data, tmp_path,  # noqa: F811
                                      argv, message):
    (tmp_path / 'empty').mkdir()
    names = {'model': tiny_model, 'data': eval_data, 'empty': str(tmp_path / 'empty'),
             'missing': str(tmp_path / 'missing')}
    with pytest.raises(GestureError, match=message):
        evaluation.main(parse([a.format(**names) for a in argv]))


def test_model_card_mismatch_is_refused(tiny_model, eval_data, tmp_path):  # noqa: F811
    model = tmp_path / 'm.onnx'
    shutil.copy(tiny_model, model)
    with open(fgd.card_mod.card_path(tiny_model)) as f:
        card = json.load(f)
    card['frame_layout']['body_joints'] = card['frame_layout']['body_joints'][::-1]
    (tmp_path / 'm.json').write_text(json.dumps(card))
    with pytest.raises(GestureError, match='frame layout differs'):
        evaluation.evaluate(str(model), eval_data, fgd_encoder=None, progress=False)


def test_misaligned_clip_is_refused(tmp_path):
    clip = speech_like_clip(6.0, 0)
    clip.audio = clip.audio[:SR * 3]
    clips.save_clip(str(tmp_path / 'bad.npz'), clip)
    with pytest.raises(GestureError, match='not aligned'):
        evaluation.load_eval_clips(str(tmp_path))


def test_beat2_ground_truth_row(tiny_model, tmp_path):  # noqa: F811
    take = shared_file('beat2/2_scott_0_1_1.npz')
    from gesture_node.data.importers import beat2
    beat2.import_beat2(str(take), out_dir=str(tmp_path), split_last=0)
    report = evaluation.evaluate(tiny_model, str(tmp_path), fgd_encoder=None, progress=False)
    gt = report['rows']['ground truth']
    assert gt['bone_error_max'] < 1e-4                 # canonical bone lengths on import
    assert 0.15 < gt['jaw_r_loudness'] < 0.45          # known from the data: about 0.3
    assert gt['jaw_r_gt'] == pytest.approx(1.0)        # jaw-only track counts (conf_face 0)
    assert gt['face_l2'] is None                       # no face weights to compare
    assert 0.5 < gt['bc'] < 0.9 and report['frames'] > 900


@pytest.fixture(scope='module')
def face_only_data(tmp_path_factory):
    """Three 3 s clips (45 frames, shorter than a window) without tracked arms, as GRID gives."""
    folder = tmp_path_factory.mktemp('face_only')
    for i in range(3):
        clip = speech_like_clip(3.0, 400 + i)
        clip.confidence['confidence_body'][:] = 0.0
        clip.confidence['confidence_hands'][:] = 0.0
        clips.save_clip(str(folder / f'short_{i}.npz'), clip)
    return str(folder)


def test_several_datasets_get_one_table_each(tiny_model, eval_data, face_only_data,  # noqa: F811
                                             tmp_path, capsys):
    """Two DATA: two tables and reports; short clips evaluate; card entries per folder."""
    for suffix in ('.onnx', '.json'):
        shutil.copy(tiny_model[:-5] + suffix, tmp_path / f'm{suffix}')
    model, out = str(tmp_path / 'm.onnx'), tmp_path / 'report.json'
    evaluation.main(parse([model, eval_data, face_only_data, '--fgd-encoder', 'none', '--json',
                           str(out), '--record-in-card', 'test']))
    printed = capsys.readouterr().out
    labels = evaluation.dataset_labels([eval_data, face_only_data])
    assert printed.count('ground truth') == 2 and f'== {labels[1]}: {face_only_data}' in printed
    report = json.loads(out.read_text())
    first, second = report['datasets']
    assert report['model'] == model and first['data'] == eval_data
    assert second['frames'] == 3 * features.num_frames(3 * SR) and len(second['clips']) == 3
    assert any('3 clip(s) shorter than 64 frames' in n for n in second['notes'])
    with open(tmp_path / 'm.json') as f:
        recorded = json.load(f)['metrics']
    assert set(recorded) >= {f'test/{labels[0]}', f'test/{labels[1]}'}
    rows = second['rows']
    assert rows['tiny']['jaw_r_loudness'] is not None and rows['tiny']['l1div'] > 0
    assert rows['ground truth']['body_l1'] is None and rows['ground truth']['face_l2'] == 0.0
    for key in evaluation.BODY_FREE:       # the arms of these clips are not real motion
        assert rows['ground truth'][key] is None and rows['wrong audio'][key] is None
    assert rows['ground truth']['jaw_r_gt'] == pytest.approx(1.0)
    assert any('3 of 3 clip(s) without tracked arms' in n for n in second['notes'])
    assert first['rows']['ground truth']['l1div'] > 0.01    # tracked arms still count


def test_one_dataset_keeps_the_single_report_format(tiny_model, face_only_data,  # noqa: F811
                                                    tmp_path):
    out = tmp_path / 'one.json'
    evaluation.main(parse([tiny_model, face_only_data, '--fgd-encoder', 'none', '--json',
                           str(out)]))
    report = json.loads(out.read_text())
    assert 'datasets' not in report and report['data'] == face_only_data


def test_dataset_labels_are_folder_names_made_unique():
    assert evaluation.dataset_labels(['a/oliver', 'b/grid/']) == ['oliver', 'grid']
    assert evaluation.dataset_labels(['a/heldout', 'b/heldout']) == ['heldout-1', 'heldout-2']


def write_speech(folder, count, seconds=8.0, seed=200):
    """Write the audio of ``count`` speech-like clips as WAV files; return the folder."""
    os.makedirs(folder, exist_ok=True)
    for i in range(count):
        clip = speech_like_clip(seconds, seed + i)
        soundfile.write(os.path.join(folder, f'speech_{i}.wav'), clip.audio, SR)
    return str(folder)


def test_speech_table_scores_models_on_audio_without_motion(tiny_model, eval_data,  # noqa: F811
                                                            tmp_path, capsys):
    speech = write_speech(tmp_path / 'speech', 3)
    out = tmp_path / 'report.json'
    evaluation.main(parse([tiny_model, eval_data, '--speech', speech, '--fgd-encoder', 'none',
                           '--json', str(out)]))
    printed = capsys.readouterr().out
    assert '== real speech without motion' in printed and 'BC 95 % CI' in printed
    report = json.loads(out.read_text())['speech']
    assert report['files'] == ['speech_0', 'speech_1', 'speech_2']
    assert abs(report['seconds'] - 24.0) < 0.2
    rows = report['rows']
    assert list(rows) == ['tiny', evaluation.MEAN_POSE, speech_eval.TEACHER,
                          evaluation.WRONG_AUDIO]
    assert 'BC/shift 95 % CI' in printed
    still = rows[evaluation.MEAN_POSE]
    assert still['self_shift'] is None and still['self_shift_ci'] is None
    assert still['bc'] is None and still['motion_beats'] == 0 and still['arm_speed'] == 0.0
    wrong = rows[evaluation.WRONG_AUDIO]           # the eval clips' real, moving motion
    assert wrong['motion_beats'] > 10 and wrong['arm_speed'] > 0.05
    low, high = wrong['bc_ci']
    assert low <= wrong['bc'] <= high and high - low < 0.5
    low, high = wrong['self_shift_ci']
    assert low <= wrong['self_shift'] <= high
    teacher = rows[speech_eval.TEACHER]          # exact bone lengths by forward kinematics
    assert teacher['bone_frames_over_20'] == 0.0
    assert teacher['teacher_share'] is None and 'share 95 % CI' in printed
    for row in rows.values():                         # head and gesture space columns
        assert len(row['head_std']) == 3 and row['head_speed'] >= 0.0
    assert still['head_speed'] == 0.0 and max(still['head_std']) < 1e-6
    assert 'head°/s' in printed and 'front' in printed
    assert still['head_self_shift'] is None and 'head BC/shift' in printed   # a still head
    for row in rows.values():                         # a moving head has beats to score
        assert (row['head_self_shift'] is None) == (row['head_speed'] == 0.0)
    assert still['teacher_share'] is None          # no beats, no share
    if teacher['self_shift'] is None or teacher['self_shift'] <= 1.0:
        assert wrong['teacher_share'] is None      # no margin to share
    else:
        share = (wrong['self_shift'] - 1.0) / (teacher['self_shift'] - 1.0)
        assert wrong['teacher_share'] == pytest.approx(share)
        if wrong['teacher_share_ci'] is not None:
            low, high = wrong['teacher_share_ci']
            assert low <= wrong['teacher_share'] <= high
    assert still['rest_in_time'] == still['rest_reached'] == 1.0     # it never left rest
    for row in rows.values():
        assert 0.0 <= row['rest_in_time'] <= row['rest_reached'] <= 1.0


def test_each_speech_set_gets_its_own_table(tiny_model, eval_data, tmp_path,  # noqa: F811
                                            capsys):
    first = write_speech(tmp_path / 'read', 2)
    second = write_speech(tmp_path / 'talk', 1, seed=300)
    model = tmp_path / 'tiny.onnx'
    shutil.copyfile(tiny_model, model)
    shutil.copyfile(card_mod.card_path(tiny_model), card_mod.card_path(model))
    out = tmp_path / 'report.json'
    evaluation.main(parse([str(model), eval_data, '--speech', first, '--speech', second,
                           '--fgd-encoder', 'none', '--json', str(out),
                           '--record-in-card', 'test']))
    printed = capsys.readouterr().out
    assert '== real speech without motion: read' in printed
    assert '== real speech without motion: talk' in printed
    reports = json.loads(out.read_text())['speech']
    assert [r['files'] for r in reports] == [['speech_0', 'speech_1'], ['speech_0']]
    card, _ = card_mod.load_model_files(str(model))
    assert card['metrics']['test/speech/read']['files'] == ['speech_0', 'speech_1']
    assert card['metrics']['test/speech/talk']['seconds'] == reports[1]['seconds']


def test_speech_wrong_audio_motion_is_the_real_motion_cut_in_turn(eval_data):
    real = [c.sequence for c in evaluation.load_eval_clips(eval_data)]
    total = sum(len(s) for s in real)
    pieces = speech_eval.wrong_audio_motion(real, [50, total, 7])
    joined = np.concatenate([s.body for s in real])
    assert [len(p) for p in pieces] == [50, total, 7]
    np.testing.assert_array_equal(pieces[0].body, joined[:50])
    np.testing.assert_array_equal(pieces[1].body, joined[(50 + np.arange(total)) % total])


def test_speech_bad_paths_are_one_clear_error(tmp_path):
    with pytest.raises(GestureError, match='no such file'):
        speech_eval.speech_files([tmp_path / 'missing'])
    (tmp_path / 'empty').mkdir()
    with pytest.raises(GestureError, match='no audio files'):
        speech_eval.speech_files([tmp_path / 'empty'])


def test_margin_share_is_the_students_part_of_the_teachers_margin():
    rng = np.random.default_rng(1)
    shifted_t, shifted_s = rng.uniform(0.5, 0.7, 400), rng.uniform(0.5, 0.7, 300)
    teacher = (shifted_t * 1.2, shifted_t)            # ratio 1.2
    student = (shifted_s * 1.1, shifted_s)            # ratio 1.1: half the margin
    share, (low, high) = metrics.margin_share(student, teacher)
    assert share == pytest.approx(0.5)
    assert low < 0.5 < high and high - low < 0.3
    assert metrics.margin_share(teacher, teacher)[0] == pytest.approx(1.0)
    flat = (shifted_t, shifted_t)                     # a teacher at chance: no share
    assert metrics.margin_share(student, flat) == (None, None)
    assert metrics.margin_share((np.zeros(0), np.zeros(0)), teacher) == (None, None)


def test_head_motion_and_hand_space():
    from gesture_node import skeleton
    seq = skeleton.rest_sequence(60)
    angle = np.radians(10.0) * np.sin(np.arange(60) / 60 * 2 * np.pi)
    seq.head_rotation[:, 2] = angle                   # a turn of +-10 degrees, once a 4 s
    std, speed = metrics.head_motion(seq)
    assert std[2] == pytest.approx(np.degrees(angle.std()), rel=1e-3) and std[0] < 1e-6
    assert speed == pytest.approx(np.degrees(np.abs(np.diff(angle)).mean()) * 15, rel=1e-3)
    rest = metrics.hand_space(seq, np.ones(60, bool))
    assert rest['front'] == 0.0 and rest['height'][0] == 1.0     # rest: wrists below hips
    seq.body[:, frames.BODY['left_wrist'], 2] += 0.3             # one hand up in front
    up = metrics.hand_space(seq, np.ones(60, bool))
    assert up['front'] == 0.5 and abs(sum(up['lateral']) - 1.0) < 1e-9
    assert metrics.hand_space(seq, np.zeros(60, bool)) is None


def test_bootstrap_interval_holds_the_mean_and_narrows_with_data():
    rng = np.random.default_rng(0)
    small, large = rng.random(30), rng.random(3000)
    lo_s, hi_s = metrics.bootstrap_ci(small)
    lo_l, hi_l = metrics.bootstrap_ci(large)
    assert lo_s < small.mean() < hi_s and lo_l < large.mean() < hi_l
    assert (hi_l - lo_l) < 0.2 * (hi_s - lo_s)
    assert abs((hi_l - lo_l) - 2 * 1.96 * large.std() / np.sqrt(large.size)) < 0.005
    assert metrics.bootstrap_ci([]) is None
