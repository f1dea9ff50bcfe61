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
A robot described by its URDF: joints, limits, axes, the link tree and forward kinematics.

Parsed with xml.etree (no ROS needed). Only what gesture_node uses is read: links with their
box / cylinder / sphere visuals and materials, and fixed, revolute, continuous and prismatic
joints with origin, axis and ``<limit lower upper velocity effort>``. The checks are the ones
robot_state_publisher relies on: unique names, every joint's links exist, one root, every link
reachable, no link with two parents.
"""

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ET

import numpy as np

from gesture_node.errors import GestureError
from gesture_node.geometry import rotation_about

JOINT_TYPES = ('fixed', 'revolute', 'continuous', 'prismatic')
MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')


@dataclass(frozen=True)
class Joint:
    """One URDF joint; ``origin`` is the 4x4 transform parent link -> joint frame."""

    name: str
    kind: str       # fixed, revolute, continuous or prismatic
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float
    effort: float

    def motion(self, position):
        """Return the 4x4 transform the joint adds at ``position`` (rad or m)."""
        if self.kind in ('revolute', 'continuous'):
            return _rotation(self.axis, position)
        if self.kind == 'prismatic':
            out = np.eye(4)
            out[:3, 3] = self.axis * position
            return out
        return np.eye(4)


@dataclass(frozen=True)
class Visual:
    """A link's visual: ``kind`` box (size = x, y, z), cylinder (radius, length) or sphere."""

    kind: str
    size: tuple
    origin: np.ndarray
    rgba: tuple


@dataclass(frozen=True)
class Link:
    """One URDF link and its visuals."""

    name: str
    visuals: tuple


class RobotModel:
    """The parsed URDF: ``links``, ``joints`` (document order), ``root`` and kinematics."""

    def __init__(self, name, links, joints, source='<urdf>'):
        self.name = name
        self.links = {link.name: link for link in links}
        self.joints = {joint.name: joint for joint in joints}
        self.source = source
        self.child_joint = {}      # link -> the joint that has it as child
        self.children = {name: [] for name in self.links}
        for joint in joints:
            self.child_joint[joint.child] = joint
            self.children[joint.parent].append(joint)
        self.root = _check_tree(self, source)
        self._order = self._topological_joints()

    @classmethod
    def from_file(cls, path):
        """Parse the URDF file at ``path``."""
        try:
            with open(path, 'rb') as f:
                text = f.read()
        except OSError as e:
            raise GestureError(f'{path}: cannot read URDF ({e.strerror})') from None
        return cls.from_string(text, source=str(path))

    @classmethod
    def from_string(cls, text, source='<urdf>'):
        """Parse URDF XML text (str or bytes)."""
        try:
            root = ET.fromstring(text)
        except ET.ParseError as e:
            raise GestureError(f'{source}: not valid XML ({e})') from None
        if root.tag != 'robot':
            raise GestureError(f'{source}: root element is <{root.tag}>, expected <robot>')
        materials = {}
        for m in root.findall('material'):
            rgba = _material_rgba(m, {}, source)
            if m.get('name') and rgba is not None:
                materials[m.get('name')] = rgba
        links = [_parse_link(e, materials, source) for e in root.findall('link')]
        joints = [_parse_joint(e, source) for e in root.findall('joint')]
        _check_unique([link.name for link in links], 'link', source)
        _check_unique([joint.name for joint in joints], 'joint', source)
        return cls(root.get('name', ''), links, joints, source)

    @property
    def movable_joints(self):
        """Names of the non-fixed joints, in document order."""
        return [n for n, j in self.joints.items() if j.kind in MOVABLE_TYPES]

    def link_transforms(self, joint_positions=None):
        """Return dict link -> 4x4 pose in the root link's frame; unnamed joints are at 0."""
        positions = dict(joint_positions or {})
        unknown = sorted(set(positions) - set(self.joints))
        if unknown:
            raise GestureError(f'{self.source}: no joint named {unknown[0]!r} in {self.name}')
        poses = {self.root: np.eye(4)}
        for joint in self._order:
            q = float(positions.get(joint.name, 0.0))
            poses[joint.child] = poses[joint.parent] @ joint.origin @ joint.motion(q)
        return poses

    def skeleton_segments(self, joint_positions=None):
        """
        Line segments for drawing the robot: dict name -> (2, 3) start and end points.

        One segment per joint from its parent link's origin to its child link's origin (named
        after the joint), plus for every link with no child joint a segment from its origin to
        the far end of its first visual (named after the link). Zero-length ones are left out.
        """
        poses = self.link_transforms(joint_positions)
        segments = {}
        for joint in self._order:
            start, end = poses[joint.parent][:3, 3], poses[joint.child][:3, 3]
            if np.linalg.norm(end - start) > 1e-9:
                segments[joint.name] = np.stack([start, end])
        for name, link in self.links.items():
            if self.children[name] or not link.visuals:
                continue
            visual = link.visuals[0]
            tip = poses[name] @ np.append(2.0 * visual.origin[:3, 3], 1.0)
            start = poses[name][:3, 3]
            if np.linalg.norm(tip[:3] - start) > 1e-9:
                segments[name] = np.stack([start, tip[:3]])
        return segments

    def _topological_joints(self):
        order, stack = [], [self.root]
        while stack:
            link = stack.pop()
            for joint in reversed(self.children[link]):
                order.append(joint)
                stack.append(joint.child)
        return order


def _check_unique(names, what, source):
    seen = set()
    for name in names:
        if name in seen:
            raise GestureError(f'{source}: two {what}s named {name!r}')
        seen.add(name)


