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
Retargeting by kinematics: the joint angles that point the robot's segments the way the person's.

Each 15 Hz frame, a few damped Gauss-Newton steps on the robot's own model (Pinocchio Jacobians,
gesture_node.robot.urdf_model) bring the robot's upper arms, forearms and hands to the person's
segment directions, its head link to the person's head orientation and its torso link to the
person's torso orientation, each term with its weight:

- Directions are compared in the robot's chest frame, the ``torso`` link with the ``forward``
  and ``up`` axes the joint map names, against the person's in their torso frame (forward,
  left, up). A direction has no length, so body proportions need no scaling.
- The head target is the person's head rotation (relative to their torso) applied to the head
  link's pose at the robot's zero configuration, in the chest frame; the torso target likewise,
  relative to the root link. A head with only pan and tilt matches what it can (least squares).
- Joint positions stay inside the map's limits and each frame's change inside
  ``max_velocity / 15 Hz``; joints at a bound are taken out of the step and the rest re-solved,
  so an unreachable pose gives the closest reachable one. Steps are damped and start from the
  previous frame's solution (warm start), so redundant joints do not wander: a small pull
  towards ``rest`` fixes the null space (e.g. the elbow twist of a 7-DOF arm).
- ``amplitude`` scales the person's motion away from their rest pose (each direction moves
  that much further from its rest direction, the head rotation is scaled): 0.5 a calm robot,
  1.5 a lively one.

A NaN keypoint gives NaN targets (the safety filter holds the last command). Mimic joints follow
their leaders inside the Jacobian, so a leader is solved knowing what its followers do.
"""

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.geometry import axis_angle_to_matrix

# The person's segments: (part, start point, end point); body = gesture_node.frames.BODY,
# hand = the hand's 21 points (left hand first).
HUMAN_SEGMENTS = {
    f'{side}_{name}': (part, start, end)
    for s, side in enumerate(('left', 'right'))
    for name, part, start, end in (
        ('upper_arm', 'body', frames.BODY[f'{side}_shoulder'], frames.BODY[f'{side}_elbow']),
        ('forearm', 'body', frames.BODY[f'{side}_elbow'], frames.BODY[f'{side}_wrist']),
        ('hand', s, frames.HAND['wrist'], frames.HAND['middle_mcp']))
}
SEGMENTS = tuple(HUMAN_SEGMENTS)
FRAME_S = 1.0 / frames.FPS
ITERATIONS = 3            # Gauss-Newton steps per frame at most (warm started)
COLD_ITERATIONS = 40      # from the rest pose (first frame, calibration)
DAMPING = 1e-3            # Levenberg-Marquardt damping of each step
REST_PULL = 2e-3          # weight of the pull towards the rest pose (null space)
CONVERGED = 1e-3          # rad: a step this small ends the frame's iterations


@dataclass(frozen=True)
class Segment:
    """
    One matched segment: the person's ``name`` (SEGMENTS), robot links and weight.

    The robot's segment runs from ``start_link``'s origin to ``end_point`` (in ``end_link``'s
    frame; its origin by default).
    """

    name: str
    start_link: str
    end_link: str
    weight: float = 1.0
    end_point: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        """Keep the end point as an array and the square root of the weight (residual scale)."""
        object.__setattr__(self, 'end_point', np.asarray(self.end_point, float))
        object.__setattr__(self, 'root_weight', math.sqrt(self.weight))


@dataclass(frozen=True)
class KinematicSpec:
    """The ``retarget:`` section of a joint map: what the kinematic retargeting matches."""

    torso_link: str
    forward: tuple           # chest forward axis in the torso link's frame
    up: tuple                # chest up axis in the torso link's frame
    segments: tuple          # Segment, ...
    head_link: str = None
    head_weight: float = 1.0
    torso_weight: float = 1.0
    amplitude: float = 1.0   # 1: the person's motion; < 1 calmer, > 1 larger (from rest)

    def chest_axes(self):
        """3x3 with columns forward, left, up of the chest, in the torso link's frame."""
        forward = np.asarray(self.forward, float)
        up = np.asarray(self.up, float)
        up = up / np.linalg.norm(up)
        forward = forward - np.dot(forward, up) * up
        forward = forward / np.linalg.norm(forward)
        return np.stack([forward, np.cross(up, forward), up], axis=1)


