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

"""The retarget node and its core: frames by stamp, joint commands within limits at rate."""

import time

from geometry_msgs.msg import PoseArray
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.robot.retarget import Retargeter
from gesture_node.robot.retarget_stream import FrameAssembler, RetargetStream
from gesture_node.ros import messages
from gesture_node.ros.nodes.retarget import PARAMS, RetargetNode
from robot_node_helpers import Collector, CONFIG, config_parameters, declared_defaults
from robot_node_helpers import DiagnosticsCollector, overrides
from robot_node_helpers import probe_node, spinning, values, wait_until

SOCIAL = load_joint_map('social_robot')


def gesture_frame(yaw=0.0, jaw=0.0):
    """Return the rest frame turned by ``yaw`` (rad) with the jaw ``jaw`` open."""
    body, _, hands, face = skeleton.rest_frame()
    face = face.copy()
    face[frames.FACE['jawOpen']] = jaw
    return body, np.array([0.0, 0.0, yaw], np.float32), hands, face


def parts(frame):
    """Return the three parts that FrameAssembler.add takes, as (part, value)."""
    body, head, hands, face = frame
    return [('body', (body, head)), ('hands', hands), ('face', face)]


# -- core ----------------------------------------------------------------------------------


def test_assembler_matches_parts_by_stamp_in_any_order():
    """Parts of two stamps arriving interleaved come out as two whole frames, in order."""
    assembler = FrameAssembler(wait_s=1.0)
    a, b = parts(gesture_frame(0.1)), parts(gesture_frame(0.2))
    out = []
    out += assembler.add('hands', 2.0, b[1][1], now=0.0)
    out += assembler.add('face', 1.0, a[2][1], now=0.0)
    out += assembler.add('body', 1.0, a[0][1], now=0.0)
    assert out == []                       # stamp 1.0 still lacks its hands
    out += assembler.add('hands', 1.0, a[1][1], now=0.0)
    assert [s for s, _ in out] == [1.0]
    out += assembler.add('body', 2.0, b[0][1], now=0.0)
    out += assembler.add('face', 2.0, b[2][1], now=0.0)
    assert [s for s, _ in out] == [1.0, 2.0]
    assert out[1][1]['head_rotation'][2] == pytest.approx(0.2)
    assert assembler.complete == 2 and not assembler.pending


def test_assembler_holds_last_hands_and_face_when_missing():
    """A body alone waits wait_s, then goes on with the last hands and face seen."""
    assembler = FrameAssembler(wait_s=0.1)
    first = gesture_frame(jaw=0.8)
    for part, value in parts(first):
        assembler.add(part, 1.0, value, now=0.0)
    assert assembler.add('body', 2.0, parts(gesture_frame(0.3))[0][1], now=0.0) == []
    assert assembler.flush(now=0.05) == []
    (stamp, frame), = assembler.flush(now=0.2)
    assert stamp == 2.0
    assert frame['face'][frames.FACE['jawOpen']] == pytest.approx(0.8)
    np.testing.assert_array_equal(frame['hands'], first[2])
    assert assembler.held_parts == {'hands': 1, 'face': 1}


def test_assembler_newer_complete_frame_releases_older_bodies_and_drops_orphans():
    """A complete frame at t releases an older body (held parts) and drops bodiless parts."""
    assembler = FrameAssembler(wait_s=10.0)
    assembler.add('body', 1.0, parts(gesture_frame())[0][1], now=0.0)
    assembler.add('face', 1.5, np.zeros(frames.N_FACE, np.float32), now=0.0)
    out = []
    for part, value in parts(gesture_frame(0.4)):
        out += assembler.add(part, 2.0, value, now=0.0)
    assert [s for s, _ in out] == [1.0, 2.0]
    np.testing.assert_allclose(out[0][1]['hands'], skeleton.rest_hands())   # nothing held yet
    assert assembler.orphans == 1 and not assembler.pending


