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
The ROS-free audio cores: resampler, VAD, AGC, live capture, scheduled feed, output, TTS.

LiveCapture runs here against an emulated sound card (sounddevice.InputStream's constructor,
callback, time_info and status flags, driven on a fake clock), so device loss, overflows and
backoff are exact and fast; tests/test_microphone_node.py runs it on a real PulseAudio card.
"""

import shutil
import threading
import types

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import sounddevice

from audio_helpers import speech_wav
from gesture_node.audio import dsp
from gesture_node.audio import features
from gesture_node.audio.bags import write_audio_bag
from gesture_node.audio.capture import LiveCapture
from gesture_node.audio.dsp import RunningLoudness, StreamingResampler, VoiceActivityDetector
from gesture_node.audio.io import load_audio, resample
from gesture_node.audio.playback import AudioOutput
from gesture_node.audio.schedule import load_source, ScheduledFeed, StartGate
from gesture_node.audio.tts import speak
from gesture_node.errors import GestureError


class FakeClock:
    """A clock the test moves by hand."""

    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self):
        return self.t


class FakeCard:
    """An input device that can vanish: hands out FakeInputStreams like sounddevice does."""

    def __init__(self):
        self.present = True
        self.streams = []

    def stream_class(self, **kwargs):
        if not self.present:
            raise sounddevice.PortAudioError('Error opening InputStream: Device unavailable')
        stream = FakeInputStream(**kwargs)
        self.streams.append(stream)
        return stream


class FakeInputStream:
    """sounddevice.InputStream as LiveCapture uses it; ``deliver`` runs the callback."""

    def __init__(self, device, samplerate, channels, blocksize, dtype, latency, callback,
                 finished_callback):
        assert dtype == 'float32'
        self.samplerate, self.channels, self.blocksize = samplerate, channels, blocksize
        self.callback, self.finished_callback = callback, finished_callback
        self.active = False
        self.closed = False

    def start(self):
        self.active = True

    def abort(self):
        self.active = False

    def close(self):
        self.closed = True

    def deliver(self, block, now, delay=0.005, overflow=False, adc=True):
        """Run the callback as PortAudio would for ``block`` arriving at clock ``now``."""
        block = np.asarray(block, np.float32).reshape(-1, self.channels)
        frames = len(block)
        current = now + 5000.0              # PortAudio's stream clock has its own origin
        info = types.SimpleNamespace(
            currentTime=current, outputBufferDacTime=0.0,
            inputBufferAdcTime=current - delay - frames / self.samplerate if adc else 0.0)
        flags = sounddevice.CallbackFlags(2 if overflow else 0)
        self.callback(block, frames, info, flags)


def feed_realtime(capture, card, clock, x, start, rate, block, gaps=(), delay=0.005, adc=True):
    """Deliver ``x`` block by block at real-time arrival times; return the polled output."""
    out = []
    n = 0
    stream = card.streams[-1]
    while n + block <= len(x):
        clock.t = start + (n + block) / rate + delay
        if not any(a <= n < b for a, b in gaps):
            stream.deliver(x[n:n + block], clock.t, delay=delay, adc=adc)
        out += capture.poll()
        n += block
    return out


def stamps_of(out):
    """Per-row stamps of polled (rows, first-row stamp) blocks."""
    return np.concatenate([t + (features.frame_centres(len(r)) - 0) / 16000.0 for r, t in out])


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    """(path, 16 kHz samples as read, not normalised) of a short speech clip."""
    path = speech_wav(tmp_path_factory.mktemp('speech'))
    audio, _ = load_audio(path, normalize=False)
    return path, audio


# -- resampler, VAD, AGC -----------------------------------------------------------------------

@settings(max_examples=30, deadline=None)
@given(rate_in=st.sampled_from([8000, 11025, 22050, 32000, 44100, 48000, 96000]),
       seed=st.integers(0, 2**31 - 1), length=st.integers(1, 30000))
def test_streaming_resampler_equals_resample_poly(rate_in, seed, length):
    """Any block sizes, then flush: the same samples as audio.resample of the whole signal."""
    rng = np.random.default_rng(seed)
    x = (0.3 * rng.standard_normal(length)).astype(np.float32)
    r = StreamingResampler(rate_in, 16000)
    pieces, i = [], 0
    while i < length:
        n = int(rng.integers(0, 3000))
        pieces.append(r.push(x[i:i + n]))
        i += n
    pieces.append(r.flush())
    y = np.concatenate(pieces)
    ref = resample(x, rate_in, 16000)
    assert y.shape == ref.shape
    assert np.max(np.abs(y - ref), initial=0.0) < 1e-5


def test_resampler_latency_bound():
    """Outputs arrive at most latency_in input samples after their time."""
    r = StreamingResampler(48000, 16000)
    out = r.push(np.zeros(48000))
    assert len(out) >= (48000 - r.latency_in) // 3


def tone(seconds, dbfs, rate=16000, freq=220.0):
    """Return a sine whose RMS is ``dbfs``."""
    t = np.arange(int(seconds * rate)) / rate
    return (np.sqrt(2) * 10 ** (dbfs / 20) * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def test_vad_attack_release_and_level_hysteresis():
    """Speech needs attack_s above the threshold; short pauses and in-between levels keep it."""
    vad = VoiceActivityDetector(threshold_db=-40.0, hysteresis_db=6.0, attack_s=0.06,
                                release_s=0.4)
    assert not vad.push(np.zeros(16000))
    assert not vad.push(tone(0.04, -30))            # shorter than the attack
    assert vad.push(tone(0.04, -30))                # 80 ms above threshold in all
    assert vad.push(np.zeros(int(0.3 * 16000)))     # a pause shorter than the release
    assert vad.push(tone(1.0, -43))                 # below threshold, above threshold - 6 dB
    assert not vad.push(np.zeros(int(0.42 * 16000)))
    assert not vad.push(tone(1.0, -43))             # -43 dB does not start speech either
    assert vad.level_db == pytest.approx(-43.0, abs=0.1)


def test_vad_threshold_range():
    """A threshold above 0 dBFS is refused."""
    with pytest.raises(GestureError, match='vad_threshold_db'):
        VoiceActivityDetector(threshold_db=3.0)


def test_agc_reaches_target_and_ignores_pauses():
    """Quiet speech is brought to -20 dBFS within a few time constants; pauses keep the gain."""
    agc = RunningLoudness(time_constant_s=1.0)
    vad = VoiceActivityDetector(-50.0)
    block = 320
    x = tone(6.0, -38)
    out = [agc.process(x[i:i + block], vad.push(x[i:i + block]))
           for i in range(0, x.size, block)]
    level = dsp.rms_dbfs(np.concatenate(out)[-16000:])
    assert level == pytest.approx(-20.0, abs=0.5)
    gain = agc.gain
    silence = np.full(16000, 1e-4, np.float32)
    agc.process(silence, vad.push(silence))
    assert agc.gain == pytest.approx(gain)
    assert agc.gain_db == pytest.approx(18.0, abs=0.6)


def test_agc_limits_peaks_and_max_gain():
    """The gain never makes a block clip, and never exceeds +40 dB."""
    agc = RunningLoudness(time_constant_s=0.5)
    quiet = tone(3.0, -80)
    for i in range(0, quiet.size, 320):
        agc.process(quiet[i:i + 320], True)
    assert agc.gain_db == pytest.approx(40.0, abs=0.01)
    burst = agc.process(tone(0.02, -3), True)
    assert np.max(np.abs(burst)) <= 1.0 + 1e-6


# -- live capture on an emulated card -----------------------------------------------------------

def make_capture(card, clock, **kwargs):
    kwargs.setdefault('sample_rate', 48000)
    kwargs.setdefault('block_ms', 20.0)
    return LiveCapture(device='emulated', clock=clock, stream_class=card.stream_class, **kwargs)


def test_live_capture_rows_and_stamps(speech):
    """48 kHz capture -> the offline MFCC of the 16 kHz resampled signal, stamped on the clock."""
    _, audio = speech
    x48 = resample(audio, 16000, 48000)
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock)
    assert capture.start() and capture.state == 'opening'
    start = clock.t
    out = feed_realtime(capture, card, clock, x48, start, 48000, 960)
    assert capture.state == 'running' and capture.adc_time_used
    rows = np.concatenate([r for r, _ in out])
    ref = features.mfcc(resample(x48[:len(x48) // 960 * 960], 48000, 16000))
    assert len(rows) >= len(ref) - 4
    np.testing.assert_allclose(rows, ref[:len(rows)], atol=2e-3)
    # consistent ADC times: sample 0 was captured exactly at `start`
    np.testing.assert_allclose(stamps_of(out), start + features.frame_centres(len(rows)) / 16000,
                               atol=1e-6)
    assert capture.overruns == capture.dropouts == 0


def test_live_capture_computes_the_live_prosody_channels_for_a_model_that_reads_them(speech):
    from gesture_node.audio import live_prosody
    from gesture_node.audio.front_end import FrontEnd
    _, audio = speech
    x48 = resample(audio, 16000, 48000)
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock, front_end=FrontEnd('backward', prosody=True))
    assert capture.start()
    out = feed_realtime(capture, card, clock, x48, clock.t, 48000, 960)
    rows = np.concatenate([r for r, _ in out])
    x16 = resample(x48[:len(x48) // 960 * 960], 48000, 16000)
    assert rows.shape[1] == 32 and len(rows) >= features.num_frames(x16.size) - 4
    np.testing.assert_allclose(rows[:, :28], features.mfcc(x16, 'backward')[:len(rows)],
                               atol=2e-3)
    channels = live_prosody.channels(x16)[:len(rows)]
    # the streaming resampler differs from the offline one by ~1e-3: a threshold may tip
    assert np.mean(rows[:, 28:] == channels) > 0.95 and rows[:, 28].sum() > 10


def test_live_capture_without_adc_time_uses_arrival_bound(speech):
    """No ADC time: t0 = the latest possible capture time (delivery delay not known)."""
    _, audio = speech
    x48 = resample(audio[:16000], 16000, 48000)
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock)
    capture.start()
    start = clock.t
    out = feed_realtime(capture, card, clock, x48, start, 48000, 960, delay=0.012, adc=False)
    assert not capture.adc_time_used
    assert out[0][1] == pytest.approx(start + 0.012, abs=1e-6)


def test_lost_input_is_filled_and_stamps_stay_on_the_clock():
    """0.5 s of audio never delivered (and an overflow flag): silence fills it, stamps on time."""
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock, vad_threshold_db=-50.0)
    capture.start()
    start = clock.t
    x = tone(4.0, -20, rate=48000)
    out = feed_realtime(capture, card, clock, x, start, 48000, 960,
                        gaps=[(int(2.0 * 48000), int(2.5 * 48000))])
    assert capture.dropouts == 1
    stamps = stamps_of(out)
    assert np.all(np.diff(stamps) > 0.06) and np.all(np.diff(stamps) < 0.07)
    # every row is where the clock says it is: the last one was captured < 0.25 s ago
    assert clock.t - 0.25 < stamps[-1] < clock.t
    card.streams[-1].deliver(np.zeros(960), clock.t + 0.02, overflow=True)
    clock.t += 0.02
    capture.poll()
    assert capture.overruns == 1


def test_device_loss_backoff_and_recovery():
    """Stall -> lost with a reason; reopen fails with doubling waits; back -> running again."""
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock, stall_s=0.5, reconnect_s=1.0, reconnect_max_s=3.0)
    capture.start()
    start = clock.t
    feed_realtime(capture, card, clock, np.zeros(48000), start, 48000, 960)
    assert capture.state == 'running'
    card.present = False
    clock.t += 0.6
    capture.poll()
    assert capture.state == 'lost' and 'no audio' in capture.last_error
    assert card.streams[-1].closed
    waits = [capture.retry_in]
    for _ in range(3):
        clock.t += capture.retry_in
        capture.poll()
        assert capture.state == 'lost' and 'cannot open' in capture.last_error
        waits.append(capture.retry_in)
    assert waits == pytest.approx([1.0, 2.0, 3.0, 3.0])
    card.present = True
    clock.t += capture.retry_in
    capture.poll()
    assert capture.state == 'opening' and capture.reconnects == 1
    restart = clock.t
    card.streams[0].deliver(np.zeros(960), clock.t)     # a late block of the old stream
    out = feed_realtime(capture, card, clock, np.zeros(48000), restart, 48000, 960)
    assert capture.state == 'running' and capture.last_error == ''
    assert out[0][1] == pytest.approx(restart, abs=1e-6)     # a new segment, a new t0


def test_stream_finished_and_start_timeout():
    """A finished callback from PortAudio means lost; a silent new stream times out."""
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock, start_timeout_s=2.0)
    capture.start()
    card.streams[-1].finished_callback()
    capture.poll()
    assert capture.state == 'lost' and 'ended' in capture.last_error
    clock.t += capture.retry_in
    capture.poll()
    assert capture.state == 'opening'
    clock.t += 2.5
    capture.poll()
    assert capture.state == 'lost' and 'within 2 s' in capture.last_error


def test_wait_wakes_for_a_queued_block_and_never_misses_one():
    """The capture thread's wait: a block queued before it or during it ends it."""
    card, clock = FakeCard(), FakeClock()
    capture = make_capture(card, clock)
    capture.start()
    stream = card.streams[-1]
    stream.deliver(np.zeros(960), clock.t)            # queued before the wait
    assert capture.wait(30.0)
    assert len(capture.poll()) == 0 and capture.state == 'running'
    woken = []
    waiter = threading.Thread(target=lambda: woken.append(capture.wait(30.0)))
    waiter.start()
    stream.deliver(np.zeros(960), clock.t + 0.02)     # arrives while it sleeps (or just before)
    waiter.join()
    assert woken == [True]
    assert not capture.wait(0.05)                     # nothing new: it times out


