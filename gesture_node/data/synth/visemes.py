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
Visemes: espeak-ng phonemes -> ARKit mouth blendshapes, with coarticulation.

Each phoneme is mapped to one of sixteen viseme classes (bilabial, labiodental, rounded
vowel...), and each class to target weights of the ARKit mouth shapes (``jawOpen``,
``mouthClose``, ``mouthFunnel``, ``mouthPucker``, ``mouthStretch*``, ``mouthSmile*``...).
Coarticulation follows Cohen and Massaro's dominance model: every phoneme exerts a dominance
that is ``strength`` inside its own interval and decays as exp(-distance / spread) outside it;
the mouth at time t is the dominance-weighted mean of all targets. Bilabials are strong and
narrow (the lips must close), lip rounding spreads far (it is anticipated by ~150 ms), velars
and glottals are weak (they take the shape of their neighbours), pauses pull to neutral.
The track is computed at 8 samples per output frame and averaged over each frame.
"""

import numpy as np

from gesture_node import frames

_BOTH = ('Left', 'Right')


def _shape(**weights):
    """Expand ``mouthSmile=0.3`` into both sides; return a full-length target vector."""
    v = np.zeros(frames.N_FACE, np.float32)
    for name, w in weights.items():
        for full in ((name,) if name in frames.FACE else tuple(name + s for s in _BOTH)):
            v[frames.FACE[full]] = w
    return v


# class: (targets, dominance strength, spread in seconds)
VISEMES = {
    'pause': (_shape(), 1.0, 0.04),
    'bilabial': (_shape(mouthClose=0.55, mouthPress=0.35, jawOpen=0.04), 3.0, 0.035),
    'labiodental': (_shape(mouthRollLower=0.45, mouthUpperUp=0.2, jawOpen=0.1), 2.0, 0.04),
    'dental': (_shape(jawOpen=0.15, tongueOut=0.25), 1.2, 0.04),
    'sibilant': (_shape(jawOpen=0.08, mouthStretch=0.25, mouthSmile=0.1), 1.2, 0.04),
    'postalveolar': (_shape(mouthFunnel=0.45, mouthPucker=0.25, jawOpen=0.12,
                            mouthShrugUpper=0.2), 1.5, 0.1),
    'alveolar': (_shape(jawOpen=0.15, mouthStretch=0.1), 0.7, 0.04),
    'velar': (_shape(jawOpen=0.22), 0.4, 0.04),
    'glottal': (_shape(jawOpen=0.25), 0.3, 0.04),
    'r': (_shape(mouthPucker=0.3, mouthFunnel=0.25, jawOpen=0.12), 1.0, 0.08),
    'w': (_shape(mouthPucker=0.7, mouthFunnel=0.35, jawOpen=0.08), 1.5, 0.15),
    'j': (_shape(mouthStretch=0.25, mouthSmile=0.15, jawOpen=0.1), 0.8, 0.05),
    'open_vowel': (_shape(jawOpen=0.65, mouthLowerDown=0.3, mouthUpperUp=0.1), 1.0, 0.05),
    'mid_vowel': (_shape(jawOpen=0.4, mouthStretch=0.15, mouthLowerDown=0.15), 1.0, 0.05),
    'front_vowel': (_shape(jawOpen=0.2, mouthSmile=0.3, mouthStretch=0.3), 1.0, 0.05),
    'rounded_vowel': (_shape(jawOpen=0.3, mouthPucker=0.55, mouthFunnel=0.45), 1.2, 0.15),
}

# espeak-ng English phoneme mnemonics by their leading letters; the longest prefix wins.
_PREFIXES = {
    'p': 'bilabial', 'b': 'bilabial', 'm': 'bilabial',
    'f': 'labiodental', 'v': 'labiodental',
    'T': 'dental', 'D': 'dental',
    's': 'sibilant', 'z': 'sibilant',
    'S': 'postalveolar', 'Z': 'postalveolar', 'tS': 'postalveolar', 'dZ': 'postalveolar',
    't': 'alveolar', 'd': 'alveolar', 'n': 'alveolar', 'l': 'alveolar',
    'k': 'velar', 'g': 'velar', 'N': 'velar', 'x': 'velar',
    'h': 'glottal', '?': 'glottal',
    'r': 'r', 'w': 'w', 'hw': 'w', 'j': 'j', ';': 'j',   # ';': the linking glide of 'the_a'
    'a': 'open_vowel', 'A': 'open_vowel', 'V': 'open_vowel', '0': 'open_vowel',
    'a#': 'mid_vowel', 'E': 'mid_vowel', 'e': 'mid_vowel', '3': 'mid_vowel', '@': 'mid_vowel',
    'i': 'front_vowel', 'I': 'front_vowel',
    'u': 'rounded_vowel', 'U': 'rounded_vowel', 'O': 'rounded_vowel', 'o': 'rounded_vowel',
    '0@': 'rounded_vowel',
}
VOWEL_CLASSES = ('open_vowel', 'mid_vowel', 'front_vowel', 'rounded_vowel')


def viseme_class(phoneme):
    """Return the viseme class of an espeak-ng phoneme mnemonic (None if unknown)."""
    if phoneme.startswith('_'):
        return 'pause'
    for n in (2, 1):
        if phoneme[:n] in _PREFIXES:
            return _PREFIXES[phoneme[:n]]
    return None


def is_vowel(phoneme):
    """Whether the phoneme is a vowel (or diphthong)."""
    return viseme_class(phoneme) in VOWEL_CLASSES


def mouth_track(phonemes, n_frames, fps=frames.FPS, oversample=8):
    """
    Return (n_frames, 52) mouth blendshape weights for the timed phonemes.

    ``phonemes`` is a list of speech.Phoneme (seconds). Unknown phonemes act as a weak mid
    vowel. Only the mouth and jaw channels are non-zero.
    """
    out = np.zeros((n_frames, frames.N_FACE), np.float32)
    if not phonemes or n_frames == 0:
        return out
    classes = [viseme_class(p.name) or 'mid_vowel' for p in phonemes]
    targets = np.stack([VISEMES[c][0] for c in classes])
    strength = np.array([VISEMES[c][1] for c in classes])
    spread = np.array([VISEMES[c][2] for c in classes])
    strength[[viseme_class(p.name) is None for p in phonemes]] = 0.3
    start = np.array([p.start for p in phonemes])
    end = np.array([p.end for p in phonemes])
    # sample times: 'oversample' per frame, centred on the frame's time
    t = (np.arange(n_frames * oversample) - (oversample - 1) / 2) / (fps * oversample)
    for lo in range(0, t.size, 4096):   # bounded memory for long clips
        tt = t[lo:lo + 4096, None]
        distance = np.maximum(0.0, np.maximum(start - tt, tt - end))
        dominance = strength * np.exp(-distance / spread)
        mouth = dominance @ targets / np.maximum(dominance.sum(axis=1, keepdims=True), 1e-12)
        rows = mouth.reshape(-1, oversample, frames.N_FACE).mean(axis=1)
        out[lo // oversample:lo // oversample + rows.shape[0]] = rows
    return np.clip(out, 0.0, 1.0)
