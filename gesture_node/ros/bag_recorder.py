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
Record serialized ROS 2 messages to an MCAP rosbag2 bag with the ``rosbags`` writer (no ROS).

``McapRecorder('runs/demo.mcap')`` writes the rosbag2 bag folder ``runs/demo/`` holding
``demo.mcap`` and ``metadata.yaml`` (what ``ros2 bag record -s mcap -o runs/demo`` makes):
``ros2 bag info runs/demo`` and ``ros2 bag play runs/demo`` read the folder, Foxglove and the
``mcap`` tools open ``runs/demo/demo.mcap``, and ``gesture run --bag`` / ``rosbags`` read either.
A name without ``.mcap`` is the folder itself. Message types come from the ``rosbags`` ROS 2
Jazzy typestore plus audio_common's audio types (:func:`gesture_node.audio.bags.typestore`), which
also give the schemas (message definitions) that Foxglove needs. Messages are the CDR bytes a
raw rclpy subscription hands over, timestamped with their receive time, as rosbag2 does.
"""

import os
import pathlib
import threading

from gesture_node.audio import bags
from gesture_node.errors import GestureError

BAG_SUFFIX = '.mcap'


def bag_folder(output):
    """Return the bag folder for ``output`` (``NAME.mcap`` -> ``NAME``)."""
    path = pathlib.Path(os.fspath(output))
    if path.suffix == BAG_SUFFIX:
        path = path.with_suffix('')
    if not path.name:
        raise GestureError(f'--record: {output!r} is not a bag name')
    return path


def rosbags_qos(history, depth, reliability, durability, deadline_ns, lifespan_ns, liveliness,
                lease_ns, avoid_ros_namespace_conventions=False):
    """
    Build a rosbags Qos from plain values (enum names such as 'reliable', durations in ns).

    This is the offered QoS a bag stores per topic, so ``ros2 bag play`` offers it again.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def time(ns):
        return QosTime(sec=int(ns) // 1_000_000_000, nsec=int(ns) % 1_000_000_000)

    def member(enum, name):
        try:
            return enum[str(name).upper()]
        except KeyError:
            return enum.UNKNOWN if 'UNKNOWN' in enum.__members__ else enum.SYSTEM_DEFAULT

    return Qos(member(QosHistory, history), int(depth), member(QosReliability, reliability),
               member(QosDurability, durability), time(deadline_ns), time(lifespan_ns),
               member(QosLiveliness, liveliness), time(lease_ns),
               bool(avoid_ros_namespace_conventions))


class McapRecorder:
    """An MCAP rosbag2 bag being written: :meth:`add_topic`, :meth:`write`, :meth:`close`."""

    def __init__(self, output):
        """Create the bag folder (GestureError if it exists or cannot be made)."""
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
        self.folder = bag_folder(output)
        self.mcap_path = self.folder / f'{self.folder.name}{BAG_SUFFIX}'
        if self.folder.exists():
            raise GestureError(f'{self.folder} exists already: choose another --record name')
        self.typestore = bags.typestore()
        self._lock = threading.Lock()
        self._connections = {}
        self.counts = {}
        self.skipped = {}           # topic -> why it is not recorded
        try:
            self.folder.parent.mkdir(parents=True, exist_ok=True)
            self._writer = Writer(self.folder, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (OSError, WriterError) as e:
            raise GestureError(f'{self.folder}: cannot create the bag ({e})') from None
        self._open = True

    def knows(self, msgtype):
        """Tell whether the typestore has ``msgtype`` ('pkg/msg/Name')."""
        return msgtype in self.typestore.types

    def add_topic(self, topic, msgtype, offered_qos=()):
        """Register ``topic``; return False (and note why) when its type cannot be recorded."""
        with self._lock:
            if topic in self._connections:
                return True
            if not self.knows(msgtype):
                self.skipped[topic] = f'type {msgtype} is not in the typestore'
                return False
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(offered_qos))
            self.counts[topic] = 0
            return True

    @property
    def topics(self):
        """Return the recorded topics: {topic: message type}."""
        return {topic: c.msgtype for topic, c in self._connections.items()}

    def write(self, topic, timestamp_ns, data):
        """Write one serialized (CDR) message of a registered topic."""
        with self._lock:
            if not self._open:
                return
            self._writer.write(self._connections[topic], int(timestamp_ns), bytes(data))
            self.counts[topic] += 1

    def close(self):
        """Finish the MCAP file and metadata.yaml; return {topic: message count}."""
        with self._lock:
            if self._open:
                self._open = False
                self._writer.close()
        return dict(self.counts)

    def summary(self):
        """Return one line: messages, topics and where the bag is."""
        total = sum(self.counts.values())
        return (f'recorded {total} messages on {len(self.counts)} topics to {self.folder}/ '
                f'({self.mcap_path})')
