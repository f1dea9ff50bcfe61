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
Recording conditions for the synthetic corpus: the room and the microphone that TTS lacks.

espeak-ng writes studio-clean audio with digital silence between sentences; real speech has a
noise floor, a room and a microphone. A model that only ever heard clean TTS treats the noise
of a real pause as "not silence" and its learnt motion shrinks on real voices (measured on the
2026-12 default model: arm speed 0.147 m/s on held-out TTS, 0.060 m/s on BEAT2 speech). So each
clip is heard through one random recording chain, drawn from the clip's own generator:

1. room (probability ``P_REVERB``): convolution with an exponentially decaying noise impulse
   response, RT60 in ``RT60_S``, wet/dry ratio in ``WET``;
2. microphone band (probability ``P_BAND``): 2nd-order Butterworth high-pass at ``HIGHPASS_HZ``
   and low-pass at ``LOWPASS_HZ`` (laptop, headset and telephone-like channels); or, with
   probability ``P_PHONE``, a telephone / radio line instead: 4th-order band-pass
   ``PHONE_BAND_HZ``, resampled to 8 kHz and back, mu-law coded (narrow-band speech);
3. noise floor (probability ``P_NOISE``): coloured noise (spectral slope 1/f^beta, beta in
   {0, 1, 2}: white, pink, brown), ``SNR_DB`` below the active speech level, plus mains hum
   (50 or 60 Hz and harmonics) with probability ``P_HUM``;
4. the loudness normalisation of the training format (active speech at -20 dBFS), then, with
   probability ``P_GAIN``, a level change in ``GAIN_DB`` (a live microphone is not normalised).

The motion teacher hears the clean speech: conditions change what the model hears, never
what the teacher does.
"""

import numpy as np
from scipy.signal import butter, fftconvolve, sosfilt

from gesture_node.audio import io as audio_io

P_REVERB = 0.5
RT60_S = (0.15, 0.6)
WET = (0.1, 0.5)
P_BAND = 0.5
HIGHPASS_HZ = (50.0, 250.0)
LOWPASS_HZ = (3400.0, 7500.0)
P_PHONE = 0.15
PHONE_BAND_HZ = (300.0, 3400.0)
PHONE_RATE = 8000
P_NOISE = 0.85
SNR_DB = (8.0, 45.0)
P_HUM = 0.15
P_GAIN = 0.3
GAIN_DB = (-12.0, 6.0)


def draw(rng):
    """Draw one recording chain: a JSON-able dict (None for a stage that is not used)."""
    def maybe(p, value):
        return value() if rng.random() < p else None

    return {
        'reverb': maybe(P_REVERB, lambda: {'rt60_s': round(float(rng.uniform(*RT60_S)), 3),
                                           'wet': round(float(rng.uniform(*WET)), 3)}),
        'band': maybe(P_BAND, lambda: {'highpass_hz': round(float(rng.uniform(*HIGHPASS_HZ))),
                                       'lowpass_hz': round(float(rng.uniform(*LOWPASS_HZ)))}),
        'phone': bool(rng.random() < P_PHONE),
        'noise': maybe(P_NOISE, lambda: {'snr_db': round(float(rng.uniform(*SNR_DB)), 1),
                                         'beta': int(rng.integers(0, 3)),
                                         'hum_hz': (int(rng.choice([50, 60]))
                                                    if rng.random() < P_HUM else None)}),
        'gain_db': maybe(P_GAIN, lambda: round(float(rng.uniform(*GAIN_DB)), 1)),
    }


def coloured_noise(n, beta, rng):
    """Return ``n`` samples of unit-RMS noise with a 1/f^beta power spectrum."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.arange(spectrum.size, dtype=float)
    f[0] = 1.0
    noise = np.fft.irfft(spectrum / f ** (beta / 2.0), n)
    return noise / max(float(np.sqrt(np.mean(noise ** 2))), 1e-12)


def impulse_response(rate, rt60_s, rng):
    """Return a reverberant tail: noise decaying to -60 dB at ``rt60_s``, unit energy."""
    n = int(rate * rt60_s)
    t = np.arange(n) / rate
    tail = rng.standard_normal(n) * 10.0 ** (-3.0 * t / rt60_s)
    tail[0] = 0.0
    return tail / max(float(np.sqrt(np.sum(tail ** 2))), 1e-12)


