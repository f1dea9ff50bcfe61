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

"""The benchmarks' observers: rclpy nodes, each in a context of its own, noting what arrives."""

import threading
import time

import numpy as np

from gesture_node.errors import GestureError

TOPICS = ('gesture/body', 'gesture/hands', 'gesture/face')


class SpinningProbe:
    """
    A node in an rclpy context of its own on ``domain_id``, spun by a thread: a bench's observer.

    Subclasses create their subscriptions in ``subscribe()`` (called before spinning starts)
    and keep what they record under ``self._lock``.
    """

    def __init__(self, domain_id, name, what):
        """Start the context and the node, subscribe, spin; ``what`` names the bench in errors."""
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
        except ImportError as e:
            raise GestureError(f'{what}: needs ROS 2 (rclpy and the standard messages): '
                               f'{e}') from None
        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self._lock = threading.Lock()
        try:
            self.subscribe()
        except ImportError as e:
            raise GestureError(f'{what}: needs ROS 2 (rclpy and the standard messages): '
                               f'{e}') from None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)
        self._thread.start()

    def subscribe(self):
        """Create the subscriptions on ``self.node``."""
        raise NotImplementedError

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        """Stop spinning, destroy the node and shut the context down."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class Probe(SpinningProbe):
    """A node that records the arrival of every gesture frame and the latest diagnostics."""

    def __init__(self, domain_id):
        """Start the probe on ``domain_id``."""
        super().__init__(domain_id, 'graph_bench_probe', 'graph bench')

    def subscribe(self):
        """Gesture frames and /diagnostics."""
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        self.arrivals = {}
        self.diagnostics = {}
        for topic, kind in zip(TOPICS, (PoseArray, PoseArray, JointState)):
            self.node.create_subscription(kind, topic, self._recorder(topic), qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self.reset()

    def _recorder(self, topic):
        def record(msg):
            now = time.time()
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            with self._lock:
                self.arrivals[topic].append((now, stamp))
        return record

    def _on_diagnostics(self, msg):
        with self._lock:
            for status in msg.status:
                self.diagnostics[status.name] = (
                    status.message, {kv.key: kv.value for kv in status.values})

    def reset(self):
        """Forget what was recorded."""
        with self._lock:
            self.arrivals = {topic: [] for topic in TOPICS}
            self.diagnostics = {}

    def frames_seen(self):
        """Return how many gesture/body frames arrived since the last reset."""
        with self._lock:
            return len(self.arrivals[TOPICS[0]])

    def snapshot(self):
        """Return ({topic: (arrival times, stamps)}, {status name: (message, values)})."""
        with self._lock:
            arrivals = {t: tuple(np.array(c, np.float64).reshape(-1, 2).T)
                        for t, c in self.arrivals.items()}
            return arrivals, dict(self.diagnostics)


class CommandProbe(SpinningProbe):
    """A node in this process noting every joint_commands and joint_states message's arrival."""

    def __init__(self, domain_id):
        """Start the probe on ``domain_id``."""
        super().__init__(domain_id, 'robot_graph_bench_probe', 'robot graph bench')

    def subscribe(self):
        """joint_commands and joint_states, reliable."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.commands, self.states = [], []
        self.node.create_subscription(JointState, 'joint_commands', self._on_command, qos)
        self.node.create_subscription(JointState, 'joint_states', self._on_state, qos)

    def _on_command(self, msg):
        now = time.time()
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self.commands.append((now, stamp, msg.position))

    def _on_state(self, msg):
        now = time.time()
        with self._lock:
            self.states.append(now)

    def seen(self):
        """Return (joint_commands, joint_states) messages received so far."""
        with self._lock:
            return len(self.commands), len(self.states)

    def moving(self):
        """Whether the latest joint_commands differ from the first (the robot was moved)."""
        with self._lock:
            return len(self.commands) > 1 and \
                list(self.commands[-1][2]) != list(self.commands[0][2])

    def record(self):
        """Return (receipts, stamps, positions (n x joints), joint_states receipts) arrays."""
        with self._lock:
            commands, states = list(self.commands), list(self.states)
        width = max((len(p) for _, _, p in commands), default=0)
        positions = np.array([list(p) for _, _, p in commands if len(p) == width], np.float64)
        full = [c for c in commands if len(c[2]) == width]
        received = np.array([c[0] for c in full], np.float64)
        stamps = np.array([c[1] for c in full], np.float64)
        return received, stamps, positions.reshape(len(full), width), np.array(states)
