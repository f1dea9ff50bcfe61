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
The microphone node on a real (virtual) sound card: a private PulseAudio null sink.

Speech is played into the sink with paplay while the node records its monitor through
PortAudio's ALSA 'pulse' device; a sink that is unloaded mid-run is a microphone that
vanishes.

A null sink renders in blocks of its maximum latency (2 s) until a client asks for less, and it
only takes the request when the current block ends: a node whose stream starts on a fresh sink
waits 1.5-1.9 s for its first audio, whatever its latency setting (measured with 20 ms, 40 ms,
100 ms and 'high'; opening the stream earlier only moves the wait), while a sound card delivers
in its own short periods. Suspending and resuming the sink once the node's stream is open
(``restart_clock``) restarts its clock with the stream's latency, as a card's would be: the
node, unchanged, then has audio in 0.2-0.3 s.
"""

import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
import yaml

from audio_helpers import best_alignment, private_pulseaudio, speech_wav
from gesture_node.audio import features
from gesture_node.audio.front_end import FrontEnd
from gesture_node.audio.io import load_audio
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import messages
from gesture_node.ros import run
from gesture_node.ros.nodes import microphone
from gesture_node.ros.nodes.microphone import MicrophoneNode
from robot_node_helpers import Collector, DEEP_SENSOR_QOS, DiagnosticsCollector, overrides
from robot_node_helpers import probe_node, spinning, values, wait_until

REPO = pathlib.Path(__file__).resolve().parents[1]
STATUS = 'microphone: capture'
OK, ERROR = b'\x00', b'\x02'


@pytest.fixture(scope='module')
def pulse():
    """Run a private PulseAudio daemon for this module."""
    with private_pulseaudio() as daemon:
        yield daemon


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    """Path of a short speech WAV."""
    return speech_wav(tmp_path_factory.mktemp('speech'))


def restart_clock(pulse, sink):
    """Suspend and resume ``sink``: it renders at the open streams' latency from now on."""
    pulse.pactl('suspend-sink', sink, '1')
    pulse.pactl('suspend-sink', sink, '0')


def level_of(diagnostics):
    """Return the level of the latest status, or None."""
    status = diagnostics.last_status()
    return None if status is None else status.level


def rows_and_stamps(msgs):
    """Concatenate audio/mfcc messages: (rows, per-row stamps)."""
    rows, stamps = [], []
    for msg in msgs:
        r, t = messages.image_to_mfcc(msg)
        rows.append(r)
        stamps.append(t + np.arange(len(r)) / 15.0)
    return np.concatenate(rows), np.concatenate(stamps)