def test_live_capture_parameter_ranges():
    """Out-of-range settings are one clear error."""
    with pytest.raises(GestureError, match='sample_rate'):
        LiveCapture(sample_rate=100)
    with pytest.raises(GestureError, match='block_ms'):
        LiveCapture(block_ms=0.0)


# -- scheduled feed ------------------------------------------------------------------------------

def test_feed_rows_are_the_offline_mfcc_of_the_file(speech):
    """The rows are exactly load_audio + mfcc of the file, stamped start + c_k / 16000."""
    path, _ = speech
    source = load_source(file=path)
    feed = ScheduledFeed(source.audio, lead_s=0.5)
    feed.start(50.0)
    blocks = feed.due(1e9)
    rows = np.concatenate([r for r, _ in blocks])
    np.testing.assert_array_equal(rows, features.mfcc(load_audio(path)[0]))
    assert all(len(r) <= 15 for r, _ in blocks)
    first = np.cumsum([0] + [len(r) for r, _ in blocks[:-1]])
    np.testing.assert_allclose([t for _, t in blocks],
                               50.0 + features.frame_centres(len(rows))[first] / 16000)
    assert feed.all_sent


def test_feed_lead_and_rate(speech):
    """A row is released exactly when the audio clock + lead reaches its stamp; rate scales."""
    _, audio = speech
    for rate in (1.0, 2.0):
        feed = ScheduledFeed(audio, rate=rate, lead_s=0.5)
        feed.start(10.0)
        released = {}
        now = 8.0
        while not feed.all_sent:
            for rows, stamp in feed.due(now):
                for k in range(len(rows)):
                    released[len(released)] = now
            now += 0.001
        stamps = np.array([feed.row_time(k) for k in range(feed.count)])
        at = np.array([released[k] for k in range(feed.count)])
        # audio clock at release + lead >= stamp, and released within one step of that
        clock = feed.audio_clock(at)
        assert np.all(clock + 0.5 >= stamps - 1e-9)
        assert np.all(clock + 0.5 < stamps + 0.001 * rate + 1e-9)
        assert feed.audio_clock(11.0) == pytest.approx(10.0 + rate)


