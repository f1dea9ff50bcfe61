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

"""The prosody channels and the front end that joins them to the MFCC: offline and streaming."""

import json

import numpy as np
import pytest

from audio_helpers import syllables
from gesture_node.audio import features
from gesture_node.audio import front_end
from gesture_node.audio import prosody_features
from gesture_node.audio.io import normalize_loudness
from gesture_node.audio.schedule import ScheduledFeed
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.stream import gesture_stream
from model_fixtures import make_model, tiny_config

NUCLEUS, EMPHATIC, EMPHASIS, SPEECH = range(prosody_features.N_CHANNELS)


def syllable_train():
    """24 syllables every 0.3 s from 0.7 s (four 2-s blocks), every third loud and long."""
    times = 0.7 + 0.3 * np.arange(24)
    accented = [i % 3 == 1 for i in range(24)]
    return syllables(times, accented), times, np.array(accented)


def stream(streamer, audio, block):
    parts = [streamer.push(audio[i:i + block]) for i in range(0, len(audio), block)]
    return np.concatenate(parts + [streamer.flush()])


def test_channels_mark_syllables_emphasis_and_speech():
    x, times, accented = syllable_train()
    rows = prosody_features.channels(x)
    assert rows.shape == (features.num_frames(x.size), prosody_features.N_CHANNELS)
    onsets = np.flatnonzero(rows[:, NUCLEUS])
    assert rows[:, NUCLEUS].sum() == len(times)
    assert np.abs(onsets - np.round(times * features.FPS)).max() <= 1
    emphatic = np.flatnonzero(rows[:, EMPHATIC])
    nearest = [int(np.argmin(np.abs(times * features.FPS - k))) for k in emphatic]
    assert sorted(nearest) == list(np.flatnonzero(accented))
    assert rows[emphatic, EMPHASIS].min() > rows[onsets, EMPHASIS][
        ~np.isin(onsets, emphatic)].max()
    frame_times = np.arange(len(rows)) / features.FPS
    assert not rows[frame_times < 0.6, SPEECH].any()
    inside = (frame_times > times[0] + 0.1) & (frame_times < times[-1])
    assert rows[inside, SPEECH].all()


@pytest.mark.parametrize('block', [7, 320, 16000, 50001])
def test_streaming_channels_equal_offline(block):
    x, _, _ = syllable_train()
    offline = prosody_features.channels(x)
    np.testing.assert_array_equal(stream(prosody_features.StreamingProsody(), x, block),
                                  offline)


def test_streaming_channels_wait_at_most_their_latency():
    x, _, _ = syllable_train()
    streamer = prosody_features.StreamingProsody()
    done = 0
    for stop in range(0, x.size, 1600):
        done += len(streamer.push(x[stop:stop + 1600]))
        received = min(x.size, stop + 1600)
        # every frame centred at least latency_samples before the end has its row
        ready = features.num_frames(received - prosody_features.LATENCY_SAMPLES)
        assert done >= ready
        assert done <= features.num_frames(received)


def test_silence_noise_and_short_audio_give_no_syllables():
    rng = np.random.default_rng(0)
    for audio in (np.zeros(48000), 0.05 * rng.standard_normal(48000)):
        rows = prosody_features.channels(audio)
        assert rows.shape == (features.num_frames(48000), 4)
        assert not rows[:, [NUCLEUS, EMPHATIC]].any()
    assert prosody_features.channels(np.zeros(0)).shape == (0, 4)
    assert prosody_features.channels(np.zeros(100)).shape == (1, 4)


def test_front_end_joins_mfcc_and_prosody():
    x, _, _ = syllable_train()
    plain, wide = front_end.FrontEnd(), front_end.FrontEnd(prosody=True)
    rows = wide.compute(x)
    assert (plain.dim, wide.dim, rows.shape[1]) == (28, 32, 32)
    np.testing.assert_array_equal(rows[:, :28], features.mfcc(x))
    np.testing.assert_array_equal(rows[:, 28:], prosody_features.channels(x))
    for block in (320, 7919):
        np.testing.assert_allclose(stream(wide.streaming(), x, block), rows, atol=1e-5)
    assert wide.latency_samples == prosody_features.LATENCY_SAMPLES
    assert plain.latency_samples == features.mfcc_latency_samples('centered')
    with pytest.raises(GestureError, match='NaN'):
        wide.compute(np.full(1000, np.nan))


