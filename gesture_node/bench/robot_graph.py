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
``gesture bench``, robot graphs: the servo drivers timed as the product runs them, from outside.

Each graph speaks looped speech (ros_graph.speech_clip) through audio_player -> gesture
(scheduled) -> retarget -> the robot's driver node, against the package's emulator of the
robot's bus in a child process of its own (so its threads keep off this process's interpreter
lock; under SCHED_FIFO where permitted, above the drivers' bus threads, as hardware that does not
share the host's CPUs), on a free ROS domain:

* ``dxl_run``: ``gesture run config/dynamixel.yaml --audio SPEECH --set
  dynamixel_driver.port=PORT``, the one-process graph, against an emulated bus of the
  social_robot joint map (its 20 servos, their models, 1 Mbaud).
* ``dxl_nodes``: the same four nodes as ``ros2 launch`` starts them, each by its console script
  in its own process with config/NODE.yaml then config/dynamixel.yaml as params files (what
  launch/dynamixel.launch.py passes, with the audio_player in place of the microphone).
* ``dxl_nodes_servo_killed``: ``dxl_nodes`` where, after the warm-up, one servo (ID
  KILLED_SERVO) stops answering (DynamixelBusEmulator.set_no_reply); the figures are taken
  KILL_SETTLE_S after the kill, over the other servos: they must keep the configured rate.
* ``maestro_run``, ``maestro_nodes``: the same for the small_servo_robot on an emulated Mini
  Maestro (12 channels, channel range 500-2500 us) on a pty, with config/maestro.yaml and the
  servo_controller node. There is no Maestro launch file: the nodes get what the Dynamixel
  launch file would give them.

