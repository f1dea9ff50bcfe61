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
Raw tracks -> 15 Hz training clips: keypoints, confidences, gap filling, smoothing, resampling.

1. **Axes.** MediaPipe's (x image-right, y down, z away from the camera) become REP-103 with the
   person facing the camera: x forward = -z, y left = +x (the person's left is the image's
   right), z up = -y (:data:`MP_TO_REP`, a proper rotation).
2. **Body** (13 keypoints, metres, pelvis at the origin) from the pose world landmarks:
   pelvis = mid-hips, neck = mid-shoulders, spine = midway neck-pelvis, head_center = mid-ears,
   head_top = :data:`HEAD_TOP_PER_EAR_SPAN` x the ear span above head_center along the face's
   up (mouth -> eyes).
3. **Hands** from the holistic hand landmarks (image x, y and relative depth z, in pixels),
   wrist-relative, scaled so that the palm (wrist, index/middle/pinky bases) has the canonical
   hand's size, turned into REP axes and put at the body's wrists. (Holistic gives no metric
   hand world landmarks; its hands follow the pose's wrists, so left is the person's left.)
4. **Face** weights: the face landmarker's blendshapes, else :mod:`.face_geometry`.
   **head_rotation**: the head's axes (facial transformation matrix, else the mesh) relative
   to the chest frame (z spine -> neck, y right -> left shoulder), axis-angle.
5. **Confidence** per frame: a body is *anchored* when the shoulders are visible (visibility
   >= :data:`VISIBLE`) and the hips at least inferred (>= :data:`HIPS_INFERRED`; a desk may hide
   them, a face close-up has them out of the picture) - every keypoint is relative to the
   pelvis, so an unanchored body gets confidence 0 throughout. Joints: 1 when anchored and
   visible. Hands: tracked and their wrist confident. Face: tracked. head_center also needs
   the face (it carries head_rotation).
6. **Spans.** A frame is usable when its body is anchored or its face tracked. Runs of unusable
   frames longer than :data:`MAX_GAP` frames cut the video into spans; spans shorter than
   :data:`MIN_CLIP_S` are dropped. Inside a span every gap of a part of up to :data:`MAX_GAP`
   video frames is filled by cubic interpolation (confidence :data:`INTERPOLATED`), longer ones
   hold the nearest tracked value (confidence 0).
7. **Smoothing** of body, hands (wrist-relative) and head rotation with a Gaussian of 0.1 s
   (sigma = 1.5 frames at 15 Hz, the paper's), at the video rate, which makes it the
   anti-alias filter of step 8 as well. The face is not smoothed.
8. **Resampling** to 15 Hz by time: frame k of a clip is at ``start + k / 15`` s on the audio
   clock, linearly interpolated from the video frames' own timestamps (25, 29.97, 30 fps or
   variable); a resampled confidence is the lower of its two neighbours'.
9. **Bone lengths** (default on, like the BEAT2 importer): every bone set to the canonical
   skeleton's length along its tracked direction (hands move with their wrists), so clips from
   different people and corpora share one body. Off, the tracker's own lengths stay.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from gesture_node import frames
from gesture_node import skeleton
from gesture_node import smoothing
from gesture_node.data.annotate import face_geometry
from gesture_node.data.importers.beat2 import fit_bone_lengths
from gesture_node.geometry import unit

MP_TO_REP = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
GL_TO_MP = np.diag([1.0, -1.0, -1.0])    # the face matrix's camera (OpenGL) -> MediaPipe axes

VISIBLE = 0.5           # pose visibility of a joint that counts as seen
HIPS_INFERRED = 0.3     # mean hip visibility below which the hips are out of the picture
MAX_GAP = 8             # video frames a gap may span and still be interpolated
INTERPOLATED = 0.5      # confidence of interpolated frames
MIN_CLIP_S = 1.0        # shorter spans are dropped
SMOOTH_S = smoothing.DEFAULT_SIGMA / frames.FPS   # 0.1 s
HEAD_TOP_PER_EAR_SPAN = 0.75

