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
The latency / fidelity curve of live streaming: what each millisecond of lookahead buys.

For every model (by default the bundled ``default.onnx`` and ``live.onnx``) and every lookahead
of :data:`LOOKAHEADS` (0, 1, 2, 3, 5, 10 frames: 0, 67, 133, 200, 333, 667 ms), the speech
files are streamed as a microphone graph streams them: 20 ms audio blocks -> the model's
streaming MFCC -> the streaming generator with causal smoothing. Per setting:

* ``algorithmic_ms``: what the method waits for (lookahead + the MFCC window's second half and,
  for centred deltas, their two hops);
* ``latency_ms_p50`` / ``_p95``: measured in this process, per frame: the audio time at which
  the block that released it was complete, minus its stamp, plus the compute time of that
  block (capture and DDS come on top; the ROS graph benchmarks measure those);
* ``wrist_cm`` / ``wrist_cm_p95``: how far the raw network wrists (no smoothing) are from the
  same model's exact output, mean and 95th percentile over frames and both wrists;
* ``self_shift`` (with ``self_shift_ci``), ``bc``, ``jaw_r_loudness``, ``arm_speed``: the
  speech metrics of :mod:`gesture_node.evaluate.speech_eval` on what the graph publishes.

The ``exact`` row is the model's offline output (centred smoothing: the scheduled mode). A live
model cannot stream with less lookahead than its card records: those rows say so instead. A
model that reads the offline prosody channels (3 s after their audio) cannot stream live as it
is; its rows are its network run windowed at each lookahead on the live front end
(:mod:`gesture_node.model.windowed`, what ``gesture make-live --lookahead-ms`` makes), marked
``windowed``, their wrist error against the model's own exact output.
"""

import time

import numpy as np

from gesture_node import frames
from gesture_node.audio import features
from gesture_node.errors import GestureError
from gesture_node.evaluate import speech_eval
from gesture_node.model import runtime
from gesture_node.model import windowed
from gesture_node.stream import streamer

LOOKAHEADS = (0, 1, 2, 3, 5, 10)       # frames: 0, 67, 133, 200, 333, 667 ms
BLOCK_S = 0.02
WRISTS = (frames.BODY['left_wrist'], frames.BODY['right_wrist'])


def _wrists(body):
    """(T, 42) decoder body vectors -> (T, 2, 3) wrist positions."""
    return body[:, :frames.N_BODY * 3].reshape(len(body), frames.N_BODY, 3)[:, WRISTS]


def stream_audio(model, audio, lookahead, smoothing_mode='causal', on_skeleton=True):
    """
    Stream 16 kHz ``audio`` in 20 ms blocks as a live graph does.

    Return (StreamedFrames of the whole clip, per-frame latencies in ms of the frames released
    by a block: audio time of the block's end - stamp + that block's compute time).
    """
    mfcc = model.streaming_features()
    gen = streamer.StreamingGenerator(model, lookahead, smoothing_mode, on_skeleton=on_skeleton)
    block = int(round(BLOCK_S * features.SAMPLE_RATE))
    parts, latencies = [], []
    for i in range(0, len(audio), block):
        t0 = time.perf_counter()
        out = gen.push(mfcc.push(audio[i:i + block]))
        compute = time.perf_counter() - t0
        if len(out):
            stamps = features.frame_centres(out.start + len(out), out.start)
            done = min(len(audio), i + block)
            latencies.append((done - stamps) / features.SAMPLE_RATE * 1e3 + compute * 1e3)
        parts.append(out)
    parts.append(gen.push(mfcc.flush()))
    parts.append(gen.flush())
    joined = streamer.StreamedFrames(
        0, *(np.concatenate([getattr(p, k) for p in parts]) for k in ('face', 'body', 'hands')))
    return joined, (np.concatenate(latencies) if latencies else np.zeros(0))


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else None


def _speech_keys(sequences, clips):
    m = speech_eval.sequence_metrics(sequences, clips)
    return {k: m[k] for k in ('self_shift', 'self_shift_ci', 'bc', 'motion_beats',
                              'jaw_r_loudness', 'arm_speed', 'l1div')}


def _unsmoothed_body(model, rows):
    """Return the model's exact body rows before smoothing (after its motion filters, if any)."""
    _, body, hands = model.run_features(rows)
    return model.filter_motion(rows, body, hands)[0]


