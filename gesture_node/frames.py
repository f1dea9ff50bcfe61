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
The gesture frame: the one owner of joint names, index layouts and the .npz format.

A frame (one time step at 15 Hz) holds

* ``body``          (13, 3)    keypoints in metres, frame ``gesture_body`` (x forward, y left,
  z up, origin at the pelvis),
* ``head_rotation`` (3,)       head orientation relative to the torso, axis-angle (rad),
* ``hands``         (2, 21, 3) left then right hand, 21-joint layout, metres, ``gesture_body``,
* ``face``          (52,)      ARKit blendshape weights in [0, 1].

Everything else imports these names and indices from here.
"""

from dataclasses import dataclass
import math
import os

import numpy as np

from gesture_node.errors import GestureError

FPS = 15

BODY_JOINTS = (
    'head_top', 'head_center', 'neck', 'spine', 'pelvis', 'left_hip', 'right_hip',
    'left_shoulder', 'left_elbow', 'left_wrist', 'right_shoulder', 'right_elbow', 'right_wrist',
)
BODY = {name: i for i, name in enumerate(BODY_JOINTS)}

# Parent -> child pairs of the body skeleton (drawing, bone-length checks).
BODY_BONES = (
    ('head_top', 'head_center'), ('head_center', 'neck'), ('neck', 'spine'),
    ('spine', 'pelvis'), ('pelvis', 'left_hip'), ('pelvis', 'right_hip'),
    ('neck', 'left_shoulder'), ('left_shoulder', 'left_elbow'), ('left_elbow', 'left_wrist'),
    ('neck', 'right_shoulder'), ('right_shoulder', 'right_elbow'),
    ('right_elbow', 'right_wrist'),
)

HAND_SIDES = ('left', 'right')
FINGERS = ('thumb', 'index', 'middle', 'ring', 'pinky')
# The 21-joint hand layout (as MediaPipe and OpenPose): wrist, then 4 joints per finger.
HAND_JOINTS = ('wrist',) + tuple(
    f'{finger}_{joint}'
    for finger in FINGERS
    for joint in (('cmc', 'mcp', 'ip', 'tip') if finger == 'thumb'
                  else ('mcp', 'pip', 'dip', 'tip'))
)
HAND = {name: i for i, name in enumerate(HAND_JOINTS)}
HAND_BONES = tuple(
    (('wrist' if j == 0 else HAND_JOINTS[1 + 4 * f + j - 1]), HAND_JOINTS[1 + 4 * f + j])
    for f in range(len(FINGERS)) for j in range(4)
)

# ARKit's 52 blendshapes, in Apple's documented order.
FACE_BLENDSHAPES = (
    'eyeBlinkLeft', 'eyeLookDownLeft', 'eyeLookInLeft', 'eyeLookOutLeft', 'eyeLookUpLeft',
    'eyeSquintLeft', 'eyeWideLeft', 'eyeBlinkRight', 'eyeLookDownRight', 'eyeLookInRight',
    'eyeLookOutRight', 'eyeLookUpRight', 'eyeSquintRight', 'eyeWideRight',
    'jawForward', 'jawLeft', 'jawRight', 'jawOpen',
    'mouthClose', 'mouthFunnel', 'mouthPucker', 'mouthLeft', 'mouthRight',
    'mouthSmileLeft', 'mouthSmileRight', 'mouthFrownLeft', 'mouthFrownRight',
    'mouthDimpleLeft', 'mouthDimpleRight', 'mouthStretchLeft', 'mouthStretchRight',
    'mouthRollLower', 'mouthRollUpper', 'mouthShrugLower', 'mouthShrugUpper',
    'mouthPressLeft', 'mouthPressRight', 'mouthLowerDownLeft', 'mouthLowerDownRight',
    'mouthUpperUpLeft', 'mouthUpperUpRight',
    'browDownLeft', 'browDownRight', 'browInnerUp', 'browOuterUpLeft', 'browOuterUpRight',
    'cheekPuff', 'cheekSquintLeft', 'cheekSquintRight', 'noseSneerLeft', 'noseSneerRight',
    'tongueOut',
)
FACE = {name: i for i, name in enumerate(FACE_BLENDSHAPES)}

N_BODY = len(BODY_JOINTS)            # 13
N_HAND = len(HAND_JOINTS)            # 21
N_FACE = len(FACE_BLENDSHAPES)       # 52

# Flat per-frame vectors, one per generator decoder.
FACE_DIM = N_FACE                    # 52
BODY_DIM = N_BODY * 3 + 3            # 42: body keypoints then head rotation
HANDS_DIM = 2 * N_HAND * 3           # 126
FRAME_DIM = FACE_DIM + BODY_DIM + HANDS_DIM

assert N_BODY == 13 and N_HAND == 21 and N_FACE == 52

SHAPES = {
    'body': (N_BODY, 3),
    'head_rotation': (3,),
    'hands': (2, N_HAND, 3),
    'face': (N_FACE,),
}


def frames_from_ms(milliseconds):
    """Whole frames of a lookahead in milliseconds, rounded up (133 ms -> 2, 200 ms -> 3)."""
    if not math.isfinite(milliseconds) or milliseconds < 0:
        raise GestureError(f'--lookahead-ms must be a number >= 0, not {milliseconds}')
    return int(math.ceil(milliseconds * FPS / 1000.0 - 1e-9))


@dataclass
class GestureSequence:
    """T frames of gesture at ``fps`` frames per second (arrays float32, leading axis T)."""

    body: np.ndarray            # (T, 13, 3)
    head_rotation: np.ndarray   # (T, 3)
    hands: np.ndarray           # (T, 2, 21, 3)
    face: np.ndarray            # (T, 52)
    fps: float = FPS

    def __post_init__(self):
        for name in SHAPES:
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float32))
        validate_arrays(self.arrays(), context='gesture sequence')

    def __len__(self):
        return self.body.shape[0]

    def arrays(self):
        """Return the four part arrays as a dict."""
        return {name: getattr(self, name) for name in SHAPES}

    def decoder_vectors(self):
        """Return (face (T,52), body (T,42), hands (T,126)): the generator's output layout."""
        t = len(self)
        body = np.concatenate([self.body.reshape(t, -1), self.head_rotation], axis=1)
        return self.face, body, self.hands.reshape(t, -1)

    @classmethod
    def from_decoder_vectors(cls, face, body, hands, fps=FPS):
        """Build a sequence from the generator's (T,52), (T,42), (T,126) outputs."""
        t = face.shape[0]
        return cls(
            body=body[:, :N_BODY * 3].reshape(t, N_BODY, 3),
            head_rotation=body[:, N_BODY * 3:],
            hands=hands.reshape(t, 2, N_HAND, 3),
            face=face,
            fps=fps,
        )

    def frames_between(self, start, stop):
        """Return frames [start, stop) as a new sequence."""
        return GestureSequence(**{k: v[start:stop] for k, v in self.arrays().items()},
                               fps=self.fps)

    def save(self, path, **extra):
        """Write the .npz sequence format of docs/design.md (plus any ``extra`` arrays)."""
        save_npz(path, self, **extra)