# MediaPipe pose landmark indices.
POSE = {'nose': 0, 'left_eye': 2, 'right_eye': 5, 'left_ear': 7, 'right_ear': 8,
        'mouth_left': 9, 'mouth_right': 10, 'left_shoulder': 11, 'right_shoulder': 12,
        'left_elbow': 13, 'right_elbow': 14, 'left_wrist': 15, 'right_wrist': 16,
        'left_hip': 23, 'right_hip': 24}
PALM = ((0, 5), (0, 9), (0, 17), (5, 17))     # wrist-index, wrist-middle, wrist-pinky, across


def to_rep(points):
    """MediaPipe-axes points (..., 3) -> REP-103 axes of a person facing the camera."""
    return np.asarray(points, np.float64) @ MP_TO_REP.T


def _mid(a, b):
    return 0.5 * (a + b)


def body_keypoints(pose_world):
    """Return the 13 body keypoints (N, 13, 3), REP, pelvis at the origin, from world landmarks."""
    p = to_rep(pose_world)
    j = {name: p[:, i] for name, i in POSE.items()}
    out = np.zeros(p.shape[:1] + (frames.N_BODY, 3))
    pelvis = _mid(j['left_hip'], j['right_hip'])
    neck = _mid(j['left_shoulder'], j['right_shoulder'])
    head = _mid(j['left_ear'], j['right_ear'])
    up = unit(_mid(j['left_eye'], j['right_eye']) - _mid(j['mouth_left'], j['mouth_right']))
    span = np.linalg.norm(j['left_ear'] - j['right_ear'], axis=-1, keepdims=True)
    named = {'head_top': head + HEAD_TOP_PER_EAR_SPAN * span * up, 'head_center': head,
             'neck': neck, 'spine': _mid(neck, pelvis), 'pelvis': pelvis}
    for side in frames.HAND_SIDES:
        for part in ('hip', 'shoulder', 'elbow', 'wrist'):
            named[f'{side}_{part}'] = j[f'{side}_{part}']
    for name, i in frames.BODY.items():
        out[:, i] = named[name] - pelvis
    return out


def body_confidence(visibility, tracked):
    """Return (anchored (N,) bool, joint confidence (N, 13) in {0, 1})."""
    v = np.asarray(visibility, np.float64)
    seen = v >= VISIBLE
    hips = 0.5 * (v[:, POSE['left_hip']] + v[:, POSE['right_hip']])
    anchored = (tracked & seen[:, POSE['left_shoulder']] & seen[:, POSE['right_shoulder']]
                & (hips >= HIPS_INFERRED))
    head = seen[:, [POSE[k] for k in ('left_eye', 'right_eye', 'left_ear', 'right_ear')]]
    conf = np.repeat(anchored[:, None], frames.N_BODY, axis=1)
    conf[:, frames.BODY['head_top']] &= head.all(axis=1)
    conf[:, frames.BODY['head_center']] &= head.all(axis=1)
    for side in frames.HAND_SIDES:
        for part in ('shoulder', 'elbow', 'wrist'):
            conf[:, frames.BODY[f'{side}_{part}']] &= seen[:, POSE[f'{side}_{part}']]
    return anchored, conf.astype(np.float32)


def palm_size(hand):
    """Sum of the palm distances :data:`PALM` of hands (..., 21, 3)."""
    return sum(np.linalg.norm(hand[..., a, :] - hand[..., b, :], axis=-1) for a, b in PALM)


CANONICAL_PALM = float(palm_size(skeleton.rest_hands()[0]))


def hand_shapes(hands_image, width, height):
    """Wrist-relative hands (N, 2, 21, 3), REP metres, canonical palm size, NaN where lost."""
    px = np.asarray(hands_image, np.float64) * np.array([width, height, width], np.float64)
    rel = px - px[..., :1, :]
    scale = CANONICAL_PALM / np.maximum(palm_size(rel), 1e-9)
    return to_rep(rel * scale[..., None, None])


