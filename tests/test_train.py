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

"""Tests of gesture_node.train.trainer and gesture_node.model.baselines on tiny synthetic clips."""

import argparse
import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

torch = pytest.importorskip('torch', reason='torch (the training extra) is needed to train')

from gesture_node import frames  # noqa: E402
from gesture_node import skeleton  # noqa: E402
from gesture_node.audio import features  # noqa: E402
from gesture_node.audio import live_prosody  # noqa: E402
from gesture_node.data import clips  # noqa: E402
from gesture_node.data import dataset as dataset_mod  # noqa: E402
from gesture_node.errors import GestureError  # noqa: E402
from gesture_node.model import baselines  # noqa: E402
from gesture_node.model import export  # noqa: E402
from gesture_node.model import runtime  # noqa: E402
from gesture_node.model import unet  # noqa: E402
from gesture_node.train import batches  # noqa: E402
from gesture_node.train import checkpoints  # noqa: E402
from gesture_node.train import cli  # noqa: E402
from gesture_node.train import config as train_config  # noqa: E402
from gesture_node.train import finetune  # noqa: E402
from gesture_node.train import steps  # noqa: E402
from gesture_node.train import trainer  # noqa: E402
from model_fixtures import TINY_WIDTHS  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
RATE = features.SAMPLE_RATE
JAW = frames.FACE['jawOpen']


