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


"""Shared pytest fixtures: the real material in ../shared/data and small helpers."""

import contextlib
import os
import pathlib
import signal

import pytest

from gesture_node.ros import environment
from shared_folder import SHARED_DATA

# Loopback-only DDS and a domain of our own, before any test imports rclpy.
environment.configure_ros_environment(
    domain_id=int(os.environ['ROS_DOMAIN_ID']) if os.environ.get('ROS_DOMAIN_ID')
    else environment.free_domain_id())

# A shell starts background jobs (`make test &`, a CI step in the background) with SIGINT ignored,
# and an ignored signal stays ignored across exec: the `gesture` children the tests stop with
# Ctrl-C would then never hear it. A Python handler here is reset to the default in each child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def shared_data():
    """Path to ../shared/data; skips the test with a reason when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f'real material not found at {SHARED_DATA} (set GESTURE_SHARED_DATA)')
    return SHARED_DATA


def shared_file(relative):
    """Path to one file of ../shared/data, skipping the calling test when it is absent."""
    path = SHARED_DATA / relative
    if not path.exists():
        pytest.skip(f'{path} not found (set GESTURE_SHARED_DATA to the shared data folder)')
    return path


@pytest.fixture
def domain(tmp_path):
    """Yield a fresh ROS domain for ros2 children: ``probe``, ``env()`` (ros2_helpers)."""
    from ros2_helpers import fresh_domain
    with fresh_domain(tmp_path) as fresh:
        yield fresh


@contextlib.contextmanager
def rclpy_context():
    """Initialise a fresh rclpy Context (one DDS participant) and shut it down afterwards."""
    rclpy = pytest.importorskip('rclpy')
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_context():
    """Yield an initialised rclpy Context for one test (nodes and executors take ``context=``)."""
    with rclpy_context() as context:
        yield context