def test_feed_loop_repeats_rows_with_continuous_stamps(speech):
    """Each lap repeats the rows; stamps continue by the period, spacing 1/15 s at the seam."""
    _, audio = speech
    feed = ScheduledFeed(audio, loop=True, lead_s=0.0)
    feed.start(0.0)
    rows, stamps = [], []
    now = 0.0
    while len(rows) < 2 * feed.count + 5:
        for r, t in feed.due(now):
            rows += list(r)
            stamps += list(t + (features.frame_centres(len(r)) - 0) / 16000.0)
        now += 0.05
    rows = np.array(rows)
    np.testing.assert_array_equal(rows[feed.count:2 * feed.count], rows[:feed.count])
    expected = [feed.row_time(k) for k in range(len(rows))]
    gaps = np.diff(expected)
    assert np.all(np.abs(gaps - 1 / 15) < 1e-4)
    assert feed.position(feed.period + 0.25) == pytest.approx(0.25)
    assert not feed.finished(1e6)


def test_feed_finishes_after_the_audio_played(speech):
    """finished() once every row went out and the audio clock passed the end."""
    _, audio = speech
    feed = ScheduledFeed(audio, lead_s=0.5)
    feed.start(0.0)
    feed.due(feed.duration)
    assert feed.all_sent and not feed.finished(feed.duration - 0.01)
    assert feed.finished(feed.duration)


