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

"""Tests of gesture_node.dataset: windows, masks, splits without leakage, stats, info."""

import argparse
import json
import logging

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from gesture_node import clips
from gesture_node import dataset
from gesture_node import features
from gesture_node import frames
from gesture_node import skeleton
from gesture_node.errors import GestureError

RATE = features.SAMPLE_RATE


def speech_like(n_frames, seed=0, extra_frames=0):
    """Amplitude-modulated noise + tone whose MFCC frames number ``n_frames + extra_frames``."""
    n = int(round((n_frames + extra_frames) * RATE / frames.FPS))
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    envelope = 0.5 + 0.5 * np.sin(2 * np.pi * 3.0 * t)
    x = envelope * (0.1 * np.sin(2 * np.pi * 220 * t) + 0.05 * rng.standard_normal(n))
    return x.astype(np.float32)


def make_clip(path, n_frames, seed=0, confidence=None, meta=None, extra_audio_frames=0):
    """Write a clip of moving rest pose with speech-like audio; return the Clip."""
    seq = skeleton.rest_sequence(n_frames)
    rng = np.random.default_rng(seed)
    seq.body += 0.01 * rng.standard_normal(seq.body.shape).astype(np.float32)
    seq.hands += 0.01 * rng.standard_normal(seq.hands.shape).astype(np.float32)
    seq.face[:] = rng.uniform(0, 1, seq.face.shape)
    clip = clips.Clip(seq, speech_like(n_frames, seed, extra_audio_frames), RATE,
                      dict(confidence or {}),
                      meta or {'subject': 'anna', 'source': 'synthetic', 'licence': 'CC0'})
    clips.save_clip(str(path), clip)
    return clip


def test_windows_are_aligned_slices_of_features_and_targets(tmp_path):
    clip = make_clip(tmp_path / 'a.npz', 100)
    ds = dataset.WindowDataset([str(tmp_path / 'a.npz')], window=64, stride=5)
    assert len(ds) == 8                                  # starts 0, 5, ..., 35
    mfcc = features.mfcc(clip.audio)
    face, body, hands = clip.sequence.decoder_vectors()
    w = ds[3]                                            # starts at frame 15
    assert set(w) == set(dataset.ARRAYS)
    assert w['mfcc'].shape == (64, 28) and w['face'].shape == (64, 52)
    assert w['body'].shape == (64, 42) and w['hands'].shape == (64, 126)
    np.testing.assert_array_equal(w['mfcc'], mfcc[15:79])
    np.testing.assert_array_equal(w['body'], body[15:79])
    np.testing.assert_array_equal(w['hands'], hands[15:79])
    np.testing.assert_array_equal(w['face'], face[15:79])
    assert all(v.dtype == np.float32 for v in w.values())


def test_masks_expand_confidences_per_dimension(tmp_path):
    t = 70
    conf_body = np.ones((t, 13), np.float32)
    conf_body[:, frames.BODY['left_elbow']] = 0.25
    conf_body[:, frames.BODY['head_center']] = 0.5
    conf_hands = np.ones((t, 2), np.float32)
    conf_hands[10:20, 0] = 0.0
    conf_face = np.linspace(0, 1, t).astype(np.float32)
    make_clip(tmp_path / 'a.npz', t, confidence={
        'confidence_body': conf_body, 'confidence_hands': conf_hands,
        'confidence_face': conf_face})
    w = dataset.WindowDataset([str(tmp_path / 'a.npz')])[0]
    e = frames.BODY['left_elbow']
    np.testing.assert_array_equal(w['body_mask'][:, 3 * e:3 * e + 3], 0.25)
    np.testing.assert_array_equal(w['body_mask'][:, 39:], 0.5)      # head rotation
    assert w['body_mask'][:, :3].min() == 1.0
    np.testing.assert_array_equal(w['hands_mask'][10:20, :63], 0.0)
    np.testing.assert_array_equal(w['hands_mask'][10:20, 63:], 1.0)
    np.testing.assert_array_equal(w['hands_mask'][:10], 1.0)
    np.testing.assert_allclose(w['face_mask'], np.repeat(conf_face[:64, None], 52, 1))