def validate_arrays(arrays, context='sequence'):
    """Check shapes, dtypes and finiteness of the part arrays; raise GestureError if wrong."""
    lengths = set()
    for name, frame_shape in SHAPES.items():
        if name not in arrays:
            raise GestureError(f'{context}: missing array {name!r}')
        a = np.asarray(arrays[name])
        if a.ndim != len(frame_shape) + 1 or tuple(a.shape[1:]) != frame_shape:
            raise GestureError(
                f'{context}: {name} has shape {a.shape}, expected (T, '
                f'{", ".join(map(str, frame_shape))})')
        if not np.issubdtype(a.dtype, np.floating):
            raise GestureError(f'{context}: {name} has dtype {a.dtype}, expected float32')
        if not np.all(np.isfinite(a)):
            bad = int(np.argmax(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)))
            raise GestureError(f'{context}: {name} has NaN or inf values (first at frame {bad})')
        lengths.add(a.shape[0])
    if len(lengths) != 1:
        raise GestureError(f'{context}: parts have different frame counts {sorted(lengths)}')
    face = np.asarray(arrays['face'])
    if face.size and (face.min() < -1e-3 or face.max() > 1 + 1e-3):
        raise GestureError(f'{context}: face weights outside [0, 1] '
                           f'(min {face.min():.3f}, max {face.max():.3f})')


def save_npz(path, seq, **extra):
    """Save a GestureSequence (and optional extra arrays, e.g. audio) to ``path``."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = path + '.tmp.npz'
    np.savez(
        tmp,
        fps=np.float32(seq.fps),
        body_joints=np.array(BODY_JOINTS),
        hand_joints=np.array(HAND_JOINTS),
        face_blendshapes=np.array(FACE_BLENDSHAPES),
        **seq.arrays(),
        **extra,
    )
    os.replace(tmp, path)


def load_npz(path):
    """Load a sequence .npz; return (GestureSequence, dict of the other arrays)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise GestureError(f'{path}: no such file') from None
    except Exception as e:  # zipfile / pickle / value errors all mean the same to a user
        raise GestureError(f'{path}: not a readable .npz sequence ({e})') from None
    for key, expected in (('body_joints', BODY_JOINTS), ('hand_joints', HAND_JOINTS),
                          ('face_blendshapes', FACE_BLENDSHAPES)):
        if key in data and tuple(str(x) for x in data[key]) != expected:
            raise GestureError(f'{path}: {key} do not match the gesture_node frame layout')
    fps = float(data.pop('fps', FPS))
    validate_arrays(data, context=path)
    seq = GestureSequence(**{k: data.pop(k) for k in SHAPES}, fps=fps)
    for key in ('body_joints', 'hand_joints', 'face_blendshapes'):
        data.pop(key, None)
    return seq, data