def test_feed_refuses_bad_settings():
    """Empty audio, silly rates and leads are one clear error each."""
    with pytest.raises(GestureError, match='no samples'):
        ScheduledFeed(np.zeros(0))
    with pytest.raises(GestureError, match='rate'):
        ScheduledFeed(np.zeros(16000), rate=0.0)
    with pytest.raises(GestureError, match='lead_s'):
        ScheduledFeed(np.zeros(16000), lead_s=-1.0)
    with pytest.raises(GestureError, match='before start'):
        ScheduledFeed(np.zeros(16000)).due(0.0)


def test_audio_output_starts_sample_zero_at_the_start_time():
    """The first callback places sample 0 at the start time via outputBufferDacTime."""
    audio = np.arange(1, 16001, dtype=np.float32) / 16000
    clock = FakeClock(100.0)
    out = AudioOutput(audio, clock=clock)
    out.start_time = 100.25
    buffer = np.zeros((1600, 1), np.float32)
    info = types.SimpleNamespace(currentTime=7.0, outputBufferDacTime=7.2,
                                 inputBufferAdcTime=0.0)
    out._callback(buffer, 1600, info, sounddevice.CallbackFlags(0))
    # this buffer leaves the DAC at clock 100.2: 0.05 s (800 samples) before the start
    assert np.all(buffer[:800, 0] == 0) and buffer[800, 0] == audio[0]
    info.outputBufferDacTime += 0.1
    out._callback(buffer, 1600, info, sounddevice.CallbackFlags(0))
    assert buffer[0, 0] == audio[800] and out.drift_s == 0.0
    assert not out.done


