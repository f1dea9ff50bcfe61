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
Tests of the synthetic corpus (gesture_node.data.synth): real espeak-ng speech, the motion teacher.

One corpus of half a minute is generated per module (about 3 s) and checked as the training
code would read it; a second one with the same seed, built through the CLI functions with two
workers, must be byte-identical.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import soundfile

from gesture_node import frames, skeleton
from gesture_node.audio import prosody
from gesture_node.data import clips
from gesture_node.data.synth import corpus
from gesture_node.data.synth import motion
from gesture_node.data.synth import room
from gesture_node.data.synth import speech
from gesture_node.data.synth import texts
from gesture_node.data.synth import visemes
from gesture_node.errors import GestureError
from gesture_node.evaluate import metrics

pytestmark = pytest.mark.skipif(shutil.which('espeak-ng') is None,
                                reason='espeak-ng is not installed (apt install espeak-ng)')

MINUTES = 0.5
SEED = 35          # two clips: a flite voice (audio only) and an espeak-ng one


@pytest.fixture(scope='module')
def corpus_dir(tmp_path_factory):
    """Generate the half-minute corpus of the module (once)."""
    out = tmp_path_factory.mktemp('synth') / 'corpus'
    corpus.synth_corpus(str(out), MINUTES, seed=SEED, jobs=1, progress=False)
    return out


@pytest.fixture(scope='module')
def loaded(corpus_dir):
    """(manifest, [Clip]) of the module's corpus, loaded with gesture_node.data.clips."""
    manifest = json.loads((corpus_dir / 'dataset.json').read_text())
    return manifest, [clips.load_clip(str(corpus_dir / c['file'])) for c in manifest['clips']]


def envelope(audio, rate, n_frames):
    """RMS of the audio in a 1/15 s window around each frame time (the test's own)."""
    hop = rate / frames.FPS
    out = np.zeros(n_frames)
    for k in range(n_frames):
        a, b = int(max(0, (k - 0.5) * hop)), int(min(audio.size, (k + 0.5) * hop))
        out[k] = np.sqrt(np.mean(audio[a:b].astype(float) ** 2)) if b > a else 0.0
    return out


def test_clips_load_with_matching_audio(loaded, corpus_dir):
    manifest, clip_list = loaded
    assert clips.clip_paths(str(corpus_dir)) == sorted(
        str(corpus_dir / c['file']) for c in manifest['clips'])
    assert MINUTES <= manifest['minutes'] <= MINUTES + 0.01
    assert manifest['licence'] and manifest['speech']['espeak_ng_version']
    assert manifest['teacher']['styles'].keys() == motion.STYLES.keys()
    for clip in clip_list:
        assert clip.sample_rate == 16000
        assert 10.0 <= clip.duration <= 40.0
        assert abs(clip.duration - clip.audio.size / clip.sample_rate) <= 0.5 / frames.FPS
        assert clip.sequence.fps == frames.FPS
        assert {'subject', 'source', 'licence'} <= clip.meta.keys()
        speaking = sum(b - a for a, b in clip.meta['speech_intervals']) / clip.duration
        assert 0.2 < speaking < 0.95                # speech and silence both present
        assert np.abs(clip.audio).max() <= 1.0


def test_bone_lengths_match_the_scaled_skeleton(loaded):
    _, clip_list = loaded
    i = [frames.HAND[a] for a, _ in frames.HAND_BONES]
    j = [frames.HAND[b] for _, b in frames.HAND_BONES]
    rest_hand = skeleton.rest_hands()
    rest_hand_bones = np.linalg.norm(rest_hand[:, i] - rest_hand[:, j], axis=-1)
    for clip in clip_list:
        scale = clip.meta['body_scale']
        assert 0.92 <= scale <= 1.08
        body = skeleton.bone_lengths(clip.sequence.body) / (skeleton.REST_BONE_LENGTHS * scale)
        assert np.abs(body - 1).max() < 0.01
        hands = clip.sequence.hands
        hand = np.linalg.norm(hands[:, :, i] - hands[:, :, j], axis=-1) / (rest_hand_bones * scale)
        assert np.abs(hand - 1).max() < 0.01


