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

"""The live prosody channels: causal syllable nuclei, and the live models that read them."""

import numpy as np
import pytest

from audio_helpers import speech_wav, syllables
from gesture_node.audio import features
from gesture_node.audio import front_end
from gesture_node.audio import io as audio_io
from gesture_node.audio import live_prosody
from gesture_node.errors import GestureError
from gesture_node.model import card as card_mod
from gesture_node.model import runtime
from gesture_node.stream import gesture_stream
from model_fixtures import make_model, tiny_config

NUCLEUS, EMPHATIC, EMPHASIS, SPEECH = range(4)
LENGTH = 0.16


def syllable_train():
    """24 syllables every 0.3 s from 0.7 s, every third loud, long and high."""
    times = 0.7 + 0.3 * np.arange(24)
    accented = np.array([i % 3 == 1 for i in range(24)])
    peaks = times + np.where(accented, 1.6 * LENGTH, LENGTH) / 2    # envelope maxima
    return syllables(times, accented, length=LENGTH), times, peaks, accented


def deadline_frames(n_samples):
    """Return how many frames have their deadline (c_k + 1024) within n_samples."""
    k = 0
    while features.frame_centres(k + 1, k)[0] + features.HALF_WINDOW <= n_samples:
        k += 1
    return k


def test_each_syllable_is_counted_once_as_it_begins():
    x, starts, peaks, accented = syllable_train()
    rows = live_prosody.channels(x)
    assert rows.shape == (features.num_frames(x.size), 4)
    marked = np.flatnonzero(rows[:, NUCLEUS])
    assert rows[:, NUCLEUS].sum() == len(marked) == len(starts)
    late = marked / features.FPS - starts
    assert late.min() >= -0.5 / features.FPS and late.max() < 0.05     # at its start frame
    # each syllable's emphasis comes 30 ms after its rise (from the third: the z-score needs
    # three); emphatic: the accented syllables, once the first two (rising out of silence, they
    # stand far over the speech before them) have left the 4 s of the z-scores
    scored = np.flatnonzero(rows[:, EMPHASIS])
    assert len(scored) == len(starts) - 2
    after = scored / features.FPS - starts[2:]
    assert after.min() >= 0.0 and after.max() < 0.1
    settled = starts[2:] > starts[1] + live_prosody.Z_HISTORY_S
    emphatic = np.flatnonzero(rows[:, EMPHATIC])
    assert set(emphatic) <= set(scored[settled])
    assert list(np.isin(scored[settled], emphatic)) == list(accented[2:][settled])
    plain = scored[settled & ~accented[2:]]
    assert rows[emphatic, EMPHASIS].min() > rows[plain, EMPHASIS].max()
    speech = rows[:, SPEECH].astype(bool)
    times = np.arange(len(rows)) / features.FPS
    assert not speech[times < starts[0]].any()
    assert speech[(times > peaks[0] + 0.1) & (times < peaks[-1])].all()
    assert not speech[times > peaks[-1] + 1.1].any()


def test_a_row_never_depends_on_audio_past_its_deadline():
    x = syllable_train()[0]
    whole = live_prosody.channels(x)
    for n in (16999, 33333, 50001, 70000):
        k = deadline_frames(n)
        np.testing.assert_array_equal(live_prosody.channels(x[:n])[:k], whole[:k])


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    x, _ = audio_io.load_audio(speech_wav(tmp_path_factory.mktemp('speech')))
    return x[:48000]


@pytest.mark.parametrize('block', [1, 160, 320, 1067, 7919])
def test_streamed_rows_equal_the_offline_ones_exactly(speech, block):
    x = speech
    stream = live_prosody.StreamingLiveProsody()
    parts, emitted = [], 0
    for i in range(0, x.size, block):
        got = stream.push(x[i:i + block])
        emitted += len(got)
        heard = min(i + block, x.size)     # each row when due (its last hop ends < 10 ms early)
        assert deadline_frames(heard) <= emitted <= deadline_frames(heard + live_prosody.HOP)
        parts.append(got)
    parts.append(stream.flush())
    np.testing.assert_array_equal(np.concatenate(parts), live_prosody.channels(x))
    assert stream.push(x[:4000]).shape == (deadline_frames(4000), 4)   # reset by the flush


