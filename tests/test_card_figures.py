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

"""tools/card_figures.py: the style / energy and live-fidelity figures land in the cards."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest

from gesture_node.audio import io
from gesture_node.audio.tts import speak
from model_fixtures import make_model, tiny_config

REPO = pathlib.Path(__file__).resolve().parents[1]
STYLES = ('calm', 'energetic', 'left_handed', 'right_handed')


def _tool():
    path = REPO / 'tools' / 'card_figures.py'
    spec = importlib.util.spec_from_file_location('card_figures', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    """Return a folder with one spoken sentence (espeak-ng) and a second of silence."""
    folder = tmp_path_factory.mktemp('speech')
    audio = io.normalize_loudness(speak('I move my hands when I talk, and then I rest.'), 16000)
    io.write_wav(folder / 'one.wav', np.concatenate([audio, np.zeros(16000, np.float32)]), 16000)
    return folder


def test_styles_are_stored_in_the_card_per_set_style_and_energy(tmp_path, speech):
    tool = _tool()
    model = make_model(tmp_path, 'cond', tiny_config(styles=STYLES, energy=True), seed=4)
    assert tool.main(['styles', model, f'read={speech}', '--describe', 'one sentence']) == 0
    entry = json.loads(pathlib.Path(model).with_suffix('.json').read_text())['metrics']['styles']
    assert entry['speech'] == 'one sentence'
    assert sorted(entry['styles']['read']) == sorted(STYLES)
    assert list(entry['energy']['read']) == ['0.0', '0.5', '1.0', '1.5', '2.0']
    row = entry['styles']['read']['calm']
    assert 0.0 <= row['right_share'] <= 1.0 and -1.0 <= row['lr_speed_r'] <= 1.0
    assert row['arm_speed'] > 0 and len(row['head_std']) == 3


def test_a_model_without_style_inputs_is_refused(tmp_path, speech):
    with pytest.raises(SystemExit, match='no style inputs'):
        _tool().main(['styles', make_model(tmp_path, 'plain'), f'read={speech}'])
    with pytest.raises(SystemExit, match='NAME=FOLDER'):
        _tool().main(['styles', make_model(tmp_path, 'plain2'), str(speech)])


def test_live_fidelity_of_a_model_against_itself_is_stored(tmp_path, speech):
    model = make_model(tmp_path, 'm', seed=5)
    assert _tool().main(['live', model, model, str(speech)]) == 0
    entry = json.loads(pathlib.Path(model).with_suffix('.json').read_text())[
        'metrics']['live_fidelity/validation']
    assert set(entry['relative_percent']) == {'self_shift', 'jaw_r_loudness', 'arm_speed'}
    assert entry['default_exact']['arm_speed'] > 0 and str(speech) in entry['speech']


def test_a_bench_curve_is_stored_with_only_the_rows_the_card_shows(tmp_path):
    model = make_model(tmp_path, 'live_m', seed=6)
    rows = [{'model': 'default', 'lookahead_ms': 'exact', 'self_shift': 1.1},
            {'model': 'default', 'lookahead_ms': 133.3, 'self_shift': 1.05},
            {'model': 'live', 'lookahead_ms': 133.3, 'self_shift': 1.07},
            {'model': 'live', 'lookahead_ms': 0.0, 'note': 'below its lookahead'}]
    bench = tmp_path / 'curve.json'
    bench.write_text(json.dumps({'lookahead_curve': {'speech_seconds': 30.0, 'block_ms': 20.0,
                                                     'rows': rows}}))
    assert _tool().main(['curve', model, f'grid={bench}']) == 0
    entry = json.loads(pathlib.Path(model).with_suffix('.json').read_text())[
        'metrics']['lookahead_curve/grid']
    assert entry['rows'] == [rows[0], rows[2]] and entry['speech_seconds'] == 30.0
    with pytest.raises(SystemExit, match='NAME=BENCH.json'):
        _tool().main(['curve', model, str(bench)])
    bench.write_text(json.dumps({'rows': rows[1:2]}))
    with pytest.raises(SystemExit, match='no default-exact or live rows'):
        _tool().main(['curve', model, f'grid={bench}'])
