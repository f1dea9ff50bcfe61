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

"""Tests of the SMPL-X skeleton / forward kinematics and the BEAT2 importer."""

import argparse
import json

import numpy as np
import pytest
import soundfile

from conftest import shared_file
from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import features
from gesture_node.data import clips
from gesture_node.data import dataset
from gesture_node.data.importers import beat2
from gesture_node.data.importers import smplx_skeleton as sk
from gesture_node.errors import GestureError

B = frames.BODY


def smplx_to_rep(v):
    """(x left, y up, z forward) -> (x forward, y left, z up), written out by hand."""
    v = np.asarray(v, float)
    return np.stack([v[..., 2], v[..., 0], v[..., 1]], axis=-1)


def chain(*names):
    """Sum of the rest offsets along a chain of SMPL-X joints (SMPL-X axes)."""
    return sum(sk.REST_OFFSETS[sk.JOINT[n]] for n in names)


def zero_pose(t=1):
    return np.zeros((t, sk.N_JOINTS, 3))


def mirror_name(name):
    side, _, rest = name.partition('_')
    return {'left': 'right_', 'right': 'left_'}.get(side, side + _) + rest if rest else name


def test_kinematic_tree_is_ordered_and_symmetric():
    assert len(sk.JOINT_NAMES) == 55 and sk.JOINT_NAMES[25] == 'left_index1'
    assert sk.JOINT_NAMES[37] == 'left_thumb1' and sk.JOINT_NAMES[40] == 'right_index1'
    assert all(sk.PARENTS[j] < j for j in range(1, sk.N_JOINTS))
    for j, name in enumerate(sk.JOINT_NAMES):
        if name.startswith('left_'):
            r = sk.REST_OFFSETS[sk.JOINT['right_' + name[5:]]]
            np.testing.assert_array_equal(sk.REST_OFFSETS[j], r * [-1, 1, 1])
    assert np.linalg.det(sk.SMPLX_TO_REP) == pytest.approx(1.0)


def test_zero_pose_is_the_canonical_rest():
    rot, pos = sk.forward_kinematics(zero_pose())
    np.testing.assert_allclose(rot, np.broadcast_to(np.eye(3), rot.shape))
    seq = beat2.pose_to_sequence(zero_pose(3), canonical_lengths=False)
    body = seq.body[0]
    wrist = chain('spine1', 'spine2', 'spine3', 'left_collar', 'left_shoulder', 'left_elbow',
                  'left_wrist')
    np.testing.assert_allclose(body[B['left_wrist']], smplx_to_rep(wrist), atol=1e-6)
    np.testing.assert_allclose(body[B['neck']], smplx_to_rep(chain('spine1', 'spine2', 'spine3',
                                                                   'neck')), atol=1e-6)
    head = chain('spine1', 'spine2', 'spine3', 'neck', 'head')
    np.testing.assert_allclose(body[B['head_top']], smplx_to_rep(head + [0, 0.15, 0]), atol=1e-6)
    assert body[B['left_wrist'], 1] > 0.6 and body[B['right_wrist'], 1] < -0.6   # T-pose, y left
    np.testing.assert_allclose(body[B['pelvis']], 0.0)
    mirrored = body[[B[mirror_name(n)] for n in frames.BODY_JOINTS]] * [1, -1, 1]
    np.testing.assert_allclose(body, mirrored, atol=1e-6)
    np.testing.assert_allclose(seq.head_rotation, 0.0, atol=1e-9)
    assert seq.face.max() == 0.0
    np.testing.assert_allclose(seq.hands[0, :, 0], body[[B['left_wrist'], B['right_wrist']]])
    tip = seq.hands[0, 0, frames.HAND['index_tip']] - seq.hands[0, 0, frames.HAND['index_dip']]
    np.testing.assert_allclose(tip, smplx_to_rep(sk.REST_OFFSETS[sk.JOINT['left_index3']]),
                               atol=1e-6)