def test_face_weights_in_range_and_mouth_moves(loaded):
    _, clip_list = loaded
    engines = set()
    for clip in clip_list:
        face = clip.sequence.face
        assert face.min() >= 0.0 and face.max() <= 1.0
        assert face[:, frames.FACE['jawOpen']].max() > 0.3
        engines.add(clip.meta['speaker']['voice'].split(':')[0])
        if clip.meta['speaker']['voice'].startswith('espeak:'):    # timed phonemes: visemes
            assert face[:, frames.FACE['mouthClose']].max() > 0.2    # bilabials close it
            assert face[:, frames.FACE['mouthPucker']].max() > 0.2   # rounded vowels, w
    assert engines == {'espeak', 'flite'}


def test_jaw_open_follows_the_loudness(loaded):
    _, clip_list = loaded
    for clip in clip_list:
        loud = envelope(clip.audio, clip.sample_rate, len(clip.sequence))
        r = np.corrcoef(clip.sequence.face[:, frames.FACE['jawOpen']], loud)[0, 1]
        assert r > 0.5, f'{clip.meta["subject"]}: r(jawOpen, loudness) = {r:.2f}'


def silences(clip, min_s):
    """[(start, end)] seconds between the clip's speech intervals, longer than ``min_s``."""
    edges = [0.0] + [t for ab in clip.meta['speech_intervals'] for t in ab] + [clip.duration]
    return [(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_s and a > 0]


def test_body_rests_within_half_a_second_of_silence(loaded):
    _, clip_list = loaded
    checked = 0
    for clip in clip_list:
        seq = clip.sequence
        scale = clip.meta['body_scale']
        body_off = np.linalg.norm(seq.body - skeleton.rest_body() * scale, axis=-1).max(axis=1)
        hand_off = np.linalg.norm(seq.hands - skeleton.rest_hands() * scale,
                                  axis=-1).max(axis=(1, 2))
        head = np.degrees(np.linalg.norm(seq.head_rotation, axis=1))
        t = np.arange(len(seq)) / frames.FPS
        for a, b in silences(clip, 1.2):
            # from 0.5 s after the speech stops until the next preparation (0.4 s) begins
            rest = (t >= a + 0.5) & (t <= b - motion.PREPARE_S - 1 / frames.FPS)
            if not rest.any():
                continue
            checked += 1
            assert body_off[rest].max() < 0.02, (a, b)
            assert hand_off[rest].max() < 0.02, (a, b)
            assert head[rest].max() < 1.0, (a, b)
        assert body_off.max() > 0.05                 # ... and it does move while speaking
    assert checked >= 2


def test_blinks_are_short_and_present(loaded):
    manifest, clip_list = loaded
    total = 0
    for clip in clip_list:
        blink = clip.sequence.face[:, frames.FACE['eyeBlinkLeft']]
        closed = np.append(blink > 0.5, False)
        starts = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1
        runs = np.diff(np.flatnonzero(np.diff(np.append(False, closed).astype(int))))[::2]
        assert (runs <= 3).all()                     # 150 ms blinks: at most 3 frames closed
        total += len(starts) + int(closed[0])
        np.testing.assert_array_equal(blink, clip.sequence.face[:, frames.FACE['eyeBlinkRight']])
    assert total >= 3
    assert 5 <= manifest['metrics']['blinks_per_minute'] <= 30


def test_beat_strokes_peak_before_the_stressed_vowel(loaded):
    _, clip_list = loaded
    drops = []
    for clip in clip_list:
        assert clip.meta['beats'], 'no beats in a clip'
        for onset, apex, _, sides in clip.meta['beats']:
            assert -0.1 - 1e-6 <= apex - onset <= 0.0
            for side in sides:
                z = clip.sequence.body[:, frames.BODY[f'{side}_wrist'], 2]
                before = int(round((apex - 0.15) * frames.FPS))
                at = int(round(apex * frames.FPS))
                if before >= 0 and at < len(z):
                    drops.append(z[before] - z[at])
    assert np.mean(drops) > 0.01                     # the hand comes down onto the apex


def test_same_seed_same_files_whatever_the_jobs(corpus_dir, tmp_path):
    parser = argparse.ArgumentParser()
    corpus.add_arguments(parser)
    again = tmp_path / 'again'
    corpus.main(parser.parse_args(['-o', str(again), '--minutes', str(MINUTES), '--seed',
                                   str(SEED), '--jobs', '2', '--no-progress']))
    names = sorted(os.listdir(corpus_dir))
    assert names == sorted(os.listdir(again))
    for name in names:
        assert (corpus_dir / name).read_bytes() == (again / name).read_bytes(), name
    other = tmp_path / 'other'
    corpus.synth_corpus(str(other), 0.2, seed=SEED + 1, progress=False)
    a = clips.load_clip(str(corpus_dir / 'synth_00000.npz'))
    b = clips.load_clip(str(other / 'synth_00000.npz'))
    assert a.meta['sentences'] != b.meta['sentences']


def test_styles_choose_the_teacher_and_keep_the_speakers(loaded, tmp_path):
    manifest, clips_all = loaded
    parser = argparse.ArgumentParser()
    corpus.add_arguments(parser)
    one = tmp_path / 'one'
    corpus.main(parser.parse_args(['-o', str(one), '--minutes', str(MINUTES), '--seed',
                                   str(SEED), '--styles', 'calm', '--no-progress']))
    restricted = json.loads((one / 'dataset.json').read_text())
    assert restricted['teacher']['styles_drawn'] == ['calm']
    assert manifest['teacher']['styles_drawn'] == sorted(motion.STYLES)
    assert [c['file'] for c in restricted['clips']] == [c['file'] for c in manifest['clips']]
    assert {c['style'] for c in restricted['clips']} == {'calm'}
    for before in clips_all:
        after = clips.load_clip(str(one / f'synth_{before.meta["seed"][1]:05d}.npz'))
        assert after.meta['style'] == 'calm'
        for key in ('speaker', 'sentences', 'body_scale', 'speech_intervals'):
            assert after.meta[key] == before.meta[key], key
    assert 'calm' not in {c['style'] for c in manifest['clips']}   # the seed's own draw


def _speech_of(loaded):
    """Return the audio of the module corpus's longest clip, its rate and its frames."""
    _, clip_list = loaded
    clip = max(clip_list, key=lambda c: len(c.sequence))
    speech_audio = clip.audio.astype(np.float32)
    return speech_audio, clip.sample_rate, len(clip.sequence)


def _arm_speed(seq):
    points = np.concatenate([seq.body[:, [frames.BODY[f'{s}_{j}'] for s in ('left', 'right')
                                          for j in ('elbow', 'wrist')]],
                             seq.hands.reshape(len(seq), -1, 3)], axis=1)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=-1).mean() * frames.FPS)


