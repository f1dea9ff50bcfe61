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

"""The audio teacher's hearing (audio.prosody) and its beats, on synthetic and real speech."""

import glob
import os
import re

import numpy as np
import pytest

from audio_helpers import syllables
from gesture_node import frames, skeleton
from gesture_node.audio import analysis
from gesture_node.audio import io as audio_io
from gesture_node.audio import prosody
from gesture_node.data.synth import motion
from gesture_node.data.synth import speech
from gesture_node.data.synth import texts
from gesture_node.data.synth import visemes
from gesture_node.evaluate import metrics

RATE = 16000
SHARED = os.path.join(os.path.dirname(__file__), '..', '..', 'shared', 'data')


def regular_speech():
    """12 syllables every 0.3 s, every third accented, after 0.5 s of silence."""
    times = 0.5 + 0.3 * np.arange(12)
    accented = [i % 3 == 1 for i in range(12)]
    return syllables(times, accented), times, accented


def test_nuclei_onsets_and_prominence_on_synthetic_syllables():
    x, times, accented = regular_speech()
    heard = prosody.analyse(x, RATE)
    assert len(heard.nuclei) == len(times)
    onsets = np.array([n.onset for n in heard.nuclei])
    assert np.abs(onsets - times).max() < 0.06          # within a syllable's rise
    prominent = {int(np.argmin(np.abs(times - n.onset))) for n in heard.prominent}
    assert prominent == {i for i, a in enumerate(accented) if a}
    assert len(heard.intervals) == 1
    start, end = heard.intervals[0]
    assert abs(start - times[0]) < 0.05 and abs(end - (times[-1] + 0.16)) < 0.1


def test_emphasis_is_loudness_and_length_not_pitch():
    times = 0.5 + 0.3 * np.arange(12)
    accented = [i % 3 == 1 for i in range(12)]
    marked = {i for i, a in enumerate(accented) if a}

    def found(nuclei):
        return {int(np.argmin(np.abs(times - n.onset))) for n in nuclei}

    # 200 and 252 Hz with their octaves: one harmonic each in the 300-3000 Hz band, equally loud
    flat, by_pitch = (prosody.analyse(syllables(times, accented, gain=1.0, stretch=1.0,
                                                semitones=st, f0=200.0, harmonics=2), RATE)
                      for st in (0.0, 4.0))
    assert len(flat.nuclei) == len(by_pitch.nuclei) == 12
    assert found(by_pitch.prominent) == marked
    change = [a.emphasis - b.emphasis for a, b in zip(by_pitch.nuclei, flat.nuclei)]
    assert np.abs(change).max() < 0.2                     # the model's MFCC cannot hear pitch
    x = syllables(times, accented, semitones=0.0)
    assert found(prosody.analyse(x, RATE).emphatic) == marked
    n = int(len(x) * frames.FPS / RATE)
    beats = [[b[0] for b in motion.perform(x, RATE, n, motion.STYLES['calm'], 1.0,
                                           np.random.default_rng(seed)).beats]
             for seed in (3, 4)]
    assert beats[0] == beats[1] and beats[0]               # which syllables: the audio's call
    assert {int(np.argmin(np.abs(times - b))) for b in beats[0]} <= marked


def test_silence_noise_and_bad_shapes_hear_nothing():
    rng = np.random.default_rng(0)
    silence = np.zeros(RATE * 3)
    heard = prosody.analyse(silence, RATE)
    assert heard.intervals == [] and heard.nuclei == [] and heard.accents == []
    noise = 0.1 * rng.standard_normal(RATE * 3)
    assert prosody.analyse(noise, RATE).nuclei == []    # unvoiced: no syllables
    with_nan = regular_speech()[0].copy()
    with_nan[1000:1100] = np.nan
    assert len(prosody.analyse(with_nan, RATE).nuclei) == 12
    with pytest.raises(ValueError, match='mono'):
        prosody.analyse(np.zeros((100, 2)), RATE)


def test_speech_activity_ends_in_pauses_under_noise_10_db_down():
    """A noise floor less than ACTIVITY_DB below the speech does not make the pauses speech."""
    from gesture_node.data.synth import room
    times = np.concatenate([0.5 + 0.3 * np.arange(8), 5.0 + 0.3 * np.arange(8)])
    clean = syllables(times, [i % 3 == 1 for i in range(16)])
    level = room.active_rms(clean, RATE) * 10.0 ** (-10.0 / 20.0)
    noisy = clean + level * room.coloured_noise(clean.size, 1, np.random.default_rng(3))
    for x in (clean, noisy):
        intervals = prosody.analyse(x, RATE).intervals
        assert len(intervals) == 2, intervals                    # the 2.5 s pause is a pause
        assert abs(intervals[0][0] - 0.5) < 0.1 and abs(intervals[1][0] - 5.0) < 0.1
        assert abs(intervals[0][1] - 2.76) < 0.15 and abs(intervals[1][1] - 7.26) < 0.15


@pytest.mark.parametrize('kind', ['silence', 'noise'])
def test_teacher_rests_without_syllables(kind):
    rng = np.random.default_rng(1)
    x = np.zeros(RATE * 4) if kind == 'silence' else 0.05 * rng.standard_normal(RATE * 4)
    n = 4 * frames.FPS
    performance = motion.perform(x, RATE, n, motion.STYLES['energetic'], 1.0, rng)
    seq = performance.sequence
    assert performance.beats == []
    for array in seq.arrays().values():
        assert np.isfinite(array).all()
    off = np.linalg.norm(seq.body - skeleton.rest_body(), axis=-1).max()
    assert off < 0.02


