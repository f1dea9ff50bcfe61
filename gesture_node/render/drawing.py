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
Software drawing of the abstract character: camera, colours, shaded layers, capsules and shadows.

A fixed perspective camera looks at the character from the front-left (the character faces +x,
the camera sits on +x and a little to the character's left, +y). Every solid is projected,
sorted by depth and painted far to near (painter's algorithm). Shading is a stack of shrinking,
lighter layers shifted towards the light.
"""

import math

import numpy as np
from PIL import ImageDraw

from gesture_node.geometry import unit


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


def tone(rgb, k):
    """``rgb`` darkened (k < 1) or lightened towards white (k > 1)."""
    if k <= 1.0:
        return tuple(int(round(c * k)) for c in rgb)
    mix = min(1.0, 1.6 * (k - 1.0))
    return tuple(int(round(c + mix * (255 - c))) for c in rgb)


_LAYER_CACHE = {}


def _layers(rgb, style):
    key = (tuple(rgb), style)
    if key not in _LAYER_CACHE:
        _LAYER_CACHE[key] = [(f, tone(rgb, k)) for f, k in STYLES[style]]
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

def depth_sorted_items(cam, solids):
    """Project ``solids`` through ``cam``; return the screen items sorted far to near."""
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
                items = depth_sorted_items(cam, members)
            out.append((float(z), 'group', items))
    return out


def item_box(item):
    """Pixel bounding box (x0, y0, x1, y1) of a screen item."""
    kind, p = item[1], item[2]
    if kind == 'group':
        boxes = np.array([item_box(sub) for sub in p])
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


def shadow_capsules(solids):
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
            out.extend(solid[3] if solid[3] is not None else shadow_capsules(solid[1]))
    return out
