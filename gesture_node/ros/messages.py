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
Conversions between the core's numpy arrays and the standard ROS 2 messages of the graph.

One owner for every message layout of the graph:

* ``audio/mfcc``: sensor_msgs/Image, encoding 32FC1, one row per 15 Hz frame, 28 columns (32:
  the MFCC and the prosody channels of gesture_node.audio.front_end, for a model that reads them),
  stamp = audio time of the first row, frame_id = the audio source;
* ``gesture/body``: geometry_msgs/PoseArray of the 13 body keypoints (frames.BODY_JOINTS order);
  the head_center pose carries head_rotation as a quaternion, the others identity;
* ``gesture/hands``: PoseArray of the 42 hand keypoints, left then right;
* ``gesture/face``: sensor_msgs/JointState, name = blendshape names, position = weights.
"""

import math

from geometry_msgs.msg import Pose
from geometry_msgs.msg import PoseArray
import numpy as np
from sensor_msgs.msg import Image
from sensor_msgs.msg import JointState

from gesture_node import frames
from gesture_node.errors import GestureError

MFCC_ENCODING = '32FC1'
BODY_FRAME = 'gesture_body'


def time_to_stamp(seconds, stamp):
    """Fill a builtin_interfaces/Time ``stamp`` from float seconds; return it."""
    sec = math.floor(seconds)
    stamp.sec = int(sec)
    stamp.nanosec = min(int(round((seconds - sec) * 1e9)), 999_999_999)
    return stamp


def stamp_to_time(stamp):
    """Float seconds of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def mfcc_to_image(rows, first_row_time, frame_id='audio'):
    """(k, 28) MFCC rows -> sensor_msgs/Image (32FC1)."""
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    if rows.ndim != 2:
        raise GestureError(f'MFCC rows must be 2-D, not shape {rows.shape}')
    msg = Image()
    time_to_stamp(first_row_time, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.height, msg.width = rows.shape
    msg.encoding = MFCC_ENCODING
    msg.is_bigendian = 0
    msg.step = rows.shape[1] * 4
    msg.data = rows.tobytes()
    return msg


def image_to_mfcc(msg, expected_width=None):
    """sensor_msgs/Image (32FC1) -> ((k, width) float32 rows, first-row time in seconds)."""
    if msg.encoding != MFCC_ENCODING:
        raise GestureError(f'audio/mfcc: encoding {msg.encoding!r}, expected {MFCC_ENCODING!r}')
    if expected_width is not None and msg.width != expected_width:
        raise GestureError(f'audio/mfcc: {msg.width} columns, expected {expected_width}')
    if msg.step != msg.width * 4 or len(msg.data) != msg.height * msg.step:
        raise GestureError('audio/mfcc: data size does not match height x step')
    dtype = '>f4' if msg.is_bigendian else '<f4'
    rows = np.frombuffer(bytes(msg.data), dtype=dtype).reshape(msg.height, msg.width)
    return rows.astype(np.float32), stamp_to_time(msg.header.stamp)


def axis_angle_to_quaternion(v):
    """Axis-angle vector (3,) -> quaternion (x, y, z, w)."""
    v = np.asarray(v, dtype=np.float64)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    axis = v / angle
    s = math.sin(angle / 2.0)
    return axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2.0)


def quaternion_to_axis_angle(x, y, z, w):
    """Quaternion (x, y, z, w) -> axis-angle vector (3,)."""
    q = np.array([x, y, z, w], dtype=np.float64)
    q /= np.linalg.norm(q) or 1.0
    if q[3] < 0:
        q = -q
    s = math.sqrt(max(0.0, 1.0 - q[3] * q[3]))
    angle = 2.0 * math.acos(min(1.0, q[3]))
    if s < 1e-12:
        return np.zeros(3)
    return q[:3] / s * angle


def _points_to_poses(points):
    poses = []
    for p in np.asarray(points, dtype=np.float64):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = float(p[0]), float(p[1]), float(p[2])
        pose.orientation.w = 1.0
        poses.append(pose)
    return poses


def body_to_pose_array(body, head_rotation, stamp_time, frame_id=BODY_FRAME):
    """(13, 3) keypoints + head rotation -> PoseArray (head_center carries the rotation)."""
    msg = PoseArray()
    time_to_stamp(stamp_time, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.poses = _points_to_poses(body)
    q = msg.poses[frames.BODY['head_center']].orientation
    q.x, q.y, q.z, q.w = axis_angle_to_quaternion(head_rotation)
    return msg


def pose_array_to_body(msg):
    """Convert a PoseArray to ((13, 3) keypoints, (3,) head rotation, stamp seconds)."""
    if len(msg.poses) != frames.N_BODY:
        raise GestureError(f'gesture/body: {len(msg.poses)} poses, expected {frames.N_BODY}')
    body = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], np.float32)
    o = msg.poses[frames.BODY['head_center']].orientation
    head = quaternion_to_axis_angle(o.x, o.y, o.z, o.w).astype(np.float32)
    return body, head, stamp_to_time(msg.header.stamp)


def hands_to_pose_array(hands, stamp_time, frame_id=BODY_FRAME):
    """(2, 21, 3) hand keypoints -> PoseArray of 42 poses, left then right."""
    msg = PoseArray()
    time_to_stamp(stamp_time, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.poses = _points_to_poses(np.asarray(hands).reshape(-1, 3))
    return msg


def pose_array_to_hands(msg):
    """Convert a PoseArray of 42 poses to ((2, 21, 3) keypoints, stamp seconds)."""
    if len(msg.poses) != 2 * frames.N_HAND:
        raise GestureError(f'gesture/hands: {len(msg.poses)} poses, expected {2 * frames.N_HAND}')
    pts = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], np.float32)
    return pts.reshape(2, frames.N_HAND, 3), stamp_to_time(msg.header.stamp)


def face_to_joint_state(face, stamp_time):
    """(52,) blendshape weights -> JointState with the blendshape names."""
    msg = JointState()
    time_to_stamp(stamp_time, msg.header.stamp)
    msg.name = list(frames.FACE_BLENDSHAPES)
    msg.position = [float(v) for v in face]
    return msg


def joint_state_to_face(msg):
    """Convert a JointState of blendshapes (any order, any subset) to ((52,) weights, stamp)."""
    face = np.zeros(frames.N_FACE, np.float32)
    for name, value in zip(msg.name, msg.position):
        index = frames.FACE.get(name)
        if index is not None:
            face[index] = value
    return face, stamp_to_time(msg.header.stamp)


def joint_state(names, positions, stamp_time, velocities=None):
    """Build a sensor_msgs/JointState of robot joints."""
    msg = JointState()
    time_to_stamp(stamp_time, msg.header.stamp)
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    if velocities is not None:
        msg.velocity = [float(v) for v in velocities]
    return msg
