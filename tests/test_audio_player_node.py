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
The audio_player node over real DDS: files and bags replayed as MFCC, on schedule.

Bags are written by the tests from a speech WAV (both storages, both message types, and an
mp3-coded one) and must replay into the WAV's own MFCC frames. Timing is measured on the
node clock: how far ahead of its stamp each block arrives, the pace at rate 2, /clock.
"""

import os
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import Bool
import yaml

from audio_helpers import best_alignment, private_pulseaudio, speech_wav
from conftest import rclpy_context
from gesture_node.audio import bags
from gesture_node.audio import features
from gesture_node.audio import front_end
from gesture_node.audio.capture import LiveCapture
from gesture_node.audio.io import load_audio
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import messages
from gesture_node.ros import run
from gesture_node.ros.nodes import audio_player
from gesture_node.ros.nodes.audio_player import AudioPlayerNode
from robot_node_helpers import DEEP_SENSOR_QOS, DiagnosticsCollector, overrides
from robot_node_helpers import probe_node, spinning, values, wait_until

REPO = pathlib.Path(__file__).resolve().parents[1]
DONE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    """(path, offline rows the player computes by default: the bundled model's front end)."""
    path = speech_wav(tmp_path_factory.mktemp('speech'))
    return path, runtime.resolve_scheduled_front_end('auto').compute(load_audio(path)[0])


class Listener:
    """audio/mfcc, audio/done and /clock, each message with the node clock at arrival."""

    def __init__(self, node):
        self.node = node
        self.mfcc, self.done, self.clock = [], [], []
        self._lock = threading.Lock()
        node.create_subscription(Image, 'audio/mfcc', self._keep(self.mfcc),
                                 DEEP_SENSOR_QOS)
        node.create_subscription(Bool, 'audio/done', self._keep(self.done), DONE_QOS)
        node.create_subscription(Clock, '/clock', self._keep(self.clock), 100)

    def _keep(self, into):
        def callback(msg):
            with self._lock:
                into.append((self.node.get_clock().now().nanoseconds * 1e-9, msg))
        return callback

    def finished(self):
        """Return True once audio/done said True."""
        with self._lock:
            return any(m.data for _, m in self.done)

    def blocks(self):
        """Return [(arrival, rows, first-row stamp)] of audio/mfcc so far."""
        with self._lock:
            return [(at, *messages.image_to_mfcc(m)) for at, m in self.mfcc]

    def rows(self):
        """Return all rows received, in order."""
        return np.concatenate([rows for _, rows, _ in self.blocks()])


def play(context, timeout=20.0, until=None, **params):
    """Run an audio_player with ``params`` until done (or ``until()``); return listener, node."""
    params.setdefault('start_delay_s', 1.0)
    probe = probe_node(context)
    listener = Listener(probe)
    diagnostics = DiagnosticsCollector(probe, 'audio_player: playback')
    node = AudioPlayerNode(context=context, parameter_overrides=overrides(**params))
    with spinning(context, node, probe):
        done = wait_until(until or listener.finished, timeout)
        time.sleep(0.2)
        wait_until(lambda: diagnostics.last_status() is not None, 2.0)
    assert done, f'player did not finish: {len(listener.mfcc)} blocks'
    return listener, node, diagnostics.last_status()


@pytest.fixture(scope='module')
def speech_bags(speech, tmp_path_factory):
    """Bags of the speech WAV: {name: path} for every storage x type, and an mp3 one."""
    path, _ = speech
    import soundfile
    audio, rate = soundfile.read(path, dtype='float32')
    folder = tmp_path_factory.mktemp('bags')
    made = {}
    for storage in bags.STORAGES:
        for msgtype in bags.AUDIO_TYPES:
            name = f'{storage}-{msgtype.rsplit("/", 1)[-1]}'
            bags.write_audio_bag(folder / name, audio, rate, storage=storage, msgtype=msgtype)
            made[name] = folder / name
    bags.write_audio_bag(folder / 'mp3', audio, rate, coding='mp3')
    made['mp3'] = folder / 'mp3'
    bags.write_audio_bag(folder / 'gap', audio, rate, chunk=1024, drop_chunks=(12, 13))
    made['gap'] = folder / 'gap'
    return made


@pytest.mark.parametrize('source', ['file', 'mcap-AudioData', 'mcap-AudioDataStamped',
                                    'sqlite3-AudioData', 'sqlite3-AudioDataStamped'])
def test_file_and_wave_bags_replay_into_the_wav_frames(ros_context, speech, speech_bags,
                                                       source):
    """Every wave bag made from the WAV publishes the WAV's MFCC frames (to 1e-5)."""
    path, reference = speech
    where = {'file': str(path)} if source == 'file' else {'bag': str(speech_bags[source])}
    listener, node, status = play(ros_context, rate=4.0, **where)
    rows = listener.rows()
    assert rows.shape == reference.shape
    assert np.max(np.abs(rows - reference)) <= 1e-5
    assert status.level == b'\x00' and values(status)['finished'] == 'true'


@pytest.mark.parametrize('choice', ['mfcc', 'mfcc+prosody'])
def test_features_are_the_rows_the_model_reads(ros_context, speech, choice):
    """``features``: the 28 MFCC columns, or with the prosody channels the front end's 32."""
    path, _ = speech
    listener, _, _ = play(ros_context, rate=4.0, file=str(path), features=choice)
    rows = listener.rows()
    reference = front_end.FrontEnd(prosody=choice == 'mfcc+prosody').compute(
        load_audio(path)[0])
    assert rows.shape == reference.shape == (len(reference), 28 + 4 * (choice != 'mfcc'))
    assert np.max(np.abs(rows - reference)) <= 1e-5


def test_mp3_bag_replays_into_nearly_the_same_frames(ros_context, speech, speech_bags):
    """An mp3-coded bag: the same frames up to the codec (aligned, high correlation)."""
    _, reference = speech
    listener, node, _ = play(ros_context, rate=4.0, bag=str(speech_bags['mp3']))
    rows = listener.rows()
    assert abs(len(rows) - len(reference)) <= 1
    n = min(len(rows), len(reference))
    r = [np.corrcoef(rows[:n, j], reference[:n, j])[0, 1] for j in range(28)]
    print(f'mp3 bag: per-coefficient r min {min(r):.3f} mean {np.mean(r):.3f}')
    assert np.mean(r) > 0.95 and min(r) > 0.8


def test_bag_with_a_gap_is_reported_and_played_on(ros_context, speech, speech_bags):
    """A bag with lost messages: WARN with the gap count, silence in place, playback goes on."""
    _, reference = speech
    listener, node, status = play(ros_context, rate=4.0, bag=str(speech_bags['gap']))
    assert node.source.gaps == 1
    assert status.level == b'\x01' and values(status)['gaps'] == '1'
    assert 'gaps' in status.message
    rows = listener.rows()
    assert len(rows) == len(reference)    # the silence keeps the length and the timing
    gap_rows = slice(12 * 1024 * 15 // 16000 + 3, 14 * 1024 * 15 // 16000 - 1)
    assert np.all(rows[gap_rows, 13] < reference[:, 13].min() - 5)  # log energy of silence


def test_scheduled_blocks_arrive_ahead_of_their_stamps(ros_context, speech):
    """lead_s 0.5: no block is released more than 0.5 s before its stamp, none is lost."""
    path, reference = speech
    listener, node, _ = play(ros_context, file=str(path), lead_s=0.5, start_delay_s=1.0)
    blocks = listener.blocks()
    ahead = np.array([stamp - at for at, _, stamp in blocks])
    print(f'scheduled: {len(blocks)} blocks ahead of their stamps by min '
          f'{ahead.min() * 1000:.0f} ms, median {np.median(ahead) * 1000:.0f} ms')
    # How far ahead the earliest arrives depends on the machine's load (a benchmark figure);
    # never earlier than the lead holds by construction.
    assert ahead.max() <= 0.5 + 0.02
    assert sum(len(rows) for _, rows, _ in blocks) == len(reference)
    first_stamp = blocks[0][2]
    assert first_stamp == pytest.approx(node.start_time, abs=1e-6)
    # done comes once the audio has played: not before the end of the audio
    done_at = next(at for at, m in listener.done if m.data)
    assert done_at >= node.start_time + node.feed.duration


def test_loop_repeats_the_frames_with_continuous_stamps(ros_context, speech):
    """loop: lap 2 repeats lap 1's rows; stamps continue by the period; never done."""
    path, reference = speech
    count = len(reference)
    probe = probe_node(ros_context)
    listener = Listener(probe)
    node = AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
        file=str(path), loop=True, rate=4.0, start_delay_s=1.0))
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: sum(len(r) for _, r, _ in listener.blocks()) > 2 * count, 20)
    rows = listener.rows()
    np.testing.assert_array_equal(rows[count:2 * count], reference)
    np.testing.assert_array_equal(rows[:count], reference)
    stamps = np.concatenate([stamp + features.frame_centres(len(r)) / 16000
                             for _, r, stamp in listener.blocks()])
    steps = np.diff(stamps)
    assert np.all(np.abs(steps - 1 / 15) < 1e-3)
    assert stamps[count] == pytest.approx(node.start_time + node.feed.period, abs=1e-6)
    assert not listener.finished()


