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
``gesture robot check MAP``: how closely a joint map's robot follows a person.

For each built-in pose (:data:`POSES`: arms down, forward, sideways, raised, elbows bent, hands
in front of the chest, pointing, head turned, nodded, tilted) and for each frame of the given
sequences, the kinematic retargeting is solved (poses cold from the rest pose, sequences warm
frame by frame, as the node does) and the angle between the robot's and the person's direction
is measured per segment (upper arm, forearm, hand: in the chest frame) and for the head's
forward axis. A segment is *clipped* in a frame when a joint of its chain sits at a limit, i.e.
the robot's range does not allow the pose, or (sequences) moved by the most its velocity limit
allows in one frame, i.e. the robot cannot follow that fast; the error statistics are given
over all frames and over the unclipped ones, the clipped share separately.
"""

import json
import math

import numpy as np

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.geometry import rotation_about
from gesture_node.robot import joint_map as joint_maps
from gesture_node.robot.ik_retarget import COLD_ITERATIONS
from gesture_node.robot.ik_retarget import KinematicRetargeter

AT_LIMIT = 1e-3      # rad: a joint this close to a limit counts as clipped
AT_SPEED_LIMIT = 1e-6    # rad: a frame's step this close to the velocity bound counts as clipped

# Built-in poses: per arm (upper arm direction, forearm direction) in the person's torso frame
# (x forward, y left, z up; the right arm's y is mirrored) and head (yaw, pitch, roll) in deg.
_DOWN, _FWD, _OUT, _UP = (0, 0.15, -1), (1, 0, 0), (0, 1, 0), (0, 0, 1)
POSES = {
    'rest': {},
    'arms_forward': {'arms': (_FWD, _FWD)},
    'arms_sideways': {'arms': (_OUT, _OUT)},
    'arms_raised_forward': {'arms': ((1, 0, 1), (1, 0, 1.5))},
    'elbows_bent': {'arms': (_DOWN, _FWD)},
    'beat': {'arms': ((0.5, 0.3, -1), (1, 0.2, 0.3))},
    'hands_at_chest': {'arms': ((0.3, 0.4, -1), (0.6, -0.8, 0.5))},
    'open_palms': {'arms': ((0.2, 0.6, -1), (0.7, 0.6, 0.1))},
    'left_pointing': {'left': ((1, 0.3, 0.2), (1, 0.3, 0.2))},
    'right_raised': {'right': (_UP, _UP)},
    'head_left': {'head': (40, 0, 0)},
    'head_right_down': {'head': (-30, 20, 0)},
    'head_nod': {'head': (0, 25, 0)},
    'head_tilt': {'head': (0, 0, 15)},
}


def pose_frame(pose):
    """(body, head_rotation, hands) of a built-in pose, from the skeleton's rest pose."""
    body = skeleton.rest_body().astype(float)
    hands = skeleton.rest_hands().astype(float)
    rest_upper = {s: np.linalg.norm(body[frames.BODY[f'{s}_elbow']]
                                    - body[frames.BODY[f'{s}_shoulder']])
                  for s in ('left', 'right')}
    for s, side in enumerate(('left', 'right')):
        arm = pose.get(side, pose.get('arms'))
        if arm is None:
            continue
        mirror = np.array([1.0, 1.0 if side == 'left' else -1.0, 1.0])
        upper, fore = (mirror * np.asarray(d, float) / np.linalg.norm(d) for d in arm)
        shoulder = body[frames.BODY[f'{side}_shoulder']]
        elbow = shoulder + rest_upper[side] * upper
        wrist = elbow + 0.25 * fore
        body[frames.BODY[f'{side}_elbow']], body[frames.BODY[f'{side}_wrist']] = elbow, wrist
        across = np.cross(fore, [0.0, 0.0, 1.0]) if abs(fore[2]) < 0.9 else np.array(
            [1.0, 0.0, 0.0])
        across = across / np.linalg.norm(across) * (1.0 if side == 'left' else -1.0)
        hands[s] = skeleton.hand_pose(wrist, fore, across, np.cross(fore, across))
    yaw, pitch, roll = np.radians(pose.get('head', (0.0, 0.0, 0.0)))
    head = rotation_about((0, 0, 1), yaw) @ rotation_about((0, 1, 0), pitch) \
        @ rotation_about((1, 0, 0), roll)
    angle = math.acos(float(np.clip((np.trace(head) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-9:
        rotvec = np.zeros(3)
    else:
        axis = np.array([head[2, 1] - head[1, 2], head[0, 2] - head[2, 0],
                         head[1, 0] - head[0, 1]]) / (2.0 * math.sin(angle))
        rotvec = axis * angle
    return body, rotvec, hands


class Checker:
    """Direction errors and clipping of one joint map's kinematic retargeting."""

    def __init__(self, jm):
        self.jm = jm
        free = jm.kinematic_joints
        if not free:
            raise GestureError(f'{jm.path}: no joint is driven by kinematics (every joint has a '
                               'feature): nothing to check')
        self.solver = KinematicRetargeter(jm.model, jm.kinematic, free)
        self.cold = KinematicRetargeter(jm.model, jm.kinematic, free,
                                        iterations=COLD_ITERATIONS)
        model, spec = jm.model, jm.kinematic
        self.chains = {}
        ends = {s.name: s.end_link for s in spec.segments}
        if spec.head_link is not None:
            ends['head'] = spec.head_link
        for name, end in ends.items():
            joints = {j.name for j in model.chain(spec.torso_link, end)}
            self.chains[name] = [k for k, n in enumerate(self.solver.names) if n in joints]

    def _clipped(self, x, previous):
        lower, upper = self.solver.lower, self.solver.upper
        at = (np.abs(x - lower) < AT_LIMIT) | (np.abs(x - upper) < AT_LIMIT)
        if previous is not None:
            at |= np.abs(x - previous) > self.solver.max_step - AT_SPEED_LIMIT
        return {name: bool(at[idx].any()) for name, idx in self.chains.items()}

    def frame(self, solver, body, head_rotation, hands):
        """(errors deg, clipped) per segment for one frame solved by ``solver``."""
        previous = solver.previous
        x = solver.solve(body, head_rotation, hands)
        if not np.isfinite(x).all():
            return None
        errors = solver.errors(x, body, head_rotation, hands)
        return {k: math.degrees(v) for k, v in errors.items()}, self._clipped(x, previous)

    def poses(self):
        """Return dict pose -> {segment: (error deg, clipped)}."""
        out = {}
        for name, pose in POSES.items():
            self.cold.reset()
            errors, clipped = self.frame(self.cold, *pose_frame(pose))
            out[name] = {k: (errors[k], clipped[k]) for k in errors}
        return out

    def sequence(self, seq):
        """List of per-frame {segment: (error deg, clipped)} over a GestureSequence."""
        self.solver.reset()
        rows = []
        for t in range(len(seq)):
            result = self.frame(self.solver, seq.body[t], seq.head_rotation[t], seq.hands[t])
            if result is not None:
                errors, clipped = result
                rows.append({k: (errors[k], clipped[k]) for k in errors})
        return rows


def summarise(rows):
    """Per segment: median / p90 / max error (all and unclipped frames), clipped share."""
    out = {}
    names = sorted({k for row in rows for k in row})
    for name in names:
        values = [row[name] for row in rows if name in row]
        errors = np.array([e for e, _ in values])
        free = np.array([e for e, c in values if not c])
        entry = {'frames': len(values), 'clipped_share': round(1.0 - len(free) / len(values), 3),
                 'median_deg': round(float(np.median(errors)), 2),
                 'p90_deg': round(float(np.percentile(errors, 90)), 2),
                 'max_deg': round(float(errors.max()), 2)}
        if len(free):
            entry.update(unclipped_median_deg=round(float(np.median(free)), 2),
                         unclipped_p90_deg=round(float(np.percentile(free, 90)), 2))
        out[name] = entry
    return out


def check(path, sequences=()):
    """Return the report of ``gesture robot check`` as a dict (JSON-able)."""
    jm = joint_maps.load_joint_map(path)
    checker = Checker(jm)
    poses = checker.poses()
    report = {'joint_map': str(path), 'robot': jm.robot_path,
              'poses': {p: {k: {'error_deg': round(e, 2), 'clipped': c}
                            for k, (e, c) in seg.items()} for p, seg in poses.items()},
              'poses_summary': summarise(list(poses.values()))}
    rows = []
    for seq_path in sequences:
        rows += checker.sequence(frames.load_npz(seq_path)[0])
    if sequences:
        if not rows:
            raise GestureError(f'{sequences[0]}: no usable frame in the sequences')
        report['sequence_summary'] = summarise(rows)
    return report


def format_report(report):
    """Return the report as a table for the terminal."""
    lines = [f'{report["joint_map"]} ({report["robot"]})', '',
             f'{"pose":22s} ' + ' '.join(f'{k:>15s}' for k in _columns(report))]
    for pose, segs in report['poses'].items():
        cells = []
        for k in _columns(report):
            if k not in segs:
                cells.append(f'{"-":>15s}')
                continue
            mark = ' (limit)' if segs[k]['clipped'] else ''
            cells.append(f'{segs[k]["error_deg"]:7.1f}{mark:8s}')
        lines.append(f'{pose:22s} ' + ' '.join(cells))
    for key, title in (('poses_summary', 'built-in poses'), ('sequence_summary', 'sequences')):
        if key not in report:
            continue
        lines += ['', f'{title}: error in degrees (all frames; frames no limit clips), '
                      'share clipped']
        for k, e in report[key].items():
            free = f'{e["unclipped_median_deg"]:5.1f} / {e["unclipped_p90_deg"]:5.1f}' \
                if 'unclipped_median_deg' in e else '   -  /   -  '
            lines.append(f'  {k:16s} median {e["median_deg"]:5.1f}  p90 {e["p90_deg"]:5.1f}  '
                         f'max {e["max_deg"]:5.1f}  unclipped {free}  clipped '
                         f'{100 * e["clipped_share"]:4.0f} %  ({e["frames"]} frames)')
    return '\n'.join(lines)


def _columns(report):
    return list(next(iter(report['poses'].values())))


def add_arguments(parser):
    """Options of ``gesture robot check``."""
    parser.add_argument('joint_map', help='joint map YAML (or a bundled robot name)')
    parser.add_argument('--sequence', action='append', default=[], metavar='SEQ.npz',
                        help='also check these gesture sequences (e.g. from gesture generate)')
    parser.add_argument('--json', metavar='PATH', help='write the report as JSON too')
    parser.epilog = ('example: gesture robot check config/robots/pepper.yaml --sequence '
                     'out/speech.npz')


def main(args):
    """Run ``gesture robot check``."""
    report = check(args.joint_map, args.sequence)
    print(format_report(report))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(report, f, indent=2)
    return 0
