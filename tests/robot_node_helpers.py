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

"""Helpers of the robot-side node tests: spin nodes in a thread, collect messages, wait."""

import contextlib
import pathlib
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
import yaml

from gesture_node.ros import run

# Best-effort like the sensor-data profile the audio/mfcc publishers offer, with a queue deep
# enough that a test's slow spin on a loaded machine does not drop messages (depth 5 does).
DEEP_SENSOR_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


# Timeouts of wait_until are the time something must happen within on a quiet machine; they are
# stretched by this factor so a loaded one (CPU hogs beside the suite) still gets there. Only a
# failing test waits the longer time.
LOAD_MARGIN = 3.0


def wait_until(condition, timeout, step=0.01):
    """Poll ``condition()`` until it is true (return True) or LOAD_MARGIN x ``timeout`` s pass."""
    deadline = time.monotonic() + LOAD_MARGIN * timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step)
    return bool(condition())


@contextlib.contextmanager
def spinning(context, *nodes):
    """
    Spin ``nodes`` on a background thread; stop it, then destroy the nodes.

    One spin_once at a time on a SingleThreadedExecutor: when the thread has stopped no
    callback is in flight, so the shutdown that follows races with nothing.
    """
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield executor
    finally:
        stop.set()
        thread.join(timeout=10.0)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


class Collector:
    """Keep every message that arrives on one topic (thread-safe)."""

    def __init__(self, node, msg_type, topic, qos=10):
        self.messages = []
        self._lock = threading.Lock()
        self.subscription = node.create_subscription(msg_type, topic, self._on_message, qos)

    def _on_message(self, msg):
        with self._lock:
            self.messages.append((time.monotonic(), msg))

    def received(self):
        """Return the messages so far (oldest first)."""
        with self._lock:
            return [msg for _, msg in self.messages]

    def since(self, t):
        """Return the messages that arrived at or after monotonic time ``t``."""
        with self._lock:
            return [msg for at, msg in self.messages if at >= t]

    def last(self):
        """Return the latest message, or None."""
        with self._lock:
            return self.messages[-1][1] if self.messages else None


class DiagnosticsCollector(Collector):
    """/diagnostics, filtered to one status name."""

    def __init__(self, node, name):
        super().__init__(node, DiagnosticArray, '/diagnostics')
        self.name = name

    def statuses(self):
        """Return every status named ``self.name`` so far, oldest first."""
        return [s for msg in self.received() for s in msg.status if s.name == self.name]

    def last_status(self):
        """Return the latest status named ``self.name``, or None."""
        found = self.statuses()
        return found[-1] if found else None


def values(status):
    """Return a DiagnosticStatus's KeyValues as a dict."""
    return {kv.key: kv.value for kv in status.values}


def overrides(**params):
    """Return parameter_overrides for a node from keyword arguments."""
    return [Parameter(name, value=value) for name, value in params.items()]


def probe_node(context, name='probe'):
    """Create a plain node for publishing and subscribing in a test."""
    return rclpy.create_node(name, context=context)


CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'


def config_parameters(node_name):
    """Return the ros__parameters of config/NODE_NAME.yaml as a dict of (type, value)."""
    with open(CONFIG / f'{node_name}.yaml') as f:
        data = yaml.safe_load(f)
    assert list(data) == [f'/**/{node_name}'], f'config/{node_name}.yaml is for {list(data)}'
    return {k: (type(v), v) for k, v in run.node_parameters(data, node_name).items()}


def declared_defaults(params):
    """Return a node's Param defaults as a dict of (type, value)."""
    return {p.name: (type(p.default), p.default) for p in params}
