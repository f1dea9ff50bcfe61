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
The motion teacher: procedural body, head, hand and face motion aligned to synthetic speech.

It is a teacher, not ground truth: a fixed set of rules from the gesture literature
(McNeill's beats, Kendon's gesture phases, Cohen-Massaro coarticulation), evaluated on the
speech's own timing. All numbers below are module constants and go into dataset.json.

* Skeleton: the canonical rest pose of gesture_node.skeleton scaled by the clip's body size
  (x0.92..1.08). Everything is animated as joint rotations and forward kinematics (pelvis ->
  spine -> neck -> head / shoulders -> elbows -> wrists), so bone lengths are exact; hands
  follow the wrist in the forearm's orientation (plus pronation and wrist flexion) and the
  fingers bend by one curl angle (skeleton.hand_pose).
* Rest in silence: speech intervals are the non-pause phonemes, merged across pauses shorter
  than ``MERGE_GAP_S``. An activation eases in over ``PREPARE_S`` before an interval and out
  over ``RELEASE_S`` after it (smoothstep), and multiplies every speech-driven motion, so the
  body is back at rest at most 0.45 s after speech stops. Idle sway (two sinusoids of the
  torso, < 1 degree) and breathing (chest pitch and shoulder lift at 0.2-0.3 Hz) never stop.
* Gesture space: per phrase the arms lift into a hold (shoulder flexion, abduction, elbow
  flexion, internal rotation, supination) whose height is drawn from the style; the idle hand
  of one-handed styles holds lower. While speaking the hold drifts slowly (smoothed noise of
  ``DRIFT_DEG``), as real hands wander between beats. The sizes were raised in 2026-12 after
  the first teacher moved the arms at 0.30 m/s mean (keypoint L1div 0.044) against 0.71 m/s
  (0.11) for the BEAT2 speaker.
