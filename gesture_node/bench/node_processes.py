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
The live graph as ``ros2 run`` starts it: each node in its own process, CPU per node.

``microphone`` and ``gesture_generator`` are started by their console scripts (the
executables ``ros2 run gesture_node NAME`` runs), with config/microphone.yaml and
config/gesture.yaml as params files, on a free ROS domain. The microphone captures the monitor
of a private PulseAudio null sink into which speech is played in a loop
(ros_graph.PrivatePulseAudio); a probe in this process (ros.probes.Probe) notes when each
gesture frame arrives. So unlike ros_graph, which runs the nodes in one ``gesture run``
process, this measures what each node costs by itself, started the way users start it: the
BLAS thread rule (gesture_node.blas_threads) included.

Keys (``node_`` prefix): ``cpu_percent_<node>`` = utime + stime of its process over the
measuring window per wall second (% of one core), ``cpu_percent_sum``; latency = arrival -
stamp of gesture/body frames in the window (p50/p95/p99/max, ms), ``lookahead_ms`` (the
algorithmic part, from the gesture node's diagnostics), ``latency_beyond_lookahead_ms_p95``
(target <= 100 ms, as in ros_graph), ``frames_expected`` and ``dropped_frames`` (15 Hz slots
missing on any of the three gesture topics). Quick: 20 s measured; full: 10 minutes.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time

from gesture_node import share
from gesture_node.bench import ros_graph
from gesture_node.bench.measure import percentile
from gesture_node.errors import GestureError
from gesture_node.model import runtime
from gesture_node.ros import environment
from gesture_node.ros import probes

PACKAGE = 'gesture_node'
NODES = ('microphone', 'gesture_generator')
PARAMS_FILES = {'microphone': 'microphone.yaml', 'gesture_generator': 'gesture.yaml'}
SECONDS = {True: 20.0, False: 600.0}   # measured: quick, full (10 minutes of live stream)
WARMUP_S = ros_graph.WARMUP_S
START_TIMEOUT_S = ros_graph.START_TIMEOUT_S

TARGETS = {
    'node_cpu_percent_sum': ('<=', 25.0),
    'node_lookahead_ms': ('<=', 200.0),         # the live model (#14): algorithmic latency ...
    'node_latency_ms_p95': ('<=', 300.0),       # ... and end to end, two processes
    'node_dropped_frames': ('<=', 0),
    'node_latency_beyond_lookahead_ms_p95': ('<=', ros_graph.LIVE_MARGIN_MS),
}


def console_script(name):
    """Path of node executable ``name``: the package's lib folder, this Python's bin, PATH."""
    folders = []
    try:
        from ament_index_python.packages import get_package_prefix
        folders.append(os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE))
    except (ImportError, LookupError, OSError, ValueError):
        pass
    folders.append(os.path.dirname(sys.executable))
    for folder in folders:
        path = os.path.join(folder, name)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    found = shutil.which(name)
    if found is None:
        raise GestureError(f'node bench: no {name} executable in {" or ".join(folders)} or on '
                           'PATH (pip install -e . or colcon build installs it)')
    return found


def config_file(name):
    """Path of config/NAME in the source tree or the installed share folder."""
    folders = [str(folder) for folder in share.shipped_dirs('config')]
    for folder in folders:
        if os.path.isfile(os.path.join(folder, name)):
            return os.path.join(folder, name)
    raise GestureError(f'node bench: config/{name} not found in {" or ".join(folders)}')


def node_command(name, **parameters):
    """Return the command line starting node ``name`` with its params file, ``parameters``."""
    command = [console_script(name), '--ros-args', '--params-file',
               config_file(PARAMS_FILES[name])]
    for key, value in parameters.items():
        command += ['-p', f'{key}:={value}']
    return command


def _latency_keys(arrivals, start, end):
    times, stamps = arrivals[probes.TOPICS[0]]
    keep = (times >= start) & (times <= end)
    latency = (times[keep] - stamps[keep]) * 1e3
    keys = {}
    for q in (50, 95, 99):
        keys[f'node_latency_ms_p{q}'] = ros_graph._round(percentile(latency, q))
    keys['node_latency_ms_max'] = ros_graph._round(
        float(latency.max()) if latency.size else None)
    return keys


