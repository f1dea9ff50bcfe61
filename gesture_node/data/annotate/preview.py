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
``gesture annotate --preview OUT.mp4``: what the trackers saw beside what the clips hold.

Left, the input video with MediaPipe's 2D tracks drawn over it (upper-body pose in orange, the
person's left hand in green, right hand in blue; lost parts are not drawn). Right, the abstract
3D character of :class:`gesture_node.render.scene.Renderer` playing the clips that were kept, at
their
place in the video (the rest pose, greyed caption "dropped", where no clip covers the time).
Both panels have the same height (:data:`HEIGHT`); the video is 30 fps with the original sound.
"""

import math

import numpy as np
from PIL import Image

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.audio import io
from gesture_node.data.annotate import extract
from gesture_node.render import drawing
from gesture_node.render import scene
from gesture_node.render import video

HEIGHT = 360
POSE_LINES = ((11, 12), (11, 13), (13, 15), (12, 14), (14, 16), (11, 23), (12, 24), (23, 24),
              (0, 2), (0, 5), (2, 7), (5, 8), (9, 10))
HAND_LINES = tuple((frames.HAND[a], frames.HAND[b]) for a, b in frames.HAND_BONES)
BODY_BGR = (40, 140, 255)
HAND_BGR = ((80, 200, 60), (255, 140, 40))      # left, right
TEXT_BGR = (255, 255, 255)


def full_sequence(parts, duration):
    """Return a 15 Hz sequence over [0, duration] s: the clips at their times, rest elsewhere."""
    n = max(1, int(math.ceil(duration * frames.FPS - 1e-6)))
    seq = skeleton.rest_sequence(n)
    covered = np.zeros(n, bool)
    for part in parts:
        k = int(round(part.start * frames.FPS))
        m = max(0, min(len(part.sequence), n - k))
        for name, values in part.sequence.arrays().items():
            getattr(seq, name)[k:k + m] = values[:m]
        covered[k:k + m] = True
    return seq, covered


class PreviewFrames:
    """The side-by-side frames of the preview, the interface video.write_video reads."""

    def __init__(self, info, tracks, parts, height=HEIGHT):
        _, self.cv2 = extract.import_mediapipe()
        self.tracks = tracks
        duration = float(tracks.times[-1]) + 1.0 / tracks.fps
        seq, self.covered = full_sequence(parts, duration)
        scale = height / max(1, info.height)
        self.left_size = (2 * int(round(info.width * scale / 2)), 2 * int(round(height / 2)))
        self.renderer = scene.Renderer(seq, size=(2 * int(round(height * 8 / 9)),
                                                  self.left_size[1]))
        self.fps = self.renderer.fps
        self.size = (self.left_size[0] + self.renderer.size[0], self.left_size[1])
        self.capture = self.cv2.VideoCapture(info.path)
        self._index, self._image = -1, None

    def __len__(self):
        """Return the number of output frames."""
        return len(self.renderer)

    def _video_frame(self, t):
        """Return the decoded frame nearest to time ``t`` (audio clock), reading forwards only."""
        times = self.tracks.times
        target = int(np.clip(np.searchsorted(times, t - 0.5 / self.tracks.fps), 0,
                             len(times) - 1))
        while self._index < target:
            ok, bgr = self.capture.read()
            if not ok:
                break
            self._index += 1
            self._image = bgr
        if self._image is None:
            return np.zeros((self.left_size[1], self.left_size[0], 3), np.uint8), None
        image = self.cv2.resize(self._image, self.left_size, interpolation=self.cv2.INTER_AREA)
        return image, min(self._index, len(times) - 1)

    def _draw(self, image, i):
        cv2 = self.cv2
        w, h = self.left_size
        tr = self.tracks

        def pixel(p):
            return int(round(p[0] * w)), int(round(p[1] * h))

        pose = tr.pose_image[i]
        if np.isfinite(pose).all():
            for a, b in POSE_LINES:
                cv2.line(image, pixel(pose[a]), pixel(pose[b]), BODY_BGR, 2, cv2.LINE_AA)
            for a in {a for line in POSE_LINES for a in line}:
                cv2.circle(image, pixel(pose[a]), 3, BODY_BGR, -1, cv2.LINE_AA)
        for hand, color in zip(tr.hands_image[i], HAND_BGR):
            if np.isfinite(hand).all():
                for a, b in HAND_LINES:
                    cv2.line(image, pixel(hand[a]), pixel(hand[b]), color, 1, cv2.LINE_AA)

    def frame(self, k):
        """Output frame ``k`` as an RGB PIL image."""
        cv2 = self.cv2
        t = k / self.fps
        image, i = self._video_frame(t)
        if i is not None:
            self._draw(image, i)
        cv2.putText(image, f'MediaPipe  {t:5.2f} s', (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    TEXT_BGR, 1, cv2.LINE_AA)
        left = Image.fromarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        right = self.renderer.frame(k)
        k15 = min(int(round(t * frames.FPS)), len(self.covered) - 1)
        caption = 'clip (15 Hz)' if self.covered[k15] else 'dropped'
        canvas = Image.new('RGB', self.size)
        canvas.paste(left, (0, 0))
        canvas.paste(right, (self.left_size[0], 0))
        out = np.asarray(canvas).copy()
        cv2.putText(out, caption, (self.left_size[0] + 8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (60, 60, 60) if self.covered[k15] else (160, 160, 160), 1, cv2.LINE_AA)
        return Image.fromarray(out)

    def close(self):
        """Release the video."""
        self.capture.release()


def write_preview(info, tracks, parts, out, progress=True, height=HEIGHT):
    """Write the preview video of one annotated video to ``out`` (.mp4); return frames/s."""
    composer = PreviewFrames(info, tracks, parts, height)
    try:
        seconds = len(composer) / composer.fps
        samples, rate = io.load_audio(info.path, target_rate=drawing.AUDIO_RATE,
                                      normalize=False)
        sound = (video.match_audio(samples, rate, seconds, info.path), rate)
        return video.write_video(composer, out, sound, progress=progress)
    finally:
        composer.close()
