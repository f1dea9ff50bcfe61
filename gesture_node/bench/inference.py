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
``gesture bench``, inference path: MFCC, generator and streaming speed, peak RSS, on one core.

The generator figures use a model of the bundled model's configuration (random weights: speed
does not depend on them), run by onnxruntime and by torch eager in the same process, so the two
are compared side by side. Peak RSS is measured in a fresh subprocess that runs only the
inference path (onnxruntime, no torch), as a robot would.
"""

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from gesture_node import frames
from gesture_node.audio import features
from gesture_node.bench.measure import best_of
from gesture_node.bench.measure import pin_to_one_core
from gesture_node.bench.measure import speech_like_signal
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.stream import streamer

TARGETS = {
    'mfcc_realtime_factor': ('>=', 300.0),
    'generator_realtime_factor': ('>=', 200.0),
    'onnxruntime_over_torch': ('>=', 2.0),
    'stream_hop_ms_p99': ('<=', 10.0),
    'peak_rss_mb': ('<=', 300.0),
}


def matmul_gflops(n=512, repeats=20):
    """Single-core float32 matmul throughput in GFLOP/s (the compute bound to compare with)."""
    a = np.random.default_rng(0).standard_normal((n, n)).astype(np.float32)
    b = a.T.copy()
    a @ b
    seconds = best_of(lambda: a @ b, repeats)
    return 2.0 * n ** 3 / seconds / 1e9


def bench_mfcc(seconds):
    """Audio seconds processed per wall second by the offline MFCC."""
    signal = speech_like_signal(seconds)
    return seconds / best_of(lambda: features.mfcc(signal), 5)


def bench_generators(model_path, generator, seconds):
    """Offline generator speed: onnxruntime vs torch eager on the same weights."""
    model = runtime.GestureModel.load(model_path, threads=1)
    mfcc = model.features(speech_like_signal(seconds))
    normalised = model.input_normalizer.apply(mfcc).astype(np.float32)
    ort_s = best_of(lambda: model.run_normalized(normalised), 5)
    result = {'generator_realtime_factor': seconds / ort_s,
              'generator_frames_per_s': len(mfcc) / ort_s}
    import torch
    torch.set_num_threads(1)
    x = torch.from_numpy(model.network_input(normalised).T[None].copy())
    with torch.no_grad():
        torch_s = best_of(lambda: generator(x), 5)
    result['torch_realtime_factor'] = seconds / torch_s
    result['onnxruntime_over_torch'] = torch_s / ort_s
    # The streaming window (2R + 1 frames, rounded to the pooling grid): overhead-bound.
    n = (2 * model.receptive_field + 1 + 7) // 8 * 8
    window = normalised[:n]
    window_t = torch.from_numpy(model.network_input(window).T[None].copy())
    ort_w = best_of(lambda: model.run_normalized(window), 20)
    with torch.no_grad():
        torch_w = best_of(lambda: generator(window_t), 20)
    result['stream_window_frames'] = n
    result['onnxruntime_over_torch_stream_window'] = torch_w / ort_w
    return result, model, mfcc


def bench_streaming(model, mfcc):
    """Per-hop wall time of the streaming generator fed one MFCC frame at a time."""
    gen = streamer.StreamingGenerator(model, smoothing_mode='centered')
    hop_ms = []
    for row in mfcc:
        t0 = time.perf_counter()
        gen.push(row[None])
        hop_ms.append((time.perf_counter() - t0) * 1000.0)
    gen.flush()
    hop_ms = np.array(hop_ms[model.receptive_field:])  # skip the warm-up hops
    return {
        'stream_hop_ms_p50': float(np.percentile(hop_ms, 50)),
        'stream_hop_ms_p99': float(np.percentile(hop_ms, 99)),
        'stream_lookahead_frames': gen.lookahead,
        'stream_algorithmic_latency_s': gen.latency(model.front_end.latency_samples),
    }


def inference_peak_rss_mb(model_path, seconds):
    """Peak RSS (MB) of a fresh process running only the inference path on ``seconds`` of audio."""
    code = (
        'import sys\n'
        'from gesture_node.bench import measure\n'
        'from gesture_node.model import runtime\n'
        'from gesture_node.stream import streamer\n'
        'm = runtime.GestureModel.load(sys.argv[1], threads=1)\n'
        'x = m.features(measure.speech_like_signal(float(sys.argv[2])))\n'
        'm.generate(x)\n'
        'streamer.stream_features(m, x[:600], block_frames=1)\n'
        'print(measure.peak_rss_kb())\n')
    out = subprocess.run([sys.executable, '-c', code, model_path, str(seconds)],
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise GestureError(f'bench: inference subprocess failed: {out.stderr.strip()[-300:]}')
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def run_inference_bench(model_path=None, seconds=60.0):
    """Pin this process to one core and measure the inference path; return its figures."""
    try:
        from gesture_node.model import export as export_mod
        from gesture_node.model import unet as model_mod
    except ImportError as e:
        raise GestureError(f'gesture bench compares onnxruntime with torch and needs the train '
                           f'extra (pip install -r requirements-train.txt): {e}') from None
    core = pin_to_one_core()
    if model_path is None:
        try:
            model_path = runtime.default_model_path()
            config = model_mod.ModelConfig.from_dict(
                runtime.GestureModel.load(model_path).card['model_config'])
        except GestureError:
            model_path, config = None, model_mod.ModelConfig()
    else:
        config = model_mod.ModelConfig.from_dict(
            runtime.GestureModel.load(model_path).card['model_config'])
    with tempfile.TemporaryDirectory() as tmp:
        bench_model = os.path.join(tmp, 'bench.onnx')
        export_mod.export_random_model(config, bench_model, seed=0)
        generator = export_mod.random_generator(config, seed=0).eval()
        result = {'cpu_core': core, 'audio_seconds': seconds,
                  'model_config': config.to_dict(),
                  'model_flops_per_frame': model_mod.flops_per_frame(config),
                  'matmul_gflops_single_core': matmul_gflops()}
        result['mfcc_realtime_factor'] = bench_mfcc(seconds)
        gen_result, model, mfcc = bench_generators(bench_model, generator, seconds)
        result.update(gen_result)
        achieved = result['model_flops_per_frame'] * result['generator_frames_per_s'] / 1e9
        result['generator_gflops'] = achieved
        result['generator_fraction_of_matmul_peak'] = achieved / result[
            'matmul_gflops_single_core']
        result.update(bench_streaming(model, mfcc))
        result['peak_rss_mb'] = inference_peak_rss_mb(bench_model, seconds)
    result['benchmarked_model'] = model_path or 'random weights, default configuration'
    result['frames_per_second_of_audio'] = frames.FPS
    return result
