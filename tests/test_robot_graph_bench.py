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
The robot graph benchmark: figures, the emulators' goal-write record, a short run.

The figures are checked exactly on given timestamp arrays. The run is four of the graphs for
2 s each, checked for sanity only: rates, delays and jitter depend on the load of the machine,
they are benchmark figures (robot_graph_bench.TARGETS) and not asserted here.
"""

import json
import math
import time

import numpy as np
import pytest

from gesture_node.bench import bus_figures
from gesture_node.bench import cli as bench_cli
from gesture_node.bench import robot_graph
from gesture_node.drivers.dynamixel import DynamixelBus
from gesture_node.drivers.dynamixel_table import JointConfig
from gesture_node.drivers.emulators.dynamixel_bus import DynamixelBusEmulator
from gesture_node.drivers.emulators.maestro import EmulatedMaestro
from gesture_node.errors import GestureError

SECONDS = 2.0
RUN_GRAPHS = ('dxl_run', 'dxl_nodes_servo_killed', 'maestro_run', 'maestro_nodes')


# -- the figures ------------------------------------------------------------------------------

def test_rate_counts_intervals_over_the_span():
    assert bus_figures.rate_hz([1.0, 1.5, 2.0, 2.5]) == pytest.approx(2.0)
    assert bus_figures.rate_hz([3.0]) is None and bus_figures.rate_hz([]) is None
    assert bus_figures.rate_hz([2.0, 2.0]) is None


def test_cycle_starts_merge_writes_of_one_cycle():
    # the Maestro's Set Targets of one cycle come microseconds apart
    times = [0.0, 0.0002, 0.0004, 0.02, 0.0201, 0.0403, 0.0409, 0.042]
    assert bus_figures.cycle_starts(times, 0.001).tolist() == [0.0, 0.02, 0.0403, 0.042]
    assert bus_figures.cycle_starts([0.02, 0.0, 0.0005], 0.001).tolist() == [0.0, 0.02]
    assert bus_figures.cycle_starts([], 0.001).size == 0


def test_jitter_is_the_distance_of_each_period_from_the_configured_one():
    np.testing.assert_allclose(bus_figures.jitter_ms([0.0, 0.02, 0.05, 0.065], 50.0),
                               [0.0, 10.0, 5.0], atol=1e-9)


def test_per_servo_rates_count_writes_in_the_window():
    times = [0.0, 0.1, 0.2, 0.3, 0.0, 0.2, 0.25, 5.0]
    ids = [1, 1, 1, 1, 2, 2, 3, 3]
    rates = bus_figures.per_servo_rates(times, ids, [1, 2, 3, 4], 0.0, 1.0)
    assert rates == {1: pytest.approx(10.0), 2: pytest.approx(5.0), 3: 0.0, 4: 0.0}


def test_command_to_write_takes_the_first_write_after_receipt():
    stamps = [10.0, 10.1, 10.2, 10.3]
    received = [10.001, 10.102, 10.215, 10.4]
    writes = [10.0, 10.005, 10.11, 10.215, 10.3]
    np.testing.assert_allclose(bus_figures.command_to_write_ms(stamps, received, writes),
                               [5.0, 10.0, 15.0], atol=1e-6)   # the last came after every write


def test_longest_gap_counts_from_the_window_ends():
    assert bus_figures.longest_gap_ms([1.0, 1.1, 1.5, 1.6], 0.95, 1.7) == pytest.approx(400.0)
    assert bus_figures.longest_gap_ms([1.0, 1.1], 0.5, 1.2) == pytest.approx(500.0)
    assert bus_figures.longest_gap_ms([], 0.0, 0.25) == pytest.approx(250.0)


def _perfect_graph(rate=50.0, seconds=2.0, servos=(1, 2, 3), killed=None, late=None):
    """Probe record and goal writes of a graph that keeps ``rate`` exactly, on one clock."""
    t = 100.0 + np.arange(int(rate * seconds) + 1) / rate
    received = t + 0.001
    positions = np.stack([np.sin(t), np.zeros_like(t)], axis=1)   # joint 0 moves
    bus = t + 0.004
    if late is not None:
        bus[late] += 0.005
    times = np.repeat(bus, len(servos))
    ids = np.tile(servos, bus.size)
    if killed is not None:
        keep = ~((ids == killed) & (times > 100.5))
        times, ids = times[keep], ids[keep]
    return (received, t, positions, received + 0.002), (times, ids)


def test_graph_keys_of_a_graph_on_time():
    probe, writes = _perfect_graph()
    keys = bus_figures.graph_keys(probe, writes, [1, 2, 3], 50.0, (100.0, 102.0))
    assert keys['configured_rate_hz'] == 50.0 and keys['seconds'] == 2.0
    for key in ('command_rate_hz', 'joint_states_rate_hz', 'bus_rate_hz',
                'goal_writes_per_servo_hz', 'goal_writes_per_servo_hz_min'):
        assert keys[key] == pytest.approx(50.0), key
    assert keys['bus_jitter_ms_p99'] == pytest.approx(0.0, abs=1e-3)
    assert keys['bus_period_ms_p50'] == pytest.approx(20.0) == keys['bus_period_ms_max']
    assert keys['servos_expected'] == keys['servos_written'] == 3
    # stamp -> receipt 1 ms, the write 3 ms after the receipt: 4 ms
    assert keys['command_to_write_ms_p50'] == pytest.approx(4.0)
    assert keys['command_to_write_ms_p95'] == pytest.approx(4.0)
    assert keys['motion_range_rad'] == pytest.approx(np.ptp(np.sin(probe[1][probe[0] <= 102])),
                                                     abs=1e-3)
    assert 'killed_servo_id' not in keys


def test_graph_keys_of_a_late_cycle_and_a_killed_servo():
    probe, writes = _perfect_graph(killed=2, late=50)     # cycle 50 (t = 101 s) 5 ms late
    keys = bus_figures.graph_keys(probe, writes, [1, 2, 3], 50.0, (100.6, 102.0), killed=2,
                                  kill_at=100.5)
    assert keys['servos_expected'] == keys['servos_written'] == 2
    assert keys['killed_servo_id'] == 2 and keys['killed_servo_writes'] == 0
    assert keys['bus_period_ms_max'] == pytest.approx(25.0)
    assert keys['bus_jitter_ms_p99'] == pytest.approx(5.0)
    assert keys['kill_gap_ms_max'] == pytest.approx(25.0)
    assert keys['goal_writes_per_servo_hz_min'] == pytest.approx(50.0, rel=1e-3)


def test_targets_follow_the_joint_maps():
    targets = robot_graph.TARGETS
    assert targets['dxl_run_bus_rate_hz'] == ('>=', 57.0)           # social_robot: 60 Hz
    assert targets['dxl_nodes_command_rate_hz'] == ('>=', 57.0)
    assert targets['maestro_nodes_bus_rate_hz'] == ('>=', 47.5)     # small_servo_robot: 50 Hz
    assert targets['dxl_run_bus_jitter_ms_p99'] == ('<=', 5.0)
    assert targets['dxl_nodes_bus_jitter_ms_p99'] == ('<=', 2.0)
    assert targets['maestro_run_bus_jitter_ms_p99'] == ('<=', 5.0)
    assert targets['maestro_nodes_bus_jitter_ms_p99'] == ('<=', 2.0)
    assert targets['dxl_nodes_servo_killed_goal_writes_per_servo_hz_min'] == ('>=', 57.0)
    merged = bench_cli.all_targets()
    assert set(targets) <= set(merged)
    assert not [key for key in merged if key.startswith('dxl_loop')]
    verdicts = bench_cli.verdicts({'dxl_run_bus_rate_hz': 57.0, 'maestro_run_bus_rate_hz': 47.4,
                                   'dxl_nodes_bus_jitter_ms_p99': 2.5})
    assert verdicts['dxl_run_bus_rate_hz'] is True and verdicts['maestro_run_bus_rate_hz'] is False
    assert verdicts['dxl_nodes_bus_jitter_ms_p99'] is False
    assert verdicts['dxl_nodes_bus_rate_hz'] is None


def test_failed_graph_keys_are_none_with_the_reason():
    keys = robot_graph.failed_keys('dxl_nodes_servo_killed', 'no port')
    assert keys['dxl_nodes_servo_killed_reason'] == 'no port'
    assert keys['dxl_nodes_servo_killed_configured_rate_hz'] == 60.0
    assert keys['dxl_nodes_servo_killed_kill_gap_ms_max'] is None
    assert keys['dxl_nodes_servo_killed_cpu_percent_dynamixel_driver'] is None
    with pytest.raises(GestureError, match='unknown graphs nowhere'):
        robot_graph.run_robot_graph_bench(graphs=['nowhere'])
    assert robot_graph.main(['--graphs', 'nowhere']) == 1


def test_node_commands_pass_what_the_launch_file_passes():
    commands = robot_graph.node_commands(robot_graph.ROBOTS['maestro'], '/dev/pts/9',
                                         '/tmp/s.wav', 'm.onnx')
    assert list(commands) == ['audio_player', 'gesture', 'retarget', 'servo_controller']
    driver = commands['servo_controller']
    files = [driver[i + 1] for i, arg in enumerate(driver) if arg == '--params-file']
    assert [f.rsplit('/', 1)[-1] for f in files] == ['servo_controller.yaml', 'maestro.yaml']
    assert 'port:=/dev/pts/9' in driver and '__node:=servo_controller' in driver
    assert "say:=''" in commands['audio_player'] and 'model:=m.onnx' in commands['gesture']
    assert 'features:=auto' in commands['audio_player']
    wide = robot_graph.node_commands(robot_graph.ROBOTS['maestro'], '/dev/pts/9', '/tmp/s.wav',
                                     'm.onnx', 'mfcc+prosody')
    assert 'features:=mfcc+prosody' in wide['audio_player']


# -- the emulators' record --------------------------------------------------------------------

def test_dynamixel_emulator_records_goal_writes_of_the_servos_that_took_them():
    joints = [JointConfig(f'j{i}', i) for i in (1, 2, 3)]
    with DynamixelBusEmulator(ids=[1, 2, 3]) as emulator:
        with DynamixelBus(emulator.port, 1_000_000, joints) as bus:
            bus.torque(True)                       # a SYNC WRITE of address 64: not recorded
            assert emulator.goal_write_record() == []
            before = time.monotonic()
            bus.write_goals({'j1': 0.1, 'j2': 0.2, 'j3': 0.3})
            bus.read_state()                       # answered: the write before it is in
            emulator.set_no_reply(2)
            bus.write_goals({'j1': 0.0, 'j2': 0.0, 'j3': 0.0})
            bus.read_state()
            record = emulator.goal_write_record()
    assert [ids for _, ids in record] == [(1, 2, 3), (1, 3)]
    assert before <= record[0][0] <= record[1][0]


def test_maestro_emulator_records_set_target_commands():
    now = [1.0]
    maestro = EmulatedMaestro(channels=12, clock=lambda: now[0])
    maestro.serial_bytes(bytes([0x84, 3, 0x70, 0x2E]))              # Set Target 3: 1500 us
    now[0] = 2.0
    maestro.serial_bytes(bytes([0x87, 3, 10, 0]))                   # Set Speed: not recorded
    maestro.serial_bytes(bytes([0x9F, 2, 4, 0x70, 0x2E, 0x70, 0x2E]))   # channels 4 and 5
    assert maestro.target_write_record() == [(1.0, (3,)), (2.0, (4, 5))]
    assert maestro.target[3] == maestro.target[5] == 6000


# -- one short run ----------------------------------------------------------------------------

@pytest.fixture(scope='module')
def result():
    return robot_graph.run_robot_graph_bench(quick=True, graphs=RUN_GRAPHS, seconds=SECONDS)


def test_short_run_gives_finite_figures_for_every_graph(result):
    assert json.loads(json.dumps(result)) == result
    for graph in RUN_GRAPHS:
        assert result[f'{graph}_reason'] is None, result[f'{graph}_reason']
        for key in bus_figures.KEYS:
            value = result[f'{graph}_{key}']
            assert isinstance(value, (int, float)) and math.isfinite(value), (graph, key)
            # a starved graph may hold the robot still through the window (motion 0)
            if key not in ('bus_jitter_ms_p99', 'motion_range_rad'):
                assert value > 0, (graph, key, value)
        assert result[f'{graph}_servos_written'] == result[f'{graph}_servos_expected']
        assert isinstance(result[f'{graph}_emulator_realtime'], str)
        for process in robot_graph.processes(graph):
            assert result[f'{graph}_cpu_percent_{process}'] >= 0.0, (graph, process)
    assert result['dxl_run_servos_expected'] == 20
    assert result['maestro_run_servos_expected'] == 7


def test_the_killed_servo_hears_nothing_and_the_others_are_written(result):
    assert result['dxl_nodes_servo_killed_killed_servo_id'] == robot_graph.KILLED_SERVO
    assert result['dxl_nodes_servo_killed_killed_servo_writes'] == 0
    assert result['dxl_nodes_servo_killed_servos_written'] == 19
    assert math.isfinite(result['dxl_nodes_servo_killed_kill_gap_ms_max'])
