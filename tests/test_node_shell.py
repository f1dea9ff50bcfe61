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
run_node's stop: a clean stop is status 0; a stop that stalls ends with the stacks, status 1.

And which of those stalls the ros2 launch tests put down to the middleware (ros2_helpers).
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from rclpy import node as rclpy_node

from gesture_node.ros import environment
from gesture_node.ros import shell
from gesture_node.ros.nodes import gesture
import ros2_helpers

# A node process: a 20 Hz timer; STALL 'callback' blocks inside the timer callback once the
# stop signal has arrived (the main thread never returns to the executor), 'teardown' blocks
# in destroy_node. 'ready' in the marker file once spinning.
NODE = r"""
import pathlib, sys, threading
from rclpy.node import Node
from gesture_node.ros.shell import run_node
stall, marker = sys.argv[1], pathlib.Path(sys.argv[2])
forever = threading.Event()

def stall_forever():
    forever.wait()

class Ticker(Node):
    def __init__(self):
        super().__init__('ticker')
        self.create_timer(0.05, self.tick)

    def tick(self):
        marker.write_text('ready')
        if stall == 'callback' and (marker.parent / 'stop').exists():
            stall_forever()

    def destroy_node(self):
        if stall == 'teardown':
            stall_forever()
        super().destroy_node()

sys.exit(run_node(Ticker, 'ticker'))
"""


def stop_node(tmp_path, stall, signum):
    """Start the node, send ``signum`` once it spins, return (exit status, stderr, seconds)."""
    marker = tmp_path / 'ready'
    env = dict(os.environ, ROS_DOMAIN_ID=str(environment.free_domain_id()))
    with open(tmp_path / 'stderr', 'w') as stderr:
        node = subprocess.Popen([sys.executable, '-c', NODE, stall, str(marker)], env=env,
                                stdout=subprocess.DEVNULL, stderr=stderr)
        try:
            deadline = time.monotonic() + 60
            while not marker.exists():
                assert node.poll() is None and time.monotonic() < deadline, (
                    (tmp_path / 'stderr').read_text())
                time.sleep(0.05)
            (tmp_path / 'stop').touch()
            time.sleep(0.2)                     # a 'callback' stall is now inside the timer
            sent = time.monotonic()
            node.send_signal(signum)
            status = node.wait(timeout=60)
        finally:
            if node.poll() is None:
                node.kill()
                node.wait()
    return status, (tmp_path / 'stderr').read_text(), time.monotonic() - sent


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_clean_stop_is_status_0_without_stacks(tmp_path, signum):
    status, stderr, _ = stop_node(tmp_path, 'none', signum)
    assert status == 0, stderr
    assert 'Timeout' not in stderr and 'Traceback' not in stderr, stderr


@pytest.mark.parametrize('stall', ['callback', 'teardown'])
def test_a_stop_that_stalls_ends_with_every_stack_and_status_1(tmp_path, stall):
    """Blocked in a callback (rclpy cannot end the spin) or in teardown: bounded, with stacks."""
    status, stderr, seconds = stop_node(tmp_path, stall, signal.SIGINT)
    print(f'{stall} stall: exit {status} {seconds:.1f} s after SIGINT')
    assert status == 1, stderr
    assert 'Timeout (0:00:04)!' in stderr, stderr
    assert 'stall_forever' in stderr, stderr


def watchdog_dump(frames, name=None):
    """Return the watchdog's output for one thread whose innermost frames are ``frames``."""
    lines = ['Timeout (0:00:04)!', 'Thread 0x00007f03b68384c0 (most recent call first):']
    lines += [f'  File "{path}", line {line} in {function}' for path, line, function in frames]
    return '\n'.join(f'[{name}] {line}' if name else line for line in lines) + '\n'


def rclpy_line(text):
    """Return (path, line) of the first line of rclpy/node.py that contains ``text``."""
    path = rclpy_node.__file__
    with open(path) as source:
        return path, next(i for i, line in enumerate(source, 1) if text in line)


def test_the_launch_tests_excuse_only_a_stall_inside_rcl_node_fini():
    """teardown_stalls: the Fast DDS livelock's stack, not a stall anywhere else."""
    fini = (*rclpy_line('self.__node.destroy_when_not_in_use()'), 'destroy_node')
    ours = (shell.__file__, 79, 'run_node')
    publisher = (*rclpy_line('self.destroy_publisher(self._publishers[0])'), 'destroy_node')
    callback = (gesture.__file__, 180, '_tick')
    launch = ('[INFO] [sim_robot-4]: process has finished cleanly [pid 17985]\n'
              + watchdog_dump([fini, ours], 'gesture_generator-2')
              + watchdog_dump([callback, ours], 'retarget-3'))
    assert ros2_helpers.teardown_stalls(launch) == {'gesture_generator-2'}
    assert ros2_helpers.teardown_stalls(watchdog_dump([fini, ours])) == {''}   # ros2 run
    for frames in ([publisher, ours], [callback, ours], [ours, fini]):
        assert ros2_helpers.teardown_stalls(watchdog_dump(frames)) == set()
    no_timeout = watchdog_dump([fini, ours]).replace('Timeout', 'Stack')
    assert ros2_helpers.teardown_stalls(no_timeout) == set()
