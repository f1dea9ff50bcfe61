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
The motion teacher: procedural body, head, hand and face motion timed by the speech audio.

It is a teacher, not ground truth: a fixed set of rules from the gesture literature
(McNeill's beats, Kendon's gesture phases, Cohen-Massaro coarticulation), evaluated on the
speech's own timing. All numbers below are module constants and go into dataset.json.

* Skeleton: the canonical rest pose of gesture_node.skeleton scaled by the clip's body size
  (x0.92..1.08). Everything is animated as joint rotations and forward kinematics (pelvis ->
  spine -> neck -> head / shoulders -> elbows -> wrists), so bone lengths are exact; hands
  follow the wrist in the forearm's orientation (plus pronation and wrist flexion) and the
  fingers bend by one curl angle (skeleton.hand_pose).
* Hearing: everything is timed from the audio alone (gesture_node.audio.prosody), so any
  recording in any voice or language can be performed: speech activity, syllable nuclei
  their prominence and emphasis, pitch accents.
* Rest in silence: an activation eases in over ``PREPARE_S`` before each phrase of speech
  activity and out over ``RELEASE_S`` after it (smoothstep), and multiplies every
  speech-driven motion, so the body is back at rest at most 0.45 s after speech stops. Idle
  sway (two sinusoids of the torso, < 1 degree) and breathing (chest pitch and shoulder lift
  at 0.2-0.3 Hz) never stop.
* Gesture space: per phrase the arms lift into a hold in front of the torso (shoulder
  flexion, abduction, elbow flexion of ``HOLD_ELBOW_DEG`` x the level, internal rotation,
  supination) whose level is drawn from the style; the idle hand of one-handed styles holds
  lower. While speaking the hold drifts (smoothed noise of ``DRIFT_DEG`` over
  ``DRIFT_SIGMA_S``), slow enough that its pauses do not blur the rhythm.
* Energy (0..2, 1 the default; :func:`energy_gains`): one knob of how much the speaker moves,
  on top of the style. Up to 1 it scales the stroke amplitude (0.3x at 0, 1.15x at 1), the
  hold's height and the drift, shortens the gap between beats (1.6x the style's at 0, 1x at
  1) and the phrase the hands leave rest for (1.2 s at 0, 0.4 s at 1). Above 1 the motion
  grows larger rather than faster, as a person's does (the BEAT2 speaker moves twice the
  teacher's distance from his mean pose per unit of arm speed): the hands *swell* with the
  phrase's slow loudness (``SWELL_DEG`` per standard deviation of the loudness smoothed over
  ``SWELL_SIGMA_S``, x (e - 1)), hold higher, strokes grow a little (1.4x at 2) and the gap
  between beats stays; any phrase moves the hands at 1.5. The head's motion scales 0.6x ..
  1.4x. Which syllables beat stays a function of the audio: energy changes how much and how
  often, never when.