def test_mostly_masked_windows_are_dropped(tmp_path):
    t = 200
    zeros = {'confidence_body': np.zeros((t, 13), np.float32),
             'confidence_hands': np.zeros((t, 2), np.float32),
             'confidence_face': np.zeros(t, np.float32)}
    for v in zeros.values():
        v[100:] = 1.0
    make_clip(tmp_path / 'a.npz', t, confidence=zeros)
    ds = dataset.WindowDataset([str(tmp_path / 'a.npz')], stride=1, min_coverage=0.5)
    starts = ds.index[:, 1]
    assert starts.min() == 100 - 32 and starts.max() == t - 64   # half a window may be masked
    assert ds.dropped_masked == 68
    assert len(dataset.WindowDataset([str(tmp_path / 'a.npz')], min_coverage=0.0)) == t - 63
    face_only = {k: (v if k == 'confidence_face' else np.zeros_like(v)) for k, v in zeros.items()}
    face_only['confidence_face'] = np.ones(t, np.float32)
    make_clip(tmp_path / 'b.npz', t, confidence=face_only)
    assert len(dataset.WindowDataset([str(tmp_path / 'b.npz')])) == t - 63   # face-only data
    for v in zeros.values():
        v[:] = 0.0
    make_clip(tmp_path / 'c.npz', t, confidence=zeros)
    with pytest.raises(GestureError, match='masks mostly zero'):
        dataset.WindowDataset([str(tmp_path / 'c.npz')])


def test_short_clips_are_skipped_with_a_warning(tmp_path, caplog):
    make_clip(tmp_path / 'short.npz', 30)
    make_clip(tmp_path / 'long.npz', 80)
    with caplog.at_level(logging.WARNING, logger='gesture_node.dataset'):
        ds = dataset.WindowDataset(str(tmp_path))
    assert ds.skipped_short == 1 and len(ds) == 17
    assert '1 of 2 clips/segments are shorter than a window' in caplog.text
    (tmp_path / 'long.npz').unlink()
    with pytest.raises(GestureError, match='shorter than a window'):
        dataset.WindowDataset(str(tmp_path))


def test_audio_motion_mismatch(tmp_path):
    make_clip(tmp_path / 'ok.npz', 80, extra_audio_frames=2)
    assert len(dataset.WindowDataset([str(tmp_path / 'ok.npz')])) == 17
    make_clip(tmp_path / 'bad.npz', 80, extra_audio_frames=5)
    with pytest.raises(GestureError, match=r'bad\.npz: motion has 80 frames but its audio '
                                           r'gives 85'):
        dataset.WindowDataset([str(tmp_path / 'bad.npz')])


def test_bad_files_and_arguments(tmp_path):
    corrupt = tmp_path / 'corrupt.npz'
    corrupt.write_bytes(b'PK\x03\x04 this is not a zip archive')
    with pytest.raises(GestureError, match='corrupt.npz: not a readable'):
        dataset.WindowDataset([str(corrupt)])
    clip = make_clip(tmp_path / 'good.npz', 70)
    arrays = clip.sequence.arrays()
    arrays['body'][5, 3, 1] = np.nan
    np.savez(tmp_path / 'nan.npz', fps=np.float32(15), audio=clip.audio,
             sample_rate=np.int32(RATE), **arrays)
    with pytest.raises(GestureError, match=r'nan\.npz: body has NaN or inf values'):
        dataset.WindowDataset([str(tmp_path / 'nan.npz')])
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(GestureError, match='no .npz clips'):
        dataset.WindowDataset(str(empty))
    with pytest.raises(GestureError, match='no clips given'):
        dataset.WindowDataset([])
    good = [str(tmp_path / 'good.npz')]
    with pytest.raises(GestureError, match='stride'):
        dataset.WindowDataset(good, stride=0)
    with pytest.raises(GestureError, match='unknown features'):
        dataset.WindowDataset(good, features='wav2vec')


def check_split(lengths, splits, window, val, test):
    """Assert the no-leakage properties of a split of clips [(path, n)]."""
    n_of = dict(lengths)
    by_clip = {}
    for name, segs in splits.items():
        for s in segs:
            assert 0 <= s.start <= s.stop <= n_of[s.path]
            by_clip.setdefault(s.path, []).append((s.start, s.stop, name))
    assert set(by_clip) == set(n_of)                       # every clip is used
    for segs in by_clip.values():
        segs.sort()
        for (a0, a1, a), (b0, b1, b) in zip(segs, segs[1:]):
            assert a1 <= b0                                # no frame in two segments
            if a != b:
                assert b0 - a1 >= window                   # a window-long gap between splits
    for name, frac in (('val', val), ('test', test)):
        if frac > 0:
            assert splits[name] and all(s.stop - s.start >= window for s in splits[name])
        else:
            assert not splits[name]
    assert any(s.stop - s.start >= window for s in splits['train'])


