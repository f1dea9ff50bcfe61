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
Ctrl-C as a terminal sends it: SIGINT to the whole process group, so a node gets it twice.

A terminal signals every process of its foreground job, and ``ros2 launch`` may forward its
own SIGINT to each node, so a node gets a second SIGINT while it stops; so does a user who
presses Ctrl-C again. gesture_node.ros.shell ignores stop signals once the stop has begun.

* One node process (run_node), a second SIGINT or SIGTERM sent while it destroys its node and
  while the interpreter finalises (where Python has restored the default actions): exit 0,
  nothing on stderr. A callback of a multithreaded executor cut short by the shutdown is not
  reported either.
* Every launch file in launch/ under the real ``ros2 launch``, its graph up and data flowing,
  then SIGINT to the launch's process group (``start_new_session``, ``os.killpg``) once, or
  twice (the second while the graph stops): ``ros2 launch`` and every process it started
  exit 0, no ERROR, no Traceback, no Exception. On dynamixel.launch.py (the emulated bus)
  torque is off afterwards. Before the fix, the second SIGINT ended nodes by the signal
  ("process has died [..., exit code -2 ...]") and each printed "Exception ignored when
  trying to write to the signal wakeup fd".

Statuses and messages are asserted, never times: the waits are generous (LOAD_MARGIN).
"""

import contextlib
import os
import pathlib
import re
import signal
import subprocess
import sys
import time
import types
import warnings

from geometry_msgs.msg import PoseArray
import pytest
from sensor_msgs.msg import Image
from sensor_msgs.msg import JointState

from audio_helpers import long_speech_wav, private_pulseaudio
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.dynamixel_process import servos_of_joint_map
from gesture_node.ros import environment
from gesture_node.ros import registry
from robot_node_helpers import Collector, DEEP_SENSOR_QOS, wait_until
from ros2_helpers import MiddlewareTeardownStall, ros2, STARTED, STOP_TIMEOUT_S
from ros2_helpers import teardown_stalls, without_launch_interrupt_reports
from test_reachy_mini import FakeDaemon

REPO = pathlib.Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted(p.name for p in (REPO / 'launch').glob('*.launch.py'))
PUBLISHER = REPO / 'tests' / 'publish_audio.py'
NO_TF = 'publish_tf:=false'         # robot_state_publisher, static_transform_publisher: C++
UP_S = 30.0                         # x LOAD_MARGIN: every node in the graph, data flowing
EMULATOR_LATENCY_MS = 150.0         # the emulator answers from this process: test_ros2_launch
TOPIC_SPEECH_S = 120.0              # audio_topic's input: still flowing at the signal
SENTENCE = ('Hello! I am a robot. I move my arms and my head when I talk, and I keep on '
            'talking for a while, so that everyone who joins late still sees me gesture '
            'while I speak to them about the weather, the news and the plans for today.')
ROS_NAMES = {t.executable: name for name, t in registry.NODE_TYPES.items()}
ENDED = re.compile(r'\[(?:INFO|ERROR)\] \[([\w-]+)\]: process has (?:finished cleanly|died)')
SETTLE_S = 0.1                      # after that report: see interrupt_group
UNCLEAN = re.compile(r'traceback|exception', re.I)

# One node process: a 20 Hz timer ('ready' in the marker file once spinning). SECOND names
# where it sends itself a second stop signal: 'teardown' in destroy_node, 'finalisation' from
# an object that the interpreter's finalisation collects (after Python's signal handling has
# ended), 'callback': none, but a callback of a multithreaded executor that is in flight at
# the signal calls into rclpy after the shutdown (and so raises).
NODE = r"""
import os, pathlib, signal, sys, threading, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import Bool
from gesture_node.ros.shell import run_node
second, signum, marker = sys.argv[1], getattr(signal, sys.argv[2]), pathlib.Path(sys.argv[3])
PAUSE_S = 0.5      # then a moment more of the stop (the signal is delivered by then)


def signal_again():
    os.kill(os.getpid(), signum)
    time.sleep(PAUSE_S)


class Finalised:
    def __del__(self):
        signal_again()


if second == 'finalisation':
    keep_until_exit = Finalised()


class Ticker(Node):
    def __init__(self):
        super().__init__('ticker')
        self.publisher = self.create_publisher(Bool, 'ticks', 10)
        self.create_timer(0.05, self.tick)

    def tick(self):
        if second == 'callback' and marker.exists():
            marker.with_suffix('.inside').touch()
            while rclpy.ok():
                time.sleep(0.01)
            self.publisher.get_subscription_count()     # raises: the context is shut down
        marker.write_text('ready')

    def destroy_node(self):
        if second == 'teardown':
            signal_again()
        super().destroy_node()


