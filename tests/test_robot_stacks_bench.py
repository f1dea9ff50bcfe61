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

"""The robot-stacks bench: the SwayRollRT re-implementation and the section's figures."""

import numpy as np
import pytest

from gesture_node.bench import robot_stacks
from gesture_node.bench import sway_roll_reimpl as sway


def test_sway_is_still_in_silence_and_within_its_amplitudes_in_speech():
    rng = np.random.default_rng(0)
    silence = np.zeros(16000, np.float32)
    loud = (0.3 * rng.standard_normal(3 * 16000)).astype(np.float32)      # about -10 dBFS
    times, angles = sway.sway(np.concatenate([silence, loud, silence, silence]))
    assert np.diff(times) == pytest.approx(0.05)                         # one output per hop
    quiet = angles[times <= 1.0]
    assert np.abs(quiet).max() == 0.0
    speaking = angles[(times > 1.5) & (times < 4.0)]
    limit = np.radians([2.25, 4.5, 7.5]) * sway.MASTER                  # roll, pitch, yaw
    assert np.all(np.abs(speaking) <= limit + 1e-9)
    assert np.abs(speaking).max(axis=0) == pytest.approx(limit, rel=0.15)
    assert np.abs(angles[times > 5.0]).max() < 1e-3                      # released in silence


def test_section_figures_on_a_sentence(tmp_path):
    from gesture_node.audio import io
    from gesture_node.audio.tts import speak
    path = tmp_path / 'sentence.wav'
    io.write_wav(path, np.concatenate([speak('Hello! I turn my head and I wave my hands when I '
                                             'talk to you about robots.'),
                                       np.zeros(16000, np.float32)]), 16000)
    result = robot_stacks.bench_keys(speech=[str(path)])
    if result.get('robot_stacks_reason'):
        pytest.skip(result['robot_stacks_reason'])
    assert result['reachy_limit_violations'] == 0
    assert result['reachy_head_range_ratio'] >= 0.8
    assert result['swayroll_reimpl_head_self_shift'] is not None
    assert result['swayroll_reimpl_speed_speech_dps'] > result['reachy_speed_speech_dps']
    # head_gain 2 doubles the head's motion (where the limits leave room: a sentence's few deg)
    doubled = np.array(result['reachy_head_gain2_head_std_deg'])
    assert np.all(doubled >= 1.5 * np.array(result['reachy_head_std_deg']))
    assert '| the same, head_gain 2 |' in robot_stacks.format_table(result)
    if result.get('nao_reason') is None:
        assert result['nao_lag_median_ms'] <= 100.0
