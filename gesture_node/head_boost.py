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
The head's phrase-scale motion given back: a band boost of the head rotation, causal.

A network trained to regress its teacher keeps what the audio predicts and averages the rest
away. The teacher turns and tilts the head per phrase by amounts the audio only partly
predicts, so the student's head moves a third to a half as far (the model card's head rows).
As statistical speech synthesis gives back the variance its model averages away (global
variance, Toda & Tokuda 2007), :class:`HeadBoost` adds to the head rotation r a band of its own
slow motion, per axis:

    y = r + gain * (f - s),  f an exponential moving average of r (1 s), s one of f (4 s)

with one rule: s never lags a head coming back towards rest (where f is nearer rest than s, on
the same side, s takes f's value). So a still head, at rest or not, stays where it is; motion
away from rest over a phrase is enlarged, the return to rest is the network's own (a plain band
would swing the head past rest when speech stops: 10° of yaw half a second into a pause on
Reachy Mini); nods (well under a second) pass nearly as they are. Where the model reads the
prosody channels, their speech flag gates the boost (followed over GATE_S): in a pause the
head is the network's own within half a second. The gains come from the
model card's ``head_boost`` (``gesture boost-head`` chooses them so that the head's spread per
axis is the teacher's on validation speech). The head keypoints (head_center, head_top) turn
with the rotation about the neck, in the chest's frame, so keypoints and rotation agree and
every bone keeps its length. Causal and stateful: one push gives the same frames as the same
rows pushed in any blocks.
"""

import math

import numpy as np

from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError
from gesture_node.geometry import axis_angle_matrices

BAND_S = (1.0, 4.0)       # time constants (s) of the fast and slow averages
GATE_S = 0.15             # the speech gate follows the speech flag with this time constant
MAX_GAIN = 6.0            # a card's head-boost gain per axis at most

HEAD_COLUMNS = slice(frames.N_BODY * 3, frames.BODY_DIM)     # head rotation in a body row
_HEAD_POINTS = [frames.BODY['head_center'], frames.BODY['head_top']]


def check_gain(gain, where='head boost'):
    """Return ``gain`` as a (3,) float array (roll, pitch, yaw axes), or raise GestureError."""
    try:
        values = np.asarray(gain, np.float64).reshape(-1)
    except (TypeError, ValueError):
        values = np.zeros(0)
    if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values < 0) \
            or np.any(values > MAX_GAIN):
        raise GestureError(f'{where}: gain must be three numbers from 0 to {MAX_GAIN:g} (one '
                           f'per head axis), not {gain!r}')
    return values


def check_band(band_s, where='head boost'):
    """Return ``band_s`` as (fast, slow) seconds, 0 < fast < slow <= 60, or raise GestureError."""
    try:
        fast, slow = (float(v) for v in band_s)
    except (TypeError, ValueError):
        fast = slow = math.nan
    if not (math.isfinite(fast) and math.isfinite(slow) and 0.0 < fast < slow <= 60.0):
        raise GestureError(f'{where}: band must be two time constants 0 < fast < slow <= 60 s, '
                           f'not {band_s!r}')
    return fast, slow


def turn_head_points(points, old, new):
    """
    Return (n, 13, 3) keypoints with head_center and head_top turned from ``old`` to ``new``.

    ``old``, ``new``: (n, 3) head rotations relative to the chest (axis-angle); the head points
    turn about the neck by chest * R(new) * R(old)^T * chest^T.
    """
    points = np.array(points, np.float64)
    chest = skeleton.chest_frames(points)
    turn = (chest @ axis_angle_matrices(new) @ np.swapaxes(axis_angle_matrices(old), 1, 2)
            @ np.swapaxes(chest, 1, 2))
    neck = points[:, frames.BODY['neck']][:, None]
    arm = points[:, _HEAD_POINTS] - neck
    points[:, _HEAD_POINTS] = neck + np.einsum('nij,nkj->nki', turn, arm)
    return points


class HeadBoost:
    """y = r + gain (f - s) on the head rotation of decoder body rows; f, s start at the first."""

    def __init__(self, gain, band_s=BAND_S, fps=frames.FPS):
        self.gain = check_gain(gain)
        self.band_s = check_band(band_s)
        self.alpha = np.array([1.0 - math.exp(-1.0 / (s * fps)) for s in self.band_s])
        self.gate_alpha = 1.0 - math.exp(-1.0 / (GATE_S * fps))
        self._averages = None                      # (2, 3): fast and slow, after the last row
        self._gate = None                          # the speech gate after the last row

    def push(self, body, speaking=None):
        """
        Boost (n, BODY_DIM) body rows (keypoints, then head rotation); return n rows.

        ``speaking``: (n,) speech flags of the same frames (the prosody channels' ``speech``),
        or None (no flags: always on).
        """
        body = np.asarray(body)
        if body.ndim != 2 or body.shape[1] != frames.BODY_DIM:
            raise GestureError(f'head boost: expected body rows of shape (T, {frames.BODY_DIM}),'
                               f' got {body.shape}')
        dtype = body.dtype if np.issubdtype(body.dtype, np.floating) else np.float64
        rows = body.astype(np.float64)
        head = rows[:, HEAD_COLUMNS]
        boosted = head + self.gain * self.term(head, speaking)
        out = rows.copy()
        out[:, HEAD_COLUMNS] = boosted
        n = len(rows)
        out[:, :frames.N_BODY * 3] = turn_head_points(
            rows[:, :frames.N_BODY * 3].reshape(n, frames.N_BODY, 3), head, boosted).reshape(n, -1)
        return out.astype(dtype)

    def band(self, head):
        """
        Advance the averages over (n, 3) head rotations; return their (n, 3) band f - s.

        s is the slow average of f, except that it never lags a head coming back: where f is
        nearer rest (0) than s on the same side, s takes f's value. So only motion away from
        rest is enlarged, and the head returns to rest as soon as the network returns it.
        """
        head = np.asarray(head, np.float64).reshape(-1, 3)
        if len(head) and self._averages is None:
            self._averages = np.repeat(head[:1], 2, axis=0)
        band = np.empty_like(head)
        fast, slow = self._averages              # views: updated in place
        for t, r in enumerate(head):        # a loop: the runtime does not load scipy.signal
            fast += self.alpha[0] * (r - fast)
            slow += self.alpha[1] * (fast - slow)
            back = (np.abs(fast) < np.abs(slow)) & (fast * slow > 0)
            slow[back] = fast[back]
            band[t] = fast - slow
        return band

    def term(self, head, speaking=None):
        """
        Advance the state over (n, 3) head rotations; return what one gain adds: gate * band.

        The gate follows the speech flags (an average over GATE_S), so the boost fades within
        half a second after speech stops and the head rests where the network rests it.
        """
        band = self.band(head)
        if speaking is None:
            return band
        flags = np.asarray(speaking, np.float64).reshape(-1)
        if len(flags) != len(band):
            raise GestureError(f'head boost: {len(flags)} speech flags for {len(band)} frames')
        gate = np.empty(len(flags))
        for t, flag in enumerate(flags):
            self._gate = flag if self._gate is None else (
                self._gate + self.gate_alpha * (flag - self._gate))
            gate[t] = self._gate
        return gate[:, None] * band

    def push_parts(self, body, hands, speaking=None):
        """Boost (n, 42) body rows; the (n, 126) hands pass as they are. Return (body, hands)."""
        return self.push(body, speaking), hands

    def flush(self):
        """Nothing is held back; reset for a new stream."""
        self._averages = None
        self._gate = None
