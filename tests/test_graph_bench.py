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
The ROS 2 graph benchmark: frame accounting, CPU time, and one short run of both graphs.

The run is the quick benchmark shortened to 8 s per graph: the live graph on a private
PulseAudio daemon (its keys are None with a reason where PulseAudio is missing) and the
scheduled graph, each a ``gesture run`` subprocess measured over loopback DDS.
"""

import json
import os
import pathlib
import time

import numpy as np
import pytest
import yaml

from conftest import shared_file
from gesture_node import frames
from gesture_node.bench import ros_graph
from gesture_node.errors import GestureError
from gesture_node.ros import run

SECONDS = 8.0
REPO = pathlib.Path(__file__).resolve().parents[1]


def grid(n, start=100.0, skip=()):
    return [start + k / frames.FPS for k in range(n) if k not in skip]


def test_frame_accounting_counts_missing_frames_on_any_topic():
    assert ros_graph.frame_accounting({'a': grid(30), 'b': grid(30)}) == (30, 30)
    assert ros_graph.frame_accounting({'a': grid(30, skip=(5, 6)), 'b': grid(30)}) == (30, 28)
    assert ros_graph.frame_accounting({'a': grid(30, skip=(5,)),
                                       'b': grid(30, skip=(5, 9))}) == (30, 28)
    # a topic that matched later (discovery) or stopped earlier: only the common span counts
    assert ros_graph.frame_accounting({'a': grid(30), 'b': grid(30)[4:-3]}) == (23, 23)
    # a frame that came twice counts once; stamps a few samples off the grid still match
    jitter = np.array(grid(30)) + np.tile([0.0, 2e-4, -3e-4], 10)
    assert ros_graph.frame_accounting({'a': grid(30) + grid(30)[:3], 'b': jitter}) == (30, 30)
    assert ros_graph.frame_accounting({'a': grid(30), 'b': []}) == (0, 0)


def test_process_cpu_seconds_follows_this_process():
    before = ros_graph.process_cpu_seconds(os.getpid())
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:
        pass
    assert ros_graph.process_cpu_seconds(os.getpid()) - before >= 0.2
    with pytest.raises(GestureError, match='cannot read the CPU time'):
        ros_graph.process_cpu_seconds(2 ** 31 - 1)


def test_live_keys_are_none_with_a_reason_without_pulseaudio(tmp_path, monkeypatch):
    monkeypatch.setenv('PATH', str(tmp_path))     # no pulseaudio, pactl, paplay
    result = ros_graph._live(None, {}, 'model.onnx', tmp_path / 'speech.wav', 1.0, tmp_path)
    assert 'PulseAudio is not available' in result['live_reason']
    assert set(result) == set(ros_graph.LIVE_KEYS) | {'live_reason'}
    assert all(result[k] is None for k in ros_graph.LIVE_KEYS)


def test_bad_seconds():
    with pytest.raises(GestureError, match='seconds must be > 0'):
        ros_graph.run_graph_bench(seconds=0)


@pytest.fixture(scope='module')
def result():
    try:
        speech = shared_file('speech/lj/LJ001-0174.wav')
    except pytest.skip.Exception:
        speech = None       # espeak-ng, else a speech-like signal
    return ros_graph.run_graph_bench(quick=True, speech=speech, seconds=SECONDS)


def test_quick_run_returns_flat_json_with_every_key(result):
    assert json.loads(json.dumps(result)) == result
    assert not any(isinstance(v, (dict, list)) for v in result.values())
    for key in (*ros_graph.TARGETS, *ros_graph.LIVE_KEYS, 'live_reason',
                'scheduled_lead_ms_min', 'scheduled_lead_ms_p50', 'scheduled_frames_expected',
                'scheduled_dropped_frames', 'frames_expected', 'graph_bench_model'):
        assert key in result, key
    assert result['graph_bench_quick'] is True
    assert isinstance(result['dropped_frames'], int) and isinstance(result['frames_expected'], int)


def test_scheduled_frames_come_ahead_of_their_stamps(result):
    # The player sends the MFCC lead_s ahead, the gesture node needs scheduled_lookahead_ms of
    # it: a frame cannot leave earlier than lead_s - that before its stamp (its input is not
    # there yet). How much later it leaves, late frames and the 200 ms target depend on the load of
    # the machine: benchmark figures (ros_graph.TARGETS), not asserted here.
    lead_s = run.node_parameters(yaml.safe_load((REPO / 'config' / 'bench.yaml').read_text()),
                                 'audio_player')['lead_s']
    earliest_ms = lead_s * 1e3 - result['scheduled_lookahead_ms']
    assert result['scheduled_lead_ms_min'] <= result['scheduled_lead_ms_p50'] <= (
        earliest_ms + 50.0)
    assert result['scheduled_late_frames'] >= 0
    assert result['scheduled_frames_measured'] > 0
    assert result['scheduled_frames_expected'] > 0
    assert 0 <= result['scheduled_dropped_frames'] <= result['scheduled_frames_expected']
    assert 0.0 < result['cpu_percent_audio_player_plus_gesture'] < 100.0 * os.cpu_count()


def test_live_latency_is_the_lookahead_plus_transport(result):
    if result['live_reason'] is not None:
        assert all(result[k] is None for k in ros_graph.LIVE_KEYS)
        return
    parts = (result['live_lookahead_network_ms'] + result['live_smoothing_delay_ms']
             + result['live_mfcc_window_ms'])
    assert result['live_lookahead_ms'] == pytest.approx(parts, abs=0.2)
    assert result['live_smoothing_delay_ms'] == 0.0          # causal smoothing in live mode
    # The latency itself is a benchmark figure: capture stamps of the virtual sound card run
    # ahead of real time by a varying amount under load, so not even "after the lookahead" holds.
    assert np.isfinite(result['live_latency_ms_p50'])
    assert result['live_latency_ms_p50'] <= result['live_latency_ms_p95'] <= (
        result['live_latency_ms_max'])
    assert result['live_latency_beyond_lookahead_ms_p95'] == pytest.approx(
        result['live_latency_ms_p95'] - result['live_lookahead_ms'], abs=0.2)
    assert result['live_frames_expected'] > 0
    assert 0.0 < result['cpu_percent_microphone_plus_gesture'] < 100.0 * os.cpu_count()
    assert result['dropped_frames'] == (result['live_dropped_frames']
                                        + result['scheduled_dropped_frames'])
    assert result['frames_expected'] == (result['live_frames_expected']
                                         + result['scheduled_frames_expected'])