@settings(max_examples=50, deadline=None)
@given(lengths=st.lists(st.integers(0, 3000), min_size=1, max_size=14),
       val=st.sampled_from([0.0, 0.05, 0.1, 0.2]), test=st.sampled_from([0.0, 0.1, 0.25]),
       window=st.sampled_from([8, 64]), seed=st.integers(0, 3))
def test_splits_never_leak(lengths, val, test, window, seed):
    named = [(f'clip{i}.npz', n) for i, n in enumerate(lengths)]
    try:
        splits = dataset.split_lengths(named, val=val, test=test, seed=seed, window=window)
    except GestureError as e:
        assert 'not enough data' in str(e)
        fracs = [f for f in (val, test) if f > 0]          # only when no clip could be cut:
        bound = (len(fracs) + 1 / min(fracs) + 2) * window if fracs else window
        assert max(lengths) < bound
        return
    check_split(named, splits, window, val, test)
    assert splits == dataset.split_lengths(named, val=val, test=test, seed=seed, window=window)


def test_split_modes():
    many = [(f'c{i}.npz', 1000) for i in range(20)]
    splits = dataset.split_lengths(many, val=0.1, test=0.1, seed=1)
    assert [len(splits[k]) for k in ('train', 'val', 'test')] == [16, 2, 2]
    assert all(s.start == 0 and s.stop == 1000 for v in splits.values() for s in v)
    assert splits != dataset.split_lengths(many, val=0.1, test=0.1, seed=2)
    few = [('a.npz', 2000), ('b.npz', 1500)]
    splits = dataset.split_lengths(few, val=0.1, test=0.1)
    S = dataset.Segment
    assert splits == {'train': [S('a.npz', 0, 1498), S('b.npz', 0, 1098)],
                      'val': [S('a.npz', 1562, 1749), S('b.npz', 1162, 1299)],
                      'test': [S('a.npz', 1813, 2000), S('b.npz', 1363, 1500)]}
    check_split(few, splits, 64, 0.1, 0.1)
    with pytest.raises(GestureError, match='not enough data for a val split'):
        dataset.split_lengths([('a.npz', 200)], val=0.1, test=0.1)
    with pytest.raises(GestureError, match='fractions'):
        dataset.split_lengths(few, val=0.6, test=0.5)


def test_split_files_give_disjoint_windows(tmp_path):
    for i, n in enumerate((600, 500)):
        make_clip(tmp_path / f'c{i}.npz', n, seed=i)
    splits = dataset.split_clips(str(tmp_path), val=0.2, test=0.2, seed=0)
    covered = {}
    for name, segs in splits.items():
        ds = dataset.WindowDataset(segs, stride=1)
        for c, start in ds.index:
            path = ds.clips[c].path
            for seg in segs:
                if seg.path == path and seg.start <= start and start + 64 <= seg.stop:
                    break
            else:
                raise AssertionError(f'{name} window at {start} leaves its segments')
            covered.setdefault(path, []).append((start, start + 64, name))
    for windows in covered.values():
        for a0, a1, a in windows:
            for b0, b1, b in windows:
                assert a == b or a1 <= b0 or b1 <= a0      # windows of different splits


