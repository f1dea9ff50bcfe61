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
import os
import signal
import subprocess
import sys
import tempfile
import time

from gesture_node import share
from gesture_node.bench import node_processes
from gesture_node.bench import ros_graph
from gesture_node.bench.bus_figures import _round
from gesture_node.bench.bus_figures import graph_keys
from gesture_node.bench.bus_figures import KEYS
from gesture_node.bench.bus_figures import KILL_KEYS
from gesture_node.bench.emulator_child import EmulatorChild
from gesture_node.bench.emulator_child import servo_ids
from gesture_node.bench.measure import emit_json
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map
from gesture_node.ros import environment
from gesture_node.ros import probes


SECONDS = {True: 10.0, False: 120.0}     # measured per graph: quick, full
WARMUP_S = 3.0                           # after the first joint_states
KILL_SETTLE_S = 1.0                      # from the kill to the window
START_TIMEOUT_S = 60.0                   # 2 cores: four processes import rclpy, onnxruntime
STOP_TIMEOUT_S = 20.0
KILLED_SERVO = 11                        # social_robot: right_shoulder_pitch, an XM430-W350
RATE_FRACTION = 0.95                     # the rates' target: within 5 % of the configured rate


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


def node_commands(robot, port, speech, model, features='auto'):
    """
    Return {node: command line} of the robot's graph as one process per node.

    ``features``: what the audio_player computes (the model's: runtime.card_features_of).
    """
    from gesture_node.ros.registry import NODE_TYPES
    graph = node_processes.config_file(f'{robot.config}.yaml')
    overrides = {'audio_player': {'file': speech, 'say': "''",
                                  'features': features},
                 'gesture': {'model': model},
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
            from gesture_node.model import runtime     # here: the card of the model it runs
            commands = node_commands(robot, emulator.port, speech, model,
                                     runtime.card_features_of(model))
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
