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
The ROS 2 graph benchmark: real graphs on rclpy over loopback DDS, measured from outside.

Two graphs run one after the other, each as a ``gesture run bench`` subprocess
(config/bench.yaml) on a free ROS domain, so the CPU time of its process is the nodes' own. A
probe node in this process subscribes gesture/body, gesture/hands, gesture/face and
/diagnostics and notes the wall time (time.time(), the clock the stamps are in) at which each
frame arrives.

* live: a private PulseAudio daemon with a null sink; speech is played into the sink (paplay),
  the microphone node captures the sink's monitor, the gesture node runs in live mode.
  ``live_latency_ms_*`` = arrival - stamp, the stamp being the capture time of the audio at
  the frame's centre. ``live_lookahead_ms`` is the algorithmic part, what the method itself
  waits for: the network lookahead (``lookahead_ms`` rounded up to whole frames) + the
  smoothing delay (0 for causal smoothing) + the MFCC window's look-ahead (its second half and
  the two hops of the deltas). The target is p95 <= live_lookahead_ms + 100 ms, i.e.
  ``live_latency_beyond_lookahead_ms_p95`` <= 100 (capture, compute, two DDS hops).
* scheduled: the audio_player plays a speech file in a loop, the gesture node runs in scheduled
  mode. ``scheduled_lead_ms_*`` = stamp - arrival: how long before its audio a frame is there
  (target >= 200 ms for every frame; ``scheduled_late_frames`` counts those after their stamp).
  The node can emit frame t only once the MFCC up to ``scheduled_lookahead_ms`` past its stamp
  is in (gesture_stream.scheduled_lookahead_s of the model's card: receptive field + centred
  smoothing), and the player sends it ``lead_s`` ahead (bench.yaml), so a frame leaves at most
  lead_s - that lookahead early; what the graph's own scheduling leaves of that is the lead.

Both sources are continuous (a capture that never stops, a looping file), so a run is one
utterance and every 15 Hz stamp between the first and the last frame received is expected. A
frame counts as received when it came on all three gesture topics; ``dropped_frames`` =
expected - received. ``*_mfcc_gaps`` counts the audio/mfcc blocks the gesture node found
missing (it bridges them with ease frames, so its output stamps stay contiguous).

