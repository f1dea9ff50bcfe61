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

"""Rosbag2 audio (audio_common) through rosbags: both storages, both types, formats, gaps."""

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
import soundfile

from audio_helpers import speech_wav
from gesture_node.audio import bags
from gesture_node.audio import features
from gesture_node.audio.io import load_audio, normalize_loudness, resample
from gesture_node.errors import GestureError


@pytest.fixture(scope='module')
def speech(tmp_path_factory):
    """(path, samples exactly as a PCM WAV reads them) of a short speech clip at 16 kHz."""
    path = speech_wav(tmp_path_factory.mktemp('speech'))
    audio, rate = soundfile.read(path, dtype='float32')
    assert rate == 16000 and audio.ndim == 1
    return path, audio


@pytest.mark.parametrize('storage', bags.STORAGES)
@pytest.mark.parametrize('msgtype', bags.AUDIO_TYPES)
def test_wave_bag_round_trip_is_bit_identical(speech, tmp_path, storage, msgtype):
    """A WAV's samples into a bag and back: identical samples, so identical MFCC."""
    path, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio, 16000, storage=storage, msgtype=msgtype,
                         chunk=512)
    got = bags.read_audio_bag(tmp_path / 'bag')
    assert got.msgtype == msgtype and got.topic == '/audio'
    assert got.format_source == 'AudioInfo on /audio_info'
    assert got.messages == -(-audio.size // 512) and got.gaps == 0
    np.testing.assert_array_equal(got.audio, audio)
    wav_features = features.mfcc(load_audio(path)[0])
    bag_features = features.mfcc(normalize_loudness(got.audio, 16000))
    np.testing.assert_array_equal(bag_features, wav_features)
    assert got.start_time == pytest.approx(1_700_000_000.0)


@pytest.mark.parametrize('sample_format', sorted(bags.SAMPLE_FORMATS))
def test_sample_formats_and_channels(tmp_path, sample_format):
    """Every sample format round-trips (to its resolution); channels are averaged to mono."""
    rng = np.random.default_rng(3)
    stereo = np.clip(0.3 * rng.standard_normal((4000, 2)), -0.99, 0.99).astype(np.float32)
    bags.write_audio_bag(tmp_path / 'bag', stereo, 22050, sample_format=sample_format,
                         chunk=333)
    got = bags.read_audio_bag(tmp_path / 'bag')
    assert got.audio_format.channels == 2 and got.sample_rate == 22050
    resolution = 1.0 / bags.SAMPLE_FORMATS[sample_format][1]
    tolerance = resolution if sample_format[0] in 'SU' else 1e-7
    np.testing.assert_allclose(got.audio, stereo.mean(axis=1), atol=tolerance)


def test_pcm_conversion_matches_soundfile(tmp_path):
    """The PCM decoding is soundfile's: a 24-bit WAV's data chunk decodes to the same floats."""
    rng = np.random.default_rng(4)
    x = np.clip(0.4 * rng.standard_normal(3000), -1, 1)
    soundfile.write(tmp_path / 'a.wav', x, 16000, subtype='PCM_24')
    expected = soundfile.read(tmp_path / 'a.wav', dtype='float32')[0]
    raw = soundfile.read(tmp_path / 'a.wav', dtype='int32')[0] >> 8      # 24-bit values
    data = bags.float_to_pcm(raw / 8388608.0, 'S24LE')
    np.testing.assert_array_equal(bags.pcm_to_float(data, 'S24LE', 1)[:, 0], expected)


def test_mp3_bag_decodes_to_the_same_speech(speech, tmp_path):
    """mp3-coded chunks are concatenated and decoded: same length, same MFCC to codec loss."""
    path, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio, 16000, coding='mp3', chunk=1024,
                         msgtype=bags.AUDIO_DATA)
    got = bags.read_audio_bag(tmp_path / 'bag')
    assert got.audio_format.coding == 'mp3' and got.sample_rate == 16000
    assert got.messages > 5 and got.gaps == 0
    assert abs(got.audio.size - audio.size) <= 1152
    n = min(got.audio.size, audio.size)
    ours = features.mfcc(normalize_loudness(got.audio[:n], 16000))
    ref = features.mfcc(normalize_loudness(audio[:n], 16000))
    r = [np.corrcoef(ours[:, j], ref[:, j])[0, 1] for j in range(14)]
    assert min(r) > 0.9, np.round(r, 3)