def test_streaming_front_end_counts_and_resets():
    x, _, _ = syllable_train()
    streamer = front_end.FrontEnd(prosody=True).streaming()
    first = streamer.push(x[:50000])     # block 0 (2 s) and its 1 s of context
    assert streamer.frames_emitted == len(first) == prosody_features.BLOCK_FRAMES
    rest = streamer.flush()
    assert streamer.frames_emitted == 0
    assert len(first) + len(rest) == features.num_frames(50000)
    np.testing.assert_allclose(np.concatenate([first, rest]),
                               front_end.FrontEnd(prosody=True).compute(x[:50000]), atol=1e-5)
    again = stream(streamer, x, 4000)           # a second stream after the flush
    np.testing.assert_allclose(again, front_end.FrontEnd(prosody=True).compute(x), atol=1e-5)


@pytest.fixture(scope='module')
def prosody_model(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp('prosody_model'), 'prosody',
                      tiny_config(prosody=True))


def test_a_prosody_model_reads_32_columns(prosody_model):
    card, _ = card_mod.load_model_files(prosody_model)
    assert card['features']['feature_dim'] == 32
    assert card['features']['prosody'] == prosody_features.config()
    model = runtime.GestureModel.load(prosody_model)
    assert model.front_end == front_end.FrontEnd(prosody=True) and model.input_dim == 32
    x, _, _ = syllable_train()
    rows = model.features(x)
    seq = model.generate(rows)
    assert len(seq) == len(rows) and np.isfinite(seq.body).all()
    with pytest.raises(GestureError, match=r'expected \(T, 32\)'):
        model.generate(features.mfcc(x))
    assert runtime.card_features_of(prosody_model) == 'mfcc+prosody'
    feed = ScheduledFeed(x, front_end=runtime.resolve_scheduled_front_end('mfcc+prosody'))
    np.testing.assert_array_equal(feed.rows, model.features(normalize_loudness(x, 16000)))


def test_a_prosody_model_refuses_live_mode(prosody_model):
    model = runtime.GestureModel.load(prosody_model)
    with pytest.raises(GestureError, match='scheduled mode'):
        gesture_stream.GestureStream(model, mode='live')
    gesture_stream.GestureStream(model, mode='scheduled')


def test_cards_that_do_not_add_up_are_refused(prosody_model, tmp_path):
    card, data = card_mod.load_model_files(prosody_model)
    narrow = json.loads(json.dumps(card))
    for key in ('mean', 'std'):
        narrow['input_normalization'][key] = narrow['input_normalization'][key][:28]
    with pytest.raises(GestureError, match='input_normalization has 28 features'):
        card_mod.check_card(narrow, 'card')
    changed = json.loads(json.dumps(card))
    changed['features']['prosody']['context_s'] = 2.0
    with pytest.raises(GestureError, match='other audio features'):
        card_mod.check_card(changed, 'card')
    with pytest.raises(GestureError, match='features must be one of'):
        runtime.resolve_scheduled_front_end('prosody')


def test_the_lookahead_curve_streams_a_prosody_model_windowed(prosody_model, tmp_path):
    """Its offline channels wait 3 s: the curve runs its network windowed, on live channels."""
    from gesture_node.audio import io
    from gesture_node.bench import lookahead_curve
    x, _, _ = syllable_train()
    wav = tmp_path / 'syllables.wav'
    io.write_wav(wav, x.astype(np.float32), features.SAMPLE_RATE)
    curve = lookahead_curve.run_curve([prosody_model], [wav])
    rows = curve['rows']
    assert [r['lookahead_ms'] for r in rows][-1] == 'exact' and 'bc' in rows[-1]
    for r, frames_ahead in zip(rows[:-1], lookahead_curve.LOOKAHEADS):
        assert r['windowed'] and not r['exact'] and 'note' not in r
        assert r['algorithmic_ms'] == pytest.approx(frames_ahead * 1000 / 15 + 64.0, abs=0.1)
        assert r['wrist_cm'] > 0 and np.isfinite(r['self_shift'] or 0.0)
    assert '| 133 ms (windowed) | 197 ms |' in lookahead_curve.format_table(curve)
