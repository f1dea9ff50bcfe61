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
A canonical SMPL-X kinematic tree and its forward kinematics, mapped onto the gesture frame.

SMPL-X (Pavlakos et al., CVPR 2019) poses a body with 55 axis-angle joint rotations, each relative
to its parent, around a shape-dependent rest skeleton (the T-pose: arms out along x, palms down).
The SMPL-X model files are licensed separately and cannot ship here, so this module fixes one rest
skeleton instead of regressing joints from the mesh:

* Offsets: the SMPL-X neutral model with zero shape (betas = 0), as tabulated in the ``pos``
  attributes of ProtoMotions' ``protomotions/data/assets/mjcf/smplx_humanoid.xml`` (NVIDIA,
  generated from SMPL-X by smpl_sim), converted from that file's x-forward / y-left / z-up axes to
  SMPL-X's own canonical axes (x left, y up, z forward) and symmetrised: left and right mirrored
  onto their mean, lateral offsets of midline joints set to zero. Rounded to 0.1 mm.
* The jaw and eyes are rotation-only here: no rest offset is modelled for them (their positions
  equal the head joint's); only the jaw rotation is used (for ``jawOpen``).
* Fingertips (SMPL-X has three joints per finger) extend the distal joint by its own incoming
  segment, rotated by the distal joint: distal phalanx length = middle phalanx length.
* Head keypoints are points fixed in the head joint's frame: ``head_center`` 4 cm and
  ``head_top`` 15 cm above the joint, the centre and top of the head box of the same file.

Forward kinematics runs in SMPL-X axes; :data:`SMPLX_TO_REP` turns the results into REP-103 axes
(x forward, y left, z up) of the gesture frame.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from gesture_node import frames

JOINT_NAMES = (
    'pelvis', 'left_hip', 'right_hip', 'spine1', 'left_knee', 'right_knee', 'spine2',
    'left_ankle', 'right_ankle', 'spine3', 'left_foot', 'right_foot', 'neck', 'left_collar',
    'right_collar', 'head', 'left_shoulder', 'right_shoulder', 'left_elbow', 'right_elbow',
    'left_wrist', 'right_wrist', 'jaw', 'left_eye', 'right_eye',
) + tuple(f'{side}_{finger}{k}' for side in ('left', 'right')
          for finger in ('index', 'middle', 'pinky', 'ring', 'thumb') for k in (1, 2, 3))
JOINT = {name: i for i, name in enumerate(JOINT_NAMES)}
N_JOINTS = len(JOINT_NAMES)  # 55

_PARENT_NAMES = {
    'left_hip': 'pelvis', 'right_hip': 'pelvis', 'spine1': 'pelvis', 'left_knee': 'left_hip',
    'right_knee': 'right_hip', 'spine2': 'spine1', 'left_ankle': 'left_knee',
    'right_ankle': 'right_knee', 'spine3': 'spine2', 'left_foot': 'left_ankle',
    'right_foot': 'right_ankle', 'neck': 'spine3', 'left_collar': 'spine3',
    'right_collar': 'spine3', 'head': 'neck', 'left_shoulder': 'left_collar',
    'right_shoulder': 'right_collar', 'left_elbow': 'left_shoulder',
    'right_elbow': 'right_shoulder', 'left_wrist': 'left_elbow', 'right_wrist': 'right_elbow',
    'jaw': 'head', 'left_eye': 'head', 'right_eye': 'head',
}
for _side in ('left', 'right'):
    for _finger in ('index', 'middle', 'pinky', 'ring', 'thumb'):
        _PARENT_NAMES[f'{_side}_{_finger}1'] = f'{_side}_wrist'
        _PARENT_NAMES[f'{_side}_{_finger}2'] = f'{_side}_{_finger}1'
        _PARENT_NAMES[f'{_side}_{_finger}3'] = f'{_side}_{_finger}2'
PARENTS = np.array([-1] + [JOINT[_PARENT_NAMES[n]] for n in JOINT_NAMES[1:]])

# Rest offsets from the parent joint, metres, SMPL-X axes (x left, y up, z forward), for the
# midline joints and the LEFT side; the right side is the mirror image (x negated).
_OFFSETS = {
    'spine1': (0.0, 0.1099, -0.0276), 'spine2': (0.0, 0.1319, -0.0059),
    'spine3': (0.0, 0.0522, 0.0284), 'neck': (0.0, 0.1652, -0.0316),
    'head': (0.0, 0.1605, 0.0207),
    'hip': (0.0607, -0.0983, -0.0236), 'knee': (0.0495, -0.3706, -0.0131),
    'ankle': (-0.0294, -0.4069, -0.0260), 'foot': (0.0431, -0.0582, 0.1186),
    'collar': (0.0470, 0.0846, -0.0103), 'shoulder': (0.1109, 0.0556, -0.0141),
    'elbow': (0.2626, -0.0543, -0.0345), 'wrist': (0.2506, 0.0093, -0.0089),
    'index1': (0.1009, -0.0102, 0.0195), 'index2': (0.0319, 0.0022, 0.0030),
    'index3': (0.0225, -0.0023, 0.0001),
    'middle1': (0.1084, -0.0078, -0.0039), 'middle2': (0.0306, 0.0008, -0.0040),
    'middle3': (0.0235, -0.0020, -0.0041),
    'pinky1': (0.0830, -0.0161, -0.0436), 'pinky2': (0.0155, -0.0011, -0.0120),
    'pinky3': (0.0155, -0.0017, -0.0112),
    'ring1': (0.0964, -0.0108, -0.0272), 'ring2': (0.0280, 0.0015, -0.0053),
    'ring3': (0.0228, -0.0015, -0.0071),
    'thumb1': (0.0396, -0.0195, 0.0258), 'thumb2': (0.0170, 0.0010, 0.0250),
    'thumb3': (0.0205, -0.0052, 0.0155),
}


def _rest_offsets():
    out = np.zeros((N_JOINTS, 3))
    for i, name in enumerate(JOINT_NAMES):
        side, _, part = name.partition('_')
        if name in _OFFSETS:
            out[i] = _OFFSETS[name]
        elif side in ('left', 'right') and part in _OFFSETS:
            out[i] = _OFFSETS[part]
            if side == 'right':
                out[i, 0] = -out[i, 0]
    return out


REST_OFFSETS = _rest_offsets()  # (55, 3); zero for the pelvis, jaw and eyes

# Points fixed in the head joint's frame (SMPL-X axes).
HEAD_CENTER_OFFSET = np.array([0.0, 0.04, 0.0])
HEAD_TOP_OFFSET = np.array([0.0, 0.15, 0.0])

# v_rep = SMPLX_TO_REP @ v_smplx: x forward = z, y left = x, z up = y (a proper rotation).
SMPLX_TO_REP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Our 13 body keypoints: SMPL-X joint for each (head_top / head_center are head-frame points).
# 'spine' is spine2: at 0.24 m above the pelvis it is where the canonical skeleton's spine is.
BODY_SOURCE = {
    'neck': 'neck', 'spine': 'spine2', 'pelvis': 'pelvis',
    'left_hip': 'left_hip', 'right_hip': 'right_hip',
    'left_shoulder': 'left_shoulder', 'left_elbow': 'left_elbow', 'left_wrist': 'left_wrist',
    'right_shoulder': 'right_shoulder', 'right_elbow': 'right_elbow',
    'right_wrist': 'right_wrist',
}


def forward_kinematics(pose):
    """
    Global rotations and joint positions of SMPL-X ``pose`` on the canonical rest skeleton.

    ``pose`` is (T, 55, 3) or (T, 165) axis-angle (rad), joint 0 the global orientation.
    Returns ``rotations`` (T, 55, 3, 3) and ``positions`` (T, 55, 3), SMPL-X axes, metres,
    the pelvis at the origin.
    """
    pose = np.asarray(pose, np.float64).reshape(-1, N_JOINTS, 3)
    t = pose.shape[0]
    local = Rotation.from_rotvec(pose.reshape(-1, 3)).as_matrix().reshape(t, N_JOINTS, 3, 3)
    rotations = np.empty_like(local)
    positions = np.zeros((t, N_JOINTS, 3))
    rotations[:, 0] = local[:, 0]
    for j in range(1, N_JOINTS):
        p = PARENTS[j]
        rotations[:, j] = rotations[:, p] @ local[:, j]
        positions[:, j] = positions[:, p] + rotations[:, p] @ REST_OFFSETS[j]
    return rotations, positions


def body_keypoints(rotations, positions):
    """Our 13 body keypoints (T, 13, 3) from forward kinematics, SMPL-X axes."""
    head = JOINT['head']
    out = np.empty((positions.shape[0], frames.N_BODY, 3))
    for name, source in BODY_SOURCE.items():
        out[:, frames.BODY[name]] = positions[:, JOINT[source]]
    for name, offset in (('head_center', HEAD_CENTER_OFFSET), ('head_top', HEAD_TOP_OFFSET)):
        out[:, frames.BODY[name]] = positions[:, head] + rotations[:, head] @ offset
    return out


def hand_keypoints(rotations, positions):
    """
    Both hands (T, 2, 21, 3) in frames.HAND_JOINTS order (left, right), SMPL-X axes.

    The thumb's cmc/mcp/ip/tip are thumb1/2/3/tip, the other fingers' mcp/pip/dip/tip are
    finger1/2/3/tip.
    """
    out = np.empty((positions.shape[0], 2, frames.N_HAND, 3))
    for h, side in enumerate(frames.HAND_SIDES):
        out[:, h, frames.HAND['wrist']] = positions[:, JOINT[f'{side}_wrist']]
        for finger in frames.FINGERS:
            chain = [JOINT[f'{side}_{finger}{k}'] for k in (1, 2, 3)]
            names = [n for n in frames.HAND_JOINTS if n.startswith(finger + '_')]
            for name, j in zip(names[:3], chain):
                out[:, h, frames.HAND[name]] = positions[:, j]
            distal = chain[2]
            tip = positions[:, distal] + rotations[:, distal] @ REST_OFFSETS[distal]
            out[:, h, frames.HAND[names[3]]] = tip
    return out


def relative_rotation(rotations, joint, reference):
    """Axis-angle (T, 3) of ``joint``'s global rotation in ``reference``'s frame, SMPL-X axes."""
    rel = np.swapaxes(rotations[:, JOINT[reference]], -1, -2) @ rotations[:, JOINT[joint]]
    return Rotation.from_matrix(rel).as_rotvec()


def to_rep(vectors):
    """Express SMPL-X-axes vectors (..., 3) in REP-103 axes (x forward, y left, z up)."""
    return np.asarray(vectors) @ SMPLX_TO_REP.T