def test_rate_two_with_clock(ros_context, speech):
    """At rate 2 with publish_clock /clock runs at twice the node clock; rows come at 30 per s."""
    path, reference = speech
    listener, node, _ = play(ros_context, file=str(path), rate=2.0, publish_clock=True,
                             lead_s=0.5)
    clock = np.array([(at, messages.stamp_to_time(m.clock)) for at, m in listener.clock])
    playing = (clock[:, 0] > node.start_time) & (clock[:, 0] < node.start_time + 1.5)
    slope = np.polyfit(clock[playing, 0], clock[playing, 1], 1)[0]
    # Measured on arrival times: the margins allow for the delivery jitter of a loaded machine.
    assert slope == pytest.approx(2.0, rel=0.1)
    # /clock equals the start time when the node clock does
    at_start = np.interp(node.start_time, clock[:, 0], clock[:, 1])
    assert at_start == pytest.approx(node.start_time, abs=0.1)
    blocks = listener.blocks()
    arrivals = np.array([at for at, _, _ in blocks])
    counts = np.array([len(r) for _, r, _ in blocks])
    steady = (arrivals > arrivals[0] + 0.3)
    pace = counts[steady][1:].sum() / (arrivals[steady][-1] - arrivals[steady][0])
    print(f'rate 2: /clock slope {slope:.3f}, {pace:.1f} rows per node-clock second')
    assert pace == pytest.approx(30.0, rel=0.2)
    # in the /clock domain the lead is still 0.5 s
    sim_at = np.interp(arrivals, clock[:, 0], clock[:, 1])
    stamps = np.array([stamp for _, _, stamp in blocks])
    assert np.min(stamps - sim_at) >= 0.3