def test_energy_scales_the_teachers_motion_and_keeps_its_beats(loaded):
    audio, rate, n = _speech_of(loaded)
    gains = [motion.energy_gains(e) for e in (0.0, 0.5, 1.0, 1.5, 2.0)]
    for a, b in zip(gains, gains[1:]):
        assert a.amplitude < b.amplitude and a.hold < b.hold and a.head < b.head
        assert a.gap >= b.gap and a.min_phrase_s >= b.min_phrase_s and a.swell <= b.swell
    assert gains[0].gap > gains[2].gap == gains[4].gap          # above 1 the beats keep their gap
    assert gains[2].swell == 0.0 < gains[3].swell < gains[4].swell    # ... and the arms swell
    performances = [motion.perform(audio, rate, n, motion.STYLES['right_handed'], 1.0,
                                   np.random.default_rng(7), energy=g.energy) for g in gains]
    speeds = [_arm_speed(p.sequence) for p in performances]
    assert all(a < b for a, b in zip(speeds, speeds[1:])), speeds
    spread = [metrics.l1_diversity(metrics.keypoints(p.sequence)) for p in performances]
    assert all(a < b for a, b in zip(spread, spread[1:])), spread
    # above 1 the motion grows larger more than faster (a person's motion is larger and slower)
    assert spread[4] / spread[2] > speeds[4] / speeds[2], (spread, speeds)
    emphatic = {round(n.onset, 4) for n in prosody.analyse(audio, rate).emphatic}
    onsets = [{round(b[0], 4) for b in p.beats} for p in performances]
    for fewer, more in zip(onsets, onsets[1:]):
        assert fewer <= emphatic and more <= emphatic      # always the emphatic syllables
        assert len(fewer) <= len(more) and len(fewer & more) >= 0.8 * len(fewer)
    for p in performances:            # bones stay exact, the mouth is the energy's own
        np.testing.assert_allclose(p.sequence.face[:, frames.FACE['jawOpen']],
                                   performances[2].sequence.face[:, frames.FACE['jawOpen']])
    with pytest.raises(ValueError, match='energy must be in'):
        motion.energy_gains(2.5)