def test_stream_plays_frames_at_stamp_plus_delay_within_limits():
    """Retargeted frames reach the commands after delay_s, never past the joint limits."""
    stream = RetargetStream(SOCIAL, delay_s=0.2, watchdog_s=0.5)
    wanted = Retargeter(SOCIAL).targets(gesture_frame(yaw=0.6, jaw=1.0))
    for k in range(30):                    # 2 s of a held pose at 15 Hz
        for part, value in parts(gesture_frame(yaw=0.6, jaw=1.0)):
            stream.add(part, k / 15.0, value, now=0.0)
    names = stream.joint_names
    lower, upper = stream.limits.lower, stream.limits.upper
    dt = 1.0 / stream.rate_hz
    q, _ = stream.tick(0.19, now=0.0)
    assert np.allclose(q, stream.limits.rest)        # nothing plays before stamp 0 + delay
    for i in range(1, int(1.8 * stream.rate_hz)):
        q, v = stream.tick(0.19 + i * dt, now=0.0)
        assert np.all(q >= lower - 1e-9) and np.all(q <= upper + 1e-9)
        assert np.all(np.abs(v) <= stream.limits.max_velocity + 1e-6)
    assert q[names.index('head_pan')] == pytest.approx(wanted['head_pan'], abs=1e-3)
    assert q[names.index('jaw')] == pytest.approx(upper[names.index('jaw')], abs=1e-3)


def test_forecast_points_follow_the_buffered_frames():
    """forecast() predicts exactly what later ticks command, at the frames' play times."""
    stream = RetargetStream(SOCIAL, delay_s=0.1, watchdog_s=0.5)
    for k in range(20):
        for part, value in parts(gesture_frame(yaw=0.05 * k)):
            stream.add(part, k / 15.0, value, now=0.0)
    t = 0.3
    stream.tick(t, now=0.0)
    points = stream.forecast(t, horizon_s=0.4)
    times = [x for x, _, _ in points]
    expected = [k / 15.0 + 0.1 - t for k in range(20) if 0 < k / 15.0 + 0.1 - t <= 0.4]
    assert times == pytest.approx(expected)
    dt = 1.0 / stream.rate_hz
    now, i = 0.0, 0
    for x, q_forecast, _ in points:        # replay the same ticks on the real stream
        while now + dt < x:
            now += dt
            stream.tick(t + now, now=0.0)
        q, _ = stream.tick(t + x, now=0.0)
        now = x
        np.testing.assert_allclose(q, q_forecast, atol=1e-12)
        i += 1
    assert i == len(points) > 3


def test_nan_keypoints_are_held_and_counted():
    """A frame with NaN keypoints holds the joints (safety fault), no NaN command goes out."""
    stream = RetargetStream(SOCIAL, delay_s=0.0, watchdog_s=0.5)
    body, head, hands, face = gesture_frame()
    bad = body.copy()
    bad[frames.BODY['left_elbow']] = np.nan
    for k, b in enumerate((body, bad, bad)):
        for part, value in (('body', (b, head)), ('hands', hands), ('face', face)):
            stream.add(part, k / 15.0, value, now=0.0)
    for i in range(12):
        q, _ = stream.tick(i / 60.0, now=0.0)
        assert np.all(np.isfinite(q))
    assert stream.stats()['safety_faults'] > 0


# -- node ----------------------------------------------------------------------------------


def publish_frame(publishers, frame, stamp):
    """Publish one frame as the gesture node does: body, hands, face with one stamp."""
    body, head, hands, face = frame
    publishers['body'].publish(messages.body_to_pose_array(body, head, stamp))
    publishers['hands'].publish(messages.hands_to_pose_array(hands, stamp))
    publishers['face'].publish(messages.face_to_joint_state(face, stamp))


def gesture_publishers(node):
    """Create publishers of gesture/body, gesture/hands and gesture/face on ``node``."""
    return {'body': node.create_publisher(PoseArray, 'gesture/body', 10),
            'hands': node.create_publisher(PoseArray, 'gesture/hands', 10),
            'face': node.create_publisher(JointState, 'gesture/face', 10)}


