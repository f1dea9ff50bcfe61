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
The speaker-disjoint sets of the shared real speech (issue #28): train, validation, test.

    .venv/bin/python tools/speech_sets.py [--real DIR] [--lj DIR] [-o out/speech]

writes one folder of symbolic links per set (``gesture synth-corpus --real-speech`` and
``gesture evaluate --speech`` take folders), the narrow-band noisy copies of the validation
and test sets (``*_phone``: telephone / radio band 300-3400 Hz, 8 kHz, mu-law, noise 10 dB
below the speech), and ``sets.json`` (which file went where, seconds and speakers per set).
The audio stays in the shared folder; nothing here is committed but this rule:

* AMI (spontaneous meetings): ``test_ami`` = ES2003a/b (``ami_dev00/01``: speakers in no other
  meeting, the held-out meetings of the issue); ``val_ami`` = EN2003a, EN2004a, EN2006a/b
  (``ami_trn04/05/07/08``: 11 speakers in no other meeting); the rest (EN2001a/b/e, EN2005a,
  EN2009b and the ES2011a headset clip) trains. AMI chooses; BEAT2 and GRID never do.
* Read speech: LibriSpeech speakers are dealt by a seeded shuffle of their ids: 24 to
  ``test_read`` and 24 to ``val_read``, the rest train; CMU ARCTIC axb and VCTK p240 are test
  voices, ARCTIC aew and VCTK p260 validation voices. LibriVox, Common Voice and AISHELL train.
* LJ Speech (one reader, ``../shared/data/speech/lj``, 40 files): the first 30 by name are
  ``lj_train`` (the corpus performs them beside ``train``), the last 10 ``lj_val``.

A speaker is in one set only: the manifest's ``speaker`` column decides. A file the package's
loader cannot decode in full (one Common Voice mp3 is truncated) is left out and listed.
"""

import argparse
import csv
import json
import os
import pathlib
import sys
import zlib

REPO = pathlib.Path(__file__).resolve().parents[1]
REAL = REPO.parent / 'shared' / 'data' / 'speech' / 'real'
LJ = REPO.parent / 'shared' / 'data' / 'speech' / 'lj'
LJ_TRAIN = 30               # the first 30 LJ Speech files by name train, the rest validate
SEED = 28
TEST_AMI = ('ami/ami_dev00.wav', 'ami/ami_dev01.wav')
VAL_AMI = ('ami/ami_trn04.wav', 'ami/ami_trn05.wav', 'ami/ami_trn07.wav', 'ami/ami_trn08.wav')
READ_PER_SET = 24
TEST_VOICES = ('CMU ARCTIC axb', 'VCTK p240')
VAL_VOICES = ('CMU ARCTIC aew', 'VCTK p260')
PHONE = {'band_hz': (300.0, 3400.0), 'rate': 8000, 'snr_db': 10.0, 'mu_law': 255}
SETS = ('train', 'val_read', 'val_ami', 'test_read', 'test_ami')


def assign(rows, seed=SEED):
    """Return {file: set name} for the manifest ``rows`` (dicts with file and speaker)."""
    import numpy as np
    libri = sorted({r['speaker'] for r in rows if r['speaker'].startswith('LibriSpeech ')},
                   key=lambda s: int(s.split()[1]))
    order = [libri[i] for i in np.random.default_rng(seed).permutation(len(libri))]
    test = set(order[:READ_PER_SET]) | set(TEST_VOICES)
    val = set(order[READ_PER_SET:2 * READ_PER_SET]) | set(VAL_VOICES)
    out = {}
    for r in rows:
        f, speaker = r['file'], r['speaker']
        if f.startswith('ami/'):
            out[f] = 'test_ami' if f in TEST_AMI else 'val_ami' if f in VAL_AMI else 'train'
        elif speaker in test:
            out[f] = 'test_read'
        elif speaker in val:
            out[f] = 'val_read'
        else:
            out[f] = 'train'
    return out


def lj_sets(folder):
    """Return {'lj_train': [...], 'lj_val': [...]}: the LJ Speech WAV names of ``folder``."""
    if not folder.is_dir():
        return {}
    names = sorted(f.name for f in folder.iterdir() if f.suffix.lower() == '.wav')
    return {'lj_train': names[:LJ_TRAIN], 'lj_val': names[LJ_TRAIN:]}


def phone_copy(source, target):
    """Write ``source`` as narrow-band noisy speech (PHONE) to ``target`` (8 kHz WAV)."""
    import numpy as np
    from scipy.signal import butter, sosfiltfilt
    import soundfile

    from gesture_node.audio import io as audio_io
    from gesture_node.data.synth import room

    x, _ = audio_io.load_audio(source, 16000)
    lo, hi = PHONE['band_hz']
    y = sosfiltfilt(butter(4, (lo, hi), btype='bandpass', fs=16000, output='sos'), x)
    y = audio_io.resample(y.astype(np.float32), 16000, PHONE['rate'])
    rng = np.random.default_rng(zlib.crc32(os.path.basename(source).encode()))
    level = room.active_rms(y, PHONE['rate']) * 10.0 ** (-PHONE['snr_db'] / 20.0)
    y = y + level * room.coloured_noise(y.size, 1, rng)
    y = np.clip(y / max(float(np.abs(y).max()), 1e-9) * 0.9, -1.0, 1.0)
    mu = PHONE['mu_law']
    code = np.round((np.sign(y) * np.log1p(mu * np.abs(y)) / np.log1p(mu) + 1) / 2 * mu)
    z = 2 * code / mu - 1
    y = np.sign(z) * ((1 + mu) ** np.abs(z) - 1) / mu
    soundfile.write(target, y.astype(np.float32), PHONE['rate'], subtype='PCM_16')


def main(argv=None):
    """Write the set folders, their narrow-band copies and sets.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--real', default=str(REAL), help='the shared real speech folder')
    parser.add_argument('-o', '--output', default=str(REPO / 'out' / 'speech'))
    parser.add_argument('--lj', default=str(LJ), help='the shared LJ Speech folder')
    parser.add_argument('--no-phone', action='store_true', help='no narrow-band copies')
    args = parser.parse_args(argv)
    real = pathlib.Path(args.real).resolve()
    with open(real / 'manifest.csv', newline='', encoding='utf-8') as f:
        rows = list(csv.DictReader(f))
    sets = assign(rows)
    out = pathlib.Path(args.output)
    summary = {name: {'files': [], 'seconds': 0.0, 'speakers': set()} for name in SETS}
    import soundfile

    from gesture_node.audio import io as audio_io
    from gesture_node.errors import GestureError
    left_out = {}
    for r in rows:
        try:
            audio_io.load_audio(str(real / r['file']), 16000)
        except GestureError as e:
            left_out[r['file']] = str(e).split(': ', 1)[-1]
    for r in rows:
        if r['file'] in left_out:
            continue
        name = sets[r['file']]
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        link = folder / r['file'].replace('/', '__')
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(real / r['file'])
        s = summary[name]
        s['files'].append(r['file'])
        s['seconds'] += float(r['seconds'])
        s['speakers'].add(r['speaker'])
        if not args.no_phone and name != 'train':
            phone = out / f'{name}_phone'
            phone.mkdir(parents=True, exist_ok=True)
            phone_copy(str(real / r['file']), str(phone / (link.stem + '.wav')))
    lj = pathlib.Path(args.lj).resolve()
    for name, files in lj_sets(lj).items():
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        for f in files:
            link = folder / f
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(lj / f)
        summary[name] = {'files': [f'lj/{f}' for f in files], 'speakers': {'LJ Speech'},
                         'seconds': sum(soundfile.info(str(lj / f)).duration for f in files)}
    report = {'rule': __doc__.strip().split('\n\n', 2)[2], 'seed': SEED, 'phone': PHONE,
              'left_out': left_out,
              'sets': {k: {'files': sorted(v['files']), 'seconds': round(v['seconds'], 2),
                           'speakers': len(v['speakers'])} for k, v in summary.items()}}
    (out / 'sets.json').write_text(json.dumps(report, indent=1) + '\n')
    for k, v in report['sets'].items():
        print(f'{k}: {len(v["files"])} files, {v["seconds"]:.0f} s, {v["speakers"]} speakers')
    for f, why in left_out.items():
        print(f'left out {f}: {why}')
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(REPO))
    sys.exit(main())