def test_audio_output_plays_silence_until_scheduled():
    """Opened without a start time: silence; scheduled: sample 0 at the start time."""
    audio = np.arange(1, 16001, dtype=np.float32) / 16000
    out = AudioOutput(audio, clock=FakeClock(100.0))
    buffer = np.ones((1600, 1), np.float32)
    info = types.SimpleNamespace(currentTime=7.0, outputBufferDacTime=7.2,
                                 inputBufferAdcTime=0.0)
    out._callback(buffer, 1600, info, sounddevice.CallbackFlags(0))
    assert np.all(buffer == 0) and out.position is None
    out.schedule(100.3)
    info.outputBufferDacTime += 0.1          # leaves the DAC at clock 100.3
    out._callback(buffer, 1600, info, sounddevice.CallbackFlags(0))
    assert buffer[0, 0] == audio[0] and buffer[1599, 0] == audio[1599]


# -- the start gate ------------------------------------------------------------------------------

def test_start_gate_opens_once_the_subscribers_stayed_for_the_settle_time():
    gate = StartGate(count=2, timeout_s=10.0, settle_s=0.3)
    assert not gate.ready(0.0, 0) and not gate.ready(1.0, 2)
    assert not gate.ready(1.2, 1)        # one left again: the settle time starts over
    assert not gate.ready(1.5, 2) and not gate.ready(1.79, 3)
    assert gate.ready(1.8, 2) and not gate.timed_out
    assert gate.ready(1.9, 0)            # once open it stays open
    assert gate.waited(1.9) == pytest.approx(1.9)


