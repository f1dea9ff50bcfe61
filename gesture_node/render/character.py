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
The abstract character as solids: bones as capsules, joints as spheres, hands, a face that moves.

Bones are shaded capsules, joints spheres, the torso ellipsoids, both hands with every finger
bone, and a head oriented by ``head_rotation`` with eyes whose lids close with ``eyeBlink*``,
irises that follow ``eyeLook*``, brows that move with ``brow*`` and a mouth that opens with
``jawOpen`` and smiles with ``mouthSmile*``.
"""

import math

import numpy as np

from gesture_node import frames
from gesture_node.geometry import unit
from gesture_node.render.drawing import _CIRCLE
from gesture_node.render.drawing import BODY_RGB
from gesture_node.render.drawing import BONE_RADII
from gesture_node.render.drawing import EYE_WHITE_RGB
from gesture_node.render.drawing import FEATURE_RGB
from gesture_node.render.drawing import FINGER_RADII
from gesture_node.render.drawing import HEAD_RADII
from gesture_node.render.drawing import JOINT_RADII
from gesture_node.render.drawing import JOINT_RGB
from gesture_node.render.drawing import LIGHT
from gesture_node.render.drawing import MOUTH_RGB
from gesture_node.render.drawing import shadow_capsules
from gesture_node.render.drawing import SKIN_RGB
from gesture_node.render.drawing import tone
from gesture_node.robot.retarget import axis_angle_to_matrix


# ---------------------------------------------------------------- the character

def _frame_of(body, across):
    """Columns x forward, y left, z up of a segment frame: z = body axis, y ~ ``across``."""
    z = unit(body)
    y = across - np.dot(across, z) * z
    y = unit(y) if np.linalg.norm(y) > 1e-9 else unit(np.cross(z, (1.0, 0.0, 0.0)))
    return np.stack([np.cross(y, z), y, z], axis=1)


def character_solids(cam, body, head_rotation, hands, face, offset=(0.0, 0.0, 0.0)):
    """World-space solids of one gesture frame, the character's pelvis at ``offset``."""
    offset = np.asarray(offset, float)
    body = np.asarray(body, float) + offset
    hands = np.asarray(hands, float) + offset
    j = {name: body[i] for name, i in frames.BODY.items()}
    solids = []
    # torso: belly and chest ellipsoids in the frames of their segments, the chest in front
    chest = _frame_of(j['neck'] - j['spine'], j['left_shoulder'] - j['right_shoulder'])
    belly = _frame_of(j['spine'] - j['pelvis'], j['left_hip'] - j['right_hip'])
    scale = float(np.linalg.norm(j['neck'] - j['pelvis'])) / 0.5
    chest_center = j['spine'] + 0.42 * (j['neck'] - j['spine'])
    torso = [('ellipsoid', j['pelvis'] + 0.45 * (j['spine'] - j['pelvis']),
              belly * (scale * np.array([0.09, 0.13, 0.165])), BODY_RGB, 'smooth'),
             ('ellipsoid', chest_center, chest * (scale * np.array([0.1, 0.155, 0.19])),
              BODY_RGB, 'smooth')]
    solids.append(('group', torso, chest_center, None))
    for (a, b), (ra, rb) in BONE_RADII.items():
        rgb = JOINT_RGB if a == 'head_center' else BODY_RGB
        solids.append(('capsule', j[a], j[b], ra, rb, rgb, 'limb'))
    for name, r in JOINT_RADII.items():
        solids.append(('sphere', j[name], r, JOINT_RGB, 'limb'))
    for hand in hands:
        solids.extend(_hand_solids(hand))
    head = chest @ axis_angle_to_matrix(head_rotation)
    front = j['head_center'] + scale * HEAD_RADII[0] * unit(cam.position - j['head_center'])
    members = _head_solids(cam, j['head_center'], head, scale, face)
    solids.append(('group', members, front, shadow_capsules(members[:1])))
    return solids


def _hand_solids(hand):
    h = frames.HAND
    solids = []
    palm = hand[[h['wrist'], h['thumb_cmc'], h['index_mcp'], h['middle_mcp'], h['ring_mcp'],
                 h['pinky_mcp']]]
    normal = np.cross(palm[2] - palm[0], palm[5] - palm[0])
    if np.linalg.norm(normal) > 1e-9:
        light = abs(float(np.dot(unit(normal), LIGHT)))
        solids.append(('polygon', palm, tone(SKIN_RGB, 0.72 + 0.3 * light), None))
    for a, b in frames.HAND_BONES:
        tip = b.endswith('tip')
        r0, r1 = FINGER_RADII[0], FINGER_RADII[1] if tip else FINGER_RADII[0] * 0.9
        solids.append(('capsule', hand[h[a]], hand[h[b]], r0, r1, SKIN_RGB, 'small'))
    return solids


