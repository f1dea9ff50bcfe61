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
Video -> per-frame raw tracks with MediaPipe 0.10.21 (the paper's §3.1 trackers, today's tools).

Per video frame, :func:`extract_tracks` runs

* the legacy **holistic** graph (shipped in the wheel, model complexity 1, the only pose model the
  wheel carries): 33 pose landmarks in image coordinates and as world landmarks (metres, origin
  between the hips, camera-aligned axes) with per-landmark visibility; 21 landmarks per hand and
  the 468-point face mesh in image coordinates (kept as the seven shape ratios and the head axes
  of :mod:`.face_geometry`: an hour of video stays a few hundred MB). MediaPipe follows one
  person, the most prominent;
* the **face detector** (full range, every :data:`FACE_COUNT_EVERY` frames) only to count faces,
  so the summary can say when more than one person is in the picture;
* with ``face_model`` (e.g. ``face_landmarker_v2_with_blendshapes.task``) the **face landmarker**
  task: 52 blendshapes and the facial transformation matrix of the face nearest to the holistic
  person's nose. The clips are 15 Hz, so it runs on every ``floor(fps / 15)``-th frame (every
  second frame of a 30 fps video) and the frames between are interpolated linearly
  (:func:`interpolate_between`); a frame next to a lost one stays lost.

MediaPipe's axes (image and world alike): x to the image's right, y down, z away from the camera.
Nothing here converts them: that is :mod:`.postprocess`'s job.

MediaPipe 0.10.21 declares protobuf<5 but requirements.txt has protobuf 7 (onnx needs >= 6.31).
Two work-arounds make it run there (see requirements-video.txt): ``MessageFactory.GetPrototype``,
which MediaPipe's C++ proto casters call and protobuf 6.30 removed, is restored as
``GetMessageClass``; and the holistic graph is built without ``calculator_params`` (setting them
reads ``FieldDescriptor.label``, gone in protobuf 7), so its detection and tracking thresholds
are the graph's own 0.5 - the values the Holistic class would pass by default anyway.
"""

from dataclasses import dataclass
import json
import math
import os
import shutil
import subprocess

import numpy as np

from gesture_node import frames
from gesture_node.data.annotate import face_geometry
from gesture_node.errors import GestureError

N_POSE = 33
N_MESH = 468
MAX_WIDTH = 1280          # frames wider than this are downscaled before tracking
FACE_COUNT_EVERY = 5      # run the face detector on every 5th frame
WARMUP_FRAMES = 5         # a segment starting mid-video tracks this many frames first
HOLISTIC_GRAPH = 'mediapipe/modules/holistic_landmark/holistic_landmark_cpu.binarypb'
IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.gif', '.webp', '.tif', '.tiff')
INSTALL_HINT = 'pip install --no-deps -r requirements-video.txt'


@dataclass
class VideoInfo:
    """What ffprobe says about a video file."""

    path: str
    width: int
    height: int
    fps: float
    n_frames: int           # estimate (duration x fps when the container does not say)
    duration: float         # seconds
    video_codec: str
    audio_offset: float     # start of the video stream minus start of the audio stream (s)


@dataclass
class Tracks:
    """
    Raw per-frame tracker output of frames [first, first + N) of one video (float32, NaN = lost).

    ``times`` are seconds on the audio clock (sample 0 of the extracted audio is time 0).
    """

    times: np.ndarray             # (N,)
    pose_world: np.ndarray        # (N, 33, 3) metres, MediaPipe axes
    pose_image: np.ndarray        # (N, 33, 3) normalised image coordinates
    pose_visibility: np.ndarray   # (N, 33)
    hands_image: np.ndarray       # (N, 2, 21, 3) left then right hand, normalised image coords
    face_measures: np.ndarray     # (N, 7) face_geometry.measures of the face mesh
    face_axes: np.ndarray         # (N, 3, 3) face_geometry.head_axes of the face mesh
    blendshapes: np.ndarray       # (N, 52) frames.FACE_BLENDSHAPES order, or None (no model)
    face_matrix: np.ndarray       # (N, 4, 4) facial transformation matrix, or None (no model)
    faces_seen: np.ndarray        # (N,) faces the detector found, -1 on frames not checked
    width: int                    # of the tracked (possibly downscaled) image
    height: int
    fps: float
    first: int = 0                # index of the first frame in the video

    def __len__(self):
        return len(self.times)

    @classmethod
    def concatenate(cls, parts):
        """Join the tracks of consecutive segments of one video."""
        parts = sorted(parts, key=lambda p: p.first)
        arrays = {}
        for name in ('times', 'pose_world', 'pose_image', 'pose_visibility', 'hands_image',
                     'face_measures', 'face_axes', 'blendshapes', 'face_matrix',
                     'faces_seen'):
            values = [getattr(p, name) for p in parts]
            arrays[name] = None if values[0] is None else np.concatenate(values)
        p = parts[0]
        return cls(**arrays, width=p.width, height=p.height, fps=p.fps, first=p.first)


def _run(cmd):
    try:
        return subprocess.run(cmd, capture_output=True, check=False, timeout=120)
    except OSError as e:
        raise GestureError(f'could not run {cmd[0]} ({e})') from None
    except subprocess.TimeoutExpired:
        raise GestureError(f'{cmd[0]} timed out on {cmd[-1]}') from None


def _ratio(text):
    try:
        num, _, den = str(text).partition('/')
        value = float(num) / float(den or 1)
    except (ValueError, ZeroDivisionError):
        return 0.0
    return value if math.isfinite(value) else 0.0


def probe_video(path):
    """Check that ``path`` is a video with a picture and sound; return its VideoInfo."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise GestureError(f'{path}: no such file')
    if os.path.isdir(path):
        raise GestureError(f'{path}: is a directory, expected a video file')
    if os.path.getsize(path) == 0:
        raise GestureError(f'{path}: empty file')
    if shutil.which('ffprobe') is None:
        raise GestureError('ffprobe not found on PATH: install ffmpeg (apt-get install ffmpeg)')
    proc = _run(['ffprobe', '-v', 'error', '-show_format', '-show_streams', '-of', 'json', path])
    if proc.returncode != 0:
        err = proc.stderr.decode(errors='replace').strip().splitlines()
        why = err[-1].replace(path + ': ', '') if err else f'exit code {proc.returncode}'
        raise GestureError(f'{path}: not a readable video ({why})')
    info = json.loads(proc.stdout or b'{}')
    streams = info.get('streams', [])
    video = [s for s in streams if s.get('codec_type') == 'video'
             and not s.get('disposition', {}).get('attached_pic')]
    sound = [s for s in streams if s.get('codec_type') == 'audio']
    if not video:
        raise GestureError(f'{path}: no video stream (is it an audio file?)')
    v = video[0]
    fmt = info.get('format', {})
    fps = _ratio(v.get('avg_frame_rate')) or _ratio(v.get('r_frame_rate'))
    duration = float(v.get('duration') or fmt.get('duration') or 0.0)
    n_frames = int(v.get('nb_frames') or 0) or int(round(duration * fps))
    still = ('image2' in fmt.get('format_name', '') or path.lower().endswith(IMAGE_EXTENSIONS)
             or n_frames <= 1 or duration <= 0.0)
    if still:
        raise GestureError(f'{path}: a still image ({v.get("codec_name", "?")}), not a video '
                           f'of a person talking')
    if not sound:
        raise GestureError(f'{path}: no audio stream: training clips need the speech')
    if not 1.0 <= fps <= 240.0:
        raise GestureError(f'{path}: implausible frame rate {fps:g} fps')
    v_start = float(v.get('start_time') or 0.0)
    a_start = float(sound[0].get('start_time') or 0.0)
    return VideoInfo(path=path, width=int(v.get('width') or 0), height=int(v.get('height') or 0),
                     fps=fps, n_frames=n_frames, duration=duration,
                     video_codec=str(v.get('codec_name', '?')), audio_offset=v_start - a_start)