def test_the_head_nods_and_turns_on_the_beats(loaded):
    audio, rate, n = _speech_of(loaded)
    p = motion.perform(audio, rate, n, motion.STYLES['right_handed'], 1.0,
                       np.random.default_rng(3))
    head = np.degrees(p.sequence.head_rotation)
    assert head.std(axis=0).min() > 1.0            # degrees on every axis, a person's size
    speed = np.linalg.norm(np.diff(head, axis=0), axis=1).mean() * frames.FPS
    assert speed > 8.0                             # degrees per second
    at = [int(round(apex * frames.FPS)) for _, apex, _, _ in p.beats
          if 3 <= apex * frames.FPS < n - 3]
    nod = head[:, 1]
    assert np.mean([nod[i] - nod[max(0, i - 4)] for i in at]) > 1.0   # down onto the apex


def test_conversation_clips_have_two_voices_turns_and_overlaps(tmp_path):
    parser = argparse.ArgumentParser()
    corpus.add_arguments(parser)
    out = tmp_path / 'talk'
    corpus.main(parser.parse_args(['-o', str(out), '--minutes', '0.4', '--seed', '5',
                                   '--conversation', '1', '--energy', '0.5', '1.5',
                                   '--no-progress']))
    manifest = json.loads((out / 'dataset.json').read_text())
    assert manifest['conversation']['clips'] == len(manifest['clips']) >= 1
    assert 0.5 <= manifest['energy']['min'] <= manifest['energy']['max'] <= 1.5
    clip = clips.load_clip(str(out / manifest['clips'][0]['file']))
    assert clip.meta['conversation'] and len(clip.meta['speakers']) == 2
    assert {line[0] for line in clip.meta['sentences']} == {'A', 'B'}
    assert 0.5 <= clip.meta['energy'] <= 1.5
    assert len(clip.sequence) == int(round(len(clip.audio) * frames.FPS / clip.sample_rate))
    with pytest.raises(GestureError, match='--energy 0 3'):
        corpus.check_energy((0, 3))
    with pytest.raises(GestureError, match='--conversation must be'):
        corpus.check_conversation(1.5)


def test_conversation_turns_have_fillers_restarts_and_short_replies():
    rng = np.random.default_rng(0)
    turns = [texts.turn(rng) for _ in range(300)]
    assert sum(t in texts.SHORT_TURNS for t in turns) > 50
    assert any(t.lower().startswith(('um,', 'uh,', 'well,', 'you know,')) for t in turns)
    assert any(', ' in t and t.split(', ')[1].startswith(t.split(', ')[0]) for t in turns)


def test_pauses_set_the_silence_between_sentences(loaded, tmp_path):
    manifest, clips_all = loaded
    close = tmp_path / 'close'
    again = corpus.synth_corpus(str(close), MINUTES, seed=SEED, pauses=(0.1, 0.2),
                                progress=False)
    assert again['speech']['silence_between_sentences_s'] == [0.1, 0.2]
    assert manifest['speech']['silence_between_sentences_s'] == list(corpus.SILENCE_SECONDS)

    def gaps(clip):
        """Silences between speech of more than 50 ms, inside the clip's speech span."""
        t = clip.meta['speech_intervals']
        return [b[0] - a[1] for a, b in zip(t, t[1:])]

    for before in clips_all:
        if len(before.meta['sentences']) < 2:
            continue
        after = clips.load_clip(str(close / f'synth_{before.meta["seed"][1]:05d}.npz'))
        assert after.meta['speaker'] == before.meta['speaker']
        speech = [(a, b) for a, b in after.meta['speech_intervals']]
        covered = sum(b - a for a, b in speech) / (speech[-1][1] - speech[0][0])
        assert covered > 0.9, after.meta['speech_intervals']
        assert max(gaps(before), default=0.0) > max(gaps(after), default=0.0)


