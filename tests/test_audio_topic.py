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
Audio from a ROS topic: the core (gesture_node.audio.topic) and the audio_topic node.

The core against the offline MFCC of the same samples (PCM: equal however the chunks are cut;
mp3: correlated, since the codec changes the signal). The node with the real
audio_common_msgs (built by make ros from ../shared/vendor/ros2-jazzy) and the audio published
by tests/publish_audio.py in another process, as audio_common's audio_capture sends it: the
rows that arrive are counted against the offline MFCC (no frame lost), their stamps checked
against the publisher's.
"""

import pathlib
import subprocess
import sys

from geometry_msgs.msg import PoseArray
import numpy as np
import pytest
from sensor_msgs.msg import Image
from sensor_msgs.msg import JointState
import soundfile

from audio_helpers import best_alignment, speech_wav
from gesture_node.audio import features
from gesture_node.audio import topic as audio_topic
from gesture_node.audio.io import resample
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import messages
from robot_node_helpers import Collector, DEEP_SENSOR_QOS, DiagnosticsCollector, values
from robot_node_helpers import wait_until
from ros2_helpers import ros2

REPO = pathlib.Path(__file__).resolve().parents[1]
ERROR_LEVEL = b'\x02'


def speech_pcm(tmp_path, rate, channels=1):
    """Return (S16LE bytes at ``rate``, the same as float mono at 16 kHz) of the speech clip."""
    x, file_rate = soundfile.read(str(speech_wav(tmp_path)), dtype='float32')
    mono = resample(x, file_rate, rate)
    q = (np.clip(mono, -1.0, 1.0) * 32767.0).astype('<i2')
    pcm = np.repeat(q[:, None], channels, 1).tobytes()
    return pcm, resample(q.astype(np.float32) / 32768.0, rate, 16000)


def stream(source, chunks, stamps=None, gap_s=0.5):
    """Push byte chunks (arrival i * 10 ms) into a TopicAudio; return its [(rows, time)]."""
    out = []
    for i, chunk in enumerate(chunks):
        out += source.push(chunk, arrival=i * 0.01, stamp=None if stamps is None else stamps[i])
    return out + source.end_segment()


def cut(data, sizes):
    """Cut bytes into chunks cycling through ``sizes``."""
    chunks, i, k = [], 0, 0
    while i < len(data):
        chunks.append(data[i:i + sizes[k % len(sizes)]])
        i += sizes[k % len(sizes)]
        k += 1
    return chunks


@pytest.mark.parametrize('rate, channels', [(16000, 1), (44100, 2), (8000, 1)])
def test_pcm_chunks_give_the_offline_mfcc(tmp_path, rate, channels):
    """Chunks of any size, samples split across them: the rows equal the offline MFCC."""
    pcm, at_16k = speech_pcm(tmp_path, rate, channels)
    source = audio_topic.TopicAudio()
    source.set_format(audio_topic.AudioFormat.checked('wave', 'S16LE', channels, rate))
    blocks = stream(source, cut(pcm, [641, 2, 4097, 3]))
    rows = np.concatenate([r for r, _ in blocks])
    offline = features.mfcc(at_16k)
    assert rows.shape == offline.shape
    np.testing.assert_allclose(rows, offline, atol=1e-3)
    first = 0
    for block, t in blocks:      # one segment from arrival 0: row k at c_k / 16000
        assert t == pytest.approx(features.frame_centres(first + 1, first)[0] / 16000, abs=1e-9)
        first += len(block)


def test_a_gap_or_a_stamp_jump_starts_a_new_utterance(tmp_path):
    pcm, _ = speech_pcm(tmp_path, 16000)
    half = len(pcm) // 2 - (len(pcm) // 2) % 2
    source = audio_topic.TopicAudio(gap_s=0.5)
    source.set_format(audio_topic.AudioFormat.checked('wave', 'S16LE', 1, 16000))
    first = source.push(pcm[:half], arrival=10.0)
    assert source.poll(10.2) == [] and source.segments == 1
    ended = source.poll(10.6)                  # 0.6 s without audio: flushed
    second = source.push(pcm[half:], arrival=11.0) + source.end_segment()
    total = sum(len(r) for r, _ in first + ended)
    assert total == len(features.mfcc(np.frombuffer(pcm[:half], '<i2') / 32768.0))
    assert source.segments == 2 and second[0][1] == pytest.approx(11.0)   # row 0: sample 0
    # stamped: a chunk whose stamp is 2 s past where the samples put it starts anew
    source = audio_topic.TopicAudio(gap_s=0.5)
    source.set_format(audio_topic.AudioFormat.checked('wave', 'S16LE', 1, 16000))
    source.push(pcm[:half], arrival=1.0, stamp=100.0)
    later = source.push(pcm[half:], arrival=1.1, stamp=100.0 + half / 2 / 16000 + 2.0)
    assert source.segments == 2 and later[-1][1] > 102.0


@pytest.mark.parametrize('args, message', [
    (('flac', 'S16LE', 1, 16000), "coding_format 'flac'"),
    (('wave', 'S24LE', 1, 16000), "sample_format 'S24LE'"),
    (('wave', 'S16LE', 0, 16000), '0 channels'),
    (('mp3', '', 1, 4000), 'sample_rate 4000 Hz'),
])
def test_unsupported_formats_are_one_line_naming_what_is(args, message):
    with pytest.raises(GestureError, match=message) as caught:
        audio_topic.AudioFormat.checked(*args)
    text = str(caught.value)
    assert '\n' not in text and 'supported: coding_format wave (S16LE' in text and 'mp3' in text


def test_mp3_stream_decodes_to_the_speech(tmp_path):
    """An MP3 stream in 417-byte chunks (one 128 kbit/s frame) -> rows like the PCM's."""
    pcm, at_16k = speech_pcm(tmp_path, 22050)
    mp3 = subprocess.run(['ffmpeg', '-hide_banner', '-loglevel', 'error', '-f', 's16le', '-ar',
                          '22050', '-ac', '1', '-i', 'pipe:0', '-codec:a', 'libmp3lame', '-b:a',
                          '64k', '-f', 'mp3', 'pipe:1'], input=pcm, capture_output=True,
                         check=True, timeout=60).stdout
    source = audio_topic.TopicAudio()
    source.set_format(audio_topic.AudioFormat.checked('mp3', '', 1, 22050))
    rows = np.concatenate([r for r, _ in stream(source, cut(mp3, [417]))])
    offline = features.mfcc(at_16k)
    assert abs(len(rows) - len(offline)) <= 3       # the codec's delay and padding
    r, lag, _, _ = best_alignment(rows, at_16k, max_lag=3)
    print(f'mp3: {len(rows)} rows (PCM {len(offline)}), r = {r:.3f} at lag {lag}')
    assert r > 0.9
    source.close()