def human_torso_frame(body):
    """Return the person's torso axes (columns forward, left, up in gesture_body; NaN if flat)."""
    up = _unit(body[frames.BODY['neck']] - body[frames.BODY['pelvis']])
    across = body[frames.BODY['left_shoulder']] - body[frames.BODY['right_shoulder']]
    left = _unit(across - np.dot(across, up) * up)
    return np.stack([np.cross(left, up), left, up], axis=1)


def _unit(v):
    norm = math.sqrt(float(v @ v))
    return v / norm if norm > 1e-12 else np.full(3, np.nan)


def human_directions(body, hands):
    """Return dict segment -> unit direction in the person's torso frame (NaN if degenerate)."""
    torso = human_torso_frame(body)
    out = {}
    for name, (part, start, end) in HUMAN_SEGMENTS.items():
        points = body if part == 'body' else hands[part]
        out[name] = torso.T @ _unit(points[end] - points[start])
    return out


_EYE3 = np.eye(3)


def _cross(v, m):
    """Row-wise v x (each column of m): v (S, 3), m (S, 3, n) -> (S, 3, n)."""
    out = np.empty(m.shape)
    x, y, z = v[:, 0, None], v[:, 1, None], v[:, 2, None]
    out[:, 0] = y * m[:, 2] - z * m[:, 1]
    out[:, 1] = z * m[:, 0] - x * m[:, 2]
    out[:, 2] = x * m[:, 1] - y * m[:, 0]
    return out


