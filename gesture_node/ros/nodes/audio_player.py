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
The ``audio_player`` node: audio known ahead (file, TTS, rosbag2) -> audio/mfcc, scheduled.

A thin shell around gesture_node.audio.schedule.ScheduledFeed (and AudioOutput with
``play_audio``). Exactly one of ``file``, ``say`` and ``bag`` names the source.

Start: the node first waits until audio/mfcc has ``wait_for_subscribers`` subscribers (matched
for 0.3 s, schedule.StartGate), at most ``wait_for_subscribers_timeout_s`` (then it starts
anyway, with a warning). Under ``ros2 launch`` every node is a process of its own and discovery
takes a while: without the wait, the first blocks (best effort, not kept for late joiners)
would be gone before the gesture node is matched. Under ``gesture run`` the gesture node is
built before the player in the same process, so the wait is over after the 0.3 s settle.
Audio time 0, the start time, is the node clock then + ``start_delay_s``; from there the
audio clock runs at ``rate`` times the node clock.

MFCC blocks are stamped with the audio time of their first row and published ``lead_s``
(audio-clock seconds) before it. A scheduled gesture node emits frame t once it has the rows up
to its lookahead past t (gesture_stream.scheduled_lookahead_s of its model card: receptive field
+ centred smoothing), so its frames leave ``lead_s`` minus that before their stamps: ``lead_s``
is that lookahead plus a margin for the 200 ms target and for a stalled process.

With ``play_audio`` the sound card starts the audio at the start time. With ``publish_clock``
the audio clock goes out on /clock from the start on (for a graph with use_sim_time; this node
itself must run on the system clock). Without it, a rate other than 1 stamps the frames on an
audio clock that runs away from the node clock, as ``ros2 bag play --rate`` without
``--clock`` does. Blocks are released on a timer at twice the row rate (100 Hz with
``publish_clock``, the /clock rate).

``features`` says what the rows are: the 28 MFCC columns, or with ``mfcc+prosody`` the 4
prosody channels after them (gesture_node.audio.front_end), as the gesture node's model reads;
'auto' follows the bundled scheduled model, and ``ros2 launch`` / ``gesture run`` set it from the
card of the model they give the gesture node.

