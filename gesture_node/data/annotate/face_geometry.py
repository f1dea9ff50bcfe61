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
Face weights and head axes from the 468-point face mesh by geometry (no face landmarker model).

This is an approximation of MediaPipe's blendshape model, used when ``gesture annotate`` runs
without ``--face-model``. Only eight of the 52 weights are estimated; the other 44 stay 0:

* ``jawOpen`` = :data:`JAW_PER_LIP_GAP` x the inner-lip gap (landmarks 13-14) divided by the
  distance between the outer eye corners (33-263, the face size, which the jaw does not move).
  The gain is a least-squares fit to the face landmarker's ``jawOpen`` on the shared material
  (against the landmarker, 15 Hz clips: r = 0.86-0.98 on the ten GRID videos, 0.61 on
  oliver_half).
* ``eyeBlinkLeft/Right`` = 1 - (lid gap / eye width) / the video's open-eye value (its 90th
  percentile: eyes are open most of the time), so the person's own eye shape cancels out.
  Against the landmarker's blink: r = 0.6-0.96 on the GRID videos with blinks, 0.8 on
  oliver_half (0.1-0.4 on the two without a blink, where both are noise).
* ``browInnerUp``, ``browOuterUp*``, ``browDown*``: brow-to-eye-corner distance / face size,
  relative to the video's median (taken as neutral), :data:`BROW_RANGE` of that ratio = weight 1.
  Brow motion is small next to mesh noise: against the landmarker r ranges from -0.5 to 0.7
  per video, so treat these three as little more than noise.

"Left" is the person's left (ARKit's convention): mesh landmarks 263/362/386/374/336/300 are
the person's left eye and brow (they lie on the image's right in a frontal, unmirrored video).
Coordinates are the mesh's normalised image coordinates scaled to pixels (x * width, y * height,
z * width): MediaPipe's z has roughly the scale of x.
"""

import numpy as np

from gesture_node import frames

JAW_PER_LIP_GAP = 2.2       # jawOpen per (inner lip gap / outer eye-corner distance)
OPEN_EYE_PERCENTILE = 90.0
BROW_RANGE = 0.03           # change of brow-eye distance / face size that counts as weight 1

FACE_WIDTH = (33, 263)      # outer eye corners: right, left
LIPS = (13, 14)             # inner upper and lower lip, centre
EYES = {                    # corners (outer, inner), lids (upper, lower)
    'Left': ((263, 362), (386, 374)),
    'Right': ((33, 133), (159, 145)),
}
BROWS = {                   # (inner brow, inner eye corner), (outer brow, outer eye corner)
    'Left': ((336, 362), (300, 263)),
    'Right': ((107, 133), (70, 33)),
}
UNDER_NOSE, BETWEEN_BROWS = 2, 9     # rigid points (the chin moves with the jaw)


def to_pixels(mesh, width, height):
    """Normalised mesh coordinates (..., 468, 3) -> pixel units (x*w, y*h, z*w)."""
    return np.asarray(mesh, np.float64) * np.array([width, height, width], np.float64)


def _distance(mesh, a, b):
    return np.linalg.norm(mesh[:, a] - mesh[:, b], axis=-1)


def _robust(values, valid, percentile):
    chosen = values[valid & np.isfinite(values)]
    return float(np.percentile(chosen, percentile)) if chosen.size else np.nan


MEASURES = ('lip_gap', 'eye_Left', 'eye_Right', 'brow_inner_Left', 'brow_outer_Left',
            'brow_inner_Right', 'brow_outer_Right')


def measures(mesh):
    """
    Return the face's shape ratios (N, 7), :data:`MEASURES` order, from meshes (N, 468, 3).

    Lip gap and brow-eye distances are divided by the face size, lid gaps by the eye's width;
    NaN rows where the mesh is NaN. Seven numbers per frame are all :func:`face_weights` needs.
    """
    mesh = np.asarray(mesh, np.float64)
    size = np.maximum(_distance(mesh, *FACE_WIDTH), 1e-9)
    out = [_distance(mesh, *LIPS) / size]
    for side in ('Left', 'Right'):
        (outer, inner), (upper, lower) = EYES[side]
        out.append(_distance(mesh, upper, lower)
                   / np.maximum(_distance(mesh, outer, inner), 1e-9))
    for side in ('Left', 'Right'):
        (brow_in, eye_in), (brow_out, eye_out) = BROWS[side]
        out += [_distance(mesh, brow_in, eye_in) / size, _distance(mesh, brow_out, eye_out) / size]
    return np.stack(out, axis=-1)


def face_weights(ratios):
    """
    Blendshape weights (N, 52) in [0, 1] from :func:`measures` rows; NaN rows stay NaN.

    The open-eye and neutral-brow references are taken over all tracked frames given, so pass
    one whole video at a time.
    """
    ratios = np.asarray(ratios, np.float64)
    m = {name: ratios[:, i] for i, name in enumerate(MEASURES)}
    valid = np.isfinite(ratios).all(axis=1)
    out = np.full((len(ratios), frames.N_FACE), np.nan, np.float32)
    if not valid.any():
        return out
    w = np.zeros((len(ratios), frames.N_FACE))
    w[:, frames.FACE['jawOpen']] = JAW_PER_LIP_GAP * m['lip_gap']
    inner_raise = []
    for side in ('Left', 'Right'):
        eye = m[f'eye_{side}']
        opened = _robust(eye, valid, OPEN_EYE_PERCENTILE)
        w[:, frames.FACE[f'eyeBlink{side}']] = 1.0 - eye / max(opened, 1e-9)
        inner = (m[f'brow_inner_{side}'] - _robust(m[f'brow_inner_{side}'], valid, 50.0))
        outer = (m[f'brow_outer_{side}'] - _robust(m[f'brow_outer_{side}'], valid, 50.0))
        inner, outer = inner / BROW_RANGE, outer / BROW_RANGE
        inner_raise.append(inner)
        w[:, frames.FACE[f'browOuterUp{side}']] = outer
        w[:, frames.FACE[f'browDown{side}']] = -0.5 * (inner + outer)
    w[:, frames.FACE['browInnerUp']] = 0.5 * (inner_raise[0] + inner_raise[1])
    out[valid] = np.clip(w[valid], 0.0, 1.0)
    return out


def head_axes(mesh):
    """
    Head orientation (N, 3, 3) from pixel-unit meshes, MediaPipe axes; NaN where untracked.

    Columns: forward (out of the face), the person's left (right eye outer corner -> left eye
    outer corner) and up (under the nose -> between the brows, made orthogonal to left). Against
    the face landmarker's transformation matrix these axes differ by a per-video constant of
    -8 to +1 degrees of pitch (mean -1.8) and by < 1 degree frame to frame.
    """
    mesh = np.asarray(mesh, np.float64)
    left = mesh[:, FACE_WIDTH[1]] - mesh[:, FACE_WIDTH[0]]
    left /= np.linalg.norm(left, axis=-1, keepdims=True)
    up = mesh[:, BETWEEN_BROWS] - mesh[:, UNDER_NOSE]
    up -= np.sum(up * left, axis=-1, keepdims=True) * left
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    forward = np.cross(left, up)
    return np.stack([forward, left, up], axis=-1)
