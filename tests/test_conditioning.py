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
Style and energy as inputs (issue #28): the conditioning channels, from the network to the CLI.

A tiny conditioned model (random weights) stands in for a trained one: what is checked is the
plumbing - the channels reach the network, a change takes effect at the next network run, the
card lists the styles, bad input is one line - not what a trained model does with them (the
model card reports that).
"""

import json

import numpy as np
import pytest

from gesture_node.cli import main as cli_main
from gesture_node.data import dataset
from gesture_node.data.synth import motion
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.stream import streamer
from model_fixtures import make_model, tiny_config, tiny_model  # noqa: F401

STYLES = ('calm', 'energetic', 'left_handed', 'right_handed')


@pytest.fixture(scope='module')
def conditioned(tmp_path_factory):
    """Return the path of a tiny model with the 4 style channels and the energy channel."""
    return make_model(tmp_path_factory.mktemp('cond'), 'cond',
                      tiny_config(styles=STYLES, energy=True), seed=3)


def _rows(model, n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, model.input_dim)).astype(np.float32)
    return (x * model.input_normalizer.std + model.input_normalizer.mean).astype(np.float32)


def test_the_card_lists_the_styles_and_the_energy(conditioned):
    card, _ = card_mod.load_model_files(conditioned)
    assert card['model_config']['styles'] == list(STYLES) and card['model_config']['energy']
    entry = card['conditioning']
    assert entry['styles'] == list(STYLES) and entry['default_style'] == 'right_handed'
    assert entry['energy_range'] == list(motion.ENERGY_RANGE) == list(card_mod.ENERGY_RANGE)
    assert entry['default_energy'] == motion.DEFAULT_ENERGY == card_mod.DEFAULT_ENERGY
    assert 'stroke amplitude' in entry['energy']
    assert len(card['input_normalization']['mean']) == 28 + 5
    model = runtime.GestureModel.load(conditioned)
    assert model.input_dim == 28                    # callers feed audio features only
    assert (model.style, model.energy) == ('right_handed', 1.0)


def test_style_and_energy_reach_the_network(conditioned):
    model = runtime.GestureModel.load(conditioned)
    rows = _rows(model, 90)
    base = model.generate(rows).body
    outputs = {}
    for style in STYLES:
        model.set_condition(style=style)
        outputs[style] = model.generate(rows).body
    model.set_condition(style='right_handed', energy=0.0)
    low = model.generate(rows).body
    model.set_condition(energy=1.0)
    np.testing.assert_allclose(model.generate(rows).body, base, atol=1e-6)
    np.testing.assert_allclose(outputs['right_handed'], base, atol=1e-6)
    assert np.abs(outputs['calm'] - outputs['energetic']).max() > 1e-4
    assert np.abs(low - base).max() > 1e-4
    model.set_condition(style='')                   # '' = the card's default
    assert model.style == 'right_handed'


def test_a_change_takes_effect_at_the_next_network_run(conditioned):
    model = runtime.GestureModel.load(conditioned)
    rows = _rows(model, 120, seed=1)
    gen = streamer.StreamingGenerator(model, 2, 'none')     # one run per pushed row
    before = [gen.push(rows[i:i + 1]) for i in range(60)]
    model.set_condition(style='calm', energy=2.0)
    after = [gen.push(rows[i:i + 1]) for i in range(60, 120)]
    assert sum(len(p) for p in before) == 58               # 2 frames of lookahead
    model.set_condition(style='right_handed', energy=1.0)
    reference = streamer.StreamingGenerator(model, 2, 'none')
    same = [reference.push(rows[i:i + 1]) for i in range(120)]
    first_after = after[0]
    assert first_after.start == 58
    np.testing.assert_allclose(np.concatenate([p.body for p in before]),
                               np.concatenate([p.body for p in same[:60]]), atol=1e-6)
    assert np.abs(first_after.body - same[60].body).max() > 1e-5   # the very next frame


@pytest.mark.parametrize('style, energy, message', [
    ('sad', None, "unknown style 'sad': cond performs calm, energetic, left_handed, "
                  'right_handed'),
    (None, 2.5, r'energy 2.5 is out of range: cond takes 0 to 2 \(1 = its default\)'),
    (None, -0.1, 'out of range'),
])
def test_bad_style_or_energy_is_one_line(conditioned, style, energy, message):
    model = runtime.GestureModel.load(conditioned)
    with pytest.raises(GestureError, match=message):
        model.set_condition(style=style, energy=energy)
    assert (model.style, model.energy) == ('right_handed', 1.0)      # unchanged


def test_a_model_without_the_inputs_says_so(tiny_model):  # noqa: F811
    model = runtime.GestureModel.load(tiny_model)
    assert not model.conditioned and model.style is None and model.energy is None
    with pytest.raises(GestureError, match='has no style input'):
        model.set_condition(style='calm')
    with pytest.raises(GestureError, match='has no energy input'):
        model.set_condition(energy=1.5)
    model.set_condition()                              # nothing asked: fine


def test_generate_takes_style_and_energy(conditioned, tiny_model, tmp_path,  # noqa: F811
                                         capsys):
    import soundfile
    wav = tmp_path / 'speech.wav'
    t = np.arange(16000 * 3) / 16000
    soundfile.write(wav, 0.3 * np.sin(2 * np.pi * 180 * t) * (np.sin(2 * np.pi * 2 * t) > 0),
                    16000)
    out = {}
    for style in ('calm', 'energetic'):
        path = tmp_path / f'{style}.npz'
        assert cli_main(['generate', str(wav), '-o', str(path), '--model', str(conditioned),
                         '--style', style, '--energy', '1.5']) == 0
        out[style] = np.load(path)['body']
    assert np.abs(out['calm'] - out['energetic']).max() > 1e-4
    capsys.readouterr()
    for args, message in ((['--style', 'sad'], "unknown style 'sad': cond performs calm, "),
                          (['--energy', '3'], 'energy 3.0 is out of range: cond takes 0 to 2')):
        assert cli_main(['generate', str(wav), '-o', str(tmp_path / 'x.npz'), '--model',
                         str(conditioned)] + args) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert cli_main(['generate', str(wav), '-o', str(tmp_path / 'x.npz'), '--model',
                     str(tiny_model), '--style', 'calm']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'has no style input' in err[0]


def test_training_windows_carry_the_clips_style_and_energy():
    meta = {'style': 'calm', 'energy': 0.4}
    cols = dataset.conditioning_columns(meta, STYLES, True, n_frames=3)
    np.testing.assert_allclose(cols, [[1, 0, 0, 0, 0.4]] * 3)
    old = dataset.conditioning_columns({'style': 'narrator'}, STYLES, True)   # no energy
    np.testing.assert_array_equal(old, [[0, 0, 0, 0, 1.0]])


def test_widening_for_conditioning_keeps_what_the_network_computed():
    torch = pytest.importorskip('torch')
    from gesture_node.model import unet
    torch.manual_seed(0)
    plain = unet.Generator(tiny_config(prosody=True)).eval()
    wide = unet.with_conditioning(plain, STYLES, True).eval()
    assert wide.config.in_dim == 32 + 5 and wide.config.conditioning_dim == 5
    x = torch.randn(2, 32, 40)
    cond = torch.randn(2, 5, 1).expand(2, 5, 40)
    with torch.no_grad():
        a = plain(x)
        b = wide(torch.cat([x, cond], dim=1))
    for p, q in zip(a, b):
        torch.testing.assert_close(p, q)
    with pytest.raises(GestureError, match='already conditioned'):
        unet.with_conditioning(wide, STYLES, True)
    with pytest.raises(GestureError, match='styles must be distinct'):
        unet.ModelConfig(styles=('calm', 'calm'))
    config = unet.ModelConfig.from_dict(json.loads(json.dumps(wide.config.to_dict())))
    assert config == wide.config


def test_a_conditioned_model_fine_tuned_from_a_prosody_model(tmp_path):
    """model.styles / model.energy: widened with zero weights, trained on the clips' meta."""
    pytest.importorskip('torch')
    import yaml
    from gesture_node import frames, skeleton
    from gesture_node.data import clips
    from gesture_node.train import checkpoints, cli, trainer
    from model_fixtures import TINY_WIDTHS
    data = tmp_path / 'data'
    data.mkdir()
    rng = np.random.default_rng(0)
    for i in range(8):
        seq = skeleton.rest_sequence(160)
        seq.body += 0.005 * rng.standard_normal(seq.body.shape).astype(np.float32)
        audio = (0.1 * rng.standard_normal(160 * 16000 // frames.FPS)).astype(np.float32)
        clips.save_clip(str(data / f'c{i}.npz'), clips.Clip(seq, audio, 16000, {}, {
            'subject': 'toy', 'source': 'toy', 'licence': 'CC0', 'style': STYLES[i % 4],
            'energy': 0.25 * i}))
    cfg = {'model': {k: list(v) for k, v in TINY_WIDTHS.items()},
           'data': {'stride': 8, 'val': 0.2, 'test': 0.15}, 'optimizer': {'batch_size': 8},
           'iterations': 2, 'log_every': 1, 'validate_every': 2, 'checkpoint_every': 2,
           'method': 'regression'}
    plain_cfg = tmp_path / 'plain.yaml'
    plain_cfg.write_text(yaml.safe_dump({**cfg, 'model': {**cfg['model'], 'prosody': True}}))
    trainer.train(str(data), str(tmp_path / 'base'), config=str(plain_cfg), progress=False)
    base = str(tmp_path / 'base.onnx')
    cli.export_run(str(tmp_path / 'base'), base)
    wide_cfg = tmp_path / 'wide.yaml'
    wide_model = {**cfg['model'], 'prosody': True, 'styles': list(STYLES), 'energy': True}
    wide_cfg.write_text(yaml.safe_dump({**cfg, 'model': wide_model}))
    for init in (base, str(tmp_path / 'base')):
        run = tmp_path / f'wide_{len(init)}'
        result = trainer.train(str(data), str(run), config=str(wide_cfg), init_model=init,
                               progress=False)
        assert np.isfinite(result['losses']['total'])
        stats = checkpoints.load_checkpoint(str(run / 'checkpoints' / 'last.pt'))['stats']
        assert len(stats['mfcc']['mean']) == 32 + 5
        card = cli.export_run(str(run), str(tmp_path / 'wide.onnx'), smoothing_sigma=1.0,
                              smoothing_note='chosen on validation')
        assert card['conditioning']['styles'] == list(STYLES)
        assert card['smoothing'] == {'sigma': 1.0, 'note': 'chosen on validation'}
        model = runtime.GestureModel.load(str(tmp_path / 'wide.onnx'))
        assert model.conditioned and model.smoothing_sigma == 1.0
        model.set_condition(style='calm', energy=0.5)
        assert len(model.generate(model.features(audio))) == 160
    # a conditioned model stays conditioned, whatever the config says
    trainer.train(str(data), str(tmp_path / 'again'), config=str(plain_cfg),
                  init_model=str(tmp_path / 'wide.onnx'), progress=False)
    again = cli.export_run(str(tmp_path / 'again'), str(tmp_path / 'again.onnx'))
    assert again['model_config']['styles'] == list(STYLES) and again['model_config']['energy']


def test_the_bench_runs_torch_and_onnxruntime_on_a_conditioned_model(conditioned):
    """The bench compares the two engines on the same input, conditioning channels too."""
    pytest.importorskip('torch')
    from gesture_node.bench import inference
    from gesture_node.model import export
    generator = export.load_generator_from_onnx(conditioned).eval()
    result, model, _ = inference.bench_generators(conditioned, generator, 2.0)
    assert model.network_input(np.zeros((3, model.input_dim), np.float32)).shape == (
        3, model.input_dim + len(STYLES) + 1)
    assert result['generator_realtime_factor'] > 0 and result['onnxruntime_over_torch'] > 0