class KinematicRetargeter:
    """
    Joint targets for the joints ``joints`` (JointSpecs of a joint map) by kinematics.

    ``solve(body, head_rotation, hands)`` returns one target per joint (array, ``names``
    order), warm-started from the previous call; :meth:`reset` forgets the previous frame.
    """

    def __init__(self, model, spec, joints, iterations=ITERATIONS):
        self.model = model
        self.spec = spec
        self.joints = list(joints)
        self.names = [j.name for j in self.joints]
        self.iterations = int(iterations)
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        self.max_step = np.array([j.max_velocity for j in self.joints]) * FRAME_S
        self.rest = np.array([j.rest for j in self.joints])
        self.chest = spec.chest_axes()
        pm = model.pin_model
        self._pin_data = pm.createData()
        self._selection = self._selection_matrix()
        self._base = model.positions({})
        self._q_base = model.configuration(self._base)
        self._q_plain, self._q_turning = [], []     # (column, q index): revolute/prismatic
        for k, name in enumerate(self.names):     # and continuous (cos, sin) joints
            index, nq = model.configuration_index(name)
            (self._q_turning if nq == 2 else self._q_plain).append((k, index))
        self._mimic_q = []          # (q index, size, leader column, multiplier, offset)
        for name in model.mimic_joints:
            leader, multiplier, offset = model.joints[name].mimic
            if leader in self.names:
                index, nq = model.configuration_index(name)
                self._mimic_q.append((index, nq, self.names.index(leader), multiplier, offset))
        plain = np.array(self._q_plain, int).reshape(-1, 2)
        self._plain_columns, self._plain_q = plain[:, 0], plain[:, 1]
        self._torso_frame = model.frame_id(spec.torso_link)
        self._segments = [(s, model.frame_id(s.start_link), model.frame_id(s.end_link))
                          for s in spec.segments]
        self._head_frame = None if spec.head_link is None else model.frame_id(spec.head_link)
        self._frames = sorted({self._torso_frame} | {f for _, a, b in self._segments
                                                     for f in (a, b)}
                              | ({self._head_frame} if self._head_frame is not None else set()))
        index = {f: k for k, f in enumerate(self._frames)}
        self._seg_start = np.array([index[a] for _, a, _ in self._segments], int)
        self._seg_end = np.array([index[b] for _, _, b in self._segments], int)
        self._seg_point = np.array([s.end_point for s, _, _ in self._segments]).reshape(-1, 3)
        self._seg_weight = np.array([s.root_weight for s, _, _ in self._segments])
        self._seg_names = [s.name for s in spec.segments]
        n_body = len(frames.BODY_JOINTS)
        flat = [(start, end) if part == 'body' else (n_body + part * frames.N_HAND + start,
                                                     n_body + part * frames.N_HAND + end)
                for part, start, end in (HUMAN_SEGMENTS[n] for n in self._seg_names)]
        self._human_start = np.array([a for a, _ in flat], int)
        self._human_end = np.array([b for _, b in flat], int)
        rest_body, _, rest_hands, _ = skeleton.rest_frame()
        rest = np.array([human_directions(rest_body.astype(float),
                                          rest_hands.astype(float))[n]
                         for n in self._seg_names]).reshape(-1, 3)
        self._rest_directions = rest
        self._torso_index = index[self._torso_frame]
        self._head_index = None if self._head_frame is None else index[self._head_frame]
        self._head_root_weight = math.sqrt(spec.head_weight)
        self._torso_root_weight = math.sqrt(spec.torso_weight)
        below_torso = set(model.links_below(spec.torso_link))
        self._drives_torso = any(model.joints[n].child not in below_torso for n in self.names)
        zero = self._placements(np.array([self._base[n] for n in self.names]))
        torso0 = zero[self._torso_frame].rotation
        self._torso_zero = torso0
        self._head_zero = None if self._head_frame is None else \
            torso0.T @ zero[self._head_frame].rotation
        self._previous = None

    def _selection_matrix(self):
        """(nv, n): Jacobian columns of the driven joints, mimics folded into their leaders."""
        out = np.zeros((self.model.pin_model.nv, len(self.names)))
        column = {name: k for k, name in enumerate(self.names)}
        for name in self.model.movable_joints:
            joint = self.model.joints[name]
            if name in column:
                out[self.model.velocity_index(name), column[name]] = 1.0
            elif joint.mimic is not None and joint.mimic[0] in column:
                out[self.model.velocity_index(name), column[joint.mimic[0]]] += joint.mimic[1]
        return out

    def _placements(self, x):
        pm, data = self.model.pin_model, self._pin_data
        pin.framesForwardKinematics(pm, data, self._q(x))
        return data.oMf

    @property
    def previous(self):
        """Return the last frame's solution (None before the first frame or after a reset)."""
        return None if self._previous is None else self._previous.copy()

    def reset(self):
        """Forget the previous frame: the next solve starts cold from the rest pose."""
        self._previous = None

    def targets(self, body, head_rotation, hands):
        """
        Return dict segment/head/torso -> target direction or rotation, in the chest frame.

        Segments map to unit 3-vectors; ``head`` (relative to the torso link) and ``torso``
        (relative to the root link) to 3x3 rotations; None where the frame is degenerate.
        """
        points = np.concatenate([body, hands.reshape(-1, 3)])
        d = points[self._human_end] - points[self._human_start]
        norm = np.sqrt(np.einsum('ij,ij->i', d, d))
        torso = human_torso_frame(body)
        chest = self.chest
        with np.errstate(invalid='ignore', divide='ignore'):
            directions = (d / norm[:, None]) @ torso                # torso.T @ d, per row
            if self.spec.amplitude != 1.0:                        # away from / towards rest
                directions = self._rest_directions + self.spec.amplitude * (
                    directions - self._rest_directions)
                directions /= np.linalg.norm(directions, axis=1)[:, None]
            directions = directions @ chest.T
        out = {'segments': directions}
        out.update(zip(self._seg_names, directions))
        head = axis_angle_to_matrix(self.spec.amplitude * np.asarray(head_rotation))
        if self._head_frame is not None:
            out['head'] = chest @ head @ chest.T @ self._head_zero
        chest_root = self._torso_zero @ chest
        out['torso'] = chest_root @ torso @ chest_root.T @ self._torso_zero
        return out

    def solve(self, body, head_rotation, hands):
        """Joint targets (array, ``names`` order) for one frame; NaN if it is degenerate."""
        body, hands = np.asarray(body, float), np.asarray(hands, float)
        head_rotation = np.asarray(head_rotation, float)
        if not (np.isfinite(body).all() and np.isfinite(hands).all()
                and np.isfinite(head_rotation).all()):
            return np.full(len(self.names), np.nan)
        goal = self.targets(body, head_rotation, hands)
        if not (np.isfinite(goal['segments']).all() and np.isfinite(goal['torso']).all()):
            return np.full(len(self.names), np.nan)
        if self._previous is None:
            x = np.clip(self.rest, self.lower, self.upper)
            lower, upper, iterations = self.lower, self.upper, COLD_ITERATIONS
        else:
            x = self._previous
            lower = np.maximum(self.lower, x - self.max_step)
            upper = np.minimum(self.upper, x + self.max_step)
            iterations = self.iterations
        for _ in range(iterations):
            x, change = self._step(x, goal, lower, upper)
            if change < CONVERGED:
                break
        self._previous = x
        return x.copy()

    def _q(self, x):
        """Pinocchio configuration with the driven joints at ``x`` (mimics follow)."""
        q = self._q_base.copy()
        q[self._plain_q] = x[self._plain_columns]
        for k, index in self._q_turning:
            q[index], q[index + 1] = math.cos(x[k]), math.sin(x[k])
        for index, nq, k, multiplier, offset in self._mimic_q:
            value = multiplier * x[k] + offset
            if nq == 2:
                q[index], q[index + 1] = math.cos(value), math.sin(value)
            else:
                q[index] = value
        return q

    def _residuals(self, x, goal):
        """Stacked weighted residuals and their Jacobian with respect to ``x``."""
        pm, data = self.model.pin_model, self._pin_data
        pin.computeJointJacobians(pm, data, self._q(x))
        pin.updateFramePlacements(pm, data)
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        jac = np.array([pin.getFrameJacobian(pm, data, f, world) for f in self._frames]) \
            @ self._selection                                          # (F, 6, n)
        poses = [data.oMf[f] for f in self._frames]
        position = np.array([p.translation for p in poses])            # (F, 3)
        rotation = np.array([p.rotation for p in poses])               # (F, 3, 3)
        rt = rotation[self._torso_index]
        jt_ang = jac[self._torso_index, 3:]
        rows, blocks = [], []
        if len(self._seg_end):
            a, b = self._seg_start, self._seg_end
            offset = np.einsum('sij,sj->si', rotation[b], self._seg_point)
            p = position[b] + offset - position[a]                      # (S, 3), world
            length = np.linalg.norm(p, axis=1)
            w = (p @ rt) / length[:, None]                              # in the torso frame
            # d(end point) - d(start) + p x w_torso: the segment's motion seen from the torso
            moved = (jac[b, :3] - _cross(offset, jac[b, 3:]) - jac[a, :3]
                     + _cross(p, np.broadcast_to(jt_ang, jac[b, 3:].shape)))
            project = np.eye(3)[None] - w[:, :, None] * w[:, None, :]
            scale = (self._seg_weight / length)[:, None, None]
            blocks.append((scale * (project @ (rt.T[None] @ moved))).reshape(-1, len(x)))
            target = goal['segments']
            rows.append((self._seg_weight[:, None] * (target - w)).ravel())
        if self._head_index is not None:
            rh = rt.T @ rotation[self._head_index]
            weight = self._head_root_weight
            rows.append(weight * pin.log3(goal['head'] @ rh.T))
            blocks.append(weight * (rt.T @ (jac[self._head_index, 3:] - jt_ang)))
        if self._drives_torso:
            weight = self._torso_root_weight
            rows.append(weight * pin.log3(goal['torso'] @ rt.T))
            blocks.append(weight * jt_ang)
        return np.concatenate(rows), np.vstack(blocks)

    def _step(self, x, goal, lower, upper):
        r, jac = self._residuals(x, goal)
        free = np.ones(len(x), bool)
        at_bound = (x - lower < 1e-9) | (upper - x < 1e-9)
        for _ in range(2):        # solve, then again without the joints pushed past a bound
            j = jac[:, free]
            h = j.T @ j
            h[np.diag_indices_from(h)] += DAMPING + REST_PULL
            g = j.T @ r - REST_PULL * (x[free] - self.rest[free])
            step = np.zeros(len(x))
            step[free] = np.linalg.solve(h, g)
            blocked = at_bound & (((x + step < lower) & (step < 0))
                                  | ((x + step > upper) & (step > 0)))
            if not blocked.any():
                break
            free &= ~blocked
            if not free.any():
                return x, 0.0
        new = np.clip(x + step, lower, upper)
        return new, float(np.abs(new - x).max())

    def errors(self, x, body, head_rotation, hands):
        """
        Angle (rad) between the robot's and the person's direction per segment, and ``head``.

        The head's is the angle between the robot head link's forward axis and the person's
        (forward = the chest's forward at the zero configuration).
        """
        placements = self._placements(np.asarray(x, float))
        goal = self.targets(np.asarray(body, float), np.asarray(head_rotation, float),
                            np.asarray(hands, float))
        rt = placements[self._torso_frame].rotation
        out = {}
        for segment, start, end in self._segments:
            tip = placements[end].act(np.asarray(segment.end_point, float))
            p = rt.T @ (tip - placements[start].translation)
            out[segment.name] = _angle(p, goal[segment.name])
        if self._head_frame is not None:
            rh = rt.T @ placements[self._head_frame].rotation
            forward = self._head_zero.T @ self.chest[:, 0]     # in the head link's frame
            out['head'] = _angle(rh @ forward, goal['head'] @ forward)
        return out


def _angle(a, b):
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        return math.nan
    return math.acos(float(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0)))