Keys, prefixed with the graph's name: ``command_rate_hz`` and ``joint_states_rate_hz``
(messages per second a probe node in this process receives), ``bus_rate_hz``,
``bus_jitter_ms_p99`` (|period - 1 / configured rate| of the bus cycles), ``bus_period_ms_p50``
and ``_max``, ``goal_writes_per_servo_hz`` (median over the servos) and ``_min``,
``servos_expected`` and ``servos_written`` (those with a goal write in the window),
``command_to_write_ms_p50`` / ``_p95`` (from a joint_commands message's stamp to the first goal
write after the probe received it), ``motion_range_rad`` (the largest range one joint was
commanded over in the window: 0 when the robot was held still), ``configured_rate_hz`` (the joint
map's rate_hz), ``seconds`` (the window), ``cpu_percent_<process>`` (utime + stime per wall second
of each graph process and of the emulator, % of one core) and ``reason`` (None, or why the graph
did not run; its other keys are then None). The killed graph adds ``killed_servo_id``,
``killed_servo_writes`` (the goal writes it took in the window: 0, it hears nothing) and
``kill_gap_ms_max`` (the longest pause of the bus from the kill to the window's end).
``emulator_realtime`` says how the emulator was scheduled.

The bus figures come from the emulator: it records the arrival time (time.monotonic(), one clock
for every process) of every instruction that sets Goal Position (SYNC WRITE of address 116;
Maestro: Set Target), and the IDs that took it. A bus cycle starts at a goal write more than
CYCLE_GAP_S after the one before (the Maestro gets one Set Target per channel, all in one write; a
Dynamixel cycle's SYNC READ alone takes longer than that). The emulator's physics thread holds the
child's interpreter lock for about 0.4 ms per 4 ms tick (20 servos), which bounds how late it can
note an arrival. Stamps and probe times are wall clock (time.time()); the emulator's times are
moved onto it with one offset measured at the start of the window. Quick: 10 s measured per graph,
WARMUP_S after the driver's first joint_states and the first joint_commands that moved the robot
(about 1.5 minutes in all); full: 2 minutes per graph. Run it before pinning the process to one
core (the graphs inherit the affinity).
"""

import argparse
from dataclasses import dataclass
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from gesture_node import share
from gesture_node.bench import node_processes
from gesture_node.bench import ros_graph
from gesture_node.bench.measure import emit_json
from gesture_node.bench.measure import percentile
from gesture_node.drivers import dynamixel
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.ros import environment
from gesture_node.ros import probes

SECONDS = {True: 10.0, False: 120.0}     # measured per graph: quick, full
WARMUP_S = 3.0                           # after the first joint_states
KILL_SETTLE_S = 1.0                      # from the kill to the window
START_TIMEOUT_S = 60.0                   # 2 cores: four processes import rclpy, onnxruntime
STOP_TIMEOUT_S = 20.0
EMULATOR_TIMEOUT_S = 30.0
# The emulator stands in for hardware, which does not share the host's CPUs: its threads run
# under SCHED_FIFO where the system permits it, above the drivers' bus threads (50).
EMULATOR_RT_PRIORITY = 80
KILLED_SERVO = 11                        # social_robot: right_shoulder_pitch, an XM430-W350
RATE_FRACTION = 0.95                     # the rates' target: within 5 % of the configured rate
CYCLE_GAP_S = 0.001                      # goal writes closer than this belong to one cycle
MAESTRO_RANGE_US = (500.0, 2500.0)       # the emulated Maestro's channel range settings


@dataclass(frozen=True)
class Robot:
    """A robot of the bench: graph config, joint map, driver node, emulator kind."""

    config: str          # config/CONFIG.yaml
    joint_map: str
    driver: str          # ROS node name (registry.NODE_TYPES)
    emulator: str        # 'dynamixel' or 'maestro'

    def rate_hz(self):
        """Return the rate of the joint map (the drivers' rate_hz parameter is 0: the map's)."""
        return float(load_joint_map(self.joint_map).rate_hz)


ROBOTS = {'dxl': Robot('dynamixel', 'social_robot', 'dynamixel_driver', 'dynamixel'),
          'maestro': Robot('maestro', 'small_servo_robot', 'servo_controller', 'maestro')}
# graph name -> (robot, 'run' (one process) or 'nodes' (one process each), servo to kill)
GRAPHS = {
    'dxl_run': ('dxl', 'run', None),
    'dxl_nodes': ('dxl', 'nodes', None),
    'dxl_nodes_servo_killed': ('dxl', 'nodes', KILLED_SERVO),
    'maestro_run': ('maestro', 'run', None),
    'maestro_nodes': ('maestro', 'nodes', None),
}
# the nodes before the driver (ROS names): params files config/NAME.yaml, then the graph config
NODES = ('audio_player', 'gesture', 'retarget')
JITTER_TARGETS_MS = {'run': 5.0, 'nodes': 2.0}

KEYS = ('configured_rate_hz', 'seconds', 'command_rate_hz', 'joint_states_rate_hz',
        'bus_rate_hz', 'bus_jitter_ms_p99', 'bus_period_ms_p50', 'bus_period_ms_max',
        'goal_writes_per_servo_hz', 'goal_writes_per_servo_hz_min', 'servos_expected',
        'servos_written', 'command_to_write_ms_p50', 'command_to_write_ms_p95',
        'motion_range_rad')
KILL_KEYS = ('killed_servo_id', 'killed_servo_writes', 'kill_gap_ms_max')


def _targets():
    targets = {}
    for graph, (robot, style, kill) in GRAPHS.items():
        rate = ROBOTS[robot].rate_hz()
        for key in ('command_rate_hz', 'bus_rate_hz'):
            targets[f'{graph}_{key}'] = ('>=', round(RATE_FRACTION * rate, 3))
        if kill is None:
            targets[f'{graph}_bus_jitter_ms_p99'] = ('<=', JITTER_TARGETS_MS[style])
        else:
            targets[f'{graph}_goal_writes_per_servo_hz_min'] = (
                '>=', round(RATE_FRACTION * rate, 3))
    return targets


TARGETS = _targets()


# -- the figures (pure functions of timestamp arrays) -----------------------------------------

def rate_hz(times):
    """Return events per second of sorted ``times`` (s): (n - 1) / span; None under 2 events."""
    times = np.asarray(times, np.float64)
    if times.size < 2 or not times[-1] > times[0]:
        return None
    return float((times.size - 1) / (times[-1] - times[0]))


def cycle_starts(times, gap_s):
    """Return the sorted ``times`` that come more than ``gap_s`` after the one before (+ first)."""
    times = np.sort(np.asarray(times, np.float64))
    if times.size == 0:
        return times
    return times[np.concatenate([[True], np.diff(times) > gap_s])]


def jitter_ms(starts, rate):
    """Return |period - 1 / ``rate``| in ms of each period between cycle ``starts`` (s)."""
    return np.abs(np.diff(np.asarray(starts, np.float64)) - 1.0 / rate) * 1e3


def per_servo_rates(times, ids, servo_ids, start, end):
    """
    Return {servo id: goal writes per second} over [start, end].

    ``times`` and ``ids``: one entry per goal write a servo took. A servo with fewer than two
    writes in the window gets 0.0.
    """
    times, ids = np.asarray(times, np.float64), np.asarray(ids)
    keep = (times >= start) & (times <= end)
    times, ids = times[keep], ids[keep]
    return {int(i): rate_hz(np.sort(times[ids == i])) or 0.0 for i in servo_ids}


def command_to_write_ms(stamps, received, writes):
    """
    Return the delays (ms) from each command's stamp to the first write at or after its receipt.

    ``stamps``, ``received``: per command (s, one clock); ``writes``: sorted write times on the
    same clock. Commands received after the last write are left out.
    """
    stamps, received = np.asarray(stamps, np.float64), np.asarray(received, np.float64)
    writes = np.asarray(writes, np.float64)
    index = np.searchsorted(writes, received, side='left')
    keep = index < writes.size
    return (writes[index[keep]] - stamps[keep]) * 1e3


def longest_gap_ms(times, start, end):
    """Return the longest pause (ms) in [start, end] between sorted ``times`` and the ends."""
    times = np.asarray(times, np.float64)
    inside = times[(times >= start) & (times <= end)]
    return float(np.max(np.diff(np.concatenate([[start], inside, [end]])))) * 1e3


def _round(value, digits=3):
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def graph_keys(probe_record, writes, servos, rate, window, killed=None, kill_at=None):
    """
    Return the figures of one graph (keys without the prefix).

    ``probe_record``: (command receipts, command stamps, command positions (n x joints),
    joint_states receipts), wall clock. ``writes``: (times, ids) of the goal writes, one entry
    per servo, on the wall clock. ``window``: (start, end) wall clock. ``killed``: the servo
    cut off at ``kill_at`` (wall clock), left out of the per-servo figures.
    """
    received, stamps, positions, states = probe_record
    start, end = window
    times, ids = (np.asarray(a) for a in writes)
    keep = (received >= start) & (received <= end)
    expected = [i for i in servos if i != killed]
    order = np.argsort(times, kind='stable')
    times, ids = times[order], ids[order]
    mine = np.isin(ids, expected)
    starts = cycle_starts(times[mine], CYCLE_GAP_S)
    in_window = starts[(starts >= start) & (starts <= end)]
    periods = np.diff(in_window) * 1e3
    jitter = jitter_ms(in_window, rate)
    servo_rates = per_servo_rates(times, ids, expected, start, end)
    in_states = states[(states >= start) & (states <= end)]
    delays = command_to_write_ms(stamps[keep], received[keep], starts)
    moved = positions[keep]
    keys = {
        'configured_rate_hz': rate,
        'seconds': _round(end - start, 2),
        'command_rate_hz': _round(rate_hz(received[keep])),
        'joint_states_rate_hz': _round(rate_hz(in_states)),
        'bus_rate_hz': _round(rate_hz(in_window)),
        'bus_jitter_ms_p99': _round(percentile(jitter, 99)),
        'bus_period_ms_p50': _round(percentile(periods, 50)),
        'bus_period_ms_max': _round(float(periods.max()) if periods.size else None),
        'goal_writes_per_servo_hz': _round(float(np.median(list(servo_rates.values())))),
        'goal_writes_per_servo_hz_min': _round(min(servo_rates.values())),
        'servos_expected': len(expected),
        'servos_written': int(np.unique(ids[(times >= start) & (times <= end)
                                            & np.isin(ids, expected)]).size),
        'command_to_write_ms_p50': _round(percentile(delays, 50)),
        'command_to_write_ms_p95': _round(percentile(delays, 95)),
        'motion_range_rad': _round(float(np.max(np.ptp(moved, axis=0)))
                                   if moved.size else None),
    }
    if killed is not None:
        keys['killed_servo_id'] = killed
        keys['killed_servo_writes'] = int(np.count_nonzero(
            (ids == killed) & (times >= start) & (times <= end)))
        keys['kill_gap_ms_max'] = _round(longest_gap_ms(starts, kill_at, end))
    return keys


# -- the emulator, in a child process ---------------------------------------------------------

_CHILD_CODE = ('import sys; from gesture_node.bench.robot_graph import serve_emulator; '
               'sys.exit(serve_emulator(sys.argv[1:]))')


def maestro_channels(joint_map):
    """Return the Maestro channels of a joint map's joints, sorted."""
    loaded = load_joint_map(joint_map)
    return sorted(s.maestro.channel for s in loaded.joints.values() if s.maestro is not None)


def servo_ids(robot):
    """Return the IDs (Dynamixel) or channels (Maestro) the robot's driver writes."""
    if robot.emulator == 'dynamixel':
        from gesture_node.drivers.emulators.dynamixel_process import servos_of_joint_map
        return [i for i, _ in servos_of_joint_map(robot.joint_map)]
    return maestro_channels(robot.joint_map)


def _start_emulator(kind, joint_map):
    """Return (emulator, port, record function, kill function) of an emulator in this process."""
    if kind == 'dynamixel':
        from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
        from gesture_node.drivers.emulators.dynamixel_process import servos_of_joint_map
        bus = DynamixelBusEmulator(model=servos_of_joint_map(joint_map))
        bus.start()
        return bus, bus.port, bus.goal_write_record, bus.set_no_reply
    from gesture_node.drivers.emulators.maestro import MaestroPty
    from gesture_node.drivers.emulators.maestro import PRODUCT_IDS
    needed = max(maestro_channels(joint_map)) + 1
    channels = min(n for n in PRODUCT_IDS if n >= needed)
    pty = MaestroPty(channels=channels, min_us=MAESTRO_RANGE_US[0], max_us=MAESTRO_RANGE_US[1])

    def kill(channel):
        raise GestureError('the Maestro emulator has no per-channel fault')
    return pty, pty.port, pty.maestro.target_write_record, kill


def serve_emulator(argv):
    """
    Serve the emulator in the child process: ``KIND JOINT_MAP``; print the port, then answer.

    Commands come on stdin: ``kill ID`` cuts servo ID off (answer ``killed T``, T =
    time.monotonic()); ``dump PATH`` writes the goal writes so far to PATH (npz: times, ids;
    answer ``dumped N``). End of input, SIGINT or SIGTERM stop it.
    """
    kind, joint_map = argv

    def stop(signum, frame):
        raise SystemExit(0)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    with dynamixel.realtime(EMULATOR_RT_PRIORITY) as refused:
        emulator, port, record, kill = _start_emulator(kind, joint_map)   # threads inherit it
    try:
        print(port, refused or f'SCHED_FIFO {EMULATOR_RT_PRIORITY}', sep='\t', flush=True)
        for line in sys.stdin:
            command, _, argument = line.strip().partition(' ')
            if command == 'kill':
                kill(int(argument))
                print(f'killed {time.monotonic()!r}', flush=True)
            elif command == 'dump':
                entries = record()
                times = [t for t, ids in entries for _ in ids]
                ids = [i for _, ids in entries for i in ids]
                with open(argument, 'wb') as f:
                    np.savez(f, times=np.array(times, np.float64), ids=np.array(ids, np.int64))
                print(f'dumped {len(times)}', flush=True)
            else:
                print(f'unknown command {command!r}', flush=True)
    finally:
        emulator.close()
    return 0


class EmulatorChild:
    """The robot's emulator in a child process: ``port``, ``kill()``, ``goal_writes()``."""

    def __init__(self, robot, env, folder):
        """Start it and wait for its port; GestureError if it does not come."""
        self.folder = folder
        self.process = subprocess.Popen(
            [sys.executable, '-c', _CHILD_CODE, robot.emulator, robot.joint_map], env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.port, self.realtime = self._answer(
            f'the {robot.emulator} emulator did not start').split('\t', 1)

    def _answer(self, what):
        ready, _, _ = select.select([self.process.stdout], [], [], EMULATOR_TIMEOUT_S)
        line = self.process.stdout.readline().strip() if ready else ''
        if not line:
            self.process.kill()
            self.process.wait()
            err = self.process.stderr.read().strip().splitlines()
            raise GestureError(f'{what}: {err[-1] if err else "no answer"}')
        return line

    def _ask(self, command):
        try:
            self.process.stdin.write(command + '\n')
            self.process.stdin.flush()
        except OSError as e:       # it died: the pipe is broken
            raise GestureError(f'the emulator process is gone ({e})') from None
        return self._answer(f'the emulator did not answer {command!r}')

    def kill(self, servo_id):
        """Cut servo ``servo_id`` off the bus; return the time.monotonic() of the cut."""
        return float(self._ask(f'kill {int(servo_id)}').split()[1])

    def goal_writes(self):
        """Return (times on time.monotonic(), ids) of every goal write so far, one per servo."""
        path = os.path.join(self.folder, 'goal_writes.npz')
        self._ask(f'dump {path}')
        with np.load(path) as data:
            return data['times'], data['ids']

    def close(self):
        """Stop the child (end of input, then SIGTERM, then SIGKILL)."""
        if self.process.poll() is None:
            try:
                self.process.stdin.close()
            except OSError:
                pass
            try:
                self.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                ros_graph._stop(self.process, signal.SIGTERM, 5.0)
        for stream in (self.process.stdout, self.process.stderr, self.process.stdin):
            if not stream.closed:
                stream.close()


# -- one graph --------------------------------------------------------------------------------

def _gesture_command():
    try:
        return [node_processes.console_script('gesture')]
    except GestureError:
        return [sys.executable, '-m', 'gesture_node.cli']


def run_command(robot, port, speech, model, limit_s):
    """Return the ``gesture run`` command line of the robot's one-process graph."""
    return [*_gesture_command(), 'run', node_processes.config_file(f'{robot.config}.yaml'),
            '--audio', str(speech), '--set', f'{robot.driver}.port={port}',
            '--set', f'gesture.model={model}', '--duration', f'{limit_s:g}']


def node_commands(robot, port, speech, model):
    """Return {node: command line} of the robot's graph as one process per node."""
    from gesture_node.ros.registry import NODE_TYPES
    graph = node_processes.config_file(f'{robot.config}.yaml')
    overrides = {'audio_player': {'file': speech, 'say': "''"}, 'gesture': {'model': model},
                 'retarget': {}, robot.driver: {'port': port}}
    commands = {}
    for name in (*NODES, robot.driver):
        command = [node_processes.console_script(NODE_TYPES[name].executable), '--ros-args',
                   '-r', f'__node:={name}',
                   '--params-file', node_processes.config_file(f'{name}.yaml'),
                   '--params-file', graph, '-p', 'use_sim_time:=false']
        for key, value in overrides[name].items():
            command += ['-p', f'{key}:={value}']
        commands[name] = command
    return commands


def _environment(domain_id, folder):
    env = dict(os.environ, ROS_LOG_DIR=os.path.join(folder, 'ros_log'))
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(share.PACKAGE_PARENT),
                                                      env.get('PYTHONPATH')]))
    environment.configure_ros_environment(domain_id=domain_id, environ=env)
    return env


