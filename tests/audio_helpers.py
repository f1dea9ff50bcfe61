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
Helpers of the audio tests: a speech clip, a private PulseAudio daemon, MFCC alignment.

The PulseAudio daemon is tests/start_pulseaudio.sh run with a private GESTURE_PULSE_DIR, so
a test can load and unload its own null sinks (a vanishing microphone) without disturbing
anyone else's; PortAudio reaches it through ALSA's 'pulse' device, PULSE_SOURCE / PULSE_SINK
choosing the source and sink.
"""

import contextlib
import os
import pathlib
import shlex
import shutil
import subprocess
import tempfile

import numpy as np
import pytest

from gesture_node.audio import features
from gesture_node.audio import io as audio_io
from gesture_node.audio.io import load_audio, write_wav
from shared_folder import SHARED_DATA

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_SPEECH = SHARED_DATA / 'speech' / 'lj'
SPEECH_CLIP = 'LJ001-0174.wav'      # 3.4 s of read English speech, 16 kHz mono
TTS_TEXT = 'The robot raises both hands, then it points at the door and nods twice.'


def syllables(times, accented, rate=16000, length=0.16, gain=2.5, semitones=4.0, stretch=1.6,
              f0=140.0, harmonics=5):
    """
    Voiced 'syllables' (harmonic tones in raised-cosine envelopes) starting at ``times``.

    Accented ones are ``gain`` louder (2.5: 8 dB), ``semitones`` higher and ``stretch`` longer.
    """
    duration = max(times) + 1.0
    t = np.arange(int(duration * rate)) / rate
    x = np.zeros_like(t)
    for start, accent in zip(times, accented):
        n = length * (stretch if accent else 1.0)
        pitch = f0 * (2 ** (semitones / 12) if accent else 1.0)
        inside = (t >= start) & (t < start + n)
        env = np.sin(np.pi * (t[inside] - start) / n) ** 2 * (gain if accent else 1.0)
        x[inside] += env * sum(np.sin(2 * np.pi * k * pitch * t[inside]) / k
                               for k in range(1, harmonics + 1))
    return audio_io.normalize_loudness(0.1 * x, rate)


def noise_bursts(seconds=6.0, seed=0):
    """Return 16 kHz noise bursts with silences (1.7 Hz): features that change in time."""
    rng = np.random.default_rng(seed)
    n = int(seconds * features.SAMPLE_RATE)
    envelope = (np.sin(np.arange(n) / features.SAMPLE_RATE * 2 * np.pi * 1.7) > 0).astype(float)
    return 0.2 * envelope * rng.standard_normal(n)


def speech_wav(folder):
    """Return a short speech WAV: real speech from ../shared/data, else espeak-ng speech."""
    real = SHARED_SPEECH / SPEECH_CLIP
    if real.is_file():
        return real
    if shutil.which('espeak-ng') is None:
        pytest.skip(f'no speech: {real} absent and espeak-ng not installed')
    from gesture_node.audio.tts import speak
    path = pathlib.Path(folder) / 'speech.wav'
    write_wav(path, speak(TTS_TEXT), 16000)
    return path


def long_speech_wav(folder, seconds):
    """
    Return a WAV of :func:`speech_wav` repeated (0.4 s apart) to at least ``seconds``.

    The audio_player sends MFCC ``lead_s`` (6.5 s) ahead, so a scheduled gesture node
    publishes every frame of a shorter file in one burst as the graph starts; a subscriber
    matched a moment later sees none of them. Speech longer than the lead keeps frames coming.
    """
    samples, rate = load_audio(str(speech_wav(folder)), 16000)
    gap = np.zeros(int(0.4 * rate), np.float32)
    repeats = int(np.ceil(seconds * rate / (len(samples) + len(gap))))
    path = pathlib.Path(folder) / 'long_speech.wav'
    write_wav(path, np.concatenate([np.concatenate([samples, gap])] * repeats), rate)
    return path


def best_alignment(rows, reference_audio, max_lag=None, deltas='centered'):
    """
    Align MFCC ``rows`` with the offline MFCC (``deltas``) of ``reference_audio`` (16 kHz).

    Tries every row lag and sub-frame sample shifts (16 per frame) of the reference; returns
    (mean Pearson r over the 28 columns, row lag, sample shift, per-column r).
    """
    best = (-2.0, 0, 0, None)
    hop = 16000 // 15
    for shift in range(0, hop, hop // 16):
        ref = features.mfcc(np.concatenate([np.zeros(shift, np.float32), reference_audio]),
                            deltas)
        lags = range(0, len(rows) - len(ref) + 1) if max_lag is None else range(max_lag + 1)
        for lag in lags:
            seg = rows[lag:lag + len(ref)]
            if len(seg) < len(ref):
                break
            r = np.array([np.corrcoef(seg[:, j], ref[:, j])[0, 1] for j in range(ref.shape[1])])
            if r.mean() > best[0]:
                best = (float(r.mean()), lag, shift, r)
    return best


class PulseDaemon:
    """A private PulseAudio daemon: load/unload null sinks, play files into them."""

    def __init__(self, env):
        self.env = env

    def pactl(self, *args):
        """Run pactl against this daemon; return its stdout."""
        proc = subprocess.run(['pactl', *args], env=self.env, capture_output=True, text=True,
                              timeout=20)
        assert proc.returncode == 0, f'pactl {" ".join(args)}: {proc.stderr}'
        return proc.stdout.strip()

    def load_sink(self, name, rate=48000):
        """Load a null sink ``name`` (its monitor is ``name.monitor``); return the module id."""
        return self.pactl('load-module', 'module-null-sink', f'sink_name={name}', f'rate={rate}')

    def unload(self, module):
        """Unload a module (a sink and its monitor vanish)."""
        self.pactl('unload-module', str(module))

    def unload_all_sinks(self):
        """Unload every null sink (so nothing can take over a vanished sink's streams)."""
        for line in self.pactl('list', 'short', 'modules').splitlines():
            fields = line.split('\t')
            if len(fields) > 1 and fields[1] == 'module-null-sink':
                self.unload(fields[0])

    def play(self, path, sink):
        """Start playing an audio file into ``sink``; return the Popen."""
        return subprocess.Popen(['paplay', '-d', sink, str(path)], env=self.env,
                                stderr=subprocess.DEVNULL)


@contextlib.contextmanager
def private_pulseaudio():
    """Start a private PulseAudio daemon, point this process at it, stop it afterwards."""
    if shutil.which('pulseaudio') is None or shutil.which('pactl') is None:
        pytest.skip('PulseAudio is not installed (make system-packages installs it)')
    folder = tempfile.mkdtemp(prefix='gpulse-')
    env = dict(os.environ, GESTURE_PULSE_DIR=folder)
    script = REPO / 'tests' / 'start_pulseaudio.sh'
    proc = subprocess.run([str(script)], env=env, capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        shutil.rmtree(folder, ignore_errors=True)
        pytest.skip(f'PulseAudio not reachable: {proc.stderr.strip()[-200:]}')
    patch = pytest.MonkeyPatch()
    try:
        for line in proc.stdout.splitlines():
            if line.startswith('export '):
                key, value = line[len('export '):].split('=', 1)
                value = shlex.split(value)[0]
                env[key] = value
                patch.setenv(key, value)
        import sounddevice
        if not any(d['name'] == 'pulse' for d in sounddevice.query_devices()):
            sounddevice._terminate()    # PortAudio lists ALSA's pulse device only when a
            sounddevice._initialize()   # server was reachable at its start
        if not any(d['name'] == 'pulse' for d in sounddevice.query_devices()):
            pytest.skip("PortAudio has no 'pulse' device (install libasound2-plugins)")
        yield PulseDaemon(env)
    finally:
        subprocess.run([str(script), '--stop'], env=env, capture_output=True, timeout=30)
        patch.undo()
        shutil.rmtree(folder, ignore_errors=True)
