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
The rclpy side of ``gesture run``: construct a Graph's nodes in one context and spin them.

Nodes are built in the order given (gesture_node.ros.run.Graph.start_order: audio sources last,
after their subscribers) with ``parameter_overrides`` and one shared context, then spun by one
SingleThreadedExecutor (every callback of the graph is short, inference included; rclpy's
multi-threaded wait loop holds the interpreter lock most of the time and starves the driver
nodes' bus threads). A node that fails to build (GestureError: a missing model, a bad
parameter, a port that does not open) or reports ERROR on /diagnostics right after start (a
lifecycle driver whose configure failed) stops the run with that error, after the nodes built
so far are destroyed. The run ends after ``duration`` seconds, or ``ease-out`` seconds after
the audio_player says ``audio/done`` (the gesture node's stream timeout and ease to rest plus
the retarget jitter buffer), or at Ctrl-C / SIGTERM / an external shutdown. Nodes are destroyed
in reverse order (drivers turn torque off in their destroy_node) and the recording is closed.
"""

from dataclasses import dataclass, field
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from gesture_node.errors import GestureError
from gesture_node.ros.diagnostics import ERROR
from gesture_node.ros.nodes.recorder import RecorderNode
from gesture_node.ros.registry import NODE_TYPES

SPIN_S = 0.05
EASE_OUT_MARGIN_S = 0.5


@dataclass
class RunResult:
    """How a graph run went."""

    reason: str                       # 'duration', 'done', 'interrupted' or 'shutdown'
    seconds: float
    nodes: list
    recorded: dict = field(default_factory=dict)   # topic -> messages
    record_line: str = ''

    def summary(self):
        """Return one line for the terminal."""
        line = (f'gesture run: {len(self.nodes)} nodes ({", ".join(self.nodes)}) ran '
                f'{self.seconds:.1f} s, stopped: {self.reason}')
        return f'{line}; {self.record_line}' if self.record_line else line


def _parameter(node, name, default=0.0):
    return node.get_parameter(name).value if node.has_parameter(name) else default


def ease_out_s(nodes):
    """Seconds to keep running after audio/done: stream timeout + ease + jitter buffer."""
    seconds = EASE_OUT_MARGIN_S
    if 'gesture' in nodes:
        seconds += (_parameter(nodes['gesture'], 'stream_timeout_s')
                    + _parameter(nodes['gesture'], 'rest_ease_s'))
    if 'retarget' in nodes:
        seconds += _parameter(nodes['retarget'], 'delay_s')
    return seconds


def build_node(name, params, context):
    """Construct node ``name`` with ``params``; GestureError if it fails or reports ERROR."""
    overrides = [Parameter(key, value=value) for key, value in params.items()]
    node = NODE_TYPES[name].load()(context=context, parameter_overrides=overrides)
    diagnostics = getattr(node, 'diagnostics', None)
    if diagnostics is not None and diagnostics.level == ERROR:
        message = diagnostics.message
        node.destroy_node()
        raise GestureError(f'{name}: {message}')
    return node


class _DoneWatch:
    """audio/done (transient local, as the audio_player offers it) -> the time it said True."""

    def __init__(self, node):
        self.done_at = None
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Bool, 'audio/done', self._on_done, qos)

    def _on_done(self, msg):
        if msg.data and self.done_at is None:
            self.done_at = time.monotonic()


def run_graph(names, parameters, duration=None, record=None, context=None, stop=None):
    """
    Start the nodes ``names`` (in this order) with ``parameters`` {node: {name: value}}.

    Runs until the end (see the module docstring) and returns a RunResult.

    ``context``: an initialised rclpy Context to use (default: a new one, initialised here and
    shut down at the end). ``stop``: an optional threading.Event that ends the run when set.
    """
    own_context = context is None
    if own_context:
        context = rclpy.context.Context()
        rclpy.init(args=[], context=context)
    nodes, executor, recorder, runner = {}, None, None, None
    started = time.monotonic()
    reason, recorded, record_line = 'shutdown', {}, ''
    try:
        for name in names:
            nodes[name] = build_node(name, parameters.get(name, {}), context)
        runner = rclpy.create_node('gesture_run', context=context)
        done = _DoneWatch(runner)
        if record:
            recorder = RecorderNode(record, nodes, context=context)   # before any spin
        executor = SingleThreadedExecutor(context=context)
        for node in [runner, *nodes.values(), *([recorder] if recorder else [])]:
            executor.add_node(node)
        ease_out = ease_out_s(nodes)
        started = time.monotonic()
        while True:
            if not context.ok():
                reason = 'interrupted'
                break
            executor.spin_once(timeout_sec=SPIN_S)
            now = time.monotonic()
            if duration is not None and now - started >= duration:
                reason = 'duration'
                break
            if done.done_at is not None and now - done.done_at >= ease_out:
                reason = 'done'
                break
            if stop is not None and stop.is_set():
                reason = 'stopped'
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        reason = 'interrupted'
    except Exception:
        if context.ok():
            raise
        # The signal shut the context down while the executor was taking a message (rclpy
        # then raises from inside take_message): that is the stop itself, as in run_node.
        reason = 'interrupted'
    finally:
        seconds = time.monotonic() - started
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if recorder is not None:
            recorded = recorder.close()
            record_line = recorder.recorder.summary()
            recorder.destroy_node()
        for name, node in reversed(list(nodes.items())):
            try:    # one failing node must not keep the others (a driver's torque off) from it
                node.destroy_node()
            except Exception as e:  # whatever it was: report it and go on
                print(f'gesture run: destroying {name} failed: {e}', file=sys.stderr)
        if runner is not None:
            runner.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)
    return RunResult(reason, seconds, list(nodes), recorded, record_line)
