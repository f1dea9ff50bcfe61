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

"""Real URDFs: they load, `gesture robot init` maps them, the kinematic retargeting follows."""

import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml

from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.robot import joint_map as joint_maps
from gesture_node.robot import robot_check
from gesture_node.robot import robot_init
from gesture_node.robot.ik_retarget import FRAME_S
from gesture_node.robot.ik_retarget import KinematicRetargeter
from gesture_node.robot.retarget import Retargeter
from gesture_node.robot.urdf_model import RobotModel
from shared_folder import SHARED_DATA

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_ROBOTS = SHARED_DATA.parent / 'robots'
REAL = ['pepper', 'poppy_torso', 'baxter', 'icub']
needs_robots = pytest.mark.skipif(not SHARED_ROBOTS.is_dir(),
                                  reason=f'no shared robots in {SHARED_ROBOTS}')


def real_urdf(name):
    return SHARED_ROBOTS / f'{name}.urdf'


@pytest.fixture(scope='module')
def maps(tmp_path_factory):
    """Joint maps written by `gesture robot init` for every shared robot, by name."""
    if not SHARED_ROBOTS.is_dir():
        pytest.skip(f'no shared robots in {SHARED_ROBOTS}')
    folder = tmp_path_factory.mktemp('maps')
    out = {}
    for name in REAL:
        robot_init.init_robot(real_urdf(name), folder / f'{name}.yaml')
        out[name] = joint_maps.load_joint_map(folder / f'{name}.yaml')
    return out


@needs_robots
@pytest.mark.parametrize('name', REAL)
def test_real_urdfs_load_with_their_mimics_and_sensor_frames(name):
    model = RobotModel.from_file(real_urdf(name))
    poses = model.link_transforms()
    assert set(poses) == set(model.links)
    for pose in poses.values():
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)


@needs_robots
def test_pepper_fingers_follow_their_hand_everywhere():
    model = RobotModel.from_file(real_urdf('pepper'))
    assert len(model.mimic_joints) == 28
    follower = next(n for n in model.mimic_joints if model.joints[n].mimic[0] == 'LHand')
    _, multiplier, offset = model.joints[follower].mimic
    positions = model.positions({'LHand': 0.7})
    assert positions[follower] == pytest.approx(multiplier * 0.7 + offset)
    # the finger link moves when only its leader does
    finger = model.joints[follower].child
    moved = model.link_transforms({'LHand': 0.9})[finger]
    still = model.link_transforms({'LHand': 0.1})[finger]
    assert not np.allclose(moved, still)


def test_zero_axis_is_allowed_on_fixed_joints_only():
    link = '<link name="{}"/>'
    fixed = ('<robot name="t">' + link.format('a') + link.format('b')
             + '<joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
             '<axis xyz="0 0 0"/></joint></robot>')
    assert RobotModel.from_string(fixed).movable_joints == []
    with pytest.raises(GestureError, match="revolute joint 'j' has a zero axis"):
        RobotModel.from_string(fixed.replace('type="fixed">', 'type="revolute">').replace(
            '</joint>', '<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'),
            source='bad.urdf')


def test_a_mimic_of_a_missing_joint_is_one_line():
    text = ('<robot name="t"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
            '<parent link="a"/><child link="b"/><limit lower="-1" upper="1" velocity="1" '
            'effort="1"/><mimic joint="nope"/></joint></robot>')
    with pytest.raises(GestureError, match="'j' mimics 'nope', which does not exist") as info:
        RobotModel.from_string(text, source='bad.urdf')
    assert str(info.value).startswith('bad.urdf: ') and '\n' not in str(info.value)


