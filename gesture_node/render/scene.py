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
``gesture render``: a gesture sequence as a video of the abstract 3D character (and a robot).

Software rendering with numpy and Pillow, no OpenGL. A fixed perspective camera looks at the
character from the front-left (the character faces +x, the camera sits on +x and a little to
the character's left, +y). Every solid is projected, sorted by depth and painted far to near
(painter's algorithm): bones as shaded capsules, joints as spheres, a torso of ellipsoids, both
hands with every finger bone, and a head oriented by ``head_rotation`` with eyes whose lids close
with ``eyeBlink*``, irises that follow ``eyeLook*``, brows that move with ``brow*`` and a mouth
that opens with ``jawOpen`` and smiles with ``mouthSmile*``. Shading is a stack of shrinking,
lighter layers shifted towards the light; the soft ground shadow is drawn at quarter resolution
and blurred; the figure is drawn at twice the resolution and averaged down (anti-aliasing).

The optional robot (gesture_node.render.robot) stands beside the character, driven by the
same sequence through its joint map and safety filter. Video: the 15 fps sequence is linearly
interpolated to 30 fps and piped as raw RGB into ffmpeg (H.264, yuv420p, AAC audio).
"""

import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
from PIL import Image
from PIL import ImageDraw
from PIL import ImageFilter
from tqdm import tqdm

from gesture_node import frames
from gesture_node.audio import io
from gesture_node.errors import GestureError
from gesture_node.geometry import unit
from gesture_node.render.robot import resolve_robot
from gesture_node.render.robot import RobotFigure
from gesture_node.robot.retarget import axis_angle_to_matrix

SIZE = (1280, 720)
VIDEO_FPS = 30
AUDIO_RATE = 48000
FLOOR_Z = -0.45                 # m below the pelvis (the bundled robot's stand ends here)
ROBOT_SPACING = 1.3             # m between the character and the robot
MAX_LENGTH_MISMATCH_S = 0.5     # audio vs motion: pad/trim below this, refuse above

SUPERSAMPLE = 2
SHADOW_SCALE = 4
SHADOW_OPACITY = 0.42


LIGHT = unit((0.5, -0.45, 1.0))    # towards the key light: front, the character's right, above
SHADOW_LIGHT = unit((0.15, -0.12, 1.0))  # the shadow's light: nearly overhead

BACKGROUND_TOP = (251, 251, 252)
BACKGROUND_BOTTOM = (226, 229, 235)
GRID_RGB = (150, 160, 178)
BODY_RGB = (86, 122, 180)       # torso and limbs
JOINT_RGB = (232, 148, 96)      # joints: the second tone
SKIN_RGB = (238, 226, 212)      # head and hands
FEATURE_RGB = (52, 46, 54)      # brows, lid lines, iris
MOUTH_RGB = (122, 52, 62)
EYE_WHITE_RGB = (252, 252, 250)

# Shading styles: (radius factor, tone) per layer; tone < 1 darkens, > 1 lightens.
STYLES = {
    'smooth': tuple(zip((1.0, 0.95, 0.88, 0.8, 0.7, 0.58, 0.44, 0.28),
                        (0.74, 0.8, 0.86, 0.92, 0.98, 1.04, 1.1, 1.18))),
    'limb': tuple(zip((1.0, 0.86, 0.7, 0.5, 0.28), (0.74, 0.85, 0.95, 1.05, 1.17))),
    'small': ((1.0, 0.78), (0.6, 1.04)),
}

# Radii (m) at the two ends of the drawn body bones; torso and head are ellipsoids.
BONE_RADII = {
    ('head_center', 'neck'): (0.036, 0.04),
    ('neck', 'left_shoulder'): (0.042, 0.045), ('neck', 'right_shoulder'): (0.042, 0.045),
    ('left_shoulder', 'left_elbow'): (0.042, 0.035),
    ('right_shoulder', 'right_elbow'): (0.042, 0.035),
    ('left_elbow', 'left_wrist'): (0.034, 0.026), ('right_elbow', 'right_wrist'): (0.034, 0.026),
}
JOINT_RADII = {'left_shoulder': 0.05, 'right_shoulder': 0.05, 'left_elbow': 0.039,
               'right_elbow': 0.039, 'left_wrist': 0.03, 'right_wrist': 0.03}
HEAD_RADII = (0.1, 0.088, 0.112)        # forward, side, up (m)
FINGER_RADII = (0.0115, 0.009)         # at the finger base and at the tip


class Camera:
    """A pinhole camera at ``position`` looking at ``target`` with z up; pixels of ``size``."""

    def __init__(self, position, target, size=SIZE, fov_deg=26.0):
        self.position = np.asarray(position, float)
        self.target = np.asarray(target, float)
        self.size = tuple(int(s) for s in size)
        forward = unit(self.target - self.position)
        right = unit(np.cross(forward, (0.0, 0.0, 1.0)))
        up = np.cross(right, forward)
        self.rotation = np.stack([right, up, forward])       # rows: world -> camera
        self.focal = 0.5 * self.size[1] / math.tan(math.radians(fov_deg) / 2.0)
        self.fov_deg = fov_deg

    def to_camera(self, points):
        """World points (..., 3) in camera coordinates (x right, y up, z depth)."""
        return (np.asarray(points, float) - self.position) @ self.rotation.T

    def project(self, points):
        """Pixel coordinates (..., 2) and depths (...) of world points (..., 3)."""
        c = self.to_camera(points)
        z = np.maximum(c[..., 2], 1e-3)
        uv = c[..., :2] * (self.focal / z)[..., None]
        uv[..., 0] += 0.5 * self.size[0]
        uv[..., 1] = 0.5 * self.size[1] - uv[..., 1]
        return uv, z

    def ellipse(self, center, axes):
        """Projected ellipsoid (centre, semi-axes ``axes`` columns): centre px, 2x2 axes, depth."""
        x, y, z = self.to_camera(center)
        z = max(z, 1e-3)
        jacobian = (self.focal / z) * np.array([[1.0, 0.0, -x / z], [0.0, -1.0, y / z]])
        m = jacobian @ self.rotation @ axes
        w, u = np.linalg.eigh(m @ m.T)
        uv, _ = self.project(center)
        return uv, u * np.sqrt(np.maximum(w, 0.0)), z

    def screen_direction(self, v):
        """Return the unit 2D pixel direction of the world direction ``v``."""
        c = self.rotation @ v
        return unit((c[0], -c[1]))

    @classmethod
    def framing(cls, points, size=SIZE, azimuth_deg=28.0, elevation_deg=9.0, margin=0.07):
        """Make a camera from the front-left that sees every one of ``points`` (N, 3)."""
        points = np.asarray(points, float)
        lo, hi = np.min(points, axis=0), np.max(points, axis=0)
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                              math.sin(el)])
        target = 0.5 * (lo + hi)
        distance = 3.0 * float(np.linalg.norm(hi - lo)) + 1.0
        for _ in range(12):
            cam = cls(target + distance * direction, target, size)
            uv, _ = cam.project(points)
            (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
            shift = np.array([0.5 * (u0 + u1) - 0.5 * size[0], 0.5 * (v0 + v1) - 0.5 * size[1]])
            target = target + (distance / cam.focal) * (shift[0] * cam.rotation[0]
                                                        - shift[1] * cam.rotation[1])
            distance *= max((u1 - u0) / (size[0] * (1 - 2 * margin)),
                            (v1 - v0) / (size[1] * (1 - 2 * margin)))
        return cls(target + distance * direction, target, size)


def _tone(rgb, k):
    """``rgb`` darkened (k < 1) or lightened towards white (k > 1)."""
    if k <= 1.0:
        return tuple(int(round(c * k)) for c in rgb)
    mix = min(1.0, 1.6 * (k - 1.0))
    return tuple(int(round(c + mix * (255 - c))) for c in rgb)


_LAYER_CACHE = {}


def _layers(rgb, style):
    key = (tuple(rgb), style)
    if key not in _LAYER_CACHE:
        _LAYER_CACHE[key] = [(f, _tone(rgb, k)) for f, k in STYLES[style]]
    return _LAYER_CACHE[key]


class Painter:
    """Draws screen items on a (supersampled) crop: pixel p goes to (p - origin) * scale."""

    def __init__(self, image, origin, scale, light2d):
        self.draw = ImageDraw.Draw(image)
        self.origin = np.asarray(origin, float)
        self.scale = float(scale)
        self.light2d = 0.9 * np.asarray(light2d, float)

    def paint(self, items):
        """Paint items (depth, kind, payload) far to near."""
        for item in sorted(items, key=lambda it: -it[0]):
            self._paint(item)

    def _paint(self, item):
        kind, payload = item[1], item[2]
        s = self.scale
        if kind == 'group':
            for sub in payload:
                self._paint(sub)
        elif kind == 'capsule':
            a, b, ra, rb, rgb, style = payload
            a, b, ra, rb = (a - self.origin) * s, (b - self.origin) * s, ra * s, rb * s
            for f, color in _layers(rgb, style):
                shift = (1.0 - f) * self.light2d
                self._capsule(a + shift * ra, b + shift * rb, ra * f, rb * f, color)
        elif kind == 'circle':
            c, r, rgb, style = payload
            c, r = (c - self.origin) * s, r * s
            for f, color in _layers(rgb, style):
                p = c + (1.0 - f) * r * self.light2d
                self.draw.ellipse((p[0] - r * f, p[1] - r * f, p[0] + r * f, p[1] + r * f),
                                  fill=color)
        elif kind == 'ellipse':
            c, axes, rgb, style = payload
            c, axes = (c - self.origin) * s, axes * s
            small = float(np.min(np.linalg.norm(axes, axis=0)))
            outline = _CIRCLE @ axes.T
            for f, color in _layers(rgb, style):
                p = c + (1.0 - f) * small * self.light2d
                self.draw.polygon([tuple(q) for q in p + f * outline], fill=color)
        elif kind == 'polygon':
            points, rgb, outline = payload
            pts = [tuple(q) for q in (points - self.origin) * s]
            self.draw.polygon(pts, fill=rgb, outline=outline, width=max(1, int(s)))

    def _capsule(self, a, b, ra, rb, color):
        d = b - a
        length = math.hypot(d[0], d[1])
        if length > abs(ra - rb) + 1e-6:
            n = np.array([-d[1], d[0]]) / length
            self.draw.polygon([tuple(a + n * ra), tuple(b + n * rb), tuple(b - n * rb),
                               tuple(a - n * ra)], fill=color)
        self.draw.ellipse((a[0] - ra, a[1] - ra, a[0] + ra, a[1] + ra), fill=color)
        self.draw.ellipse((b[0] - rb, b[1] - rb, b[0] + rb, b[1] + rb), fill=color)


_ANGLES = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
_CIRCLE = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1)


# ---------------------------------------------------------------- world-space solids -> items
# A solid is (kind, ...) in metres: ('capsule', p0, p1, r0, r1, rgb, style), ('sphere', c, r,
# rgb, style), ('ellipsoid', c, axes 3x3, rgb, style), ('polygon', points (n, 3), rgb, outline)
# and ('group', solids, depth point, shadow): drawn in the given order at the depth of one point,
# casting the shadow capsules (p0, p1, r) given, or its members' when None.

def _items(cam, solids):
    out = []
    for solid in solids:
        kind = solid[0]
        if kind == 'capsule':
            _, p0, p1, r0, r1, rgb, style = solid
            uv, z = cam.project(np.stack([p0, p1]))
            radii = cam.focal * np.array([r0, r1]) / z
            out.append((0.5 * (z[0] + z[1]), 'capsule',
                        (uv[0], uv[1], radii[0], radii[1], rgb, style)))
        elif kind == 'sphere':
            _, c, r, rgb, style = solid
            uv, z = cam.project(c)
            out.append((z - 0.5 * r, 'circle', (uv, cam.focal * r / z, rgb, style)))
        elif kind == 'ellipsoid':
            _, c, axes, rgb, style = solid
            uv, m, z = cam.ellipse(c, axes)
            out.append((z, 'ellipse', (uv, m, rgb, style)))
        elif kind == 'polygon':
            _, points, rgb, outline = solid
            uv, z = cam.project(points)
            out.append((float(z.mean()), 'polygon', (uv, rgb, outline)))
        elif kind == 'group':
            _, members, point, _ = solid
            _, z = cam.project(point)
            if all(m[0] == 'polygon' for m in members):     # one projection for all faces
                uv, _ = cam.project(np.concatenate([m[1] for m in members]))
                ends = np.cumsum([len(m[1]) for m in members])
                items = [(0.0, 'polygon', (uv[end - len(m[1]):end], m[2], m[3]))
                         for m, end in zip(members, ends)]
            else:
                items = _items(cam, members)
            out.append((float(z), 'group', items))
    return out


def _item_box(item):
    """Pixel bounding box (x0, y0, x1, y1) of a screen item."""
    kind, p = item[1], item[2]
    if kind == 'group':
        boxes = np.array([_item_box(sub) for sub in p])
        return (*boxes[:, :2].min(axis=0), *boxes[:, 2:].max(axis=0))
    if kind == 'capsule':
        r = max(p[2], p[3])
        lo, hi = np.minimum(p[0], p[1]) - r, np.maximum(p[0], p[1]) + r
    elif kind == 'circle':
        lo, hi = p[0] - p[1], p[0] + p[1]
    elif kind == 'ellipse':
        extent = np.abs(p[1]).sum(axis=1)
        lo, hi = p[0] - extent, p[0] + extent
    else:
        lo, hi = p[0].min(axis=0), p[0].max(axis=0)
    return (lo[0], lo[1], hi[0], hi[1])


def _shadow_capsules(solids):
    """(p0, p1, radius) stand-ins of the solids for the ground shadow; polygons cast none."""
    out = []
    for solid in solids:
        kind = solid[0]
        if kind == 'capsule':
            out.append((solid[1], solid[2], max(solid[3], solid[4])))
        elif kind == 'sphere':
            out.append((solid[1], solid[1], solid[2]))
        elif kind == 'ellipsoid':
            lengths = np.linalg.norm(solid[2], axis=0)
            i = int(np.argmax(lengths))
            r = float(np.sort(lengths)[1])
            half = solid[2][:, i] * max(lengths[i] - r, 0.0) / lengths[i]
            out.append((solid[1] - half, solid[1] + half, r))
        elif kind == 'group':
            out.extend(solid[3] if solid[3] is not None else _shadow_capsules(solid[1]))
    return out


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
    solids.append(('group', members, front, _shadow_capsules(members[:1])))
    return solids


def _hand_solids(hand):
    h = frames.HAND
    solids = []
    palm = hand[[h['wrist'], h['thumb_cmc'], h['index_mcp'], h['middle_mcp'], h['ring_mcp'],
                 h['pinky_mcp']]]
    normal = np.cross(palm[2] - palm[0], palm[5] - palm[0])
    if np.linalg.norm(normal) > 1e-9:
        light = abs(float(np.dot(unit(normal), LIGHT)))
        solids.append(('polygon', palm, _tone(SKIN_RGB, 0.72 + 0.3 * light), None))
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


# ---------------------------------------------------------------- frames

def resample(seq, fps=VIDEO_FPS):
    """Interpolate ``seq`` linearly to ``fps`` (same duration: round(T * fps / seq.fps) frames)."""
    n_in = len(seq)
    if n_in == 0:
        raise GestureError('the sequence has no frames')
    n = max(1, int(round(n_in * fps / seq.fps)))
    s = np.arange(n) * (seq.fps / fps)
    i0 = np.minimum(np.floor(s).astype(int), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    w = np.clip(s - i0, 0.0, 1.0)
    parts = {}
    for name, a in seq.arrays().items():
        ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
        parts[name] = a[i0] * (1.0 - ww) + a[i1] * ww
    return frames.GestureSequence(**parts, fps=fps)


class Renderer:
    """
    Renders the frames of one clip with a camera fixed over the whole clip.

    ``joint_map`` (a JointMap) puts its robot beside the character; ``azimuth_deg`` is the
    camera's angle from the front (+x) towards the character's left.
    """

    def __init__(self, seq, size=SIZE, fps=VIDEO_FPS, joint_map=None, azimuth_deg=28.0):
        self.seq = resample(seq, fps)
        self.fps = fps
        self.size = _check_size(size)
        self.offset = np.zeros(3)
        self.robot = None
        points = [np.concatenate([self.seq.body.reshape(-1, 3), self.seq.hands.reshape(-1, 3)])]
        if joint_map is not None:
            self.offset[1] = -0.5 * ROBOT_SPACING
            self.robot = RobotFigure.for_sequence(joint_map, self.seq, fps,
                                                  0.5 * ROBOT_SPACING, FLOOR_Z)
            points.append(self.robot.points(every=max(1, len(self.seq) // 100)) - self.offset)
        points = np.concatenate(points)
        points = points[::max(1, len(points) // 20000)] + self.offset
        shadow = points - np.outer((points[:, 2] - FLOOR_Z) / SHADOW_LIGHT[2], SHADOW_LIGHT)
        head_top = points[np.argmax(points[:, 2])] + (0.0, 0.0, 0.06)
        points = np.vstack([points, shadow, head_top])
        self.camera = Camera.framing(points, self.size, azimuth_deg=azimuth_deg)
        self.light2d = self.camera.screen_direction(LIGHT)
        self.background = _background(self.camera)
        self.background_dark = Image.fromarray(
            (np.asarray(self.background, float) * 0.45).astype(np.uint8))

    def __len__(self):
        return len(self.seq)

    def solids(self, k):
        """World-space solids of video frame ``k``."""
        seq = self.seq
        out = character_solids(self.camera, seq.body[k], seq.head_rotation[k], seq.hands[k],
                               seq.face[k], self.offset)
        if self.robot is not None:
            out.extend(_robot_solids(self.camera, self.robot.shapes(k)))
        return out

    def frame(self, k):
        """Video frame ``k`` as an RGB PIL image."""
        solids = self.solids(k)
        image = self._shadowed_background(_shadow_capsules(solids))
        items = _items(self.camera, solids)
        boxes = np.array([_item_box(item) for item in items])
        w, h = self.size
        x0, y0 = (int(max(0, min(w - 1, math.floor(v) - 2))) for v in boxes[:, :2].min(axis=0))
        x1, y1 = (int(max(0, min(s, math.ceil(v) + 2))) for v, s in
                  zip(boxes[:, 2:].max(axis=0), (w, h)))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return image
        crop = image.crop((x0, y0, x1, y1))
        crop = crop.resize((crop.width * SUPERSAMPLE, crop.height * SUPERSAMPLE), Image.NEAREST)
        Painter(crop, (x0, y0), SUPERSAMPLE, self.light2d).paint(items)
        image.paste(crop.reduce(SUPERSAMPLE), (x0, y0))
        return image

    def _shadowed_background(self, capsules):
        image = self.background.copy()
        if not capsules:
            return image
        p0, p1, r = (np.array([c[i] for c in capsules], float) for i in range(3))
        uv, z = self.camera.project(_shadow_outlines(p0, p1, r))
        uv = uv[(z > 0.05).all(axis=1)]
        if not len(uv):
            return image
        w, h, s = self.size[0], self.size[1], SHADOW_SCALE
        pad = 6 * s                                     # room for the blur
        x0, y0 = (max(0, int(v) - pad) // s * s for v in uv.reshape(-1, 2).min(axis=0))
        x1, y1 = (min(size, int(v) + pad) for v, size in zip(uv.reshape(-1, 2).max(axis=0),
                                                             (w, h)))
        if x1 - x0 < s or y1 - y0 < s:
            return image
        small = (-(-(x1 - x0) // s), -(-(y1 - y0) // s))
        mask = Image.new('L', small, 0)
        draw = ImageDraw.Draw(mask)
        for outline in (uv - (x0, y0)) / s:
            draw.polygon([tuple(p) for p in outline], fill=255)
        mask = mask.filter(ImageFilter.GaussianBlur(2.0)).resize(
            (small[0] * s, small[1] * s), Image.BILINEAR).crop((0, 0, x1 - x0, y1 - y0))
        box = (x0, y0, x1, y1)
        image.paste(Image.composite(self.background_dark.crop(box), self.background.crop(box),
                                    mask.point(_SHADOW_LUT)), box[:2])
        return image


_SHADOW_LUT = [int(v * SHADOW_OPACITY) for v in range(256)]
_HALF_TURN = np.linspace(0.5 * np.pi, 1.5 * np.pi, 7)


def _shadow_outlines(p0, p1, r):
    """Floor outlines (N, 14, 3) of capsules (N,) cast along SHADOW_LIGHT onto z = FLOOR_Z."""
    light = SHADOW_LIGHT
    a = p0[:, :2] - light[:2] * ((p0[:, 2] - FLOOR_Z) / light[2])[:, None]
    b = p1[:, :2] - light[:2] * ((p1[:, 2] - FLOOR_Z) / light[2])[:, None]
    phi = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])[:, None]
    t = np.concatenate([phi + _HALF_TURN, phi + _HALF_TURN - np.pi], axis=1)
    ends = np.concatenate([np.repeat(a[:, None], 7, axis=1), np.repeat(b[:, None], 7, axis=1)],
                          axis=1)
    xy = ends + r[:, None, None] * np.stack([np.cos(t), np.sin(t)], axis=-1)
    return np.concatenate([xy, np.full(xy.shape[:2] + (1,), FLOOR_Z)], axis=-1)


def _background(cam, spacing=0.25, extent=3.0):
    """Light vertical gradient with a floor grid that fades with distance."""
    w, h = cam.size
    ramp = np.linspace(0.0, 1.0, h)[:, None, None]
    rgb = (1 - ramp) * np.array(BACKGROUND_TOP) + ramp * np.array(BACKGROUND_BOTTOM)
    image = Image.fromarray(np.broadcast_to(rgb, (h, w, 3)).astype(np.uint8))
    s = SUPERSAMPLE
    overlay = Image.new('RGBA', (w * s, h * s), (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    cx, cy = np.round(cam.target[:2] / spacing) * spacing
    ticks = np.arange(-extent, extent + 1e-9, spacing)
    t = np.linspace(-extent, extent, 61)
    for tick in ticks:
        for line in (np.column_stack([cx + t, np.full_like(t, cy + tick)]),
                     np.column_stack([np.full_like(t, cx + tick), cy + t])):
            points = np.column_stack([line, np.full(len(line), FLOOR_Z)])
            uv, z = cam.project(points)
            c = cam.to_camera(points)[:, 2]
            fade = np.clip(1.0 - np.linalg.norm(line - (cx, cy), axis=1) / extent, 0.0, 1.0)
            for i in range(len(t) - 1):
                alpha = int(70 * fade[i] * fade[i + 1])
                if alpha > 0 and c[i] > 0.1 and c[i + 1] > 0.1:
                    draw.line([tuple(uv[i] * s), tuple(uv[i + 1] * s)], fill=(*GRID_RGB, alpha),
                              width=s)
    overlay = overlay.reduce(s)
    return Image.alpha_composite(image.convert('RGBA'), overlay).convert('RGB')


# ---------------------------------------------------------------- robot shapes -> solids

def _robot_solids(cam, shapes):
    """Solids of render_robot Shapes: flat-shaded boxes and cylinders, spheres, capsules."""
    solids = []
    for shape in shapes:
        rgb = tuple(int(round(255 * c)) for c in shape.rgb)
        if shape.kind == 'capsule':
            r = shape.size[0]
            solids.append(('capsule', shape.ends[0], shape.ends[1], r, r, rgb, 'limb'))
            continue
        if shape.kind == 'sphere':
            solids.append(('sphere', shape.pose[:3, 3], shape.size[0], rgb, 'limb'))
            continue
        faces, normals = shape.facets()
        centers = np.array([face.mean(axis=0) for face in faces])
        facing = np.einsum('ij,ij->i', normals, cam.position - centers) > 0.0
        light = np.maximum(normals @ LIGHT, 0.0)
        members = []
        for i in np.flatnonzero(facing):
            color = _tone(rgb, 0.6 + 0.5 * round(float(light[i]), 2))
            edge = _tone(color, 0.8) if shape.kind == 'box' or len(faces[i]) > 4 else color
            members.append(('polygon', faces[i], color, edge))
        if members:
            solids.append(('group', members, shape.pose[:3, 3], [shape.shadow_capsule()]))
    return solids


# ---------------------------------------------------------------- stills, video, command line

def _check_size(size):
    if isinstance(size, str):
        try:
            size = tuple(int(v) for v in size.lower().split('x'))
        except ValueError:
            size = ()
    if len(size) != 2 or min(size) < 64 or max(size) > 7680 or size[0] % 2 or size[1] % 2:
        raise GestureError(f'video size must be WxH with even numbers 64..7680, got {size!r}')
    return tuple(int(v) for v in size)


def _joint_map(robot, joint_map):
    if robot is None and (joint_map is None or hasattr(joint_map, 'joints')):
        return joint_map
    return resolve_robot(robot, joint_map)


def render_still(seq, t, path_png, size=SIZE, robot=None, joint_map=None):
    """
    Render the frame at time ``t`` (seconds) of ``seq`` to the PNG ``path_png``.

    The camera is the one the video of the whole clip uses. ``robot`` (URDF path or bundled
    robot name) and/or ``joint_map`` (YAML path or JointMap) put the robot beside the
    character. Returns the RGB PIL image.
    """
    renderer = Renderer(seq, size, joint_map=_joint_map(robot, joint_map))
    k = int(round(float(t) * renderer.fps))
    if not 0 <= k < len(renderer):
        raise GestureError(f'time {t} s is outside the clip (0..{len(seq) / seq.fps:.2f} s)')
    image = renderer.frame(k)
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path_png)), exist_ok=True)
        image.save(path_png, format='PNG')
    except OSError as e:
        raise GestureError(f'{path_png}: cannot write the image ({e})') from None
    return image


def match_audio(samples, rate, seconds, source):
    """Pad or trim ``samples`` to ``seconds``; GestureError if much shorter than the motion."""
    samples = np.asarray(samples, np.float32).reshape(-1)
    have = len(samples) / rate
    if have < seconds - MAX_LENGTH_MISMATCH_S:
        raise GestureError(f'{source}: the audio ({have:.2f} s) is shorter than the motion '
                           f'({seconds:.2f} s)')
    if abs(have - seconds) > 1.0 / frames.FPS:
        what = 'padded with silence' if have < seconds else 'trimmed'
        print(f'gesture render: warning: {source}: audio is {have:.2f} s, motion {seconds:.2f} s; '
              f'audio {what} to the motion', file=sys.stderr)
    n = int(round(seconds * rate))
    out = np.zeros(n, np.float32)
    out[:min(n, len(samples))] = samples[:n]
    return out


def write_video(renderer, path, sound=None, progress=True):
    """
    Encode every frame of ``renderer`` as H.264 into ``path`` with ffmpeg.

    ``sound`` = (samples, rate) already matched to the clip's length, or None. Returns the
    rendering speed in frames per second (rendering and encoding together).
    """
    ffmpeg = _ffmpeg()
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    w, h = renderer.size
    partial = os.path.join(folder, f'.{os.path.basename(path)}.partial')
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [ffmpeg, '-hide_banner', '-loglevel', 'error', '-y', '-f', 'rawvideo',
               '-pix_fmt', 'rgb24', '-s', f'{w}x{h}', '-r', str(renderer.fps), '-i', '-']
        if sound is not None:
            wav = os.path.join(tmp, 'audio.wav')
            io.write_wav(wav, sound[0], sound[1])
            cmd += ['-i', wav, '-map', '0:v:0', '-map', '1:a:0']
        cmd += ['-c:v', 'libx264', '-preset', 'veryfast', '-crf', '20', '-pix_fmt', 'yuv420p']
        if sound is not None:
            cmd += ['-c:a', 'aac', '-b:a', '128k', '-shortest']
        cmd += ['-movflags', '+faststart', '-f', 'mp4', partial]
        log_path = os.path.join(tmp, 'ffmpeg.log')
        t0 = time.perf_counter()
        with open(log_path, 'wb') as log:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=log)
            try:
                for k in tqdm(range(len(renderer)), desc='render', unit='frame',
                              file=sys.stderr, disable=not progress, leave=False):
                    proc.stdin.write(renderer.frame(k).tobytes())
                proc.stdin.close()
            except BrokenPipeError:
                pass
            except BaseException:
                proc.kill()
                proc.wait()
                _remove(partial)
                raise
            rc = proc.wait()
        elapsed = time.perf_counter() - t0
        if rc != 0:
            with open(log_path, errors='replace') as log:
                lines = [line.strip() for line in log if line.strip()]
            _remove(partial)
            raise GestureError(f'ffmpeg failed writing {path}: '
                               f'{lines[-1] if lines else f"exit status {rc}"}')
    os.replace(partial, path)
    return len(renderer) / max(elapsed, 1e-9)


def render_video(seq, path, sound=None, size=SIZE, robot=None, joint_map=None, progress=True):
    """
    Render ``seq`` as an H.264 .mp4 at 30 fps; return the Renderer and the frames per second.

    ``sound`` = (samples, rate) is padded or trimmed to the motion when within 0.5 s of it (a
    GestureError when shorter than that). ``robot`` / ``joint_map`` as in :func:`render_still`.
    """
    if not str(path).lower().endswith('.mp4'):
        raise GestureError(f'video output must be a .mp4 file, not {str(path)!r}')
    _ffmpeg()
    if sound is not None:
        sound = (match_audio(sound[0], sound[1], len(seq) / seq.fps, 'audio'), sound[1])
    renderer = Renderer(seq, size, joint_map=_joint_map(robot, joint_map))
    return renderer, write_video(renderer, path, sound, progress)


def _ffmpeg():
    ffmpeg = shutil.which('ffmpeg')
    if ffmpeg is None:
        raise GestureError('ffmpeg not found on PATH: install it (e.g. apt-get install ffmpeg) '
                           'to write videos')
    return ffmpeg


def _remove(path):
    try:
        os.remove(path)
    except OSError:
        pass


def _clip_audio(args, extra, seconds):
    """Return (samples, rate) for the video: --audio, else the npz's audio, else None."""
    if args.audio:
        samples, rate = io.load_audio(args.audio, target_rate=AUDIO_RATE, normalize=False)
        return match_audio(samples, rate, seconds, args.audio), rate
    if 'audio' in extra:
        samples = np.asarray(extra['audio'])
        rate = float(np.asarray(extra.get('sample_rate', 0)).reshape(-1)[0]) \
            if 'sample_rate' in extra else 0.0
        if samples.ndim != 1 or not np.issubdtype(samples.dtype, np.floating) or rate <= 0 \
                or not np.all(np.isfinite(samples)):
            raise GestureError(f'{args.sequence}: its audio must be mono float samples with a '
                               'positive sample_rate')
        return match_audio(samples, int(rate), seconds, args.sequence), int(rate)
    return None


def add_arguments(parser):
    """Add the ``gesture render`` arguments to an argparse parser."""
    parser.add_argument('sequence', help='gesture sequence .npz (from gesture generate)')
    parser.add_argument('-o', '--output', required=True,
                        help='output video .mp4 (H.264, 30 fps), or .png for one still frame')
    parser.add_argument('--audio', help='speech to put in the video (default: the audio stored '
                                        'in the .npz, if any)')
    parser.add_argument('--robot', help='URDF of a robot to show beside the character (or a '
                                        'bundled robot name, e.g. social_robot)')
    parser.add_argument('--joint-map', help='joint map YAML for the robot (default: the bundled '
                                            'map whose robot is that URDF)')
    parser.add_argument('--size', default=f'{SIZE[0]}x{SIZE[1]}',
                        help=f'frame size WxH, even numbers (default {SIZE[0]}x{SIZE[1]})')
    parser.add_argument('--time', type=float, default=0.0,
                        help='with a .png output: the time (s) of the still (default 0)')


def main(args):
    """Run ``gesture render`` with parsed ``args``."""
    size = _check_size(args.size)
    out = args.output
    if not out.lower().endswith(('.mp4', '.png')):
        raise GestureError(f'output must be a .mp4 video or a .png still, not {out!r}')
    seq, extra = frames.load_npz(args.sequence)
    jm = _joint_map(getattr(args, 'robot', None), getattr(args, 'joint_map', None))
    if out.lower().endswith('.png'):
        render_still(seq, args.time, out, size, joint_map=jm)
        print(f'{out}: frame at {args.time:.2f} s', file=sys.stderr)
        return
    seconds = len(seq) / seq.fps
    sound = _clip_audio(args, extra, seconds)
    renderer, speed = render_video(seq, out, sound, size, joint_map=jm)
    print(f'{out}: {len(renderer)} frames ({seconds:.2f} s at {renderer.fps} fps, '
          f'{size[0]}x{size[1]}{", with audio" if sound is not None else ""}) '
          f'at {speed:.1f} frames/s', file=sys.stderr)