def active_rms(x, rate):
    """RMS of the louder half of 20 ms blocks: the level of the speech, not of the pauses."""
    block = max(1, int(0.02 * rate))
    n = x.size // block
    if n == 0:
        return float(np.sqrt(np.mean(x ** 2))) if x.size else 0.0
    power = np.mean(x[:n * block].reshape(n, block) ** 2, axis=1)
    return float(np.sqrt(np.mean(power[power >= np.median(power)])))


def apply(x, rate, chain, rng):
    """Return clean speech ``x`` (float, ``rate`` Hz) as heard through ``chain`` (see draw)."""
    y = np.asarray(x, np.float64)
    if chain['reverb']:
        ir = impulse_response(rate, chain['reverb']['rt60_s'], rng)
        wet = fftconvolve(y, ir)[:y.size]
        y = y + chain['reverb']['wet'] * wet
    if chain['band']:
        nyquist = rate / 2.0
        for kind, key in (('highpass', 'highpass_hz'), ('lowpass', 'lowpass_hz')):
            cutoff = min(chain['band'][key], 0.95 * nyquist)
            y = sosfilt(butter(2, cutoff, btype=kind, fs=rate, output='sos'), y)
    if chain.get('phone'):
        y = telephone(y, rate)
    if chain['noise']:
        level = active_rms(y, rate) * 10.0 ** (-chain['noise']['snr_db'] / 20.0)
        y = y + level * coloured_noise(y.size, chain['noise']['beta'], rng)
        if chain['noise']['hum_hz']:
            t = np.arange(y.size) / rate
            hum = sum(np.sin(2 * np.pi * k * chain['noise']['hum_hz'] * t + rng.uniform(0, 6.3))
                      / k for k in (1, 2, 3))
            y = y + 0.5 * level * hum / np.sqrt(np.mean(hum ** 2))
    y = audio_io.normalize_loudness(y.astype(np.float32), rate)
    if chain['gain_db'] is not None:
        y = np.clip(y * 10.0 ** (chain['gain_db'] / 20.0), -1.0, 1.0)
    return np.asarray(y, np.float32)


def telephone(x, rate, mu=255):
    """Return ``x`` as a telephone / radio line hears it: band-passed, 8 kHz, mu-law."""
    y = sosfilt(butter(4, PHONE_BAND_HZ, btype='bandpass', fs=rate, output='sos'),
                np.asarray(x, np.float64))
    narrow = audio_io.resample(y.astype(np.float32), rate, PHONE_RATE).astype(np.float64)
    peak = max(float(np.abs(narrow).max()), 1e-9)
    z = np.clip(narrow / peak, -1.0, 1.0)
    code = np.round((np.sign(z) * np.log1p(mu * np.abs(z)) / np.log1p(mu) + 1.0) / 2.0 * mu)
    z = 2.0 * code / mu - 1.0
    narrow = np.sign(z) * ((1.0 + mu) ** np.abs(z) - 1.0) / mu * peak
    out = audio_io.resample(narrow.astype(np.float32), PHONE_RATE, rate).astype(np.float64)
    return np.pad(out, (0, max(0, y.size - out.size)))[:y.size]


def describe():
    """Return the chain's probabilities and ranges as a JSON-able dict (for dataset.json)."""
    return {'reverb': {'p': P_REVERB, 'rt60_s': list(RT60_S), 'wet': list(WET)},
            'band': {'p': P_BAND, 'highpass_hz': list(HIGHPASS_HZ),
                     'lowpass_hz': list(LOWPASS_HZ)},
            'phone': {'p': P_PHONE, 'band_hz': list(PHONE_BAND_HZ), 'rate': PHONE_RATE,
                      'coding': 'mu-law 255'},
            'noise': {'p': P_NOISE, 'snr_db': list(SNR_DB), 'beta': [0, 1, 2], 'p_hum': P_HUM},
            'gain': {'p': P_GAIN, 'gain_db': list(GAIN_DB)},
            'order': 'reverb, band, phone, noise, normalize_loudness (-20 dBFS), gain'}