@needs_robots
@pytest.mark.parametrize('name', REAL)
def test_init_writes_a_map_that_runs_unedited(name, maps):
    jm = maps[name]
    assert jm.kinematic is not None and len(jm.kinematic_joints) >= 6
    names = {s.name for s in jm.kinematic.segments}
    assert {'left_upper_arm', 'left_forearm', 'right_upper_arm', 'right_forearm'} <= names
    assert jm.kinematic.head_link is not None
    for spec in jm.joints.values():     # limits inside the URDF's, rest inside the limits
        urdf = jm.model.joints[spec.name]
        assert urdf.lower <= spec.lower <= spec.rest <= spec.upper <= urdf.upper
        assert 0.0 < spec.max_velocity <= robot_init.PLAUSIBLE_VELOCITY
    frame = skeleton.rest_frame()
    targets = Retargeter(jm).targets(frame)
    assert all(math.isfinite(v) for v in targets.values())


@needs_robots
def test_init_finds_the_documented_chains():
    survey = robot_init.RobotSurvey(RobotModel.from_file(real_urdf('pepper')))
    assert survey.torso_link == 'torso' and survey.head_joints == ['HeadYaw', 'HeadPitch']
    assert survey.arms['left']['joints'] == ['LShoulderPitch', 'LShoulderRoll', 'LElbowYaw',
                                             'LElbowRoll']
    assert survey.features['LHand'][0] == 'left_hand_close'
    notes = dict(survey.notes)
    assert 'LWristYaw' in notes and 'KneePitch' in notes and 'WheelB' in notes
    icub = robot_init.RobotSurvey(RobotModel.from_file(real_urdf('icub')))
    assert icub.torso_link == 'chest'
    assert icub.torso_joints == ['torso_pitch', 'torso_roll', 'torso_yaw']
    assert 'l_wrist_pitch' in icub.arms['left']['joints']
    baxter = robot_init.RobotSurvey(RobotModel.from_file(real_urdf('baxter')))
    assert len(baxter.arms['right']['joints']) == 7 and baxter.head_joints == ['head_pan']
    poppy = robot_init.RobotSurvey(RobotModel.from_file(real_urdf('poppy_torso')))
    assert poppy.arms['left']['forearm_end'][0] == 'l_forearm'     # its centre of mass
    assert poppy.torso_joints == ['abs_z', 'bust_y', 'bust_x']


@needs_robots
@pytest.mark.parametrize('name', REAL)
def test_directions_follow_the_person_where_the_limits_allow(name, maps):
    report = robot_check.summarise(list(robot_check.Checker(maps[name]).poses().values()))
    for segment in ('left_upper_arm', 'left_forearm', 'right_upper_arm', 'right_forearm'):
        entry = report[segment]
        if 'unclipped_median_deg' in entry:
            assert entry['unclipped_median_deg'] <= 5.0, (name, segment, entry)
            assert entry['unclipped_p90_deg'] <= 12.0, (name, segment, entry)
    head_joints = robot_init.RobotSurvey(maps[name].model).head_joints
    if len(head_joints) >= 2:      # pan and tilt at least (Baxter's head only pans)
        assert report['head']['median_deg'] <= 3.0, (name, report['head'])


def _numeric_jacobian(solver, x, goal, eps=1e-6):
    base, _ = solver._residuals(x, goal)
    out = np.zeros((len(base), len(x)))
    for k in range(len(x)):
        step = x.copy()
        step[k] += eps
        out[:, k] = (solver._residuals(step, goal)[0] - base) / eps
    return -out          # residual = goal - current


@needs_robots
@pytest.mark.parametrize('name', ['icub', 'baxter', 'pepper'])
def test_the_jacobian_matches_finite_differences(name, maps):
    jm = maps[name]
    solver = KinematicRetargeter(jm.model, jm.kinematic, jm.kinematic_joints)
    body, head, hands = robot_check.pose_frame(robot_check.POSES['beat'])
    goal = solver.targets(body, head, hands)
    rng = np.random.default_rng(3)
    x = np.clip(solver.rest + rng.uniform(-0.3, 0.3, len(solver.rest)), solver.lower,
                solver.upper)
    _, analytic = solver._residuals(x, goal)
    numeric = _numeric_jacobian(solver, x, goal)
    # the head and torso rows are first-order (log map) approximations: compare the segments
    rows = 3 * len(jm.kinematic.segments)
    assert np.abs(analytic[:rows] - numeric[:rows]).max() < 1e-4