@pytest.mark.parametrize('msgtype, dropped', [
    (bags.AUDIO_DATA_STAMPED, (10,)), (bags.AUDIO_DATA, (10, 11))])
def test_gap_in_stamps_is_filled_with_silence(speech, tmp_path, msgtype, dropped):
    """Lost messages: one gap of silence, everything after stays in place."""
    _, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio, 16000, chunk=800, msgtype=msgtype,
                         drop_chunks=dropped)
    got = bags.read_audio_bag(tmp_path / 'bag')
    end = 8000 + 800 * len(dropped)
    assert got.gaps == 1 and got.gap_seconds == pytest.approx((end - 8000) / 16000)
    assert got.audio.size == audio.size
    np.testing.assert_array_equal(got.audio[8000:end], 0.0)
    np.testing.assert_array_equal(got.audio[:8000], audio[:8000])
    np.testing.assert_array_equal(got.audio[end:], audio[end:])
    assert '1 gaps' in got.describe()


def test_mp3_gap_is_filled_too(speech, tmp_path):
    """mp3 chunk durations come from the stream's byte rate: a lost chunk is a gap as well."""
    _, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio, 16000, coding='mp3', chunk=1600,
                         drop_chunks=(8,))
    got = bags.read_audio_bag(tmp_path / 'bag')
    assert got.gaps == 1 and got.gap_seconds == pytest.approx(0.1, abs=0.02)


def write_jittered_bag(path, audio, jitter):
    """Return a bag of AudioData whose receive times wobble by ``jitter`` (no AudioInfo)."""
    store = bags.typestore()
    rng = np.random.default_rng(5)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/mic/audio', bags.AUDIO_DATA, typestore=store)
        for i in range(0, audio.size, 1024):
            t = 100.0 + i / 16000 + rng.uniform(0, jitter)
            payload = bags.float_to_pcm(audio[i:i + 1024], 'S16LE')
            msg = store.types[bags.AUDIO_DATA](data=np.frombuffer(payload, np.uint8))
            writer.write(conn, int(t * 1e9), store.serialize_cdr(msg, bags.AUDIO_DATA))


def test_receive_jitter_below_a_chunk_is_not_a_gap(speech, tmp_path):
    """Receive times as stamps (AudioData): wobble shorter than a chunk inserts nothing."""
    _, audio = speech
    write_jittered_bag(tmp_path / 'bag', audio, jitter=0.05)
    got = bags.read_audio_bag(tmp_path / 'bag', sample_rate=16000)
    assert got.gaps == 0 and got.format_source == 'parameters'
    np.testing.assert_array_equal(got.audio, np.round(audio * 32768) / 32768)


def test_format_from_parameters_and_conflicts(speech, tmp_path):
    """Without AudioInfo the rate must be given; with it, contradicting parameters are refused."""
    _, audio = speech
    bags.write_audio_bag(tmp_path / 'plain', audio, 16000, info_topic=None)
    with pytest.raises(GestureError, match='no AudioInfo topic.*sample rate'):
        bags.read_audio_bag(tmp_path / 'plain')
    got = bags.read_audio_bag(tmp_path / 'plain', sample_rate=16000)
    np.testing.assert_array_equal(got.audio, audio)
    bags.write_audio_bag(tmp_path / 'info', audio, 16000)
    with pytest.raises(GestureError, match='sample_rate 44100 contradicts'):
        bags.read_audio_bag(tmp_path / 'info', sample_rate=44100)
    assert bags.read_audio_bag(tmp_path / 'info', sample_rate=16000).sample_rate == 16000
    with pytest.raises(GestureError, match='unsupported sample_format'):
        bags.read_audio_bag(tmp_path / 'plain', sample_rate=16000, sample_format='S12')


def test_wrong_format_is_detected_by_chunk_sizes(tmp_path):
    """Chunks that are not whole frames of the declared format: a clear error, no noise."""
    bags.write_audio_bag(tmp_path / 'bag', np.zeros(1001, np.float32), 16000, chunk=1001,
                         sample_format='S16LE', info_topic=None)
    with pytest.raises(GestureError, match='not whole 4-byte frames'):
        bags.read_audio_bag(tmp_path / 'bag', sample_rate=16000, sample_format='S32LE')


