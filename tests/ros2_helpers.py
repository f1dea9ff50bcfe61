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
The real ROS 2 command line in tests: ``ros2 launch`` / ``ros2 run`` as child processes.

The package must be installed in a colcon workspace: either the environment already has it
(a sourced workspace, as under ``colcon test``), or ``make ros`` built ``build/ws``, whose
``install/setup.bash`` is sourced here. Without either the tests skip with the reason.

Each child runs in a ROS domain of its own (the test's probe node joins it), with its log
files in the test's folder, in a session of its own so that only the signals a test sends
reach it. ``stop_cleanly`` sends SIGINT (Ctrl-C) and checks that every process ended well:
exit status 0, no traceback, and for ``ros2 launch`` each started process reported "finished
cleanly". Two things that are not ours are let through:

* a node whose stop stalled inside rcl_node_fini, where the PyPI build of Fast DDS 2.14.5 can
  livelock while it deletes the participant (docs/ros_interfaces.md, Stopping). The node's
  watchdog ends it after 4 s with status 1 and its stack, which ``teardown_stalls`` recognises,
  and the test gets a MiddlewareTeardownStall warning;
* ros2 launch's own report of the KeyboardInterrupt that Ctrl-C raises in it. Launch leaves
  Python's SIGINT handler in place and catches the exception. When it lands in a weakref
  callback, Python prints "Exception ignored in: ..." with its traceback instead
  (``without_launch_interrupt_reports``).
"""

import collections
import contextlib
import functools
import linecache
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import types
import warnings

import pytest
import rclpy

from gesture_node.ros import environment
from robot_node_helpers import spinning

REPO = pathlib.Path(__file__).resolve().parents[1]
WORKSPACE = pathlib.Path(os.environ.get('GESTURE_ROS_WORKSPACE', REPO / 'build' / 'ws'))
PACKAGE = 'gesture_node'
WORKSPACE_VARIABLES = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH', 'PATH',
                       'LD_LIBRARY_PATH')
STARTED = re.compile(r'\[INFO\] \[([\w-]+)\]: process started with pid \[(\d+)\]')
STOP_TIMEOUT_S = 60.0     # generous: SIGINT to exit of every node on a loaded machine
PREFIXED = re.compile(r'\[([\w-]+)\] (.*)')          # a launched process's output line
FRAME = re.compile(r'  File "(.+)", line (\d+) in (\w+)$')


LAUNCH_INTERRUPT_REPORT = re.compile(
    r'^Exception ignored in: .*\nTraceback \(most recent call last\):\n'
    r'(?:(?:  .*)?\n)*?KeyboardInterrupt: ?$\n?', re.M)


class MiddlewareTeardownStall(UserWarning):
    """A node's stop stalled in rcl_node_fini (the Fast DDS 2.14.5 livelock) and was ended."""


def without_launch_interrupt_reports(output):
    """Return ``output`` less ros2 launch's own reports of a KeyboardInterrupt it ignored."""
    return LAUNCH_INTERRUPT_REPORT.sub('', output)


def teardown_stalls(output):
    """
    Return the processes whose shutdown watchdog fired inside rclpy's node teardown.

    That is a ``Timeout (...)!`` stack dump (gesture_node.ros.shell.watch_shutdown) in which a
    thread's innermost frame is the line of rclpy's ``Node.destroy_node`` that finalises the rcl
    node (``destroy_when_not_in_use``): rcl_node_fini, where rmw_fastrtps deletes the DDS
    participant. Keys are the launch process names ('' for output without the launch prefix).
    """
    lines = collections.defaultdict(list)
    for line in output.splitlines():
        match = PREFIXED.match(line)
        name, text = (match.group(1), match.group(2)) if match else ('', line)
        lines[name].append(text)
    stalled = set()
    for name, texts in lines.items():
        in_dump = False
        for i, text in enumerate(texts[:-1]):
            in_dump = in_dump or text.startswith('Timeout (')
            if not (in_dump and text.endswith('(most recent call first):')):
                continue
            frame = FRAME.match(texts[i + 1])
            if frame is None or frame.group(3) != 'destroy_node':
                continue
            path = frame.group(1)
            if (pathlib.Path(path).parts[-2:] == ('rclpy', 'node.py')
                    and 'destroy_when_not_in_use' in linecache.getline(path, int(frame.group(2)))):
                stalled.add(name)
    return stalled


def _has_package(environ):
    prefixes = environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    marker = pathlib.Path('share', 'ament_index', 'resource_index', 'packages', PACKAGE)
    return any(p and (pathlib.Path(p) / marker).is_file() for p in prefixes)


@functools.lru_cache(maxsize=1)
def _workspace_variables():
    """Return (variables a sourced workspace sets, None) or (None, why there is none)."""
    venv_bin = str(pathlib.Path(sys.executable).parent)
    if _has_package(os.environ) and shutil.which('ros2'):
        return {name: os.environ[name] for name in WORKSPACE_VARIABLES if name in os.environ}, None
    setup = WORKSPACE / 'install' / 'setup.bash'
    if not setup.is_file():
        return None, (f'no colcon workspace with {PACKAGE} ({setup} is missing: run make ros, '
                      'which needs ../shared/vendor/ros2-jazzy, or source a workspace)')
    script = f'source "{setup}" && env -0'
    out = subprocess.run(['bash', '-c', script], capture_output=True, timeout=60, check=True,
                         env=dict(os.environ, PATH=venv_bin + os.pathsep + os.environ['PATH']))
    sourced = dict(item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    variables = {name: sourced[name] for name in WORKSPACE_VARIABLES if name in sourced}
    # The ros-jazzy-* wheels and the upstream launch tooling live in the venv prefix.
    prefix = str(pathlib.Path(sys.executable).parents[1])
    variables['AMENT_PREFIX_PATH'] = os.pathsep.join([variables['AMENT_PREFIX_PATH'], prefix])
    if not shutil.which('ros2', path=variables['PATH']):
        return None, f'no ros2 command in {WORKSPACE} or the venv (run make ros)'
    return variables, None


def ros2_environment(domain_id, log_dir, **extra):
    """Return the environment of a ``ros2`` child in ``domain_id``; skip without a workspace."""
    variables, reason = _workspace_variables()
    if variables is None:
        pytest.skip(reason)
    env = dict(os.environ, **variables, ROS_DOMAIN_ID=str(domain_id), ROS_LOG_DIR=str(log_dir),
               PYTHONUNBUFFERED='1', **extra)
    environment.configure_ros_environment(environ=env)
    return env


def ros2_command(env):
    """Return the path of the ``ros2`` command of ``env``."""
    return shutil.which('ros2', path=env['PATH'])


class Ros2Process:
    """One ``ros2 ...`` child process, its output in a log file."""

    def __init__(self, args, env, log_path):
        self.args = list(args)
        self.log_path = pathlib.Path(log_path)
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen([ros2_command(env), *self.args], env=env,
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def output(self):
        """Return everything the process (and its children) wrote so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def alive(self):
        """Tell whether the process is still running."""
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout=STOP_TIMEOUT_S):
        """
        Send ``sig`` as Ctrl-C would and wait; on timeout kill the session. Return the status.

        ``ros2 run`` expects its node to get the signal too (the terminal's process group);
        ``ros2 launch`` forwards it to its processes itself (the group would get it twice).
        """
        if self.alive():
            if self.args[0] == 'run':
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise AssertionError(f'ros2 {" ".join(self.args)} still running {timeout:g} s '
                                 f'after {sig.name}:\n{self.output()[-3000:]}') from None
        finally:
            self._log.close()
        with contextlib.suppress(ProcessLookupError):     # anything left of its session
            os.killpg(self.proc.pid, signal.SIGKILL)
        return self.proc.returncode

    def stop_cleanly(self):
        """SIGINT; assert exit status 0, no traceback, each launched process finished cleanly."""
        status = self.stop()
        out = self.output()
        stalled = teardown_stalls(out)
        for name in sorted(stalled):
            warnings.warn(MiddlewareTeardownStall(
                f'ros2 {" ".join(self.args)}: {name or "the node"} stalled in rcl_node_fini '
                '(the Fast DDS 2.14.5 participant-deletion livelock) and its watchdog ended it '
                'after 4 s with status 1'))
        allowed = {0, 1} if self.args[0] == 'run' and '' in stalled else {0}
        assert status in allowed, f'ros2 {" ".join(self.args)} exited {status}:\n{out[-3000:]}'
        ours = without_launch_interrupt_reports(out) if self.args[0] == 'launch' else out
        assert 'Traceback' not in ours, out[-3000:]
        for name, pid in STARTED.findall(out):
            ended = (f'[{name}]: process has finished cleanly [pid {pid}]' in out
                     or (name in stalled
                         and f'[{name}]: process has died [pid {pid}, exit code 1,' in out))
            assert ended, f'{name} (pid {pid}) did not finish cleanly:\n{out[-3000:]}'
        return out


@contextlib.contextmanager
def ros2(args, env, log_path):
    """Run ``ros2 ARGS``; stop it (SIGINT, then a kill) when the block is left."""
    process = Ros2Process(args, env, log_path)
    try:
        yield process
    finally:
        if process.alive():
            with contextlib.suppress(AssertionError):
                process.stop()


def launched_processes(output):
    """Return the names of the processes ``ros2 launch`` reported started."""
    return [name for name, _ in STARTED.findall(output)]


@contextlib.contextmanager
def fresh_domain(tmp_path):
    """
    Yield a fresh ROS domain: ``probe`` (a spinning node in it), ``env()`` (for ros2 children).

    ``env()`` copies os.environ when called, so a sound card set up in the test reaches them.
    The ``domain`` fixture of conftest.py.
    """
    domain_id = environment.free_domain_id()
    ros2_environment(domain_id, tmp_path / 'ros_log')        # skips without a workspace
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        probe = rclpy.create_node('launch_probe', context=context)
        with spinning(context, probe):
            yield types.SimpleNamespace(
                probe=probe, env=lambda: ros2_environment(domain_id, tmp_path / 'ros_log'))
    finally:
        rclpy.try_shutdown(context=context)
