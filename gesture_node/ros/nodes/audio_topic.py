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
The ``audio_topic`` node: live audio_common_msgs audio on a topic -> audio/mfcc at 15 Hz.

A thin shell around gesture_node.audio.topic.TopicAudio, for a robot whose microphone driver
(audio_common's ``audio_capture``) or TTS already publishes its audio: it subscribes to
``audio`` (audio_common_msgs/AudioData), or with ``stamped`` to ``audio_stamped``
(AudioDataStamped, whose header stamps become the MFCC stamps), and to ``audio_info``
(AudioInfo: coding_format wave or mp3, sample_format, channels, sample_rate; audio_capture
publishes it at its start and every 5 s). Until the first AudioInfo the audio is held (up to
MAX_HELD chunks), unless ``coding_format`` (with ``sample_format``, ``channels``,
``sample_rate``) says what to assume; an AudioInfo always wins. Each audio/mfcc message holds
the rows that completed with one chunk, stamped like the microphone's (the audio time of its
first row). An unsupported format is an ERROR on /diagnostics (``audio_topic: input``) and one
log line naming what is supported; its audio is dropped and the node keeps running until a
supported AudioInfo comes.

audio_common_msgs (a ROS package, not on PyPI) is imported when the node is made, so that the
rest of the package imports without it.
"""

from collections import deque

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import Image

from gesture_node.audio import topic as audio_topic
from gesture_node.audio.dsp import db_to_gain
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import messages
from gesture_node.ros.diagnostics import DiagnosticsPublisher, ERROR, OK, WARN
from gesture_node.ros.shell import declare, live_features_param, mfcc_deltas_param, Param
from gesture_node.ros.shell import run_node

AUDIO_DEPTH = 100        # reliable, deeper than audio_capture's publishers (10)
MAX_HELD = 500           # chunks kept while no format is known (the oldest go first)
POLL_S = 0.02            # decoded mp3 audio and the end of an utterance are looked for
REPORT_S = 0.25         # diagnostics values refreshed this often (published at 1 Hz)


def _coding(value):
    if value and value.strip().lower() not in audio_topic.CODINGS:
        return f"coding_format must be '', wave or mp3, got {value!r}"
    return None


PARAMS = (
    Param('stamped', False, 'subscribe to audio_stamped (AudioDataStamped: its header stamps '
          'time the MFCC) instead of audio (AudioData: arrival times)', read_only=True),
    Param('coding_format', '', "format assumed until an AudioInfo arrives: wave or mp3 ('' = "
          'hold the audio until audio_info says)', read_only=True, check=_coding),
    Param('sample_format', 'S16LE', 'PCM sample format assumed with coding_format wave',
          read_only=True),
    Param('channels', 1, 'channels assumed (averaged to mono)', integer=(1, 32), read_only=True),
    Param('sample_rate', 16000, 'sample rate assumed (Hz); resampled to 16 kHz',
          integer=(8000, 192000), read_only=True),
    Param('gain_db', 0.0, 'fixed input gain (dB)', floating=(-60.0, 60.0)),
    Param('vad_threshold_db', -40.0, 'voice activity threshold (dBFS of 20 ms frames)',
          floating=(-120.0, 0.0)),
    Param('gap_s', audio_topic.DEFAULT_GAP_S,
          'no audio for this long (or a stamp this far off) ends an utterance: its MFCC is '
          'flushed', floating=(0.05, 60.0), read_only=True),
    mfcc_deltas_param(),
    live_features_param(),
    Param('frame_id', 'audio', 'header.frame_id of audio/mfcc', read_only=True),
)


class AudioTopicNode(Node):
    """Publish audio/mfcc from audio_common_msgs audio on a topic."""

    def __init__(self, **kwargs):
        """Declare the parameters, subscribe to the audio and its AudioInfo."""
        super().__init__('audio_topic', **kwargs)
        try:
            from audio_common_msgs.msg import AudioData, AudioDataStamped, AudioInfo
        except ImportError:
            raise GestureError('the audio_topic node needs the ROS package audio_common_msgs '
                               '(rosdep install, or make ros)') from None
        values = declare(self, PARAMS, self._apply)
        self.frame_id = values['frame_id']
        self.stream = audio_topic.TopicAudio(values['gain_db'], values['vad_threshold_db'],
                                             values['gap_s'],
                                             front_end=runtime.resolve_live_front_end(
                                                 values['deltas'], values['features']))
        self.problem = ''
        self.dropped = 0
        self.messages_sent = 0
        self._held = deque(maxlen=MAX_HELD)
        self._reported = None
        self._reported_at = None
        if values['coding_format']:
            self._use(audio_topic.AudioFormat.checked(
                values['coding_format'], values['sample_format'], values['channels'],
                values['sample_rate']), 'parameters')
        group = MutuallyExclusiveCallbackGroup()
        self.publisher = self.create_publisher(Image, 'audio/mfcc', qos_profile_sensor_data)
        reliable = QoSProfile(depth=AUDIO_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        if values['stamped']:
            self.topic = 'audio_stamped'
            self.create_subscription(AudioDataStamped, self.topic, self._on_stamped, reliable,
                                     callback_group=group)
        else:
            self.topic = 'audio'
            self.create_subscription(AudioData, self.topic, self._on_audio, reliable,
                                     callback_group=group)
        self.create_subscription(AudioInfo, 'audio_info', self._on_info, 1,
                                 callback_group=group)
        self.diagnostics = DiagnosticsPublisher(self, 'input', self.topic, callback_group=group)
        self.timer = self.create_timer(POLL_S, self._tick, callback_group=group)
        self._report()

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, name, value):
        if name == 'gain_db':
            self.stream.gain = db_to_gain(value)
        elif name == 'vad_threshold_db':
            self.stream.vad.threshold_db = float(value)

    def _use(self, fmt, source):
        self._publish(self.stream.set_format(fmt))
        self.problem = ''
        self.get_logger().info(f'{self.topic}: {fmt.describe()} (from {source})')

    def _on_info(self, msg):
        try:
            fmt = audio_topic.AudioFormat.checked(msg.coding_format, msg.sample_format,
                                                  msg.channels, msg.sample_rate)
        except GestureError as e:
            if str(e) != self.problem:
                self.get_logger().error(f'{self.topic}: {e}; dropping its audio')
                self.problem = str(e)
                self._publish(self.stream.end_segment())
                self.stream.format = None
            self._report()
            return
        if fmt != self.stream.format:
            self._use(fmt, 'audio_info')
        while self._held:
            self._push(*self._held.popleft())
        self._report()

    def _on_audio(self, msg):
        self._receive(msg.data, None)

    def _on_stamped(self, msg):
        self._receive(msg.audio.data, messages.stamp_to_time(msg.header.stamp))

    def _receive(self, data, stamp):
        if self.problem:
            self.dropped += 1
        elif self.stream.format is None:
            if len(self._held) == self._held.maxlen:
                self.dropped += 1
            self._held.append((data, self._now(), stamp))
        else:
            self._push(data, self._now(), stamp)

    def _push(self, data, arrival, stamp):
        try:
            self._publish(self.stream.push(data, arrival, stamp))
        except GestureError as e:                  # ffmpeg gave up on the stream
            self.get_logger().error(f'{self.topic}: {e}')
            self.problem = str(e)

    def _publish(self, blocks):
        for rows, first_row_time in blocks:
            self.publisher.publish(messages.mfcc_to_image(rows, first_row_time, self.frame_id))
            self.messages_sent += 1

    def _tick(self):
        if self.stream.format is not None:
            self._publish(self.stream.poll(self._now()))
        self._report()

    def _report(self):
        s, now = self.stream, self._now()
        if self.problem:
            level, text = ERROR, self.problem
        elif s.format is None:
            level, text = WARN, 'waiting for audio_info'
        else:
            level, text = OK, 'speech' if s.vad.active else f'{s.format.describe()}'
        state = (level, text)
        if state == self._reported and self._reported_at is not None and (
                0.0 <= now - self._reported_at < REPORT_S):
            return
        self._reported_at = now
        self.diagnostics.update(level, text, publish_now=state != self._reported,
                                format=s.format.describe() if s.format else '',
                                chunks=s.chunks, held=len(self._held), dropped=self.dropped,
                                frames=s.frames_out, utterances=s.segments,
                                messages=self.messages_sent, vad_active=s.vad.active,
                                level_dbfs=round(s.vad.level_db, 1))
        self._reported = state

    def destroy_node(self):
        """Stop the decoder, then destroy the node."""
        self.stream.close()
        super().destroy_node()


def main(args=None):
    """Run the audio_topic node."""
    return run_node(AudioTopicNode, 'audio_topic', args)


if __name__ == '__main__':
    raise SystemExit(main())
