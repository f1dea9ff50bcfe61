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

"""Vector geometry shared by the retargeting, the URDF model, the renderer and the annotator."""

import math

import numpy as np


def unit(v, min_norm=1e-12, degenerate=None):
    """
    Return ``v`` (..., 3) scaled to unit length along its last axis.

    A vector shorter than ``min_norm`` becomes ``degenerate`` (NaN where a caller must see that
    there is no direction), or, with ``degenerate`` None, is divided by ``min_norm`` and stays
    near zero.
    """
    v = np.asarray(v, float)
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if degenerate is None:
        return v / np.maximum(norm, min_norm)
    long_enough = norm > min_norm
    return np.where(long_enough, v / np.where(long_enough, norm, 1.0), degenerate)


def rotation_about(axis, angle):
    """Return the 3x3 rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return np.array([
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ])


def axis_angle_to_matrix(rotvec):
    """Return the rotation matrix of an axis-angle vector; all NaN for a non-finite one."""
    rotvec = np.asarray(rotvec, float)
    angle = np.linalg.norm(rotvec)
    if not math.isfinite(angle):
        return np.full((3, 3), math.nan)  # the safety filter holds joints fed NaN
    if angle < 1e-12:
        return np.eye(3)
    return rotation_about(rotvec / angle, angle)


def axis_angle_matrices(rotvecs):
    """Return the (N, 3, 3) rotation matrices of (N, 3) axis-angle vectors (Rodrigues)."""
    rotvecs = np.asarray(rotvecs, float).reshape(-1, 3)
    angle = np.linalg.norm(rotvecs, axis=1)
    axis = rotvecs / np.maximum(angle, 1e-12)[:, None]
    k = np.zeros((len(rotvecs), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k -= np.swapaxes(k, 1, 2)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)
