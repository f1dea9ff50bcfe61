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
The ``gesture`` node: audio/mfcc -> gesture/body, gesture/hands, gesture/face, gesture/markers.

A thin shell around gesture_node.stream.gesture_stream.GestureStream. The audio/mfcc callback only
decodes and queues the block; inference runs in its own MutuallyExclusiveCallbackGroup (woken
by a guard condition), so in a multi-threaded executor (``gesture run``'s one-process graph) a
slow network run never makes the best-effort subscription drop messages. ``main`` spins a
SingleThreadedExecutor: a network run takes a few ms, the subscription's depth of MFCC_DEPTH
blocks covers seconds of it, and rclpy's MultiThreadedExecutor costs more CPU in its wait loop
and thread hand-offs (figures in the README). Every frame is published
with the audio time it belongs to (the block's first-row stamp + k/15 s), never now().
gesture/markers shows each frame in RViz when the node clock reaches its stamp: scheduled
frames (computed ahead of time) on a 30 Hz timer, live ones as they are published (their
stamps have passed), so in live mode that timer only watches for timeouts, at 10 Hz (each wake
of rclpy's executor costs; figures in docs/benchmarks.md). Diagnostics (1 Hz): frame rate,
latency (publish time - stamp, p50/p95), compute per network run, mode, model, gaps, rejected
blocks and late frames.
"""

from collections import deque
import copy
import threading

from geometry_msgs.msg import PoseArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import messages
from gesture_node.ros.diagnostics import DiagnosticsPublisher, OK, WARN
from gesture_node.ros.markers import skeleton_markers
from gesture_node.ros.shell import declare, one_of, Param, run_node
from gesture_node.stream import gesture_stream

RELIABLE_DEPTH = 10
MFCC_DEPTH = 50          # sensor-data QoS, deeper: a burst of scheduled blocks is not dropped
TICK_S = 1.0 / 30.0      # timeouts and markers of frames computed ahead (scheduled mode)
LIVE_TICK_S = 0.1        # live mode: timeouts only (its markers go out with its frames)
REPORT_S = 1.0
RECENT_S = 5.0           # rejected blocks / late frames this recent make the status WARN
DISPLAY_FRAMES = 15 * 120


PARAMS = (
    Param('model', '', "generator .onnx (its .json card beside it); '' = the bundled one: "
          'models/live.onnx in live mode, models/default.onnx in scheduled mode', read_only=True),
    Param('mode', 'live', "'live' (microphone: bounded latency, lookahead_ms) or 'scheduled' "
          '(audio known ahead: lookahead = the receptive field, frames equal offline)',
          read_only=True, check=one_of('mode', gesture_stream.MODES)),
    Param('lookahead_ms', gesture_stream.AUTO_LOOKAHEAD_MS, 'live mode: future audio a frame '
          "waits for; -1 = the model's own (a live model's card, 300 ms for an offline model); a "
          "live model takes only its own. Scheduled mode uses the model's exact lookahead. "
          'Applies from the next utterance',
          floating=(gesture_stream.AUTO_LOOKAHEAD_MS, gesture_stream.MAX_LOOKAHEAD_MS)),
    Param('smoothing', 'auto', "'auto' (causal for live, centered for scheduled), 'centered' "
          "(the offline Gaussian of the model card's sigma, +ceil(3 sigma) frames delay), "
          "'causal' or 'none'",
          check=one_of('smoothing', gesture_stream.SMOOTHING_CHOICES)),
    Param('threads', 1, 'onnxruntime intra-op threads', read_only=True, integer=(1, 64)),
    Param('rest_ease_s', 0.5, 'ease to the rest pose over this long when an utterance ends',
          floating=(0.0, 10.0)),
    Param('stream_timeout_s', 0.3, 'no audio/mfcc for this long ends the utterance (input '
          'sent ahead: once its next frame is 0.5 s from due, at most 2 s)',
          floating=(0.01, 60.0)),
    Param('frame_id', messages.BODY_FRAME, 'header.frame_id of the gesture messages',
          read_only=True),
    Param('style', '', "the speaker's style, one the model's card lists (the bundled models: "
          "calm, energetic, left_handed, right_handed); '' = the card's default. Changes take "
          'effect at the next network run (one hop); a model without styles warns and ignores '
          'it'),
    Param('energy', 1.0, 'how much the speaker moves, 0..2 (1 = default): stroke size and '
          'speed, how often the hands leave rest; the timing stays. Changes take effect at the '
          'next network run; a model without an energy input warns and ignores it',
          floating=(0.0, 2.0)),
)


def load_model(path, threads, mode='scheduled'):
    """
    Load the generator at ``path``; GestureError if it is missing.

    '' = the bundled one for ``mode`` (live: models/live.onnx where installed, else
    models/default.onnx).
    """
    try:
        path = runtime.model_path_for(mode, path)
    except GestureError:
        raise GestureError("no bundled models/default.onnx: set the 'model' parameter to "
                           'a generator .onnx (gesture train / gesture export make one)'
                           ) from None
    return runtime.GestureModel.load(path, threads=threads)


class GestureNode(Node):
    """Streaming co-speech gesture generator."""

    def __init__(self, **kwargs):
        """Load the model (GestureError if it is missing or broken) and wire the topics."""
        super().__init__('gesture', **kwargs)
        values = declare(self, PARAMS, self._apply)
        self.model = load_model(values['model'], values['threads'], values['mode'])
        self._condition('style', values['style'], starting=True)
        self._condition('energy', values['energy'], starting=True)
        self.stream = gesture_stream.GestureStream(
            self.model, values['mode'], values['lookahead_ms'], values['smoothing'],
            values['rest_ease_s'], values['stream_timeout_s'])
        self.frame_id = values['frame_id']
        self._inbox = deque()
        self._inbox_lock = threading.Lock()
        self._display = deque(maxlen=DISPLAY_FRAMES)   # (stamp, body, head, hands) to show
        self._recent_problems = deque()                # (clock time, new rejected + late)
        self._problems_seen = 0
        self._last_report = None
        self.inference_group = MutuallyExclusiveCallbackGroup()
        self.body_publisher = self.create_publisher(PoseArray, 'gesture/body', RELIABLE_DEPTH)
        self.hands_publisher = self.create_publisher(PoseArray, 'gesture/hands', RELIABLE_DEPTH)
        self.face_publisher = self.create_publisher(JointState, 'gesture/face', RELIABLE_DEPTH)
        self.markers_publisher = self.create_publisher(MarkerArray, 'gesture/markers',
                                                       RELIABLE_DEPTH)
        mfcc_qos = copy.copy(qos_profile_sensor_data)
        mfcc_qos.depth = MFCC_DEPTH
        self.create_subscription(Image, 'audio/mfcc', self._on_mfcc, mfcc_qos)
        self._wake = self.create_guard_condition(self._process,
                                                 callback_group=self.inference_group)
        self.diagnostics = DiagnosticsPublisher(self, 'generator', hardware_id='onnxruntime-cpu')
        self.timer = self.create_timer(LIVE_TICK_S if self.stream.mode == 'live' else TICK_S,
                                       self._tick, callback_group=self.inference_group)
        s = self.stream
        self.get_logger().info(
            f'model {self.model.name} ({self.model.path}), {s.mode} mode: lookahead '
            f'{s.lookahead_frames} frames, {s.smoothing_mode} smoothing '
            f'(sigma {self.model.smoothing_sigma:g} frames'
            + (f', stroke emphasis {self.model.emphasis[0]:g}' if self.model.emphasis else '')
            + '), '
            f'{"exact" if s.exact else "approximate"}, algorithmic latency '
            f'{s.algorithmic_latency_s * 1e3:.0f} ms'
            + (f', style {self.model.style}' if self.model.styles else '')
            + (f', energy {self.model.energy:g}' if self.model.energy_range else ''))

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, name, value):
        if name in ('lookahead_ms', 'smoothing', 'rest_ease_s', 'stream_timeout_s'):
            self.stream.configure(**{name: value})
        elif name in ('style', 'energy'):
            self._condition(name, value)

    def _condition(self, name, value, starting=False):
        """
        Hand a style / energy to the model: the next network run uses it.

        A model without that input warns and ignores it (the default value, '' or 1.0, says
        nothing); a value it cannot take (unknown style) is a GestureError: a rejected
        parameter, or at start one line and exit status 1.
        """
        has = bool(self.model.styles) if name == 'style' else self.model.energy_range is not None
        if not has:
            if value not in ('', 1.0):
                self.get_logger().warning(
                    f'{name} {value!r} ignored: model {self.model.name} ({self.model.path}) '
                    f'has no {name} input')
            return
        self.model.set_condition(**{name: value})
        if not starting:
            self.get_logger().info(f'{name} {value!r}: from the next network run on')

    # -- audio/mfcc in ------------------------------------------------------------------------

    def _on_mfcc(self, msg):
        """Decode and queue one block (cheap: inference runs in the inference group)."""
        now = self._now()
        try:
            rows, stamp = messages.image_to_mfcc(msg, expected_width=self.model.input_dim)
            item = (rows, stamp, now, None)
        except GestureError as e:
            item = (None, None, now, str(e))
        with self._inbox_lock:
            self._inbox.append(item)
        self._wake.trigger()

    def _process(self):
        """Run the network on every queued block and publish the frames."""
        while True:
            with self._inbox_lock:
                if not self._inbox:
                    break
                rows, stamp, received, error = self._inbox.popleft()
            events = (self.stream.utterances, self.stream.tail_rows_dropped)
            try:
                if error is not None:
                    self.stream.reject(error)
                    raise GestureError(error)
                parts = self.stream.push(rows, stamp, received)
            except GestureError as e:
                self.get_logger().warning(f'dropped an audio/mfcc message: {e}',
                                          throttle_duration_sec=5.0)
                continue
            if (self.stream.utterances, self.stream.tail_rows_dropped) != events:
                self.get_logger().info(self.stream.last_event)
            self._publish(parts)
            if self.stream.mode == 'live':      # its frames' stamps have passed: show them now
                self._show(self._now())

    # -- frames out -----------------------------------------------------------------------------

    def _publish(self, parts):
        for part in parts:
            for i, stamp in enumerate(part.stamps):
                body, head, hands, face = part.frame(i)
                self.body_publisher.publish(
                    messages.body_to_pose_array(body, head, stamp, self.frame_id))
                self.hands_publisher.publish(
                    messages.hands_to_pose_array(hands, stamp, self.frame_id))
                self.face_publisher.publish(messages.face_to_joint_state(face, stamp))
                self._display.append((float(stamp), body, head, hands))
            self.stream.published(part, self._now())

    def _tick(self):
        now = self._now()
        self._process()
        if self.stream.streaming_now:
            before = self.stream.timeouts
            self._publish(self.stream.poll(now))
            if self.stream.timeouts != before:
                self.get_logger().info(self.stream.last_event)
        self._show(now)
        if self._last_report is None or not 0.0 <= now - self._last_report < REPORT_S:
            self._last_report = now
            self._report(now)

    def _show(self, now):
        """Publish the markers of the newest frame whose stamp the clock has reached."""
        latest = None
        while self._display and self._display[0][0] <= now:
            latest = self._display.popleft()
        if latest is not None:
            stamp, body, head, hands = latest
            self.markers_publisher.publish(
                skeleton_markers(body, head, hands, stamp, self.frame_id))

    def _report(self, now):
        stats = self.stream.stats(now)
        problems = stats['rejected_blocks'] + stats['late_frames']
        if problems > self._problems_seen:
            self._recent_problems.append((now, problems - self._problems_seen))
        self._problems_seen = problems
        while self._recent_problems and now - self._recent_problems[0][0] > RECENT_S:
            self._recent_problems.popleft()
        recent = sum(count for _, count in self._recent_problems)
        stats['model'] = self.model.name
        if self.model.styles:
            stats['style'] = self.model.style
        if self.model.energy_range is not None:
            stats['energy'] = self.model.energy
        level = OK
        if stats['state'] == 'streaming':
            text = f'streaming ({stats["mode"]}, {stats["frame_rate_hz"]:g} frames/s)'
        elif stats['utterances'] == 0:
            text = 'idle: waiting for audio/mfcc'
        else:
            text = f'idle: no audio/mfcc for {stats["seconds_since_input"]:.1f} s'
            if self.stream.mode == 'live':
                level = WARN   # a microphone publishes all the time: its topic went silent
        if recent:
            level = WARN
            text += f'; {recent} rejected blocks / late frames in the last {RECENT_S:g} s'
        self.diagnostics.update(level, text, **stats)


def main(args=None):
    """Run the gesture node (exit status 1 with one line when the model is missing)."""
    return run_node(GestureNode, 'gesture_generator', args)


if __name__ == '__main__':
    raise SystemExit(main())
