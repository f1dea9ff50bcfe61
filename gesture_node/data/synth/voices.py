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
The corpus's voices: espeak-ng, flite and festival speakers, and speaker perturbation.

A voice is named ``engine:name``: ``espeak:en-us+m3`` (an espeak-ng voice, with phoneme
timing), ``espeak:de`` (espeak-ng's other languages reading the corpus's English text with
their own rules and prosody), ``flite:slt``, ``festival:kal_diphone``. flite and festival
come from Debian (``flite``; ``festival`` with the festvox voices of ``FESTIVAL_VOICES``),
all DFSG-free. They give audio only: the teacher times its motion from the audio
(gesture_node.audio.prosody), and their mouths follow the loudness.

Perturbation (``perturb``, sox): the speaker's pitch moved by ±3 semitones, tempo 0.85-1.2,
and vocal-tract length by resampling the spectrum by 0.9-1.1 (sox ``speed`` with the pitch
moved back), so one voice becomes many speakers.
"""

import os
import shutil
import subprocess
import tempfile

import numpy as np
import soundfile

from gesture_node.audio import io as audio_io
from gesture_node.data.synth import speech
from gesture_node.errors import GestureError

ESPEAK_LANGUAGES = ('de', 'fr', 'es', 'it', 'pt', 'nl', 'pl', 'cs', 'fi', 'ru', 'ca', 'sv',
                    'hu', 'tr', 'el', 'hi')
FLITE_VOICES = ('slt', 'awb', 'rms', 'kal16')
FESTIVAL_VOICES = ('kal_diphone', 'ked_diphone', 'cmu_us_slt_arctic_hts', 'upc_ca_ona_hts',
                   'czech_ph', 'suo_fi_lj_diphone', 'hy_fi_mv_diphone', 'lp_diphone',
                   'pc_diphone', 'msu_ru_nsh_clunits')
PITCH_SEMITONES = (-3.0, 3.0)
TEMPO = (0.85, 1.2)
VOCAL_TRACT = (0.9, 1.1)
TIMEOUT_S = 120


def espeak_voices():
    """List the espeak-ng voices: English accents x variants, and the other languages."""
    english = [a + ('+' + v if v else '') for a in speech.ACCENTS for v in speech.VARIANTS]
    return ['espeak:' + v for v in english + list(ESPEAK_LANGUAGES)]


def all_voices():
    """Every voice name the corpus knows, whether or not its engine is installed."""
    return (espeak_voices() + ['flite:' + v for v in FLITE_VOICES]
            + ['festival:' + v for v in FESTIVAL_VOICES])


def installed(engine):
    """Whether an engine ('espeak', 'flite', 'festival') can run here."""
    if engine == 'espeak':
        return True          # a hard dependency (speech.engine() says so if missing)
    return shutil.which({'flite': 'flite', 'festival': 'text2wave'}[engine]) is not None


def check_voice(name):
    """Raise GestureError for a voice that does not exist, listing the ones that do."""
    if name in all_voices():
        return name
    engines = {}
    for v in all_voices():
        engine, voice = v.split(':', 1)
        engines.setdefault(engine, []).append(voice)
    listing = '; '.join(f'{e}: {", ".join(v if e != "espeak" else v[:12] + ["..."])}'
                        for e, v in engines.items())
    raise GestureError(f'unknown voice {name!r}; voices are engine:name ({listing})')


class CommandVoice:
    """A flite or festival voice: text in, audio out (no phoneme timing)."""

    def __init__(self, name):
        self.name = check_voice(name)
        self.engine, self.voice = name.split(':', 1)
        if not installed(self.engine):
            package = 'flite' if self.engine == 'flite' else 'festival and festvox-* voices'
            raise GestureError(f'{name}: {self.engine} is not installed (Debian: {package})')

    def synthesize(self, text):
        """Say ``text``; return an Utterance (audio at the voice's rate, no phonemes)."""
        with tempfile.TemporaryDirectory(prefix='gesture_voice_') as tmp:
            out = os.path.join(tmp, 'out.wav')
            if self.engine == 'flite':
                command, stdin = ['flite', '-voice', self.voice, '-t', text, '-o', out], None
            else:
                command = ['text2wave', '-eval', f'(voice_{self.voice})', '-o', out]
                stdin = text
            try:
                result = subprocess.run(command, input=stdin, capture_output=True, text=True,
                                        timeout=TIMEOUT_S)
            except subprocess.TimeoutExpired:
                raise GestureError(f'{self.name}: no audio after {TIMEOUT_S} s') from None
            if result.returncode != 0 or not os.path.isfile(out):
                reason = (result.stderr.strip().splitlines() or [f'exit {result.returncode}'])
                raise GestureError(f'{self.name}: synthesis failed ({reason[-1]})')
            try:
                samples, rate = soundfile.read(out, dtype='float32', always_2d=True)
            except (RuntimeError, soundfile.LibsndfileError) as e:
                raise GestureError(f'{self.name}: no readable audio for {text!r} ({e})') from None
        if samples.size == 0 or not np.isfinite(samples).all():
            raise GestureError(f'{self.name}: empty or non-finite audio for {text!r}')
        return speech.Utterance(text, samples.mean(axis=1), int(rate), [])


def audio_span(x, rate, threshold_db=-40.0):
    """(first, last) second where ``x`` is within ``threshold_db`` of its peak level."""
    x = np.asarray(x, np.float64)
    hop = max(1, rate // 100)
    n = x.size // hop
    if n == 0:
        return 0.0, 0.0
    level = np.sqrt(np.mean(x[:n * hop].reshape(n, hop) ** 2, axis=1))
    loud = np.flatnonzero(level > level.max() * 10 ** (threshold_db / 20.0))
    if loud.size == 0 or level.max() <= 0:
        return 0.0, 0.0
    return loud[0] * hop / rate, (loud[-1] + 1) * hop / rate


def draw_perturbation(rng, p=0.7):
    """Draw a speaker perturbation (or none, with probability 1 - p) as a dict."""
    if rng.random() >= p:
        return {'pitch_semitones': 0.0, 'tempo': 1.0, 'vocal_tract': 1.0}
    return {'pitch_semitones': round(float(rng.uniform(*PITCH_SEMITONES)), 3),
            'tempo': round(float(rng.uniform(*TEMPO)), 3),
            'vocal_tract': round(float(rng.uniform(*VOCAL_TRACT)), 3)}


def time_factor(perturbation):
    """How much longer the perturbed audio is than the original (phoneme times scale so)."""
    return 1.0 / (perturbation['tempo'] * perturbation['vocal_tract'])


def perturb(x, rate, perturbation):
    """Apply a perturbation to mono float audio with sox; return float32 at ``rate``."""
    if perturbation == {'pitch_semitones': 0.0, 'tempo': 1.0, 'vocal_tract': 1.0}:
        return np.asarray(x, np.float32)
    speed = perturbation['vocal_tract']
    cents = 100.0 * perturbation['pitch_semitones'] - 1200.0 * np.log2(speed)
    raw = ['-t', 'f32', '-r', str(rate), '-c', '1']
    effects = ['speed', f'{speed:.5f}', 'pitch', f'{cents:.2f}', 'tempo', '-s',
               f'{perturbation["tempo"]:.5f}', 'rate', str(rate)]
    command = ['sox', '-q', '-D'] + raw + ['-'] + raw + ['-'] + effects
    try:
        result = subprocess.run(command, input=np.asarray(x, '<f4').tobytes(),
                                capture_output=True, timeout=TIMEOUT_S)
    except FileNotFoundError:
        raise GestureError('sox is not installed (Debian: sox)') from None
    if result.returncode != 0:
        raise GestureError(f'sox failed: {result.stderr.decode(errors="replace").strip()}')
    y = np.frombuffer(result.stdout, '<f4').astype(np.float32)
    return np.clip(y, -1.0, 1.0)


def to_training_rate(utterance, rate):
    """Return the utterance's audio resampled to ``rate``."""
    return audio_io.resample(utterance.audio, utterance.sample_rate, rate)