# -- the node, with audio from another process -------------------------------------------------

PUBLISHER = REPO / 'tests' / 'publish_audio.py'
NO_TF = 'publish_tf:=false'         # robot_state_publisher, static_transform_publisher: C++
UP_S = 30.0                         # x LOAD_MARGIN


@pytest.fixture
def audio_msgs():
    """Skip without audio_common_msgs (make ros builds it from ../shared/vendor/ros2-jazzy)."""
    return pytest.importorskip('audio_common_msgs.msg', reason='audio_common_msgs is not '
                               'installed: make ros builds it from ../shared/vendor/ros2-jazzy')


def expected_rows(speech, coding, rate, channels=1, deltas=None):
    """
    Return the offline rows of what tests/publish_audio.py sends (its S16LE samples).

    ``deltas`` default: what the node computes by default (deltas and features 'auto': what the
    bundled live model reads); given, plain MFCC with those deltas.
    """
    x, file_rate = soundfile.read(str(speech), dtype='float32', always_2d=True)
    q = (np.clip(resample(x.mean(axis=1), file_rate, rate), -1.0, 1.0) * 32767.0).astype('<i2')
    audio = resample(q.astype(np.float32) / 32768.0, rate, 16000)
    if deltas is None:
        return runtime.resolve_live_front_end('auto', 'auto').compute(audio)
    return features.mfcc(audio, deltas)


def assert_rows_match(rows, expected):
    """MFCC columns within 1e-3; the live prosody channels (if any) on nearly every row."""
    assert rows.shape == expected.shape
    mfcc = features.FEATURE_DIM
    np.testing.assert_allclose(rows[:, :mfcc], expected[:, :mfcc], atol=1e-3)
    if expected.shape[1] > mfcc:
        same = np.isclose(rows[:, mfcc:], expected[:, mfcc:], atol=1e-3).all(axis=1)
        assert same.mean() > 0.95 and expected[:, mfcc].sum() > 5