* Beats: on emphatic syllables (prosody's emphasis: loudness and length, not pitch, which the
  model's MFCC input hardly carries), each at least ``min_gap`` after the last, in Kendon's
  phases (:func:`beat_keyframes`): preparation, stroke onto an apex just before the syllable's
  onset, retraction; minimum-jerk movement between keyframes that all sit on syllable onsets,
  so the arm's moments of rest fall on the rhythm of the speech.
  Amplitude follows loudness and emphasis; the hand(s) follow the style's handedness;
  hands open during the stroke and relax (skeleton's 15 degree curl) otherwise.
* Head (a person's size: the BEAT2 speaker's head moves 4-7 degrees (std) per axis at about
  25 degrees/s): on every beat's emphatic syllable a nod (``BEAT_NOD_DEG``, down onto the
  stroke's apex and back) with a turn and a tilt towards the hand that beats
  (``BEAT_TURN_DEG``, ``BEAT_TILT_DEG``; none for two-handed beats), so the head's strokes
  fall on the same stressed syllables as the hands'; smaller nods on pitch accents (f0 local
  maxima more than 2 semitones above the clip's median, at most one per 0.5 s); a per-phrase
  pose (tilt, nod, turn) and a slow drift (``HEAD_DRIFT_DEG``) while speaking; brows rise on
  accents.
* Face: visemes (gesture_node.data.synth.visemes) when the phonemes are known (jawOpen 0.55 x
  the viseme jaw + 0.45 x the loudness envelope), else the jaw follows the loudness alone;
  blinks are a Poisson process (``blink_rate`` per minute, 150 ms each, closing 50 ms,
  opening 100 ms); a per-clip smile with slow drift; gaze saccades every 0.8-3 s.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from gesture_node import frames, skeleton
from gesture_node.audio import prosody
from gesture_node.data.synth import visemes
from gesture_node.model import card

PREPARE_S = 0.4           # activation rises over this before speech
RELEASE_S = 0.45          # ... and falls to rest over this after speech
APEX_LEAD_S = (0.03, 0.07)  # stroke apex this long before the emphatic syllable's onset
STROKE_S = (0.12, 0.5)     # stroke duration range (top to apex)
PREPARE_MAX_S = 0.9        # longest preparation (rest to top)
RETRACT_MAX_S = 1.2        # longest retraction (apex to hold)
MIN_PHASE_S = 0.1          # shortest phase between two keyframes
SYMPATHY = 0.25            # the arm that does not beat moves this much along
REST_FILL_S = 0.5          # rests between beats longer than this get a small lift
REST_LIFT = 0.3            # ... of this fraction of the last beat's amplitude
STROKE_DEG = 50.0          # elbow: stroke extension at amplitude 1
PREPARE_DEG = 55.0         # elbow: preparation lift at amplitude 1
FLEX_DEG = 25.0            # shoulder: preparation lift at amplitude 1
ABDUCT_BEAT = 0.8          # shoulder abduction on the lift, x FLEX_DEG
WRIST_DEG = 35.0           # wrist: flexion on the stroke at amplitude 1
DRIFT_DEG = (5.0, 4.0, 8.0, 10.0)  # hold drift while speaking: flex, abduct, elbow, supinate
DRIFT_SIGMA_S = 1.2        # Gaussian smoothing of the drift (slow wandering of the hands)
SWELL_DEG = (16.0, 12.0, 24.0)  # energy > 1: flex, abduct, elbow per std of the slow loudness
SWELL_SIGMA_S = 1.2        # Gaussian smoothing of the loudness (dB) the swell follows
SWELL_CLIP = 2.5           # ... in standard deviations over the speech, at most
HOLD_FLEX_DEG = (20.0, 40.0)    # shoulder flexion of the hold at level 1
HOLD_ELBOW_DEG = (70.0, 100.0)  # elbow flexion of the hold at level 1 (forearm ~ horizontal)
ELBOW_MAX_DEG = 145.0           # anatomical limits the angles are softly clipped to
FLEX_MAX_DEG = 100.0
NOD_DEG = 3.0              # nods on pitch accents
BEAT_NOD_DEG = 8.0         # nod onto a beat's apex
BEAT_TURN_DEG = 6.0        # turn towards the beating hand
BEAT_TILT_DEG = 4.0        # tilt towards it
HEAD_DRIFT_DEG = (1.5, 1.5, 3.0)  # roll, pitch, yaw drift while speaking
ENERGY_RANGE = (0.0, 2.0)
DEFAULT_ENERGY = 1.0
BLINK_S = (0.05, 0.1)     # closing, opening
REST_CURL = np.radians(15.0)
OPEN_CURL = np.radians(2.0)


@dataclass(frozen=True)
class Style:
    """How a speaker gestures: beat rate and size, handedness, head activity, blinking."""

    name: str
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
    'calm': Style('calm', 0.6, 0.55, (0.3, 0.6), 0.15, 'right', 0.6, 0.8, 0.7, 13.0),
    'energetic': Style('energetic', 1.2, 0.3, (0.6, 1.0), 0.45, 'right', 0.5, 1.0, 1.2, 17.0),
    'right_handed': Style('right_handed', 0.9, 0.4, (0.4, 0.9), 0.08, 'right', 0.92, 0.6, 1.0,
                          15.0),
    'left_handed': Style('left_handed', 0.9, 0.4, (0.4, 0.9), 0.08, 'left', 0.92, 0.6, 1.0,
                         15.0),
}

SIDES = {'left': 1.0, 'right': -1.0}     # sign of y for each side


@dataclass(frozen=True)
class EnergyGains:
    """What one energy level does to the teacher (see :func:`energy_gains`)."""

    energy: float
    amplitude: float      # stroke size x
    hold: float           # hold level x
    drift: float          # hold drift x
    gap: float            # the style's min_gap x
    min_phrase_s: float   # phrases shorter than this keep the hands at rest
    head: float           # head motion x
    swell: float = 0.0    # the hands follow the slow loudness, x SWELL_DEG (energy > 1)


def energy_gains(energy=DEFAULT_ENERGY):
    """
    Return the gains of an energy level (0..2; 1 = the default teacher), piecewise linear.

    Up to 1 every gain grows with energy (the gap and the shortest phrase shrink): larger,
    faster and more frequent strokes, hands that leave rest for shorter phrases. Above 1 the
    strokes grow a little and the gap stays, while the hands swell with the slow loudness and
    hold higher: the motion grows larger, its speed only a little (on BEAT2 audio the
    teacher's arm speed 0.833 -> 0.907 m/s, its L1div 0.064 -> 0.106 from 1 to 2). Motion
    grows monotonically, the head livens, and the syllables that beat stay the same.
    """
    e = float(energy)
    if not ENERGY_RANGE[0] <= e <= ENERGY_RANGE[1]:
        raise ValueError(f'energy must be in [{ENERGY_RANGE[0]:g}, {ENERGY_RANGE[1]:g}], not {e}')
    low, high = min(e, 1.0), max(e - 1.0, 0.0)
    return EnergyGains(e, amplitude=0.3 + 0.85 * low + 0.25 * high, hold=0.7 + 0.3 * e,
                       drift=0.4 + 0.6 * e, gap=1.6 - 0.6 * low,
                       min_phrase_s=max(0.0, 1.2 - 0.8 * e), head=0.6 + 0.4 * e, swell=high)


def rules():
    """Return the teacher's rules and constants as a JSON-able dict (for dataset.json)."""
    return {
        'kind': 'procedural teacher (rules), not ground truth; timing from the audio alone',
        'hearing': 'gesture_node.audio.prosody: speech activity, syllable nuclei (de Jong & '
                   'Wempe 2009 style intensity peaks, voiced), prominence = z(f0) + z(level) '
                   '+ 0.5 z(length), emphasis = z(level) + 0.5 z(length), pitch accents',
        'skeleton': 'gesture_node.skeleton rest pose x body size 0.92..1.08; joint angles + '
                    'forward kinematics, exact bone lengths; hands by skeleton.hand_pose',
        'rest': f'speech activity merged across pauses < {prosody.MERGE_GAP_S} s; activation '
                f'eases in {PREPARE_S} s before and out {RELEASE_S} s after speech '
                '(smoothstep); idle sway < 1 deg and breathing 0.2-0.3 Hz continue in silence',
        'beats': 'on every emphatic syllable at least style min_gap after the last (emphasis, '
                 'no pitch: the model hears MFCC); preparation, stroke '
                 f'({STROKE_S[0]}-{STROKE_S[1]} s) onto an apex {APEX_LEAD_S[0]}-'
                 f'{APEX_LEAD_S[1]} s before the syllable onset, retraction ending on a '
                 'syllable 0.3-0.9 s later; every phase boundary on a syllable onset; '
                 'minimum-jerk phases; elbow lift '
                 f'{PREPARE_DEG} deg / stroke {STROKE_DEG} deg x amplitude; amplitude from '
                 'loudness and emphasis; hands open on strokes',
        'drift': f'hold drift {DRIFT_DEG} deg (flex, abduct, elbow, supinate), smoothed over '
                 f'{DRIFT_SIGMA_S} s',
        'gesture_space': f'hold in front of the torso: shoulder flexion {HOLD_FLEX_DEG} deg and '
                         f'elbow flexion {HOLD_ELBOW_DEG} deg x the style level (idle hand of '
                         f'one-handed styles lower); elbow <= {ELBOW_MAX_DEG} deg, flexion <= '
                         f'{FLEX_MAX_DEG} deg (soft)',
        'energy': card.ENERGY_MEANING,
        'head': f'on every beat a nod of {BEAT_NOD_DEG} deg onto the apex with a turn of '
                f'{BEAT_TURN_DEG} deg and a tilt of {BEAT_TILT_DEG} deg towards the beating hand; '
                f'nods of {NOD_DEG} deg x strength on pitch accents (f0 local maxima > '
                f'{prosody.ACCENT_SEMITONES} semitone over the median); per-phrase tilt, nod and '
                f'turn; drift {HEAD_DRIFT_DEG} deg while speaking; brow raises on accents',
        'face': 'with phonemes: Cohen-Massaro coarticulated visemes, jawOpen = 0.55 viseme + '
                '0.45 loudness; audio only: jawOpen = 0.6 loudness^0.8; Poisson blinks of '
                '150 ms; smile with slow drift; gaze saccades',
        'styles': {name: vars(style) for name, style in STYLES.items()},
    }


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
    beats: list          # (accent onset s, apex s, amplitude, sides)
    accents: list        # (time s, strength)
    blinks: list         # time s
    intervals: list      # speech (start, end) s
    nuclei: int = 0      # syllable nuclei heard
    prominent_onsets: list = None   # onsets (s) of the prominent ones


def perform(audio, rate, n_frames, style, body_scale, rng, phonemes=None, fps=frames.FPS,
            energy=DEFAULT_ENERGY):
    """
    Run the teacher on one clip's speech; return a Performance.

    ``audio``: the clip's mono audio at ``rate`` (loudness-normalised), the only input the
    timing comes from; ``phonemes``: optional speech.Phoneme list on the clip's time line for
    the visemes (without it the mouth follows the loudness alone); ``style``: a Style;
    ``rng``: numpy Generator; ``energy``: 0..2 (:func:`energy_gains`). The random draws do
    not depend on the energy, so one clip performed at two energies makes the same choices.
    """
    gains = energy_gains(energy)
    t = np.arange(n_frames) / fps
    heard = prosody.analyse(audio, rate)
    rms = prosody.loudness_envelope(audio, rate, n_frames, fps)
    intervals = heard.intervals
    speaking = np.zeros(n_frames, bool)
    for a, b in intervals:
        speaking |= (t >= a) & (t < b)
    reference = np.percentile(rms[speaking], 95) if speaking.any() else max(rms.max(), 1e-9)
    loud = np.clip(rms / max(reference, 1e-9), 0.0, 1.0)
    swell = slow_loudness(rms, speaking, fps) if gains.swell else None

    phrase_h = np.array([_activation(t, a, b) for a, b in intervals]).reshape(-1, n_frames)
    h = phrase_h.max(axis=0) if intervals else np.zeros(n_frames)

    def per_phrase(values):
        """Blend (phrases, k) values by the phrases' activations: (T, k), 0 at rest."""
        values = np.asarray(values, float)
        if not intervals:
            return np.zeros((n_frames, values.shape[-1]))
        total = np.maximum(phrase_h.sum(axis=0), 1e-9)
        return (phrase_h.T @ values) / total[:, None] * h[:, None]

    onsets = np.array(sorted(n.onset for n in heard.nuclei))
    beats = _choose_beats(heard.emphatic, loud, t, style, rng, gains)
    long_enough = np.array([b - a >= gains.min_phrase_s for a, b in intervals], bool)
    arm_h = (phrase_h[long_enough].max(axis=0) if long_enough.any() else np.zeros(n_frames))
    arm_beats = [b for b in beats if _in_phrases(b[0], intervals, long_enough)]
    phrase_loud = np.array([float(np.clip((loud[(t >= a) & (t < b)].mean() - 0.3) / 0.5, 0, 1))
                            if np.any((t >= a) & (t < b)) else 0.5 for a, b in intervals])
    arms = {side: _arm_angles(side, t, arm_h, per_phrase, intervals, arm_beats, onsets, style,
                              rng, gains, phrase_loud, swell)
            for side in SIDES}
    head = _head_angles(t, h, per_phrase, intervals, heard.accents, beats, style, rng, gains)
    torso = _torso_angles(t, h, rng)
    body, hands = _forward_kinematics(body_scale, torso, head, arms)
    face, blinks = _face(phonemes, loud, t, heard.accents, h, style, rng, n_frames, fps)
    head_rotation = Rotation.from_euler('xyz', head).as_rotvec()
    seq = frames.GestureSequence(body=body, head_rotation=head_rotation, hands=hands, face=face,
                                 fps=fps)
    return Performance(seq, beats, heard.accents, blinks, intervals, len(heard.nuclei),
                       [n.onset for n in heard.prominent])


def _in_phrases(time, intervals, keep):
    """Tell whether ``time`` lies in one of the speech ``intervals`` that ``keep`` marks."""
    return any(k and a - PREPARE_S <= time <= b for (a, b), k in zip(intervals, keep))


def _choose_beats(emphatic, loudness, t, style, rng, gains=None):
    """
    Put a beat on each emphatic syllable the style's (energy-scaled) gap after the last beat.

    The gap is ``style.min_gap`` x the energy's ``gap``. Which syllables beat is a function
    of the audio alone (no coin flip), so that a student can learn it; the rng draws only
    amplitude jitter, hands and the apex's lead, the same draws for every emphatic syllable
    whatever the energy. Return
    [(onset, apex, amplitude, sides)].
    """
    gains = gains or energy_gains()
    draws = rng.random((len(emphatic), 4))          # jitter, two hands, one hand, lead
    beats, last = [], -np.inf
    other = 'left' if style.dominant == 'right' else 'right'
    for nucleus, (jitter, both, which, lead) in zip(emphatic, draws):
        if nucleus.onset - last < style.min_gap * gains.gap:
            continue
        loud = float(np.interp(nucleus.peak, t, loudness))
        accent = float(np.clip(0.75 + 0.25 * nucleus.emphasis, 0.75, 1.25))
        amplitude = (style.amplitude * gains.amplitude * float(np.clip(loud, 0.3, 1.0)) * accent
                     * (0.85 + 0.3 * jitter))
        if both < style.both_hands:
            sides = ('left', 'right')
        else:
            sides = (style.dominant if which < style.dominance else other,)
        apex = nucleus.onset - (APEX_LEAD_S[0] + (APEX_LEAD_S[1] - APEX_LEAD_S[0]) * lead)
        beats.append((nucleus.onset, apex, amplitude, sides))
        last = nucleus.onset
    return beats


def _latest(onsets, lo, hi, default):
    """Return the last syllable onset in [lo, hi], else ``default``."""
    inside = onsets[(onsets >= lo) & (onsets <= hi)]
    return float(inside[-1]) if inside.size else float(default)


def _first(onsets, lo, hi, default):
    """Return the first syllable onset in [lo, hi], else ``default``."""
    inside = onsets[(onsets >= lo) & (onsets <= hi)]
    return float(inside[0]) if inside.size else float(default)


def beat_keyframes(beats, onsets):
    """
    Keyframes [(time s, lift, strike, beat index)] of the beats, every one on a syllable onset.

    A beat is preparation (from the hold to the lifted top), stroke (down onto the apex,
    0.12-0.4 s, ending on the emphatic syllable's onset) and retraction (back to the hold,
    ending on a syllable 0.3-0.9 s after the apex). The preparation's start and the top are
    put on the syllable onsets before the apex, so that the arms' moments of rest fall on the
    rhythm of the speech. When the next beat comes before the retraction ends, the arms go
    from the apex straight up into the next stroke. Both arms share the keyframes (the one
    that does not beat moves along a little), so their pauses coincide.
    """
    keys = []
    for index, (_, apex, amplitude, _) in enumerate(beats):
        top = _latest(onsets, apex - STROKE_S[1], apex - STROKE_S[0], apex - 0.2)
        if keys and keys[-1][1] == 0.0 and keys[-1][2] == 0.0 and keys[-1][0] > top - 0.2:
            keys.pop()                               # the retraction runs into this beat
        if keys and top - keys[-1][0] < MIN_PHASE_S:
            continue                                 # no room for a stroke: skip the beat
        if not keys or keys[-1][2] == 0.0:
            start = _latest(onsets, top - PREPARE_MAX_S, top - 0.15, top - 0.35)
            if keys and start < keys[-1][0] + MIN_PHASE_S:
                start = keys[-1][0]        # the retraction's end is the preparation's start
            if top - start >= MIN_PHASE_S and (not keys or start > keys[-1][0]):
                keys.append((start, 0.0, 0.0, index))
        keys.append((top, amplitude, 0.0, index))
        keys.append((apex, 0.0, amplitude, index))
        keys.append((_first(onsets, apex + 0.3, apex + RETRACT_MAX_S, apex + 0.5), 0.0, 0.0,
                     index))
    return _fill_rests(keys, beats, onsets)


def _fill_rests(keys, beats, onsets):
    """
    Between two beats, a rest longer than ``REST_FILL_S`` gets a small lift on a syllable.

    A still hand between keyframes has its slowest moment anywhere in the rest; a small
    movement through a syllable onset puts it on the rhythm (hands are rarely still while
    speaking).
    """
    out = []
    for a, b in zip(keys, keys[1:] + [None]):
        out.append(a)
        if b is None or a[1:3] != (0.0, 0.0) or b[1:3] != (0.0, 0.0):
            continue
        if b[0] - a[0] < REST_FILL_S:
            continue
        inside = onsets[(onsets > a[0] + 0.2) & (onsets < b[0] - 0.2)]
        if inside.size:
            middle = inside[np.argmin(np.abs(inside - 0.5 * (a[0] + b[0])))]
            out.append((float(middle), REST_LIFT * beats[a[3]][2], 0.0, a[3]))
    return out


def side_keyframes(keys, beats, side):
    """One arm's keyframes [(time, lift, strike)]: full size where it beats, else SYMPATHY."""
    return [(time, lift * gain, strike * gain) for time, lift, strike, index in keys
            for gain in [1.0 if side in beats[index][3] else SYMPATHY]]


def _minimum_jerk(t, keys):
    """(T, 2) lift and strike through ``keys`` with zero velocity at every key."""
    out = np.zeros((len(t), 2))
    if not keys:
        return out
    times = np.array([k[0] for k in keys])
    values = np.array([k[1:] for k in keys])
    i = np.clip(np.searchsorted(times, t, side='right') - 1, 0, len(keys) - 1)
    j = np.minimum(i + 1, len(keys) - 1)
    span = np.maximum(times[j] - times[i], 1e-9)
    u = np.clip((t - times[i]) / span, 0.0, 1.0)
    s = u ** 3 * (10 - 15 * u + 6 * u * u)
    out = values[i] + (values[j] - values[i]) * s[:, None]
    out[t < times[0]] = values[0]
    return out


def _soft_limit(x, limit):
    """Angles (rad) pass unchanged below 80 % of ``limit`` and approach it smoothly above."""
    knee = 0.8 * limit
    over = np.maximum(x - knee, 0.0)
    return np.where(x > knee, knee + (limit - knee) * np.tanh(over / (limit - knee)), x)


def slow_loudness(rms, speaking, fps=frames.FPS):
    """
    Return the (T,) loudness (dB) smoothed over ``SWELL_SIGMA_S`` in standard deviations.

    Mean and deviation are those over the ``speaking`` frames; clipped to +-``SWELL_CLIP``;
    zeros where nobody speaks at all. A student can hear it: it is the audio's own level.
    """
    level = gaussian_filter1d(20.0 * np.log10(np.maximum(rms, 1e-6)), SWELL_SIGMA_S * fps)
    if not np.any(speaking):
        return np.zeros(len(rms))
    spread = max(float(level[speaking].std()), 1e-6)
    return np.clip((level - level[speaking].mean()) / spread, -SWELL_CLIP, SWELL_CLIP)


def _arm_angles(side, t, h, per_phrase, intervals, beats, onsets, style, rng, gains=None,
                phrase_loud=None, swell=None):
    """
    Return dict of (T,) joint angles (rad) of one arm: flex, abduct, twist, elbow, ...

    ``h``: the arms' activation (0 at rest; phrases too short for the energy are left out);
    ``phrase_loud``: each phrase's loudness in [0, 1]: louder phrases hold higher (half of
    the hold's level, the other half is drawn); ``swell``: the (T,) slow loudness
    (:func:`slow_loudness`) the arms lift with at energies above 1, or None.
    """
    if phrase_loud is None:
        phrase_loud = np.full(len(intervals), 0.5)
    gains = gains or energy_gains()
    n = len(intervals)
    relative = 1.0 if style.both_hands > 0.3 or side == style.dominant else style.idle_hold
    low, high = style.hold
    drawn = rng.uniform(0.0, 1.0, n)
    level = np.minimum((low + (high - low) * (0.5 * drawn + 0.5 * phrase_loud)) * relative
                       * gains.hold, 1.15)
    hold = per_phrase(np.stack([
        level * np.radians(rng.uniform(*HOLD_FLEX_DEG, n)),   # shoulder flexion (forward)
        np.radians(6 + 10 * level),                     # abduction
        level * np.radians(rng.uniform(10, 25, n)),     # internal rotation
        level * np.radians(rng.uniform(*HOLD_ELBOW_DEG, n)),  # elbow flexion
        level * np.radians(rng.uniform(-15, 45, n)),    # supination (palm up; < 0 down)
    ], axis=1).reshape(n, 5))
    hold *= h[:, None] / np.maximum(per_phrase(np.ones((n, 1))), 1e-9)  # the arms' own rest
    up, down = _minimum_jerk(t, side_keyframes(beat_keyframes(beats, onsets), beats, side)).T
    open_ = np.clip(down + 0.5 * up, 0.0, 1.0)
    gate = h
    drift = (gains.drift * relative * h[:, None] * np.radians(DRIFT_DEG)
             * _slow_noise(len(t), 4, rng))
    lift = np.zeros((len(t), 3))
    if swell is not None:
        lift = (gains.swell * h * swell)[:, None] * np.radians(SWELL_DEG)
    flex = hold[:, 0] + drift[:, 0] + lift[:, 0] + gate * np.radians(FLEX_DEG * (up - 0.7 * down))
    elbow = (hold[:, 3] + drift[:, 2] + lift[:, 2]
             + gate * np.radians(PREPARE_DEG * up - STROKE_DEG * down))
    return {
        'flex': _soft_limit(flex, np.radians(FLEX_MAX_DEG)),
        'abduct': (hold[:, 1] + drift[:, 1] + lift[:, 1]
                   + gate * np.radians(ABDUCT_BEAT * FLEX_DEG * up)),
        'twist': hold[:, 2],
        'elbow': _soft_limit(elbow, np.radians(ELBOW_MAX_DEG)),
        'supinate': hold[:, 4] + drift[:, 3],
        'wrist': gate * np.radians(WRIST_DEG * (down - 0.7 * up)),
        'curl': REST_CURL - (REST_CURL - OPEN_CURL) * np.clip(gate * open_ + 0.3 * h, 0, 1),
    }


def _slow_noise(n, k, rng, fps=frames.FPS, sigma_s=DRIFT_SIGMA_S):
    """Return (n, k) unit-variance Gaussian noise smoothed over ``sigma_s``."""
    sigma = sigma_s * fps
    pad = int(4 * sigma)
    x = gaussian_filter1d(rng.standard_normal((n + 2 * pad, k)), sigma, axis=0)[pad:pad + n]
    return x / max(float(x.std()), 1e-9) if n > 1 else np.zeros((n, k))


def _head_angles(t, h, per_phrase, intervals, accents, beats, style, rng, gains=None):
    """
    Return (T, 3) head roll, pitch (nod, + = down), yaw in rad, relative to the torso.

    Yaw > 0 turns towards the speaker's left (REP-103), roll > 0 tilts the head to the left.
    """
    gains = gains or energy_gains()
    gain = style.head * gains.head
    n = len(intervals)
    tilt = per_phrase(np.stack([rng.uniform(-5, 5, n), rng.uniform(-2, 3, n),
                                rng.uniform(-8, 8, n)], axis=1).reshape(n, 3)) * style.head
    nod = np.zeros_like(t)
    for time, strength in accents:
        if rng.random() < 0.8:
            nod += strength * bump(t - time, -0.2, 0.0, 0.3)
    out = np.radians(tilt)
    out[:, 1] += np.radians(NOD_DEG) * gain * h * nod
    beat_nod, turn = np.zeros_like(t), np.zeros_like(t)
    for _, apex, amplitude, sides in beats:
        size = float(np.clip(amplitude / max(style.amplitude * gains.amplitude, 1e-9), 0.5, 1.5))
        beat_nod += size * bump(t, apex - 0.22, apex, apex + 0.3)
        if len(sides) == 1:
            turn += SIDES[sides[0]] * size * bump(t, apex - 0.3, apex, apex + 0.6)
    out[:, 0] += np.radians(BEAT_TILT_DEG) * gain * h * turn
    out[:, 1] += np.radians(BEAT_NOD_DEG) * gain * h * beat_nod
    out[:, 2] += np.radians(BEAT_TURN_DEG) * gain * h * turn
    out += (np.radians(HEAD_DRIFT_DEG) * gain * h[:, None]
            * _slow_noise(len(t), 3, rng, sigma_s=0.8))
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
    if phonemes:
        face = visemes.mouth_track(phonemes, n_frames, fps)
        face[:, f['jawOpen']] = 0.55 * face[:, f['jawOpen']] + 0.45 * loud ** 0.8
    else:                      # audio only: the mouth opens with the loudness
        face = np.zeros((n_frames, frames.N_FACE), np.float32)
        face[:, f['jawOpen']] = 0.6 * loud ** 0.8
        face[:, f['mouthClose']] = 0.25 * (1.0 - loud) * h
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
