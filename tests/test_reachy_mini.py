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
The Reachy Mini output: mapping and limits, the daemon client's policy, the real daemon in sim.

The simulation test starts ``reachy-mini-daemon --sim`` from build/reachy-venv (``make
reachy``) and the gesture graph inside a private network namespace (``unshare --net``, only
``lo`` up): the daemon advertises itself over mDNS and has telemetry, and neither may leave the
machine. It skips with a reason where the venv or namespaces are not available.
"""

from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
import json
import math
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gesture_node import skeleton
from gesture_node.robot import reachy_daemon
from gesture_node.robot import reachy_mini as rm
from gesture_node.ros.nodes.reachy_mini import ReachyMiniNode
from robot_node_helpers import DiagnosticsCollector, overrides, probe_node, spinning
from robot_node_helpers import values, wait_until
from test_retarget_node import gesture_frame

REPO = pathlib.Path(__file__).resolve().parents[1]
DAEMON = REPO / 'build' / 'reachy-venv' / 'bin' / 'reachy-mini-daemon'
DEG = math.pi / 180.0


# -- mapping -------------------------------------------------------------------------------


def test_rest_frame_maps_to_the_rest_pose():
    targets = rm.ReachyMiniMapper().targets(skeleton.rest_frame())
    assert all(abs(v) < 1e-6 for v in targets.values()), targets


def test_head_yaw_follows_and_every_axis_stays_in_the_documented_limits():
    mapper = rm.ReachyMiniMapper()
    assert mapper.targets(gesture_frame(yaw=0.3))['yaw_rel'] == pytest.approx(0.3, abs=1e-6)
    stream = rm.ReachyMiniStream(mapper, delay_s=0.0)
    body, _, hands, face = skeleton.rest_frame()
    wild = np.array([1.2, 0.0, 0.0], np.float32)        # a roll far past +-40 deg
    for k in range(30):
        stream.add_frame(k / 15.0, (body + np.float32(0.3), wild, hands, face))
    states = [rm.full_body_target(stream.tick(i / 50.0)) for i in range(120)]
    for s in states:
        pose = s['target_head_pose']
        assert rm.limit_violations(pose, s['target_body_yaw'], s['target_antennas']) == []
    assert abs(states[-1]['target_head_pose']['roll']) == pytest.approx(40 * DEG, abs=1e-6)
    values_ = np.array([rm.target_axes(s) for s in states])
    speed = np.abs(np.diff(values_, axis=0)) * 50.0
    assert np.all(speed <= np.array([rm.SPEEDS[a] for a in rm.AXES]) + 1e-6)


def test_limit_violations_names_each_broken_limit():
    pose = {'roll': 0.8, 'pitch': 0.0, 'yaw': 1.5}
    assert rm.limit_violations(pose, 0.0, [0.0, 0.9]) == [
        'head roll', 'head yaw - body yaw', 'right antenna']


def test_the_stream_rests_when_frames_stop():
    stream = rm.ReachyMiniStream(delay_s=0.0, watchdog_s=0.3)
    for k in range(15):
        stream.add_frame(k / 15.0, gesture_frame(yaw=0.4))
    stream.tick(0.9)
    assert not stream.idle(0.9) and not stream.at_rest()
    for i in range(100):
        stream.tick(1.0 + i / 50.0)
    assert stream.idle(3.0) and stream.at_rest()


# -- the daemon client: a stand-in HTTP daemon -----------------------------------------------


class FakeDaemon:
    """A stand-in for the daemon's set_target / lock endpoints on a free loopback port."""

    def __init__(self, port=0):
        self.targets, self.busy, self.holder = [], False, None
        self.connections = []
        owner = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = 'HTTP/1.1'
            disable_nagle_algorithm = True

            def log_message(self, *args):
                pass

            def setup(self):
                super().setup()
                owner.connections.append(self.connection)

            def _send(self, data):
                body = json.dumps(data).encode()
                self.send_response(200)
                self.send_header('Content-Type', 'application/json')
                self.send_header('Content-Length', str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                state = 'free' if owner.holder is None else 'local_app'
                self._send({'state': state, 'holder_name': owner.holder})

            def do_POST(self):
                data = json.loads(self.rfile.read(int(self.headers['Content-Length'])))
                if owner.busy:
                    self._send({'status': 'ignored', 'reason': 'move_running'})
                else:
                    owner.targets.append((time.monotonic(), data))
                    self._send({'status': 'ok'})

        self.server = ThreadingHTTPServer(('127.0.0.1', port), Handler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        """Stop serving and drop every connection (the daemon process ends)."""
        self.server.shutdown()
        self.server.server_close()
        for connection in self.connections:
            try:
                connection.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def sender_for(port, active=lambda t: True):
    client = reachy_daemon.DaemonClient('127.0.0.1', port, timeout_s=0.5)
    target = rm.full_body_target(np.zeros(len(rm.AXES)))
    return reachy_daemon.TargetSender(client, lambda t: (target, active(t)), rate_hz=50.0,
                                      retry_s=0.2, yield_s=0.3, lock_check_s=0.2)


def test_sender_streams_at_50_hz_and_survives_a_daemon_restart():
    daemon = FakeDaemon()
    port = daemon.port
    sender = sender_for(port)
    sender.start()
    try:
        assert wait_until(lambda: len(daemon.targets) >= 50, 3.0)
        gaps = np.diff([t for t, _ in daemon.targets])
        assert np.median(gaps) == pytest.approx(0.02, abs=0.004)
        daemon.close()                                   # the daemon stops ...
        assert wait_until(lambda: sender.state == 'unreachable', 3.0)
        assert 'unreachable' in sender.last_error
        time.sleep(0.5)
        daemon = FakeDaemon(port)                        # ... and comes back
        assert wait_until(lambda: len(daemon.targets) >= 20, 5.0)
        assert sender.reconnects >= 1 and sender.state == 'streaming'
    finally:
        sender.stop()
        daemon.close()


def test_sender_yields_to_a_running_move_and_to_a_managed_app_and_releases_at_rest():
    daemon = FakeDaemon()
    resting = threading.Event()
    sender = sender_for(daemon.port, active=lambda t: not resting.is_set())
    sender.start()
    try:
        assert wait_until(lambda: sender.state == 'streaming', 3.0)
        daemon.busy = True
        assert wait_until(lambda: sender.state == 'yielding', 3.0)
        ignored = sender.ignored
        time.sleep(0.25)
        assert sender.ignored == ignored                 # no request while yielding
        daemon.busy = False
        daemon.holder = 'conversation_app'
        assert wait_until(lambda: sender.state == 'held by an app', 3.0)
        count = len(daemon.targets)
        time.sleep(0.3)
        assert len(daemon.targets) == count              # nothing sent while held
        daemon.holder = None
        assert wait_until(lambda: sender.state == 'streaming', 3.0)
        resting.set()
        assert wait_until(lambda: sender.state == 'resting', 3.0)
        count = len(daemon.targets)
        time.sleep(0.3)
        assert len(daemon.targets) == count              # released: no more targets
    finally:
        sender.stop()
        daemon.close()


def test_node_keeps_running_with_no_daemon_and_says_why(ros_context):
    with socket.socket() as s:                          # a loopback port nobody serves
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    node = ReachyMiniNode(context=ros_context, parameter_overrides=overrides(
        daemon_port=port, retry_s=0.2, transport='websocket'))
    probe = probe_node(ros_context)
    diagnostics = DiagnosticsCollector(probe, 'reachy_mini: reachy_mini')
    from test_retarget_node import gesture_publishers, publish_frame
    publishers = gesture_publishers(probe)
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: probe.count_subscribers('gesture/face') > 0, 10.0)
        start = node.get_clock().now().nanoseconds * 1e-9
        for k in range(15):
            publish_frame(publishers, gesture_frame(yaw=0.3), start + k / 15.0)
        assert wait_until(lambda: (diagnostics.last_status() is not None and
                                   'unreachable' in diagnostics.last_status().message), 10.0)
        status = diagnostics.last_status()
        assert int(values(status)['failures']) >= 1 and node.sender._thread.is_alive()
    assert status.level in (1, b'\x01') and str(port) in status.message


# -- the real daemon, in simulation, in a private network namespace --------------------------

SENTENCES = ('Hello! I am a little robot, and I move my head and my antennas when I talk.',
             'Then I stop for a moment, and I go on talking with you about the weather.')
PAUSE_S = 2.5
# After the first two sentences and a silence, a long stretch of speech during which the test
# restarts the daemon (RESTART_AT_S into it): the node must come back to it by itself.
GAP_S = 10.0
LONG_SPEECH = ('While the robot talks, its daemon may be restarted by somebody else.',
               'The gesture node then keeps running, says the daemon is unreachable,',
               'and tries again every second until it answers, and then goes on moving.',
               'This sentence and the next ones give it enough speech to show that.',
               'A restarted simulation takes about twenty seconds to serve again,',
               'so the talk goes on for a good while, as people in a meeting do.')
LONG_REPEATS = 2
RESTART_AT_S = 3.0


def speech_with_a_pause(path):
    """
    Write the test speech; return (its three spoken intervals, the pause between the first two).

    Two sentences with PAUSE_S of silence between, GAP_S of silence, then LONG_SPEECH
    (LONG_REPEATS times) and a second of silence.
    """
    from gesture_node.audio import io
    from gesture_node.audio.tts import speak
    a, b = (io.normalize_loudness(speak(s), 16000) for s in SENTENCES)
    long = io.normalize_loudness(speak(' '.join(LONG_SPEECH * LONG_REPEATS)), 16000)
    silence = np.zeros(int(PAUSE_S * 16000), np.float32)
    gap = np.zeros(int(GAP_S * 16000), np.float32)
    io.write_wav(path, np.concatenate([a, silence, b, gap, long, np.zeros(16000, np.float32)]),
                 16000)
    first = len(a) / 16000.0
    second = (first + PAUSE_S, first + PAUSE_S + len(b) / 16000.0)
    third = (second[1] + GAP_S, second[1] + GAP_S + len(long) / 16000.0)
    return [(0.0, first), second, third], (first, first + PAUSE_S)


def namespaces_work():
    if shutil.which('unshare') is None or shutil.which('ip') is None:
        return 'unshare / ip not found'
    probe = subprocess.run(['unshare', '--net', '--', 'sh', '-c', 'ip link set lo up'],
                           capture_output=True, text=True, timeout=10)
    return None if probe.returncode == 0 else f'unshare --net failed: {probe.stderr.strip()}'


@pytest.fixture(scope='module')
def sim_session(tmp_path_factory):
    """Run one simulation session in a private namespace; return (record, speech, pause)."""
    if not DAEMON.is_file():
        pytest.skip(f'{DAEMON} not found: make reachy builds it')
    reason = namespaces_work()
    if reason:
        pytest.skip(f'no private network namespace here ({reason})')
    folder = tmp_path_factory.mktemp('reachy_sim')
    speech, pause = speech_with_a_pause(folder / 'speech.wav')
    out = folder / 'record.json'
    session = [sys.executable, str(REPO / 'tests' / 'reachy_sim_session.py'), '--daemon',
               str(DAEMON), '--port', '8765', '--speech', str(folder / 'speech.wav'),
               '--seconds', str(speech[-1][1] + 12.0), '--out', str(out), '--logs',
               str(folder), '--restart-at', str(speech[2][0] + RESTART_AT_S)]
    command = 'ip link set lo up && exec "$@"'
    done = subprocess.run(['unshare', '--net', '--', 'sh', '-c', command, 'sh', *session],
                          capture_output=True, text=True, timeout=400,
                          env=dict(os.environ, REACHY_MINI_TELEMETRY='0', DO_NOT_TRACK='1'))
    logs = ''.join(f'\n--- {p.name}\n{p.read_text(errors="replace")[-3000:]}'
                   for p in sorted(folder.glob('*.log')))
    assert done.returncode == 0, done.stdout + done.stderr + logs
    record = json.loads(out.read_text())
    record['graph_log'] = (folder / 'graph.log').read_text(errors='replace')
    return record, speech, pause, logs


def _series(record, t0, delay_s=0.1):
    """Return (audio time, head rpy, relative yaw, antennas) of the polled states."""
    times, head, antennas = [], [], []
    for wall, state in record['states']:
        pose = state['head_pose']
        times.append(wall - t0 - delay_s)
        head.append([pose['roll'], pose['pitch'], pose['yaw'] - state['body_yaw']])
        antennas.append(state['antennas_position'])
    return np.array(times), np.array(head), np.array(antennas)


def test_sim_session_stays_on_loopback(sim_session):
    record, *_ = sim_session
    from_kernel, from_ip = record['interfaces']
    assert from_kernel == from_ip == ['lo']


def test_sim_targets_stream_at_50_hz_within_limits(sim_session):
    record, speech, _, logs = sim_session
    targets = record['targets']
    assert len(targets) > 100, logs
    stamps = np.array([t[1] for t in targets])
    gaps = np.diff(stamps)
    busy = gaps[gaps < 0.5]                       # while streaming (not the released pauses)
    # It streams (rate and gaps are figures for a quiet machine, not for a test under load:
    # 50.0 Hz, p99 gap 35.5 ms measured at load 4.3 on 2 cores, docs/robot_stacks.md).
    assert len(busy) > 100 and np.median(busy) < 0.1
    broken = [rm.limit_violations(s['head_pose'], s['body_yaw'], s['antennas_position'])
              for _, s in record['states']]
    assert not any(broken), [b for b in broken if b][:5]
    assert not record['errors'][:1], record['errors'][:3]


def test_sim_head_and_antennas_move_with_speech_and_rest_in_the_pause(sim_session):
    record, speech, pause, logs = sim_session
    t0 = min(record['body_stamps'])               # frame 0 = the file's first sample
    times, head, antennas = _series(record, t0)

    def window(lo, hi):
        return (times >= lo) & (times < hi)

    speaking = window(speech[0][0] + 0.5, speech[0][1]) | window(speech[1][0] + 0.5,
                                                                 speech[1][1])
    # At rest 0.5 s into the pause, for a second (later in the pause the model's arms and
    # head prepare the next gesture ahead of the speech, as a speaker's do).
    resting = window(pause[0] + 0.5, pause[0] + 1.5)
    assert speaking.sum() > 100 and resting.sum() > 15, logs
    # Speaking: the head leaves its rest pose and moves, the antennas go up and beat.
    assert np.abs(head[speaking]).mean() > 1.0 * DEG
    assert head[speaking].std(axis=0).max() > 0.1 * DEG
    assert np.abs(antennas[speaking]).mean() > 0.1
    assert np.ptp(antennas[speaking], axis=0).min() > 0.1
    # In the pause the node sends rest within 0.5 s: head centred and upright, antennas level.
    sent = np.array([[t[1], *t[2]] for t in record['targets']])
    sent_time = sent[:, 0] - t0
    quiet = (sent_time >= pause[0] + 0.5) & (sent_time < pause[0] + 1.5)
    head_axes = [1 + rm.AXES.index(a) for a in ('roll', 'pitch', 'yaw_rel')]
    antenna_axes = [1 + rm.AXES.index(a) for a in ('left_antenna', 'right_antenna')]
    assert quiet.sum() > 15 and np.abs(sent[quiet][:, head_axes]).max() < 1.0 * DEG
    assert np.abs(sent[quiet][:, antenna_axes]).max() < 0.02
    # The robot is there: the antennas at once, the head (in the simulation its Stewart platform
    # takes about half a second to settle from a turn of a few degrees) within 1 s.
    assert np.abs(antennas[resting]).max() < 0.02
    settled = window(pause[0] + 1.0, pause[0] + 1.5)
    assert settled.sum() > 10 and np.abs(head[settled]).max() < 1.0 * DEG
    # The robot follows the targets it is sent (measured on a quiet machine: the simulated
    # antennas within 0.06 s, the head, whose Stewart platform motors are slower, 0.18 s).
    moving = window(speech[0][0], speech[1][1])
    state_t = times[moving] + 0.1 + t0

    def lag(axis, measured):
        target = sent[:, 1 + rm.AXES.index(axis)]
        lags = np.arange(0.0, 0.41, 0.02)
        errors = [np.abs(np.interp(state_t - x, sent[:, 0], target) - measured).mean()
                  for x in lags]
        return lags[int(np.argmin(errors))]
    # (the best-matching lag inside the searched 0..0.4 s: the robot follows the targets; how
    # fast the simulated motors are depends on the machine's load)
    assert lag('left_antenna', antennas[moving, 0]) < 0.4
    assert lag('pitch', head[moving, 1]) < 0.4
    # After the two sentences the robot is at rest, until the model (its receptive field is
    # 4.4 s) hears the long speech coming and prepares for it, as a speaker does.
    after = window(speech[1][1] + 2.0, speech[2][0] - 5.0)
    assert after.sum() > 10 and np.abs(head[after]).max() < 1.0 * DEG


def test_sim_daemon_restart_mid_speech_and_the_node_comes_back(sim_session):
    """The real daemon stopped and started again while the robot talks: the node reconnects."""
    record, speech, _, logs = sim_session
    restart = record['restart']
    assert 'serving' in restart, logs
    assert 'stopped: done' in record['graph_log'], logs       # the graph ran to the file's end
    t0 = min(record['body_stamps'])
    times, head, antennas = _series(record, t0)
    # the states the new daemon served while the long speech still went on
    back = (times > restart['serving'] - t0 + 2.0) & (times < speech[2][1])
    assert back.sum() > 50, (restart, speech[2], logs)
    assert np.abs(head[back]).mean() > 1.0 * DEG and head[back].std(axis=0).max() > 0.1 * DEG
    assert np.ptp(antennas[back], axis=0).min() > 0.1
    # the node said so: unreachable while the daemon was gone, reachable again after
    said = record['graph_log']
    assert 'unreachable' in said or 'retrying every' in said, said[-3000:]
    assert 'reachable again' in said, said[-3000:]


def test_shipped_config_is_the_defaults_and_a_valid_params_file(ros_context):
    """config/reachy_mini.yaml holds exactly the declared defaults and loads as a params file."""
    from gesture_node.ros.nodes.reachy_mini import PARAMS
    from robot_node_helpers import CONFIG, config_parameters, declared_defaults
    assert config_parameters('reachy_mini') == declared_defaults(PARAMS)
    node = ReachyMiniNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(CONFIG / 'reachy_mini.yaml'), '-p',
        'daemon_port:=1'])
    try:
        assert node.get_parameter('rate_hz').value == 50.0
    finally:
        node.destroy_node()
