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
The model-card figures that ``gesture evaluate`` does not make, stored in the cards.

    python tools/card_figures.py styles models/default.onnx
        heldout=out/speech/test_read,out/speech/test_ami beat2_test=../shared/data/beat2
    python tools/card_figures.py live models/default.onnx models/live.onnx
        out/speech/val_read out/speech/val_ami
    python tools/card_figures.py curve models/live.onnx
        beat2_5_takes=out/curve_beat2.json grid_10_sentences=out/curve_grid.json

(one command each).

``styles``: per style (energy 1) and per energy (0, 0.5, 1, 1.5, 2; the default style) on each
named set of speech folders: the speech-evaluation figures (self-shift, arm speed, L1div, beats,
jaw, head, hands in front), the median wrist height, the right hand's share of wrist speed and
the left / right wrist-speed correlation; stored as the card's ``metrics.styles`` (with
``--describe`` as its ``speech`` line). ``live``: the live model streamed at its lookahead in
20 ms blocks with causal smoothing against the default's exact (offline) output on the same
speech (issue #28's fidelity target: each within 5 %), stored in the live card as
``metrics.live_fidelity/validation``. ``curve``: the rows of ``gesture bench --curve --json
F`` that the card's tables show (the default exact, the live model at each lookahead), stored in
the live card as ``metrics.lookahead_curve/NAME`` (``gesture make-live`` writes a card without
metrics, so this follows it). tools/model_card.py turns them into tables of docs/model_card.md.
"""

import argparse
import json
import os
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gesture_node import frames  # noqa: E402
from gesture_node.bench import lookahead_curve  # noqa: E402
from gesture_node.evaluate import evaluation  # noqa: E402
from gesture_node.evaluate import metrics  # noqa: E402
from gesture_node.evaluate import speech_eval  # noqa: E402
from gesture_node.model import runtime  # noqa: E402

ENERGIES = (0.0, 0.5, 1.0, 1.5, 2.0)
ROW_KEYS = ('self_shift', 'self_shift_ci', 'arm_speed', 'l1div', 'beats_per_s', 'jaw_r_loudness',
            'head_std', 'head_speed', 'hands_front', 'rest_in_time')
WRISTS = [frames.BODY['left_wrist'], frames.BODY['right_wrist']]


def wrist_balance(sequences):
    """Return the right wrist's share of the two wrists' mean speed and their speed r."""
    speed = np.concatenate([
        np.linalg.norm(np.gradient(s.body[:, WRISTS].astype(np.float64), axis=0), axis=-1)
        * s.fps for s in sequences])
    left, right = speed[:, 0].mean(), speed[:, 1].mean()
    return {'right_share': float(right / (left + right)),
            'lr_speed_r': float(np.corrcoef(speed[:, 0], speed[:, 1])[0, 1])}


def style_row(sequences, clips):
    """Return one style or energy row: the speech figures and where the hands are."""
    m = speech_eval.sequence_metrics(sequences, clips)
    row = {k: m[k] for k in ROW_KEYS}
    space = m['hand_space']
    row['wrist_height_median_m'] = space['height_median_m'] if space else None
    row['height_bins'] = space['height'] if space else None
    row.update(wrist_balance(sequences))
    return row


def styles_figures(model, sets, log=print):
    """Return {'styles': {set: {style: row}}, 'energy': {set: {energy: row}}} of ``model``."""
    if not model.styles:
        raise SystemExit(f'{model.name}: the model has no style inputs')
    out = {'styles': {}, 'energy': {}}
    for name, clips in sets.items():
        features = [model.features(c.audio) for c in clips]
        for style in model.styles:
            model.set_condition(style=style, energy=1.0)
            out['styles'].setdefault(name, {})[style] = style_row(
                [model.generate(x) for x in features], clips)
            log(f'{name}: style {style} done')
        for energy in ENERGIES:
            model.set_condition(style='', energy=energy)
            out['energy'].setdefault(name, {})[str(energy)] = style_row(
                [model.generate(x) for x in features], clips)
            log(f'{name}: energy {energy} done')
    model.set_condition(style='', energy=1.0)
    return out


def arm_acceleration(sequences):
    """Return the mean |d arm speed / dt| (m/s^2) over the sequences."""
    return float(np.mean([np.abs(np.gradient(metrics.arm_speed(s))).mean() * s.fps
                          for s in sequences]))


def live_fidelity(default, live, folders):
    """Return the live model streamed at its lookahead against the default's exact output."""
    clips = [speech_eval.SpeechClip(p) for p in speech_eval.speech_files(folders)]
    exact = [default.generate(default.features(c.audio)) for c in clips]
    streamed = [lookahead_curve.stream_audio(live, c.audio, live.lookahead)[0].sequence()
                for c in clips]
    out = {}
    for name, sequences in (('default_exact', exact), ('live', streamed)):
        m = speech_eval.sequence_metrics(sequences, clips)
        out[name] = {'self_shift': round(m['self_shift'], 3),
                     'jaw_r_loudness': round(m['jaw_r_loudness'], 3),
                     'arm_speed': round(m['arm_speed'], 3),
                     'arm_accel_mean': round(arm_acceleration(sequences), 2)}
    out['relative_percent'] = {
        k: round(100 * (out['live'][k] / out['default_exact'][k] - 1), 1)
        for k in ('self_shift', 'jaw_r_loudness', 'arm_speed')}
    seconds = sum(len(c.mfcc) for c in clips) / frames.FPS
    out['speech'] = f'{", ".join(os.fspath(f) for f in folders)} ({seconds:.1f} s)'
    out['how'] = (f'streamed at {live.lookahead * 1000 / frames.FPS:.0f} ms in 20 ms blocks, '
                  "causal smoothing, against the default model's exact (offline) output")
    return out


def curve_entry(bench):
    """Return the card entry of a ``gesture bench --curve --json`` result: the shown rows."""
    curve = bench.get('lookahead_curve', bench)
    rows = [r for r in curve['rows']
            if (r['model'] == 'default' and r['lookahead_ms'] == 'exact')
            or (r['model'] == 'live' and 'note' not in r)]
    if not rows:
        raise SystemExit('no default-exact or live rows in that curve')
    return {'speech_seconds': curve.get('speech_seconds'), 'block_ms': curve.get('block_ms'),
            'rows': rows}


def _sets(specs):
    sets = {}
    for spec in specs:
        name, sep, folders = spec.partition('=')
        if not sep or not name or not folders:
            raise SystemExit(f'{spec!r}: give a set as NAME=FOLDER[,FOLDER...]')
        sets[name] = [speech_eval.SpeechClip(p)
                      for p in speech_eval.speech_files(folders.split(','))]
    return sets


def main(argv=None):
    """Compute the figures and store them in the card(s)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    sub = parser.add_subparsers(dest='command', required=True)
    styles = sub.add_parser('styles', help='style and energy figures of a conditioned model')
    styles.add_argument('model')
    styles.add_argument('sets', nargs='+', metavar='NAME=FOLDER[,FOLDER...]')
    styles.add_argument('--describe', default='', help="the card's line saying what the sets are")
    live = sub.add_parser('live', help="the live model against the default's exact output")
    live.add_argument('default')
    live.add_argument('live')
    live.add_argument('folders', nargs='+')
    live.add_argument('--describe', default='', help="the card's line saying what the speech is")
    curve = sub.add_parser('curve', help='record gesture bench --curve results in the live card')
    curve.add_argument('live')
    curve.add_argument('curves', nargs='+', metavar='NAME=BENCH.json')
    args = parser.parse_args(argv)
    if args.command == 'curve':
        for spec in args.curves:
            name, sep, path = spec.partition('=')
            if not sep or not name or not path:
                raise SystemExit(f'{spec!r}: give a curve as NAME=BENCH.json')
            with open(path, encoding='utf-8') as f:
                entry = curve_entry(json.load(f))
            evaluation.record_in_card(args.live, f'lookahead_curve/{name}', entry)
            print(f'{args.live}: metrics.lookahead_curve/{name} ({len(entry["rows"])} rows)')
    elif args.command == 'styles':
        model = runtime.GestureModel.load(args.model)
        report = styles_figures(model, _sets(args.sets))
        report['speech'] = args.describe or ', '.join(args.sets)
        evaluation.record_in_card(args.model, 'styles', report)
        print(f'{args.model}: metrics.styles written')
    else:
        report = live_fidelity(runtime.GestureModel.load(args.default),
                               runtime.GestureModel.load(args.live), args.folders)
        report['speech'] = args.describe or report['speech']
        evaluation.record_in_card(args.live, 'live_fidelity/validation', report)
        print(f'{args.live}: metrics.live_fidelity/validation, change in %: '
              f'{report["relative_percent"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