def _stop_all(procs):
    """Ctrl-C (SIGINT) every process at once, as a user stops a launch; kill the stragglers."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for proc in procs.values():
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def measure_graph(name, seconds, speech, model, folder):
    """Run graph ``name`` (GRAPHS) once; return its keys, prefixed (GestureError if it fails)."""
    robot_key, style, killed = GRAPHS[name]
    robot = ROBOTS[robot_key]
    rate = robot.rate_hz()
    folder = tempfile.mkdtemp(prefix=f'{name}-', dir=folder)
    domain_id = environment.free_domain_id()
    env = _environment(domain_id, folder)
    emulator = EmulatorChild(robot, env, folder)
    probe = procs = None
    logs = {}
    try:
        probe = probes.CommandProbe(domain_id)
        if style == 'run':
            limit = START_TIMEOUT_S + WARMUP_S + KILL_SETTLE_S + seconds + STOP_TIMEOUT_S
            commands = {'gesture_run': run_command(robot, emulator.port, speech, model, limit)}
        else:
            commands = node_commands(robot, emulator.port, speech, model)
        procs = {}
        for node, command in commands.items():
            logs[node] = os.path.join(folder, f'{node}.log')
            with open(logs[node], 'w') as log:
                procs[node] = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                               stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (min(probe.seen()) and probe.moving()) and node_processes.alive(procs) and \
                time.monotonic() < deadline:
            time.sleep(0.05)
        if not (min(probe.seen()) and probe.moving()):
            commands_seen, states_seen = probe.seen()
            raise GestureError(f'{name}: {commands_seen} joint_commands ('
                               f'{"moving" if probe.moving() else "no motion"}) and '
                               f'{states_seen} joint_states within {START_TIMEOUT_S:g} s '
                               f'({node_processes.last_words(procs, logs)})')
        time.sleep(WARMUP_S)
        kill_at = None
        if killed is not None:
            kill_at = emulator.kill(killed)
            time.sleep(KILL_SETTLE_S)
        offset = _wall_minus_monotonic()
        start, end, cpu = node_processes.measure_window(
            procs, {**procs, 'emulator': emulator.process}, seconds, logs, name)
    finally:
        _stop_all(procs or {})
        try:
            writes = emulator.goal_writes() if procs else None
        finally:
            emulator.close()
            if probe is not None:
                record = probe.record()
                probe.close()
    times, ids = writes
    keys = graph_keys(record, (times + offset, ids), servo_ids(robot), rate, (start, end),
                      killed, None if kill_at is None else kill_at + offset)
    for process, percent in cpu.items():
        keys[f'cpu_percent_{process}'] = _round(percent, 1)
    keys['emulator_realtime'] = emulator.realtime
    return {f'{name}_{key}': value for key, value in keys.items()}


def processes(name):
    """Return the names of graph ``name``'s processes whose CPU is reported (emulator last)."""
    robot_key, style, _ = GRAPHS[name]
    graph = ['gesture_run'] if style == 'run' else [*NODES, ROBOTS[robot_key].driver]
    return graph + ['emulator']


