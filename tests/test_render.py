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
Rendering: where the character's pixels land, the face moving them, the robot, the video file.

Pixel tests read the rendered image itself: the body and joints are the only saturated colours
(background, grid and shadow are near-grey), the head and hands the only warm ones.
"""

import argparse
import json
import math
import shutil
import subprocess

import numpy as np
from PIL import Image
import pytest

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.render import drawing
from gesture_node.render import scene
from gesture_node.render import video
from gesture_node.render.robot import resolve_robot
from gesture_node.render.robot import robot_commands

SMALL = (640, 360)
HAS_FFMPEG = shutil.which('ffmpeg') is not None and shutil.which('ffprobe') is not None
needs_ffmpeg = pytest.mark.skipif(not HAS_FFMPEG, reason='ffmpeg/ffprobe not on PATH '
                                                         '(apt-get install ffmpeg)')


def body_mask(image):
    """Pixels of the saturated body colours (not background, grid, shadow, head or hands)."""
    a = np.asarray(image).astype(int)
    return (a.max(axis=-1) - a.min(axis=-1)) > 40


def warm_mask(image):
    """Warm pixels (head, hands, joints); the background is neutral to bluish."""
    a = np.asarray(image).astype(int)
    return a[..., 0] - a[..., 2] > 12


def pixel(renderer, point):
    """Pixel position of a point of the character (the renderer's world offset added)."""
    uv, _ = renderer.camera.project(np.asarray(point, float) + renderer.offset)
    return uv


def raised_left_arm(n_frames, rest_frames=1):
    """Rest, then the left arm raised straight forward (shoulder pitch -90 degrees)."""
    seq = skeleton.rest_sequence(n_frames)
    shoulder = seq.body[0, frames.BODY['left_shoulder']]
    c, s = 0.0, -1.0                                    # Ry(-90 deg): down -> forward
    turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    for name in ('left_elbow', 'left_wrist'):
        i = frames.BODY[name]
        seq.body[rest_frames:, i] = (seq.body[0, i] - shoulder) @ turn.T + shoulder
    seq.hands[rest_frames:, 0] = (seq.hands[0, 0] - shoulder) @ turn.T + shoulder
    return seq


def test_rest_still_puts_the_character_in_the_middle(tmp_path):
    seq = skeleton.rest_sequence(2)
    path = tmp_path / 'rest.png'
    image = video.render_still(seq, 0.0, str(path), size=SMALL)
    assert Image.open(path).size == SMALL and np.array_equal(np.asarray(Image.open(path)),
                                                             np.asarray(image))
    mask = body_mask(image)
    ys, xs = np.nonzero(mask)
    assert 0.02 < mask.mean() < 0.3
    assert 0.4 < xs.mean() / SMALL[0] < 0.6 and 0.25 < ys.mean() / SMALL[1] < 0.65
    assert xs.min() > 0 and ys.min() > 0 and xs.max() < SMALL[0] - 1 and ys.max() < SMALL[1] - 1
    # seen from the front-left, still balanced about the neck within tolerance
    renderer = scene.Renderer(seq, size=SMALL)
    axis = pixel(renderer, seq.body[0, frames.BODY['neck']])[0]
    left, right = np.count_nonzero(xs < axis), np.count_nonzero(xs >= axis)
    assert 0.75 < left / right < 1.33
    # the head: warm pixels above the neck, around its column
    neck_row = pixel(renderer, seq.body[0, frames.BODY['neck']])[1]
    wy, wx = np.nonzero(warm_mask(image)[:int(neck_row)])
    assert len(wy) > 300 and abs(wx.mean() - axis) < 0.05 * SMALL[0]


def test_frontal_rest_pose_is_mirror_symmetric():
    seq = skeleton.rest_sequence(1)
    renderer = scene.Renderer(seq, size=SMALL, azimuth_deg=0.0)
    mask = body_mask(renderer.frame(0))
    axis = pixel(renderer, seq.body[0, frames.BODY['neck']])[0]
    ys, xs = np.nonzero(mask)
    mirrored = np.zeros_like(mask)
    xm = np.round(2.0 * axis - xs).astype(int)
    ok = (xm >= 0) & (xm < SMALL[0])
    mirrored[ys[ok], xm[ok]] = True
    assert np.count_nonzero(mask & mirrored) / np.count_nonzero(mask | mirrored) > 0.9


def face_change(weights, size=SMALL, head_rotation=(0.0, 0.0, 0.0)):
    """Pixels that change when the face weights are set; and the head centre and radius (px)."""
    seq = skeleton.rest_sequence(2)
    seq.head_rotation[:] = head_rotation
    for name, value in weights.items():
        seq.face[1, frames.FACE[name]] = value
    renderer = scene.Renderer(seq, size=size)
    before, after = (np.asarray(renderer.frame(k)).astype(int) for k in (0, 2))
    changed = np.abs(after - before).sum(axis=-1) > 30
    center = pixel(renderer, seq.body[0, frames.BODY['head_center']])
    radius = renderer.camera.focal * drawing.HEAD_RADII[2] / renderer.camera.to_camera(
        seq.body[0, frames.BODY['head_center']] + renderer.offset)[2]
    return changed, before, after, center, radius


def test_jaw_open_darkens_the_mouth_below_the_head_centre():
    changed, before, after, center, radius = face_change({'jawOpen': 1.0})
    ys, xs = np.nonzero(changed)
    assert len(ys) > 20
    assert np.all(np.hypot(xs - center[0], ys - center[1]) < radius)
    assert ys.min() > center[1]                         # all of it below the head centre
    assert after[changed].mean() < before[changed].mean() - 30


def test_blinks_close_the_eye_of_their_side_above_the_mouth():
    left, *_, center, radius = face_change({'eyeBlinkLeft': 1.0})
    right, *_ = face_change({'eyeBlinkRight': 1.0})
    jaw, *_ = face_change({'jawOpen': 1.0})
    for changed in (left, right):
        ys, xs = np.nonzero(changed)
        assert len(ys) > 5 and np.all(np.hypot(xs - center[0], ys - center[1]) < radius)
        assert ys.mean() < np.nonzero(jaw)[0].mean()
    # the character's left eye is on the image's right (it faces the camera)
    assert np.nonzero(left)[1].mean() > np.nonzero(right)[1].mean()
    assert not np.any(left & right)


def test_brows_and_smile_move_face_pixels():
    brows, *_ = face_change({'browInnerUp': 1.0, 'browOuterUpLeft': 1.0})
    smile, *_ = face_change({'mouthSmileLeft': 1.0, 'mouthSmileRight': 1.0})
    jaw, *_ = face_change({'jawOpen': 1.0})
    assert np.count_nonzero(brows) > 5 and np.count_nonzero(smile) > 5
    assert np.nonzero(brows)[0].mean() < np.nonzero(jaw)[0].mean()


def test_turned_away_head_hides_the_face():
    changed, *_ = face_change({'jawOpen': 1.0, 'eyeBlinkLeft': 1.0},
                              head_rotation=(0.0, 0.0, math.pi))
    assert not np.any(changed)


def test_resample_doubles_15_fps_by_interpolation():
    seq = raised_left_arm(5, rest_frames=2)
    out = scene.resample(seq, 30)
    assert len(out) == 10 and out.fps == 30
    np.testing.assert_allclose(out.body[::2], seq.body, atol=1e-6)
    np.testing.assert_allclose(out.body[3], 0.5 * (seq.body[1] + seq.body[2]), atol=1e-6)
    assert len(scene.resample(seq.frames_between(0, 1), 30)) == 2


def test_robot_follows_the_arm_within_its_velocity_limit():
    jm = resolve_robot('social_robot')
    seq = raised_left_arm(45)
    commands = robot_commands(jm, seq, fps=30)
    names = list(jm.joints)
    pitch = commands[:, names.index('left_shoulder_pitch')]
    spec = jm.joints['left_shoulder_pitch']
    assert abs(pitch[0] - pitch[1]) <= spec.max_velocity / 30 + 1e-9     # no jump
    assert np.all(np.abs(np.diff(commands, axis=0)) <= np.array(
        [s.max_velocity for s in jm.joints.values()]) / 30 + 1e-9)
    assert pitch[-1] < pitch[0] - 1.2                    # negative pitch raises forward
    np.testing.assert_allclose(commands[0, names.index('right_shoulder_pitch')],
                               commands[-1, names.index('right_shoulder_pitch')], atol=1e-6)


def test_robot_renders_beside_the_character(tmp_path):
    seq = raised_left_arm(45)
    image = video.render_still(seq, 0.0, str(tmp_path / 'a.png'), size=SMALL,
                               robot='urdf/social_robot.urdf')
    later = video.render_still(seq, 1.4, str(tmp_path / 'b.png'), size=SMALL,
                               robot='urdf/social_robot.urdf')
    a = np.asarray(image).astype(int)
    ys, xs = np.nonzero(body_mask(image))
    dark = a.max(axis=-1) < 60                          # the robot's black stand
    assert xs.mean() < 0.5 * SMALL[0] < np.nonzero(dark)[1].mean()
    changed = np.abs(np.asarray(later).astype(int) - a).sum(axis=-1) > 30
    assert np.count_nonzero(changed[:, :SMALL[0] // 2]) > 50   # the character's arm
    assert np.count_nonzero(changed[:, SMALL[0] // 2:]) > 50   # and the robot's


def test_robot_faces_point_outwards_and_only_front_faces_are_drawn():
    from gesture_node.render.robot import Shape
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pose[:3, 3] = (0.1, 0.2, 0.3)
    camera = drawing.Camera((3.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    for shape in (Shape('box', pose, (0.1, 0.2, 0.3), (0.5, 0.5, 0.5)),
                  Shape('cylinder', pose, (0.05, 0.4), (0.5, 0.5, 0.5))):
        faces, normals = shape.facets()
        centers = np.array([f.mean(axis=0) for f in faces])
        assert np.all(np.einsum('ij,ij->i', normals, centers - pose[:3, 3]) > 0)
        (solid,) = scene._robot_solids(camera, [shape])
        drawn = solid[1]
        assert 0 < len(drawn) < len(faces)
        for _, points, _, _ in drawn:
            i = int(np.argmin(np.linalg.norm(centers - points.mean(axis=0), axis=1)))
            assert np.dot(normals[i], camera.position - centers[i]) > 0


URDF_WITHOUT_VISUALS = """<?xml version="1.0"?>
<robot name="sticks">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0.15 0.45"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="1.0" velocity="3.0" effort="1.0"/>
  </joint>
  <joint name="elbow" type="fixed">
    <parent link="upper"/><child link="lower"/><origin xyz="0 0 -0.5"/>
  </joint>
</robot>
"""


def test_urdf_without_geometry_is_drawn_as_capsules(tmp_path):
    (tmp_path / 'sticks.urdf').write_text(URDF_WITHOUT_VISUALS)
    (tmp_path / 'sticks.yaml').write_text(
        'robot: sticks.urdf\nrate_hz: 50\njoints:\n  shoulder:\n    feature: '
        'left_shoulder_pitch\n    max_acceleration: 10.0\n')
    seq = raised_left_arm(45)
    jm = resolve_robot(str(tmp_path / 'sticks.urdf'), str(tmp_path / 'sticks.yaml'))
    renderer = scene.Renderer(seq, size=SMALL, joint_map=jm)
    shapes = renderer.robot.shapes(0)
    assert {s.kind for s in shapes} == {'capsule'} and len(shapes) == 2
    rest, raised = (np.asarray(renderer.frame(k)).astype(int) for k in (0, len(renderer) - 1))
    grey = (np.abs(rest - 158).max(axis=-1) < 40) & ((rest.max(-1) - rest.min(-1)) < 20)
    assert np.count_nonzero(grey[:, SMALL[0] // 2:]) > 100
    moved = np.abs(raised - rest).sum(axis=-1) > 30
    assert np.count_nonzero(moved[:, SMALL[0] // 2:]) > 50


def test_a_urdf_without_a_bundled_joint_map_needs_one(tmp_path):
    (tmp_path / 'sticks.urdf').write_text(URDF_WITHOUT_VISUALS)
    with pytest.raises(GestureError, match='--joint-map'):
        resolve_robot(str(tmp_path / 'sticks.urdf'))
    with pytest.raises(GestureError, match='not found'):
        resolve_robot(str(tmp_path / 'missing.urdf'))
    with pytest.raises(GestureError, match='drives'):
        resolve_robot('urdf/social_robot.urdf', 'config/robots/small_servo_robot.yaml')


def parse(argv):
    parser = argparse.ArgumentParser()
    video.add_arguments(parser)
    return parser.parse_args(argv)


def ffprobe(path):
    out = subprocess.run(['ffprobe', '-v', 'error', '-count_frames', '-show_streams',
                          '-show_format', '-of', 'json', str(path)], capture_output=True,
                         text=True, check=True, timeout=60).stdout
    return json.loads(out)


@needs_ffmpeg
def test_video_has_30_fps_frames_and_the_npz_audio(tmp_path):
    seq = raised_left_arm(15)                          # 1 s at 15 fps
    rate = 16000
    t = np.arange(rate) / rate
    seq.save(str(tmp_path / 'seq.npz'), audio=(0.3 * np.sin(2 * np.pi * 220 * t)).astype(
        np.float32), sample_rate=np.int32(rate))
    out = tmp_path / 'out' / 'clip.mp4'
    video.main(parse([str(tmp_path / 'seq.npz'), '-o', str(out), '--size', '320x180']))
    info = ffprobe(out)
    picture = [s for s in info['streams'] if s['codec_type'] == 'video']
    sound = [s for s in info['streams'] if s['codec_type'] == 'audio']
    assert len(picture) == 1 and len(sound) == 1
    v = picture[0]
    assert (v['codec_name'], v['width'], v['height']) == ('h264', 320, 180)
    assert v['pix_fmt'] == 'yuv420p'
    assert v['r_frame_rate'] == '30/1' and int(v['nb_read_frames']) == 30
    assert abs(float(v['duration']) - 1.0) < 0.05
    assert sound[0]['codec_name'] == 'aac' and abs(float(sound[0]['duration']) - 1.0) < 0.05
    assert not list(out.parent.glob('.*partial'))


@needs_ffmpeg
def test_audio_file_close_in_length_is_padded_with_a_warning(tmp_path, capsys):
    from gesture_node.audio.io import write_wav
    skeleton.rest_sequence(15).save(str(tmp_path / 'seq.npz'))
    write_wav(str(tmp_path / 'speech.wav'), np.zeros(int(0.7 * 16000)), 16000)
    out = tmp_path / 'clip.mp4'
    video.main(parse([str(tmp_path / 'seq.npz'), '--audio', str(tmp_path / 'speech.wav'),
                      '--robot', 'social_robot', '-o', str(out), '--size', '320x180']))
    assert 'padded' in capsys.readouterr().err
    info = ffprobe(out)
    sound = [s for s in info['streams'] if s['codec_type'] == 'audio']
    assert len(sound) == 1 and abs(float(sound[0]['duration']) - 1.0) < 0.05
    assert int([s for s in info['streams'] if s['codec_type'] == 'video'][0][
        'nb_read_frames']) == 30


def test_match_audio_pads_trims_and_refuses(capsys):
    rate = 1000
    assert len(video.match_audio(np.ones(1200), rate, 1.0, 'x')) == 1000
    assert 'trimmed' in capsys.readouterr().err
    padded = video.match_audio(np.ones(700), rate, 1.0, 'x')
    assert len(padded) == 1000 and padded[699] == 1.0 and padded[700] == 0.0
    video.match_audio(np.ones(990), rate, 1.0, 'x')
    assert capsys.readouterr().err.count('warning') == 1        # only the 0.3 s one
    with pytest.raises(GestureError, match='shorter than the motion'):
        video.match_audio(np.ones(400), rate, 1.0, 'speech.wav')


def test_bad_input_is_one_clear_error(tmp_path, monkeypatch):
    skeleton.rest_sequence(15).save(str(tmp_path / 'seq.npz'))
    seq = str(tmp_path / 'seq.npz')
    (tmp_path / 'junk.npz').write_bytes(b'not a zip file')
    write = str(tmp_path / 'x.mp4')
    cases = [
        ([str(tmp_path / 'missing.npz'), '-o', write], 'no such file'),
        ([str(tmp_path / 'junk.npz'), '-o', write], 'not a readable'),
        ([seq, '-o', write, '--robot', str(tmp_path / 'nope.urdf')], 'URDF not found'),
        ([seq, '-o', write, '--size', '1281x720'], 'even numbers'),
        ([seq, '-o', str(tmp_path / 'x.avi')], '.mp4'),
        ([seq, '-o', write, '--audio', str(tmp_path / 'missing.wav')], 'no such file'),
        ([seq, '-o', str(tmp_path / 'x.png'), '--time', '5'], 'outside the clip'),
    ]
    for argv, message in cases:
        with pytest.raises(GestureError, match=message):
            video.main(parse(argv))
    monkeypatch.setenv('PATH', str(tmp_path))          # no ffmpeg on this PATH
    with pytest.raises(GestureError, match='ffmpeg not found'):
        video.main(parse([seq, '-o', write]))
    assert not (tmp_path / 'x.mp4').exists()


def test_png_output_is_a_still(tmp_path):
    skeleton.rest_sequence(15).save(str(tmp_path / 'seq.npz'))
    video.main(parse([str(tmp_path / 'seq.npz'), '-o', str(tmp_path / 'still.png'),
                      '--time', '0.5', '--size', '320x180']))
    assert Image.open(tmp_path / 'still.png').size == (320, 180)
