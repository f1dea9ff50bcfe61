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
The package in a colcon workspace: build (plain and --symlink-install), test, test-result.

``make ros`` builds ``build/ws`` with --symlink-install; these tests check that it really
links to the source tree, build a plain copy into a fresh workspace, and run ``colcon test``
on one test file (the whole suite under colcon is ``make colcon-test``) to show that colcon
runs pytest and ``colcon test-result`` counts what it ran. Without the training and video
extras the suite skips what needs them (checked with torch, mediapipe and cv2 hidden).
"""

import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from gesture_node.ros import environment
from gesture_node.ros import registry
from ros2_helpers import ros2_environment, WORKSPACE

REPO = pathlib.Path(__file__).resolve().parents[1]
INSTALL = WORKSPACE / 'install' / 'gesture_node'
NODE_EXECUTABLES = sorted(t.executable for t in registry.NODE_TYPES.values())
SMALL_TEST_FILE = 'tests/test_frames.py'
HIDDEN = ('torch', 'mediapipe', 'cv2')      # the training and video extras


@pytest.fixture
def colcon_env(tmp_path):
    """Return the environment of colcon children; skip without colcon or a workspace."""
    env = ros2_environment(environment.free_domain_id(), tmp_path / 'ros_log')
    if shutil.which('colcon', path=env['PATH']) is None:
        pytest.skip('colcon is not installed (make ros installs it)')
    return env


def colcon(env, cwd, *args, timeout=600):
    """Run ``colcon ARGS`` in ``cwd``; return its output (assert it succeeded)."""
    out = subprocess.run([shutil.which('colcon', path=env['PATH']), '--log-base', 'log', *args],
                         cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout + out.stderr


def test_symlink_install_links_the_source_tree(colcon_env):
    """The make ros workspace: launch files, configs and the Python package are the source's."""
    if not (WORKSPACE / '.built').is_file():
        pytest.skip(f'{WORKSPACE} was not built by make ros')
    share = INSTALL / 'share' / 'gesture_node'
    for relative in ('launch/sim_playback.launch.py', 'config/gesture.yaml',
                     'rviz/gesture_node.rviz', 'urdf/social_robot.urdf'):
        assert (share / relative).is_symlink(), relative
        assert (share / relative).resolve() == (REPO / relative).resolve()
    code = 'import gesture_node, sys; print(gesture_node.__file__)'
    out = subprocess.run([sys.executable, '-c', code], env=colcon_env, capture_output=True,
                         text=True, check=True, timeout=60, cwd='/')
    assert pathlib.Path(out.stdout.strip()).resolve() == REPO / 'gesture_node' / '__init__.py'


def test_plain_build_layout_nodes_in_lib_the_cli_in_bin(colcon_env, tmp_path):
    """A plain colcon build: nodes in lib/gesture_node, the CLI in bin/ on PATH, share files."""
    source = tmp_path / 'ws' / 'src' / 'gesture_node'
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        '.venv', 'build', 'install', 'log', 'out', '.git', '__pycache__', '*.egg-info'))
    colcon(colcon_env, tmp_path / 'ws', 'build')
    install = tmp_path / 'ws' / 'install' / 'gesture_node'
    assert sorted(p.name for p in (install / 'lib' / 'gesture_node').iterdir()) == \
        NODE_EXECUTABLES
    assert [p.name for p in (install / 'bin').iterdir()] == ['gesture']
    share = install / 'share' / 'gesture_node'
    for relative in ('package.xml', 'fastdds_loopback.xml', 'rviz/gesture_node.rviz',
                     'launch/sim_audio_topic.launch.py', 'config/audio_topic.yaml'):
        assert (share / relative).is_file() and not (share / relative).is_symlink(), relative
    script = f'source "{tmp_path}/ws/install/setup.bash" && gesture --help'
    out = subprocess.run(['bash', '-c', script], env=colcon_env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and 'usage: gesture' in out.stdout, out.stderr


def collected(env, path):
    """Return how many tests pytest collects in ``path``."""
    out = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only', '-q', path],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    return int(re.search(r'(\d+) tests? collected', out.stdout).group(1))


def test_colcon_test_runs_pytest_and_test_result_counts(colcon_env, tmp_path):
    """A colcon test runs pytest (the `test` extra); colcon test-result counts its tests."""
    if not (WORKSPACE / '.built').is_file():
        pytest.skip(f'{WORKSPACE} was not built by make ros')
    results = tmp_path / 'results'
    out = colcon(colcon_env, WORKSPACE, 'test', '--paths', str(REPO), '--build-base', 'build',
                 '--install-base', 'install', '--test-result-base', str(results),
                 '--event-handlers', 'console_direct+', '--pytest-args', SMALL_TEST_FILE)
    assert 'Finished <<< gesture_node' in out, out
    summary = colcon(colcon_env, WORKSPACE, 'test-result', '--test-result-base', str(results),
                     '--verbose')
    tests, errors, failures, skipped = map(int, re.search(
        r'(\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped', summary).groups())
    print(f'colcon test {SMALL_TEST_FILE}: {summary.strip().splitlines()[-1]}')
    assert tests == collected(colcon_env, SMALL_TEST_FILE) > 0
    assert errors == failures == 0


def test_without_the_extras_tests_skip_instead_of_failing(tmp_path):
    """torch, mediapipe, cv2 hidden: the whole suite collects, their tests skip."""
    for name in HIDDEN:
        (tmp_path / name).mkdir()
        (tmp_path / name / '__init__.py').write_text(
            f"raise ModuleNotFoundError(\"No module named '{name}'\", name='{name}')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(tmp_path), os.environ.get('PYTHONPATH')])))
    assert collected(env, 'tests') > 0
    users = [f'tests/{name}' for name in ('test_evaluate.py', 'test_model.py', 'test_train.py',
                                          'test_annotate.py', 'test_streaming.py')]
    out = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                          *users], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stdout[-3000:]
    assert ' skipped' in out.stdout.splitlines()[-1]