def test_match_counts_each_reference_once():
    precision, recall, hits = prosody.match([0.1, 0.12, 0.5, 2.0], [(0.0, 0.05), (0.45, 0.6)])
    assert hits == 2 and precision == 0.5 and recall == 1.0
    assert prosody.match([], [(0, 1)]) == (None, 0.0, 0)


def test_beats_are_timed_by_the_syllables():
    x, times, accented = regular_speech()
    n = int(len(x) * frames.FPS / RATE)
    performance = motion.perform(x, RATE, n, motion.STYLES['energetic'], 1.0,
                                 np.random.default_rng(2))
    assert performance.beats
    heard = prosody.analyse(x, RATE)
    onsets = np.array(sorted(n.onset for n in heard.nuclei))
    accent_times = times[np.array(accented)]
    for onset, apex, _, _ in performance.beats:
        assert np.abs(accent_times - onset).min() < 0.06     # beats sit on accents
        assert motion.APEX_LEAD_S[0] - 1e-9 <= onset - apex <= motion.APEX_LEAD_S[1] + 1e-9
    keys = motion.beat_keyframes(performance.beats, onsets)
    on_syllables = [np.abs(onsets - k[0]).min() < 1e-9 or k[2] > 0 for k in keys]
    assert np.mean(on_syllables) > 0.8                # phase boundaries on syllable onsets
    assert all(b[0] - a[0] >= motion.MIN_PHASE_S - 1e-9 for a, b in zip(keys, keys[1:]))


def test_espeak_stress_is_found_in_the_audio():
    engine = speech.engine()
    rng = np.random.default_rng(5)
    hits = detected = stressed_total = vowel_hits = vowels_total = 0
    for voice in ('en-us', 'en-gb-x-rp+m3', 'en+f2'):
        text = ' '.join(texts.sentence(rng) for _ in range(3))
        utt = engine.synthesize(text, voice=voice, rate=170, pitch=50, pitch_range=60,
                                amplitude=100)
        x = audio_io.normalize_loudness(audio_io.resample(utt.audio, utt.sample_rate, RATE),
                                        RATE)
        heard = prosody.analyse(x, RATE)
        vowels = [(p.start, p.end) for p in utt.phonemes if visemes.is_vowel(p.name)]
        stressed = [v for v, p in zip(vowels, [p for p in utt.phonemes
                                               if visemes.is_vowel(p.name)]) if p.stress == 2]
        _, _, h = prosody.match([n.onset for n in heard.prominent], stressed)
        _, _, v = prosody.match([n.onset for n in heard.nuclei], vowels)
        hits, detected = hits + h, detected + len(heard.prominent)
        stressed_total, vowel_hits, vowels_total = (stressed_total + len(stressed),
                                                    vowel_hits + v, vowels_total + len(vowels))
    assert vowel_hits / vowels_total > 0.6            # measured 0.70-0.79 per voice
    assert hits / detected > 0.4                      # measured 0.47-0.78
    assert hits / stressed_total > 0.2                # accents are a subset of the stresses


def textgrid_vowels(path):
    """[(start, end, ARPAbet)] vowel intervals of a BEAT2 TextGrid's phones tier."""
    text = open(path).read()
    tier = text[text.index('name = "phones"'):]
    found = re.findall(r'xmin = ([\d.]+)\s*\n\s*xmax = ([\d.]+)\s*\n\s*text = "([^"]*)"', tier)
    return [(float(a), float(b), t) for a, b, t in found if t[-1:].isdigit()]


def test_beat2_stressed_vowels_are_found():
    grids = sorted(glob.glob(os.path.join(SHARED, 'beat2', '*.TextGrid')))
    if not grids:
        pytest.skip(f'no BEAT2 TextGrids in {SHARED}/beat2 (the shared data folder)')
    x, _ = audio_io.load_audio(grids[0].replace('.TextGrid', '.wav'), RATE)
    heard = prosody.analyse(x, RATE)
    vowels = textgrid_vowels(grids[0])
    primary = [(a, b) for a, b, t in vowels if t.endswith('1')]
    precision, _, _ = prosody.match([n.onset for n in heard.prominent], primary)
    nucleus_precision, _, _ = prosody.match([n.onset for n in heard.nuclei],
                                            [(a, b) for a, b, _ in vowels])
    assert precision > 0.55                            # measured 0.65 on take 1
    assert nucleus_precision > 0.75                    # measured 0.85


def test_teacher_is_in_time_with_real_speech():
    files = sorted(glob.glob(os.path.join(SHARED, 'speech', 'lj', '*.wav')))[:12]
    if not files:
        pytest.skip(f'no LJ Speech clips in {SHARED}/speech/lj (the shared data folder)')
    own, shifted = [], []
    for i, path in enumerate(files):
        x, _ = audio_io.load_audio(path, RATE)
        n = int(len(x) * frames.FPS / RATE)
        seq = motion.perform(x, RATE, n, motion.STYLES['right_handed'], 1.0,
                             np.random.default_rng([3, i])).sequence
        o, s = metrics.self_shift_scores(metrics.motion_beats(seq), analysis.audio_onsets(x),
                                         n / frames.FPS)
        own.append(o)
        shifted.append(s)
    ratio, (low, _) = metrics.self_shift_ratio(np.concatenate(own), np.concatenate(shifted))
    assert ratio > 1.04 and low > 1.0                 # the old teacher: 0.95-1.01 in speech
