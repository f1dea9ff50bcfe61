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
Gesture metrics (numpy and scipy.signal only): what ``gesture evaluate`` reports.

Notation: p, g = predicted and ground-truth keypoints (T, J, 3) in metres at fps = 15, w the
per-frame confidence of a keypoint (or a face frame) in [0, 1]. A metric without any data to
measure (all weights 0, a constant signal, no beats) is None, never a made-up number.

* ``masked_l1``: body / hand L1 = sum_{t,j,c} w_tj |p_tjc - g_tjc| / (3 sum_{t,j} w_tj): mean
  absolute coordinate error in metres, tracker-lost keypoints excluded.
* ``masked_l2``: face L2 = sum_{t,k} w_t (p_tk - g_tk)^2 / (52 sum_t w_t): mean squared error
  of the blendshape weights, ``confidence_face``-masked.
* Lip sync: ``analysis.pearson`` r of the predicted ``jawOpen`` with the ground-truth jaw and
  with ``analysis.loudness_db`` (:mod:`gesture_node.audio.analysis`).
* ``beat_consistency`` (BC): motion beats m_i = local minima of the mean speed of the 6 arm
  joints (shoulders, elbows, wrists) and the 42 hand keypoints (central differences, minima of
  prominence >= 0.02 m/s, refined to sub-frame time by a parabola through three samples);
  audio beats a_j = spectral-flux onsets of the 16 kHz audio (``analysis.audio_onsets``).
  BC = mean_i exp(-min_j (m_i - a_j)^2 / (2 sigma^2)), sigma = 0.1 s: the variant of Li et al.
  (AIST++, ICCV 2021), averaging over the motion beats, so motion that stops only where
  speech has no onset scores low. (Averaging over the audio onsets instead rewards motion that
  has minima everywhere.) None without motion beats or audio onsets.
* ``l1_diversity`` (L1div, Li et al., Audio2Gestures, ICCV 2021): mean_{t,j,c} |x_tjc - x̄_jc|
  with x̄ the clip's mean pose, over the body and hand keypoints: how far the motion moves
  away from its average pose (0 for a constant pose).
* ``mean_jerk``: mean over frames and keypoints of |x'''| (m/s³), x''' = the third finite
  difference (x_{t+3} - 3 x_{t+2} + 3 x_{t+1} - x_t) fps³, |.| the 3-D norm; exact for cubics.
* ``bone_length_error``: per frame, e_t = max_b |L_tb - L_b| / L_b over the 12 body bones, L_b
  the canonical skeleton's (``skeleton.REST_BONE_LENGTHS``). The product target: no frame more
  than 20 % off (``frames_over``).
* ``rest_times``: pauses = runs of frames quieter than -45 dBFS lasting more than 0.5 s that
  follow speech; for each, the time from the pause's first frame until the body's mean joint
  distance to ``skeleton.rest_body()`` is below 0.05 m. A pause that ends (or a clip that ends)
  before that gives no time and counts as not reached.
* ``self_shift_scores`` / ``self_shift_ratio``: BC of the motion against its own speech
  divided by the mean BC of the same motion beats shifted in time by ±1, ±1.5, ... ±5.5 s
  (``SELF_SHIFTS_S``, cyclically within the clip) against the same speech. 1.0 = chance: the
  motion is no more in time with its speech than with speech seconds away; it cannot be
  raised by adding motion beats everywhere (that raises both terms). Several clips are laid
  end to end first (``pooled_self_shift_scores``); the bootstrap resamples motion beats.
* ``margin_share``: a student's share of its teacher's margin over chance on the same speech,
  (r_s - 1) / (r_t - 1) of the two self-shift ratios; its interval resamples each motion's
  beats independently (they are different motions).
* ``head_motion``: the head's rotation (``head_rotation``, axis-angle) relative to the torso:
  the standard deviation (degrees) of each axis-angle component over the clip, and the mean
  angular speed (degrees/s) of the frame-to-frame rotation.
* ``hand_space``: where the wrists are while speaking, relative to the pelvis: the share of
  (speech frame, hand) pairs whose wrist is at least ``FRONT_ABOVE_HIPS_M`` above the hips
  and in front of the torso (x > 0; "the hands in front of the torso"), and the height /
  lateral distributions.