def publish(speech, env, tmp_path, *args, mfcc=None):
    """Run tests/publish_audio.py to its end (once ``mfcc`` hears the node); return its stdout."""
    if mfcc is not None:    # best effort: rows the node sends before the probe matched are lost
        assert wait_until(lambda: mfcc.subscription.get_publisher_count() > 0, UP_S, step=0.1)
    out = subprocess.run([sys.executable, str(PUBLISHER), str(speech), *args], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def received_rows(collector, expected, process):
    """Wait until ``expected`` rows arrived on audio/mfcc; return [(rows, first-row time)]."""
    def count():
        return sum(m.height for m in collector.received())
    wait_until(lambda: count() >= expected or not process.alive(), UP_S, step=0.1)
    return [messages.image_to_mfcc(m) for m in collector.received()]


def check_stamps(blocks, t0):
    """Each message's stamp is t0 + c_k / 16000 of its first row k."""
    first = 0
    for rows, t in blocks:
        assert t == pytest.approx(t0 + features.frame_centres(first + 1, first)[0] / 16000,
                                  abs=2e-6), first
        first += len(rows)


def test_launch_wave_16k_into_the_simulated_robot(audio_msgs, domain, tmp_path):
    """sim_audio_topic.launch.py, AudioData S16LE 16 kHz: every frame arrives, the robot moves."""
    probe, env = domain.probe, domain.env()
    speech = speech_wav(tmp_path)
    expected = expected_rows(speech, 'wave', 16000)
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    body = Collector(probe, PoseArray, 'gesture/body', 100)
    states = Collector(probe, JointState, 'joint_states', 100)
    diagnostics = DiagnosticsCollector(probe, 'audio_topic: input')
    with ros2(['launch', 'gesture_node', 'sim_audio_topic.launch.py', NO_TF], env,
              tmp_path / 'launch.log') as launch:
        publish(speech, env, tmp_path, '--coding', 'wave', '--rate', '16000', mfcc=mfcc)
        blocks = received_rows(mfcc, len(expected), launch)
        assert wait_until(lambda: body.received() and states.received(), UP_S, step=0.1)
        wait_until(lambda: diagnostics.statuses(), UP_S, step=0.1)
        out = launch.stop_cleanly()
    rows = np.concatenate([r for r, _ in blocks])
    print(f'audio_topic launch: {len(blocks)} audio/mfcc messages, {len(rows)} rows '
          f'(expected {len(expected)}), gesture/body {len(body.received())}, node: '
          f'{values(diagnostics.last_status())}')
    assert rows.shape == expected.shape, (values(diagnostics.last_status()), out[-3000:])
    assert_rows_match(rows, expected)
    check_stamps(blocks, blocks[0][1])
    assert '[audio_topic]: audio: wave S16LE 1 ch 16000 Hz (from audio_info)' in out


def test_run_stamped_stereo_44k(audio_msgs, domain, tmp_path):
    """ros2 run audio_topic stamped:=true, AudioDataStamped 44.1 kHz stereo: resampled, on time."""
    probe, env = domain.probe, domain.env()
    speech = speech_wav(tmp_path)
    expected = expected_rows(speech, 'wave', 44100, channels=2)
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    with ros2(['run', 'gesture_node', 'audio_topic', '--ros-args', '-p', 'stamped:=true'], env,
              tmp_path / 'run.log') as node:
        out = publish(speech, env, tmp_path, '--coding', 'wave', '--rate', '44100',
                      '--channels', '2', mfcc=mfcc)
        blocks = received_rows(mfcc, len(expected), node)
        node.stop_cleanly()
    t0 = float(out.split('first stamp ')[1].split()[0])
    rows = np.concatenate([r for r, _ in blocks])
    assert_rows_match(rows, expected)
    check_stamps(blocks, t0)


def test_run_mp3(audio_msgs, domain, tmp_path):
    """ros2 run audio_topic, mp3 at 16 kHz (audio_capture's default format): the speech."""
    probe, env = domain.probe, domain.env()
    speech = speech_wav(tmp_path)
    pcm_rows = len(expected_rows(speech, 'wave', 16000, deltas='centered'))
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    # gap_s 5: a loaded machine that stalls the node for gap_s mid-stream splits the utterance,
    # and the decoder restarted there loses frames while it finds the next MP3 frame
    with ros2(['run', 'gesture_node', 'audio_topic', '--ros-args', '-p', 'gap_s:=5.0', '-p',
               'deltas:=centered'], env,
              tmp_path / 'run.log') as node:
        publish(speech, env, tmp_path, '--coding', 'mp3', '--rate', '16000', mfcc=mfcc)
        blocks = received_rows(mfcc, pcm_rows, node)
        node.stop_cleanly()
    rows = np.concatenate([r for r, _ in blocks])
    x, rate = soundfile.read(str(speech), dtype='float32')
    r, _, _, _ = best_alignment(rows, resample(x, rate, 16000), max_lag=3)
    print(f'audio_topic mp3: {len(rows)} rows (PCM {pcm_rows}), r = {r:.3f}')
    assert abs(len(rows) - pcm_rows) <= 3 and r > 0.9


def test_unsupported_audio_info_is_a_diagnostic_and_the_node_keeps_running(audio_msgs,
                                                                           domain, tmp_path):
    """An AudioInfo 'flac': ERROR on /diagnostics and a log line naming what is supported."""
    probe, env = domain.probe, domain.env()
    speech = speech_wav(tmp_path)
    diagnostics = DiagnosticsCollector(probe, 'audio_topic: input')
    mfcc = Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)
    with ros2(['run', 'gesture_node', 'audio_topic'], env, tmp_path / 'run.log') as node:
        publish(speech, env, tmp_path, '--coding', 'flac', '--chunk-ms', '100')
        assert wait_until(lambda: any(s.level == ERROR_LEVEL for s in diagnostics.statuses())
                          or not node.alive(), UP_S, step=0.1), node.output()
        assert node.alive() and mfcc.received() == []
        status = [s for s in diagnostics.statuses() if s.level == ERROR_LEVEL][-1]
        assert "unsupported audio: coding_format 'flac'" in status.message
        assert int(values(status)['dropped']) > 0
        publish(speech, env, tmp_path, '--coding', 'wave', '--chunk-ms', '100')
        assert wait_until(lambda: mfcc.received(), UP_S, step=0.1), node.output()
        out = node.stop_cleanly()
    lines = [line for line in out.splitlines() if 'unsupported audio' in line]
    assert len(lines) == 1 and 'supported: coding_format wave (S16LE' in lines[0], out