def test_elbow_bent_90_degrees_points_the_forearm_forward():
    pose = zero_pose()
    pose[0, sk.JOINT['left_elbow']] = (0.0, -np.pi / 2, 0.0)    # about SMPL-X up (y)
    pose[0, sk.JOINT['right_elbow']] = (0.0, np.pi / 2, 0.0)
    rest = beat2.pose_to_sequence(zero_pose(), canonical_lengths=False)
    seq = beat2.pose_to_sequence(pose, canonical_lengths=False)
    x, y, z = sk.REST_OFFSETS[sk.JOINT['left_wrist']]
    for side, sign in (('left', 1), ('right', -1)):
        forearm = seq.body[0, B[f'{side}_wrist']] - seq.body[0, B[f'{side}_elbow']]
        np.testing.assert_allclose(forearm, (x, -sign * z, y), atol=1e-6)   # REP: forward
        upper = seq.body[0, B[f'{side}_elbow']] - seq.body[0, B[f'{side}_shoulder']]
        cos = forearm @ upper / np.linalg.norm(forearm) / np.linalg.norm(upper)
        assert abs(np.degrees(np.arccos(cos)) - 90.0) < 12.0
        np.testing.assert_allclose(seq.body[0, B[f'{side}_elbow']],
                                   rest.body[0, B[f'{side}_elbow']], atol=1e-6)
        h = frames.HAND_SIDES.index(side)
        np.testing.assert_allclose(np.linalg.norm(seq.hands[0, h] - seq.hands[0, h, :1], axis=-1),
                                   np.linalg.norm(rest.hands[0, h] - rest.hands[0, h, :1],
                                                  axis=-1), atol=1e-6)   # the hand is rigid


def test_fingertip_extends_the_distal_segment():
    pose = zero_pose()
    pose[0, sk.JOINT['left_index3']] = (0.0, 0.0, -np.pi / 2)   # curl the last phalanx 90 deg
    hands = beat2.pose_to_sequence(pose, canonical_lengths=False).hands[0, 0]
    x, y, z = sk.REST_OFFSETS[sk.JOINT['left_index3']]
    tip = hands[frames.HAND['index_tip']] - hands[frames.HAND['index_dip']]
    np.testing.assert_allclose(tip, smplx_to_rep((y, -x, z)), atol=1e-6)   # points down
    rest = beat2.pose_to_sequence(zero_pose(), canonical_lengths=False).hands[0, 0]
    np.testing.assert_allclose(hands[:frames.HAND['index_tip']],
                               rest[:frames.HAND['index_tip']], atol=1e-6)


def test_bone_lengths_are_exact_for_any_pose():
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.6, (40, sk.N_JOINTS, 3))
    rot, pos = sk.forward_kinematics(pose)
    bones = np.linalg.norm(pos[:, 1:] - pos[:, sk.PARENTS[1:]], axis=-1)
    offsets = np.linalg.norm(sk.REST_OFFSETS[1:], axis=-1)
    np.testing.assert_allclose(bones, np.broadcast_to(offsets, bones.shape), atol=1e-12)
    seq = beat2.pose_to_sequence(pose)
    np.testing.assert_allclose(skeleton.bone_lengths(seq.body),
                               np.broadcast_to(skeleton.REST_BONE_LENGTHS, (40, 12)), atol=1e-5)


def test_global_yaw_removed_and_head_rotation_relative_to_torso():
    pose = zero_pose(4)
    pose[:, 0] = (0.0, np.radians(70), 0.0)                 # the whole body turned 70 deg
    pose[:, sk.JOINT['neck']] = (0.0, np.radians(20), 0.0)  # head turned 20 deg to the left
    seq = beat2.pose_to_sequence(pose, canonical_lengths=False)
    across = seq.body[:, B['left_shoulder']] - seq.body[:, B['right_shoulder']]
    np.testing.assert_allclose(across[:, :2] / np.linalg.norm(across[:, :2], axis=1)[:, None],
                               np.broadcast_to([0.0, 1.0], (4, 2)), atol=1e-6)  # faces +x
    np.testing.assert_allclose(seq.head_rotation, np.broadcast_to([0, 0, np.radians(20)],
                                                                  (4, 3)), atol=1e-6)
    pose[:, sk.JOINT['spine3']] = (np.radians(15), 0.0, 0.0)    # lean forward: not head motion
    lean = beat2.pose_to_sequence(pose, canonical_lengths=False)
    np.testing.assert_allclose(lean.head_rotation, seq.head_rotation, atol=1e-6)
    assert lean.body[0, B['neck'], 0] > seq.body[0, B['neck'], 0] + 0.02


def test_jaw_open_from_jaw_pitch():
    pose = zero_pose(4)
    pose[:, sk.JOINT['jaw'], 0] = (-0.1, 0.0, beat2.JAW_OPEN_MAX / 2, 1.0)
    pose[:, sk.JOINT['head'], 1] = 0.3                       # turning the head changes nothing
    seq = beat2.pose_to_sequence(pose)
    np.testing.assert_allclose(seq.face[:, frames.FACE['jawOpen']], (0.0, 0.0, 0.5, 1.0),
                               atol=1e-6)
    assert np.count_nonzero(seq.face) == 2


