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

"""What the benchmarks share: pinning to one core, timing, a speech-like signal, RSS, JSON."""

import json
import os
import resource
import time

import numpy as np

from gesture_node.audio import features


def pin_to_one_core():
    """Restrict this process to a single CPU core and one thread per library; return the core."""
    core = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {core})
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:  # numpy's BLAS then may start threads, all on the one core
        pass
    return core


def best_of(fn, repeats=5):
    """Run ``fn`` ``repeats`` times; return the fastest wall time in seconds."""
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def speech_like_signal(seconds, rate=features.SAMPLE_RATE, seed=0):
    """Return a deterministic test signal with syllable-rate amplitude modulation and pauses."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate)) / rate
    carrier = np.sin(2 * np.pi * 140 * t) + 0.5 * np.sin(2 * np.pi * 280 * t)
    carrier += 0.3 * rng.standard_normal(t.size)
    envelope = np.clip(np.sin(2 * np.pi * 4 * t), 0, None) * (np.sin(2 * np.pi * 0.2 * t) > -0.5)
    return (0.1 * carrier * envelope).astype(np.float32)


def peak_rss_kb():
    """Return this process's peak RSS in kB (VmHWM, which exec resets, unlike ru_maxrss)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmHWM:'):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def percentile(values, q):
    """Return the ``q``-th percentile of ``values`` as a float; None when there are none."""
    return float(np.percentile(values, q)) if len(values) else None


def emit_json(result, path=None):
    """Print ``result`` as indented JSON (sorted keys); with ``path``, write it there too."""
    text = json.dumps(result, indent=2, sort_keys=True)
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, 'w') as f:
            f.write(text + '\n')
    print(text)