def test_node_turns_gesture_frames_into_joint_commands_at_the_map_rate(ros_context):
    """Frames published for the next 1.5 s come out as joint_commands at 60 Hz, in limits."""
    node = RetargetNode(context=ros_context, parameter_overrides=overrides(
        delay_s=0.3, publish_trajectory=True))
    probe = probe_node(ros_context)
    publishers = gesture_publishers(probe)
    commands = Collector(probe, JointState, 'joint_commands')
    trajectories = Collector(probe, JointTrajectory, 'joint_trajectory')
    diagnostics = DiagnosticsCollector(probe, 'retarget: retarget')
    limits = {j.name: (j.lower, j.upper) for j in SOCIAL.joints.values()}
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: probe.count_subscribers('gesture/face') > 0
                          and len(commands.received()) > 0, 10.0)
        start = node.get_clock().now().nanoseconds * 1e-9
        for k in range(23):
            publish_frame(publishers, gesture_frame(yaw=0.8, jaw=0.5), start + k / 15.0)
        sent = time.monotonic()
        assert wait_until(lambda: len(commands.since(sent)) > 90, 10.0)
        assert wait_until(lambda: diagnostics.last_status() is not None, 5.0)
        received = commands.since(sent)
    assert received[0].name == list(SOCIAL.joints)
    stamps = np.array([messages.stamp_to_time(m.header.stamp) for m in received])
    # One command per timer tick at the map's 60 Hz: never faster (a loaded machine ticks
    # later, not sooner; the rate itself is a gesture bench figure).
    assert np.all(np.diff(stamps) > 0) and np.median(np.diff(stamps)) > 0.8 / 60.0
    for msg in received:
        for name, q in zip(msg.name, msg.position):
            lo, hi = limits[name]
            assert lo - 1e-9 <= q <= hi + 1e-9
    head_pan = [m.position[m.name.index('head_pan')] for m in received]
    assert max(head_pan) == pytest.approx(0.8, abs=0.02)   # reached the retargeted yaw
    traj = [m for m in trajectories.received() if m.points]
    assert traj and traj[-1].joint_names == list(SOCIAL.joints)
    status = diagnostics.last_status()
    assert status.hardware_id == 'social_robot'
    assert int(values(status)['frames_complete']) == 23


def test_node_follows_sim_time(ros_context):
    """With use_sim_time the command stamps follow /clock, not the wall clock."""
    node = RetargetNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True)])
    probe = probe_node(ros_context)
    clock = probe.create_publisher(Clock, '/clock', 10)
    commands = Collector(probe, JointState, 'joint_commands')
    sim_t = 1000.0

    def publish_clock():
        nonlocal sim_t
        sim_t += 0.01
        msg = Clock()
        messages.time_to_stamp(sim_t, msg.clock)
        clock.publish(msg)
    probe.create_timer(0.01, publish_clock)
    with spinning(ros_context, node, probe):
        assert wait_until(lambda: any(messages.stamp_to_time(m.header.stamp) > 1000.0
                                      for m in commands.received()), 10.0)
        last = messages.stamp_to_time(commands.last().header.stamp)
    assert 1000.0 < last < sim_t + 1e-6


def test_node_parameters_are_checked(ros_context):
    """Out-of-range values are refused at start and live; good live values take effect."""
    with pytest.raises(GestureError, match='delay_s'):
        RetargetNode(context=ros_context, parameter_overrides=overrides(delay_s=-1.0))
    with pytest.raises(GestureError, match='no bundled robot'):
        RetargetNode(context=ros_context, parameter_overrides=overrides(joint_map='nope'))
    node = RetargetNode(context=ros_context)
    try:
        result, = node.set_parameters([Parameter('watchdog_s', value=0.0)])
        assert not result.successful and 'watchdog_s' in result.reason
        result, = node.set_parameters([Parameter('delay_s', value=0.25)])
        assert result.successful and node.stream.loop.buffer.delay_s == 0.25
        result, = node.set_parameters([Parameter('joint_map', value='small_servo_robot')])
        assert not result.successful                       # read-only
    finally:
        node.destroy_node()


def test_shipped_config_is_the_defaults_and_a_valid_params_file(ros_context):
    """config/retarget.yaml holds exactly the declared defaults and loads as a params file."""
    assert config_parameters('retarget') == declared_defaults(PARAMS)
    node = RetargetNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(CONFIG / 'retarget.yaml')])
    try:
        assert node.get_parameter('delay_s').value == 0.1
    finally:
        node.destroy_node()
