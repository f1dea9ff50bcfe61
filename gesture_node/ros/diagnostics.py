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
One DiagnosticStatus per node on /diagnostics, republished at a fixed period (1 Hz).

Usage in a node shell::

    self.diagnostics = DiagnosticsPublisher(self, 'capture', hardware_id='pulse')
    self.diagnostics.update(OK, 'capturing', overruns=0, rate_hz=15.0)

The status is named ``'<node name>: <name>'``, carries ``hardware_id`` and the values as
diagnostic_msgs/KeyValue strings. ``update`` only stores the latest state; a timer publishes
it every ``period`` seconds (and ``update(..., publish_now=True)`` publishes at once, for a
state change such as a lost device that should not wait for the next tick). Until the first
``update`` the status is STALE with message 'no data yet'.
"""

import threading

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue

from gesture_node.errors import GestureError

OK, WARN, ERROR, STALE = 0, 1, 2, 3
REFRESH_S = 0.25       # due(): values refreshed 4 times a second (published once a second)
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
TOPIC = '/diagnostics'


def _level_number(level):
    """Accept 0..3, the message byte constants, or a name: OK, WARN, ERROR, STALE."""
    if isinstance(level, (bytes, bytearray)) and len(level) == 1:
        level = level[0]
    elif isinstance(level, str):
        by_name = {v: k for k, v in LEVEL_NAMES.items()}
        if level.upper() not in by_name:
            raise GestureError(f'diagnostics: unknown level {level!r}, expected one of '
                               f'{", ".join(LEVEL_NAMES.values())}')
        level = by_name[level.upper()]
    if level not in LEVEL_NAMES:
        raise GestureError(f'diagnostics: unknown level {level!r}, expected 0..3')
    return int(level)


def format_value(value):
    """Render a diagnostic value as the KeyValue string (floats with 4 significant digits)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


class DiagnosticsPublisher:
    """Publish one node's DiagnosticStatus on /diagnostics every ``period`` seconds."""

    def __init__(self, node, name, hardware_id, period=1.0, callback_group=None):
        """Create the /diagnostics publisher and the timer on ``node``."""
        if not period > 0:
            raise GestureError(f'diagnostics: period must be > 0 s, got {period!r}')
        self.node = node
        self.name = f'{node.get_name()}: {name}'
        self.hardware_id = str(hardware_id)
        self._lock = threading.Lock()
        self._level = STALE
        self._message = 'no data yet'
        self._values = {}
        self._refresh_due = 0.0
        self._publisher = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self._timer = node.create_timer(period, self.publish, callback_group=callback_group)

    def due(self, now, urgent=False):
        """Whether a fast loop should refresh the values at ``now``: every REFRESH_S, or urgent."""
        if urgent or now >= self._refresh_due:
            self._refresh_due = now + REFRESH_S
            return True
        return False

    @property
    def level(self):
        """Return the current level number (OK, WARN, ERROR or STALE)."""
        return self._level

    @property
    def message(self):
        """Return the current one-line message."""
        return self._message

    def update(self, level, message, publish_now=False, **values):
        """Set the state to publish: level, one-line message, values (rendered as strings)."""
        with self._lock:
            self._level = _level_number(level)
            self._message = str(message)
            self._values = {key: format_value(value) for key, value in values.items()}
        if publish_now:
            self.publish()

    def set_hardware_id(self, hardware_id):
        """Change the hardware id (e.g. after reconnecting to another device)."""
        with self._lock:
            self.hardware_id = str(hardware_id)

    def status(self):
        """Return the current diagnostic_msgs/DiagnosticStatus."""
        with self._lock:
            return DiagnosticStatus(
                level=bytes([self._level]), name=self.name, message=self._message,
                hardware_id=self.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in self._values.items()])

    def publish(self):
        """Publish the current status now (the timer calls this every period)."""
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._publisher.publish(msg)

    def destroy(self):
        """Destroy the timer and the publisher."""
        self.node.destroy_timer(self._timer)
        self.node.destroy_publisher(self._publisher)
