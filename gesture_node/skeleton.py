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
The canonical skeleton: rest pose and bone lengths of the abstract character.

Metres, frame ``gesture_body`` (x forward, y left, z up, origin at the pelvis). The rest pose
stands upright with the arms hanging, elbows slightly bent and the hands relaxed; it is what
every consumer eases to in silence and what importers and the synthetic corpus scale to.
"""

import functools

import numpy as np

from gesture_node import frames
from gesture_node.geometry import unit

_BODY_REST = {
    'head_top': (0.01, 0.0, 0.72),
    'head_center': (0.01, 0.0, 0.61),
    'neck': (0.0, 0.0, 0.50),
    'spine': (0.0, 0.0, 0.25),
    'pelvis': (0.0, 0.0, 0.0),
    'left_hip': (0.0, 0.09, 0.0),
    'right_hip': (0.0, -0.09, 0.0),
    'left_shoulder': (0.0, 0.18, 0.47),
    'left_elbow': (0.0, 0.20, 0.19),
    'left_wrist': (0.10, 0.20, -0.04),
    'right_shoulder': (0.0, -0.18, 0.47),
    'right_elbow': (0.0, -0.20, 0.19),
    'right_wrist': (0.10, -0.20, -0.04),
}

# Finger bases in a hand frame (along = wrist -> fingertips, across = towards the thumb), metres.
_FINGER_BASE = {
    'thumb': (0.025, 0.025), 'index': (0.090, 0.030), 'middle': (0.095, 0.010),
    'ring': (0.090, -0.010), 'pinky': (0.080, -0.030),
}
_FINGER_SEGMENTS = {
    'thumb': (0.040, 0.032, 0.028), 'index': (0.040, 0.025, 0.020),
    'middle': (0.045, 0.028, 0.022), 'ring': (0.042, 0.026, 0.021),
    'pinky': (0.032, 0.020, 0.018),
}
_CURL = np.radians(15.0)  # relaxed flexion per finger joint


def hand_pose(wrist, along, across, palm, curl=_CURL):
    """
    Return the (21, 3) keypoints of a hand at ``wrist`` in the given orthonormal hand frame.

    ``along`` points from the wrist to the fingertips, ``across`` towards the thumb, ``palm``
    out of the palm. ``curl`` (rad) flexes every finger joint towards the palm.
    """
    wrist = np.asarray(wrist, float)
    along, across, palm = (np.asarray(v, float) for v in (along, across, palm))
    out = np.zeros((frames.N_HAND, 3))
    out[0] = wrist
    for f, finger in enumerate(frames.FINGERS):
        a, c = _FINGER_BASE[finger]
        direction = (along + across) / np.sqrt(2.0) if finger == 'thumb' else along
        point = wrist + a * along + c * across
        out[1 + 4 * f] = point
        lengths = _FINGER_SEGMENTS[finger]
        angle = 0.0
        for j, length in enumerate(lengths):
            angle += curl
            seg = np.cos(angle) * direction + np.sin(angle) * palm
            point = point + length * seg
            out[2 + 4 * f + j] = point
    return out


def rest_body():
    """Rest-pose body keypoints, (13, 3) float32."""
    return np.array([_BODY_REST[name] for name in frames.BODY_JOINTS], np.float32)


def rest_hands():
    """Rest-pose hands, (2, 21, 3) float32: hanging, palms facing the thighs, thumbs forward."""
    body = rest_body()
    hands = []
    for side, medial in (('left', -1.0), ('right', 1.0)):
        wrist = body[frames.BODY[f'{side}_wrist']]
        hands.append(hand_pose(wrist, along=(0.0, 0.0, -1.0), across=(1.0, 0.0, 0.0),
                               palm=(0.0, medial, 0.0)))
    return np.array(hands, np.float32)


def rest_frame():
    """Return (body, head_rotation, hands, face) of the rest pose, float32."""
    return (rest_body(), np.zeros(3, np.float32), rest_hands(),
            np.zeros(frames.N_FACE, np.float32))


def rest_sequence(n_frames, fps=frames.FPS):
    """Return a GestureSequence of ``n_frames`` rest frames."""
    body, head, hands, face = rest_frame()
    return frames.GestureSequence(
        body=np.repeat(body[None], n_frames, 0), head_rotation=np.repeat(head[None], n_frames, 0),
        hands=np.repeat(hands[None], n_frames, 0), face=np.repeat(face[None], n_frames, 0),
        fps=fps)


def bone_lengths(body):
    """Lengths of frames.BODY_BONES for body keypoints (..., 13, 3)."""
    i = np.array([frames.BODY[a] for a, _ in frames.BODY_BONES])
    j = np.array([frames.BODY[b] for _, b in frames.BODY_BONES])
    return np.linalg.norm(body[..., i, :] - body[..., j, :], axis=-1)


REST_BONE_LENGTHS = bone_lengths(rest_body())


# Parent of every body joint in a tree rooted at the pelvis (the order is a topological one).
BODY_PARENTS = (
    ('spine', 'pelvis'), ('neck', 'spine'), ('head_center', 'neck'),
    ('head_top', 'head_center'), ('left_hip', 'pelvis'), ('right_hip', 'pelvis'),
    ('left_shoulder', 'neck'), ('left_elbow', 'left_shoulder'), ('left_wrist', 'left_elbow'),
    ('right_shoulder', 'neck'), ('right_elbow', 'right_shoulder'),
    ('right_wrist', 'right_elbow'),
)
_BODY_TREE = tuple((frames.BODY[c], frames.BODY[p]) for c, p in BODY_PARENTS)
_HAND_TREE = tuple((frames.HAND[c], frames.HAND[p]) for p, c in frames.HAND_BONES)


def _rest_bones(points, tree):
    """Lengths and unit directions of the rest pose's bones along ``tree``."""
    d = np.array([points[c] - points[p] for c, p in tree], np.float64)
    lengths = np.linalg.norm(d, axis=1)
    return lengths, d / lengths[:, None]