def matrix_head_axes(face_matrix):
    """Head axes (N, 3, 3), MediaPipe axes, columns forward/left/up, from face matrices."""
    m = np.asarray(face_matrix, np.float64)[:, :3, :3]
    axes = GL_TO_MP @ m[:, :, [2, 0, 1]]
    u, _, vt = np.linalg.svd(np.nan_to_num(axes))
    rot = u @ vt
    rot[~np.isfinite(m).all(axis=(1, 2))] = np.nan
    return rot


def head_rotation(axes_mp, body):
    """Axis-angle (N, 3) of head axes (MediaPipe axes) relative to the chest; NaN if unknown."""
    head = MP_TO_REP @ np.asarray(axes_mp, np.float64)
    rel = np.swapaxes(skeleton.chest_frames(body), -1, -2) @ head
    out = np.full((len(rel), 3), np.nan)
    ok = np.isfinite(rel).all(axis=(1, 2))
    if ok.any():
        out[ok] = Rotation.from_matrix(rel[ok]).as_rotvec()
    return out


def gap_runs(valid):
    """(start, stop) of every run of False in the bool array ``valid``."""
    v = np.concatenate([[True], np.asarray(valid, bool), [True]])
    edges = np.flatnonzero(np.diff(v.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2]))


def fill_gaps(values, valid, max_gap=MAX_GAP, support=4):
    """
    Fill invalid frames of ``values`` (N, ...); return (filled, interpolated (N,) bool).

    A gap of up to ``max_gap`` frames with tracked frames on both sides is bridged by a cubic
    spline through up to ``support`` tracked frames each side; every other invalid frame takes
    the nearest tracked value. Without any tracked frame the values are returned unchanged.
    """
    values = np.array(values, np.float64)
    valid = np.asarray(valid, bool)
    n = len(values)
    interpolated = np.zeros(n, bool)
    if valid.all() or not valid.any():
        return values, interpolated
    flat = values.reshape(n, -1)
    tracked = np.flatnonzero(valid)
    for a, b in gap_runs(valid):
        if 0 < a and b < n and b - a <= max_gap:
            left = [i for i in range(a - 1, max(-1, a - 1 - support), -1) if valid[i]]
            right = [i for i in range(b, min(n, b + support)) if valid[i]]
            known = np.array(sorted(left[:support]) + right[:support])
            if len(known) >= 3:
                spline = CubicSpline(known, flat[known], axis=0, bc_type='natural')
                flat[a:b] = spline(np.arange(a, b))
            else:
                w = (np.arange(a, b) - (a - 1)) / (b - (a - 1))
                flat[a:b] = (1 - w)[:, None] * flat[a - 1] + w[:, None] * flat[b]
            interpolated[a:b] = True
        else:
            for i in range(a, b):
                k = np.searchsorted(tracked, i)
                near = [tracked[m] for m in (k - 1, k) if 0 <= m < len(tracked)]
                flat[i] = flat[min(near, key=lambda t: abs(t - i))]
    return flat.reshape(values.shape), interpolated


def fill_part(values, confidence, max_gap=MAX_GAP):
    """Fill a part's untracked frames; return (values, confidence with INTERPOLATED frames)."""
    confidence = np.asarray(confidence, np.float32)
    frame_conf = confidence if confidence.ndim == 1 else confidence.max(axis=1)
    valid = (frame_conf > 0) & np.isfinite(values).reshape(len(values), -1).all(axis=1)
    filled, interpolated = fill_gaps(values, valid, max_gap)
    confidence = confidence * valid.reshape((-1,) + (1,) * (confidence.ndim - 1))
    bridged = np.where(interpolated, INTERPOLATED, 0.0).astype(np.float32)
    if confidence.ndim > 1:
        bridged = bridged[:, None] * np.ones(confidence.shape[1:], np.float32)
    return filled, np.maximum(confidence, bridged)