def test_published_mfcc_matches_the_played_speech(ros_context, pulse, speech, monkeypatch):
    """Speech played into the card comes out as its MFCC, at 15 Hz, stamped on the ROS clock."""
    sink = 'gtest_mic'
    pulse.load_sink(sink)
    monkeypatch.setenv('PULSE_SOURCE', f'{sink}.monitor')
    probe = probe_node(ros_context)
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    diagnostics = DiagnosticsCollector(probe, STATUS)
    created = time.monotonic()
    node = MicrophoneNode(context=ros_context,
                          parameter_overrides=overrides(device='pulse', sample_rate=48000))
    restart_clock(pulse, sink)
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: node.capture.state == 'running', 10), node.capture.stats()
        started = time.monotonic() - created
        time.sleep(1.5)                       # past the first second's t0 refinement
        played_at = node.get_clock().now().nanoseconds * 1e-9
        player = pulse.play(speech, sink)
        assert player.wait(timeout=20) == 0
        time.sleep(1.0)
        received = list(mfcc.messages)
        assert wait_until(lambda: diagnostics.last_status() is not None, 3)
        status = diagnostics.last_status()
    rows, stamps = rows_and_stamps([m for _, m in received])
    arrivals = np.array([t for t, _ in received])
    # rate: rows per second of arrival, over the whole run (generous: a loaded machine delivers
    # in bursts; the stamps below are exact)
    rate = (len(rows) - 1) / (arrivals[-1] - arrivals[0])
    assert rate == pytest.approx(15.0, rel=0.2)
    late = stamps > stamps[0] + 1.5
    steps = np.diff(stamps[late])
    assert np.all(np.abs(steps - 1 / 15) < 0.002), steps
    reference = load_audio(speech)[0]
    # deltas 'auto' (the default): those of the bundled live model, backward
    assert node.capture.mfcc.deltas == runtime.resolve_deltas('auto') == 'backward'
    # features 'auto': what the bundled live model reads, the MFCC and the live prosody channels
    assert rows.shape[1] == runtime.resolve_live_front_end('auto', 'auto').dim == 32
    assert rows[:, features.FEATURE_DIM].sum() > 5           # syllables counted
    r, lag, shift, per_column = best_alignment(rows[:, :features.FEATURE_DIM], reference,
                                               deltas='backward')
    assert r > 0.9, np.round(per_column, 2)
    # stamps are on the ROS clock: the speech starts shortly after paplay was started
    offset = stamps[lag] + shift / 16000.0 - played_at
    assert -0.5 < offset < 1.0          # paplay's start-up and the sink's buffering vary
    print(f'microphone: capturing {started:.2f} s after the node was made; {len(rows)} rows at '
          f'{rate:.2f} Hz, mean r {r:.3f}, speech stamped {offset * 1000:.0f} ms after paplay '
          'started')
    assert status.level == OK and status.hardware_id == 'pulse'
    kv = values(status)
    assert kv['state'] == 'running' and int(kv['overruns']) >= 0   # > 0 only under heavy load
    assert float(kv['frame_rate_hz']) == pytest.approx(15.0, rel=0.2)


def test_vanished_microphone_is_reported_and_recovered(ros_context, pulse, monkeypatch):
    """Unload the source mid-run: ERROR on /diagnostics, retries, recovery when it is back."""
    pulse.unload_all_sinks()      # nothing PulseAudio could move the stream to
    sink = 'gtest_vanish'
    module = pulse.load_sink(sink)
    monkeypatch.setenv('PULSE_SOURCE', f'{sink}.monitor')
    probe = probe_node(ros_context)
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    diagnostics = DiagnosticsCollector(probe, STATUS)
    node = MicrophoneNode(context=ros_context, parameter_overrides=overrides(
        device='pulse', stall_s=0.5, reconnect_s=0.5, reconnect_max_s=1.0))
    restart_clock(pulse, sink)
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: node.capture.state == 'running', 10), node.capture.stats()
        assert wait_until(lambda: len(mfcc.messages) > 5, 3)
        pulse.unload(module)
        lost_at = time.monotonic()
        assert wait_until(lambda: level_of(diagnostics) == ERROR, 6)
        detected = time.monotonic() - lost_at
        status = diagnostics.last_status()
        assert status.message.startswith('device lost')
        assert wait_until(lambda: 'cannot open' in node.capture.last_error, 5)
        module = pulse.load_sink(sink)
        back_at = time.monotonic()
        assert wait_until(lambda: node.capture.state == 'running', 15), node.capture.stats()
        recovered = time.monotonic() - back_at
        assert wait_until(lambda: len(mfcc.since(time.monotonic() - 0.3)) > 0, 3)
        assert wait_until(lambda: level_of(diagnostics) == OK, 3)
        assert node.capture.reconnects >= 1
    print(f'microphone: loss detected after {detected:.2f} s, running again '
          f'{recovered:.2f} s after the source came back')


def test_unknown_device_keeps_the_node_up_with_an_error(ros_context):
    """A device that does not exist: ERROR with the reason, the node stays up and retries."""
    node = MicrophoneNode(context=ros_context,
                          parameter_overrides=overrides(device='no-such-microphone-xyz'))
    try:
        assert node.capture.state == 'lost'
        assert "no input device 'no-such-microphone-xyz'" in node.capture.last_error
        node._report()
        assert node.diagnostics.level == 2 and 'device lost' in node.diagnostics.message
    finally:
        node.destroy_node()