@needs_robots
def test_out_of_reach_is_the_closest_reachable_within_limits_and_speed(maps):
    jm = maps['pepper']
    solver = KinematicRetargeter(jm.model, jm.kinematic, jm.kinematic_joints)
    rest = robot_check.pose_frame(robot_check.POSES['rest'])
    behind = robot_check.pose_frame({'arms': ((-1, 0.2, -0.2), (-1, 0.2, -0.2))})
    previous = solver.solve(*rest)
    for _ in range(40):      # arms straight back: out of Pepper's shoulder range
        x = solver.solve(*behind)
        assert np.all(x >= solver.lower - 1e-12) and np.all(x <= solver.upper + 1e-12)
        assert np.all(np.abs(x - previous) <= solver.max_step + 1e-9)
        previous = x
    errors = solver.errors(x, *behind)
    assert 0.0 < errors['left_upper_arm'] < math.radians(90)
    # the limit that stops it is reported as clipping by the check
    checker = robot_check.Checker(jm)
    assert checker._clipped(x, None)['left_upper_arm']
    # so is a frame where a joint moved by the whole velocity bound: the robot cannot keep up
    checker.solver.reset()
    first = checker.frame(checker.solver, *robot_check.pose_frame(
        robot_check.POSES['elbows_bent']))[1]
    assert not first['left_upper_arm'] and not first['left_forearm']
    errors, clipped = checker.frame(checker.solver, *robot_check.pose_frame(
        robot_check.POSES['arms_raised_forward']))
    assert clipped['left_upper_arm'] and errors['left_upper_arm'] > 5.0
    assert FRAME_S == pytest.approx(1 / 15)


@needs_robots
def test_nan_input_gives_nan_targets_and_the_next_frame_recovers(maps):
    retargeter = Retargeter(maps['icub'])
    body, head, hands, face = skeleton.rest_frame()
    bad = body.copy()
    bad[3] = np.nan
    assert all(math.isnan(v) for v in retargeter.targets((bad, head, hands, face)).values())
    assert all(math.isfinite(v) for v in retargeter.targets((body, head, hands, face)).values())