def test_start_gate_times_out_and_count_zero_opens_at_once():
    gate = StartGate(count=1, timeout_s=2.0)
    assert not gate.ready(5.0, 0) and not gate.ready(6.9, 0)
    assert gate.ready(7.0, 0) and gate.timed_out and gate.subscribers == 0
    assert StartGate(count=0).ready(0.0, 0)
    assert StartGate(count=1, timeout_s=0.0).ready(0.0, 0)


@pytest.mark.parametrize('kwargs, words', [
    ({'count': -1}, 'wait_for_subscribers'), ({'count': 1.5}, 'wait_for_subscribers'),
    ({'count': True}, 'wait_for_subscribers'),
    ({'timeout_s': -1.0}, 'wait_for_subscribers_timeout_s'),
])
def test_start_gate_refuses_bad_settings(kwargs, words):
    with pytest.raises(GestureError, match=words):
        StartGate(**kwargs)


# -- sources -------------------------------------------------------------------------------------

def test_load_source_needs_exactly_one(speech):
    """No source, or two, is one clear error; a missing file is the loader's clear error."""
    path, _ = speech
    with pytest.raises(GestureError, match='exactly one'):
        load_source()
    with pytest.raises(GestureError, match='file, say'):
        load_source(file=path, say='hello')
    with pytest.raises(GestureError, match='no such file'):
        load_source(file='/nonexistent/speech.wav')


def test_load_source_from_bag_equals_file(speech, tmp_path):
    """A 16 kHz wave bag made from the file is the same source audio."""
    path, audio = speech
    write_audio_bag(tmp_path / 'bag', audio, 16000, storage='sqlite3')
    source = load_source(bag=tmp_path / 'bag')
    assert source.kind == 'bag' and source.gaps == 0
    np.testing.assert_array_equal(source.audio, load_audio(path, normalize=False)[0])


needs_espeak = pytest.mark.skipif(shutil.which('espeak-ng') is None,
                                  reason='espeak-ng not installed')


@needs_espeak
def test_tts_speech_at_16k():
    """speak() gives 16 kHz speech of a plausible length; rate and pitch change it."""
    text = 'Good morning, I will show you the way.'
    x = speak(text)
    assert x.dtype == np.float32 and 1.0 < x.size / 16000 < 4.0
    assert dsp.rms_dbfs(x) > -40
    assert speak(text, rate_wpm=320).size < 0.7 * x.size
    source = load_source(say=text)
    assert source.kind == 'tts' and source.audio.size == x.size


@needs_espeak
def test_tts_errors():
    """Empty text, an unknown voice and out-of-range settings are clear errors."""
    with pytest.raises(GestureError, match='nothing to say'):
        speak('   ')
    with pytest.raises(GestureError, match="voice 'xx-nonexistent'"):
        speak('hello', voice='xx-nonexistent')
    with pytest.raises(GestureError, match='pitch'):
        speak('hello', pitch=200)


def test_tts_without_espeak(monkeypatch):
    """No espeak-ng on PATH: the error says what to install."""
    monkeypatch.setenv('PATH', '/nonexistent')
    with pytest.raises(GestureError, match='espeak-ng not found'):
        speak('hello')