def _wall_minus_monotonic():
    """Return time.time() - time.monotonic(), from the tightest of a few readings."""
    best = None
    for _ in range(5):
        t0 = time.monotonic()
        wall = time.time()
        t1 = time.monotonic()
        if best is None or t1 - t0 < best[0]:
            best = (t1 - t0, wall - (t0 + t1) / 2.0)
    return best[1]


def failed_keys(name, reason):
    """Return the keys of graph ``name`` when it could not run: None, and the reason."""
    keys = KEYS + (KILL_KEYS if GRAPHS[name][2] is not None else ()) + tuple(
        f'cpu_percent_{process}' for process in processes(name))
    result = {f'{name}_{key}': None for key in keys}
    result[f'{name}_configured_rate_hz'] = ROBOTS[GRAPHS[name][0]].rate_hz()
    result[f'{name}_emulator_realtime'] = None
    result[f'{name}_reason'] = reason
    return result


# -- the benchmark ----------------------------------------------------------------------------

def run_robot_graph_bench(quick=True, graphs=None, seconds=None, model=None, speech=None):
    """
    Run the robot graphs (default: all of GRAPHS, in order); return one flat dict of results.

    ``seconds``: measured per graph (default 10 quick, 120 full). ``model``: a generator .onnx
    (default: the bundled one); ``speech``: an audio file (default: espeak-ng speech). A graph
    that cannot run gets None figures and its ``reason``.
    """
    seconds = SECONDS[bool(quick)] if seconds is None else float(seconds)
    if not seconds > 0:
        raise GestureError(f'robot graph bench: seconds must be > 0, not {seconds!r}')
    graphs = list(GRAPHS) if graphs is None else list(graphs)
    unknown = [g for g in graphs if g not in GRAPHS]
    if unknown:
        raise GestureError(f'robot graph bench: unknown graphs {", ".join(unknown)} (graphs: '
                           f'{", ".join(GRAPHS)})')
    environment.configure_ros_environment()    # this process's RMW profile (once, before rclpy)
    result = {'robot_graph_bench_quick': bool(quick), 'robot_graph_bench_seconds': seconds}
    began = time.monotonic()
    with tempfile.TemporaryDirectory(prefix='gesture-robot-graph-bench-') as tmp:
        try:
            model_path, result['robot_graph_bench_model'] = ros_graph.bench_model(tmp, model)
            samples, result['robot_graph_bench_speech'] = ros_graph.speech_clip(speech)
            _, long = ros_graph.write_speech(
                tmp, samples, START_TIMEOUT_S + WARMUP_S + KILL_SETTLE_S + seconds + 10.0)
        except GestureError as e:
            for name in graphs:
                result.update(failed_keys(name, str(e)))
            return result
        for name in graphs:
            try:
                result.update(measure_graph(name, seconds, long, model_path, tmp))
                result[f'{name}_reason'] = None
            except GestureError as e:
                result.update(failed_keys(name, str(e)))
    result['robot_graph_bench_wall_s'] = round(time.monotonic() - began, 1)
    return result


def main(argv=None):
    """``python -m gesture_node.bench.robot_graph``: run the robot graphs, print the JSON."""
    parser = argparse.ArgumentParser(prog='python -m gesture_node.bench.robot_graph',
                                     description=main.__doc__)
    parser.add_argument('--graphs', default=','.join(GRAPHS),
                        help=f'comma-separated graphs (default: all: {",".join(GRAPHS)})')
    parser.add_argument('--seconds', type=float, help='measured per graph (default 10, or '
                                                      '120 with --full)')
    parser.add_argument('--full', action='store_true', help='the full length')
    parser.add_argument('--model', help='generator .onnx (default: the bundled model)')
    parser.add_argument('--speech', help='speech file (default: espeak-ng speech)')
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args(argv)
    try:
        result = run_robot_graph_bench(
            quick=not args.full, graphs=[g.strip() for g in args.graphs.split(',') if g.strip()],
            seconds=args.seconds, model=args.model, speech=args.speech)
    except GestureError as e:
        print(f'robot graph bench: error: {e}', file=sys.stderr)
        return 1
    emit_json(result, args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