def test_done_is_latched(ros_context, speech):
    """A subscriber that joins after the end still gets audio/done = True."""
    path, _ = speech
    probe = probe_node(ros_context)
    listener = Listener(probe)
    node = AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
        file=str(path), rate=8.0, start_delay_s=0.3))
    with spinning(ros_context, node, probe) as executor:
        assert wait_until(listener.finished, 10)
        late = probe_node(ros_context, 'late_probe')
        got = []
        late.create_subscription(Bool, 'audio/done', got.append, DONE_QOS)
        executor.add_node(late)
        assert wait_until(lambda: got, 5)
        executor.remove_node(late)
        late.destroy_node()
    assert [m.data for m in got] == [True]


@pytest.fixture
def second_context():
    """Another rclpy Context: another DDS participant, discovered as another process is."""
    with rclpy_context() as context:
        yield context


def test_subscriber_that_appears_late_still_gets_frame_0(ros_context, second_context, speech):
    """The player waits for its audio/mfcc subscriber (another participant, 1.5 s late)."""
    path, reference = speech
    node = AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
        file=str(path), rate=4.0, start_delay_s=0.2))
    probe = probe_node(ros_context)
    diagnostics = DiagnosticsCollector(probe, 'audio_player: playback')
    with spinning(ros_context, node, probe):
        time.sleep(1.5)
        assert node.start_time is None and node.rows_sent == 0
        waiting = diagnostics.last_status()
        assert waiting is not None
        assert 'waiting for audio/mfcc subscribers: 0 of 1' in waiting.message
        late = probe_node(second_context, 'late_listener')
        listener = Listener(late)
        with spinning(second_context, late):
            assert wait_until(listener.finished, 20.0)
    rows = listener.rows()
    assert rows.shape == reference.shape and np.max(np.abs(rows - reference)) <= 1e-5
    assert listener.blocks()[0][2] == pytest.approx(node.start_time, abs=1e-6)   # frame 0


def test_without_the_wait_a_late_subscriber_misses_the_start(ros_context, second_context,
                                                             speech):
    """wait_for_subscribers 0: the blocks go out at once, and are gone for a late joiner."""
    path, reference = speech
    node = AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
        file=str(path), rate=4.0, start_delay_s=0.2, wait_for_subscribers=0))
    with spinning(ros_context, node):
        assert wait_until(lambda: node.rows_sent > 0, 5.0)
        time.sleep(1.0)
        late = probe_node(second_context, 'late_listener')
        listener = Listener(late)
        with spinning(second_context, late):
            assert wait_until(listener.finished, 20.0)
    assert node.start_time is not None
    got = sum(len(rows) for _, rows, _ in listener.blocks())
    assert got < len(reference) and not any(
        stamp == pytest.approx(node.start_time, abs=1e-6) for _, _, stamp in listener.blocks())