def test_silence_and_nan_give_no_syllable():
    assert not live_prosody.channels(np.zeros(32000)).any()
    assert live_prosody.channels(np.zeros(0)).shape == (0, 4)
    x = syllable_train()[0]
    x[8000:12000] = np.nan
    rows = live_prosody.channels(x)
    assert np.isfinite(rows).all() and rows[:, NUCLEUS].sum() >= 20


def test_the_live_front_end_adds_no_latency():
    x = syllable_train()[0]
    live = front_end.FrontEnd('backward', prosody=True)
    assert live.live_prosody and live.dim == 32 and 'live prosody' in live.name
    assert live.latency_samples == features.mfcc_latency_samples('backward')
    rows = live.compute(x)
    np.testing.assert_array_equal(rows[:, :28], features.mfcc(x, 'backward'))
    np.testing.assert_array_equal(rows[:, 28:], live_prosody.channels(x))
    streamer = live.streaming()
    got = np.concatenate([streamer.push(x[i:i + 320]) for i in range(0, x.size, 320)]
                         + [streamer.flush()])
    np.testing.assert_allclose(got, rows, atol=1e-5)
    assert live.prosody_config == live_prosody.config()
    assert front_end.FrontEnd('backward').prosody_config is None


@pytest.fixture(scope='module')
def live_prosody_model(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp('live_prosody_model'), 'live_prosody',
                      tiny_config(prosody=True, lookahead=2))


def test_a_live_model_reads_the_live_channels_and_streams(live_prosody_model, tmp_path):
    card, _ = card_mod.load_model_files(live_prosody_model)
    assert card['features']['prosody'] == live_prosody.config()
    assert card['features']['deltas'] == 'backward' and card['features']['feature_dim'] == 32
    model = runtime.GestureModel.load(live_prosody_model)
    assert model.front_end == front_end.FrontEnd('backward', prosody=True)
    gesture_stream.GestureStream(model, mode='live')
    assert runtime.card_features_of(live_prosody_model) == 'mfcc+prosody'
    from gesture_node.bench import lookahead_curve
    x = syllable_train()[0]
    wav = tmp_path / 'syllables.wav'
    audio_io.write_wav(wav, x.astype(np.float32), features.SAMPLE_RATE)
    rows = lookahead_curve.run_curve([live_prosody_model], [wav])['rows']
    streamed = [r for r in rows if r['lookahead_frames'] == 2]
    assert streamed and streamed[0]['wrist_cm'] < 1e-3     # streamed == offline


def test_live_sources_resolve_their_front_end():
    live = runtime.resolve_live_front_end('backward', 'mfcc+prosody')
    assert live == front_end.FrontEnd('backward', prosody=True)
    assert runtime.resolve_live_front_end('centered', 'mfcc') == front_end.FrontEnd()
    with pytest.raises(GestureError, match='needs deltas backward'):
        runtime.resolve_live_front_end('centered', 'mfcc+prosody')
    with pytest.raises(GestureError, match='features must be one of'):
        runtime.resolve_live_front_end('backward', 'prosody')
    bundled = card_mod.card_front_end(card_mod.load_model_files(
        runtime.model_path_for('live'))[0])
    assert runtime.resolve_live_front_end('auto', 'auto') == bundled


def test_the_thresholds_are_the_offline_detectors():
    from gesture_node.audio import prosody
    assert (live_prosody.BAND_HZ, live_prosody.DIP_DB, live_prosody.NUCLEUS_DB,
            live_prosody.ACTIVITY_DB, live_prosody.PROMINENT_Z,
            live_prosody.NUCLEUS_GAP_HOPS / 100) == (
        prosody.BAND_HZ, prosody.DIP_DB, prosody.NUCLEUS_DB, prosody.ACTIVITY_DB,
        prosody.PROMINENT_Z, prosody.NUCLEUS_GAP_S)
