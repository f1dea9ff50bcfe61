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
The robot's own speech: text -> espeak-ng -> mono float32 samples at 16 kHz.

espeak-ng is run as a command (``espeak-ng --stdout``, the text on stdin so that text starting
with '-' is not read as an option); its 22050 Hz WAV is resampled to 16 kHz. The level is
espeak-ng's own: loudness normalisation is the feature pipeline's job.
"""

import io
import shutil
import subprocess

import numpy as np
import soundfile

from gesture_node.audio.io import resample
from gesture_node.errors import GestureError

SAMPLE_RATE = 16000
RATE_WPM_RANGE = (80, 450)     # espeak-ng's speed range (words per minute)
PITCH_RANGE = (0, 99)


def _check_range(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise GestureError(f'tts: {name} must be a number in [{lo}, {hi}], got {value!r}')
    return int(round(value))


def speak(text, voice='en-us', rate_wpm=160, pitch=50):
    """Synthesise ``text`` with espeak-ng; return mono float32 samples at 16 kHz."""
    if not isinstance(text, str) or not text.strip():
        raise GestureError('tts: nothing to say (empty text)')
    rate_wpm = _check_range('rate_wpm', rate_wpm, *RATE_WPM_RANGE)
    pitch = _check_range('pitch', pitch, *PITCH_RANGE)
    exe = shutil.which('espeak-ng')
    if exe is None:
        raise GestureError('tts: espeak-ng not found (install it: apt-get install espeak-ng)')
    cmd = [exe, '--stdout', '--stdin', '-v', str(voice), '-s', str(rate_wpm), '-p', str(pitch)]
    try:
        proc = subprocess.run(cmd, input=text.encode('utf-8'), capture_output=True, timeout=120,
                              check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise GestureError(f'tts: could not run espeak-ng ({e})') from None
    why = proc.stderr.decode(errors='replace').strip().splitlines()
    if proc.returncode != 0:
        reason = why[-1] if why else f'exit code {proc.returncode}'
        raise GestureError(f'tts: espeak-ng failed for voice {voice!r}: {reason}')
    try:
        samples, rate = soundfile.read(io.BytesIO(proc.stdout), dtype='float32', always_2d=True)
    except soundfile.LibsndfileError as e:
        raise GestureError(f'tts: espeak-ng produced no readable audio ({e.error_string})') \
            from None
    samples = samples.mean(axis=1)
    if samples.size == 0 or not np.any(samples):
        raise GestureError(f'tts: espeak-ng produced silence for {text[:40]!r}')
    return resample(samples, rate, SAMPLE_RATE)