def usable_spans(usable, max_gap=MAX_GAP, min_frames=1):
    """(start, stop) of the spans of ``usable`` frames, bridging runs of <= ``max_gap`` others."""
    usable = np.asarray(usable, bool)
    keep = usable.copy()
    for a, b in gap_runs(usable):
        if 0 < a and b < len(usable) and b - a <= max_gap:
            keep[a:b] = True
    spans = [(int(a), int(b)) for a, b in gap_runs(~keep)]
    return [(a, b) for a, b in spans if b - a >= min_frames]


def resample_times(start, stop, fps=frames.FPS):
    """15 Hz frame times start, start + 1/15, ... not after ``stop`` (seconds)."""
    n = int(math.floor((stop - start) * fps + 1e-6)) + 1
    return start + np.arange(max(n, 0)) / fps


def resample(times, values, new_times):
    """Linear interpolation of ``values`` (N, ...) at ``times`` (increasing) to ``new_times``."""
    values = np.asarray(values, np.float64)
    flat = values.reshape(len(values), -1)
    out = np.stack([np.interp(new_times, times, flat[:, d]) for d in range(flat.shape[1])], 1)
    return out.reshape((len(new_times),) + values.shape[1:])


def resample_confidence(times, confidence, new_times):
    """Confidence at ``new_times``: the lower of the two video frames around each time."""
    confidence = np.asarray(confidence, np.float32)
    hi = np.clip(np.searchsorted(times, new_times, side='left'), 0, len(times) - 1)
    lo = np.clip(hi - 1, 0, len(times) - 1)
    exact = np.isclose(times[hi], new_times, atol=1e-6)
    lo = np.where(exact, hi, lo)
    return np.minimum(confidence[lo], confidence[hi])


@dataclass
class Part:
    """One 15 Hz training clip cut from a video: motion, confidences and its start time (s)."""

    start: float
    sequence: frames.GestureSequence
    confidence: dict


@dataclass
class Frames:
    """Per-video-frame motion in the gesture layout (REP, metres) with confidences."""

    times: np.ndarray
    body: np.ndarray            # (N, 13, 3)
    hands: np.ndarray           # (N, 2, 21, 3) wrist-relative
    head_rotation: np.ndarray   # (N, 3)
    face: np.ndarray            # (N, 52)
    body_conf: np.ndarray       # (N, 13)
    hands_conf: np.ndarray      # (N, 2)
    face_conf: np.ndarray       # (N,)
    anchored: np.ndarray        # (N,) bool


def track_frames(tracks):
    """Turn raw Tracks into per-frame gesture-layout arrays and confidences (steps 1-5)."""
    pose_tracked = np.isfinite(tracks.pose_world).all(axis=(1, 2))
    body = body_keypoints(tracks.pose_world)
    anchored, body_conf = body_confidence(tracks.pose_visibility, pose_tracked)
    hands = hand_shapes(tracks.hands_image, tracks.width, tracks.height)
    hands_tracked = np.isfinite(hands).all(axis=(2, 3))
    wrists = body_conf[:, [frames.BODY['left_wrist'], frames.BODY['right_wrist']]]
    hands_conf = (hands_tracked * wrists).astype(np.float32)
    if tracks.blendshapes is not None:
        face = np.asarray(tracks.blendshapes, np.float64)
        axes = matrix_head_axes(tracks.face_matrix)
    else:
        face = face_geometry.face_weights(tracks.face_measures).astype(np.float64)
        axes = tracks.face_axes
    face_conf = np.isfinite(face).all(axis=1).astype(np.float32)
    head = head_rotation(axes, body)
    head_ok = np.isfinite(head).all(axis=1)
    for name in ('head_top', 'head_center'):
        body_conf[:, frames.BODY[name]] *= head_ok
    return Frames(times=np.asarray(tracks.times, np.float64), body=body, hands=hands,
                  head_rotation=head, face=face, body_conf=body_conf, hands_conf=hands_conf,
                  face_conf=face_conf, anchored=anchored)


def _rest_defaults():
    body, _, hands, _ = skeleton.rest_frame()
    wrists = body[[frames.BODY['left_wrist'], frames.BODY['right_wrist']]]
    return body, hands - wrists[:, None]