@pytest.mark.parametrize('pauses', [(0.5, 0.2), (-1, 1), (0, 11), ('a', 1), (1,)])
def test_bad_pauses_are_one_error(tmp_path, pauses):
    with pytest.raises(GestureError, match='--pauses'):
        corpus.synth_corpus(str(tmp_path / 'x'), 1, pauses=pauses, progress=False)
    assert not (tmp_path / 'x').exists()


def test_an_unknown_style_is_one_error_listing_the_styles(tmp_path):
    with pytest.raises(GestureError, match='no such teacher style; the styles are calm, '
                                           'energetic, left_handed, right_handed'):
        corpus.synth_corpus(str(tmp_path / 'x'), 1, styles=['calm', 'shy'], progress=False)
    with pytest.raises(GestureError, match='no such teacher style'):
        corpus.synth_corpus(str(tmp_path / 'x'), 1, styles=[], progress=False)
    assert not (tmp_path / 'x').exists()


@pytest.mark.parametrize('minutes', [0, -1, float('nan'), 'ten', 1e9])
def test_bad_minutes_is_a_gesture_error(tmp_path, minutes):
    with pytest.raises(GestureError, match='minutes'):
        corpus.synth_corpus(str(tmp_path / 'x'), minutes, progress=False)
    assert not (tmp_path / 'x').exists()


def test_bad_jobs_seed_and_folder(tmp_path):
    with pytest.raises(GestureError, match='jobs'):
        corpus.synth_corpus(str(tmp_path / 'x'), 1, jobs=0, progress=False)
    with pytest.raises(GestureError, match='seed'):
        corpus.synth_corpus(str(tmp_path / 'x'), 1, seed=-3, progress=False)
    (tmp_path / 'busy').mkdir()
    (tmp_path / 'busy' / 'notes.txt').write_text('mine')
    with pytest.raises(GestureError, match='not empty'):
        corpus.synth_corpus(str(tmp_path / 'busy'), 1, progress=False)
    assert (tmp_path / 'busy' / 'notes.txt').read_text() == 'mine'


def test_rerun_replaces_an_earlier_corpus(corpus_dir, tmp_path):
    folder = tmp_path / 'c'
    shutil.copytree(corpus_dir, folder)
    manifest = corpus.synth_corpus(str(folder), 0.2, seed=SEED, progress=False)
    files = sorted(p for p in os.listdir(folder) if p.endswith('.npz'))
    assert files == [c['file'] for c in manifest['clips']] == ['synth_00000.npz']


def test_phoneme_timing_against_audio_energy(loaded):
    manifest, _ = loaded
    timing = manifest['speech']['phoneme_timing']
    for key in ('accuracy_vs_energy_onsets', 'accuracy_vs_energy_offsets'):
        assert timing[key]['count'] >= 2             # one espeak-ng clip of a few sentences
        assert timing[key]['median_ms'] <= 10.0, timing
        assert timing[key]['p90_ms'] <= 25.0, timing
    assert timing['stress_matched'] > 0.9
    assert manifest['metrics']['unknown_phonemes'] == []


def test_library_speech_equals_the_espeak_ng_command(tmp_path):
    text, voice = 'Fish and ships, she said; whispering sounds.', 'en-gb-x-rp+m3'
    wav = tmp_path / 'cli.wav'
    subprocess.run(['espeak-ng', '-w', str(wav), '-v', voice, '-s', '150', '-p', '30', '-a',
                    '120', text], check=True)
    expected, rate = soundfile.read(str(wav), dtype='float32')
    # a fresh process: espeak-ng keeps synthesiser state between utterances
    code = ('import sys, numpy as np; from gesture_node.data.synth import speech; '
            f'u = speech.engine().synthesize({text!r}, {voice!r}, 150, 30, 50, 120); '
            f'np.save({str(tmp_path / "lib.npy")!r}, u.audio); print(u.sample_rate)')
    out = subprocess.run([sys.executable, '-c', code], check=True, capture_output=True,
                         text=True)
    assert int(out.stdout) == rate == 22050
    np.testing.assert_array_equal(np.load(tmp_path / 'lib.npy'), expected)


