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
One BLAS thread in every node executable, and the node benchmark (each node in its process).

The node modules are imported the way their console scripts import them, each in a fresh
interpreter without the thread variables, and threadpoolctl reports how many threads the
loaded OpenBLAS really uses. node_bench runs microphone and gesture_generator by their console
scripts on a private PulseAudio for a few seconds.
"""

import json
import os
import pathlib
import subprocess
import sys

import pytest

from gesture_node import blas_threads
from gesture_node.bench import node_processes
from gesture_node.errors import GestureError
from gesture_node.ros import registry

REPO = pathlib.Path(__file__).resolve().parents[1]
PROBE = ('import json, os, sys\n'
         'import gesture_node.ros.nodes.{module}\n'
         'from threadpoolctl import threadpool_info\n'
         "print(json.dumps({{'env': {{v: os.environ.get(v) for v in sys.argv[1:]}}, "
         "'blas': [i['num_threads'] for i in threadpool_info() "
         "if i['user_api'] == 'blas']}}))\n")


def without_thread_variables(**extra):
    """Return this environment less the BLAS/OpenMP thread variables, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in blas_threads.VARIABLES}
    env.update(extra)
    return env


def imported_node(module, env):
    """Import gesture_node.ros.nodes.MODULE in a fresh interpreter: its env and BLAS threads."""
    pytest.importorskip('threadpoolctl')
    out = subprocess.run([sys.executable, '-c', PROBE.format(module=module),
                          *blas_threads.VARIABLES], env=env, cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-500:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_limit_sets_defaults_keeps_the_users_and_respects_a_loaded_numpy(monkeypatch):
    assert 'numpy' in sys.modules
    environ = {}
    assert blas_threads.limit_blas_threads(environ=environ) is False and environ == {}
    monkeypatch.delitem(sys.modules, 'numpy')
    environ = {'OPENBLAS_NUM_THREADS': '4'}
    assert blas_threads.limit_blas_threads(environ=environ) is True
    assert environ == {'OPENBLAS_NUM_THREADS': '4', 'OMP_NUM_THREADS': '1',
                       'MKL_NUM_THREADS': '1'}


@pytest.mark.parametrize('module', sorted({t.module for t in registry.NODE_TYPES.values()}))
def test_every_node_module_loads_numpy_with_one_blas_thread(module):
    seen = imported_node(module, without_thread_variables())
    assert seen['env'] == dict.fromkeys(blas_threads.VARIABLES, '1')
    assert seen['blas'] and set(seen['blas']) == {1}, seen


def test_a_users_thread_count_is_kept():
    seen = imported_node('microphone', without_thread_variables(OPENBLAS_NUM_THREADS='2'))
    assert seen['env']['OPENBLAS_NUM_THREADS'] == '2' and set(seen['blas']) == {2}


def test_console_scripts_are_found_and_a_missing_one_is_one_line():
    path = node_processes.console_script('gesture_generator')
    text = open(path).read()     # pip's script imports the module, setuptools develop's
    assert os.access(path, os.X_OK) and (  # (colcon --symlink-install) names the entry point
        'gesture_node.ros.nodes.gesture' in text
        or "'console_scripts', 'gesture_generator'" in text)
    with pytest.raises(GestureError, match='no no_such_node executable in .*colcon build'):
        node_processes.console_script('no_such_node')


def test_node_bench_measures_each_node_in_its_own_process():
    try:
        result = node_processes.run_node_bench(seconds=4.0)
    except GestureError as e:
        if 'PulseAudio' in str(e):
            pytest.skip(str(e))
        raise
    print(json.dumps(result, sort_keys=True))
    for name in node_processes.NODES:
        assert 0.5 < result[f'node_cpu_percent_{name}'] < 100.0, result
    assert result['node_cpu_percent_sum'] == pytest.approx(
        sum(result[f'node_cpu_percent_{n}'] for n in node_processes.NODES), abs=0.11)
    assert result['node_frames_expected'] >= 50 and result['node_dropped_frames'] == 0
    assert result['node_lookahead_ms'] > 0
    # The latency is a benchmark figure: the virtual sound card's capture stamps run ahead of
    # real time by a varying amount under load, so only the order of the percentiles is fixed.
    assert (result['node_latency_ms_p50']
            <= result['node_latency_ms_p95'] <= result['node_latency_ms_p99']
            <= result['node_latency_ms_max'])
    assert result['node_latency_beyond_lookahead_ms_p95'] == pytest.approx(
        result['node_latency_ms_p95'] - result['node_lookahead_ms'], abs=0.11)