def curve_rows(model, clips, lookaheads=LOOKAHEADS):
    """Return the rows of one model: one per lookahead, then ``exact``."""
    inputs = [model.features(c.audio) for c in clips]
    exact_raw = [_unsmoothed_body(model, x) for x in inputs]
    rows = []
    for frames_ahead in lookaheads:
        row = {'model': model.name, 'lookahead_ms': round(streamer.frames_to_ms(frames_ahead), 1),
               'lookahead_frames': frames_ahead}
        if model.live and frames_ahead < model.lookahead:
            row['note'] = (f'below the minimum of this live model '
                           f'({streamer.frames_to_ms(model.lookahead):.0f} ms)')
            rows.append(row)
            continue
        streamed = model
        if model.front_end.prosody and not model.front_end.live_prosody:
            streamed = windowed.windowed_model(model, frames_ahead)
            row['windowed'] = True
        sequences, latencies, errors = [], [], []
        for clip, raw in zip(clips, exact_raw):
            live, lat = stream_audio(streamed, clip.audio, frames_ahead)
            sequences.append(live.sequence())
            latencies.append(lat)
            unsmoothed, _ = stream_audio(streamed, clip.audio, frames_ahead, 'none', False)
            errors.append(np.linalg.norm(_wrists(unsmoothed.body) - _wrists(raw), axis=-1)
                          .reshape(-1))
        gen = streamer.StreamingGenerator(streamed, frames_ahead, 'causal')
        lat, err = np.concatenate(latencies), np.concatenate(errors) * 100.0
        row.update({
            'algorithmic_ms': gen.latency(streamed.streaming_features().latency_samples) * 1e3,
            'latency_ms_p50': _percentile(lat, 50), 'latency_ms_p95': _percentile(lat, 95),
            'wrist_cm': float(err.mean()), 'wrist_cm_p95': _percentile(err, 95),
            'exact': bool(gen.exact) and streamed is model, **_speech_keys(sequences, clips)})
        rows.append(row)
    exact = [model.generate(x) for x in inputs]
    rows.append({'model': model.name, 'lookahead_ms': 'exact',
                 'lookahead_frames': model.lookahead, 'wrist_cm': 0.0, 'wrist_cm_p95': 0.0,
                 'exact': True, **_speech_keys(exact, clips)})
    return rows


def default_models():
    """Return the bundled models that exist: default.onnx, then live.onnx."""
    paths = []
    for name in (runtime.DEFAULT_MODEL, runtime.LIVE_MODEL):
        try:
            paths.append(runtime.default_model_path(name))
        except GestureError:
            pass
    if not paths:
        raise GestureError('lookahead curve: no bundled models; pass --model')
    return paths


def run_curve(model_paths=None, speech=None, log=None):
    """
    Return the curve as a dict: ``speech`` (files, seconds) and ``rows``.

    ``model_paths``: models to compare (default: the bundled ones); ``speech``: files or folders
    (default: a sentence of espeak-ng speech, see ros_graph.speech_clip).
    """
    from gesture_node.bench import ros_graph
    models = [runtime.GestureModel.load(p) for p in (model_paths or default_models())]
    if speech:
        clips = [speech_eval.SpeechClip(p) for p in speech_eval.speech_files(speech)]
    else:
        samples, description = ros_graph.speech_clip(None)
        clips = [speech_eval.SpeechClip(description, samples)]
    seconds = sum(len(c.audio) for c in clips) / features.SAMPLE_RATE
    rows = []
    for model in models:
        rows += curve_rows(model, clips)
        if log:
            log(f'lookahead curve: {model.name} done')
    return {'speech': [c.path for c in clips], 'speech_seconds': round(seconds, 1),
            'block_ms': BLOCK_S * 1e3, 'rows': rows}


def _cell(value, fmt='{:.2f}'):
    return '–' if value is None else fmt.format(value)


def format_table(curve):
    """Return the curve as a Markdown table."""
    lines = ['| model | lookahead | algorithmic | measured p50 / p95 | wrist error mean / p95 | '
             'self-shift [95 % CI] | BC | jaw r | arm m/s |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in curve['rows']:
        ahead = 'exact' if r['lookahead_ms'] == 'exact' else f'{r["lookahead_ms"]:.0f} ms'
        if r.get('windowed'):
            ahead += ' (windowed)'
        if 'note' in r:
            lines.append(f'| {r["model"]} | {ahead} | {r["note"]} | | | | | | |')
            continue
        ci = r.get('self_shift_ci') or (None, None)
        latency = ('offline' if r['lookahead_ms'] == 'exact' else
                   f'{_cell(r["latency_ms_p50"], "{:.0f}")} / '
                   f'{_cell(r["latency_ms_p95"], "{:.0f}")} ms')
        algorithmic = ('–' if r['lookahead_ms'] == 'exact'
                       else f'{r["algorithmic_ms"]:.0f} ms')
        lines.append(
            f'| {r["model"]} | {ahead} | {algorithmic} | {latency} | '
            f'{r["wrist_cm"]:.1f} / {r["wrist_cm_p95"]:.1f} cm | '
            f'{_cell(r["self_shift"], "{:.3f}")} [{_cell(ci[0])}, {_cell(ci[1])}] | '
            f'{_cell(r["bc"], "{:.3f}")} | {_cell(r["jaw_r_loudness"])} | '
            f'{_cell(r["arm_speed"], "{:.3f}")} |')
    return '\n'.join(lines)