def test_topic_choice(speech, tmp_path):
    """One topic is found; a named missing topic lists what the bag has; two need a choice."""
    _, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio[:8000], 16000, topic='/robot/speech')
    assert bags.read_audio_bag(tmp_path / 'bag').topic == '/robot/speech'
    with pytest.raises(GestureError, match=r"no audio_common .*'/nope'.*/robot/speech"):
        bags.read_audio_bag(tmp_path / 'bag', topic='/nope')
    store = bags.typestore()
    with Writer(tmp_path / 'two', version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        for topic in ('/a', '/b'):
            conn = writer.add_connection(topic, bags.AUDIO_DATA, typestore=store)
            msg = store.types[bags.AUDIO_DATA](data=np.zeros(64, np.uint8))
            writer.write(conn, 1, store.serialize_cdr(msg, bags.AUDIO_DATA))
    with pytest.raises(GestureError, match='several audio topics'):
        bags.read_audio_bag(tmp_path / 'two', sample_rate=16000)
    assert bags.read_audio_bag(tmp_path / 'two', topic='/b', sample_rate=16000).topic == '/b'


def test_file_inside_the_bag_folder_is_accepted(speech, tmp_path):
    """Naming the .mcap (or .db3) file itself reads its bag."""
    _, audio = speech
    bags.write_audio_bag(tmp_path / 'bag', audio[:4000], 16000, storage='mcap')
    (mcap,) = (tmp_path / 'bag').glob('*.mcap')
    assert bags.read_audio_bag(mcap).audio.size == 4000


def test_missing_and_broken_bags(speech, tmp_path):
    """No such bag, not a bag, a damaged bag, an empty topic: each one clear line."""
    _, audio = speech
    with pytest.raises(GestureError, match='no such bag'):
        bags.read_audio_bag(tmp_path / 'missing')
    (tmp_path / 'folder').mkdir()
    with pytest.raises(GestureError, match='not a rosbag2 bag'):
        bags.read_audio_bag(tmp_path / 'folder')
    for storage, suffix in (('mcap', '*.mcap'), ('sqlite3', '*.db3')):
        folder = tmp_path / f'broken_{storage}'
        bags.write_audio_bag(folder, audio, 16000, storage=storage)
        (data,) = folder.glob(suffix)
        data.write_bytes(data.read_bytes()[:200])
        with pytest.raises(GestureError, match='unreadable bag') as info:
            bags.read_audio_bag(folder)
        assert '\n' not in str(info.value)
    with pytest.raises(GestureError, match='exists already'):
        bags.write_audio_bag(tmp_path / 'broken_mcap', audio, 16000)


def test_writer_refuses_bad_input(tmp_path):
    """Bad storage, type, samples or chunk: clear errors before anything is written."""
    with pytest.raises(GestureError, match='storage'):
        bags.write_audio_bag(tmp_path / 'a', np.zeros(10), 16000, storage='rosbag1')
    with pytest.raises(GestureError, match='msgtype'):
        bags.write_audio_bag(tmp_path / 'a', np.zeros(10), 16000, msgtype='std_msgs/msg/String')
    with pytest.raises(GestureError, match='NaN'):
        bags.write_audio_bag(tmp_path / 'a', np.full(10, np.nan), 16000)
    with pytest.raises(GestureError, match='chunk'):
        bags.write_audio_bag(tmp_path / 'a', np.zeros(10), 16000, chunk=0)
    assert not (tmp_path / 'a').exists()


def test_48k_bag_resampled_like_a_48k_file(speech, tmp_path):
    """Bag audio at another rate goes through the same resampling as a file would."""
    _, audio = speech
    x48 = resample(audio, 16000, 48000)
    x48 = np.round(x48 * 32768) / 32768
    bags.write_audio_bag(tmp_path / 'bag', x48, 48000)
    got = bags.read_audio_bag(tmp_path / 'bag')
    np.testing.assert_array_equal(resample(got.audio, 48000, 16000),
                                  resample(x48.astype(np.float32), 48000, 16000))