def test_stats_are_masked_and_batches_cover_every_window(tmp_path):
    t = 120
    conf_hands = np.ones((t, 2), np.float32)
    conf_hands[:60, 1] = 0.0
    conf_face = np.zeros(t, np.float32)
    clip = make_clip(tmp_path / 'a.npz', t, confidence={'confidence_hands': conf_hands,
                                                        'confidence_face': conf_face})
    ds = dataset.WindowDataset(str(tmp_path), stride=3)
    stats = dataset.compute_stats(ds)
    _, body, hands = clip.sequence.decoder_vectors()
    np.testing.assert_allclose(stats['hands']['mean'][:63], hands[:, :63].mean(0), atol=1e-6)
    np.testing.assert_allclose(stats['hands']['mean'][63:], hands[60:, 63:].mean(0), atol=1e-6)
    np.testing.assert_allclose(stats['hands']['std'][63:], hands[60:, 63:].std(0), rtol=1e-4)
    np.testing.assert_allclose(stats['body']['mean'], body.mean(0), atol=1e-6)
    np.testing.assert_array_equal(stats['face']['mean'], 0.0)       # no weight: mean 0, std 1
    np.testing.assert_array_equal(stats['face']['std'], 1.0)
    mfcc = features.mfcc(clip.audio)
    np.testing.assert_allclose(stats['mfcc']['mean'], mfcc.mean(0), rtol=1e-4, atol=1e-4)
    seen = []
    for b in ds.batches(4, shuffle=True, seed=7, stats=stats):
        assert b['mfcc'].shape[1:] == (64, 28) and b['hands_mask'].shape[1:] == (64, 126)
        seen.append(len(b['mfcc']))
    assert sum(seen) == len(ds) == 19 and seen[-1] == 19 % 4
    assert sum(len(b['body']) for b in ds.batches(4, drop_last=True)) == 16
    raw, scaled = (next(ds.batches(5, shuffle=False, stats=s)) for s in (None, stats))
    np.testing.assert_allclose(scaled['body'], (raw['body'] - stats['body']['mean'])
                               / stats['body']['std'], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(scaled['hands_mask'], raw['hands_mask'])
    a, b = (next(ds.batches(5, seed=3))['body'] for _ in range(2))
    np.testing.assert_array_equal(a, b)


def test_dataset_info_and_cli(tmp_path, capsys):
    conf = {'confidence_hands': np.zeros((90, 2), np.float32)}
    make_clip(tmp_path / 'a.npz', 90, confidence=conf,
              meta={'subject': 'anna', 'corpus': 'BEAT2', 'licence': 'CC BY-NC 4.0'})
    make_clip(tmp_path / 'sub' / 'b.npz', 45,
              meta={'subject': 'ben', 'source': 'synthetic', 'licence': 'CC0'})
    (tmp_path / 'dataset.json').write_text(json.dumps({'made_by': 'test'}))
    info = dataset.dataset_info(str(tmp_path))
    assert info['clips'] == 2 and info['frames'] == 135 and info['too_short'] == 1
    assert info['minutes'] == pytest.approx(135 / 15 / 60)
    assert info['subjects'] == pytest.approx({'anna': 0.1, 'ben': 0.05})
    assert set(info['sources']) == {'BEAT2', 'synthetic'}
    assert info['coverage'] == pytest.approx({'face': 1.0, 'body': 1.0, 'hands': 45 / 135})
    assert info['description'] == {'made_by': 'test'} and not info['unreadable']
    text = dataset.format_info(info)
    assert '2 clips' in text and '(135 frames at 15 Hz)' in text and 'hands 0.33' in text
    parser = argparse.ArgumentParser()
    dataset.add_arguments(parser)
    dataset.main(parser.parse_args([str(tmp_path), '--json']))
    assert json.loads(capsys.readouterr().out)['clips'] == 2
    (tmp_path / 'broken.npz').write_bytes(b'not a zip')
    with pytest.raises(GestureError, match='1 unreadable file'):
        dataset.main(parser.parse_args([str(tmp_path)]))
    assert 'unreadable: ' in capsys.readouterr().out
    with pytest.raises(GestureError, match='no such dataset folder'):
        dataset.dataset_info(str(tmp_path / 'missing'))


def test_little_data_still_splits():
    """One 42 s video (626 frames), or three: val and test come off the end of the longest."""
    window = dataset.WINDOW
    for lengths in ([626], [626, 626, 626], [400, 90, 70]):
        named = [(f'v{i}.npz', n) for i, n in enumerate(lengths)]
        splits = dataset.split_lengths(named, val=0.1, test=0.1)
        check_split(named, splits, window, 0.1, 0.1)
    with pytest.raises(GestureError, match=r'at least 320 frames \(21.3 s\).*--val-data'):
        dataset.split_lengths([('a.npz', 300)], val=0.1, test=0.1)
    only_test = dataset.split_lengths([('a.npz', 300)], val=0.0, test=0.1)
    assert only_test['val'] == [] and only_test['test']