def segments(n_frames, parts, min_frames=150):
    """Split frames [0, n_frames) into at most ``parts`` ranges of at least ``min_frames``."""
    parts = max(1, min(int(parts), n_frames // max(1, min_frames)))
    edges = np.linspace(0, n_frames, parts + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _protobuf_compat():
    """Restore MessageFactory.GetPrototype (removed in protobuf 6.30) for MediaPipe's casters."""
    from google.protobuf import message_factory
    if not hasattr(message_factory.MessageFactory, 'GetPrototype'):
        message_factory.MessageFactory.GetPrototype = (
            lambda self, descriptor: message_factory.GetMessageClass(descriptor))


def import_mediapipe():
    """Import mediapipe and cv2 (the optional 'video' extra); GestureError when missing."""
    try:
        import cv2
        _protobuf_compat()
        import mediapipe
    except ImportError as e:
        raise GestureError(f'`gesture annotate` needs MediaPipe 0.10.21 and OpenCV ({e.name} is '
                           f'missing): {INSTALL_HINT}') from None
    if mediapipe.__version__ != '0.10.21':
        raise GestureError(f'`gesture annotate` is made for mediapipe 0.10.21, found '
                           f'{mediapipe.__version__}: {INSTALL_HINT}')
    cv2.setNumThreads(1)
    return mediapipe, cv2


class Trackers:
    """The MediaPipe graphs for one pass over a video (one person, video mode)."""

    def __init__(self, face_model=None):
        mp, _ = import_mediapipe()
        from mediapipe.python.solution_base import SolutionBase
        from mediapipe.python.solutions import holistic  # noqa: F401 (registers its options)
        self._mp = mp
        self.holistic = SolutionBase(
            binary_graph_path=HOLISTIC_GRAPH,
            side_inputs={'model_complexity': 1, 'smooth_landmarks': True,
                         'enable_segmentation': False, 'smooth_segmentation': False,
                         'refine_face_landmarks': False, 'use_prev_landmarks': True},
            outputs=['pose_landmarks', 'pose_world_landmarks', 'left_hand_landmarks',
                     'right_hand_landmarks', 'face_landmarks'])
        self.face_detector = mp.solutions.face_detection.FaceDetection(
            min_detection_confidence=0.5, model_selection=1)
        self.landmarker = None
        if face_model is not None:
            from mediapipe.tasks.python import BaseOptions
            from mediapipe.tasks.python import vision
            if not os.path.isfile(face_model):
                raise GestureError(f'{face_model}: no such face landmarker model')
            options = vision.FaceLandmarkerOptions(
                base_options=BaseOptions(model_asset_path=os.fspath(face_model)),
                running_mode=vision.RunningMode.VIDEO, num_faces=4,
                output_face_blendshapes=True, output_facial_transformation_matrixes=True)
            try:
                self.landmarker = vision.FaceLandmarker.create_from_options(options)
            except (RuntimeError, ValueError) as e:
                raise GestureError(f'{face_model}: not a usable face landmarker model '
                                   f'({str(e).splitlines()[0]})') from None
        self._last_ms = -1

    def close(self):
        """Release the graphs."""
        self.holistic.close()
        self.face_detector.close()
        if self.landmarker is not None:
            self.landmarker.close()

    def track(self, rgb, time_s, count_faces, face_task=True):
        """Track one RGB frame; return a dict of this frame's arrays (NaN where lost)."""
        r = self.holistic.process({'image': rgb})
        height, width = rgb.shape[:2]
        mesh = face_geometry.to_pixels(_points(r.face_landmarks, N_MESH)[None], width, height)
        out = {
            'pose_world': _points(r.pose_world_landmarks, N_POSE),
            'pose_image': _points(r.pose_landmarks, N_POSE),
            'pose_visibility': (np.array([p.visibility for p in r.pose_landmarks.landmark],
                                         np.float32) if r.pose_landmarks is not None
                                else np.zeros(N_POSE, np.float32)),
            'hands_image': np.stack([_points(r.left_hand_landmarks, frames.N_HAND),
                                     _points(r.right_hand_landmarks, frames.N_HAND)]),
            'face_measures': face_geometry.measures(mesh)[0],
            'face_axes': face_geometry.head_axes(mesh)[0],
            'faces_seen': -1,
        }
        if count_faces:
            found = self.face_detector.process(rgb).detections
            out['faces_seen'] = len(found) if found else 0
        if self.landmarker is not None:
            if face_task:
                out.update(self._face_task(rgb, time_s, out['pose_image']))
            else:
                out.update(blendshapes=np.full(frames.N_FACE, np.nan, np.float32),
                           face_matrix=np.full((4, 4), np.nan, np.float32))
            out['face_sampled'] = face_task
        return out

    def _face_task(self, rgb, time_s, pose_image):
        ms = max(self._last_ms + 1, int(round(time_s * 1000.0)))
        self._last_ms = ms
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=rgb)
        result = self.landmarker.detect_for_video(image, ms)
        weights = np.full(frames.N_FACE, np.nan, np.float32)
        matrix = np.full((4, 4), np.nan, np.float32)
        if result.face_landmarks:
            # the face nearest to the holistic person's nose, else the most central one
            target = pose_image[0, :2] if np.isfinite(pose_image[0, 0]) else np.array([.5, .5])
            noses = np.array([[f[1].x, f[1].y] for f in result.face_landmarks])
            best = int(np.argmin(np.linalg.norm(noses - target, axis=1)))
            weights[:] = 0.0    # tongueOut (and any name MediaPipe lacks) stays 0
            for category in result.face_blendshapes[best]:
                index = frames.FACE.get(category.category_name)
                if index is not None:
                    weights[index] = category.score
            matrix = np.asarray(result.facial_transformation_matrixes[best], np.float32)
        return {'blendshapes': weights, 'face_matrix': matrix}


def interpolate_between(values, sampled):
    """
    Fill the frames not ``sampled`` (N,) of ``values`` (N, ...) linearly between sampled ones.

    A frame between two sampled frames that were both tracked (finite) gets their linear
    interpolation by frame index, one before the first or after the last sampled frame that
    frame's value; any other unsampled frame stays NaN (lost).
    """
    values = np.array(values, np.float32)
    at = np.flatnonzero(sampled)
    if not len(at):
        return values
    for i in np.flatnonzero(~np.asarray(sampled, bool)):
        k = np.searchsorted(at, i)
        a, b = at[max(k - 1, 0)], at[min(k, len(at) - 1)]
        if np.isfinite(values[a]).all() and np.isfinite(values[b]).all():
            w = (i - a) / (b - a) if b != a else 0.0
            values[i] = (1.0 - w) * values[a] + w * values[b]
    return values


def _points(landmarks, n):
    if landmarks is None:
        return np.full((n, 3), np.nan, np.float32)
    return np.array([(p.x, p.y, p.z) for p in landmarks.landmark], np.float32)


def read_frames(info, first=0, stop=None, max_width=MAX_WIDTH):
    """
    Yield (index, time, RGB image) of frames [first, stop) of the video ``info`` (VideoInfo).

    ``time`` is in seconds on the audio clock (0 = the first sample of the decoded audio): the
    frame's presentation timestamp (OpenCV's position, the pts less the video stream's start
    time) plus ``info.audio_offset``. A frame without a usable timestamp (none, or not after
    the previous one) gets ``index / fps``. Frames before ``first`` are skipped without being
    decoded into images; frames wider than ``max_width`` are downscaled.
    """
    _, cv2 = import_mediapipe()
    capture = cv2.VideoCapture(info.path)
    if not capture.isOpened():
        raise GestureError(f'{info.path}: OpenCV cannot open this video ({info.video_codec})')
    index, last, scale = 0, -math.inf, None
    try:
        while stop is None or index < stop:
            if index < first:
                if not capture.grab():
                    return
                index += 1
                continue
            ok, bgr = capture.read()
            if not ok:
                return
            t = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if not math.isfinite(t) or t <= last:
                t = index / info.fps     # containers without usable timestamps
            last = t
            if scale is None:
                scale = min(1.0, max_width / bgr.shape[1])
            if scale < 1.0:
                size = (int(round(bgr.shape[1] * scale)), int(round(bgr.shape[0] * scale)))
                bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
            yield index, t + info.audio_offset, np.ascontiguousarray(
                cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            index += 1
    finally:
        capture.release()


def extract_tracks(info, start=0, stop=None, face_model=None, max_width=MAX_WIDTH,
                   progress=None):
    """
    Track frames [start, stop) of the video described by ``info`` (VideoInfo); return Tracks.

    A segment that starts after frame 0 first tracks :data:`WARMUP_FRAMES` frames before it, so
    the trackers are locked on when its first frame comes. ``progress(n)`` is called with the
    number of frames done since the last call. ``stop`` None reads to the end of the video.
    Frame times come from :func:`read_frames`.
    """
    frames_in = read_frames(info, max(0, start - WARMUP_FRAMES), stop, max_width)
    trackers = Trackers(face_model)
    rows, times = [], []
    done = 0
    height, width = info.height, info.width
    face_stride = max(1, int(info.fps // frames.FPS))
    try:
        for index, t, rgb in frames_in:
            # the face landmarker wants increasing video timestamps, not the audio clock
            row = trackers.track(rgb, t - info.audio_offset,
                                 count_faces=(index % FACE_COUNT_EVERY == 0),
                                 face_task=(index % face_stride == 0))
            if index >= start:
                rows.append(row)
                times.append(t)
                height, width = rgb.shape[:2]
                done += 1
                if progress is not None and done % 10 == 0:
                    progress(10)
    finally:
        frames_in.close()
        trackers.close()
    if progress is not None and done % 10:
        progress(done % 10)
    if not rows and start == 0:
        raise GestureError(f'{info.path}: no frame could be decoded ({info.video_codec} video)')

    def stack(name, shape):
        if not rows:
            return np.zeros((0,) + shape, np.float32)
        return np.stack([np.asarray(r[name], np.float32) for r in rows])

    has_face_task = face_model is not None
    if has_face_task:
        sampled = np.array([r['face_sampled'] for r in rows], bool)
        blendshapes = interpolate_between(stack('blendshapes', (frames.N_FACE,)), sampled)
        face_matrix = interpolate_between(stack('face_matrix', (4, 4)), sampled)
    return Tracks(
        times=np.asarray(times, np.float64),
        pose_world=stack('pose_world', (N_POSE, 3)),
        pose_image=stack('pose_image', (N_POSE, 3)),
        pose_visibility=stack('pose_visibility', (N_POSE,)),
        hands_image=stack('hands_image', (2, frames.N_HAND, 3)),
        face_measures=stack('face_measures', (len(face_geometry.MEASURES),)),
        face_axes=stack('face_axes', (3, 3)),
        blendshapes=blendshapes if has_face_task else None,
        face_matrix=face_matrix if has_face_task else None,
        faces_seen=np.array([r['faces_seen'] for r in rows], np.int32),
        width=int(width), height=int(height), fps=float(info.fps), first=int(start))
