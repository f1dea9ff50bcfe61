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

"""The corpus's voices: flite, festival, espeak-ng languages, speaker perturbation, real speech."""

import os
import shutil

import numpy as np
import pytest
import soundfile

from gesture_node.audio import prosody
from gesture_node.data import clips
from gesture_node.data.synth import corpus
from gesture_node.data.synth import speech
from gesture_node.data.synth import voices
from gesture_node.errors import GestureError

RATE = 16000


def test_unknown_voice_is_one_error_listing_the_voices():
    with pytest.raises(GestureError, match=r"unknown voice 'flite:bob'.*flite: slt, awb"):
        voices.check_voice('flite:bob')
    assert voices.check_voice('festival:kal_diphone') == 'festival:kal_diphone'
    assert 'espeak:de' in voices.all_voices() and 'espeak:en-us+m3' in voices.all_voices()


@pytest.mark.parametrize('name', ['flite:slt', 'flite:kal16', 'festival:kal_diphone',
                                  'festival:lp_diphone'])
def test_command_voices_speak(name):
    engine = name.split(':')[0]
    if not voices.installed(engine):
        pytest.skip(f'{engine} is not installed (make setup-train installs it)')
    utt = voices.CommandVoice(name).synthesize('Well, I think that is a really good idea.')
    assert utt.phonemes == [] and utt.audio.dtype == np.float32
    assert 1.0 < utt.duration < 6.0 and np.abs(utt.audio).max() > 0.05
    first, last = voices.audio_span(utt.audio, utt.sample_rate)
    assert 0.0 <= first < last <= utt.duration
    x = voices.to_training_rate(utt, RATE)
    assert len(prosody.analyse(x, RATE).nuclei) >= 5     # about 12 syllables


def test_perturbation_moves_pitch_and_tempo():
    engine = speech.engine()
    utt = engine.synthesize('This is a fairly long sentence, spoken at an even pace.',
                            voice='en-us', rate=160, pitch=50, pitch_range=10, amplitude=100)
    x = voices.to_training_rate(utt, RATE)
    change = {'pitch_semitones': 3.0, 'tempo': 1.2, 'vocal_tract': 1.1}
    y = voices.perturb(x, RATE, change)
    assert abs(y.size / x.size - voices.time_factor(change)) < 0.03
    f0x, vx = prosody.pitch_track(x, RATE)
    f0y, vy = prosody.pitch_track(y, RATE)
    semitones = 12 * np.log2(np.median(f0y[vy]) / np.median(f0x[vx]))
    assert abs(semitones - 3.0) < 1.0
    same = {'pitch_semitones': 0.0, 'tempo': 1.0, 'vocal_tract': 1.0}
    np.testing.assert_array_equal(voices.perturb(x, RATE, same), x.astype(np.float32))
    rng = np.random.default_rng(0)
    drawn = [voices.draw_perturbation(rng) for _ in range(200)]
    assert all(-3 <= d['pitch_semitones'] <= 3 and 0.85 <= d['tempo'] <= 1.2 for d in drawn)


@pytest.mark.skipif(shutil.which('sox') is None, reason='sox is not installed')
def test_real_speech_becomes_clips_with_teacher_motion(tmp_path):
    engine = speech.engine()
    folder = tmp_path / 'recordings'
    folder.mkdir()
    for i, text in enumerate(['Good morning, everyone, and welcome.',
                              'Today we will talk about robots that move their hands.']):
        utt = engine.synthesize(text, voice='en', rate=150, pitch=40, pitch_range=50,
                                amplitude=100)
        soundfile.write(str(folder / f'rec_{i}.wav'), utt.audio, utt.sample_rate)
    (folder / 'notes.txt').write_text('not audio')
    out = tmp_path / 'corpus'
    manifest = corpus.synth_corpus(str(out), 0.2, seed=1, progress=False,
                                   real_speech=[str(folder)])
    real = [c for c in manifest['clips'] if c['file'].startswith('real_')]
    assert len(real) == 1 and real[0]['voice'] == 'real' and real[0]['beats'] >= 1
    assert manifest['real_speech']['files'] == 2
    clip = clips.load_clip(str(out / real[0]['file']))
    assert clip.meta['files'] == ['rec_0.wav', 'rec_1.wav'] or sorted(
        clip.meta['files']) == ['rec_0.wav', 'rec_1.wav']
    assert clip.meta['nuclei'] >= 10 and np.isfinite(clip.sequence.body).all()
    with pytest.raises(GestureError, match='no audio files'):
        corpus.synth_corpus(str(tmp_path / 'x'), 0.2, real_speech=[str(tmp_path / 'corpus')])


@pytest.mark.skipif(shutil.which('sox') is None, reason='sox is not installed')
def test_real_speech_copies_are_new_speakers(tmp_path):
    """--real-speech-copies 3 --minutes 0: the recording as is, then two perturbed speakers."""
    folder = tmp_path / 'recordings'
    folder.mkdir()
    utt = speech.engine().synthesize('We will talk about robots that move their hands.',
                                     voice='en', rate=150, pitch=40, pitch_range=50,
                                     amplitude=100)
    soundfile.write(str(folder / 'rec.wav'), utt.audio, utt.sample_rate)
    out = tmp_path / 'corpus'
    manifest = corpus.synth_corpus(str(out), 0, seed=3, progress=False,
                                   real_speech=[str(folder)], real_copies=3)
    assert [c['voice'] for c in manifest['clips']] == ['real', 'real-perturbed', 'real-perturbed']
    assert manifest['real_speech']['copies'] == 3
    loaded = [clips.load_clip(str(out / c['file'])) for c in manifest['clips']]
    assert loaded[0].meta['perturbation'] == {'pitch_semitones': 0.0, 'tempo': 1.0,
                                              'vocal_tract': 1.0}
    changes = [c.meta['perturbation'] for c in loaded[1:]]
    assert changes[0] != changes[1] and all(c['tempo'] != 1.0 for c in changes)
    for clip in loaded:
        assert clip.meta['nuclei'] >= 5 and np.isfinite(clip.sequence.body).all()
    with pytest.raises(GestureError, match='--real-speech-copies must be a whole number'):
        corpus.synth_corpus(str(tmp_path / 'y'), 0, real_speech=[str(folder)], real_copies=0)
    with pytest.raises(GestureError, match='0 only with --real-speech'):
        corpus.synth_corpus(str(tmp_path / 'z'), 0)


def test_a_voice_that_writes_no_audio_is_a_clear_error(tmp_path, monkeypatch):
    """A broken engine (here a flite that writes an empty file) fails one sentence clearly."""
    fake = tmp_path / 'bin'
    fake.mkdir()
    script = fake / 'flite'
    script.write_text('#!/bin/sh\nwhile [ "$1" != "-o" ]; do shift; done; : > "$2"\n')
    script.chmod(0o755)
    monkeypatch.setenv('PATH', f'{fake}:{os.environ["PATH"]}')
    with pytest.raises(GestureError, match="flite:slt: no readable audio for 'Hello.'"):
        voices.CommandVoice('flite:slt').synthesize('Hello.')