_REST_BODY_BONES = _rest_bones(rest_body(), _BODY_TREE)
_REST_HAND_BONES = _rest_bones(rest_hands()[0], _HAND_TREE)


@functools.lru_cache(maxsize=None)
def _ends(tree):
    """Return (children, parents) of the bones of ``tree`` as index arrays."""
    return np.array([c for c, _ in tree]), np.array([p for _, p in tree])


@functools.lru_cache(maxsize=None)
def _levels(tree):
    """
    Group the bones of ``tree`` by depth: [(children, parents, bone indices)] per level.

    Every parent of a level is placed by an earlier one, so a level is one array operation.
    """
    depth = {tree[0][1]: 0}
    for child, parent in tree:
        depth[child] = depth[parent] + 1
    levels = []
    for d in range(1, max(depth.values()) + 1):
        bones = [i for i, (child, _) in enumerate(tree) if depth[child] == d]
        levels.append((np.array([tree[i][0] for i in bones]),
                       np.array([tree[i][1] for i in bones]), np.array(bones)))
    return levels


def _rebuild(points, root, tree, rest_bones):
    """
    Walk ``tree`` from ``root``: each child at its rest length along its predicted direction.

    A bone predicted with both ends on one point takes its rest-pose direction. The bones of
    one depth are placed together (``_levels``), with the same arithmetic per bone as one at
    a time.
    """
    lengths, rest_directions = rest_bones
    children, parents = _ends(tree)
    d = points[..., children, :] - points[..., parents, :]
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    d = np.where(norm > 1e-9, d / np.maximum(norm, 1e-9), rest_directions)
    steps = lengths[:, None] * d
    out = np.empty_like(points)
    out[..., tree[0][1], :] = root
    for level_children, level_parents, bones in _levels(tree):
        out[..., level_children, :] = out[..., level_parents, :] + steps[..., bones, :]
    return out


def constrain_to_skeleton(body, hands):
    """
    Put body (..., 13, 3) and hands (..., 2, 21, 3) on the canonical skeleton's bone lengths.

    Every bone keeps the direction the network predicted; only its length is set, walking the
    tree out from the pelvis (body) and from the body's wrists (hands, which are thereby
    attached to the arms). The network regresses keypoints independently, so without this a
    few frames have bones far from any human's; applied per frame, it keeps streaming and
    offline output identical.
    """
    body = np.asarray(body, np.float64)
    hands = np.asarray(hands, np.float64)
    new_body = _rebuild(body, body[..., frames.BODY['pelvis'], :], _BODY_TREE,
                        _REST_BODY_BONES)
    new_hands = np.empty_like(hands)
    for side, name in enumerate(frames.HAND_SIDES):
        wrist = new_body[..., frames.BODY[f'{name}_wrist'], :]
        new_hands[..., side, :, :] = _rebuild(hands[..., side, :, :], wrist, _HAND_TREE,
                                              _REST_HAND_BONES)
    return new_body.astype(np.float32), new_hands.astype(np.float32)


def chest_frames(body):
    """Rotation (N, 3, 3) of the chest of (N, 13, 3) keypoints: columns x forward, y left, z up."""
    body = np.asarray(body, np.float64)
    z = unit(body[:, frames.BODY['neck']] - body[:, frames.BODY['spine']])
    across = body[:, frames.BODY['left_shoulder']] - body[:, frames.BODY['right_shoulder']]
    y = unit(across - np.sum(across * z, axis=-1, keepdims=True) * z)
    return np.stack([np.cross(y, z), y, z], axis=-1)