def run_node_bench(quick=True, model=None, speech=None, seconds=None, env_overrides=None):
    """
    Run microphone + gesture_generator as two processes; return the ``node_*`` keys.

    ``seconds`` measured (default 20 quick, 300 full) after the first frame + WARMUP_S.
    ``env_overrides``: extra variables for the node processes (e.g. OPENBLAS_NUM_THREADS to
    see what the BLAS rule saves). GestureError when PulseAudio, an executable or the frames
    are missing, or a node exits early.
    """
    seconds = SECONDS[bool(quick)] if seconds is None else float(seconds)
    if not seconds > 0:
        raise GestureError(f'node bench: seconds must be > 0, not {seconds!r}')
    environment.configure_ros_environment()
    domain_id = environment.free_domain_id()
    env = dict(os.environ)
    environment.configure_ros_environment(domain_id=domain_id, environ=env)
    env.update(env_overrides or {})
    with tempfile.TemporaryDirectory(prefix='gesture-node-bench-') as tmp:
        model_path, model_text = ros_graph.bench_model(tmp, model, 'live')
        samples, _ = ros_graph.speech_clip(speech)
        _, long = ros_graph.write_speech(tmp, samples, START_TIMEOUT_S + WARMUP_S + seconds
                                         + 10.0)
        deltas = runtime.card_deltas_of(model_path)
        commands = {'microphone': node_command('microphone', device='pulse', deltas=deltas,
                                               features=runtime.card_live_features_of(
                                                   model_path)),
                    'gesture_generator': node_command('gesture_generator', mode='live',
                                                      model=model_path)}
        probe = probes.Probe(domain_id)
        try:
            with ros_graph.PrivatePulseAudio() as pulse:
                pulse.play(long)
                measured = _measure(probe, commands, {**env, **pulse.env}, seconds, tmp)
        finally:
            probe.close()
    cpu, arrivals, diagnostics, start, end = measured
    _, gen = diagnostics.get('gesture: generator', ('', {}))
    expected, received = ros_graph.frame_accounting(
        {t: arrivals[t][1] for t in probes.TOPICS})
    result = {'node_bench_model': model_text, 'node_seconds': round(end - start, 1),
              'node_lookahead_ms': ros_graph._number(gen, 'algorithmic_latency_ms'),
              'node_frames_expected': int(expected),
              'node_dropped_frames': int(expected - received),
              'node_mfcc_gaps': ros_graph._count(gen, 'gaps'),
              'node_env_overrides': dict(env_overrides or {})}
    for name in NODES:
        result[f'node_cpu_percent_{name}'] = ros_graph._round(cpu[name])
    result['node_cpu_percent_sum'] = ros_graph._round(sum(cpu.values()))
    result.update(_latency_keys(arrivals, start, end))
    p95, lookahead = result['node_latency_ms_p95'], result['node_lookahead_ms']
    result['node_latency_beyond_lookahead_ms_p95'] = ros_graph._round(
        p95 - lookahead if None not in (p95, lookahead) else None)
    return result


def _measure(probe, commands, env, seconds, folder):
    """Start the nodes, measure them; return ({node: CPU %}, arrivals, diagnostics, window)."""
    probe.reset()
    procs, logs = {}, {}
    try:
        for name, command in commands.items():
            logs[name] = os.path.join(folder, f'{name}.log')
            with open(logs[name], 'w') as log:
                procs[name] = subprocess.Popen(command, env=env, stdout=log,
                                               stderr=subprocess.STDOUT)
        deadline = time.monotonic() + START_TIMEOUT_S
        while probe.frames_seen() == 0 and time.monotonic() < deadline and alive(procs):
            time.sleep(0.05)
        if probe.frames_seen() == 0:
            raise GestureError(f'node bench: no gesture frames ({last_words(procs, logs)})')
        time.sleep(WARMUP_S)
        start, end, cpu = measure_window(procs, procs, seconds, logs, 'node bench')
    finally:
        for proc in procs.values():
            ros_graph._stop(proc)
        time.sleep(ros_graph.DRAIN_S)
    arrivals, diagnostics = probe.snapshot()
    return cpu, arrivals, diagnostics, start, end


def measure_window(procs, watched, seconds, logs, what):
    """
    Wait ``seconds`` while every process of ``procs`` runs; return (start, end, CPU %).

    Times are wall clock; CPU % is {name: utime + stime per wall second, % of one core} of the
    ``watched`` processes. A process of ``procs`` that ends early is a GestureError.
    """
    cpu0 = {n: ros_graph.process_cpu_seconds(p.pid) for n, p in watched.items()}
    start = time.time()
    while time.time() - start < seconds and alive(procs):
        time.sleep(0.1)
    if not alive(procs):
        raise GestureError(f'{what}: a process ended early ({last_words(procs, logs)})')
    cpu1 = {n: ros_graph.process_cpu_seconds(p.pid) for n, p in watched.items()}
    end = time.time()
    return start, end, {n: 100.0 * (cpu1[n] - cpu0[n]) / (end - start) for n in watched}


def alive(procs):
    """Whether every process of ``procs`` ({name: Popen}) still runs."""
    return all(p.poll() is None for p in procs.values())


def last_words(procs, logs):
    """One line per process: running or its exit status, and its last error (or last) line."""
    words = []
    for name, proc in procs.items():
        with open(logs[name], errors='replace') as f:
            lines = f.read().strip().splitlines()
        errors = [line for line in lines if 'error' in line.lower()]
        state = 'running' if proc.poll() is None else f'exited {proc.returncode}'
        words.append(f'{name} {state}: {(errors or lines or ["no output"])[-1].strip()}')
    return '; '.join(words)


def main(argv=None):
    """``python -m gesture_node.bench.node_processes [SECONDS] [VAR=VALUE ...]``: print keys."""
    import json
    argv = sys.argv[1:] if argv is None else list(argv)
    seconds = float(argv[0]) if argv else None
    overrides = dict(a.split('=', 1) for a in argv[1:])
    try:
        result = run_node_bench(quick=True, seconds=seconds, env_overrides=overrides)
    except GestureError as e:
        print(f'node bench: error: {e}', file=sys.stderr)
        return 1
    print(json.dumps(result, indent=2, sort_keys=True))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