def _check_tree(model, source):
    if not model.links:
        raise GestureError(f'{source}: the robot has no links')
    parents = {}
    for joint in model.joints.values():
        for role, link in (('parent', joint.parent), ('child', joint.child)):
            if link not in model.links:
                raise GestureError(f'{source}: joint {joint.name!r} names {role} link '
                                   f'{link!r}, which does not exist')
        if joint.child in parents:
            raise GestureError(f'{source}: link {joint.child!r} is the child of two joints '
                               f'({parents[joint.child]!r} and {joint.name!r})')
        parents[joint.child] = joint.name
    roots = [name for name in model.links if name not in parents]
    if len(roots) != 1:
        raise GestureError(f'{source}: expected one root link, found {len(roots)} '
                           f'({", ".join(roots) if roots else "the links form a loop"})')
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        for joint in model.children[stack.pop()]:
            if joint.child not in reached:
                reached.add(joint.child)
                stack.append(joint.child)
    missing = [name for name in model.links if name not in reached]
    if missing:
        raise GestureError(f'{source}: link {missing[0]!r} is not connected to the root '
                           f'{roots[0]!r} (the links form a loop)')
    return roots[0]


def _floats(text, n, what, source):
    try:
        values = [float(x) for x in (text or '').split()]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise GestureError(f'{source}: {what} must be {n} finite numbers, got {text!r}')
    return values


def _attr_float(element, key, what, source, default=None):
    text = element.get(key)
    if text is None:
        if default is None:
            raise GestureError(f'{source}: {what} has no {key!r} attribute')
        return default
    return _floats(text, 1, f'{what} {key}', source)[0]


def _origin(element, what, source):
    """4x4 transform of an <origin xyz rpy> child (identity when absent)."""
    out = np.eye(4)
    origin = element.find('origin')
    if origin is None:
        return out
    xyz = _floats(origin.get('xyz', '0 0 0'), 3, f'{what} origin xyz', source)
    roll, pitch, yaw = _floats(origin.get('rpy', '0 0 0'), 3, f'{what} origin rpy', source)
    # URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z.
    out[:3, :3] = (_rotation((0, 0, 1), yaw) @ _rotation((0, 1, 0), pitch)
                   @ _rotation((1, 0, 0), roll))[:3, :3]
    out[:3, 3] = xyz
    return out


def _rotation(axis, angle):
    """Return the 4x4 rotation by ``angle`` about the unit vector ``axis``."""
    out = np.eye(4)
    out[:3, :3] = rotation_about(axis, angle)
    return out


def _material_rgba(material, materials, source):
    color = material.find('color')
    if color is not None:
        return tuple(_floats(color.get('rgba'), 4, 'material rgba', source))
    return materials.get(material.get('name'))


def _parse_link(element, materials, source):
    name = element.get('name')
    if not name:
        raise GestureError(f'{source}: a <link> has no name')
    visuals = []
    for visual in element.findall('visual'):
        geometry = visual.find('geometry')
        shape = None if geometry is None else next(iter(geometry), None)
        if shape is None:
            raise GestureError(f'{source}: a visual of link {name!r} has no geometry')
        what = f'link {name!r} {shape.tag}'
        if shape.tag == 'box':
            size = tuple(_floats(shape.get('size'), 3, f'{what} size', source))
        elif shape.tag == 'cylinder':
            size = (_attr_float(shape, 'radius', what, source),
                    _attr_float(shape, 'length', what, source))
        elif shape.tag == 'sphere':
            size = (_attr_float(shape, 'radius', what, source),)
        else:
            continue  # meshes are for RViz; our renderer draws the primitive shapes only
        material = visual.find('material')
        rgba = None if material is None else _material_rgba(material, materials, source)
        visuals.append(Visual(shape.tag, size, _origin(visual, what, source),
                              rgba or (0.7, 0.7, 0.7, 1.0)))
    return Link(name, tuple(visuals))


def _parse_joint(element, source):
    name = element.get('name')
    if not name:
        raise GestureError(f'{source}: a <joint> has no name')
    kind = element.get('type')
    if kind not in JOINT_TYPES:
        raise GestureError(f'{source}: joint {name!r} has type {kind!r}; supported: '
                           f'{", ".join(JOINT_TYPES)}')
    links = {}
    for role in ('parent', 'child'):
        e = element.find(role)
        if e is None or not e.get('link'):
            raise GestureError(f'{source}: joint {name!r} has no <{role} link=...>')
        links[role] = e.get('link')
    axis = np.array([1.0, 0.0, 0.0])
    if element.find('axis') is not None:
        axis = np.array(_floats(element.find('axis').get('xyz'), 3,
                                f'joint {name!r} axis', source))
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise GestureError(f'{source}: joint {name!r} has a zero axis')
        axis = axis / norm
    lower, upper, velocity, effort = -math.inf, math.inf, 0.0, 0.0
    limit = element.find('limit')
    if kind in ('revolute', 'prismatic') and limit is None:
        raise GestureError(f'{source}: {kind} joint {name!r} has no <limit>')
    if limit is not None:
        what = f'joint {name!r} limit'
        velocity = _attr_float(limit, 'velocity', what, source)
        effort = _attr_float(limit, 'effort', what, source)
        if kind != 'continuous':
            lower = _attr_float(limit, 'lower', what, source, default=0.0)
            upper = _attr_float(limit, 'upper', what, source, default=0.0)
            if not lower < upper:
                raise GestureError(f'{source}: joint {name!r} has lower limit {lower} not '
                                   f'below upper limit {upper}')
    return Joint(name, kind, links['parent'], links['child'],
                 _origin(element, f'joint {name!r}', source), axis,
                 lower, upper, velocity, effort)