* Beats: on vowels with primary lexical stress (espeak-ng's lexicon), at most one per
  ``min_gap`` and with the style's probability: preparation (hand rises, peak 150 ms before
  the apex), stroke (fast down to the apex), retraction (back to the hold within 300 ms). The
  apex lies 0-100 ms BEFORE the vowel onset; amplitude is proportional to the loudness at the
  onset; the hand(s) follow the style's handedness; hands open during the stroke and relax
  (skeleton's 15 degree curl) otherwise.
* Head: nods (pitch down and back, 6 degrees x strength) on pitch accents, i.e. local maxima of
  the f0 contour of an autocorrelation pitch tracker more than 2 semitones above the clip's
  median, at most one per 0.5 s; per-phrase tilt and turn; brows rise on accents.
* Face: visemes (gesture_node.data.synth.visemes) from the phonemes; jawOpen is 0.55 x the viseme
  jaw + 0.45 x the loudness envelope, so it follows the audio; blinks are a Poisson process
  (``blink_rate`` per minute, 150 ms each, closing 50 ms, opening 100 ms); a per-clip smile
  with slow drift; gaze saccades every 0.8-3 s.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from gesture_node import frames, skeleton
from gesture_node.data.synth import visemes

MERGE_GAP_S = 0.6         # pauses shorter than this keep the gesture hold
PREPARE_S = 0.4           # activation rises over this before speech
RELEASE_S = 0.45          # ... and falls to rest over this after speech
APEX_LEAD_S = (0.0, 0.1)  # stroke apex this long before the stressed vowel's onset
STROKE_DEG = 20.0         # elbow: stroke extension at amplitude 1
PREPARE_DEG = 28.0        # elbow: preparation lift at amplitude 1
DRIFT_DEG = (8.0, 6.0, 12.0, 15.0)  # hold drift while speaking: flex, abduct, elbow, supinate
DRIFT_SIGMA_S = 0.5       # Gaussian smoothing of the drift (slow wandering of the hands)
NOD_DEG = 6.0
ACCENT_SEMITONES = 2.0
BLINK_S = (0.05, 0.1)     # closing, opening
REST_CURL = np.radians(15.0)
OPEN_CURL = np.radians(2.0)


@dataclass(frozen=True)
class Style:
    """How a speaker gestures: beat rate and size, handedness, head activity, blinking."""

    name: str
    beat_prob: float      # chance that a stressed vowel gets a beat
    amplitude: float      # stroke size (1 = STROKE_DEG at the elbow)
    min_gap: float        # seconds between beats
    hold: tuple           # gesture-space height range per phrase (0 rest .. 1 high)
    both_hands: float     # chance that a beat uses both hands
    dominant: str         # 'left' or 'right'
    dominance: float      # chance that a one-hand beat uses the dominant hand
    idle_hold: float      # hold height of the non-dominant hand, relative
    head: float           # nod / tilt gain
    blink_rate: float     # blinks per minute


STYLES = {
    'calm': Style('calm', 0.5, 0.6, 0.55, (0.3, 0.6), 0.15, 'right', 0.6, 0.8, 0.7, 13.0),
    'energetic': Style('energetic', 0.9, 1.2, 0.3, (0.6, 1.0), 0.45, 'right', 0.5, 1.0, 1.2,
                       17.0),
    'right_handed': Style('right_handed', 0.75, 0.9, 0.4, (0.4, 0.9), 0.08, 'right', 0.92, 0.35,
                          1.0, 15.0),
    'left_handed': Style('left_handed', 0.75, 0.9, 0.4, (0.4, 0.9), 0.08, 'left', 0.92, 0.35,
                         1.0, 15.0),
}

SIDES = {'left': 1.0, 'right': -1.0}     # sign of y for each side


def rules():
    """Return the teacher's rules and constants as a JSON-able dict (for dataset.json)."""
    return {
        'kind': 'procedural teacher (rules), not ground truth',
        'skeleton': 'gesture_node.skeleton rest pose x body size 0.92..1.08; joint angles + '
                    'forward kinematics, exact bone lengths; hands by skeleton.hand_pose',
        'rest': f'speech intervals merged across pauses < {MERGE_GAP_S} s; activation eases in '
                f'{PREPARE_S} s before and out {RELEASE_S} s after speech (smoothstep); idle '
                'sway < 1 deg and breathing 0.2-0.3 Hz continue in silence',
        'beats': f'on primary-stressed vowels (espeak-ng lexicon); preparation, stroke with apex '
                 f'{APEX_LEAD_S[0]}-{APEX_LEAD_S[1]} s before the vowel onset, retraction '
                 f'0.3 s; elbow lift {PREPARE_DEG} deg / stroke {STROKE_DEG} deg x amplitude; '
                 'amplitude proportional to loudness; hands open on strokes',
        'head': f'nods {NOD_DEG} deg x strength on pitch accents (f0 local maxima > '
                f'{ACCENT_SEMITONES} semitone over the median, autocorrelation tracker); '
                'per-phrase tilt and turn; brow raises on accents',
        'face': 'Cohen-Massaro coarticulated visemes; jawOpen = 0.55 viseme + 0.45 loudness; '
                'Poisson blinks of 150 ms; smile with slow drift; gaze saccades',
        'styles': {name: vars(style) for name, style in STYLES.items()},
    }


# --- audio analysis -------------------------------------------------------------------------

def loudness_envelope(audio, rate, n_frames, fps=frames.FPS):
    """Return the RMS of ``audio`` in a 1/fps window centred on each frame time, (n_frames,)."""
    x = np.asarray(audio, np.float64)
    half = int(round(rate / fps / 2))
    centres = np.round(np.arange(n_frames) * rate / fps).astype(int)
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    lo = np.clip(centres - half, 0, x.size)
    hi = np.clip(centres + half, 0, x.size)
    return np.sqrt((c[hi] - c[lo]) / np.maximum(hi - lo, 1))


def pitch_track(audio, rate, hop_s=0.01, fmin=70.0, fmax=400.0, window_s=0.04):
    """
    Autocorrelation pitch tracker: return (f0 Hz, voiced mask), one value per ``hop_s``.

    Each 40 ms Hann-windowed frame's autocorrelation is normalised by the window's own
    (Boersma 1993); f0 is the peak of the shortest run of lags within [1/fmax, 1/fmin]
    whose correlation is at least 0.9 of the best (against octave errors), refined by
    parabolic interpolation. A
    frame is voiced when that correlation exceeds 0.5 and its level is within 35 dB of the
    loudest frame. Frame i is centred on i * hop_s.
    """
    x = np.asarray(audio, np.float64)
    win = int(round(window_s * rate))
    hop = int(round(hop_s * rate))
    n = int(np.ceil(x.size / hop))
    padded = np.pad(x, (win // 2, win + n * hop - x.size))
    frames_ = np.lib.stride_tricks.sliding_window_view(padded, win)[::hop][:n]
    frames_ = frames_ - frames_.mean(axis=1, keepdims=True)
    w = np.hanning(win)
    size = 1 << int(np.ceil(np.log2(2 * win)))
    acf = np.fft.irfft(np.abs(np.fft.rfft(frames_ * w, size)) ** 2, size)[:, :win]
    wacf = np.fft.irfft(np.abs(np.fft.rfft(w, size)) ** 2, size)[:win]
    energy = acf[:, 0]
    r = acf / np.maximum(energy[:, None], 1e-20) / (wacf / wacf[0])
    lo, hi = int(rate / fmax), min(win - 2, int(np.ceil(rate / fmin)))
    band = r[:, lo:hi + 1]
    best = band.max(axis=1)
    good = band >= 0.9 * best[:, None]
    # the peak of the first run of lags within 90 % of the best (not the run's rising edge)
    after = np.arange(band.shape[1]) >= np.argmax(good, axis=1)[:, None]
    run = after & good & ~(np.cumsum(after & ~good, axis=1) > 0)
    lag = np.argmax(np.where(run, band, -np.inf), axis=1)
    rows = np.arange(n)
    # parabolic refinement around the chosen lag
    k = np.clip(lag + lo, 1, win - 2)
    a, b, c = r[rows, k - 1], r[rows, k], r[rows, k + 1]
    denominator = a - 2 * b + c
    shift = np.divide(0.5 * (a - c), denominator, out=np.zeros(n),
                      where=np.abs(denominator) > 1e-12)
    f0 = rate / (k + np.clip(shift, -0.5, 0.5))
    level = 10 * np.log10(np.maximum(energy, 1e-20) / max(energy.max(), 1e-20))
    voiced = (b > 0.5) & (level > -35.0)
    return f0, voiced


def pitch_accents(f0, voiced, hop_s=0.01, min_gap_s=0.5):
    """Return [(time s, strength 0..1)] of f0 peaks > ACCENT_SEMITONES over the median."""
    if voiced.sum() < 10:
        return []
    st = np.full(f0.shape, -np.inf)
    st[voiced] = 12 * np.log2(f0[voiced] / np.median(f0[voiced]))
    reach = int(round(0.15 / hop_s))
    padded = np.pad(st, reach, constant_values=-np.inf)
    local_max = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1).max(axis=1)
    peaks = np.flatnonzero(voiced & (st >= local_max) & (st > ACCENT_SEMITONES))
    accents, last = [], -np.inf
    for i in peaks:
        t = i * hop_s
        if t - last >= min_gap_s:
            accents.append((t, float(np.clip((st[i] - ACCENT_SEMITONES) / 4.0, 0.25, 1.0))))
            last = t
    return accents


def speech_intervals(phonemes, merge_gap=MERGE_GAP_S):
    """Return [(start, end)] of speech (non-pause phonemes), merged across short pauses."""
    out = []
    for p in phonemes:
        if p.is_pause:
            continue
        if out and p.start - out[-1][1] < merge_gap:
            out[-1][1] = max(out[-1][1], p.end)
        else:
            out.append([p.start, p.end])
    return [tuple(i) for i in out]


# --- shapes ---------------------------------------------------------------------------------

def _smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def bump(t, start, peak, end):
    """Asymmetric raised-cosine pulse: 0 outside [start, end], 1 at ``peak``."""
    t = np.asarray(t, float)
    rise = 0.5 - 0.5 * np.cos(np.pi * np.clip((t - start) / (peak - start), 0, 1))
    fall = 0.5 + 0.5 * np.cos(np.pi * np.clip((t - peak) / (end - peak), 0, 1))
    return np.where(t <= peak, rise, fall) * ((t > start) & (t < end))


def _activation(t, start, end):
    """Gesture activation of one speech interval: 0 at rest, 1 while speaking."""
    return (_smoothstep((t - (start - PREPARE_S)) / PREPARE_S)
            * (1.0 - _smoothstep((t - end) / RELEASE_S)))


# --- the performance ------------------------------------------------------------------------

@dataclass
class Performance:
    """What the teacher did for one clip: the motion and the events it reacted to."""

    sequence: frames.GestureSequence
    beats: list          # (vowel onset s, apex s, amplitude, sides)
    accents: list        # (time s, strength)
    blinks: list         # time s
    intervals: list      # speech (start, end) s


def perform(phonemes, audio, rate, n_frames, style, body_scale, rng, fps=frames.FPS):
    """
    Run the teacher on one clip's speech; return a Performance.

    ``phonemes``: speech.Phoneme list on the clip's time line (s); ``audio``: the clip's mono
    audio at ``rate`` (loudness-normalised); ``style``: a Style; ``rng``: numpy Generator.
    """
    t = np.arange(n_frames) / fps
    rms = loudness_envelope(audio, rate, n_frames, fps)
    intervals = speech_intervals(phonemes)
    speaking = np.zeros(n_frames, bool)
    for a, b in intervals:
        speaking |= (t >= a) & (t < b)
    reference = np.percentile(rms[speaking], 95) if speaking.any() else max(rms.max(), 1e-9)
    loud = np.clip(rms / max(reference, 1e-9), 0.0, 1.0)
    f0, voiced = pitch_track(audio, rate)
    accents = pitch_accents(f0, voiced)

    phrase_h = np.array([_activation(t, a, b) for a, b in intervals]).reshape(-1, n_frames)
    h = phrase_h.max(axis=0) if intervals else np.zeros(n_frames)

    def per_phrase(values):
        """Blend (phrases, k) values by the phrases' activations: (T, k), 0 at rest."""
        values = np.asarray(values, float)
        if not intervals:
            return np.zeros((n_frames, values.shape[-1]))
        total = np.maximum(phrase_h.sum(axis=0), 1e-9)
        return (phrase_h.T @ values) / total[:, None] * h[:, None]

    beats = _choose_beats(phonemes, rms / max(reference, 1e-9), t, style, rng)
    arms = {side: _arm_angles(side, t, h, per_phrase, intervals, beats, style, rng)
            for side in SIDES}
    head = _head_angles(t, h, per_phrase, intervals, accents, style, rng)
    torso = _torso_angles(t, h, rng)
    body, hands = _forward_kinematics(body_scale, torso, head, arms)
    face, blinks = _face(phonemes, loud, t, accents, h, style, rng, n_frames, fps)
    head_rotation = Rotation.from_euler('xyz', head).as_rotvec()
    seq = frames.GestureSequence(body=body, head_rotation=head_rotation, hands=hands, face=face,
                                 fps=fps)
    return Performance(seq, beats, accents, blinks, intervals)


def _choose_beats(phonemes, loudness, t, style, rng):
    """Pick beat onsets among primary-stressed vowels; return (onset, apex, amp, sides)."""
    beats, last = [], -np.inf
    for p in phonemes:
        if p.stress != 2 or not visemes.is_vowel(p.name) or p.start - last < style.min_gap:
            continue
        if rng.random() >= style.beat_prob:
            continue
        loud = float(np.interp(p.start + 0.03, t, loudness))
        amplitude = style.amplitude * float(np.clip(loud, 0.2, 1.0)) * rng.uniform(0.8, 1.2)
        if rng.random() < style.both_hands:
            sides = ('left', 'right')
        else:
            other = 'left' if style.dominant == 'right' else 'right'
            sides = (style.dominant if rng.random() < style.dominance else other,)
        apex = p.start - rng.uniform(*APEX_LEAD_S)
        beats.append((p.start, apex, amplitude, sides))
        last = p.start
    return beats


def _arm_angles(side, t, h, per_phrase, intervals, beats, style, rng):
    """Return dict of (T,) joint angles (rad) of one arm: flex, abduct, twist, elbow, ..."""
    n = len(intervals)
    relative = 1.0 if style.both_hands > 0.3 or side == style.dominant else style.idle_hold
    level = rng.uniform(*style.hold, n) * relative
    hold = per_phrase(np.stack([
        level * np.radians(rng.uniform(20, 40, n)),     # shoulder flexion (forward)
        np.radians(6 + 10 * level),                     # abduction
        level * np.radians(rng.uniform(10, 25, n)),     # internal rotation
        level * np.radians(rng.uniform(45, 80, n)),     # elbow flexion
        level * np.radians(rng.uniform(-15, 45, n)),    # supination (palm up; < 0 down)
    ], axis=1).reshape(n, 5))
    up = np.zeros_like(t)
    down = np.zeros_like(t)
    open_ = np.zeros_like(t)
    for _, apex, amplitude, sides in beats:
        if side not in sides:
            continue
        tau = t - apex
        up += amplitude * bump(tau, -0.45, -0.15, 0.0)
        down += amplitude * bump(tau, -0.15, 0.0, 0.3)
        open_ = np.maximum(open_, min(1.0, amplitude) * bump(tau, -0.3, -0.02, 0.35))
    gate = h
    drift = relative * h[:, None] * np.radians(DRIFT_DEG) * _slow_noise(len(t), 4, rng)
    return {
        'flex': hold[:, 0] + drift[:, 0] + gate * np.radians(10 * up - 7 * down),
        'abduct': hold[:, 1] + drift[:, 1] + gate * np.radians(5 * up),
        'twist': hold[:, 2],
        'elbow': hold[:, 3] + drift[:, 2] + gate * np.radians(PREPARE_DEG * up
                                                              - STROKE_DEG * down),
        'supinate': hold[:, 4] + drift[:, 3],
        'wrist': gate * np.radians(-14 * up + 20 * down),
        'curl': REST_CURL - (REST_CURL - OPEN_CURL) * np.clip(gate * open_ + 0.3 * h, 0, 1),
    }


def _slow_noise(n, k, rng, fps=frames.FPS):
    """Return (n, k) unit-variance Gaussian noise smoothed over ``DRIFT_SIGMA_S``."""
    sigma = DRIFT_SIGMA_S * fps
    pad = int(4 * sigma)
    x = gaussian_filter1d(rng.standard_normal((n + 2 * pad, k)), sigma, axis=0)[pad:pad + n]
    return x / max(float(x.std()), 1e-9) if n > 1 else np.zeros((n, k))


def _head_angles(t, h, per_phrase, intervals, accents, style, rng):
    """Return (T, 3) head roll, pitch (nod, + = down), yaw in rad, relative to the torso."""
    n = len(intervals)
    tilt = per_phrase(np.stack([rng.uniform(-5, 5, n), rng.uniform(-2, 3, n),
                                rng.uniform(-8, 8, n)], axis=1).reshape(n, 3)) * style.head
    nod = np.zeros_like(t)
    for time, strength in accents:
        if rng.random() < 0.8:
            nod += strength * bump(t - time, -0.2, 0.0, 0.3)
    out = np.radians(tilt)
    out[:, 1] += np.radians(NOD_DEG * style.head) * h * nod
    return out


def _torso_angles(t, h, rng):
    """Return torso sway / lean (T, 3) rotvec about the pelvis, chest pitch and shrug (T,)."""
    f1, f2, fb = rng.uniform(0.07, 0.2), rng.uniform(0.07, 0.2), rng.uniform(0.2, 0.3)
    p1, p2, pb = rng.uniform(0, 2 * np.pi, 3)
    roll = np.radians(rng.uniform(0.3, 0.7)) * np.sin(2 * np.pi * f1 * t + p1)
    pitch = (np.radians(rng.uniform(0.3, 0.7)) * np.sin(2 * np.pi * f2 * t + p2)
             + np.radians(rng.uniform(0.5, 2.0)) * h)    # lean in while talking
    breath = np.sin(2 * np.pi * fb * t + pb)
    return {
        'sway': np.stack([roll, pitch, np.zeros_like(t)], axis=1),
        'chest': np.radians(0.4) * breath,
        'shrug': np.radians(0.8) * (0.5 + 0.5 * breath),
    }


# --- forward kinematics ---------------------------------------------------------------------

_CURL_GRID = np.linspace(0.0, np.radians(60.0), 241)
_HAND_BASIS = None


def _hand_basis():
    """Hand joint coordinates in the (along, across, palm) frame for every grid curl."""
    global _HAND_BASIS
    if _HAND_BASIS is None:
        e = np.eye(3)
        _HAND_BASIS = np.stack([skeleton.hand_pose(np.zeros(3), e[0], e[1], e[2], curl)
                                for curl in _CURL_GRID])
    return _HAND_BASIS


def _hand_points(curl):
    """(T, 21, 3) hand joints in hand-frame coordinates for (T,) curls (interpolated)."""
    basis = _hand_basis()
    x = np.clip(curl, _CURL_GRID[0], _CURL_GRID[-1]) / (_CURL_GRID[1] - _CURL_GRID[0])
    i = np.minimum(x.astype(int), len(_CURL_GRID) - 2)
    w = (x - i)[:, None, None]
    return basis[i] * (1 - w) + basis[i + 1] * w


def _about(axis, angle):
    """Rotations by (T,) angles about one fixed axis."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(np.asarray(angle, float)[:, None] * axis)


def _forward_kinematics(scale, torso, head, arms):
    """Return body (T, 13, 3) and hands (T, 2, 21, 3) from joint angles."""
    rest = skeleton.rest_body().astype(float) * scale
    j = frames.BODY
    n = len(head)
    body = np.repeat(rest[None], n, axis=0)
    r_torso = Rotation.from_rotvec(torso['sway'])
    r_upper = r_torso * _about((0, 1, 0), torso['chest'])
    body[:, j['spine']] = r_torso.apply(rest[j['spine']])
    neck = body[:, j['spine']] + r_upper.apply(rest[j['neck']] - rest[j['spine']])
    body[:, j['neck']] = neck
    r_head = r_upper * Rotation.from_euler('xyz', head)
    for name in ('head_center', 'head_top'):
        body[:, j[name]] = neck + r_head.apply(rest[j[name]] - rest[j['neck']])
    rest_hand_frame = np.array([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0)])   # along, across
    hands = np.zeros((n, 2, frames.N_HAND, 3))
    for k, side in enumerate(frames.HAND_SIDES):
        sign = SIDES[side]
        a = arms[side]
        sh, el, wr = (rest[j[f'{side}_{x}']] for x in ('shoulder', 'elbow', 'wrist'))
        upper_dir, fore_dir = el - sh, wr - el
        elbow_axis = np.cross(upper_dir, fore_dir)
        shoulder = neck + (r_upper * _about((1, 0, 0), sign * torso['shrug'])).apply(
            sh - rest[j['neck']])
        r_arm = (r_upper * _about((0, 1, 0), -a['flex']) * _about((1, 0, 0), sign * a['abduct'])
                 * _about(upper_dir, sign * a['twist']))
        elbow = shoulder + r_arm.apply(upper_dir)
        r_fore = r_arm * _about(elbow_axis, a['elbow'])
        wrist = elbow + r_fore.apply(fore_dir)
        r_hand = (r_fore * _about(fore_dir, -sign * a['supinate'])
                  * _about((1, 0, 0), -sign * a['wrist']))
        along, across = (r_hand.apply(v) for v in rest_hand_frame)
        palm = r_hand.apply((0.0, -sign, 0.0))
        basis = np.stack([along, across, palm], axis=2)        # (T, 3, 3) columns
        local = _hand_points(a['curl'])                         # (T, 21, 3)
        hands[:, k] = wrist[:, None] + scale * np.einsum('tij,tkj->tki', basis, local)
        body[:, j[f'{side}_shoulder']] = shoulder
        body[:, j[f'{side}_elbow']] = elbow
        body[:, j[f'{side}_wrist']] = wrist
    return body, hands


# --- face -----------------------------------------------------------------------------------

def _face(phonemes, loud, t, accents, h, style, rng, n_frames, fps):
    """Return (T, 52) blendshape weights and the blink times."""
    f = frames.FACE
    face = visemes.mouth_track(phonemes, n_frames, fps)
    face[:, f['jawOpen']] = 0.55 * face[:, f['jawOpen']] + 0.45 * loud ** 0.8
    duration = n_frames / fps
    blinks, time = [], rng.exponential(60.0 / style.blink_rate)
    while time < duration:
        centre = round(time * fps) / fps
        blinks.append(centre)
        time = centre + 0.3 + rng.exponential(60.0 / style.blink_rate)
    blink = np.zeros(n_frames)
    for c in blinks:
        blink = np.maximum(blink, bump(t, c - BLINK_S[0], c, c + BLINK_S[1]))
    for name in ('eyeBlinkLeft', 'eyeBlinkRight'):
        face[:, f[name]] = blink
    brow = np.zeros(n_frames)
    for time, strength in accents:
        if rng.random() < 0.6:
            brow = np.maximum(brow, strength * bump(t, time - 0.15, time, time + 0.35))
    brow *= h * style.head * rng.uniform(0.4, 0.7)
    face[:, f['browInnerUp']] = brow
    face[:, f['browOuterUpLeft']] = face[:, f['browOuterUpRight']] = 0.6 * brow
    smile = np.clip(rng.uniform(0.0, 0.25)
                    + 0.08 * np.sin(2 * np.pi * rng.uniform(0.03, 0.1) * t
                                    + rng.uniform(0, 2 * np.pi)), 0.0, 1.0)
    for s in ('Left', 'Right'):
        face[:, f['mouthSmile' + s]] = np.clip(face[:, f['mouthSmile' + s]] + smile, 0, 1)
        face[:, f['cheekSquint' + s]] = 0.4 * smile
        face[:, f['eyeSquint' + s]] = 0.2 * smile
    _gaze(face, t, rng)
    return np.clip(face, 0.0, 1.0).astype(np.float32), blinks


def _gaze(face, t, rng):
    """Fill the eyeLook* channels with saccades (piecewise-constant gaze, 0.8-3 s fixations)."""
    f = frames.FACE
    horizontal = np.zeros_like(t)     # + = towards the speaker's left
    vertical = np.zeros_like(t)       # + = up
    time = 0.0
    while t.size and time <= t[-1]:
        end = time + rng.uniform(0.8, 3.0)
        span = (t >= time) & (t < end)
        horizontal[span] = rng.uniform(-0.35, 0.35) if rng.random() < 0.6 else 0.0
        vertical[span] = rng.uniform(-0.25, 0.2) if rng.random() < 0.5 else 0.0
        time = end
    left, right = np.maximum(horizontal, 0), np.maximum(-horizontal, 0)
    face[:, f['eyeLookOutLeft']] = face[:, f['eyeLookInRight']] = left
    face[:, f['eyeLookInLeft']] = face[:, f['eyeLookOutRight']] = right
    face[:, f['eyeLookUpLeft']] = face[:, f['eyeLookUpRight']] = np.maximum(vertical, 0)
    face[:, f['eyeLookDownLeft']] = face[:, f['eyeLookDownRight']] = np.maximum(-vertical, 0)
