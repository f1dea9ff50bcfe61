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


"""The frame layout module: names, index maps, the .npz format and its validation."""

import numpy as np
import pytest

from gesture_node import frames, skeleton
from gesture_node.data import clips
from gesture_node.errors import GestureError


def test_layout():
    assert len(frames.BODY_JOINTS) == 13 and frames.BODY['pelvis'] == 4
    assert frames.HAND_JOINTS[0] == 'wrist' and frames.HAND['pinky_tip'] == 20
    assert len(frames.FACE_BLENDSHAPES) == 52 and len(set(frames.FACE_BLENDSHAPES)) == 52
    assert {'jawOpen', 'eyeBlinkLeft', 'eyeBlinkRight', 'browInnerUp'} <= set(frames.FACE)
    assert frames.FRAME_DIM == 52 + 42 + 126
    assert len(frames.HAND_BONES) == 20
    children = [b for _, b in frames.HAND_BONES]
    assert sorted(children) == sorted(frames.HAND_JOINTS[1:])


def test_decoder_vectors_round_trip():
    rng = np.random.default_rng(0)
    seq = frames.GestureSequence(body=rng.normal(size=(7, 13, 3)),
                                 head_rotation=rng.normal(size=(7, 3)),
                                 hands=rng.normal(size=(7, 2, 21, 3)),
                                 face=rng.uniform(size=(7, 52)))
    face, body, hands = seq.decoder_vectors()
    assert face.shape == (7, 52) and body.shape == (7, 42) and hands.shape == (7, 126)
    back = frames.GestureSequence.from_decoder_vectors(face, body, hands)
    for part in frames.SHAPES:
        np.testing.assert_array_equal(getattr(back, part), getattr(seq, part))
    assert len(seq.frames_between(2, 5)) == 3


def test_save_load(tmp_path):
    seq = skeleton.rest_sequence(10)
    path = tmp_path / 'seq.npz'
    seq.save(str(path), audio=np.zeros(100, np.float32))
    loaded, extra = frames.load_npz(str(path))
    assert len(loaded) == 10 and loaded.fps == 15
    assert loaded.body.dtype == np.float32
    assert 'audio' in extra and 'body_joints' not in extra
    with np.load(path) as z:
        assert list(z['face_blendshapes']) == list(frames.FACE_BLENDSHAPES)


@pytest.mark.parametrize('change, message', [
    (lambda d: d.update(body=np.zeros((5, 12, 3), np.float32)), 'body has shape'),
    (lambda d: d.update(face=np.full((5, 52), 2.0, np.float32)), 'outside'),
    (lambda d: d['hands'].__setitem__((3, 0, 0, 0), np.nan), 'frame 3'),
    (lambda d: d.update(head_rotation=np.zeros((4, 3), np.float32)), 'different frame counts'),
    (lambda d: d.update(body=np.zeros((5, 13, 3), np.int32)), 'dtype'),
    (lambda d: d.pop('face'), 'missing'),
    (lambda d: d.update(body_joints=np.array(['a'] * 13)), 'layout'),
])
def test_bad_sequences_are_refused(tmp_path, change, message):
    seq = skeleton.rest_sequence(5)
    data = {**{k: v.copy() for k, v in seq.arrays().items()}, 'fps': np.float32(15),
            'body_joints': np.array(frames.BODY_JOINTS)}
    change(data)
    path = tmp_path / 'bad.npz'
    np.savez(path, **data)
    with pytest.raises(GestureError, match=message):
        frames.load_npz(str(path))


def test_unreadable_files(tmp_path):
    with pytest.raises(GestureError, match='no such file'):
        frames.load_npz(str(tmp_path / 'missing.npz'))
    junk = tmp_path / 'junk.npz'
    junk.write_bytes(b'not a zip file')
    with pytest.raises(GestureError, match='not a readable'):
        frames.load_npz(str(junk))


def test_clip_round_trip_and_validation(tmp_path):
    seq = skeleton.rest_sequence(30)
    clip = clips.Clip(seq, np.zeros(32000), 16000, meta={'subject': 's', 'licence': 'x'})
    clips.save_clip(str(tmp_path / 'c.npz'), clip)
    back = clips.load_clip(str(tmp_path / 'c.npz'))
    assert back.meta['subject'] == 's' and back.duration == 2.0
    assert back.confidence['confidence_hands'].shape == (30, 2)
    with pytest.raises(GestureError, match='confidence_body'):
        clips.Clip(seq, np.zeros(10), 16000, confidence={'confidence_body': np.ones((29, 13))})
    with pytest.raises(GestureError, match='NaN'):
        clips.Clip(seq, np.full(10, np.nan), 16000)
    with pytest.raises(GestureError, match='no such dataset folder'):
        clips.clip_paths(str(tmp_path / 'missing'))
    (tmp_path / 'empty').mkdir()
    with pytest.raises(GestureError, match='no .npz clips'):
        clips.clip_paths(str(tmp_path / 'empty'))


def test_rest_pose_is_plausible():
    body = skeleton.rest_body()
    assert np.allclose(body[frames.BODY['pelvis']], 0)
    shoulders = body[frames.BODY['left_shoulder']] - body[frames.BODY['right_shoulder']]
    assert 0.3 < np.linalg.norm(shoulders) < 0.45 and shoulders[1] > 0  # y is left
    assert body[frames.BODY['head_top'], 2] > body[frames.BODY['neck'], 2] > 0  # z is up
    hands = skeleton.rest_hands()
    np.testing.assert_allclose(hands[0, 0], body[frames.BODY['left_wrist']])
    assert np.all(hands[:, 1:, 2] < hands[:, :1, 2])  # fingers hang below the wrists