def _head_solids(cam, center, rotation, scale, face):
    """Solids of the head ellipsoid and its face: eyes, lids, irises, brows, nose, mouth."""
    radii = scale * np.array(HEAD_RADII)
    f = {name: float(face[i]) for name, i in frames.FACE.items()}
    solids = [('ellipsoid', center, rotation * radii, SKIN_RGB, 'smooth')]
    to_camera = cam.position - center

    def patch(y, z, points2d, lift=0.001):
        """World points of ``points2d`` (side, up offsets) wrapped onto the face at (y, z)."""
        side, up = scale * (y + points2d[:, 0]), scale * (z + points2d[:, 1])
        depth = 1.0 - (side / radii[1]) ** 2 - (up / radii[2]) ** 2
        p = np.column_stack([radii[0] * np.sqrt(np.maximum(depth, 0.0)), side, up])
        n = p / radii ** 2
        p = p + lift * scale * n / np.linalg.norm(n, axis=1, keepdims=True)
        y, z = y * scale, z * scale
        at = np.array([radii[0] * math.sqrt(max(1.0 - (y / radii[1]) ** 2 - (z / radii[2]) ** 2,
                                                0.0)), y, z])
        visible = float(np.dot(rotation @ (at / radii ** 2), to_camera - rotation @ at)) > 0.0
        return center + p @ rotation.T, visible

    def add(y, z, points2d, rgb):
        world, visible = patch(y, z, points2d)
        if visible:
            solids.append(('polygon', world, rgb, None))

    phi = np.linspace(0.0, np.pi, 10)
    for side, sign in (('Left', 1.0), ('Right', -1.0)):
        # eye: the white between the lower lid arc and the upper lid, which closes with blink
        w, h = 0.0135, 0.0092 * (1.0 + 0.35 * f[f'eyeWide{side}'])
        close = min(1.0, f[f'eyeBlink{side}'] + 0.3 * f[f'eyeSquint{side}'])
        top = h * (1.0 - 2.0 * close)
        a = w * np.cos(phi)
        lid = np.stack([a, top * np.sin(phi)], axis=1)
        low = np.stack([a, -h * np.sin(phi)], axis=1)[::-1]
        if close < 0.97:
            add(sign * 0.033, 0.005, np.vstack([lid, low]), EYE_WHITE_RGB)
            look_out = f[f'eyeLookOut{side}'] - f[f'eyeLookIn{side}']
            gaze = np.array([0.006 * sign * look_out,
                             0.004 * (f[f'eyeLookUp{side}'] - f[f'eyeLookDown{side}'])])
            iris = gaze + 0.0062 * _CIRCLE
            iris[:, 0] = np.clip(iris[:, 0], -0.98 * w, 0.98 * w)
            s = np.sqrt(np.maximum(1.0 - (iris[:, 0] / w) ** 2, 0.0))
            iris[:, 1] = np.clip(iris[:, 1], -h * s, np.maximum(top * s, -h * s))
            add(sign * 0.033, 0.005, iris, FEATURE_RGB)
        line = np.vstack([lid, (lid + [0.0, 0.0022])[::-1]])
        add(sign * 0.033, 0.005, line, FEATURE_RGB)
        # brow: inner and outer ends raised by browInnerUp / browOuterUp, lowered by browDown
        inner = 0.012 * f['browInnerUp'] - 0.008 * f[f'browDown{side}']
        outer = 0.012 * f[f'browOuterUp{side}'] - 0.005 * f[f'browDown{side}']
        brow = np.array([[-0.019 * sign, inner], [0.019 * sign, outer],
                         [0.019 * sign, outer + 0.0045], [-0.019 * sign, inner + 0.006]])
        add(sign * 0.035, 0.036, brow, FEATURE_RGB)
    nose, visible = patch(0.0, -0.018, np.zeros((1, 2)), lift=0.0)
    if visible:
        solids.append(('sphere', nose[0], 0.0095 * scale, SKIN_RGB, 'small'))
    # mouth: opens with jawOpen (less with mouthClose), corners up with smile, down with frown
    open_ = max(0.0, f['jawOpen'] - 0.7 * f['mouthClose'])
    pucker = max(f['mouthPucker'], f['mouthFunnel'])
    stretch = f['mouthStretchLeft'] + f['mouthStretchRight']
    smile = f['mouthSmileLeft'] + f['mouthSmileRight']
    width = 0.03 * (1.0 + 0.2 * stretch + 0.15 * smile - 0.35 * pucker)
    t = np.linspace(-1.0, 1.0, 13)
    corner = (0.25 + np.where(t > 0, f['mouthSmileLeft'] - f['mouthFrownLeft'],
                              f['mouthSmileRight'] - f['mouthFrownRight'])) * 0.009 * t ** 2
    bulge = 1.0 - t ** 2
    upper = np.stack([width * t, corner + (0.002 + 0.006 * open_) * bulge], axis=1)
    lower = np.stack([width * t, corner - (0.002 + 0.026 * open_) * bulge], axis=1)
    add(0.0, -0.05, np.vstack([upper, lower[::-1]]), MOUTH_RGB)
    return solids