def test_resample_pose_keeps_linear_motion_and_halves_the_rate():
    t = 11
    pose = zero_pose(t)
    pose[:, sk.JOINT['left_elbow'], 1] = np.linspace(0.0, 1.0, t)
    pose[:, sk.JOINT['head'], 0] = 0.2
    out = beat2.resample_pose(pose, 2)
    assert out.shape == (6, sk.N_JOINTS, 3)
    elbow = sk.JOINT['left_elbow']
    np.testing.assert_allclose(out[1:-1, elbow, 1], pose[2:-2:2, elbow, 1], atol=1e-9)
    np.testing.assert_allclose(out[:, sk.JOINT['head'], 0], 0.2, atol=1e-12)
    flip = zero_pose(3)
    flip[:, 0] = [(0, np.pi - 0.01, 0), (0, -np.pi + 0.01, 0), (0, np.pi - 0.01, 0)]
    assert abs(beat2.resample_pose(flip, 2)[0, 0, 1]) > 3.0   # quaternion sign handled


def write_take(folder, t=60, fps=30, seconds=None, **extra):
    """Write a small BEAT2-like npz + wav into ``folder``; return the npz path."""
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.2, (t, 165)).astype(np.float32)
    path = folder / '2_test_0_1_1.npz'
    np.savez(path, poses=poses, mocap_frame_rate=np.int32(fps), trans=np.zeros((t, 3)),
             **extra)
    n = int((seconds if seconds is not None else t / fps) * 16000)
    soundfile.write(str(path.with_suffix('.wav')), 0.1 * rng.standard_normal(n), 16000)
    return path


def test_bad_takes(tmp_path):
    ok = write_take(tmp_path)
    assert len(beat2.import_beat2(str(ok), out_dir=str(tmp_path / 'out'), split_last=0)) == 1
    np.savez(tmp_path / 'no_poses.npz', trans=np.zeros((5, 3)))
    with pytest.raises(GestureError, match='no "poses" array'):
        beat2.read_take(str(tmp_path / 'no_poses.npz'))
    np.savez(tmp_path / 'shape.npz', poses=np.zeros((5, 72)))
    with pytest.raises(GestureError, match=r'shape \(5, 72\), expected \(T, 165\)'):
        beat2.read_take(str(tmp_path / 'shape.npz'))
    np.savez(tmp_path / 'nan.npz', poses=np.full((5, 165), np.nan))
    with pytest.raises(GestureError, match='NaN'):
        beat2.read_take(str(tmp_path / 'nan.npz'))
    np.savez(tmp_path / 'rate.npz', poses=np.zeros((5, 165)), mocap_frame_rate=25)
    with pytest.raises(GestureError, match='not a multiple of 15'):
        beat2.read_take(str(tmp_path / 'rate.npz'))
    (tmp_path / 'text.npz').write_text('hello')
    with pytest.raises(GestureError, match='not a readable BEAT2'):
        beat2.read_take(str(tmp_path / 'text.npz'))
    with pytest.raises(GestureError, match='no such file'):
        beat2.read_take(str(tmp_path / 'missing.npz'))
    (tmp_path / 'x').mkdir()
    long_audio = write_take(tmp_path / 'x', seconds=5.0)
    with pytest.raises(GestureError, match='motion is 2.00 s but .* is 5.00 s'):
        beat2.import_beat2(str(long_audio), out_dir=str(tmp_path / 'out2'))
    with pytest.raises(GestureError, match='split_last'):
        beat2.import_beat2(str(ok), out_dir=str(tmp_path / 'out3'), split_last=1.0)


@pytest.fixture(scope='module')
def beat2_take(tmp_path_factory):
    """Import the shared BEAT2 take, last 20 % held out; also return its SMPL-X-length FK."""
    npz = shared_file('beat2/2_scott_0_1_1.npz')
    out = str(tmp_path_factory.mktemp('beat2'))
    paths = beat2.import_beat2(str(npz), out_dir=out, split_last=0.2)
    pose, fps = beat2.read_take(str(npz))
    raw = beat2.pose_to_sequence(beat2.resample_pose(pose, 2), canonical_lengths=False)
    return out, paths, raw