* ``bootstrap_ci``: percentile bootstrap (2000 resamples, seed 0) of a mean, e.g. BC over
  pooled motion beats: the interval that says whether two BC values differ at all.
* ``frechet_distance`` (FGD with motion-encoder features, Yoon et al. 2020):
  |mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a S_b)^(1/2)) of Gaussians fitted to two feature sets.
"""

import numpy as np
from scipy.signal import find_peaks

from gesture_node import frames
from gesture_node import skeleton

BC_SIGMA = 0.1                  # s, beat consistency tolerance
SELF_SHIFTS_S = tuple(0.5 * k for k in range(2, 12))   # 1.0 .. 5.5 s, the self-shift ratio
BEAT_PROMINENCE = 0.02          # m/s, smallest speed dip that counts as a motion beat
HEAD_GRID_HZ = 50.0             # the head's angles are resampled to this grid for its beats
HEAD_BEAT_PROMINENCE = 0.1      # of the 95th-percentile head speed: a head beat's speed dip
SILENCE_DB = -45.0              # quieter frames are silence (speech is at -20 dBFS)
MIN_PAUSE_S = 0.5
REST_EPSILON = 0.05             # m, mean body-joint distance that counts as "at rest"
REST_TARGET_S = 0.5             # the product target: at rest within 0.5 s of a pause's start
BONE_TOLERANCE = 0.2            # the product target: no bone more than 20 % off
FRONT_ABOVE_HIPS_M = 0.10       # a wrist this far above the hips is in front of the torso
HEIGHT_BINS_M = (0.0, 0.10, 0.25, 0.45)    # below hips | hips | belly | chest | shoulders up
LATERAL_BINS_M = (0.2, 0.3)                # inside the torso | at the shoulders | outside
ARM_JOINTS = tuple(frames.BODY[f'{side}_{joint}'] for side in frames.HAND_SIDES
                   for joint in ('shoulder', 'elbow', 'wrist'))


def keypoints(seq):
    """Body and hand keypoints of a GestureSequence as one (T, 13 + 42, 3) array (float64)."""
    t = len(seq)
    return np.concatenate([seq.body, seq.hands.reshape(t, -1, 3)], axis=1).astype(np.float64)


def masked_l1(pred, true, weights):
    """Mean |pred - true| over (T, J, 3) coordinates weighted by (T, J) weights; None if none."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    w = np.broadcast_to(np.asarray(weights, np.float64), pred.shape[:2])
    total = w.sum() * pred.shape[2]
    if total <= 0:
        return None
    return float((w[..., None] * np.abs(pred - true)).sum() / total)