def toy_clip(path, n_frames, seed):
    """Write a clip whose jawOpen is the loudness envelope of its noise audio (learnable)."""
    rng = np.random.default_rng(seed)
    knots = rng.uniform(0, 1, n_frames // 8 + 2)
    envelope = np.interp(np.arange(n_frames) / 8, np.arange(len(knots)), knots)
    seq = skeleton.rest_sequence(n_frames)
    seq.face[:, JAW] = envelope
    seq.body += 0.005 * rng.standard_normal(seq.body.shape).astype(np.float32)
    seq.hands += 0.005 * rng.standard_normal(seq.hands.shape).astype(np.float32)
    n = int(round(n_frames * RATE / frames.FPS))
    amplitude = np.interp(np.arange(n) * frames.FPS / RATE, np.arange(n_frames), envelope)
    audio = (0.3 * amplitude * rng.standard_normal(n)).astype(np.float32)
    clip = clips.Clip(seq, audio, RATE, {}, {'subject': f's{seed % 2}', 'source': 'toy',
                                             'licence': 'CC0'})
    clips.save_clip(str(path), clip)
    return clip


@pytest.fixture(scope='module', autouse=True)
def one_thread():
    """Train on one torch thread: on a shared 2-core machine a second one only spins."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope='module')
def toy_data(tmp_path_factory):
    """Write a dataset folder of 8 toy clips of 160 frames (10.7 s) each; return its path."""
    folder = tmp_path_factory.mktemp('toy_data')
    for i in range(8):
        toy_clip(folder / f'clip{i}.npz', 160, i)
    return str(folder)


def tiny_config(folder, **overrides):
    """Write a fast config (tiny widths, batch 8) merged with ``overrides``; return its path."""
    cfg = {
        'model': {k: list(v) for k, v in TINY_WIDTHS.items()},
        'lstm': {'hidden': 16},
        'data': {'stride': 8, 'val': 0.2, 'test': 0.15},
        'optimizer': {'batch_size': 8},
        'iterations': 3, 'log_every': 1, 'validate_every': 2, 'checkpoint_every': 2,
    }
    for key, value in overrides.items():
        if isinstance(value, dict):
            cfg.setdefault(key, {}).update(value)
        else:
            cfg[key] = value
    path = pathlib.Path(folder) / 'config.test.yaml'
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def log_rows(run, split='train'):
    with open(os.path.join(run, 'log.csv'), newline='') as f:
        return [r for r in csv.DictReader(f) if r['split'] == split]


def parser_for(add):
    parser = argparse.ArgumentParser()
    add(parser)
    return parser


# -- config -----------------------------------------------------------------------------------

def test_default_yaml_is_the_builtin_default_and_baselines_select_their_method():
    with open(REPO / 'config' / 'train' / 'default.yaml') as f:
        assert yaml.safe_load(f) == train_config.DEFAULTS
    for method in baselines.METHODS:
        name = 'default' if method == 'paper' else method
        path = REPO / 'config' / 'train' / f'{name}.yaml'
        assert train_config.load_config(path)['method'] == method
    d = train_config.DEFAULTS
    assert (d['loss']['face'], d['loss']['body'], d['loss']['hands'],
            d['loss']['adversarial']) == (0.37, 600.0, 840.0, 5.0)
    assert d['optimizer']['lr'] == 5e-4 and d['optimizer']['batch_size'] == 25
    assert d['data']['window'] == 64


@pytest.mark.parametrize('text, message', [
    ('loss: {face_weight: 1.0}', "unknown config key 'loss.face_weight'"),
    ('iteratons: 10', "unknown config key 'iteratons'"),
    ('optimizer: {lr: -1}', 'optimizer.lr must be a number'),
    ('method: transformer', 'method must be one of paper, regression, lstm, velocity_gan'),
    ('loss: {units: mm}', 'loss.units must be physical or normalised'),
    ('model: {encoder_widths: [8, 8]}', 'encoder_widths must be 8 positive integers'),
    ('data: [1, 2]', 'data must be a mapping'),
    ('- 1', 'must be a YAML mapping'),
    ('a: [', 'not valid YAML'),
])
def test_bad_config_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(GestureError, match=message.replace('[', r'\[').replace('(', r'\(')):
        train_config.load_config(path)


# -- losses and data order --------------------------------------------------------------------

def test_losses_are_masked_means_in_physical_units():
    stats = {p: {'std': np.full(d, s, np.float32)} for p, d, s in
             (('face', 52, 0.5), ('body', 42, 0.1), ('hands', 126, 0.02))}
    scales = steps.loss_scales(stats, 'physical', 'cpu')
    g = torch.Generator().manual_seed(0)
    batch, outputs = {}, []
    for part, dim in (('face', 52), ('body', 42), ('hands', 126)):
        target = torch.randn(2, dim, 10, generator=g)
        mask = (torch.rand(2, dim, 10, generator=g) > 0.3).float()
        batch.update({part: target, f'{part}_mask': mask})
        # 1 std off where valid, wildly wrong where masked out: only the valid entries count
        outputs.append(target + mask * 1.0 + (1 - mask) * 1000.0)
    losses = steps.reconstruction_losses(outputs, batch, scales)
    assert float(losses['face']) == pytest.approx(0.5 ** 2)      # L2 in blendshape units
    assert float(losses['body']) == pytest.approx(0.1)           # L1 in metres
    assert float(losses['hands']) == pytest.approx(0.02)
    normalised = steps.reconstruction_losses(outputs, batch,
                                             steps.loss_scales(stats, 'normalised', 'cpu'))
    assert all(float(v) == pytest.approx(1.0) for v in normalised.values())
    weights = {'face': 0.37, 'body': 600.0, 'hands': 840.0}
    assert float(steps.weighted_total(losses, weights)) == pytest.approx(
        0.37 * 0.25 + 600 * 0.1 + 840 * 0.02)


def _arms(x_of_t):
    """(body, hands) tensors (1, C, T) at rest but for all arm/hand points at x = x_of_t (m)."""
    t = len(x_of_t)
    body, hands = torch.zeros(1, 42, t), torch.zeros(1, 126, t)
    body[0, [c for c in steps.ARM_CHANNELS if c % 3 == 0]] = torch.as_tensor(x_of_t).float()
    hands[0, 0::3] = torch.as_tensor(x_of_t).float()
    return body, hands


def test_speed_loss_charges_when_the_arms_move_not_where_to():
    from gesture_node.evaluate import metrics
    ones = {'body': torch.ones(1, 42, 1), 'hands': torch.ones(1, 126, 1)}   # scales: metres
    # constant velocity: the profile is the metric's arm speed (m/s)
    body, hands = _arms(np.linspace(0, 0.2, 16))
    profile = steps.arm_speed_profile(body, hands, ones)
    seq = frames.GestureSequence.from_decoder_vectors(
        np.zeros((16, 52), np.float32), body[0].numpy().T, hands[0].numpy().T)
    np.testing.assert_allclose(profile[0].numpy(), metrics.arm_speed(seq)[1:], rtol=1e-4)
    stroke = np.r_[np.zeros(8), np.linspace(0, 0.15, 5), np.full(11, 0.15)]
    late = np.r_[np.zeros(12), np.linspace(0, 0.15, 5), np.full(7, 0.15)]
    target_body, target_hands = _arms(stroke)
    batch = {'body': target_body, 'hands': target_hands,
             'body_mask': torch.ones(1, 42, 24), 'hands_mask': torch.ones(1, 126, 24)}
    mirrored = _arms(-stroke)                     # same timing, the other way: no charge
    assert float(steps.speed_loss(*mirrored, batch, ones)) < 1e-3
    assert float(steps.reconstruction_losses(
        (torch.zeros(1, 52, 24),) + mirrored, dict(batch, face=torch.zeros(1, 52, 24),
                                                   face_mask=torch.ones(1, 52, 24)),
        dict(ones, face=torch.ones(1, 52, 1)))['hands']) > 0.05
    # 0.27 s late: 0.5625 m/s off on the 8 of 23 steps where one of the two strokes moves
    off = float(steps.speed_loss(*_arms(late), batch, ones))
    assert off == pytest.approx(0.5625 * 8 / 23, rel=1e-3)
    batch['hands_mask'][..., :] = 0               # a lost hand: no step counts, no NaN
    assert float(steps.speed_loss(*_arms(late), batch, ones)) == 0.0


def test_motion_loss_charges_how_much_the_arms_move_not_when():
    ones = {'body': torch.ones(1, 42, 1), 'hands': torch.ones(1, 126, 1)}
    stroke = np.r_[np.zeros(8), np.linspace(0, 0.15, 5), np.full(11, 0.15)]
    late = np.r_[np.zeros(12), np.linspace(0, 0.15, 5), np.full(7, 0.15)]
    target_body, target_hands = _arms(stroke)
    batch = {'body': target_body, 'hands': target_hands,
             'body_mask': torch.ones(1, 42, 24), 'hands_mask': torch.ones(1, 126, 24)}
    assert float(steps.motion_loss(*_arms(late), batch, ones)) < 1e-6       # late: no charge
    assert float(steps.speed_loss(*_arms(late), batch, ones)) > 0.1
    # half the stroke: 0.15 m in 23 steps of 1/15 s against 0.075 m
    half = float(steps.motion_loss(*_arms(stroke / 2), batch, ones))
    assert half == pytest.approx(0.075 * 15 / 23, rel=1e-3)
    batch['hands_mask'][..., :] = 0               # a lost hand: no step counts, no NaN
    assert float(steps.motion_loss(*_arms(late), batch, ones)) == 0.0


def _head(angle_of_t, axis=2):
    """Return a (1, 42, T) body tensor, zero but for the head rotation about one axis (rad)."""
    body = torch.zeros(1, 42, len(angle_of_t))
    body[0, steps.HEAD_CHANNELS[axis]] = torch.as_tensor(angle_of_t).float()
    return body


def test_head_terms_charge_when_and_how_far_the_head_turns_not_which_way():
    from gesture_node.evaluate import metrics
    ones = {'body': torch.ones(1, 42, 1), 'hands': torch.ones(1, 126, 1)}   # scales: radians
    # a steady turn of 0.2 rad in 15 steps: 0.2 rad/s; the metric's speed is in degrees/s
    turn = np.linspace(0, 0.2, 16)
    seq = frames.GestureSequence.from_decoder_vectors(
        np.zeros((16, 52), np.float32), _head(turn)[0].numpy().T, np.zeros((16, 126), np.float32))
    profile = steps.head_speed_profile(_head(turn), ones)[0].numpy()
    np.testing.assert_allclose(profile, 0.2, rtol=1e-3)
    assert float(profile.mean()) == pytest.approx(np.radians(metrics.head_motion(seq)[1]),
                                                  rel=1e-3)
    nod = np.r_[np.zeros(8), np.linspace(0, 0.1, 5), np.full(11, 0.1)]
    late = np.r_[np.zeros(12), np.linspace(0, 0.1, 5), np.full(7, 0.1)]
    batch = {'body': _head(nod), 'body_mask': torch.ones(1, 42, 24)}
    mirrored = _head(-nod)                        # the same nod the other way: no charge
    assert float(steps.head_speed_loss(mirrored, batch, ones)) < 1e-4
    assert float(steps.head_spread_loss(mirrored, batch, ones)) < 1e-6
    assert float(steps.head_spread_loss(_head(-nod, axis=0), batch, ones)) > 0.01
    # 0.27 s late: 0.375 rad/s off on the 8 of 23 steps where one of the two nods moves
    assert float(steps.head_speed_loss(_head(late), batch, ones)) == pytest.approx(
        0.375 * 8 / 23, rel=1e-3)
    still = float(steps.head_spread_loss(_head(np.zeros(24)), batch, ones))
    assert still == pytest.approx(float(np.std(nod)) / 3, rel=1e-3)     # one axis of three
    batch['body_mask'][:, steps.HEAD_CHANNELS] = 0    # no head target: no charge, no NaN
    assert float(steps.head_speed_loss(_head(late), batch, ones)) == 0.0
    assert float(steps.head_spread_loss(_head(late), batch, ones)) == 0.0


def test_the_speed_and_motion_terms_train_and_are_logged(toy_data, tmp_path):
    run = str(tmp_path / 'run')
    result = trainer.train(toy_data, run, progress=False,
                           config=tiny_config(tmp_path, loss={'speed': 100.0, 'motion': 50.0,
                                                              'head_speed': 20.0,
                                                              'head_spread': 50.0}))
    for term in ('speed', 'motion', 'head_speed', 'head_spread'):
        assert np.isfinite(result['losses'][term]) and term in result['val']
        assert all(r[term] != '' for r in log_rows(run)) and log_rows(run, 'val')[0][term]
    with open(REPO / 'config' / 'train' / 'speed.yaml') as f:
        assert yaml.safe_load(f) == {'loss': {'speed': 100.0}}


def test_batch_order_is_a_seeded_permutation_per_epoch():
    n, b = 23, 5                                  # 4 batches per epoch, 3 windows left out
    epoch0 = np.concatenate([batches.batch_indices(n, b, 7, i) for i in range(4)])
    epoch1 = np.concatenate([batches.batch_indices(n, b, 7, i) for i in range(4, 8)])
    assert len(set(epoch0)) == 20 and len(set(epoch1)) == 20
    assert not np.array_equal(epoch0, epoch1)
    np.testing.assert_array_equal(batches.batch_indices(n, b, 7, 5), epoch1[5:10])
    assert not np.array_equal(batches.batch_indices(n, b, 8, 0), epoch0[:5])
    assert len(batches.batch_indices(3, 25, 0, 0)) == 3    # fewer windows than a batch


# -- training ---------------------------------------------------------------------------------

def test_training_learns_a_toy_mapping_and_the_export_reproduces_it(toy_data, tmp_path):
    run = str(tmp_path / 'run')
    config = tiny_config(tmp_path, method='regression', iterations=60, validate_every=30,
                         checkpoint_every=30, optimizer={'lr': 3e-3})
    result = trainer.train(toy_data, run, config=config, progress=False)
    face = [float(r['face']) for r in log_rows(run)]
    assert len(face) == 60
    assert np.mean(face[-5:]) < 0.5 * np.mean(face[:5])
    model_path = str(tmp_path / 'toy.onnx')
    card = cli.export_run(run, model_path)
    assert card['training']['method'] == 'regression'
    assert card['training']['iterations'] == 60
    assert card['training']['clips'] == 8
    fresh = toy_clip(tmp_path / 'fresh.npz', 300, 99)
    model = runtime.GestureModel.load(model_path)
    predicted = model.generate(features.mfcc(fresh.audio)).face[:, JAW]
    truth = fresh.sequence.face[:len(predicted), JAW]
    assert np.corrcoef(predicted, truth)[0, 1] > 0.5
    assert np.abs(predicted - truth).mean() < 0.8 * np.abs(truth - truth.mean()).mean()
    assert result['best_val'] < float('inf')


@pytest.mark.parametrize('method', baselines.METHODS)
def test_every_method_trains_three_iterations_and_exports(toy_data, tmp_path, method):
    run = str(tmp_path / 'run')
    result = trainer.train(toy_data, run, config=tiny_config(tmp_path, method=method),
                           progress=False)
    assert result['iteration'] == 3 and not result['interrupted']
    gan = method in ('paper', 'velocity_gan')
    assert ('adversarial' in result['losses']) == gan
    assert all(np.isfinite(v) for v in result['losses'].values())
    for name in ('config.yaml', 'stats.json', 'split.json', 'log.csv', 'checkpoints/last.pt',
                 'checkpoints/best.pt'):
        assert os.path.isfile(os.path.join(run, name)), name
    with open(os.path.join(run, 'config.yaml')) as f:
        assert yaml.safe_load(f)['method'] == method
    assert [int(r['iteration']) for r in log_rows(run)] == [1, 2, 3]
    assert [int(r['iteration']) for r in log_rows(run, 'val')] == [2, 3]

    model_path = str(tmp_path / f'{method}.onnx')
    args = parser_for(cli.add_export_arguments).parse_args([run, '-o', model_path])
    cli.export_main(args)
    model = runtime.GestureModel.load(model_path)
    assert model.card['training']['method'] == method
    state = checkpoints.load_checkpoint(os.path.join(run, 'checkpoints', 'best.pt'))
    cfg = state['config']
    generator, _ = baselines.build_models(method, train_config.model_config(cfg),
                                          train_config.lstm_config(cfg))
    generator.load_state_dict(state['generator'])
    generator.eval()
    stats = batches.stats_from_json(state['stats'])
    x = np.random.default_rng(1).standard_normal((45, 28)).astype(np.float32)
    with torch.no_grad():
        want = [o[0].numpy().T for o in generator(torch.from_numpy(x.T[None].copy()))]
    got = model.run_normalized(x)
    for part, a, b in zip(batches.PARTS, got, want):
        physical = b * stats[part]['std'] + stats[part]['mean']
        if part == 'face':
            physical = np.clip(physical, 0, 1)
        np.testing.assert_allclose(a, physical, atol=1e-4 * max(1.0, np.abs(physical).max()))


def test_resume_is_exact(toy_data, tmp_path):
    config = tiny_config(tmp_path, method='paper', iterations=6, checkpoint_every=3,
                         validate_every=100)
    straight = trainer.train(toy_data, str(tmp_path / 'a'), config=config, progress=False)
    run = str(tmp_path / 'b')
    first = trainer.train(toy_data, run, config=config, iterations=3, progress=False)
    assert first['iteration'] == 3
    last = os.path.join(run, 'checkpoints', 'last.pt')   # as written before loss.speed existed
    state = checkpoints.load_checkpoint(last)
    del state['config']['loss']['speed']
    checkpoints.save_checkpoint(last, state)
    resumed = trainer.train(toy_data, run, resume=True, iterations=6, progress=False)
    assert resumed['iteration'] == 6
    assert resumed['losses'] == straight['losses']
    a = checkpoints.load_checkpoint(tmp_path / 'a' / 'checkpoints' / 'last.pt')
    b = checkpoints.load_checkpoint(tmp_path / 'b' / 'checkpoints' / 'last.pt')
    for key in ('generator', 'discriminator'):
        for name, tensor in a[key].items():
            assert torch.equal(tensor, b[key][name]), f'{key}.{name}'
    assert [int(r['iteration']) for r in log_rows(run)] == [1, 2, 3, 4, 5, 6]
    with pytest.raises(GestureError, match='already holds a training run'):
        trainer.train(toy_data, run, config=config, progress=False)
    with pytest.raises(GestureError, match='drop --config'):
        trainer.train(toy_data, run, config=config, resume=True, progress=False)


def test_sigint_writes_a_checkpoint_and_resume_continues(toy_data, tmp_path):
    run = str(tmp_path / 'run')
    config = tiny_config(tmp_path, method='paper', iterations=100000, checkpoint_every=100000,
                         validate_every=100000)
    driver = ('import argparse, sys\n'
              'from gesture_node.train import cli\n'
              'parser = argparse.ArgumentParser()\n'
              'cli.add_arguments(parser)\n'
              'try:\n'
              '    cli.main(parser.parse_args(sys.argv[1:]))\n'
              'except KeyboardInterrupt:\n'
              '    sys.exit(130)\n')
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, '-c', driver, toy_data, '-o', run, '--config', config,
                             '--threads', '1'],
                            cwd=str(REPO), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if os.path.isfile(os.path.join(run, 'log.csv')) and len(log_rows(run)) >= 3:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert 'interrupted at iteration' in stderr and '--resume' in stderr
    state = checkpoints.load_checkpoint(os.path.join(run, 'checkpoints', 'last.pt'))
    stopped = state['iteration']
    assert stopped >= 3 and max(int(r['iteration']) for r in log_rows(run)) == stopped
    result = trainer.train(toy_data, run, resume=True, iterations=stopped + 2, progress=False)
    assert result['iteration'] == stopped + 2
    assert [int(r['iteration']) for r in log_rows(run)] == list(range(1, stopped + 3))


def test_fine_tuning_from_an_exported_model_and_from_a_run(toy_data, tmp_path):
    base = str(tmp_path / 'base')
    trainer.train(toy_data, base, config=tiny_config(tmp_path, method='paper'), progress=False)
    model_path = str(tmp_path / 'base.onnx')
    cli.export_run(base, model_path)

    # unfold_batchnorm: the rebuilt generator computes exactly what the ONNX model does
    generator = export.load_generator_from_onnx(model_path)
    x = torch.randn(6, 28, 64)
    with torch.no_grad():
        folded = generator(x)
    finetune.unfold_batchnorm(generator, [x])
    generator.eval()
    with torch.no_grad():
        unfolded = generator(x)
        generator.train()
        batch_mode = generator(x)     # train mode on the calibration batch: its own stats
    for a, b, c in zip(folded, unfolded, batch_mode):
        torch.testing.assert_close(b, a, atol=1e-4, rtol=1e-4)
        torch.testing.assert_close(c, a, atol=1e-3, rtol=1e-3)

    for init in (model_path, base):
        run = str(tmp_path / f'tuned_{os.path.basename(init)}')
        result = trainer.train(toy_data, run, config=tiny_config(tmp_path, method='regression'),
                               init_model=init, progress=False)
        assert result['iteration'] == 3 and np.isfinite(result['losses']['total'])
        base_stats = batches.stats_from_json(checkpoints.load_checkpoint(
            os.path.join(base, 'checkpoints', 'last.pt'))['stats'])
        tuned_stats = batches.stats_from_json(checkpoints.load_checkpoint(
            os.path.join(run, 'checkpoints', 'last.pt'))['stats'])
        np.testing.assert_allclose(tuned_stats['body']['std'],
                                   np.maximum(base_stats['body']['std'], 1e-4), rtol=1e-6)
    with pytest.raises(GestureError, match='cannot start an lstm run'):
        trainer.train(toy_data, str(tmp_path / 'x'), init_model=model_path,
                      config=tiny_config(tmp_path, method='lstm'), progress=False)


def test_export_says_when_its_init_model_had_a_head_boost(toy_data, tmp_path, capsys):
    """A fine-tune starts from the network, not the card: export names what it left behind."""
    from gesture_node.evaluate import head_boost_fit
    base = str(tmp_path / 'base')
    trainer.train(toy_data, base, config=tiny_config(tmp_path, method='regression'),
                  progress=False)
    boosted = str(tmp_path / 'boosted.onnx')
    cli.export_run(base, boosted)
    head_boost_fit.boost_head(boosted, boosted, {'gain': [1.0, 1.0, 1.0]})
    run = str(tmp_path / 'tuned')
    trainer.train(toy_data, run, config=tiny_config(tmp_path, method='regression'),
                  init_model=boosted, progress=False)
    for init, out in ((boosted, 'tuned.onnx'), (None, 'plain.onnx')):
        args = argparse.Namespace(run=run if init else base, output=str(tmp_path / out),
                                  checkpoint='last', name=None, smoothing_sigma=None,
                                  smoothing_note=None)
        capsys.readouterr()
        cli.export_main(args)
        err = capsys.readouterr().err
        assert ('has a head boost and this model has none yet' in err) == bool(init)
        assert runtime.GestureModel.load(args.output).head_boost is None


def test_live_model_distilled_from_an_offline_model(toy_data, tmp_path):
    """model.lookahead + data.teacher_model: the live recipe (config/train/live.yaml), tiny."""
    base = str(tmp_path / 'base')
    trainer.train(toy_data, base, config=tiny_config(tmp_path, method='paper'), progress=False)
    teacher_path = str(tmp_path / 'teacher.onnx')
    cli.export_run(base, teacher_path)
    teacher = runtime.GestureModel.load(teacher_path)
    # the teacher's offline output on a clip's audio replaces the clip's motion
    cfg = train_config.load_config(tiny_config(tmp_path, data={'teacher_model': teacher_path}))
    train_data, _, info, _ = batches.prepare_data([toy_data], cfg)
    assert info['teacher_model'] == teacher_path
    first = train_data.clips[0]
    clip = clips.load_clip(first.path)
    speech = clip.audio     # the toy clips are 16 kHz already
    want = teacher.generate(teacher.features(speech)).decoder_vectors()
    for name, array in zip(('face', 'body', 'hands'), want):
        np.testing.assert_allclose(first.arrays[name], array[:first.length], atol=1e-6)
    assert all(np.all(c == 1.0) for c in first.confidence.values())

    live_cfg = tiny_config(tmp_path, method='paper', model={'lookahead': 2},
                           data={'teacher_model': teacher_path})
    run = str(tmp_path / 'live')
    result = trainer.train(toy_data, run, config=live_cfg, init_model=teacher_path,
                           progress=False)
    assert result['iteration'] == 3
    card = cli.export_run(run, str(tmp_path / 'live.onnx'))
    assert card['lookahead'] == 2 and card['features']['deltas'] == 'backward'
    assert card['model_config']['lookahead'] == 2
    assert card['training']['teacher_model'] == teacher_path
    assert card['training']['data_config']['teacher_model'] == teacher_path
    live = runtime.GestureModel.load(str(tmp_path / 'live.onnx'))
    assert live.live and live.generate(live.features(speech)).body.shape[0] == len(want[0])
    resumed = trainer.train(toy_data, run, resume=True, iterations=4, progress=False)
    assert resumed['iteration'] == 4
    with pytest.raises(GestureError, match="data.teacher_model 'no-such.onnx': no such model"):
        batches.prepare_data([toy_data], train_config.load_config(
            tiny_config(tmp_path, data={'teacher_model': 'no-such.onnx'})))


def test_prosody_model_fine_tuned_from_an_mfcc_model(toy_data, tmp_path):
    """model.prosody: the 28-column model is widened with zero weights, then trained on 32."""
    base = str(tmp_path / 'base')
    trainer.train(toy_data, base, config=tiny_config(tmp_path, method='paper'), progress=False)
    mfcc_path = str(tmp_path / 'mfcc.onnx')
    cli.export_run(base, mfcc_path)
    generator = export.load_generator_from_onnx(mfcc_path).eval()
    wide = unet.with_prosody(generator).eval()
    x = torch.randn(2, 28, 64)
    with torch.no_grad():
        for a, b in zip(generator(x), wide(torch.cat([x, torch.randn(2, 4, 64)], dim=1))):
            torch.testing.assert_close(b, a, atol=1e-4, rtol=1e-4)
    with pytest.raises(GestureError, match='already reads the prosody'):
        unet.with_prosody(wide)

    for init in (mfcc_path, base):
        run = str(tmp_path / f'prosody_{os.path.basename(init)}')
        result = trainer.train(toy_data, run, init_model=init, progress=False,
                               config=tiny_config(tmp_path, method='regression',
                                                  model={'prosody': True}))
        assert result['iteration'] == 3 and np.isfinite(result['losses']['total'])
        stats = batches.stats_from_json(checkpoints.load_checkpoint(
            os.path.join(run, 'checkpoints', 'last.pt'))['stats'])
        assert stats['mfcc']['mean'].shape == (32,)
        card = cli.export_run(run, str(tmp_path / 'prosody.onnx'))
        assert card['features']['feature_dim'] == 32 and card['model_config']['prosody']
        model = runtime.GestureModel.load(str(tmp_path / 'prosody.onnx'))
        speech = clips.load_clip(clips.clip_paths(toy_data)[0]).audio
        assert model.generate(model.features(speech)).body.shape[0] > 0
    with open(REPO / 'config' / 'train' / 'prosody.yaml') as f:     # the bundled recipe
        assert yaml.safe_load(f) == {'method': 'regression', 'model': {'prosody': True},
                                     'loss': {'speed': 100.0}}
    # a model that reads them keeps them, whatever the config says
    trainer.train(toy_data, str(tmp_path / 'again'), init_model=str(tmp_path / 'prosody.onnx'),
                  config=tiny_config(tmp_path, method='regression'), progress=False)
    again = cli.export_run(str(tmp_path / 'again'), str(tmp_path / 'again.onnx'))
    assert again['model_config']['prosody'] and again['features']['feature_dim'] == 32
    # made live, it reads the live prosody channels (they wait for no future audio)
    trainer.train(toy_data, str(tmp_path / 'live'), init_model=str(tmp_path / 'again.onnx'),
                  config=tiny_config(tmp_path, model={'lookahead': 2}), progress=False)
    live = cli.export_run(str(tmp_path / 'live'), str(tmp_path / 'live.onnx'))
    assert live['lookahead'] == 2 and live['features']['deltas'] == 'backward'
    assert live['features']['prosody'] == live_prosody.config()
    model = runtime.GestureModel.load(str(tmp_path / 'live.onnx'))
    assert model.front_end.live_prosody and model.input_dim == 32


def test_channel_mean_fine_tune_exports_it_and_keeps_it(toy_data, tmp_path):
    """model.channel_mean: the rows trained on are the ones the exported card's runtime makes."""
    base = str(tmp_path / 'base')
    trainer.train(toy_data, base, progress=False,
                  config=tiny_config(tmp_path, method='regression', model={'prosody': True}))
    plain = cli.export_run(base, str(tmp_path / 'plain.onnx'))
    assert 'channel_mean' not in plain['input_normalization']
    run = str(tmp_path / 'moved')
    cfg = tiny_config(tmp_path, method='regression', model={'prosody': True, 'channel_mean': True})
    trainer.train(toy_data, run, init_model=str(tmp_path / 'plain.onnx'), config=cfg,
                  progress=False)
    card = cli.export_run(run, str(tmp_path / 'moved.onnx'))
    entry = card['input_normalization']['channel_mean']
    assert card['model_config']['channel_mean'] and entry['speech_column'] == 31
    assert batches.feature_name(yaml.safe_load(open(cfg)) | {'method': 'regression'}) == \
        'mfcc_prosody+channel_mean'
    model = runtime.GestureModel.load(str(tmp_path / 'moved.onnx'))
    speech = clips.load_clip(clips.clip_paths(toy_data)[0]).audio
    rows = model.features(speech)
    moved = dataset_mod.FEATURES['mfcc_prosody+channel_mean'](speech)
    np.testing.assert_allclose(model.input_normalizer.apply(rows),
                               (moved - model.input_normalizer.mean) / model.input_normalizer.std,
                               atol=1e-4)
    # fine-tuned again with a config that does not name it, the model keeps it
    trainer.train(toy_data, str(tmp_path / 'again'), init_model=str(tmp_path / 'moved.onnx'),
                  config=tiny_config(tmp_path, method='regression'), progress=False)
    again = cli.export_run(str(tmp_path / 'again'), str(tmp_path / 'again.onnx'))
    assert again['model_config']['channel_mean'] and 'channel_mean' in again['input_normalization']


# -- bad input --------------------------------------------------------------------------------

def test_empty_folder_short_clips_and_nan_targets_are_clear_errors(tmp_path):
    config = tiny_config(tmp_path)
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(GestureError, match='no .npz clips'):
        trainer.train(str(empty), str(tmp_path / 'r1'), config=config, progress=False)
    short = tmp_path / 'short'
    short.mkdir()
    for i in range(3):
        toy_clip(short / f'c{i}.npz', 40, i)
    with pytest.raises(GestureError, match='shorter than a training window'):
        trainer.train(str(short), str(tmp_path / 'r2'), config=config, progress=False)
    broken = tmp_path / 'nan'
    broken.mkdir()
    for i in range(8):
        toy_clip(broken / f'c{i}.npz', 160, i)
    with np.load(broken / 'c2.npz') as z:
        arrays = dict(z)
    arrays['hands'][17, 1, 3, 2] = np.nan
    np.savez(broken / 'c2.npz', **arrays)
    with pytest.raises(GestureError, match=r'c2.npz: hands has NaN or inf values \(first at '
                                           r'frame 17\)'):
        trainer.train(str(broken), str(tmp_path / 'r3'), config=config, progress=False)


def test_corrupt_checkpoint_and_missing_cuda_are_clear_errors(toy_data, tmp_path):
    run = tmp_path / 'run'
    trainer.train(toy_data, str(run), config=tiny_config(tmp_path), progress=False)
    last = run / 'checkpoints' / 'last.pt'
    data = last.read_bytes()
    last.write_bytes(data[:len(data) // 2])
    with pytest.raises(GestureError, match='last.pt: corrupt or unreadable checkpoint'):
        trainer.train(toy_data, str(run), resume=True, progress=False)
    with pytest.raises(GestureError, match='last.pt: corrupt or unreadable checkpoint'):
        cli.export_run(str(run), str(tmp_path / 'm.onnx'), checkpoint='last')
    torch.save({'weights': torch.zeros(3)}, last)
    with pytest.raises(GestureError, match='not a gesture_node training checkpoint'):
        cli.export_run(str(run), str(tmp_path / 'm.onnx'), checkpoint='last')
    with pytest.raises(GestureError, match='no such run folder'):
        cli.export_run(str(tmp_path / 'nowhere'), str(tmp_path / 'm.onnx'))
    if not torch.cuda.is_available():
        args = parser_for(cli.add_arguments).parse_args(
            [toy_data, '-o', str(tmp_path / 'gpu'), '--device', 'cuda'])
        with pytest.raises(GestureError, match='--device cuda: CUDA is not available'):
            cli.main(args)