def test_an_error_in_the_capture_thread_ends_the_node_as_a_callback_error_would(ros_context):
    """The capture thread hands its error to the executor's watchdog; destroy joins it."""
    node = MicrophoneNode(context=ros_context,
                          parameter_overrides=overrides(device='no-such-microphone-xyz'))
    try:
        def broken():
            raise RuntimeError('the resampler broke')
        node.capture.poll = broken
        assert wait_until(lambda: not node._worker.is_alive(), 5.0)
        with pytest.raises(RuntimeError, match='the resampler broke'):
            node._check_worker()
    finally:
        node.destroy_node()
    node = MicrophoneNode(context=ros_context,
                          parameter_overrides=overrides(device='no-such-microphone-xyz'))
    node._check_worker()                              # a healthy thread: nothing to raise
    node.destroy_node()
    assert not node._worker.is_alive()


def test_parameters_are_validated(ros_context):
    """Bad start values raise GestureError; live changes are checked and applied."""
    with pytest.raises(GestureError, match='sample_rate'):
        MicrophoneNode(context=ros_context, parameter_overrides=overrides(sample_rate=100))
    node = MicrophoneNode(context=ros_context,
                          parameter_overrides=overrides(device='no-such-microphone-xyz'))
    try:
        ok, too_loud, fixed = node.set_parameters([
            Parameter('vad_threshold_db', value=-30.0), Parameter('gain_db', value=100.0),
            Parameter('sample_rate', value=16000)])
        assert ok.successful and node.capture.vad.threshold_db == -30.0
        assert not too_loud.successful and 'gain_db' in too_loud.reason
        assert not fixed.successful
        assert node.set_parameters([Parameter('agc', value=True)])[0].successful
        assert node.capture.agc is not None
    finally:
        node.destroy_node()
    with pytest.raises(GestureError, match='deltas must be one of auto, centered, backward'):
        MicrophoneNode(context=ros_context, parameter_overrides=overrides(deltas='forward'))
    node = MicrophoneNode(context=ros_context, parameter_overrides=overrides(
        device='no-such-microphone-xyz', deltas='centered'))
    try:
        assert node.capture.mfcc.deltas == 'centered'
        assert node.capture.mfcc.latency_samples == 3158
    finally:
        node.destroy_node()
    node = MicrophoneNode(context=ros_context, parameter_overrides=overrides(
        device='no-such-microphone-xyz', deltas='backward', features='mfcc+prosody'))
    try:      # a live model that reads the live prosody channels: 32 columns, no extra wait
        assert node.capture.mfcc.front_end == FrontEnd('backward', prosody=True)
        assert node.capture.mfcc.latency_samples == 1024
    finally:
        node.destroy_node()
    with pytest.raises(GestureError, match='needs deltas backward'):
        MicrophoneNode(context=ros_context, parameter_overrides=overrides(
            deltas='centered', features='mfcc+prosody'))


def test_main_exits_nonzero_with_one_line():
    """Bad parameters on the command line: one error line on stderr, exit status 1."""
    proc = subprocess.run(
        [sys.executable, '-m', 'gesture_node.ros.nodes.microphone', '--ros-args',
         '-p', 'sample_rate:=100'], capture_output=True, text=True, timeout=60,
        cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 1
    errors = [line for line in proc.stderr.splitlines() if 'error' in line]
    assert len(errors) == 1 and 'sample_rate' in errors[0], proc.stderr
    assert 'Traceback' not in proc.stderr


def test_params_file_holds_the_defaults():
    """config/microphone.yaml is a ROS 2 params file with exactly the declared defaults."""
    loaded = yaml.safe_load((REPO / 'config' / 'microphone.yaml').read_text())
    params = run.node_parameters(loaded, 'microphone')
    assert params == {p.name: p.default for p in microphone.PARAMS}
