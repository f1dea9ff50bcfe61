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
The ``microphone`` node: live capture (sounddevice) -> audio/mfcc, 28 features at 15 Hz.

A thin shell around gesture_node.audio.capture.LiveCapture. Each message holds the MFCC rows
that completed since the last one (usually one), stamped with the audio time of its first
row: the ROS clock when the stream started (refined with PortAudio's timing, see
LiveCapture) + sample index / rate. audio/mfcc is best-effort (sensor data QoS).

Level: ``gain_db`` is a fixed gain; ``agc`` adds a slow running loudness normaliser (live
audio cannot be normalised as a whole file is: the running estimate of the speech level
follows the VAD's speech blocks with a 3 s time constant, aiming at the offline -20 dBFS).
``vad_threshold_db`` sets the energy voice activity detector (hysteresis 6 dB, 60 ms
attack, 400 ms release) that diagnostics report and the AGC listens to.

When the device disappears (it fails to open, the stream ends, or no audio arrives for
``stall_s``) the node keeps running, reports ERROR on /diagnostics and tries to reopen it
every ``reconnect_s`` seconds, doubling up to ``reconnect_max_s``; it recovers when the device
is back.

Cost: audio is processed and published by a thread of the node's own that sleeps until the
next capture block arrives (:meth:`LiveCapture.wait`), so rclpy's executor, whose wake was most
of what a 50 Hz timer cost, wakes only for the diagnostics and parameters. Diagnostics values
are refreshed REPORT_S apart, or at once when the state changes (the node's CPU share is a
node benchmark figure in the README). An error in that thread ends the node as an error in a
callback would: the executor's watchdog timer raises it.
"""

import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from gesture_node.audio import capture
from gesture_node.model import runtime
from gesture_node.ros import messages
from gesture_node.ros.diagnostics import DiagnosticsPublisher, ERROR, OK, WARN
from gesture_node.ros.shell import declare, live_features_param, mfcc_deltas_param, Param
from gesture_node.ros.shell import run_node

REPORT_S = 0.25          # diagnostics values refreshed this often (published at 1 Hz)
WATCH_S = 0.05           # the capture thread watches the device this often without audio
WATCHDOG_S = 0.5         # the executor checks the capture thread this often

PARAMS = (
    Param('device', '', "PortAudio input device: name, index, or '' for the default ('pulse' "
          'reaches PulseAudio; PULSE_SOURCE picks its source)', read_only=True),
    Param('sample_rate', 48000, 'capture rate (Hz); resampled to 16 kHz',
          integer=(8000, 192000), read_only=True),
    Param('channels', 1, 'captured channels (averaged to mono)', integer=(1, 32),
          read_only=True),
    Param('block_ms', 20.0, 'capture block (ms)', floating=(2.0, 500.0), read_only=True),
    Param('latency_ms', capture.DEFAULT_LATENCY_MS, "PortAudio's suggested input latency (ms): "
          'the capture buffer, so part of the end-to-end latency', floating=(1.0, 2000.0),
          read_only=True),
    Param('gain_db', 0.0, 'fixed input gain (dB)', floating=(-60.0, 60.0)),
    Param('agc', False, 'running loudness normaliser (slow AGC towards -20 dBFS of speech)'),
    Param('vad_threshold_db', -40.0, 'voice activity threshold (dBFS of 20 ms frames)',
          floating=(-120.0, 0.0)),
    Param('reconnect_s', 1.0, 'first retry after the device is lost (s), doubling',
          floating=(0.05, 600.0), read_only=True),
    Param('reconnect_max_s', 8.0, 'longest wait between retries (s)',
          floating=(0.05, 3600.0), read_only=True),
    Param('stall_s', 1.0, 'no audio for this long = device lost (s)', floating=(0.1, 60.0),
          read_only=True),
    mfcc_deltas_param(),
    live_features_param(),
    Param('frame_id', 'microphone', 'header.frame_id of audio/mfcc', read_only=True),
)


class MicrophoneNode(Node):
    """Publish audio/mfcc from a live input device."""

    def __init__(self, **kwargs):
        """Declare the parameters, open the device, start the capture thread."""
        super().__init__('microphone', **kwargs)
        values = declare(self, PARAMS, self._apply)
        self.frame_id = values['frame_id']
        self.capture = capture.LiveCapture(
            device=values['device'], sample_rate=values['sample_rate'],
            channels=values['channels'], block_ms=values['block_ms'],
            gain_db=values['gain_db'], agc=values['agc'],
            vad_threshold_db=values['vad_threshold_db'], latency_ms=values['latency_ms'],
            reconnect_s=values['reconnect_s'], reconnect_max_s=values['reconnect_max_s'],
            stall_s=values['stall_s'], clock=self._now,
            front_end=runtime.resolve_live_front_end(values['deltas'], values['features']))
        self.publisher = self.create_publisher(Image, 'audio/mfcc', qos_profile_sensor_data)
        group = MutuallyExclusiveCallbackGroup()
        self.diagnostics = DiagnosticsPublisher(self, 'capture', values['device'] or 'default',
                                                callback_group=group)
        self.messages_sent = 0
        self._state = None
        self._reported_at = None
        self.capture.start()
        self._stopping = threading.Event()
        self._failure = None
        self._worker = threading.Thread(target=self._capture_loop, name='microphone capture',
                                        daemon=True)
        self._worker.start()
        self.watchdog = self.create_timer(WATCHDOG_S, self._check_worker, callback_group=group)

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, name, value):
        if name == 'gain_db':
            self.capture.gain = 10.0 ** (value / 20.0)
        elif name == 'agc':
            self.capture.set_agc(value)
        elif name == 'vad_threshold_db':
            self.capture.vad.threshold_db = float(value)

    def _capture_loop(self):
        """Process and publish audio as it arrives, until the node stops (its own thread)."""
        try:
            while not self._stopping.is_set():
                self.capture.wait(WATCH_S)
                if not self._stopping.is_set():
                    self._tick()
        except Exception as e:  # any error: the executor raises it (_check_worker)
            if not self._stopping.is_set() and self.context.ok():   # not a shutdown's
                self._failure = e

    def _check_worker(self):
        """Raise, in the executor, what ended the capture thread (as a failed callback would)."""
        if self._failure is not None:
            raise self._failure

    def _tick(self):
        for rows, stamp in self.capture.poll():
            self.publisher.publish(messages.mfcc_to_image(rows, stamp, self.frame_id))
            self.messages_sent += 1
        self._report()

    def _report(self):
        c = self.capture
        changed = c.state != self._state
        now = self._now()
        if not changed and self._reported_at is not None and (
                0.0 <= now - self._reported_at < REPORT_S):
            return
        self._reported_at = now
        if changed:
            log = self.get_logger()
            if c.state == 'lost':
                log.error(f'{c.last_error}; retrying in {c.retry_in:.1f} s')
            elif c.state == 'running':
                log.info(f'capturing from {c.device or "the default device"} at '
                         f'{c.sample_rate} Hz')
            self._state = c.state
        stats = c.stats()
        if c.state == 'lost':
            level, text = ERROR, f'device lost: {c.last_error}'
            stats['retry_in_s'] = round(c.retry_in, 2)
        elif c.state == 'running' and c.frame_rate and abs(c.frame_rate - 15.0) > 1.5:
            level, text = WARN, f'MFCC at {c.frame_rate:.1f} Hz, expected 15'
        elif c.state == 'running':
            level, text = OK, 'speech' if c.vad_active else 'capturing (no speech)'
        else:
            level, text = WARN, f'device {c.state}'
        self.diagnostics.update(level, text, publish_now=changed, messages=self.messages_sent,
                                **stats)

    def destroy_node(self):
        """Stop the capture thread, close the device, then destroy the node."""
        self._stopping.set()
        self._worker.join(timeout=5.0)
        self.capture.close()
        super().destroy_node()


def main(args=None):
    """Run the microphone node."""
    return run_node(MicrophoneNode, 'microphone', args)


if __name__ == '__main__':
    raise SystemExit(main())
