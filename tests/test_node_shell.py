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


"""run_node's stop: a clean stop is status 0; a stop that stalls ends with the stacks, status 1."""

import os
import signal
import subprocess
import sys
import time

import pytest

from gesture_node.ros import environment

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