``cpu_percent_microphone_plus_gesture``: utime + stime of the live ``gesture run`` process
(/proc/PID/stat) over the measuring window, per wall second, in % of one core. Latency and
CPU are taken after a warm-up (DDS discovery, the capture's first second, onnxruntime's first
runs). Without PulseAudio the live keys are None and ``live_reason`` says why. Quick: 15 s
measured per graph (about 45 s in all); full: 5 minutes per graph (10 minutes of stream).
Call it before pinning the process to one core: the graphs' processes inherit the affinity.
"""

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from gesture_node import frames
from gesture_node.audio import features
from gesture_node.bench.measure import percentile
from gesture_node.bench.measure import speech_like_signal
from gesture_node.errors import GestureError
from gesture_node.model.card import card_deltas
from gesture_node.model.card import load_model_files
from gesture_node.ros import environment
from gesture_node.ros import probes
from gesture_node.stream.gesture_stream import scheduled_lookahead_s

GRAPH_CONFIG = 'bench'          # config/bench.yaml
SECONDS = {True: 15.0, False: 300.0}   # measured per graph: quick, full (2 x 5 min)
WARMUP_S = 3.0
START_TIMEOUT_S = 60.0          # the subprocess imports onnxruntime and rclpy, then discovery
STOP_TIMEOUT_S = 20.0
DRAIN_S = 0.5                   # frames still in flight when the graph stopped
SINK = 'gesture_bench'
PAUSE_S = 0.6                   # silence after each repetition of the speech clip
LIVE_MARGIN_MS = 100.0
SPEECH_TEXT = ('Good morning! I am a robot, and I move my arms and my head when I talk. '
               'Look over there, at the door: that is where we are going next.')

TARGETS = {
    'live_latency_beyond_lookahead_ms_p95': ('<=', LIVE_MARGIN_MS),
    'scheduled_lead_ms_min': ('>=', 200.0),
    'dropped_frames': ('<=', 0),
    'cpu_percent_microphone_plus_gesture': ('<=', 25.0),
}

LIVE_KEYS = ('live_seconds', 'live_latency_ms_p50', 'live_latency_ms_p95', 'live_latency_ms_max',
             'live_lookahead_ms', 'live_lookahead_network_ms', 'live_smoothing_delay_ms',
             'live_mfcc_window_ms', 'live_latency_beyond_lookahead_ms_p95',
             'live_node_latency_ms_p95', 'live_input_age_ms_p50', 'live_compute_ms_p95',
             'live_frames_expected', 'live_dropped_frames', 'live_mfcc_gaps',
             'live_mic_overruns', 'live_mic_dropouts', 'cpu_percent_microphone_plus_gesture')


# -- measurements -------------------------------------------------------------------------------

def process_cpu_seconds(pid):
    """Return the user + system CPU seconds process ``pid`` has used (from /proc/PID/stat)."""
    try:
        with open(f'/proc/{int(pid)}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError as e:
        raise GestureError(f'graph bench: cannot read the CPU time of process {pid} '
                           f'({e.strerror})') from None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')   # utime, stime


def frame_accounting(stamps_by_topic, fps=frames.FPS):
    """
    Count 15 Hz frames of one continuous stream: return (expected, received).

    ``stamps_by_topic``: {topic: stamps (s)}. Expected = the frame slots between the latest
    first stamp and the earliest last stamp of the topics; received = those slots whose frame
    came on every topic (a stamp that came twice counts once).
    """
    stamps = [np.asarray(s, np.float64) for s in stamps_by_topic.values()]
    if not stamps or any(s.size == 0 for s in stamps):
        return 0, 0
    origin = min(float(s.min()) for s in stamps)
    slots = [set(np.round((s - origin) * fps).astype(np.int64).tolist()) for s in stamps]
    first, last = max(min(s) for s in slots), min(max(s) for s in slots)
    if last < first:
        return 0, 0
    received = set.intersection(*slots)
    return last - first + 1, sum(1 for slot in received if first <= slot <= last)


def _round(value, digits=1):
    return None if value is None or not np.isfinite(value) else round(float(value), digits)


def _number(values, key):
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return None


def _count(values, key):
    number = _number(values, key)
    return None if number is None else int(number)


# -- the probe (this process's ROS side) ------------------------------------------------------

# -- PulseAudio -------------------------------------------------------------------------------

class PrivatePulseAudio:
    """
    A private PulseAudio daemon whose only device is a null sink (a context manager).

    ``env`` holds the variables that point a process at it (PULSE_SERVER, XDG_RUNTIME_DIR and
    PULSE_SOURCE = the sink's monitor); ``play(path)`` plays a file into the sink. Entering
    raises GestureError with the reason when PulseAudio is missing or does not start.
    """

    def __init__(self, sink=SINK):
        """Choose the sink name; nothing starts before ``with``."""
        self.sink = sink
        self.folder = None
        self.env = {}
        self._players = []

    def __enter__(self):
        """Start the daemon; return self."""
        missing = [exe for exe in ('pulseaudio', 'pactl', 'paplay') if shutil.which(exe) is None]
        if missing:
            raise GestureError(f'PulseAudio is not available ({", ".join(missing)} not found; '
                               'apt-get install pulseaudio pulseaudio-utils)')
        self.folder = tempfile.mkdtemp(prefix='gesture-bench-pulse-')
        self.env = {'XDG_RUNTIME_DIR': self.folder,
                    'PULSE_SERVER': f'unix:{self.folder}/pulse/native',
                    'PULSE_SOURCE': f'{self.sink}.monitor'}
        daemon = [
            'pulseaudio', '--daemonize=yes', '--exit-idle-time=-1', '-n',
            f'--log-target=file:{self.folder}/pulseaudio.log',
            '--load=module-native-protocol-unix auth-anonymous=1',
            f'--load=module-null-sink sink_name={self.sink} rate=48000']
        env = self._environ(XDG_CONFIG_HOME=f'{self.folder}/config',
                            XDG_STATE_HOME=f'{self.folder}/state')
        try:
            started = subprocess.run(daemon, env=env, capture_output=True, text=True,
                                     timeout=30)
            if started.returncode != 0:
                why = (started.stderr.strip().splitlines() or ['no message'])[-1]
            elif not self._wait_ready():
                why = 'it does not answer pactl info'
            else:
                return self
        except (OSError, subprocess.TimeoutExpired) as e:
            why = str(e)
        self.__exit__(None, None, None)
        raise GestureError(f'PulseAudio did not start: {why}')

    def _environ(self, **extra):
        return {**os.environ, **self.env, **extra}

    def _wait_ready(self):
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if subprocess.run(['pactl', 'info'], env=self._environ(), capture_output=True,
                              timeout=10).returncode == 0:
                return True
            time.sleep(0.1)
        return False

    def play(self, path):
        """Start playing an audio file into the sink; return the Popen."""
        player = subprocess.Popen(['paplay', '-d', self.sink, str(path)], env=self._environ(),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self._players.append(player)
        return player

    def __exit__(self, *exc):
        """Stop the players and the daemon; remove its folder."""
        for player in self._players:
            _stop(player, signal.SIGTERM)
        if self.folder is not None:
            subprocess.run(['pulseaudio', '--kill'], env=self._environ(), capture_output=True,
                           timeout=30)
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None
        return False


def _stop(proc, sig=signal.SIGINT, timeout=STOP_TIMEOUT_S):
    """Send ``sig`` to a child process, kill it if it does not end in ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


# -- the material -----------------------------------------------------------------------------

def speech_clip(speech=None):
    """Return (16 kHz speech, description): ``speech`` (a file), else espeak-ng, else a signal."""
    from gesture_node.audio.io import load_audio
    if speech is not None:
        samples, _ = load_audio(speech, features.SAMPLE_RATE)
        return samples, f'file {speech}'
    try:
        from gesture_node.audio.tts import speak
        return speak(SPEECH_TEXT), 'espeak-ng'
    except GestureError:
        return speech_like_signal(8.0), 'speech-like test signal (espeak-ng not available)'


def write_speech(folder, samples, seconds):
    """Write the clip with a pause once (``clip.wav``) and looped to ``seconds`` (``long.wav``)."""
    from gesture_node.audio.io import normalize_loudness, write_wav
    rate = features.SAMPLE_RATE
    clip = np.concatenate([normalize_loudness(samples, rate),
                           np.zeros(int(PAUSE_S * rate), np.float32)])
    folder = pathlib.Path(folder)
    write_wav(folder / 'clip.wav', clip, rate)
    write_wav(folder / 'long.wav', np.tile(clip, int(np.ceil(seconds * rate / clip.size))), rate)
    return folder / 'clip.wav', folder / 'long.wav'


def bench_model(folder, model=None, mode='scheduled'):
    """
    Return (model path, description) of the model to benchmark.

    ``model``, else the bundled one a gesture node in ``mode`` loads (live: models/live.onnx),
    else random weights.
    """
    from gesture_node.model import runtime
    if model is not None:
        return str(model), str(model)
    try:
        path = runtime.model_path_for(mode)
        return path, path
    except GestureError:
        pass
    try:
        from gesture_node.model import export
        from gesture_node.model import unet as model_mod
    except ImportError as e:
        raise GestureError('graph bench: no bundled models/default.onnx, and a random model '
                           f'needs the train extra (pip install -e .[train]): {e}') from None
    path = os.path.join(os.fspath(folder), 'bench_random.onnx')
    export.export_random_model(model_mod.ModelConfig(), path, seed=0)
    return path, 'random weights, default configuration'


# -- one graph --------------------------------------------------------------------------------

class GraphRun:
    """One ``gesture run bench`` subprocess, measured by the probe; use ``measure()``."""

    def __init__(self, probe, argv, env, log_path):
        """Hold the probe, the ``gesture run`` arguments, its environment and its stderr file."""
        self.probe, self.argv, self.env, self.log_path = probe, argv, env, log_path

    def measure(self, seconds):
        """
        Run the graph; return (arrivals, diagnostics, CPU %, window start, window end).

        The window starts WARMUP_S after the first frame arrived and lasts ``seconds``.
        GestureError (with the subprocess's or the nodes' last word) if no frame comes.
        """
        self.probe.reset()
        limit = START_TIMEOUT_S + WARMUP_S + seconds + STOP_TIMEOUT_S
        command = [sys.executable, '-m', 'gesture_node.cli', 'run', GRAPH_CONFIG, *self.argv,
                   '--duration', f'{limit:g}']
        with open(self.log_path, 'w') as log:
            proc = subprocess.Popen(command, env=self.env, stdout=subprocess.DEVNULL,
                                    stderr=log)
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while (self.probe.frames_seen() == 0 and proc.poll() is None
                   and time.monotonic() < deadline):
                time.sleep(0.05)
            if self.probe.frames_seen() == 0:
                raise GestureError(self._why_no_frames(proc))
            time.sleep(WARMUP_S)
            cpu0, start = process_cpu_seconds(proc.pid), time.time()
            while time.time() - start < seconds and proc.poll() is None:
                time.sleep(0.1)
            if proc.poll() is not None:
                raise GestureError(f'graph bench: gesture run ended early: {self._last_line()}')
            cpu1, end = process_cpu_seconds(proc.pid), time.time()
        finally:
            _stop(proc)
            time.sleep(DRAIN_S)
        arrivals, diagnostics = self.probe.snapshot()
        return arrivals, diagnostics, 100.0 * (cpu1 - cpu0) / (end - start), start, end

    def _last_line(self):
        lines = pathlib.Path(self.log_path).read_text(errors='replace').strip().splitlines()
        errors = [line for line in lines if 'error' in line.lower()]
        return (errors or lines or ['no output'])[-1].strip()

    def _why_no_frames(self, proc):
        _, diagnostics = self.probe.snapshot()
        problems = [f'{name}: {message}' for name, (message, _) in sorted(diagnostics.items())
                    if 'gesture_run' not in name]
        if proc.poll() is not None:
            return f'gesture run exited ({proc.returncode}): {self._last_line()}'
        return (f'no gesture frames within {START_TIMEOUT_S:g} s'
                + (f' ({"; ".join(problems)})' if problems else f' ({self._last_line()})'))


def _window(arrivals, start, end):
    """Return (arrival times, stamps) of gesture/body frames that arrived in [start, end]."""
    times, stamps = arrivals[probes.TOPICS[0]]
    keep = (times >= start) & (times <= end)
    return times[keep], stamps[keep]


def _frame_keys(prefix, arrivals, values):
    expected, received = frame_accounting({t: arrivals[t][1] for t in probes.TOPICS})
    return {f'{prefix}_frames_expected': int(expected),
            f'{prefix}_dropped_frames': int(expected - received),
            f'{prefix}_mfcc_gaps': _count(values, 'gaps')}


def live_result(run, seconds, deltas='centered'):
    """Measure the live graph (its MFCC source computing ``deltas``); return its keys."""
    arrivals, diagnostics, cpu, start, end = run.measure(seconds)
    times, stamps = _window(arrivals, start, end)
    latency = (times - stamps) * 1e3
    _, gen = diagnostics.get('gesture: generator', ('', {}))
    _, mic = diagnostics.get('microphone: capture', ('', {}))
    mfcc_ms = features.mfcc_latency_samples(deltas) / features.SAMPLE_RATE * 1e3
    network_ms = _number(gen, 'lookahead_ms')
    algorithmic = _number(gen, 'algorithmic_latency_ms')
    smoothing = (algorithmic - network_ms - mfcc_ms
                 if None not in (algorithmic, network_ms) else None)
    p95 = percentile(latency, 95)
    result = {
        'live_seconds': round(end - start, 1),
        'live_latency_ms_p50': _round(percentile(latency, 50)),
        'live_latency_ms_p95': _round(p95),
        'live_latency_ms_max': _round(float(latency.max()) if latency.size else None),
        'live_lookahead_ms': _round(algorithmic),
        'live_lookahead_network_ms': _round(network_ms),
        'live_smoothing_delay_ms': _round(smoothing),
        'live_mfcc_window_ms': _round(mfcc_ms),
        'live_latency_beyond_lookahead_ms_p95': _round(
            p95 - algorithmic if None not in (p95, algorithmic) else None),
        'live_node_latency_ms_p95': _number(gen, 'latency_p95_ms'),
        'live_input_age_ms_p50': _number(gen, 'input_age_p50_ms'),
        'live_compute_ms_p95': _number(gen, 'compute_ms_p95'),
        'live_mic_overruns': _count(mic, 'overruns'),
        'live_mic_dropouts': _count(mic, 'dropouts'),
        'cpu_percent_microphone_plus_gesture': _round(cpu),
    }
    result.update(_frame_keys('live', arrivals, gen))
    return result


def scheduled_result(run, seconds):
    """Measure the scheduled graph; return its keys."""
    arrivals, diagnostics, cpu, start, end = run.measure(seconds)
    times, stamps = _window(arrivals, start, end)
    lead = (stamps - times) * 1e3
    _, gen = diagnostics.get('gesture: generator', ('', {}))
    publish_latency = _number(gen, 'latency_p50_ms')
    result = {
        'scheduled_seconds': round(end - start, 1),
        'scheduled_lead_ms_min': _round(float(lead.min()) if lead.size else None),
        'scheduled_lead_ms_p50': _round(percentile(lead, 50)),
        'scheduled_late_frames': int(np.count_nonzero(lead < 0.0)),
        'scheduled_frames_measured': int(lead.size),
        'scheduled_publish_lead_ms_p50': _round(
            -publish_latency if publish_latency is not None else None),
        'scheduled_compute_ms_p95': _number(gen, 'compute_ms_p95'),
        'cpu_percent_audio_player_plus_gesture': _round(cpu),
    }
    result.update(_frame_keys('scheduled', arrivals, gen))
    return result


# -- the benchmark ----------------------------------------------------------------------------

def run_graph_bench(quick=True, model=None, speech=None, seconds=None):
    """
    Run the live and the scheduled graph; return one flat dict of JSON-able results.

    ``seconds``: measured per graph (default 15 quick, 300 full). ``model``: a generator
    .onnx (default: the bundled one, else random weights of the default configuration).
    ``speech``: an audio file (default: espeak-ng speech, else a speech-like signal).
    """
    seconds = SECONDS[bool(quick)] if seconds is None else float(seconds)
    if not seconds > 0:
        raise GestureError(f'graph bench: seconds must be > 0, not {seconds!r}')
    environment.configure_ros_environment()       # this process's RMW profile (once, before rclpy)
    domain_id = environment.free_domain_id()
    env = dict(os.environ)
    environment.configure_ros_environment(domain_id=domain_id, environ=env)
    result = {'graph_bench_quick': bool(quick), 'graph_bench_domain_id': domain_id}
    with tempfile.TemporaryDirectory(prefix='gesture-graph-bench-') as tmp:
        model_path, result['graph_bench_model'] = bench_model(tmp, model)
        live_path, result['live_bench_model'] = bench_model(tmp, model, 'live')
        card, _ = load_model_files(model_path)
        result['scheduled_lookahead_ms'] = round(scheduled_lookahead_s(card) * 1e3, 1)
        samples, result['graph_bench_speech'] = speech_clip(speech)
        clip, long = write_speech(tmp, samples, START_TIMEOUT_S + WARMUP_S + seconds + 10.0)
        probe = probes.Probe(domain_id)
        try:
            result.update(_live(probe, env, live_path, long, seconds, tmp))
            run = GraphRun(probe, ['--audio', str(clip), '--set', f'gesture.model={model_path}'],
                           env, os.path.join(tmp, 'scheduled.log'))
            result.update(scheduled_result(run, seconds))
        finally:
            probe.close()
    drops = [result[k] for k in ('live_dropped_frames', 'scheduled_dropped_frames')]
    result['dropped_frames'] = int(sum(v for v in drops if v is not None))
    result['frames_expected'] = int(sum(result[k] or 0 for k in (
        'live_frames_expected', 'scheduled_frames_expected')))
    return result


def _live(probe, env, model_path, speech_file, seconds, tmp):
    """Live keys (None with ``live_reason`` when PulseAudio or the capture is unavailable)."""
    try:
        with PrivatePulseAudio() as pulse:
            pulse.play(speech_file)
            run = GraphRun(probe, ['--mic', '--set', f'gesture.model={model_path}',
                                   '--set', 'microphone.device=pulse'],
                           {**env, **pulse.env}, os.path.join(tmp, 'live.log'))
            result = live_result(run, seconds, card_deltas(load_model_files(model_path)[0]))
    except GestureError as e:
        result = dict.fromkeys(LIVE_KEYS)
        result['live_reason'] = str(e)
        return result
    result['live_reason'] = None
    return result
