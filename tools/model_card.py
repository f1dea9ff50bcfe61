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
The tables of docs/model_card.md, generated from the model cards (models/NAME.json).

    python tools/model_card.py            # rewrite the generated tables in docs/model_card.md
    python tools/model_card.py --check    # exit 1 (and say which) if they differ from the cards

A generated table sits between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``;
everything outside those markers is written by hand. tests/test_docs.py runs the check, so the
document and the cards cannot disagree: after ``gesture evaluate --record-in-card`` or a new
``gesture export``, run this script and commit both. Only the standard library is used.
"""

import argparse
import json
import pathlib
import re
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
DOC = REPO / 'docs' / 'model_card.md'
CARDS = ('default', 'live', 'fgd_encoder')
BLOCK = re.compile(r'(<!-- generated: (?P<name>[a-z0-9-]+) -->\n)(?P<body>.*?)'
                   r'(<!-- end generated -->)', re.S)
SPEECH_ROWS = ('default', 'previous-default', 'teacher', 'wrong audio', 'mean pose')
ROW_NAMES = {'default': '**default** (shipped)',
             'previous-default': 'previous default (the energy change, before the channel mean)',
             'teacher': 'the motion teacher',
             'wrong audio': 'real motion, wrong audio',
             'mean pose': 'mean pose', 'ground truth': 'ground truth (motion capture)',
             'live': '**live** (shipped)'}
FRAME_MS = 1000.0 / 15.0
BEAT2_SPEAKER_ARM_SPEED = 0.71   # m/s, the BEAT2 speaker's arm speed the project's target halves
HELDOUT = (('val_read', 'read speech, validation (chooses)'),
           ('val_ami', 'AMI meetings, validation (chooses)'),
           ('test_read', 'read speech, test: 26 unseen voices'),
           ('test_ami', 'AMI meetings, test: ES2003a/b'))
PHONE = (('test_read', 'test_read_phone', 'read speech, test'),
         ('test_ami', 'test_ami_phone', 'AMI meetings, test'))


def load_cards(folder=REPO / 'models'):
    """Return {name: card dict} of the shipped model cards."""
    return {name: json.loads((pathlib.Path(folder) / f'{name}.json').read_text())
            for name in CARDS}


def number(value, digits=3, signed=False):
    """Format a figure: '–' for a missing one, else ``digits`` decimals (``signed``: +/−)."""
    if value is None:
        return '–'
    text = f'{value:+.{digits}f}' if signed else f'{value:.{digits}f}'
    return text.replace('-', '−')


def interval(values, digits=3):
    """Format a [low, high] bootstrap interval, or '' when there is none."""
    if not values:
        return ''
    return f' [{number(values[0], digits)}, {number(values[1], digits)}]'


def percent(value):
    """Format a fraction in [0, 1] as a whole percentage."""
    return '–' if value is None else f'{100.0 * value:.0f} %'


def cell(value):
    """Format one Markdown table cell, with ``|`` and ``<`` escaped."""
    return str(value).replace('|', '\\|').replace('<', '&lt;')


def table(header, rows):
    """Return a Markdown table of ``header`` (column names) and ``rows`` (lists of cells)."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + ' --- |' * len(header)]
    lines += ['| ' + ' | '.join(cell(value) for value in row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def share(r):
    """Format a row's share of the teacher's margin with its interval, or '–'."""
    if r.get('teacher_share') is None:
        return '–'
    ci = r.get('teacher_share_ci')
    return percent(r['teacher_share']) + (f' [{percent(ci[0])}, {percent(ci[1])}]' if ci else '')


def head(r):
    """Format a row's head rotation std per axis and angular speed."""
    if r.get('head_std') is None:
        return '–'
    return '/'.join(f'{v:.1f}' for v in r['head_std']) + f' ° · {r["head_speed"]:.1f} °/s'


def head_timing(r):
    """Format a row's head self-shift ratio (its beats against the speech's onsets)."""
    return '–' if r.get('head_self_shift') is None else number(r['head_self_shift'])


def speech_table(entry):
    """Tabulate the speech-only metrics (``gesture evaluate --speech``) of one recorded set."""
    rows = []
    for key in SPEECH_ROWS:
        r = entry['rows'].get(key)
        if r is None:
            continue
        rows.append([ROW_NAMES[key], number(r['self_shift']) + interval(r['self_shift_ci']),
                     share(r), number(r['bc']) + interval(r['bc_ci']), r['motion_beats'],
                     number(r['arm_speed']), number(r['l1div']),
                     number(r['jaw_r_loudness'], 2, signed=True), percent(r['rest_in_time']),
                     percent(r['bone_frames_over_20']), head(r), head_timing(r),
                     percent(r.get('hands_front'))])
    return table(['motion', 'self-shift ratio [95 % CI]', "share of the teacher's margin",
                  'BC [95 % CI]', 'motion beats', 'arm speed (m/s)', 'L1div (m)',
                  'jaw r with loudness', 'pauses at rest ≤ 0.5 s', 'bone > 20 % off',
                  'head std x/y/z · speed', 'head self-shift', 'hands in front'], rows)


def heldout_table(metrics):
    """Tabulate the held-out real voices (validation and test): default, previous, teacher."""
    rows = []
    for key, name in HELDOUT:
        entry = metrics[f'real/speech/{key}']
        for row in ('default', 'previous-default', 'teacher'):
            r = entry['rows'][row]
            rows.append([f'{name}, {entry["seconds"]:.0f} s', ROW_NAMES[row],
                         number(r['self_shift']) + interval(r['self_shift_ci']), share(r),
                         number(r['arm_speed']), number(r['l1div']),
                         number(r['jaw_r_loudness'], 2), percent(r['rest_in_time']), head(r),
                         head_timing(r), percent(r.get('hands_front'))])
    return table(['speech', 'motion', 'self-shift ratio [95 % CI]',
                  "share of the teacher's margin [95 % CI]", 'arm speed (m/s)', 'L1div (m)',
                  'jaw r', 'pauses at rest', 'head std x/y/z · speed', 'head self-shift',
                  'hands in front'], rows)


def phone_table(metrics):
    """Tabulate narrow-band noisy speech against the same speech at full band."""
    rows = []
    for full_key, phone_key, name in PHONE:
        for row in ('default', 'previous-default'):
            full = metrics[f'real/speech/{full_key}']['rows'][row]
            phone = metrics[f'real/speech/{phone_key}']['rows'][row]
            change = phone['arm_speed'] / full['arm_speed'] - 1.0
            rows.append([name, ROW_NAMES[row], number(full['jaw_r_loudness'], 2),
                         number(phone['jaw_r_loudness'], 2), number(full['arm_speed']),
                         number(phone['arm_speed']), f'{100 * change:+.0f} %'.replace('-', '−'),
                         number(phone['self_shift'])])
    return table(['speech', 'motion', 'jaw r, full band', 'jaw r, 8 kHz + noise',
                  'arm speed, full band', 'arm speed, 8 kHz + noise', 'change',
                  'self-shift, 8 kHz + noise'], rows)


def styles_table(card):
    """Tabulate what each style does on held-out speech (energy 1)."""
    entry = card['metrics']['styles']
    rows = []
    for style, r in entry['styles']['heldout'].items():
        rows.append([style, f'{r["wrist_height_median_m"] * 100:.1f} cm',
                     percent(r['hands_front']),
                     percent(r['right_share']), number(r['lr_speed_r'], 2),
                     number(r['beats_per_s'], 2), number(r['arm_speed']), number(r['l1div']),
                     number(r['self_shift'])])
    return (f'Speech: {entry["speech"]}.\n\n'
            + table(['style', 'wrist height (median, above the hips)', 'hands in front',
                     "right hand's share of wrist speed", 'left / right wrist speed r',
                     'motion beats per s', 'arm speed (m/s)', 'L1div (m)', 'self-shift ratio'],
                    rows))


def energy_table(card):
    """Tabulate what the energy does on held-out speech and on BEAT2 audio (default style)."""
    entry = card['metrics']['styles']
    rows = []
    for where, name in (('heldout', 'held-out read + AMI'), ('beat2_test', 'BEAT2, 5 takes')):
        for energy, r in entry['energy'][where].items():
            rows.append([name, energy, number(r['arm_speed']), number(r['l1div']),
                         number(r['beats_per_s'], 2), number(r['self_shift']),
                         percent(r['hands_front']), head(r), number(r['jaw_r_loudness'], 2)])
    return table(['speech', 'energy', 'arm speed (m/s)', 'L1div (m)', 'motion beats per s',
                  'self-shift ratio', 'hands in front', 'head std x/y/z · speed', 'jaw r'],
                 rows)


def take1_table(entry):
    """Tabulate the metrics against motion capture (``gesture evaluate MODEL DATA``)."""
    rows = []
    for key in ('ground truth', 'default', 'previous-default', 'mean pose', 'wrong audio'):
        r = entry['rows'][key]
        rows.append([ROW_NAMES[key], number(r['body_l1']), number(r['hands_l1']),
                     number(r['jaw_r_loudness'], 2, signed=True), number(r['bc']),
                     number(r['self_shift']), number(r['arm_speed']), number(r['l1div']),
                     number(r['jerk'], 1), number(r['fgd'], 1), percent(r['rest_in_time']),
                     percent(r['bone_frames_over_20'])])
    return table(['motion', 'body L1 (m)', 'hands L1 (m)', 'jaw r with loudness', 'BC',
                  'self-shift ratio', 'arm speed (m/s)', 'L1div (m)', 'jerk (m/s³)', 'FGD',
                  'pauses at rest ≤ 0.5 s', 'bone > 20 % off'], rows)


def curve_table(entry):
    """Tabulate the live model's lookahead curve as its card records it (one speech set)."""
    rows = []
    for r in entry['rows']:
        exact = r['lookahead_ms'] == 'exact'
        ahead = 'exact (offline, centred smoothing)' if exact else f'{r["lookahead_ms"]:.0f} ms'
        algorithmic = '–' if exact else f'{r["algorithmic_ms"]:.0f} ms'
        measured = ('–' if exact else
                    f'{r["latency_ms_p50"]:.0f} / {r["latency_ms_p95"]:.0f} ms')
        rows.append([ROW_NAMES.get(r['model'], r['model']), ahead, algorithmic, measured,
                     number(r['self_shift']) + interval(r['self_shift_ci']), number(r['bc']),
                     number(r['jaw_r_loudness'], 2), number(r['arm_speed']),
                     number(r['l1div'])])
    return table(['model', 'lookahead', 'algorithmic latency', 'measured p50 / p95',
                  'self-shift ratio [95 % CI]', 'BC', 'jaw r', 'arm speed (m/s)', 'L1div (m)'],
                 rows)


SPEAKER = {'arm_speed': 0.663, 'l1div': 0.106, 'head_std': (4.19, 4.60, 7.25),
           'head_speed': 24.3}       # the BEAT2 speaker on take 1 (motion capture)


def default_targets(card, live_card=None):
    """Tabulate the default (and its live model) against the targets of issue #28."""
    m = card['metrics']
    speech = {k[len('real/speech/'):]: v['rows'] for k, v in m.items()
              if k.startswith('real/speech/')}
    energy = m['styles']['energy']['beat2_test']
    low_e, high_e = energy['1.0'], energy[max(energy, key=float)]
    beat2 = speech['beat2_test']['default']
    live = next((v for k, v in (live_card or {}).get('metrics', {}).items()
                 if k.startswith('live_fidelity')), {}).get('relative_percent', {})

    def row(name, target, value, met):
        return [name, target, f'**{value}**', '–' if met is None else 'met' if met else 'not met']
    rows = []
    for key, name, ratio, share_target in (
            ('val_ami', 'AMI validation', 1.15, 0.70),
            ('test_ami', 'AMI test meetings', 1.15, 0.70),
            ('val_read', 'read validation', 1.18, 0.85),
            ('test_read', 'read test (unseen)', 1.18, 0.85)):
        r = speech[key]['default']
        rows.append(row(f'self-shift ratio, {name}', f'≥ {ratio:.2f}', number(r['self_shift']),
                        r['self_shift'] >= ratio))
        rows.append(row(f"share of the teacher's margin, {name}", f'≥ {100 * share_target:.0f} %',
                        percent(r['teacher_share']), r['teacher_share'] >= share_target))
    rows.append(row('self-shift ratio, BEAT2 five takes', '≥ 1.10',
                    number(beat2['self_shift'], 4), beat2['self_shift'] >= 1.10))
    for key, label in (('arm_speed', 'arm speed (m/s)'), ('l1div', 'L1div (m)')):
        speaker = SPEAKER[key]
        rows.append(row(f'{label}, BEAT2 audio, highest energy (the speaker: {speaker:g})',
                        'within 25 %', number(high_e[key]),
                        abs(high_e[key] / speaker - 1) <= 0.25))
        rows.append(row(f'{label}, BEAT2 audio, default energy', f'≥ {0.6 * speaker:.3f}',
                        number(low_e[key]), low_e[key] >= 0.6 * speaker))
    half = [0.5 * v for v in SPEAKER['head_std']]
    rows.append(row("head rotation std per axis (°), BEAT2 audio (half the speaker's: "
                    + '/'.join(f'{v:.1f}' for v in half) + ')', '≥ half',
                    '/'.join(f'{v:.1f}' for v in beat2['head_std']),
                    all(a >= b for a, b in zip(beat2['head_std'], half))))
    half_speed = 0.5 * SPEAKER['head_speed']
    rows.append(row(f"head angular speed (°/s), BEAT2 audio (half the speaker's: "
                    f'{half_speed:.1f})', '≥ half', f'{beat2["head_speed"]:.1f}',
                    beat2['head_speed'] >= half_speed))
    teacher = speech['beat2_test']['teacher']
    rows.append(row("head beats with the speech (head self-shift), BEAT2 audio (the teacher's: "
                    f'{number(teacher.get("head_self_shift"))})', '(reported)',
                    number(beat2.get('head_self_shift')), None))
    for key, name in (('test_read', 'read test'), ('test_ami', 'AMI test')):
        r = speech[key]['default']
        rows.append(row(f'hands in front of the torso, {name}', '≥ 40 %',
                        percent(r['hands_front']), r['hands_front'] >= 0.40))
    for full, phone, name in PHONE:
        f, p = speech[full]['default'], speech[phone]['default']
        rows.append(row(f'jaw r, 8 kHz + noise, {name}', '≥ 0.7',
                        number(p['jaw_r_loudness'], 2), p['jaw_r_loudness'] >= 0.7))
        change = p['arm_speed'] / f['arm_speed'] - 1
        rows.append(row(f'arm speed, 8 kHz + noise against full band, {name}', 'within 30 %',
                        f'{100 * change:+.0f} %'.replace('-', '−'), abs(change) <= 0.30))
    jaws = {k: v['default']['jaw_r_loudness'] for k, v in speech.items()
            if not k.endswith('_phone')}
    rows.append(row('jaw r with loudness, every full-band set', '≥ 0.8',
                    number(min(jaws.values()), 2), min(jaws.values()) >= 0.8))
    rests = {k: v['default']['rest_in_time'] for k, v in speech.items()
             if v['default']['rest_in_time'] is not None}
    rows.append(row('pauses > 0.5 s at rest within 0.5 s, lowest of the sets', '(reported)',
                    percent(min(rests.values())), None))
    bones = max(v['default']['bone_frames_over_20'] for v in speech.values())
    rows.append(row('frames with a bone > 20 % off, every set', '0 %', percent(bones),
                    bones <= 0.0))
    if live:
        worst = max(abs(v) for v in live.values())
        rows.append(row('live model against the default (self-shift, jaw r, arm speed)',
                        'within 5 %', f'{worst:.1f} % (worst)', worst <= 5.0))
    return table(['figure', 'target', 'default', ''], rows)


def default_data(card):
    """Tabulate what default.onnx (and so live.onnx) was trained on."""
    t = card['training']
    corpus = t['corpus_description']
    engines = ', '.join(f'{name}: {count}' for name, count in
                        corpus['speech']['engines_used'].items())
    real = corpus['real_speech']
    rows = [
        ['corpus', t['folders'][0]],
        ['size', f'{t["clips"]} clips, {t["minutes"]:.1f} min (train {t["train_minutes"]:.1f}, '
                 f'validation {t["val_minutes"]:.1f}, test {t["test_minutes"]:.1f}); '
                 f'{t["train_windows"]} training windows of {t["data_config"]["window"]} frames'],
        ['clips per speech source', engines],
        ['real speech', f'{real["files"]} files × {real["copies"]} performances '
                        f'({", ".join(real["folders"])})'],
        *([['conversation', f'{corpus["conversation"]["clips"]} TTS clips of two voices '
                            '(short replies, fillers, restarts, overlaps, backchannels)']]
          if corpus.get('conversation') else []),
        *([['teacher energy', f'drawn per clip from {corpus["energy"]["min"]:.2f}–'
                              f'{corpus["energy"]["max"]:.2f}']] if corpus.get('energy') else []),
        *([['manifest', corpus['rebuilt']]] if corpus.get('rebuilt') else []),
        ['speaker perturbation', 'p {p}, pitch ±{pitch:g} semitones, tempo {t0:g}–{t1:g}, '
                                 'vocal tract {v0:g}–{v1:g} ({tool})'.format(
                                     p=corpus['speech']['perturbation']['p'],
                                     pitch=corpus['speech']['perturbation']['pitch_semitones'][1],
                                     t0=corpus['speech']['perturbation']['tempo'][0],
                                     t1=corpus['speech']['perturbation']['tempo'][1],
                                     v0=corpus['speech']['perturbation']['vocal_tract'][0],
                                     v1=corpus['speech']['perturbation']['vocal_tract'][1],
                                     tool=corpus['speech']['perturbation']['tool'])],
        ['teacher (the motion)', corpus['teacher']['kind']],
        ['teacher on the corpus', 'jaw r with loudness {r:.2f} (min {m:.2f}), {b:.1f} beats and '
                                  '{n:.0f} syllable nuclei per minute'.format(
                                      r=corpus['metrics']['r_jaw_loudness_mean'],
                                      m=corpus['metrics']['r_jaw_loudness_min'],
                                      b=corpus['metrics']['beats_per_minute'],
                                      n=corpus['metrics']['nuclei_per_minute'])],
        *[['licence', text] for text in t['licences']],
    ]
    return table(['', 'default.onnx'], rows)


def default_recipe(card):
    """Tabulate how default.onnx was trained and chosen."""
    t = card['training']
    objective = ', '.join(f'{k} × {v:g}' for k, v in t['objective'].items() if k != 'units')
    opt = t['optimizer']
    rows = [
        ['network', 'U-Net, encoder widths {e}, decoder widths {d}; {n} input columns '
                    '(28 MFCC + 4 prosody channels{c}), receptive field ±{rf} frames'.format(
                        e=card['model_config']['encoder_widths'],
                        d=card['model_config']['decoder_widths'],
                        n=card['model_config']['in_dim'], rf=card['receptive_field'],
                        c=(f' + {len(card["model_config"].get("styles", []))} style + 1 energy'
                           if card['model_config'].get('energy') else ''))
         + (f'; the static MFCC moved by their channel mean (the speech mean of the '
            f'{card["input_normalization"]["channel_mean"]["frames"]} frames before each row, '
            f'model.channel_mean)' if card['input_normalization'].get('channel_mean') else '')],
        *([['styles and energy', f'{", ".join(card["conditioning"]["styles"])} (default '
                                 f'{card["conditioning"]["default_style"]}); energy '
                                 f'{card["conditioning"]["energy_range"][0]:g}–'
                                 f'{card["conditioning"]["energy_range"][1]:g} (default '
                                 f'{card["conditioning"]["default_energy"]:g}): '
                                 f'{card["conditioning"]["energy"]}']]
          if card.get('conditioning') else []),
        ['smoothing', f'Gaussian σ {card.get("smoothing", {}).get("sigma", 1.5):g} frames'
                      + (f': {card["smoothing"]["note"]}' if card.get('smoothing', {}).get('note')
                         else '')],
        *head_boost_rows(card),
        ['started from', t['init_model']],
        ['method', f'{t["method"]}; objective {objective} ({t["objective"]["units"]} units); '
                   'the adversarial weight is unused by the regression method'],
        ['optimizer', f'Adam, lr {opt["lr"]:g}, betas {tuple(opt["betas"])}, batch '
                      f'{opt["batch_size"]}'],
        ['iterations', f'{t["iterations"]} ({t["wall_time_s"]:.0f} s); {t["wall_time_note"]}'],
        ['commands', t['recipe']],
        ['checkpoint chosen', t['checkpoint_selection']],
        ['validation loss', ', '.join(f'{k} {v:.4g}' for k, v in t['validation_losses'].items())],
        ['ONNX sha256', f'`{card["onnx_sha256"]}`'],
    ]
    return table(['', 'default.onnx'], rows)


def head_boost_rows(card, kept=''):
    """Return the 'head boost' row of a card that has one (none otherwise)."""
    boost = card.get('head_boost')
    if not boost:
        return []
    how = boost.get('note', '')
    if 'head_std_deg' in boost:
        std = boost['head_std_deg']
        how = (f'chosen on {boost["chosen_on"]} of {", ".join(boost["speech"])}: head std '
               f'roll/pitch/yaw {"/".join(f"{v:.2f}" for v in std["before"])}° without it, '
               f'{"/".join(f"{v:.2f}" for v in std["after"])}° with it, the '
               f'{"teacher" if boost.get("matched", "teacher") == "teacher" else "clips"} '
               f'{"/".join(f"{v:.2f}" for v in std.get("target", std.get("teacher")))}°')
    band = boost.get('band_s', [1.0, 4.0])
    return [['head boost', f'gains roll/pitch/yaw {"/".join(f"{v:g}" for v in boost["gain"])} '
                           f'on the {band[0]:g}–{band[1]:g} s band of the head rotation{kept}; '
                           f'{how}']]


def live_recipe(card):
    """Tabulate how live.onnx was made from default.onnx."""
    source = card['training']['windowed_from']
    prosody = card['features']['prosody']
    emphasis = card.get('emphasis')
    matched = ' '.join(f'--match-speed {f}' for f in (emphasis or {}).get('speech', ()))
    rows = [
        ['made from', f'{source["model"]}.onnx (sha256 `{source["onnx_sha256"][:16]}…`), the '
                      'same weights, no training: `gesture make-live models/default.onnx '
                      f'-o models/live.onnx{" " + matched if matched else ""}`'],
        ['lookahead', f'{card["lookahead"]} frames ({card["lookahead"] * FRAME_MS:.0f} ms); '
                      f'windowed: {str(card.get("windowed", False)).lower()}'],
        ['input', f'{card["features"]["feature_dim"]} columns: MFCC with '
                  f'{card["features"]["deltas"]} deltas, live prosody channels '
                  f'{", ".join(prosody["channels"])} (causal, nucleus on a '
                  f'{prosody["dip_db"]:g} dB rise, emphasis {prosody["emphasis_wait_s"] * 1e3:.0f}'
                  ' ms after it)'],
        ['ONNX sha256', f'`{card["onnx_sha256"]}`'],
    ]
    rows[2:2] = head_boost_rows(card, ' (kept from default.onnx)')
    if emphasis:
        how = emphasis.get('note', '')
        if 'arm_speed' in emphasis:
            speeds = emphasis['arm_speed']
            how = (f'chosen on {emphasis["chosen_on"]} of {", ".join(emphasis["speech"])}: arm '
                   f'speed {speeds["live_without"]:.4f} m/s without it, {speeds["live"]:.4f} '
                   f'with it, the default exact {speeds["source_exact"]:.4f}')
        rows.insert(2, ['stroke emphasis', f'gain {emphasis["gain"]:g}, time constant '
                        f'{emphasis["time_constant_s"]:g} s; {how}'])
    return table(['', 'live.onnx'], rows)


def live_fidelity(card):
    """Tabulate the live model against the default's exact output on validation speech."""
    entry = next(v for k, v in card['metrics'].items() if k.startswith('live_fidelity'))
    rows = []
    for key, name in (('self_shift', 'self-shift ratio'),
                      ('jaw_r_loudness', 'jaw r with loudness'),
                      ('arm_speed', 'arm speed (m/s)'),
                      ('arm_accel_mean', 'arm accel. (m/s², mean)')):
        change = entry['relative_percent'].get(key)
        rows.append([name, number(entry['default_exact'][key]), number(entry['live'][key]),
                     '–' if change is None else f'{change:+.1f} %'.replace('-', '−'),
                     '–' if change is None else 'within 5 %'])
    return (f'Speech: {entry["speech"]}; {entry["how"]}.\n\n' +
            table(['figure', 'default, exact', 'live (133 ms)', 'change', 'target'], rows))


def fgd_encoder(card):
    """Tabulate the motion encoder behind the FGD column."""
    r = card['recipe']
    rows = [
        ['data', '; '.join(card['training']['data'])],
        ['policy', card['training']['policy']],
        ['input / output', f'{card["input"]} → {card["output"]}'],
        ['recipe', f'{r["loss"]}; {r["optimizer"]} lr {r["lr"]:g}, batch {r["batch"]}, '
                   f'{r["steps"]} steps, windows of {r["window"]} frames every {r["stride"]}'],
        ['reconstruction L1', f'train {card["metrics"]["train_l1_m"] * 1e3:.1f} mm, validation '
                              f'{card["metrics"]["val_l1_m"] * 1e3:.1f} mm'],
    ]
    return table(['', 'fgd_encoder.onnx'], rows)


def tables(cards):
    """Return {block name: Markdown} for every generated block."""
    default, live = cards['default'], cards['live']
    metrics = default['metrics']
    return {
        'default-targets': default_targets(default, live),
        'default-data': default_data(default),
        'default-recipe': default_recipe(default),
        'default-heldout': heldout_table(metrics),
        'default-phone': phone_table(metrics),
        'default-styles': styles_table(default),
        'default-energy': energy_table(default),
        'default-beat2': speech_table(metrics['real/speech/beat2_test']),
        'default-grid': speech_table(metrics['real/speech/grid_wav']),
        'default-take1': take1_table(metrics['real']),
        'live-recipe': live_recipe(live),
        'live-fidelity': live_fidelity(live),
        'live-curve-beat2': curve_table(live['metrics']['lookahead_curve/beat2_5_takes']),
        'live-curve-grid': curve_table(live['metrics']['lookahead_curve/grid_10_sentences']),
        'fgd-encoder': fgd_encoder(cards['fgd_encoder']),
    }


def render(text, cards):
    """Return ``text`` with every generated block rewritten from ``cards``."""
    generated = tables(cards)
    found = [m.group('name') for m in BLOCK.finditer(text)]
    unknown = sorted(set(found) - set(generated))
    if unknown:
        raise ValueError(f'unknown generated blocks: {", ".join(unknown)}')
    missing = sorted(set(generated) - set(found))
    if missing:
        raise ValueError(f'blocks missing from the document: {", ".join(missing)}')
    return BLOCK.sub(lambda m: m.group(1) + generated[m.group('name')] + m.group(4), text)


def differences(text, cards):
    """Return the names of the blocks of ``text`` that differ from what ``cards`` give."""
    generated = tables(cards)
    return [m.group('name') for m in BLOCK.finditer(text)
            if generated.get(m.group('name')) != m.group('body')]


def main(argv=None):
    """Rewrite docs/model_card.md's tables, or with --check report those that are stale."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='do not write: exit 1 if a table differs from the cards')
    parser.add_argument('--doc', default=str(DOC), help='the document (default: %(default)s)')
    args = parser.parse_args(argv)
    doc = pathlib.Path(args.doc)
    text, cards = doc.read_text(), load_cards()
    if args.check:
        stale = differences(text, cards)
        render(text, cards)       # unknown or missing blocks raise
        if stale:
            print(f'{doc}: tables differ from models/*.json: {", ".join(stale)}; run '
                  f'python tools/model_card.py', file=sys.stderr)
            return 1
        return 0
    doc.write_text(render(text, cards))
    return 0


if __name__ == '__main__':
    sys.exit(main())