def masked_l2(pred, true, weights):
    """Mean (pred - true)² over (T, K) values weighted per frame by (T,) weights; None if none."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    w = np.asarray(weights, np.float64)
    total = w.sum() * pred.shape[1]
    if total <= 0:
        return None
    return float((w[:, None] * (pred - true) ** 2).sum() / total)


def arm_speed(seq):
    """Mean speed (m/s) of the 6 arm joints and 42 hand keypoints per frame, (T,)."""
    t = len(seq)
    points = np.concatenate([seq.body[:, ARM_JOINTS], seq.hands.reshape(t, -1, 3)], axis=1)
    if t < 2:
        return np.zeros(t)
    velocity = np.gradient(points.astype(np.float64), axis=0) * seq.fps
    return np.linalg.norm(velocity, axis=-1).mean(axis=1)


def motion_beats(seq, prominence=BEAT_PROMINENCE):
    """Return the times (s) of the local minima of :func:`arm_speed`, to sub-frame precision."""
    speed = arm_speed(seq)
    idx, _ = find_peaks(-speed, prominence=prominence)
    times = []
    for i in idx:
        a, b, c = speed[i - 1], speed[i], speed[i + 1]
        curvature = a - 2.0 * b + c
        offset = 0.5 * (a - c) / curvature if curvature > 0 else 0.0
        times.append((i + float(np.clip(offset, -0.5, 0.5))) / seq.fps)
    return np.array(times)


def head_beats(times, angles, rate):
    """
    Return (times of the local minima of head angular speed, the speed in rad/s).

    ``angles``: (T, 3) head angles (rad) sampled at ``rate`` Hz at ``times``. A minimum counts
    when its prominence is at least HEAD_BEAT_PROMINENCE of the series' 95th-percentile speed,
    so a small head and a large one are each judged on their own scale; the stillest points
    between nods and turns are the head's beats, as speed minima are the arms'.
    """
    angles = np.asarray(angles, np.float64)
    times = np.asarray(times, np.float64)
    if len(angles) < 3:
        return np.zeros(0), np.zeros(len(angles))
    speed = np.linalg.norm(np.gradient(angles, axis=0), axis=1) * rate
    if np.percentile(speed, 95) <= 0:
        return np.zeros(0), speed
    idx, _ = find_peaks(-speed, prominence=HEAD_BEAT_PROMINENCE * np.percentile(speed, 95))
    return times[idx], speed


def resample(times, values, grid):
    """Interpolate (T, k) ``values`` sampled at ``times`` linearly onto ``grid``: (G, k)."""
    values = np.asarray(values, np.float64)
    return np.stack([np.interp(grid, times, values[:, j]) for j in range(values.shape[1])], 1)


def head_beat_times(seq):
    """Return the head beats (s) of a GestureSequence: :func:`head_beats` at HEAD_GRID_HZ."""
    r = np.asarray(seq.head_rotation, np.float64)
    if len(r) < 2:
        return np.zeros(0)
    times = np.arange(len(r)) / seq.fps
    grid = np.arange(0.0, times[-1], 1.0 / HEAD_GRID_HZ)
    return head_beats(grid, resample(times, r, grid), HEAD_GRID_HZ)[0]


def beat_scores(motion_times, audio_times, sigma=BC_SIGMA):
    """Per motion beat: exp(-d² / (2 sigma²)), d = distance to the nearest audio beat."""
    m = np.asarray(motion_times, np.float64).reshape(-1)
    a = np.sort(np.asarray(audio_times, np.float64).reshape(-1))
    if m.size == 0 or a.size == 0:
        return np.zeros(0)
    d = np.min(np.abs(m[:, None] - a[None, :]), axis=1)
    return np.exp(-d ** 2 / (2.0 * sigma ** 2))


def beat_consistency(motion_times, audio_times, sigma=BC_SIGMA):
    """BC = mean of :func:`beat_scores`; None without motion beats or audio beats."""
    scores = beat_scores(motion_times, audio_times, sigma)
    return float(scores.mean()) if scores.size else None


def self_shift_scores(motion_times, audio_times, duration, shifts=SELF_SHIFTS_S,
                      sigma=BC_SIGMA):
    """
    Per motion beat: (its BC score, its mean BC score over the time shifts), two (n,) arrays.

    ``duration`` (s) is the clip's length: shifted beats wrap around it.
    """
    m = np.asarray(motion_times, np.float64).reshape(-1)
    own = beat_scores(m, audio_times, sigma)
    if own.size == 0 or duration <= 0:
        return np.zeros(0), np.zeros(0)
    offsets = np.concatenate([shifts, -np.asarray(shifts)])
    shifted = np.stack([beat_scores((m + s) % duration, audio_times, sigma) for s in offsets])
    return own, shifted.mean(axis=0)


def pooled_self_shift_scores(clips, shifts=SELF_SHIFTS_S, sigma=BC_SIGMA):
    """
    :func:`self_shift_scores` of several clips [(motion times, audio times, duration)].

    The clips are laid end to end on one time line, so that clips shorter than the shifts
    (a 3 s GRID sentence) are shifted against the other clips' speech, not onto themselves.
    """
    motion, audio, offset = [], [], 0.0
    for motion_times, audio_times, duration in clips:
        motion.append(np.asarray(motion_times, np.float64).reshape(-1) + offset)
        audio.append(np.asarray(audio_times, np.float64).reshape(-1) + offset)
        offset += float(duration)
    if not clips:
        return np.zeros(0), np.zeros(0)
    return self_shift_scores(np.concatenate(motion), np.concatenate(audio), offset, shifts,
                             sigma)


def self_shift_ratio(own, shifted, n=2000, level=0.95, seed=0):
    """
    Ratio sum(own) / sum(shifted) of per-beat scores and its bootstrap interval over beats.

    Return (ratio, (low, high)); (None, None) without beats or when the shifted sum is 0.
    """
    own, shifted = np.asarray(own, np.float64), np.asarray(shifted, np.float64)
    if own.size == 0 or shifted.sum() <= 0:
        return None, None
    rng = np.random.default_rng(seed)
    index = rng.integers(0, own.size, (n, own.size))
    ratios = own[index].sum(axis=1) / np.maximum(shifted[index].sum(axis=1), 1e-12)
    tail = 50.0 * (1.0 - level)
    return (float(own.sum() / shifted.sum()),
            (float(np.percentile(ratios, tail)), float(np.percentile(ratios, 100.0 - tail))))


def margin_share(student, teacher, n=2000, level=0.95, seed=0):
    """
    Share (r_s - 1) / (r_t - 1) of the teacher's margin that a student keeps, with its interval.

    ``student`` and ``teacher`` are (own, shifted) per-beat score arrays
    (:func:`self_shift_scores`) of two motions on the same speech. The bootstrap resamples
    each motion's beats on its own; replicates where the teacher has no margin (r_t <= 1) are
    left out. Return (share, (low, high)); (None, None) without beats or when the teacher
    itself is at or below chance.
    """
    (s_own, s_shift), (t_own, t_shift) = [(np.asarray(a, np.float64), np.asarray(b, np.float64))
                                          for a, b in (student, teacher)]
    if (s_own.size == 0 or t_own.size == 0 or s_shift.sum() <= 0 or t_shift.sum() <= 0
            or t_own.sum() <= t_shift.sum()):
        return None, None
    share = (s_own.sum() / s_shift.sum() - 1.0) / (t_own.sum() / t_shift.sum() - 1.0)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, s_own.size, (n, s_own.size))
    j = rng.integers(0, t_own.size, (n, t_own.size))
    student_r = s_own[i].sum(axis=1) / np.maximum(s_shift[i].sum(axis=1), 1e-12)
    teacher_r = t_own[j].sum(axis=1) / np.maximum(t_shift[j].sum(axis=1), 1e-12)
    keep = teacher_r > 1.0 + 1e-9
    shares = (student_r[keep] - 1.0) / (teacher_r[keep] - 1.0)
    if shares.size < n // 2:
        return float(share), None
    tail = 50.0 * (1.0 - level)
    return float(share), (float(np.percentile(shares, tail)),
                          float(np.percentile(shares, 100.0 - tail)))


def head_motion(seq):
    """Return (std (3,) degrees per axis-angle component, mean angular speed deg/s) of a seq."""
    from scipy.spatial.transform import Rotation
    r = np.asarray(seq.head_rotation, np.float64)
    if len(r) < 2:
        return np.zeros(3), 0.0
    rotations = Rotation.from_rotvec(r)
    steps = (rotations[1:] * rotations[:-1].inv()).magnitude()
    return np.degrees(r.std(axis=0)), float(np.degrees(steps.mean() * seq.fps))


def hand_space(seq, speaking):
    """
    Where the wrists are in the frames where ``speaking`` (T,) is true, relative to the pelvis.

    Return {'front': share of (frame, hand) pairs at least FRONT_ABOVE_HIPS_M above the hips
    and in front of the body, 'height': shares per HEIGHT_BINS_M bin, 'lateral': shares per
    LATERAL_BINS_M bin of |y|, 'height_median_m'}; None without speech frames.
    """
    speaking = np.asarray(speaking, bool)[:len(seq)]
    if not speaking.any():
        return None
    wrists = seq.body[:len(speaking)][speaking][:, [frames.BODY['left_wrist'],
                                                    frames.BODY['right_wrist']]]
    pelvis = seq.body[:len(speaking)][speaking][:, frames.BODY['pelvis']]
    rel = (wrists - pelvis[:, None]).reshape(-1, 3).astype(np.float64)
    height, lateral = rel[:, 2], np.abs(rel[:, 1])
    edges = np.concatenate([[-np.inf], HEIGHT_BINS_M, [np.inf]])
    sides = np.concatenate([[-np.inf], LATERAL_BINS_M, [np.inf]])
    return {'front': float(np.mean((height >= FRONT_ABOVE_HIPS_M) & (rel[:, 0] > 0.0))),
            'height': [float(v) for v in np.histogram(height, edges)[0] / len(height)],
            'lateral': [float(v) for v in np.histogram(lateral, sides)[0] / len(lateral)],
            'height_median_m': float(np.median(height))}


def l1_diversity(points):
    """L1div of (T, J, 3) keypoints: mean |x_t - mean pose| over coordinates; None if empty."""
    x = np.asarray(points, np.float64)
    if x.shape[0] == 0:
        return None
    return float(np.abs(x - x.mean(axis=0)).mean())


def mean_jerk(points, fps=frames.FPS):
    """Mean norm of the third time derivative (m/s³) of (T, J, 3) keypoints; None if T < 4."""
    x = np.asarray(points, np.float64)
    if x.shape[0] < 4:
        return None
    jerk = (x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]) * fps ** 3
    return float(np.linalg.norm(jerk, axis=-1).mean())


def bone_length_error(body, reference=skeleton.REST_BONE_LENGTHS):
    """Per frame, the largest relative bone-length deviation from ``reference``, (T,)."""
    lengths = skeleton.bone_lengths(np.asarray(body, np.float64))
    return np.max(np.abs(lengths - reference) / reference, axis=-1)


def frames_over(errors, tolerance=BONE_TOLERANCE):
    """Fraction of frames whose error exceeds ``tolerance``; None without frames."""
    errors = np.asarray(errors)
    return float(np.mean(errors > tolerance)) if errors.size else None


def pauses(loudness, fps=frames.FPS, silence_db=SILENCE_DB, min_pause_s=MIN_PAUSE_S):
    """
    Return the [first, stop) frame runs below ``silence_db`` longer than ``min_pause_s``.

    Only runs that follow speech count (a clip's leading silence is not a pause).
    """
    quiet = np.asarray(loudness) < silence_db
    edges = np.flatnonzero(np.diff(np.concatenate([[0], quiet.astype(np.int8), [0]])))
    runs = zip(edges[::2], edges[1::2])
    return [(int(a), int(b)) for a, b in runs if a > 0 and (b - a) / fps > min_pause_s]


def rest_distance(body):
    """Mean distance (m) of the 13 body joints from the canonical rest pose, per frame."""
    return np.linalg.norm(np.asarray(body, np.float64) - skeleton.rest_body(), axis=-1).mean(-1)


def rest_times(body, loudness, fps=frames.FPS, epsilon=REST_EPSILON):
    """
    For each pause of ``loudness``: seconds until the body is within ``epsilon`` of rest.

    Returns (times of the pauses where rest was reached, number of pauses).
    """
    distance = rest_distance(body)
    found, spans = [], pauses(loudness, fps)
    for first, stop in spans:
        at_rest = np.flatnonzero(distance[first:stop] < epsilon)
        if at_rest.size:
            found.append(at_rest[0] / fps)
    return found, len(spans)


def rest_in_time(times, n_pauses, limit_s=REST_TARGET_S):
    """Fraction of ``n_pauses`` whose rest time (of ``times``) is at most ``limit_s``; or None."""
    return sum(t <= limit_s for t in times) / n_pauses if n_pauses else None


def _sqrtm_psd(s):
    """Square root of a symmetric positive semi-definite matrix (eigenvalues clipped at 0)."""
    values, vectors = np.linalg.eigh((s + s.T) / 2.0)
    return (vectors * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T


def frechet_distance(a, b):
    """Fréchet distance of Gaussians fitted to feature sets a (N, D) and b (M, D); N, M >= 2."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or min(len(a), len(b)) < 2:
        raise ValueError(f'frechet_distance: need (N, D) and (M, D) with N, M >= 2, got '
                         f'{a.shape} and {b.shape}')
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    s_a, s_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root_a = _sqrtm_psd(s_a)
    # tr (S_a S_b)^(1/2) = tr (S_a^(1/2) S_b S_a^(1/2))^(1/2), a symmetric PSD product
    cross = np.trace(_sqrtm_psd(root_a @ s_b @ root_a))
    value = float(((mu_a - mu_b) ** 2).sum() + np.trace(s_a) + np.trace(s_b) - 2.0 * cross)
    return max(value, 0.0)


def bootstrap_ci(values, n=2000, level=0.95, seed=0):
    """Percentile bootstrap interval of the mean of ``values``: (low, high); None if empty."""
    x = np.asarray(values, np.float64).reshape(-1)
    if x.size == 0:
        return None
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (n, x.size))].mean(axis=1)
    tail = 50.0 * (1.0 - level)
    return float(np.percentile(means, tail)), float(np.percentile(means, 100.0 - tail))