def make_parts(f, fps, audio_duration=math.inf, canonical_lengths=True,
               min_clip_s=MIN_CLIP_S):
    """Cut per-frame motion ``f`` (Frames) at ``fps`` into 15 Hz clips (steps 6-9)."""
    inside = (f.times >= 0.0) & (f.times <= audio_duration - 1.0 / frames.FPS)
    usable = inside & (f.anchored | (f.face_conf > 0))
    sigma = SMOOTH_S * fps
    rest_body, rest_hands = _rest_defaults()
    parts = []
    for a, b in usable_spans(usable, MAX_GAP, max(2, int(math.ceil(min_clip_s * fps)))):
        times = f.times[a:b]
        body, body_conf = fill_part(f.body[a:b], f.body_conf[a:b])
        tracked_body = np.isfinite(f.body[a:b]).all(axis=(1, 2))
        body[~np.isfinite(body).all(axis=(1, 2))] = rest_body
        if not tracked_body.any():
            body[:] = rest_body
        hands = np.empty_like(f.hands[a:b])
        hands_conf = np.empty_like(f.hands_conf[a:b])
        for h in range(2):
            hands[:, h], hands_conf[:, h] = fill_part(f.hands[a:b, h], f.hands_conf[a:b, h])
            lost = ~np.isfinite(hands[:, h]).all(axis=(1, 2))
            hands[lost, h] = rest_hands[h]
        head, head_conf = fill_part(f.head_rotation[a:b], f.body_conf[a:b, 1])
        head[~np.isfinite(head).all(axis=1)] = 0.0
        face, face_conf = fill_part(f.face[a:b], f.face_conf[a:b])
        face[~np.isfinite(face).all(axis=1)] = 0.0
        for name in ('head_top', 'head_center'):
            body_conf[:, frames.BODY[name]] = np.minimum(body_conf[:, frames.BODY[name]],
                                                         head_conf)
        n = b - a
        body = smoothing.smooth_offline(body.reshape(n, -1), sigma).reshape(body.shape)
        hands = smoothing.smooth_offline(hands.reshape(n, -1), sigma).reshape(hands.shape)
        head = smoothing.smooth_offline(head, sigma)
        new_times = resample_times(times[0], times[-1])
        body_15 = resample(times, body, new_times)
        wrists = body_15[:, [frames.BODY['left_wrist'], frames.BODY['right_wrist']]]
        hands_15 = resample(times, hands, new_times) + wrists[:, :, None]
        if canonical_lengths:
            body_15, hands_15 = fit_bone_lengths(body_15, hands_15)
        seq = frames.GestureSequence(
            body=body_15, head_rotation=resample(times, head, new_times),
            hands=hands_15, face=np.clip(resample(times, face, new_times), 0.0, 1.0))
        confidence = {
            'confidence_body': resample_confidence(times, body_conf, new_times),
            'confidence_hands': resample_confidence(times, hands_conf, new_times),
            'confidence_face': resample_confidence(times, face_conf, new_times),
        }
        parts.append(Part(start=float(new_times[0]), sequence=seq, confidence=confidence))
    return parts


def tracked_bone_lengths(f):
    """Median tracked shoulder width, upper arm and forearm (m) over anchored frames."""
    body = f.body[f.anchored]
    if not len(body):
        return {'shoulder_width': None, 'upper_arm': None, 'forearm': None}

    def length(a, b):
        return float(np.median(np.linalg.norm(body[:, frames.BODY[a]] - body[:, frames.BODY[b]],
                                              axis=-1)))
    return {
        'shoulder_width': length('left_shoulder', 'right_shoulder'),
        'upper_arm': 0.5 * (length('left_shoulder', 'left_elbow')
                            + length('right_shoulder', 'right_elbow')),
        'forearm': 0.5 * (length('left_elbow', 'left_wrist')
                          + length('right_elbow', 'right_wrist')),
    }
