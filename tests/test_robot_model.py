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

"""The URDF robot model: the two bundled robots, validation, forward kinematics."""

import math
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.robot.urdf_model import RobotModel

REPO = pathlib.Path(__file__).resolve().parents[1]
SOCIAL = REPO / 'urdf' / 'social_robot.urdf'
SMALL = REPO / 'urdf' / 'small_servo_robot.urdf'

SOCIAL_JOINTS = ['torso_lean', 'torso_roll', 'head_pan', 'head_tilt', 'head_roll', 'jaw',
                 'left_eyelid', 'right_eyelid'] + [
    f'{side}_{j}' for side in ('left', 'right')
    for j in ('shoulder_pitch', 'shoulder_roll', 'elbow_yaw', 'elbow_roll', 'hand')]
SMALL_JOINTS = ['head_pan', 'head_tilt', 'jaw', 'left_shoulder_pitch', 'left_elbow',
                'right_shoulder_pitch', 'right_elbow']


def _urdf(body):
    return f'<?xml version="1.0"?><robot name="t">{body}</robot>'


def _link(name):
    return f'<link name="{name}"/>'


def _joint(name, parent, child, kind='revolute', extra=''):
    limit = '<limit lower="-1" upper="1" velocity="1" effort="1"/>' \
        if kind in ('revolute', 'prismatic') else ''
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{extra}{limit}</joint>')


@pytest.mark.parametrize('path, joints', [(SOCIAL, SOCIAL_JOINTS), (SMALL, SMALL_JOINTS)])
def test_bundled_robots_parse_with_limits_and_visuals(path, joints):
    model = RobotModel.from_file(path)
    assert model.root == 'base_link'
    assert set(joints) <= set(model.movable_joints)
    for name in model.movable_joints:
        j = model.joints[name]
        assert j.lower < j.upper and j.velocity > 0 and j.effort > 0, name
        assert abs(np.linalg.norm(j.axis) - 1.0) < 1e-12
    for link in model.links.values():
        assert link.visuals, f'{link.name} has no visual'
        for visual in link.visuals:
            assert visual.kind in ('box', 'cylinder', 'sphere')
            assert len(visual.rgba) == 4 and visual.rgba != (0.7, 0.7, 0.7, 1.0)


@pytest.mark.skipif(shutil.which('check_urdf') is None,
                    reason='urdfdom check_urdf not installed (apt install liburdfdom-tools)')