def test_utterance_events_words_and_stress():
    utt = speech.engine().synthesize('Hello world, this is a test.', 'en-us', 175, 50)
    assert [w for _, w in utt.words] == ['Hello', 'world', 'this', 'is', 'a', 'test']
    names = [p.name for p in utt.phonemes if not p.is_pause]
    assert names[:4] == ['h', '@', 'l', 'oU']
    stressed = [p.name for p in utt.phonemes if p.stress == 2]
    assert 'oU' in stressed and '3:' in stressed and 'E' in stressed
    starts = [p.start for p in utt.phonemes]
    assert starts == sorted(starts) and utt.phonemes[-1].end == pytest.approx(utt.duration)
    assert any(p.is_pause for p in utt.phonemes[1:-2])          # the comma pause
    with pytest.raises(GestureError, match='voice'):
        speech.engine().synthesize('hi', 'xx-nonexistent')
    with pytest.raises(GestureError, match='empty'):
        speech.engine().synthesize('  ', 'en-us')


def test_pitch_tracker_on_harmonic_tones_and_voices():
    rate = 16000
    t = np.arange(rate) / rate
    for f0 in (90.0, 150.0, 240.0, 330.0):
        tone = sum(np.sin(2 * np.pi * k * f0 * t) / k for k in range(1, 6))
        est, voiced = prosody.pitch_track(tone * 0.1, rate)
        assert voiced[5:-5].all()
        assert np.median(est[voiced]) == pytest.approx(f0, rel=0.02)
    noise = np.random.default_rng(0).normal(0, 0.1, rate)
    assert prosody.pitch_track(noise, rate)[1].mean() < 0.2
    medians = []
    for pitch in (20, 80):
        utt = speech.engine().synthesize('We painted the whole kitchen on Sunday.', 'en-us',
                                         160, pitch)
        audio = corpus.audio_io.resample(utt.audio, utt.sample_rate, rate)
        est, voiced = prosody.pitch_track(audio, rate)
        medians.append(np.median(est[voiced]))
    assert medians[1] > medians[0] * 1.3


def test_visemes_close_round_and_open():
    ph = [speech.Phoneme('_', 0.0, 0.3), speech.Phoneme('a', 0.3, 0.6),
          speech.Phoneme('p', 0.6, 0.7), speech.Phoneme('u:', 0.7, 1.0),
          speech.Phoneme('_', 1.0, 1.5)]
    mouth = visemes.mouth_track(ph, 23)
    f = frames.FACE
    at = {name: int(round(time * frames.FPS)) for name, time in
          (('pause', 0.1), ('a', 0.45), ('p', 0.65), ('u', 0.9), ('end', 1.45))}
    assert mouth[at['a'], f['jawOpen']] > 0.5
    assert mouth[at['p'], f['mouthClose']] > 0.3 > mouth[at['a'], f['mouthClose']]
    assert mouth[at['u'], f['mouthPucker']] > 0.3 > mouth[at['a'], f['mouthPucker']]
    assert mouth[at['pause']].max() < 0.05 and mouth[at['end']].max() < 0.05
    assert visemes.viseme_class('tS') == 'postalveolar' and visemes.viseme_class('_:') == 'pause'
    assert visemes.viseme_class('Q~') is None


def test_text_generator_is_varied_and_seeded():
    a = [texts.sentence(np.random.default_rng([3, i])) for i in range(200)]
    b = [texts.sentence(np.random.default_rng([3, i])) for i in range(200)]
    assert a == b
    assert len(set(a)) > 150
    words = [len(s.split()) for s in a]
    assert min(words) <= 2 and max(words) >= 20
    assert any(s.endswith('?') for s in a) and any(s.endswith('!') for s in a)
    assert any(',' in s for s in a)


def test_clip_plan_covers_the_minutes():
    for minutes in (0.5, 3.0, 61.0):
        plan = corpus.plan_clips(minutes, 0)
        assert all(10.0 <= d <= 40.0 for d in plan)
        assert sum(plan) == pytest.approx(minutes * 60)
    assert corpus.plan_clips(0.1, 0) == [10.0]


def _level_db(x):
    return 20 * np.log10(np.sqrt(np.mean(np.asarray(x, np.float64) ** 2)) + 1e-12)