``audio/done`` (std_msgs/Bool, reliable, transient local) is False while playing and True
once a non-looping source has been sent and has played to its end.
"""

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import Bool

from gesture_node import frames
from gesture_node.audio import front_end
from gesture_node.audio.bags import SAMPLE_FORMATS
from gesture_node.audio.playback import AudioOutput
from gesture_node.audio.schedule import load_source, ScheduledFeed, StartGate
from gesture_node.errors import GestureError
from gesture_node.ros import messages
from gesture_node.ros.diagnostics import DiagnosticsPublisher, OK, WARN
from gesture_node.ros.shell import declare, one_of, Param, run_node

CLOCK_TICK_S = 0.01     # /clock period (and the publishing period with publish_clock)
MAX_TICK_S = 0.05


def _sample_format(value):
    if value and value.upper() not in SAMPLE_FORMATS:
        return f'bag_sample_format must be one of {", ".join(SAMPLE_FORMATS)}, got {value!r}'
    return None


def _coding(value):
    if value and value.lower() not in ('wave', 'wav', 'mp3'):
        return f"bag_coding must be 'wave' or 'mp3', got {value!r}"
    return None


PARAMS = (
    Param('file', '', 'audio file to play (WAV, FLAC, OGG, MP3, any rate)', read_only=True),
    Param('say', '', 'text to speak with espeak-ng', read_only=True),
    Param('voice', 'en-us', 'espeak-ng voice for say', read_only=True),
    Param('bag', '', 'rosbag2 folder (MCAP or sqlite3) with audio_common audio',
          read_only=True),
    Param('bag_topic', '', 'audio topic in the bag (empty: its only one)', read_only=True),
    Param('bag_sample_rate', 0, 'sample rate of bag audio without an AudioInfo topic '
          '(0: from AudioInfo)', integer=(0, 384000), read_only=True),
    Param('bag_channels', 0, 'channels of bag audio without AudioInfo (0: from AudioInfo, '
          'else 1)', integer=(0, 64), read_only=True),
    Param('bag_sample_format', '', 'sample format without AudioInfo (S16LE, F32LE, ...)',
          read_only=True, check=_sample_format),
    Param('bag_coding', '', "coding without AudioInfo: 'wave' or 'mp3'", read_only=True,
          check=_coding),
    Param('play_audio', False, 'play the audio through the sound card in sync',
          read_only=True),
    Param('audio_device', '', "PortAudio output device for play_audio ('' = default)",
          read_only=True),
    Param('rate', 1.0, 'playback speed factor', floating=(0.05, 20.0), read_only=True),
    Param('loop', False, 'repeat the source forever', read_only=True),
    Param('lead_s', 6.5, 'publish MFCC this far (audio-clock s) ahead of its stamp (the '
          "model's scheduled lookahead + a margin)", floating=(0.0, 60.0),
          read_only=True),
    Param('publish_clock', False, 'publish /clock from the audio clock', read_only=True),
    Param('start_delay_s', 0.5, 'audio time 0 = start (subscribers there) + this (s)',
          floating=(0.0, 3600.0), read_only=True),
    Param('wait_for_subscribers', 1, 'start once audio/mfcc has this many subscribers (0: at '
          'once)', integer=(0, 1000), read_only=True),
    Param('wait_for_subscribers_timeout_s', 10.0, 'start anyway after waiting this long for '
          'them (s)', floating=(0.0, 3600.0), read_only=True),
    Param('frame_id', 'audio', 'header.frame_id of audio/mfcc', read_only=True),
    Param('features', 'auto', "rows to publish: 'mfcc', 'mfcc+prosody' (28 MFCC + 4 prosody "
          "channels) or 'auto' = what the model a scheduled gesture node loads by default "
          'reads', read_only=True, check=one_of('features', front_end.CHOICES)),
)


class AudioPlayerNode(Node):
    """Publish a known audio source's MFCC ahead of its audio clock."""

    def __init__(self, **kwargs):
        """Load the source (GestureError if it is unusable) and schedule it."""
        super().__init__('audio_player', **kwargs)
        values = declare(self, PARAMS)
        if values['publish_clock'] and self.get_parameter('use_sim_time').value:
            raise GestureError('audio_player: publish_clock needs the node on the system '
                               'clock (use_sim_time false)')
        self.source = load_source(
            file=values['file'], say=values['say'], voice=values['voice'], bag=values['bag'],
            bag_topic=values['bag_topic'],
            bag_format={'sample_rate': values['bag_sample_rate'],
                        'channels': values['bag_channels'],
                        'sample_format': values['bag_sample_format'],
                        'coding': values['bag_coding']})
        from gesture_node.model import runtime     # here: only to read the model's card
        self.feed = ScheduledFeed(self.source.audio, rate=values['rate'], loop=values['loop'],
                                  lead_s=values['lead_s'],
                                  front_end=runtime.resolve_scheduled_front_end(
                                      values['features']))
        self.frame_id = values['frame_id']
        self.mfcc = self.create_publisher(Image, 'audio/mfcc', qos_profile_sensor_data)
        done_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.done = self.create_publisher(Bool, 'audio/done', done_qos)
        self.clock_publisher = (self.create_publisher(Clock, '/clock', 10)
                                if values['publish_clock'] else None)
        group = MutuallyExclusiveCallbackGroup()
        self.diagnostics = DiagnosticsPublisher(self, 'playback', self.source.kind,
                                                callback_group=group)
        self.gate = StartGate(values['wait_for_subscribers'],
                              values['wait_for_subscribers_timeout_s'])
        self.start_delay_s = values['start_delay_s']
        self.start_time = None      # fixed by _start once the subscribers are there
        self.output = None
        if values['play_audio']:
            self.output = AudioOutput(self.source.audio, rate=values['rate'],
                                      loop=values['loop'],
                                      period_samples=self.feed.period_samples,
                                      device=values['audio_device'], clock=self._now)
            self.output.start()     # a device that does not open fails here, at start-up
        self.rows_sent = 0
        self.finished = False
        self.done.publish(Bool(data=False))
        if values['rate'] != 1.0 and not values['publish_clock']:
            self.get_logger().warning('rate != 1 without publish_clock: stamps follow the '
                                      'audio clock, not this node clock')
        if self.source.gaps:
            self.get_logger().warning(f'{self.source.name}: {self.source.gaps} gaps in the '
                                      'audio stamps, filled with silence')
        tick = (CLOCK_TICK_S if self.clock_publisher is not None
                else min(MAX_TICK_S, max(CLOCK_TICK_S, 0.5 / (frames.FPS * values['rate']))))
        self.timer = self.create_timer(tick, self._tick, callback_group=group)

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _start(self, now):
        """Fix audio time 0: the MFCC schedule and the sound card start together."""
        self.start_time = now + self.start_delay_s
        self.feed.start(self.start_time)
        if self.output is not None:
            self.output.schedule(self.start_time)
        if self.gate.timed_out:
            self.get_logger().warning(
                f'audio/mfcc has {self.gate.subscribers} of {self.gate.count} subscribers after '
                f'{self.gate.timeout_s:g} s: starting anyway')
        self.get_logger().info(f'playing {self.source.describe()}, starting in '
                               f'{self.start_delay_s:g} s')

    def _tick(self):
        now = self._now()
        if self.start_time is None:
            if not self.gate.ready(now, self.mfcc.get_subscription_count()):
                self._report(now)
                return
            self._start(now)
        for rows, stamp in self.feed.due(now):
            self.mfcc.publish(messages.mfcc_to_image(rows, stamp, self.frame_id))
            self.rows_sent += len(rows)
        if self.clock_publisher is not None:
            msg = Clock()
            messages.time_to_stamp(self.feed.audio_clock(now), msg.clock)
            self.clock_publisher.publish(msg)
        just_finished = not self.finished and self.feed.finished(now)
        if just_finished:
            self.finished = True
            self.get_logger().info(f'finished {self.source.kind} {self.source.name}')
        self._report(now, publish_now=just_finished)
        if just_finished:
            self.done.publish(Bool(data=True))

    def _report(self, now, publish_now=False):
        if self.start_time is None:
            self.diagnostics.update(
                OK, f'waiting for audio/mfcc subscribers: {self.gate.subscribers} of '
                f'{self.gate.count} ({self.gate.waited(now):.1f} s)',
                source=self.source.describe(), subscribers=self.gate.subscribers)
            return
        feed = self.feed
        subscribers = self.mfcc.get_subscription_count()
        values = {'source': self.source.describe(), 'position_s': round(feed.position(now), 3),
                  'rate': feed.rate, 'loop': feed.loop, 'rows_sent': self.rows_sent,
                  'lead_s': feed.lead_s, 'finished': self.finished,
                  'subscribers': subscribers}
        level, text = OK, 'finished' if self.finished else 'playing'
        if now < self.start_time:
            text = f'starting in {self.start_time - now:.2f} s'
        if self.gate.timed_out and subscribers < self.gate.count:
            level, text = WARN, (f'{text}; started after {self.gate.timeout_s:g} s without its '
                                 f'{self.gate.count} audio/mfcc subscribers ({subscribers} now)')
        if self.source.gaps:
            values['gaps'] = self.source.gaps
            level, text = WARN, f'{text}; {self.source.gaps} gaps in the bag filled with silence'
        if self.output is not None:
            values.update(audio_drift_ms=round(self.output.drift_s * 1000.0, 1),
                          audio_underruns=self.output.underruns)
            if self.output.underruns:
                level, text = WARN, f'{text}; {self.output.underruns} audio output underruns'
        self.diagnostics.update(level, text, publish_now=publish_now, **values)

    def destroy_node(self):
        """Stop the audio output, then destroy the node."""
        if getattr(self, 'output', None) is not None:
            self.output.close()
        super().destroy_node()


def main(args=None):
    """Run the audio_player node."""
    return run_node(AudioPlayerNode, 'audio_player', args, multithreaded=True)


if __name__ == '__main__':
    raise SystemExit(main())