def test_wait_for_subscribers_times_out_and_warns(ros_context, speech):
    """Two subscribers asked for, one there: it starts after the timeout, with a warning."""
    path, reference = speech
    listener, node, status = play(ros_context, file=str(path), rate=4.0, start_delay_s=0.2,
                                  wait_for_subscribers=2, wait_for_subscribers_timeout_s=1.0)
    assert node.gate.timed_out
    waited = node.start_time - node.gate._first_call       # timeout 1.0 s + start delay 0.2 s
    assert 1.2 - 0.05 <= waited <= 1.2 + 1.0                 # late only on a loaded machine
    assert len(listener.rows()) == len(reference)
    assert status.level == b'\x01' and 'without its 2 audio/mfcc subscribers' in status.message


def test_play_audio_starts_at_the_start_time(ros_context, speech, tmp_path, monkeypatch):
    """play_audio: the sound reaches the (virtual) card at the start time, in step with stamps."""
    path, reference = speech
    with private_pulseaudio() as pulse:
        sink = 'gtest_play'
        pulse.load_sink(sink)
        monkeypatch.setenv('PULSE_SINK', sink)
        monkeypatch.setenv('PULSE_SOURCE', f'{sink}.monitor')
        capture = LiveCapture(device='pulse', sample_rate=48000)
        capture.start()
        captured = []
        assert wait_until(lambda: captured.extend(capture.poll()) or capture.state == 'running',
                          10)
        probe = probe_node(ros_context)
        listener = Listener(probe)
        node = AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
            file=str(path), play_audio=True, audio_device='pulse', start_delay_s=1.5))
        with spinning(ros_context, node, probe):
            wait_until(lambda: captured.extend(capture.poll()) or listener.finished(), 20)
            wait_until(lambda: captured.extend(capture.poll()) and False, 0.5)
        capture.close()
    assert listener.finished()
    rows = np.concatenate([r for r, _ in captured])
    stamps = np.concatenate([t + np.arange(len(r)) / 15.0 for r, t in captured])
    r, lag, shift, _ = best_alignment(rows, load_audio(path)[0])
    offset = stamps[lag] + shift / 16000.0 - node.start_time
    print(f'play_audio: recorded speech starts {offset * 1000:.0f} ms after the start time '
          f'(mean r {r:.3f}), output drift {node.output.drift_s * 1000:.1f} ms, '
          f'{node.output.underruns} output underruns, capture {capture.stats()}')
    assert r > 0.9
    assert abs(offset) < 0.15


@pytest.mark.parametrize('params, match', [
    ({'file': '/nonexistent/speech.wav'}, 'no such file'),
    ({'bag': '/nonexistent/bag'}, 'no such bag'),
    ({}, 'exactly one'),
    ({'file': 'x.wav', 'say': 'hello'}, 'exactly one'),
    ({'say': 'hi', 'bag_sample_format': 'S12'}, 'bag_sample_format'),
    ({'say': 'hi', 'rate': 50.0}, 'rate'),
])
def test_bad_sources_fail_at_start_up(ros_context, params, match):
    """A missing/unusable source or a bad parameter: GestureError from the constructor."""
    with pytest.raises(GestureError, match=match):
        AudioPlayerNode(context=ros_context, parameter_overrides=overrides(**params))


def test_corrupt_file_and_bag_fail_at_start_up(ros_context, speech, tmp_path):
    """Garbage in a .wav and a damaged bag: one clear line each."""
    path, _ = speech
    (tmp_path / 'bad.wav').write_bytes(b'RIFF' + os.urandom(2000))
    with pytest.raises(GestureError, match='bad.wav'):
        AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
            file=str(tmp_path / 'bad.wav')))
    import soundfile
    bags.write_audio_bag(tmp_path / 'bag', soundfile.read(path, dtype='float32')[0], 16000)
    (mcap,) = (tmp_path / 'bag').glob('*.mcap')
    mcap.write_bytes(mcap.read_bytes()[:300])
    with pytest.raises(GestureError, match='unreadable bag'):
        AudioPlayerNode(context=ros_context, parameter_overrides=overrides(
            bag=str(tmp_path / 'bag')))


def test_main_exits_nonzero_with_one_line():
    """A missing file on the command line: one error line on stderr, exit status 1."""
    proc = subprocess.run(
        [sys.executable, '-m', 'gesture_node.ros.nodes.audio_player', '--ros-args',
         '-p', 'file:=/nonexistent/speech.wav'], capture_output=True, text=True, timeout=60,
        cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 1
    errors = [line for line in proc.stderr.splitlines() if 'error' in line]
    assert errors == ['audio_player: error: /nonexistent/speech.wav: no such file'], proc.stderr


def test_params_file_holds_the_defaults():
    """config/audio_player.yaml is a ROS 2 params file with exactly the declared defaults."""
    loaded = yaml.safe_load((REPO / 'config' / 'audio_player.yaml').read_text())
    params = run.node_parameters(loaded, 'audio_player')
    assert params == {p.name: p.default for p in audio_player.PARAMS}
