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
The recorder of ``gesture run --record``: every topic the graph's nodes publish -> MCAP bag.

A thin shell around gesture_node.ros.bag_recorder.McapRecorder. Built after the graph's nodes and
before anything spins, it subscribes at once to every publisher those node objects hold
(``Node.publishers``): in one process a subscription made then is matched before the first
message goes out, so nothing is lost to discovery. Topics that appear later, or that rcl
publishes itself (/rosout), are found through the graph (``get_publisher_names_and_types_by_node``)
every ``DISCOVERY_S``. Subscriptions are ``raw=True``, so messages are written as the CDR bytes
they arrived in, stamped with their receive time on this node's clock. Their QoS follows the
publishers: best effort if any publisher is, transient local if all are (robot_description,
audio/done), a deep keep-last history so bursts of frames are kept. The publishers' QoS goes
into the bag as the topic's offered QoS. ``close`` first writes what is still queued.
"""

import importlib
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from gesture_node.ros.bag_recorder import McapRecorder, rosbags_qos

DISCOVERY_S = 0.25
DEPTH = 1000
DRAIN_QUIET_S = 0.1     # close: queued messages are written until none came for this long
DRAIN_LIMIT_S = 2.0


def message_class(msgtype):
    """Import the rclpy message class of 'pkg/msg/Name'; None if it is not installed."""
    package, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError):
        return None


def message_type_name(kind):
    """Return 'pkg/msg/Name' of an rclpy message class."""
    return f'{kind.__module__.split(".")[0]}/msg/{kind.__name__}'


def _offered(q):
    return rosbags_qos(q.history.name, q.depth, q.reliability.name, q.durability.name,
                       q.deadline.nanoseconds, q.lifespan.nanoseconds, q.liveliness.name,
                       q.liveliness_lease_duration.nanoseconds,
                       q.avoid_ros_namespace_conventions)


def subscription_qos(offered):
    """Return the QoS that receives from every one of the ``offered`` publisher profiles."""
    best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        depth=DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Subscribe raw to the topics of the graph's ``nodes`` {name: Node} and write them."""

    def __init__(self, output, nodes, **kwargs):
        """Create the bag (GestureError if it exists) and subscribe to the nodes' publishers."""
        super().__init__('gesture_recorder', **kwargs)
        self.recorder = McapRecorder(output)
        self.node_names = list(nodes)
        self._subscriptions_by_topic = {}
        self.subscribe_publishers_of(nodes.values())
        self.discover()
        self.timer = self.create_timer(DISCOVERY_S, self.discover)

    def subscribe_publishers_of(self, nodes):
        """Subscribe to every topic the (in-process) ``nodes`` have publishers for."""
        by_topic = {}
        for node in nodes:
            for publisher in node.publishers:
                kind, qos = by_topic.setdefault(publisher.topic_name, (publisher.msg_type, []))
                qos.append(publisher.qos_profile)
        for topic, (kind, offered) in by_topic.items():
            self._subscribe(topic, message_type_name(kind), kind, offered)

    def topics_of_graph(self):
        """Return {topic: type} of everything the graph's nodes publish now (discovery)."""
        topics = {}
        for name in self.node_names:
            try:
                found = self.get_publisher_names_and_types_by_node(name, self.get_namespace())
            except Exception:   # rclpy raises NodeNameNonExistentError while a node starts
                continue
            for topic, types in found:
                topics.setdefault(topic, types[0])
        return topics

    def discover(self):
        """Subscribe to the graph's topics not yet recorded."""
        for topic, msgtype in self.topics_of_graph().items():
            if topic in self._subscriptions_by_topic or topic in self.recorder.skipped:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            kind = message_class(msgtype)
            if kind is None:
                self.recorder.skipped[topic] = f'message type {msgtype} is not installed'
                continue
            self._subscribe(topic, msgtype, kind, [p.qos_profile for p in publishers])

    def _subscribe(self, topic, msgtype, kind, offered):
        if topic in self._subscriptions_by_topic:
            return
        if not self.recorder.add_topic(topic, msgtype, [_offered(q) for q in offered]):
            return
        self._subscriptions_by_topic[topic] = self.create_subscription(
            kind, topic, self._writer_for(topic), subscription_qos(offered), raw=True)

    def _writer_for(self, topic):
        def write(data):
            self.recorder.write(topic, self.get_clock().now().nanoseconds, data)
        return write

    def close(self):
        """
        Write what is still queued, stop recording and finish the bag; return the counts.

        Call it once nothing else spins this node (its queued messages are taken here).
        """
        self.destroy_timer(self.timer)
        self._drain()
        for subscription in self._subscriptions_by_topic.values():
            self.destroy_subscription(subscription)
        self._subscriptions_by_topic.clear()
        return self.recorder.close()

    def _drain(self):
        if not self.context.ok():
            return
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        deadline = time.monotonic() + DRAIN_LIMIT_S
        try:
            while time.monotonic() < deadline:
                before = sum(self.recorder.counts.values())
                executor.spin_once(timeout_sec=DRAIN_QUIET_S)
                if sum(self.recorder.counts.values()) == before:
                    break
        finally:
            executor.remove_node(self)
            executor.shutdown(timeout_sec=1.0)
