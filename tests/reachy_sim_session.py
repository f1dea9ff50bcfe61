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
One Reachy Mini simulation session, run INSIDE a private network namespace (test_reachy_mini).

    unshare --net -- sh -c 'ip link set lo up && exec python tests/reachy_sim_session.py ...'

Records the namespace's network interfaces, starts the real daemon (``reachy-mini-daemon --sim
--headless --no-media`` on 127.0.0.1, telemetry off) from ``--daemon`` (build/reachy-venv),
then ``gesture run reachy --audio SPEECH`` against it, and while the speech plays reads
``/api/state/full`` every ``--poll-ms`` and listens (rclpy) to the gesture node's
``gesture/body`` stamps and the reachy_mini node's ``reachy_mini/targets``. With
``--restart-at S`` the daemon is stopped S seconds of audio time after frame 0 and a new one
started on the same port while the graph goes on (``record['restart']``: when it stopped and
when the new one served; polling errors in between are ``record['restart_errors']``).
Everything ends by itself; the record is one JSON file (``--out``).
"""

import argparse
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseArray
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from gesture_node.robot.reachy_daemon import DaemonClient, DaemonError
from gesture_node.ros import messages

DAEMON_START_S = 90.0


def interfaces():
    """
    Return the network interfaces of this process's namespace and those `ip link` lists.

    (Not /sys/class/net: sysfs shows the namespace it was mounted in, not this one.)
    """
    listed = subprocess.run(['ip', '-o', 'link', 'show'], capture_output=True, text=True,
                            check=True).stdout
    return (sorted(name for _, name in socket.if_nameindex()),
            sorted(line.split(':')[1].strip().split('@')[0] for line in listed.splitlines()
                   if line.strip()))


def start_daemon(daemon_bin, port, log_path):
    """Start the simulated daemon; return the process once /api/state/full answers."""
    env = dict(os.environ, REACHY_MINI_TELEMETRY='0', DO_NOT_TRACK='1')
    log = open(log_path, 'ab')
    process = subprocess.Popen(
        [daemon_bin, '--sim', '--headless', '--no-media', '--fastapi-host', '127.0.0.1',
         '--fastapi-port', str(port), '--dataset-update-interval', '0'],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    client = DaemonClient('127.0.0.1', port, timeout_s=1.0)
    deadline = time.monotonic() + DAEMON_START_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f'the daemon exited ({process.returncode}), see {log_path}')
        try:
            if client.state():
                client.close()
                return process
        except DaemonError:
            time.sleep(0.5)
    process.kill()
    raise RuntimeError(f'the daemon did not serve /api/state/full in {DAEMON_START_S:g} s')


def stop(process, timeout_s=15.0):
    """SIGINT, then SIGKILL the process group."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


class Listener:
    """rclpy probe: gesture/body stamps and reachy_mini/targets, with arrival times."""

    def __init__(self):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('reachy_sim_probe', context=self.context)
        self.body, self.targets = [], []
        self.node.create_subscription(PoseArray, 'gesture/body', self._on_body, 100)
        self.node.create_subscription(JointState, 'reachy_mini/targets', self._on_target, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_body(self, msg):
        self.body.append(messages.stamp_to_time(msg.header.stamp))

    def _on_target(self, msg):
        self.targets.append([time.time(), messages.stamp_to_time(msg.header.stamp),
                             list(msg.position)])

    def close(self):
        """Stop spinning and shut the context down."""
        self.stop.set()
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def main(argv=None):
    """Run the session; write the JSON record."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--daemon', required=True, help='reachy-mini-daemon executable')
    parser.add_argument('--port', type=int, default=8765)
    parser.add_argument('--speech', required=True, help='speech file to play')
    parser.add_argument('--seconds', type=float, required=True, help='how long to record')
    parser.add_argument('--poll-ms', type=float, default=20.0)
    parser.add_argument('--out', required=True)
    parser.add_argument('--logs', required=True, help='folder for the daemon and graph logs')
    parser.add_argument('--restart-at', type=float, default=None,
                        help='restart the daemon at this audio time (s after frame 0)')
    args = parser.parse_args(argv)
    logs = pathlib.Path(args.logs)
    record = {'interfaces': interfaces(), 'states': [], 'errors': []}
    daemon = start_daemon(args.daemon, args.port, logs / 'daemon.log')
    listener = Listener()
    graph = None
    try:
        client = DaemonClient('127.0.0.1', args.port, timeout_s=1.0)
        record['before'] = client.state()
        graph = subprocess.Popen(
            [sys.executable, '-m', 'gesture_node.cli', 'run', 'reachy', '--audio', args.speech,
             '--set', f'reachy_mini.daemon_port={args.port}',
             # audio time 0 a few seconds on: this probe has joined before frame 0 goes out
             '--set', 'audio_player.start_delay_s=3.0'],
            stdout=open(logs / 'graph.log', 'wb'), stderr=subprocess.STDOUT,
            start_new_session=True)
        end = time.monotonic() + args.seconds
        errors = record['errors']
        while time.monotonic() < end:
            if (args.restart_at is not None and 'restart' not in record and listener.body
                    and time.time() >= min(listener.body) + args.restart_at):
                record['restart'] = {'stopped': time.time()}
                stop(daemon)
                errors = record['restart_errors'] = []
                daemon = start_daemon(args.daemon, args.port, logs / 'daemon.log')
                record['restart']['serving'] = time.time()
            try:
                state = client.state()
                record['states'].append([time.time(), state])
                errors = record['errors']
            except DaemonError as e:
                errors.append(str(e))
            time.sleep(args.poll_ms / 1e3)
        record['graph_alive'] = graph.poll() is None
        record['load'] = [os.getloadavg()[0], os.cpu_count()]
    finally:
        if graph is not None:
            stop(graph)
        listener.close()
        stop(daemon)
    record['body_stamps'] = listener.body
    record['targets'] = listener.targets
    pathlib.Path(args.out).write_text(json.dumps(record))
    return 0


if __name__ == '__main__':
    sys.exit(main())