def _tone_with_pause(rate=16000):
    t = np.arange(rate) / rate
    tone = 0.1 * np.sin(2 * np.pi * 440 * t)
    return np.concatenate([tone, np.zeros(rate), tone]).astype(np.float32)


def test_room_noise_floor_sits_at_the_snr_below_speech():
    rate, x = 16000, _tone_with_pause()
    chain = {'reverb': None, 'band': None, 'gain_db': None,
             'noise': {'snr_db': 30.0, 'beta': 1, 'hum_hz': None}}
    y = room.apply(x, rate, chain, np.random.default_rng(0))
    speech_db, pause_db = _level_db(y[:rate]), _level_db(y[rate + 2000:2 * rate - 2000])
    assert abs(speech_db - (-20.0)) < 1.0            # the training format's level
    assert abs((speech_db - pause_db) - 30.0) < 1.5  # the noise floor, 30 dB down
    clean = room.apply(x, rate, dict(chain, noise=None), np.random.default_rng(0))
    assert _level_db(clean[rate + 2000:2 * rate - 2000]) < -200   # no chain, no noise


def test_room_reverb_band_and_gain():
    rate, x = 16000, _tone_with_pause()
    rng = np.random.default_rng(1)
    dry = {'reverb': None, 'band': None, 'noise': None, 'gain_db': None}
    wet = room.apply(x, rate, dict(dry, reverb={'rt60_s': 0.5, 'wet': 0.5}), rng)
    tail = wet[rate + 800:rate + 2400]          # 50-150 ms after the tone stops
    assert -60 < _level_db(tail) < -25           # the room rings on, then decays
    assert _level_db(wet[rate + 12000:2 * rate]) < _level_db(tail) - 20
    t = np.arange(rate) / rate
    low = (0.1 * np.sin(2 * np.pi * 60 * t) + 0.1 * np.sin(2 * np.pi * 1000 * t)).astype(
        np.float32)
    band = room.apply(low, rate, dict(dry, band={'highpass_hz': 250, 'lowpass_hz': 3400}), rng)
    spectrum = np.abs(np.fft.rfft(band))
    assert spectrum[60] < 0.1 * spectrum[1000]    # 1 Hz bins: 60 Hz is cut, 1 kHz passes
    quiet = room.apply(x, rate, dict(dry, gain_db=-10.0), rng)
    assert abs(_level_db(quiet[:rate]) - (-30.0)) < 1.0


def test_room_chain_is_drawn_from_the_seed_and_recorded(loaded):
    a, b = (room.draw(np.random.default_rng([3, 4])) for _ in range(2))
    assert a == b
    json.dumps(a)
    chains = [room.draw(np.random.default_rng([0, i])) for i in range(200)]
    assert 0.7 < np.mean([c['noise'] is not None for c in chains]) < 0.97
    assert 0.3 < np.mean([c['reverb'] is not None for c in chains]) < 0.7
    manifest, clip_list = loaded
    assert manifest['audio']['recording_chain']['noise']['snr_db'] == list(room.SNR_DB)
    assert 0.05 < np.mean([c['phone'] for c in chains]) < 0.3
    for clip in clip_list:
        assert set(clip.meta['recording']) == {'reverb', 'band', 'phone', 'noise', 'gain_db'}


def test_the_telephone_line_is_narrow_band():
    rate = 16000
    x = (0.1 * np.random.default_rng(0).standard_normal(rate)).astype(np.float32)
    line = room.telephone(x, rate)
    assert line.shape == x.shape
    spectrum = np.abs(np.fft.rfft(line))                  # 1 Hz bins
    assert spectrum[4500:].mean() < 0.01 * spectrum[800:3000].mean()
    assert spectrum[:150].mean() < 0.1 * spectrum[800:3000].mean()


def test_the_cards_energy_meaning_names_the_teachers_swell():
    meaning = motion.rules()['energy']
    assert ' / '.join(f'{v:g}' for v in motion.SWELL_DEG) in meaning
    assert motion.energy_gains(2.0).amplitude == pytest.approx(0.3 + 0.85 + 0.25)
    assert '+ 0.25 per unit' in meaning and '(1.6 - 0.6 e) up to 1' in meaning