@pytest.mark.parametrize('path', [SOCIAL, SMALL])
def test_urdfdom_accepts_the_bundled_robots(path):
    # urdfdom is the parser robot_state_publisher uses.
    result = subprocess.run(['check_urdf', str(path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Successfully Parsed XML' in result.stdout


def test_social_robot_link_lengths_follow_the_canonical_skeleton():
    model = RobotModel.from_file(SOCIAL)
    poses = model.link_transforms()
    body = skeleton.rest_body()

    def at(link):
        return poses[link][:3, 3]

    assert np.allclose(at('head_link'), [0, 0, 0.50], atol=1e-9)   # neck
    for side, sign in (('left', 1), ('right', -1)):
        shoulder = at(f'{side}_shoulder_link')
        assert np.allclose(shoulder, [0, sign * 0.18, 0.47], atol=1e-9)
        upper = np.linalg.norm(at(f'{side}_elbow_link') - shoulder)
        fore = np.linalg.norm(at(f'{side}_palm_link') - at(f'{side}_elbow_link'))
        joints = [body[frames.BODY[f'{side}_{j}']] for j in ('shoulder', 'elbow', 'wrist')]
        human = [np.linalg.norm(joints[1] - joints[0]), np.linalg.norm(joints[2] - joints[1])]
        assert upper == pytest.approx(human[0], rel=0.02)
        assert fore == pytest.approx(human[1], rel=0.02)
    head_sphere = poses['head_link'] @ model.links['head_link'].visuals[0].origin
    assert np.allclose(head_sphere[:3, 3], body[frames.BODY['head_center']], atol=1e-6)


def test_forward_kinematics_follows_rep103_joint_conventions():
    model = RobotModel.from_file(SOCIAL)
    # Head pan +90 degrees: the eyes, in front of the head, now look to the robot's left (+y).
    eye = model.link_transforms({'head_pan': math.pi / 2})['left_eyelid_link'][:3, 3]
    assert eye[1] > 0.08 and abs(eye[0]) < 0.04
    # Shoulder pitch -90 degrees raises the arm forward to shoulder height.
    poses = model.link_transforms({'left_shoulder_pitch': -math.pi / 2})
    elbow = poses['left_elbow_link'][:3, 3]
    assert np.allclose(elbow, [0.28, 0.18, 0.47], atol=1e-9)
    # Elbow roll bends the forearm forward; torso lean tips the neck forward.
    palm = model.link_transforms({'left_elbow_roll': math.pi / 2})['left_palm_link'][:3, 3]
    assert np.allclose(palm, [0.25, 0.18, 0.19], atol=1e-9)
    neck = model.link_transforms({'torso_lean': 0.3})['head_link'][:3, 3]
    assert neck[0] == pytest.approx(0.46 * math.sin(0.3))
    # Poses are rigid transforms.
    for pose in model.link_transforms({n: 0.3 for n in model.movable_joints}).values():
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_origin_rpy_and_prismatic_joints():
    text = _urdf(_link('a') + _link('b') + _link('c') + _joint(
        'turn', 'a', 'b', 'fixed', '<origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/>')
        + _joint('slide', 'b', 'c', 'prismatic', '<axis xyz="2 0 0"/>'))
    model = RobotModel.from_string(text)
    poses = model.link_transforms({'slide': 0.5})
    # b is at x=1, rotated 90 degrees about z: its x axis is the parent's y axis.
    assert np.allclose(poses['b'][:3, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(poses['c'][:3, 3], [1.0, 0.5, 0.0], atol=1e-12)
    assert model.movable_joints == ['slide']


def test_skeleton_segments_draw_every_moving_part():
    model = RobotModel.from_file(SOCIAL)
    q = {'left_shoulder_pitch': -1.0, 'head_pan': 0.5}
    segments = model.skeleton_segments(q)
    poses = model.link_transforms(q)
    assert np.allclose(segments['left_elbow_yaw'][0], poses['left_upper_arm_link'][:3, 3])
    assert np.allclose(segments['left_elbow_yaw'][1], poses['left_elbow_link'][:3, 3])
    assert 'head_tilt' not in segments   # zero length: pan, tilt and roll share the neck
    for leaf in ('left_fingers_link', 'right_fingers_link', 'jaw_link', 'left_eyelid_link'):
        assert leaf in segments
    assert all(s.shape == (2, 3) and np.isfinite(s).all() for s in segments.values())
    small = RobotModel.from_file(SMALL).skeleton_segments()
    assert {'left_elbow', 'right_elbow', 'left_forearm_link'} <= set(small)


def test_unknown_joint_in_positions_is_an_error():
    model = RobotModel.from_file(SMALL)
    with pytest.raises(GestureError, match='no joint named'):
        model.link_transforms({'left_elbw': 0.1})


@pytest.mark.parametrize('text, message', [
    ('<robot name="t"><link name="a"/>', 'not valid XML'),
    ('<robt/>', 'expected <robot>'),
    (_urdf(_link('a') + _link('a')), "two links named 'a'"),
    (_urdf(_link('a') + _link('b')), 'expected one root link, found 2'),
    (_urdf(_link('a') + _link('b') + _joint('j', 'a', 'b') + _joint('j', 'a', 'b')),
     "two joints named 'j'"),
    (_urdf(_link('a') + _joint('j', 'a', 'b')), "child link 'b', which does not exist"),
    (_urdf(_link('a') + _link('b') + _link('c') + _joint('j', 'a', 'c') + _joint('k', 'b', 'c')),
     'is the child of two joints'),
    (_urdf(_link('a') + _link('b') + _link('c') + _joint('j', 'a', 'b') + _joint('k', 'c', 'a')
           + _joint('m', 'b', 'c')), 'child of two joints|loop'),
    (_urdf(_link('a') + _link('b') + _joint('j', 'a', 'b', 'floating')), "type 'floating'"),
    (_urdf(_link('a') + _link('b') + '<joint name="j" type="revolute"><parent link="a"/>'
           '<child link="b"/></joint>'), 'has no <limit>'),
    (_urdf(_link('a') + _link('b') + '<joint name="j" type="revolute"><parent link="a"/>'
           '<child link="b"/><limit lower="1" upper="0" velocity="1" effort="1"/></joint>'),
     'not below upper'),
    (_urdf(_link('a') + _link('b') + _joint('j', 'a', 'b', extra='<axis xyz="0 0"/>')),
     'axis must be 3 finite numbers'),
    (_urdf('<link name="a"><visual><geometry><box size="1 1"/></geometry></visual></link>'),
     'size must be 3 finite numbers'),
])
def test_invalid_urdf_is_one_clear_error(text, message):
    with pytest.raises(GestureError, match=message) as info:
        RobotModel.from_string(text, source='bad.urdf')
    assert '\n' not in str(info.value) and str(info.value).startswith('bad.urdf: ')


def test_loop_without_root_is_reported():
    text = _urdf(_link('a') + _link('b') + _joint('j', 'a', 'b') + _joint('k', 'b', 'a'))
    with pytest.raises(GestureError, match='form a loop'):
        RobotModel.from_string(text)


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(GestureError, match='cannot read URDF'):
        RobotModel.from_file(tmp_path / 'nope.urdf')