def test_beat2_take_is_split_and_labelled(beat2_take):
    out, paths, raw = beat2_take
    assert paths == [f'{out}/train/2_scott_0_1_1.npz', f'{out}/heldout/2_scott_0_1_1.npz']
    train, held = (clips.load_clip(p) for p in paths)
    assert len(raw) == 953 and len(train.sequence) == 762 and len(held.sequence) == 191
    for clip in (train, held):
        assert clip.meta['licence'] == beat2.LICENCE and clip.meta['subject'] == 'scott'
        assert clip.sample_rate == 16000
        assert abs(features.num_frames(clip.audio.size) - len(clip.sequence)) <= 1
        assert clip.confidence['confidence_face'].max() == 0.0
        assert clip.confidence['confidence_body'].min() == 1.0
    assert held.meta['segment'] == 'heldout' and 'frames 762-953' in held.meta['source']
    with open(f'{out}/heldout/dataset.json') as f:
        assert json.load(f)['licence'] == beat2.LICENCE
    ds = dataset.WindowDataset(f'{out}/train', stride=1)
    assert len(ds) == 762 - 63


def test_beat2_skeleton_is_rigid_and_plausible(beat2_take):
    out, paths, raw = beat2_take
    seq = clips.load_clip(paths[0]).sequence
    lengths = skeleton.bone_lengths(seq.body)
    np.testing.assert_allclose(lengths, np.broadcast_to(skeleton.REST_BONE_LENGTHS,
                                                        lengths.shape), atol=1e-5)
    b = raw.body
    shoulders = np.linalg.norm(b[:, B['left_shoulder']] - b[:, B['right_shoulder']], axis=1)
    upper = np.linalg.norm(b[:, B['left_elbow']] - b[:, B['left_shoulder']], axis=1)
    fore = np.linalg.norm(b[:, B['left_wrist']] - b[:, B['left_elbow']], axis=1)
    assert 0.28 < shoulders.mean() < 0.42 and shoulders.std() < 0.03
    assert 0.25 < upper.mean() < 0.32 and upper.std() < 1e-6     # FK: exactly rigid
    assert 0.22 < fore.mean() < 0.30 and fore.std() < 1e-6
    across = b[:, B['left_shoulder']] - b[:, B['right_shoulder']]
    assert across.mean(0)[1] > 0.9 * np.linalg.norm(across.mean(0))   # faces +x on average
    assert np.all(b[:, B['head_top'], 2] > b[:, B['neck'], 2])         # upright
    for h, side in enumerate(frames.HAND_SIDES):
        np.testing.assert_array_equal(seq.hands[:, h, 0], seq.body[:, B[f'{side}_wrist']])
        reach = np.linalg.norm(seq.hands[:, h] - seq.hands[:, h, :1], axis=-1)
        assert reach.max() < 0.21 and reach[:, 1:].min() > 0.02       # fingers near the wrist


def test_beat2_jaw_follows_loudness_at_lag_zero(beat2_take):
    out, paths, raw = beat2_take
    jaw = raw.face[:, frames.FACE['jawOpen']]
    train = clips.load_clip(paths[0])
    held = clips.load_clip(paths[1])
    speech = np.concatenate([train.audio, held.audio]).astype(np.float64)
    centres = features.frame_centres(len(jaw))
    half = 16000 // 30
    loud = np.array([np.sqrt(np.mean(speech[max(0, c - half):c + half] ** 2)) for c in centres])
    r = {lag: np.corrcoef(jaw[max(lag, 0):len(jaw) + min(lag, 0)],
                          loud[max(-lag, 0):len(jaw) + min(-lag, 0)])[0, 1]
         for lag in range(-5, 6)}
    assert r[0] > 0.25                       # measured: r = 0.31 at lag 0
    assert max(r, key=r.get) == 0


def test_cli_imports_a_whole_take(tmp_path, capsys):
    npz = shared_file('beat2/2_scott_0_1_1.npz')
    parser = argparse.ArgumentParser()
    beat2.add_arguments(parser)
    beat2.main(parser.parse_args([str(npz), '-o', str(tmp_path), '--split-last', '0',
                                  '--smplx-lengths']))
    assert '953 frames (63.53 s), whole take' in capsys.readouterr().err
    clip = clips.load_clip(str(tmp_path / '2_scott_0_1_1.npz'))
    assert 'canonical bone lengths' not in clip.meta['skeleton']