def _write(tmp_path, data, name='map.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


@needs_robots
@pytest.mark.parametrize('change, message', [
    (lambda d: d['joints'].update({'NoSuchJoint': {'max_acceleration': 1.0}}),
     "joint 'NoSuchJoint' is not in the URDF"),
    (lambda d: d['joints'].update({'LFinger11': {'max_acceleration': 1.0}}),
     "'LFinger11' mimics 'LHand'"),
    (lambda d: d.pop('retarget'), 'has no feature and the map has no retarget: section'),
    (lambda d: d['retarget']['segments']['left_forearm'].update({'to': 'nowhere'}),
     "link 'nowhere' is not in the URDF"),
    (lambda d: d['retarget']['segments'].update({'left_tail': {'from': 'torso', 'to': 'Head'}}),
     "segment 'left_tail' is not one of"),
    (lambda d: d['retarget'].update({'up': [1, 0, 0]}), 'forward and up must not be parallel'),
    (lambda d: d['joints'].update({'KneePitch': {'max_acceleration': 1.0}}),
     "'KneePitch' has no feature and moves none of the retarget segments"),
])
def test_bad_joint_maps_are_one_line_naming_the_file(tmp_path, maps, change, message):
    data = yaml.safe_load(pathlib.Path(maps['pepper'].path).read_text())
    data['robot'] = str(real_urdf('pepper'))
    change(data)
    path = _write(tmp_path, data)
    with pytest.raises(GestureError, match=message) as info:
        joint_maps.load_joint_map(path)
    assert str(info.value).startswith(str(path)) and '\n' not in str(info.value)


def test_init_refuses_a_robot_without_arm_or_head(tmp_path):
    urdf = tmp_path / 'wheels.urdf'
    urdf.write_text('<robot name="cart"><link name="base"/><link name="wheel"/>'
                    '<joint name="spin" type="continuous"><parent link="base"/>'
                    '<child link="wheel"/><axis xyz="0 1 0"/></joint></robot>')
    run = subprocess.run([sys.executable, '-m', 'gesture_node.cli', 'robot', 'init', str(urdf),
                          '-o', str(tmp_path / 'cart.yaml')], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        f'gesture: error: {urdf}: found no arm (no joint named elbow) and no head (no joint '
        'named head or neck): nothing to retarget']
    assert not (tmp_path / 'cart.yaml').exists()


@needs_robots
def test_the_cli_writes_the_map_lists_what_it_left_and_checks_it(tmp_path):
    out = tmp_path / 'pepper.yaml'
    run = subprocess.run([sys.executable, '-m', 'gesture_node.cli', 'robot', 'init',
                          str(real_urdf('pepper')), '-o', str(out)], capture_output=True,
                         text=True, cwd=REPO, timeout=120)
    assert run.returncode == 0, run.stderr
    assert '10 joints by kinematics' in run.stdout
    assert 'not placed: LWristYaw' in run.stderr
    text = out.read_text()
    assert '#   KneePitch: a leg or base joint' in text and 'max_acceleration' in text
    report_path = tmp_path / 'report.json'
    check = subprocess.run([sys.executable, '-m', 'gesture_node.cli', 'robot', 'check', str(out),
                            '--json', str(report_path)], capture_output=True, text=True,
                           cwd=REPO, timeout=120)
    assert check.returncode == 0, check.stderr
    assert 'left_upper_arm' in check.stdout and 'built-in poses' in check.stdout
    report = yaml.safe_load(report_path.read_text())
    assert set(report['poses']) == set(robot_check.POSES)


def test_the_bundled_pepper_map_is_what_init_writes(tmp_path):
    """config/robots/pepper.yaml is init's output on urdf/pepper.urdf, unedited."""
    out = tmp_path / 'pepper.yaml'
    robot_init.init_robot(REPO / 'urdf' / 'pepper.urdf', out)
    bundled = yaml.safe_load((REPO / 'config' / 'robots' / 'pepper.yaml').read_text())
    assert yaml.safe_load(out.read_text()) == bundled


@needs_robots
def test_the_bench_section_reports_each_robot(tmp_path):
    from gesture_node.bench import robot_retarget
    from gesture_node.data.synth.motion import perform, STYLES
    rng = np.random.default_rng(0)
    t = np.arange(16000 * 4) / 16000
    speech = (np.sin(2 * np.pi * 180 * t) * (np.sin(2 * np.pi * 3 * t) > 0)).astype(np.float32)
    seq = perform(speech, 16000, 60, STYLES['energetic'], 1.0, rng).sequence
    out = robot_retarget.bench_robot('poppy_torso', real_urdf('poppy_torso'), [seq], tmp_path)
    assert out['retarget_poppy_torso_limit_violations'] == 0
    assert out['retarget_poppy_torso_step_over_velocity_limit'] <= 1.0 + 1e-6
    assert out['retarget_poppy_torso_render_ok'] is True
    assert out['retarget_poppy_torso_speech_upper_arm_median_deg'] <= 5.0


@needs_robots
def test_amplitude_scales_the_motion_away_from_rest(tmp_path, maps):
    data = yaml.safe_load(pathlib.Path(maps['poppy_torso'].path).read_text())
    data['robot'] = str(real_urdf('poppy_torso'))
    moved = {}
    rest_frame = robot_check.pose_frame(robot_check.POSES['rest'])
    beat = robot_check.pose_frame(robot_check.POSES['beat'])
    for amplitude in (0.5, 1.0, 1.5):
        data['retarget']['amplitude'] = amplitude
        jm = joint_maps.load_joint_map(_write(tmp_path, data, f'a{amplitude}.yaml'))
        solver = KinematicRetargeter(jm.model, jm.kinematic, jm.kinematic_joints, iterations=40)
        at_rest = solver.solve(*rest_frame)
        solver.reset()
        moved[amplitude] = np.abs(solver.solve(*beat) - at_rest).sum()
    assert moved[0.5] < moved[1.0] < moved[1.5]
    data['retarget']['amplitude'] = 3.0
    with pytest.raises(GestureError, match='amplitude 3 is outside 0..2'):
        joint_maps.load_joint_map(_write(tmp_path, data, 'bad.yaml'))


def test_fuzzed_input_never_breaks_the_limits_of_a_kinematic_map(tmp_path):
    """The robot-safety fuzz (NaN, teleports, coincident points, bad stamps) on Pepper's map."""
    from gesture_node.bench.robot_safety import bench_safety
    data = yaml.safe_load((REPO / 'config' / 'robots' / 'pepper.yaml').read_text())
    data['robot'] = str(REPO / 'urdf' / 'pepper.urdf')
    for k, entry in enumerate(data['joints'].values()):   # the fuzz also drives a follower
        entry['dynamixel'] = {'id': k + 1, 'model': 'XM430-W350'}
    result = bench_safety(8.0, robot=str(_write(tmp_path, data)))
    assert result['safety_limit_violations'] == 0
    assert result['safety_nan_targets_held'] > 0 and result['safety_frames_in'] > 50


def test_a_short_arm_is_noted_and_a_feature_map_cannot_be_checked(tmp_path):
    survey = robot_init.RobotSurvey(RobotModel.from_file(REPO / 'urdf' / 'small_servo_robot.urdf'))
    notes = dict(survey.notes)
    assert 'upper arm moves in one plane' in notes['(left arm)']
    assert survey.arms['left']['forearm_end'][0] == 'left_forearm_link'    # its visual's end
    run = subprocess.run([sys.executable, '-m', 'gesture_node.cli', 'robot', 'check',
                          'social_robot'], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        f'gesture: error: {REPO / "config" / "robots" / "social_robot.yaml"}: no joint is driven '
        'by kinematics (every joint has a feature): nothing to check']


EYES_URDF = """<robot name="eyes">
  <link name="base"/><link name="head"/><link name="l_eye"/><link name="r_eye"/><link name="tilt"/>
  <joint name="neck_pan" type="revolute"><parent link="base"/><child link="head"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="3" effort="1"/>
  </joint>
  <joint name="left_eye_pan" type="revolute"><parent link="head"/><child link="l_eye"/>
    <origin xyz="0.05 0.03 0.05"/><axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" velocity="5" effort="1"/></joint>
  <joint name="right_eye_pan" type="revolute"><parent link="head"/><child link="r_eye"/>
    <origin xyz="0.05 -0.03 0.05"/><axis xyz="0 0 -1"/>
    <limit lower="-0.6" upper="0.6" velocity="5" effort="1"/></joint>
  <joint name="eyes_tilt" type="revolute"><parent link="head"/><child link="tilt"/>
    <origin xyz="0.05 0 0.05"/><axis xyz="0 1 0"/>
    <limit lower="-0.4" upper="0.4" velocity="5" effort="1"/></joint>
</robot>"""


def test_a_head_only_robot_gets_its_head_by_kinematics_and_its_eyes_by_gaze(tmp_path):
    urdf = tmp_path / 'eyes.urdf'
    urdf.write_text(EYES_URDF)
    survey, jm = robot_init.init_robot(urdf, tmp_path / 'eyes.yaml')
    assert [j.name for j in jm.kinematic_joints] == ['neck_pan'] and not survey.arms
    features = {n: (j.feature, j.direction) for n, j in jm.joints.items() if j.feature}
    assert features == {'left_eye_pan': ('gaze_yaw', 1.0), 'right_eye_pan': ('gaze_yaw', -1.0),
                        'eyes_tilt': ('gaze_pitch', 1.0)}
    body, _, hands, face = skeleton.rest_frame()
    look_left = np.array([0.0, 0.0, 0.5])                 # the person turns the head left
    targets = Retargeter(jm).targets((body, look_left, hands, face))
    assert targets['neck_pan'] == pytest.approx(0.5, abs=0.02)
