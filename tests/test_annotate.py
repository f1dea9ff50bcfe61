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
``gesture annotate``: post-processing on constructed arrays, bad input, real video.

The post-processing units (axes, keypoints, confidences, gap interpolation, spans, resampling by
time, face geometry) run everywhere. The bad-input checks need ffmpeg. The real-video tests need
MediaPipe (``pip install --no-deps -r requirements-video.txt``) and ../shared/data; they cut
oliver_half.mp4 to 2 s and run two small batches (about 30 s on two busy cores). The timing
tests make a face-coloured picture whose mouth opens while a tone sounds, in containers whose
stream clocks differ (MPEG-TS, late video or audio stream, a timestamp stall), and check that
frame times, and the annotated jaw against the loudness, stay within a frame.
"""

import argparse
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import shared_file
from gesture_node import clips
from gesture_node import frames
from gesture_node import skeleton
from gesture_node.annotate import batch
from gesture_node.annotate import extract
from gesture_node.annotate import face_geometry
from gesture_node.annotate import postprocess as pp
from gesture_node.errors import GestureError

HAS_FFMPEG = shutil.which('ffmpeg') is not None and shutil.which('ffprobe') is not None
needs_ffmpeg = pytest.mark.skipif(not HAS_FFMPEG, reason='ffmpeg/ffprobe not on PATH')
FACE_MODEL = 'models/face_landmarker_v2_with_blendshapes.task'


# ---------------------------------------------------------------- axes, keypoints, confidence

def test_mediapipe_axes_become_rep103_for_a_person_facing_the_camera():
    """Image right = the person's left (+y), image down = -z, towards the camera = +x."""
    assert np.isclose(np.linalg.det(pp.MP_TO_REP), 1.0)
    np.testing.assert_allclose(pp.to_rep([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(pp.to_rep([0.0, 1.0, 0.0]), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(pp.to_rep([0.0, 0.0, -1.0]), [1.0, 0.0, 0.0])


def _world_landmarks():
    """Return MediaPipe world landmarks (33, 3) of the canonical rest pose, seen from the front."""
    rest = skeleton.rest_body().astype(np.float64)
    j = {name: rest[i] for name, i in frames.BODY.items()}
    p = np.zeros((extract.N_POSE, 3))
    rep = {
        'left_hip': j['left_hip'], 'right_hip': j['right_hip'],
        'left_shoulder': j['left_shoulder'], 'right_shoulder': j['right_shoulder'],
        'left_elbow': j['left_elbow'], 'right_elbow': j['right_elbow'],
        'left_wrist': j['left_wrist'], 'right_wrist': j['right_wrist'],
        'left_ear': j['head_center'] + (0.0, 0.075, 0.0),
        'right_ear': j['head_center'] + (0.0, -0.075, 0.0),
        'left_eye': j['head_center'] + (0.09, 0.03, 0.01),
        'right_eye': j['head_center'] + (0.09, -0.03, 0.01),
        'mouth_left': j['head_center'] + (0.09, 0.02, -0.06),
        'mouth_right': j['head_center'] + (0.09, -0.02, -0.06),
        'nose': j['head_center'] + (0.11, 0.0, -0.02),
    }
    for name, point in rep.items():
        p[pp.POSE[name]] = point @ pp.MP_TO_REP      # REP -> MediaPipe (inverse rotation)
    return p


def test_body_keypoints_from_world_landmarks():
    """Pelvis at the origin, mid-point joints, head_top above head_center by 0.75 ear spans."""
    body = pp.body_keypoints(_world_landmarks()[None] + 0.3)[0]    # any origin
    rest = skeleton.rest_body()
    b = frames.BODY
    np.testing.assert_allclose(body[b['pelvis']], 0.0, atol=1e-9)
    for name in ('left_shoulder', 'right_wrist', 'left_hip', 'right_elbow'):
        np.testing.assert_allclose(body[b[name]], rest[b[name]], atol=1e-6)
    np.testing.assert_allclose(body[b['neck']], 0.5 * (rest[b['left_shoulder']]
                                                       + rest[b['right_shoulder']]), atol=1e-6)
    np.testing.assert_allclose(body[b['spine']], 0.5 * body[b['neck']], atol=1e-9)
    top = body[b['head_top']] - body[b['head_center']]
    assert top[2] > 0.1 and abs(top[1]) < 1e-6
    assert np.linalg.norm(top) == pytest.approx(0.75 * 0.15)
    assert body[b['left_shoulder'], 1] > 0 > body[b['right_shoulder'], 1]


def test_body_confidence_needs_shoulders_and_at_least_inferred_hips():
    """No hips in the picture: the whole (pelvis-relative) body is unconfident."""
    v = np.ones((4, extract.N_POSE))
    v[1, [pp.POSE['left_hip'], pp.POSE['right_hip']]] = 0.02        # face close-up
    v[2, [pp.POSE['left_hip'], pp.POSE['right_hip']]] = 0.4         # hidden by a desk
    v[2, pp.POSE['right_wrist']] = 0.1
    v[3, pp.POSE['left_shoulder']] = 0.2
    anchored, conf = pp.body_confidence(v, np.array([True, True, True, True]))
    assert anchored.tolist() == [True, False, True, False]
    assert conf[0].min() == 1.0 and conf[1].max() == 0.0 and conf[3].max() == 0.0
    assert conf[2, frames.BODY['right_wrist']] == 0.0
    assert conf[2].sum() == frames.N_BODY - 1
    anchored, _ = pp.body_confidence(v[:1], np.array([False]))
    assert not anchored[0]


def test_hands_are_wrist_relative_with_the_canonical_palm_in_rep_axes():
    """A hand tracked in pixels at any size comes back with the canonical palm size."""
    rest = skeleton.rest_hands()[0].astype(np.float64)
    rel = rest - rest[0]
    width, height = 1280, 720
    pixels = 4000.0 * (rel @ pp.MP_TO_REP) + (640.0, 300.0, 0.0)   # 4000 px per metre
    normalised = pixels / (width, height, width)
    hands = np.full((1, 2, frames.N_HAND, 3), np.nan)
    hands[0, 0] = normalised
    out = pp.hand_shapes(hands, width, height)
    np.testing.assert_allclose(out[0, 0], rel, atol=1e-9)
    assert np.isnan(out[0, 1]).all()
    assert pp.palm_size(out[0, 0]) == pytest.approx(pp.CANONICAL_PALM)


def test_head_rotation_is_relative_to_the_chest():
    """Facing the camera = no rotation; a face turned to its left = a positive turn about z."""
    body = pp.body_keypoints(_world_landmarks()[None])
    body = np.repeat(body, 2, axis=0)
    turn = Rotation.from_euler('y', 20, degrees=True).as_matrix()   # OpenGL camera y is up
    m = np.repeat(np.eye(4)[None], 2, axis=0)
    m[1, :3, :3] = turn
    rotation = pp.head_rotation(pp.matrix_head_axes(m), body)
    np.testing.assert_allclose(rotation[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.degrees(rotation[1]), [0.0, 0.0, 20.0], atol=1e-6)
    assert np.isnan(pp.head_rotation(pp.matrix_head_axes(np.full((1, 4, 4), np.nan)),
                                     body[:1])).all()


# ---------------------------------------------------------------- gaps, spans, resampling

def test_gaps_up_to_8_frames_are_cubic_interpolated_longer_ones_hold():
    """Gaps of 3 and 8 frames are bridged close to the truth; one of 9 holds its neighbours."""
    t = np.arange(80, dtype=np.float64)
    truth = np.stack([np.sin(t / 6.0), 0.01 * t ** 1.5], axis=1)
    valid = np.ones(80, bool)
    valid[10:13] = False
    valid[30:38] = False
    valid[55:64] = False
    values = np.where(valid[:, None], truth, np.nan)
    filled, interpolated = pp.fill_gaps(values, valid, max_gap=8)
    assert interpolated.tolist() == (~valid & (t < 50)).tolist()
    np.testing.assert_allclose(filled[10:13], truth[10:13], atol=2e-3)
    np.testing.assert_allclose(filled[30:38], truth[30:38], atol=2e-2)
    np.testing.assert_allclose(filled[55:60], np.repeat(truth[54:55], 5, 0))
    np.testing.assert_allclose(filled[60:64], np.repeat(truth[64:65], 4, 0))
    assert np.isfinite(filled).all()
    edge = valid.copy()
    edge[:3] = False
    _, interpolated = pp.fill_gaps(values, edge & valid, max_gap=8)
    assert not interpolated[:3].any()            # a gap at the start has one side only


def test_fill_part_marks_interpolated_and_lost_frames():
    """Bridged frames get INTERPOLATED confidence, frames of a long gap 0."""
    values = np.zeros((40, 2, 3))
    conf = np.ones((40, 2), np.float32)
    conf[5:8] = 0.0
    conf[20:35] = 0.0
    filled, out = pp.fill_part(values, conf)
    assert (out[5:8] == pp.INTERPOLATED).all()
    assert (out[20:35] == 0.0).all()
    assert (out[:5] == 1.0).all() and np.isfinite(filled).all()


def test_spans_bridge_short_drops_and_cut_long_ones():
    """Short unusable runs stay inside a span, long ones split it, short spans are dropped."""
    usable = np.ones(100, bool)
    usable[20:25] = False       # 5 frames: bridged
    usable[50:60] = False       # 10 frames: cut
    usable[90:95] = False       # leaves 90 and 95..100 (5 frames)
    assert pp.usable_spans(usable, max_gap=8, min_frames=1) == [(0, 50), (60, 100)]
    usable[85:95] = False
    assert pp.usable_spans(usable, max_gap=8, min_frames=10) == [(0, 50), (60, 85)]
    assert pp.usable_spans(np.zeros(10, bool)) == []


@pytest.mark.parametrize('fps', [30.0, 30000 / 1001, 25.0, 24.0])
def test_resampling_to_15_hz_is_by_time(fps):
    """Every 15 Hz frame is the signal at start + k / 15 s, whatever the video's rate."""
    times = 0.37 + np.arange(int(3 * fps)) / fps
    signal = np.stack([np.sin(2 * times), times ** 2], axis=1)
    new = pp.resample_times(times[0], times[-1])
    assert np.allclose(np.diff(new), 1 / 15) and new[0] == times[0] and new[-1] <= times[-1]
    assert len(new) == int(np.floor((times[-1] - times[0]) * 15 + 1e-6)) + 1
    out = pp.resample(times, signal, new)
    truth = np.stack([np.sin(2 * new), new ** 2], axis=1)
    np.testing.assert_allclose(out, truth, atol=2e-3)


def test_resampling_follows_uneven_timestamps():
    """Variable frame rate: values interpolate between the frames' own times."""
    times = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.02, 0.05, 150)])
    values = 3.0 * times[:, None] - 1.0
    new = pp.resample_times(times[0], times[-1])
    np.testing.assert_allclose(pp.resample(times, values, new)[:, 0], 3.0 * new - 1.0,
                               atol=1e-9)


def test_resampled_confidence_is_the_lower_neighbour():
    """A 15 Hz frame between a tracked and a lost video frame is lost."""
    times = np.arange(10) / 30.0
    conf = np.ones(10, np.float32)
    conf[3] = 0.0
    new = np.array([0.0, 1 / 15, 0.09, 0.2])     # exactly frame 0, frame 2, between 2-3, frame 6
    assert pp.resample_confidence(times, conf, new).tolist() == [1.0, 1.0, 0.0, 1.0]


def _frames_object(n, fps=30.0):
    body = np.repeat(pp.body_keypoints(_world_landmarks()[None]), n, axis=0)
    body = body * 1.1                                   # a tall person: 10 % longer bones
    rest = skeleton.rest_hands().astype(np.float64)
    hands = np.repeat((rest - rest[:, :1])[None], n, axis=0)
    face = np.zeros((n, frames.N_FACE))
    face[:, frames.FACE['jawOpen']] = 0.5 + 0.4 * np.sin(np.arange(n) / 3.0)
    return pp.Frames(times=np.arange(n) / fps, body=body, hands=hands,
                     head_rotation=np.zeros((n, 3)), face=face,
                     body_conf=np.ones((n, frames.N_BODY), np.float32),
                     hands_conf=np.ones((n, 2), np.float32), face_conf=np.ones(n, np.float32),
                     anchored=np.ones(n, bool))


def test_make_parts_cuts_a_video_into_15_hz_clips_with_masks():
    """Tracked 3 s, lost 1 s, face only 2 s: two clips, the second with body confidence 0."""
    f = _frames_object(180)
    f.anchored[90:] = False
    f.body_conf[90:] = 0.0
    f.hands_conf[90:] = 0.0
    f.face_conf[90:120] = 0.0
    f.body[90:120] = np.nan
    f.hands[100:105, 0] = np.nan                        # short hand gap (not tracked anyway)
    f.hands_conf[40:45, 1] = 0.0                        # a 5-frame hand occlusion
    parts = pp.make_parts(f, 30.0, canonical_lengths=True)
    assert [round(p.start, 3) for p in parts] == [0.0, 4.0]
    first, second = parts
    assert len(first.sequence) == 45 and len(second.sequence) == 30
    assert first.confidence['confidence_body'].min() == 1.0
    hands = first.confidence['confidence_hands'][:, 1]
    assert set(np.unique(hands)) == {pp.INTERPOLATED, 1.0}      # the occlusion is bridged
    assert second.confidence['confidence_body'].max() == 0.0
    assert second.confidence['confidence_face'].min() == 1.0
    lengths = skeleton.bone_lengths(first.sequence.body)
    np.testing.assert_allclose(lengths, np.broadcast_to(skeleton.REST_BONE_LENGTHS,
                                                        lengths.shape), atol=1e-5)
    tracked = pp.make_parts(_frames_object(60), 30.0, canonical_lengths=False)[0]
    upper_arm = frames.BODY_BONES.index(('left_shoulder', 'left_elbow'))
    assert skeleton.bone_lengths(tracked.sequence.body)[0, upper_arm] == pytest.approx(
        1.1 * skeleton.REST_BONE_LENGTHS[upper_arm], rel=1e-4)
    wrist = first.sequence.body[:, frames.BODY['left_wrist']]
    np.testing.assert_allclose(first.sequence.hands[:, 0, 0], wrist, atol=1e-6)


def test_make_parts_drops_frames_outside_the_audio_and_short_spans():
    """Frames without audio are unusable; a span shorter than min_clip_s is dropped."""
    f = _frames_object(90)
    assert pp.make_parts(f, 30.0, audio_duration=0.5) == []
    parts = pp.make_parts(f, 30.0, audio_duration=2.0)
    assert len(parts) == 1 and len(parts[0].sequence) <= 30


# ---------------------------------------------------------------- face geometry, sampling

def test_face_weights_from_mesh_ratios():
    """Lip gap gives jawOpen; blinks are relative to the open eye, brows to the median."""
    n = 50
    m = np.tile([0.0, 0.3, 0.32, 0.33, 0.21, 0.34, 0.2], (n, 1))
    m[10, 0] = 0.2                  # mouth open
    m[20, 1:3] = 0.0                # eyes shut
    m[30, [3, 5]] += 0.03           # inner brows raised
    m[40] = np.nan
    w = face_geometry.face_weights(m)
    f = frames.FACE
    assert w[10, f['jawOpen']] == pytest.approx(face_geometry.JAW_PER_LIP_GAP * 0.2)
    assert w[20, f['eyeBlinkLeft']] == 1.0 and w[20, f['eyeBlinkRight']] == 1.0
    assert w[0, f['eyeBlinkLeft']] == 0.0
    assert w[30, f['browInnerUp']] == pytest.approx(1.0)
    assert w[0, f['browInnerUp']] == 0.0 and w[0, f['browDownLeft']] == 0.0
    assert np.isnan(w[40]).all() and np.nanmax(w) <= 1.0 and np.nanmin(w) >= 0.0
    assert face_geometry.face_weights(np.full((3, 7), np.nan)).shape == (3, frames.N_FACE)


def test_face_landmarker_frames_between_samples_are_interpolated():
    """Every second frame sampled: the others are the mean of their neighbours, or lost."""
    values = np.array([[0.0], [np.nan], [2.0], [np.nan], [np.nan], [np.nan], [6.0], [np.nan]])
    sampled = np.array([1, 0, 1, 0, 1, 0, 1, 0], bool)
    out = extract.interpolate_between(values, sampled)
    assert out[1, 0] == 1.0 and np.isnan(out[3, 0]) and np.isnan(out[5, 0]) and out[7, 0] == 6.0


def test_segments_cover_the_video_in_order():
    """Segments tile [0, n); short videos are not split."""
    assert extract.segments(1000, 3) == [(0, 333), (333, 667), (667, 1000)]
    assert extract.segments(100, 4) == [(0, 100)]


def test_video_names_are_stems_made_unique():
    """Two videos called talk.mp4 in different folders get different names."""
    names = batch.video_names(['a/talk.mp4', 'b/talk.mp4', 'c/other.mkv'])
    assert names[2] == 'other' and names[0] != names[1] and names[0].startswith('talk-')


# ---------------------------------------------------------------- bad input (ffmpeg)

def _ffmpeg(*args):
    subprocess.run(['ffmpeg', '-v', 'error', '-y', *args], check=True, timeout=60)


@pytest.fixture(scope='module')
def bad_inputs(tmp_path_factory):
    """Make a test pattern with sound, a still image, a corrupt file and a silent video."""
    if not HAS_FFMPEG:
        pytest.skip('ffmpeg/ffprobe not on PATH')
    d = tmp_path_factory.mktemp('bad_inputs')
    _ffmpeg('-f', 'lavfi', '-i', 'testsrc=size=320x240:rate=25', '-f', 'lavfi', '-i',
            'sine=frequency=440:sample_rate=16000', '-t', '1', '-c:v', 'libx264', '-preset',
            'ultrafast', '-pix_fmt', 'yuv420p', '-c:a', 'aac', '-shortest',
            str(d / 'testsrc.mp4'))
    _ffmpeg('-f', 'lavfi', '-i', 'testsrc=size=320x240:rate=25', '-t', '1', '-c:v', 'libx264',
            '-preset', 'ultrafast', '-pix_fmt', 'yuv420p', str(d / 'silent.mp4'))
    _ffmpeg('-f', 'lavfi', '-i', 'testsrc=size=320x240', '-frames:v', '1', str(d / 'still.png'))
    (d / 'corrupt.mp4').write_bytes(np.random.default_rng(1).bytes(20000))
    (d / 'empty.mp4').write_bytes(b'')
    return d


@needs_ffmpeg
@pytest.mark.parametrize('name, message', [
    ('still.png', 'a still image'), ('corrupt.mp4', 'not a readable video'),
    ('silent.mp4', 'no audio stream'), ('empty.mp4', 'empty file'),
    ('missing.mp4', 'no such file'), ('.', 'is a directory')])
def test_unusable_files_give_one_clear_line(bad_inputs, name, message):
    """The ffprobe checks name the file and the reason, before any tracking."""
    with pytest.raises(GestureError, match=message) as e:
        extract.probe_video(str(bad_inputs / name))
    assert '\n' not in str(e.value)


@needs_ffmpeg
def test_probe_reads_rate_size_and_sound(bad_inputs):
    """The test pattern: 25 fps, 320x240, 25 frames, with sound."""
    info = extract.probe_video(str(bad_inputs / 'testsrc.mp4'))
    assert (info.width, info.height, info.fps, info.n_frames) == (320, 240, 25.0, 25)
    assert abs(info.audio_offset) < 0.1


def test_missing_mediapipe_is_one_line_naming_the_extra(monkeypatch):
    """Without the 'video' extra the command says what to install."""
    pytest.importorskip('cv2')
    monkeypatch.setitem(sys.modules, 'mediapipe', None)
    with pytest.raises(GestureError, match='requirements-video.txt'):
        extract.import_mediapipe()


def test_options_are_checked_before_any_work(tmp_path):
    """A missing face model or zero jobs: one error, nothing written."""
    with pytest.raises(GestureError, match='no such face landmarker model'):
        batch.annotate(['x.mp4'], str(tmp_path / 'out'), batch.Options(face_model='no.task'))
    with pytest.raises(GestureError, match='--jobs'):
        batch.annotate(['x.mp4'], str(tmp_path / 'out'), jobs=0)
    with pytest.raises(GestureError, match='.mp4'):
        batch.preview_paths('out.avi', ['a'])
    assert batch.preview_paths('p.mp4', ['a', 'b']) == {'a': 'p_a.mp4', 'b': 'p_b.mp4'}


# ---------------------------------------------------------------- picture and sound in step

OPEN = ((0.6, 1.0), (1.4, 1.6))     # s: the mouth is open and the tone sounds, together


def _during(shift):
    return '+'.join(f'between(t,{a + shift:g},{b + shift - 1e-3:g})' for a, b in OPEN)


def _mouth_picture(path, shift=0.0, setpts=None):
    """2.5 s at 25 fps: a skin-coloured face whose dark 'mouth' box is shown during OPEN."""
    chain = 'color=c=0xc89070:s=96x64:r=25:d=2.5'
    if setpts:
        chain += f',setpts={setpts}'
    chain += f",drawbox=x=32:y=36:w=32:h=12:color=0x301010:t=fill:enable='{_during(shift)}'"
    _ffmpeg('-f', 'lavfi', '-i', chain, '-fps_mode', 'passthrough', '-c:v', 'libx264',
            '-preset', 'ultrafast', '-pix_fmt', 'yuv420p', '-g', '10', str(path))


def _tone(path, shift=0.0):
    """2.5 s of silence with a 440 Hz tone during OPEN (+ ``shift`` s)."""
    _ffmpeg('-f', 'lavfi', '-i', f"aevalsrc='0.5*sin(2*PI*440*t)*({_during(shift)})':s=16000:"
            'd=2.5', str(path))


@pytest.fixture(scope='module')
def mouth_videos(tmp_path_factory):
    """
    Make the mouth-and-tone video in containers that move the stream clocks apart.

    ``ts``: MPEG-TS, both streams start near 1.4 s; ``video_late``: MP4 whose video stream
    starts 0.5 s after its audio (the tone made 0.5 s later to match); ``audio_late``: the
    other way round; ``vfr``: frames 28 on have their timestamps 0.2 s later (a stall between
    the two openings: index / fps would be wrong after it). In these four a player shows mouth
    and tone together. ``out_of_step``: a plain MP4 whose tone comes 0.4 s after the mouth.
    """
    if not HAS_FFMPEG:
        pytest.skip('ffmpeg/ffprobe not on PATH')
    d = tmp_path_factory.mktemp('mouth')
    _mouth_picture(d / 'pic.mp4')
    _mouth_picture(d / 'pic_late.mp4', shift=0.5)
    _mouth_picture(d / 'pic_vfr.mp4', setpts='PTS+gte(N\\,28)*0.2/TB')
    _tone(d / 'tone.wav')
    _tone(d / 'tone_late.wav', shift=0.5)
    _tone(d / 'tone_vfr.wav', shift=0.0)
    _tone(d / 'tone_04.wav', shift=0.4)

    def mux(out, picture, sound, *options, audio_codec='aac', video_offset=0.0,
            audio_offset=0.0):
        _ffmpeg('-itsoffset', str(video_offset), '-i', str(d / picture), '-itsoffset',
                str(audio_offset), '-i', str(d / sound), '-map', '0:v', '-map', '1:a', '-c:v',
                'copy', '-c:a', audio_codec, *options, str(d / out))
        return str(d / out)
    return {
        'ts': mux('ts.ts', 'pic.mp4', 'tone.wav', audio_codec='mp2'),
        'video_late': mux('video_late.mp4', 'pic.mp4', 'tone_late.wav', video_offset=0.5),
        'audio_late': mux('audio_late.mp4', 'pic_late.mp4', 'tone.wav', audio_offset=0.5),
        'vfr': mux('vfr.mp4', 'pic_vfr.mp4', 'tone_vfr.wav'),
        'out_of_step': mux('out_of_step.mp4', 'pic.mp4', 'tone_04.wav'),
    }


def _mouth_open(rgb):
    """1 where the dark mouth box is in the (possibly downscaled) picture, else 0."""
    h, w = rgb.shape[:2]
    return float(rgb[int(h * 0.62):int(h * 0.72), int(w * 0.4):int(w * 0.6)].mean() < 110)


def _edges(on):
    return np.flatnonzero(np.diff(np.asarray(on, np.int8)))


@needs_ffmpeg
@pytest.mark.parametrize('variant, start_times', [
    ('ts', 'both near 1.4 s'), ('video_late', 'video +0.5 s'), ('audio_late', 'audio +0.5 s'),
    ('vfr', 'a 0.2 s stall')])
def test_frame_times_are_on_the_audio_clock(mouth_videos, variant, start_times):
    """Every frame's time is its pts on the clock of the decoded audio: mouth and tone agree."""
    pytest.importorskip('mediapipe')
    from gesture_node import audio
    info = extract.probe_video(mouth_videos[variant])
    times, mouth = zip(*[(t, _mouth_open(rgb)) for _, t, rgb in extract.read_frames(info)])
    times, mouth = np.array(times), np.array(mouth)
    speech, rate = audio.load_audio(info.path, 16000, normalize=False)
    blocks = np.abs(speech[:len(speech) // 80 * 80]).reshape(-1, 80).max(axis=1)   # 5 ms
    opened = times[1:][np.diff(mouth) > 0]                 # the first frame showing the mouth
    sounded = (_edges(blocks > 0.1)[::2] + 1) * 80 / rate  # the first 5 ms with the tone
    assert len(opened) == len(OPEN) == len(sounded), start_times
    assert np.abs(opened - sounded).max() < 0.5 / 25 + 0.02, (start_times, opened, sounded)


def _mouth_tracks(info):
    """
    Tracks of the mouth video as the face landmarker would give them: jawOpen from the pixels.

    The picture has no person for MediaPipe to find, so its face track is made from what the
    frames show (mouth box open: jawOpen 0.6, else 0.05); times come from read_frames.
    """
    times, jaw = zip(*[(t, _mouth_open(rgb)) for _, t, rgb in extract.read_frames(info)])
    n = len(times)
    nan = np.full((n, extract.N_POSE, 3), np.nan, np.float32)
    blendshapes = np.zeros((n, frames.N_FACE), np.float32)
    blendshapes[:, frames.FACE['jawOpen']] = 0.05 + 0.55 * np.array(jaw)
    return extract.Tracks(
        times=np.array(times), pose_world=nan, pose_image=nan,
        pose_visibility=np.zeros((n, extract.N_POSE), np.float32),
        hands_image=np.full((n, 2, frames.N_HAND, 3), np.nan, np.float32),
        face_measures=np.full((n, len(face_geometry.MEASURES)), np.nan, np.float32),
        face_axes=np.full((n, 3, 3), np.nan, np.float32), blendshapes=blendshapes,
        face_matrix=np.repeat(np.eye(4, dtype=np.float32)[None], n, axis=0),
        faces_seen=np.full(n, -1, np.int32), width=96, height=64, fps=info.fps)


def _annotated_jaw_and_loudness(path, tmp_path, **options):
    from gesture_node import metrics
    info = extract.probe_video(path)
    record, _ = batch.finish_video(path, 'mouth', _mouth_tracks(info), str(tmp_path),
                                   batch.Options(face_model='x.task', **options))
    clip = clips.load_clip(str(tmp_path / 'mouth' / 'clip_000.npz'))
    jaw = clip.sequence.face[:, frames.FACE['jawOpen']] > 0.3
    loud = metrics.loudness_db(clip.audio, len(clip.sequence)) > -40.0
    return record, jaw, loud


@needs_ffmpeg
@pytest.mark.parametrize('variant', ['ts', 'video_late', 'vfr'])
def test_annotated_jaw_and_loudness_align_within_one_frame(mouth_videos, variant, tmp_path):
    """Through post-processing, 15 Hz resampling and the audio cut: edges one frame apart."""
    pytest.importorskip('mediapipe')
    record, jaw, loud = _annotated_jaw_and_loudness(mouth_videos[variant], tmp_path)
    assert len(_edges(jaw)) == len(_edges(loud)) == 2 * len(OPEN)
    assert np.abs(_edges(jaw) - _edges(loud)).max() <= 1
    assert record['jaw_loudness_r'] > 0.8 and record['av_sync']['applied_offset_s'] == 0.0


@needs_ffmpeg
def test_av_offset_moves_the_picture_to_a_late_sound(mouth_videos, tmp_path):
    """A file whose tone is 0.4 s late: misaligned as it is, aligned with --av-offset 0.4."""
    pytest.importorskip('mediapipe')
    path = mouth_videos['out_of_step']
    _, jaw, loud = _annotated_jaw_and_loudness(path, tmp_path / 'as_is')
    assert np.abs(_edges(jaw)[:2] - _edges(loud)[:2]).min() >= 5      # 0.4 s = 6 frames
    record, jaw, loud = _annotated_jaw_and_loudness(path, tmp_path / 'fixed', av_offset=0.4)
    assert np.abs(_edges(jaw) - _edges(loud)).max() <= 1
    assert record['av_sync']['applied_offset_s'] == 0.4 and '--av-offset' in record['note']
    assert record['options']['av_offset'] == 0.4


def _speech_and_jaw(seconds, sound_late, seed=0, fps=30.0):
    """Noise bursts shaped like syllables (0.1-0.3 s, gaps 0.05-0.4 s) and a jaw that follows."""
    rng = np.random.default_rng(seed)
    rate = 16000
    envelope = np.zeros(int(seconds * rate))
    t = 0.2
    while t < seconds:
        n = int(rng.uniform(0.1, 0.3) * rate)
        a = int(t * rate)
        envelope[a:a + n] = rng.uniform(0.3, 1.0) * np.hanning(n)[:len(envelope[a:a + n])]
        t += n / rate + rng.uniform(0.05, 0.4)
    times = np.arange(int(seconds * fps)) / fps
    jaw = envelope[(times * rate).astype(int)]
    late = int(sound_late * rate)
    speech = np.concatenate([np.zeros(late), envelope])[:len(envelope)]
    return times, jaw, speech * rng.standard_normal(len(speech)) * 0.3, rate


def test_sync_estimate_flags_a_sound_that_is_out_of_step():
    """In step: r at 0 high, no flag; sound 0.25 s late (loud while the jaw closes): flagged."""
    from gesture_node.annotate import av_sync
    good = av_sync.estimate(*_speech_and_jaw(8.0, 0.0))
    assert good.r_at_zero > 0.5 and abs(good.lag_s) <= 0.02 and not good.out_of_step
    assert good.note() == ''
    late = av_sync.estimate(*_speech_and_jaw(8.0, 0.25))
    assert late.r_at_zero < 0.0 and late.out_of_step
    assert late.lag_s == pytest.approx(0.25, abs=0.02)
    assert '+0.25 s later' in late.note() and late.record()['out_of_step'] is True
    short = av_sync.estimate(*_speech_and_jaw(3.0, 0.25))      # 1 s usable: never flagged
    assert short.seconds < av_sync.MIN_SECONDS and not short.out_of_step


def test_av_offset_is_checked_and_part_of_the_options(tmp_path):
    """An absurd offset is one error; a different offset redoes a finished video."""
    with pytest.raises(GestureError, match='--av-offset'):
        batch.main(_args('x.mp4', '-o', str(tmp_path), '--av-offset', '20'))
    assert batch.Options(av_offset=0.4).key() != batch.Options().key()


# ---------------------------------------------------------------- real video (MediaPipe)

def _args(*argv):
    parser = argparse.ArgumentParser()
    batch.add_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture(scope='module')
def oliver_2s(tmp_path_factory):
    """Cut the first 2 s of oliver_half.mp4 (1280x720, 30 fps, AAC), re-encoded exactly."""
    pytest.importorskip('mediapipe')
    if not HAS_FFMPEG:
        pytest.skip('ffmpeg/ffprobe not on PATH')
    source = shared_file('video/oliver_half.mp4')
    path = tmp_path_factory.mktemp('video') / 'oliver2s.mp4'
    _ffmpeg('-i', str(source), '-t', '2', '-c:v', 'libx264', '-preset', 'ultrafast', '-crf',
            '18', '-c:a', 'aac', str(path))
    return path


@pytest.fixture(scope='module')
def annotated(oliver_2s, bad_inputs, tmp_path_factory):
    """One batch (2 jobs, face landmarker): oliver 2 s, a GRID video and four bad files."""
    grid = shared_file('video/grid/bbaf2n.mpg')
    out = tmp_path_factory.mktemp('annotated')
    videos = [oliver_2s, grid] + [bad_inputs / n for n in ('testsrc.mp4', 'still.png',
                                                           'corrupt.mp4', 'silent.mp4')]
    args = _args(*map(str, videos), '-o', str(out), '--jobs', '2', '--face-model',
                 str(shared_file(FACE_MODEL)), '--licence', 'test material')
    with pytest.raises(GestureError, match='4 of 6 videos failed') as e:
        batch.main(args)
    return out, e.value


def _record(folder):
    with open(folder / batch.RECORD) as f:
        return json.load(f)


def test_a_batch_goes_on_past_bad_videos_and_lists_them(annotated, capsys):
    """Each bad video fails with its reason; the good ones are annotated."""
    out, _ = annotated
    description = json.loads((out / 'dataset.json').read_text())
    assert sorted(v['name'] for v in description['videos']) == ['bbaf2n', 'oliver2s']
    assert not (out / 'testsrc').exists() and not (out / '.testsrc.partial').exists()
    records, _ = batch.annotate([str(out / 'none.mp4')], str(out), progress=False)
    assert 'no such file' in records['none']['reason']


def test_failed_videos_say_why(annotated, bad_inputs):
    """The summary and the report name the no-person, still, corrupt and silent files."""
    out, _ = annotated
    lines = []
    records, _ = batch.annotate(
        [str(bad_inputs / n) for n in ('still.png', 'corrupt.mp4', 'silent.mp4')],
        str(out), batch.Options(face_model=str(shared_file(FACE_MODEL))), progress=False,
        report=lines.append)
    assert [r['status'] for r in records.values()] == ['failed'] * 3
    assert len(lines) == 3
    table = batch.summary_table(records)
    for reason in ('a still image', 'not a readable video', 'no audio stream'):
        assert reason in table


def test_no_person_is_a_clear_failure(annotated):
    """The test pattern has sound but nobody in it."""
    out, _ = annotated
    assert not (out / 'testsrc').exists()
    log = (out / batch.LOG)
    assert log.exists()        # MediaPipe's own chatter went there, not to the terminal


def test_oliver_clip_meets_the_tracking_targets(annotated):
    """Body in every frame, hands in >= 90 %, anatomical bones, 15 Hz clip with its audio."""
    out, _ = annotated
    record = _record(out / 'oliver2s')
    assert record['frames'] == 60 and record['fps'] == 30.0
    assert record['tracked']['body'] == 1.0
    assert min(record['tracked']['left_hand'], record['tracked']['right_hand']) >= 0.9
    bones = record['bone_lengths_tracked']
    assert 0.25 <= bones['shoulder_width'] <= 0.50
    assert 0.22 <= bones['upper_arm'] <= 0.40
    assert 0.18 <= bones['forearm'] <= 0.35
    assert record['jaw_loudness_r'] is not None and np.isfinite(record['jaw_loudness_r'])
    assert record['kept_minutes'] == pytest.approx(2.0 / 60, abs=0.002)
    clip = clips.load_clip(str(out / 'oliver2s' / 'clip_000.npz'))
    assert clip.sequence.fps == frames.FPS and len(clip.sequence) == 30
    assert clip.sample_rate == 16000 and abs(len(clip.audio) - 32000) <= 1100
    assert clip.confidence['confidence_body'].min() == 1.0
    assert clip.confidence['confidence_face'].min() == 1.0
    assert clip.confidence['confidence_hands'].mean() >= 0.9
    assert clip.meta['licence'] == 'test material' and clip.meta['subject'] == 'oliver2s'
    body = clip.sequence.body
    assert (body[:, frames.BODY['head_top'], 2] > body[:, frames.BODY['neck'], 2]).all()
    assert (body[:, frames.BODY['left_shoulder'], 1] > 0).all()
    assert (body[:, frames.BODY['left_wrist'], 0] > 0.05).mean() > 0.9   # hands in front
    face = clip.sequence.face
    assert face[:, frames.FACE['jawOpen']].std() > 0.01
    assert face[:, frames.FACE['tongueOut']].max() == 0
    assert np.abs(np.degrees(clip.sequence.head_rotation)).max() < 45


def test_grid_face_video_gives_face_data_with_body_confidence_0(annotated):
    """A face close-up: hips out of the picture, so the body is masked, the face kept."""
    out, _ = annotated
    record = _record(out / 'bbaf2n')
    clip = clips.load_clip(str(out / 'bbaf2n' / 'clip_000.npz'))
    assert record['tracked']['body'] == 0.0 and record['tracked']['face'] == 1.0
    assert clip.confidence['confidence_body'].max() == 0.0
    assert clip.confidence['confidence_hands'].max() == 0.0
    assert clip.confidence['confidence_face'].mean() > 0.95
    assert len(clip.sequence) >= 40
    assert record['jaw_loudness_r'] > 0.0     # speech and jaw line up (lag 0)
    assert record['av_sync']['r_at_0'] > 0.0 and not record['av_sync']['out_of_step']


def test_a_finished_video_is_skipped_on_the_next_run(annotated, oliver_2s):
    """Resume: same file and options -> skipped, clips untouched; other options -> redone."""
    out, _ = annotated
    clip = out / 'oliver2s' / 'clip_000.npz'
    before = clip.stat().st_mtime_ns
    options = batch.Options(face_model=str(shared_file(FACE_MODEL)), licence='test material')
    records, stats = batch.annotate([str(oliver_2s)], str(out), options, progress=False)
    assert records['oliver2s']['status'] == 'skipped' and stats['frames'] == 0
    assert clip.stat().st_mtime_ns == before
    assert not batch.is_complete(str(out), 'oliver2s', str(oliver_2s),
                                 batch.Options(licence='test material'))


def test_preview_and_face_geometry_and_segments(oliver_2s, tmp_path, monkeypatch, capsys):
    """Two segments tracked side by side, faces from the mesh, and the side-by-side preview."""
    monkeypatch.setattr(batch, 'MIN_SEGMENT_FRAMES', 20)
    preview = tmp_path / 'preview.mp4'
    batch.main(_args(str(oliver_2s), '-o', str(tmp_path / 'out'), '--jobs', '2',
                     '--preview', str(preview), '--tracked-lengths'))
    record = _record(tmp_path / 'out' / 'oliver2s')
    assert record['frames'] == 60 and record['face_source'].startswith('face-mesh geometry')
    clip = clips.load_clip(str(tmp_path / 'out' / 'oliver2s' / 'clip_000.npz'))
    assert clip.meta['skeleton'] == 'tracked bone lengths'
    face = clip.sequence.face
    assert face[:, frames.FACE['jawOpen']].std() > 0.01
    assert np.count_nonzero(face.max(axis=0)) <= 8                # the geometric eight
    probe = subprocess.run(['ffprobe', '-v', 'error', '-show_entries',
                            'stream=codec_type,width,height', '-of', 'json', str(preview)],
                           capture_output=True, check=True, text=True)
    streams = json.loads(probe.stdout)['streams']
    video = [s for s in streams if s['codec_type'] == 'video'][0]
    assert video['height'] == 360 and video['width'] > 2 * 360
    assert any(s['codec_type'] == 'audio' for s in streams)
    printed = capsys.readouterr().out
    assert 'oliver2s' in printed and 'frames/s' in printed


def test_a_short_video_trains_a_model_that_generates(tmp_path):
    """What a new user does: annotate 7 s of video, fine-tune a few iterations, export, use."""
    pytest.importorskip('mediapipe')
    pytest.importorskip('torch')
    if not HAS_FFMPEG:
        pytest.skip('ffmpeg/ffprobe not on PATH')
    from gesture_node import cli
    video = shared_file('video/oliver_half.mp4')
    data, run = tmp_path / 'data', tmp_path / 'run'
    batch.main(_args(str(video), '-o', str(data), '--face-model',
                     str(shared_file(FACE_MODEL)), '--licence', 'test material'))
    (clip_path,) = clips.clip_paths(str(data))
    assert len(clips.load_clip(clip_path).sequence) >= 64       # one training window
    cli.main(['train', str(data), '-o', str(run), '--init-model', 'models/default.onnx',
              '--iterations', '2', '--threads', '1', '--val', '0', '--test', '0'])
    model = tmp_path / 'mine.onnx'
    cli.main(['export', str(run), '-o', str(model), '--checkpoint', 'last'])
    card = json.loads(model.with_suffix('.json').read_text())
    assert card['training']['clips'] == 1 and card['training']['val_minutes'] == 0
    out = tmp_path / 'gestures.npz'
    cli.main(['generate', str(video), '-o', str(out), '--model', str(model)])
    with np.load(out) as z:
        assert z['body'].shape[1:] == (frames.N_BODY, 3) and np.isfinite(z['body']).all()
        assert abs(len(z['body']) - len(clips.load_clip(clip_path).sequence)) <= 2