sys.exit(run_node(Ticker, 'ticker', multithreaded=second == 'callback'))
"""


def stop_node(tmp_path, second, signum):
    """Start the node, SIGINT it once it spins; return (exit status, stderr)."""
    marker = tmp_path / 'ready'
    env = dict(os.environ, ROS_DOMAIN_ID=str(environment.free_domain_id()))
    with open(tmp_path / 'stderr', 'w') as stderr:
        node = subprocess.Popen([sys.executable, '-c', NODE, second, signum.name, str(marker)],
                                env=env, stdout=subprocess.DEVNULL, stderr=stderr)
        try:
            def started(path):
                return wait_until(lambda: path.exists() or node.poll() is not None, 60.0,
                                  step=0.05) and node.poll() is None
            assert started(marker), (tmp_path / 'stderr').read_text()
            if second == 'callback':
                assert started(marker.with_suffix('.inside')), (tmp_path / 'stderr').read_text()
            node.send_signal(signal.SIGINT)
            status = node.wait(timeout=60)
        finally:
            if node.poll() is None:
                node.kill()
                node.wait()
    return status, (tmp_path / 'stderr').read_text()


@pytest.mark.parametrize('second, signum', [
    ('teardown', signal.SIGINT), ('teardown', signal.SIGTERM),
    ('finalisation', signal.SIGINT), ('finalisation', signal.SIGTERM),
    ('callback', None)], ids=['teardown-SIGINT', 'teardown-SIGTERM', 'finalisation-SIGINT',
                              'finalisation-SIGTERM', 'callback-in-flight'])
def test_a_node_stops_cleanly_whatever_comes_while_it_stops(tmp_path, second, signum):
    status, stderr = stop_node(tmp_path, second, signum or signal.SIGINT)
    assert status == 0, stderr
    assert not UNCLEAN.search(stderr) and 'Timeout' not in stderr, stderr


def interrupt_group(launch, times):
    """
    Ctrl-C ``times`` times: SIGINT to the launch's process group; return (status, SIGINTs).

    The second SIGINT goes a moment after one launched process has ended, so the others get
    it while they stop (destroying the node, finalising the interpreter, where the default
    action of SIGINT used to be back), and only while some are still running. Not right at
    launch's report of that end: sent then, it twice (in about 60 runs) left ros2 launch
    running after every process had finished cleanly, most likely a KeyboardInterrupt in
    launch's own event loop (it keeps Python's SIGINT handler) while it finished that
    process; upstream, not a node's stop.
    """
    os.killpg(launch.proc.pid, signal.SIGINT)
    sent = 1

    def some_ended():
        return ENDED.search(launch.output()) or not launch.alive()
    if times == 2 and wait_until(some_ended, 10.0, step=0.02):
        time.sleep(SETTLE_S)
        out = launch.output()
        if launch.alive() and len(ENDED.findall(out)) < len(STARTED.findall(out)):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(launch.proc.pid, signal.SIGINT)
                sent = 2
    with contextlib.suppress(subprocess.TimeoutExpired):
        launch.proc.wait(timeout=STOP_TIMEOUT_S)
    return launch.stop(), sent     # it has ended: closes the log; else SIGINT, a kill, an error


def check_clean_stop(launch, status):
    """Launch and every process it started exit 0; no ERROR, Traceback or Exception."""
    out = launch.output()
    tail = out[-4000:]
    assert status == 0, f'ros2 launch exited {status}:\n{tail}'
    stalled = teardown_stalls(out)
    for name in sorted(stalled):     # the Fast DDS 2.14.5 livelock (ros2_helpers): not ours
        warnings.warn(MiddlewareTeardownStall(
            f'{name} stalled in rcl_node_fini and its watchdog ended it with status 1'))
    started = STARTED.findall(out)
    assert started, tail
    for name, pid in started:
        died_in_the_livelock = (name in stalled and
                                f'[{name}]: process has died [pid {pid}, exit code 1,' in out)
        assert (f'[{name}]: process has finished cleanly [pid {pid}]' in out
                or died_in_the_livelock), f'{name} (pid {pid}) did not exit 0:\n{tail}'
    errors = [line for line in out.splitlines() if '[ERROR]' in line
              and not any(f'[ERROR] [{name}]: process has died' in line for name in stalled)]
    assert not errors, '\n'.join(errors) + '\n' + tail
    ours = without_launch_interrupt_reports(out)    # ros2 launch's own KeyboardInterrupt
    unclean = [line for line in ours.splitlines() if UNCLEAN.search(line)]
    assert not unclean, '\n'.join(unclean) + '\n' + tail
    return out


def wait_for_graph(probe, launch, setup):
    """Wait until every started node is in the graph, each topic has messages, setup.ready()."""
    def up():
        started = STARTED.findall(launch.output())
        names = {ROS_NAMES[name.rsplit('-', 1)[0]] for name, _ in started}
        return (names and names <= set(probe.get_node_names()) and setup.ready()
                and all(c.received() for c in setup.topics.values())) or not launch.alive()
    wait_until(up, UP_S, step=0.1)
    out = launch.output()
    assert launch.alive(), out[-4000:]
    seen = {topic: len(c.received()) for topic, c in setup.topics.items()}
    assert all(seen.values()) and setup.ready(), f'messages {seen}\n{out[-4000:]}'
    print(f'{launch.args[2]}: {len(STARTED.findall(out))} processes, messages {seen}')


@contextlib.contextmanager
def launch_setup(name, domain, tmp_path):
    """
    Yield what launch/NAME needs: arguments, topics to wait for, ready() and after().

    A launch file without a set-up here fails the test: each must be covered.
    """
    probe = domain.probe
    states = Collector(probe, JointState, 'joint_states', 100)
    body = Collector(probe, PoseArray, 'gesture/body', 100)

    def mfcc():     # not with an audio_player: it starts once its first subscriber is there
        return Collector(probe, Image, 'audio/mfcc', DEEP_SENSOR_QOS)

    def setup(arguments, topics, ready=lambda: True, after=lambda: None):
        return types.SimpleNamespace(arguments=arguments, topics=topics, ready=ready,
                                     after=after)
    if name == 'sim_playback.launch.py':
        yield setup([f'say:={SENTENCE}', NO_TF], {'joint_states': states, 'gesture/body': body})
    elif name == 'sim_mic.launch.py':
        with private_pulseaudio():
            yield setup(['device:=pulse', NO_TF], {'joint_states': states, 'audio/mfcc': mfcc()})
    elif name == 'sim_audio_topic.launch.py':
        pytest.importorskip('audio_common_msgs.msg', reason='audio_common_msgs is not '
                            'installed: make ros builds it from ../shared/vendor/ros2-jazzy')
        speech = long_speech_wav(tmp_path, TOPIC_SPEECH_S)
        with open(tmp_path / 'publisher.log', 'w') as log:
            # as audio_common's audio_capture (tests/test_audio_topic.py): it starts once the
            # audio_topic node subscribes and is still sending at the signal
            publisher = subprocess.Popen(
                [sys.executable, str(PUBLISHER), str(speech), '--coding', 'wave', '--rate',
                 '16000'], env=domain.env(), stdout=log, stderr=subprocess.STDOUT)
            try:
                yield setup([NO_TF], {'joint_states': states, 'audio/mfcc': mfcc(),
                                      'gesture/body': body})
            finally:
                publisher.kill()
                publisher.wait()
    elif name == 'dynamixel.launch.py':
        servos = servos_of_joint_map('social_robot')
        ids = [i for i, _ in servos]
        with DynamixelBusEmulator(model=servos) as bus, private_pulseaudio():
            def torque():
                return {bus.value(i, 'torque_enable') for i in ids}

            def torque_off():
                assert torque() == {0}, f'torque_enable after the stop: {torque()}'
            yield setup([f'port:={bus.port}', f'latency_timer_ms:={EMULATOR_LATENCY_MS}',
                         'device:=pulse', NO_TF], {'joint_states': states, 'audio/mfcc': mfcc()},
                        ready=lambda: torque() == {1}, after=torque_off)
    elif name == 'reachy_mini.launch.py':
        daemon = FakeDaemon()       # a stand-in for the daemon's HTTP API (test_reachy_mini)
        try:
            yield setup([f'say:={SENTENCE}', f'daemon_port:={daemon.port}'],
                        {'gesture/body': body})
        finally:
            daemon.close()
    else:
        raise AssertionError(f'tests/test_ctrl_c.py has no set-up for launch/{name}')


@pytest.mark.parametrize('times', [1, 2], ids=['once', 'twice'])
@pytest.mark.parametrize('name', LAUNCH_FILES)
def test_ctrl_c_ends_the_launch_cleanly(domain, tmp_path, name, times):
    """Ctrl-C to the launch's process group: every process exits 0, nothing unclean."""
    with launch_setup(name, domain, tmp_path) as setup:
        env = domain.env()      # after the set-up: its sound card
        with ros2(['launch', 'gesture_node', name, *setup.arguments], env,
                  tmp_path / 'launch.log') as launch:
            wait_for_graph(domain.probe, launch, setup)
            status, sent = interrupt_group(launch, times)
        print(f'{name}: {sent} SIGINT to the process group')
        out = check_clean_stop(launch, status)
        assert out.count('user interrupted with ctrl-c (SIGINT)') == sent, out[-4000:]
        setup.after()


class _ShutDownWhileTaking:
    """An executor whose third spin is cut by a stop: the context goes, then rclpy raises."""

    shut_down = True

    def __init__(self, context):
        from rclpy.executors import SingleThreadedExecutor
        self.inner, self.context, self.spins = SingleThreadedExecutor(context=context), \
            context, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def spin_once(self, timeout_sec=None):
        self.spins += 1
        if self.spins < 3:
            return self.inner.spin_once(timeout_sec=0.01)
        if self.shut_down:
            import rclpy
            rclpy.try_shutdown(context=self.context)
        raise RuntimeError("Unable to convert call argument '0' to Python object")


def test_a_stop_that_cuts_a_message_take_short_is_an_interrupt(monkeypatch):
    """A raise from take_message once the signal shut the context down is a clean stop."""
    from gesture_node.ros import graph
    monkeypatch.setattr(graph, 'SingleThreadedExecutor',
                        lambda context: _ShutDownWhileTaking(context))
    assert graph.run_graph([], {}).reason == 'interrupted'
    # the same error while the context is still up is a real failure, and is raised
    monkeypatch.setattr(_ShutDownWhileTaking, 'shut_down', False)
    with pytest.raises(RuntimeError, match='convert call argument'):
        graph.run_graph([], {})
