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

"""What the ros2 launch tests let through when they stop a graph, and nothing more."""

from rclpy import node as rclpy_node

from gesture_node.ros import shell
from gesture_node.ros.nodes import gesture
import ros2_helpers

# What ros2 launch printed once when the test's SIGINT raised KeyboardInterrupt in a weakref
# callback of its own (its processes all finished cleanly after it).
LAUNCH_REPORT = (
    'Exception ignored in: <function WeakSet.__init__.<locals>._remove at 0x7f1fd05f5e40>\n'
    'Traceback (most recent call last):\n'
    '  File "/usr/lib/python3.11/_weakrefset.py", line 39, in _remove\n'
    '    def _remove(item, selfref=ref(self)):\n'
    '\n'
    'KeyboardInterrupt: \n')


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


def test_a_stall_is_excused_only_inside_rcl_node_fini():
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


def test_only_launchs_own_keyboard_interrupt_report_is_dropped():
    """A node's traceback, or launch's report of another exception, stays."""
    before, after = '[INFO] [launch]: started\n', '[WARNING] [launch]: user interrupted\n'
    drop = ros2_helpers.without_launch_interrupt_reports
    assert drop(before + LAUNCH_REPORT + after) == before + after
    others = [LAUNCH_REPORT.replace('KeyboardInterrupt: ', 'ValueError: bad'),
              ''.join(f'[gesture_generator-2] {line}\n' for line in LAUNCH_REPORT.splitlines()),
              LAUNCH_REPORT.replace('Exception ignored in: <function', 'Error in: <function')]
    for other in others:
        assert 'Traceback' in drop(before + other + after)
