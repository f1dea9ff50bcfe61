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
Keep ROS 2 traffic on this machine: the shipped Fast DDS loopback profile, RMW and domain.

ROS-free on purpose: call configure_ros_environment() before rclpy.init() (`gesture run`, tests,
benchmarks), because the RMW reads these variables once, when the first context starts.
Fast DDS 2.x (the one ROS 2 Jazzy ships) reads FASTRTPS_DEFAULT_PROFILES_FILE and ignores
FASTDDS_DEFAULT_PROFILES_FILE; Fast DDS 3.x reads the latter. Both are set to the same file.
ROS_LOCALHOST_ONLY is deprecated in Jazzy and not used.
"""

import importlib.resources
import os
import pathlib
import random
import socket

from gesture_node.errors import GestureError

PROFILE_FILE = 'fastdds_loopback.xml'
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
DEFAULT_RMW = 'rmw_fastrtps_cpp'
MAX_DOMAIN_ID = 101  # the highest ROS_DOMAIN_ID whose ports stay below Linux's ephemeral range

# RTPS well-known ports (DDSI-RTPS 9.6.1.1 defaults, used by Fast DDS).
PORT_BASE = 7400
DOMAIN_GAIN = 250
METATRAFFIC_UNICAST_OFFSET = 10


def loopback_profile_path():
    """Return the shipped Fast DDS profile's path (UDPv4 on 127.0.0.1 plus shared memory)."""
    path = pathlib.Path(str(importlib.resources.files('gesture_node') / 'share' / PROFILE_FILE))
    if not path.is_file():
        raise GestureError(f'the Fast DDS loopback profile is missing ({path}): reinstall '
                           'gesture_node')
    return path


def configure_ros_environment(domain_id=None, environ=None):
    """
    Set the DDS variables that rclpy.init() reads; return those now in force.

    Both profile variables point at the loopback profile unless the user set one of them, in
    which case that file is used for both names. RMW_IMPLEMENTATION defaults to
    rmw_fastrtps_cpp (the profile is a Fast DDS one). ROS_DOMAIN_ID is set when domain_id is
    given. environ defaults to os.environ.
    """
    env = os.environ if environ is None else environ
    user_set = [name for name in PROFILE_VARIABLES if env.get(name)]
    for name in user_set:
        if not pathlib.Path(env[name]).is_file():
            raise GestureError(f'{name} names a file that does not exist: {env[name]}')
    profile = env[user_set[0]] if user_set else str(loopback_profile_path())
    for name in PROFILE_VARIABLES:
        if not env.get(name):
            env[name] = profile
    if not env.get('RMW_IMPLEMENTATION'):
        env['RMW_IMPLEMENTATION'] = DEFAULT_RMW
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(check_domain_id(domain_id))
    names = PROFILE_VARIABLES + ('RMW_IMPLEMENTATION', 'ROS_DOMAIN_ID')
    return {name: env[name] for name in names if name in env}


def check_domain_id(domain_id):
    """Return domain_id as an int if it is a usable ROS_DOMAIN_ID (0..101), else GestureError."""
    if isinstance(domain_id, bool) or not isinstance(domain_id, int):
        raise GestureError(f'ROS domain id must be an integer, got {domain_id!r}')
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise GestureError(f'ROS domain id must be in 0..{MAX_DOMAIN_ID}, got {domain_id}')
    return domain_id


def domain_in_use(domain_id):
    """Tell whether a DDS participant on this machine holds domain_id's first discovery port."""
    port = PORT_BASE + DOMAIN_GAIN * check_domain_id(domain_id) + METATRAFFIC_UNICAST_OFFSET
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(('127.0.0.1', port))
        except OSError:
            return True
    return False


def free_domain_id(rng=random):
    """Pick a ROS_DOMAIN_ID in 1..100 that no participant on this machine uses right now."""
    candidates = list(range(1, 101))
    rng.shuffle(candidates)
    for domain_id in candidates:
        if not domain_in_use(domain_id):
            return domain_id
    raise GestureError('every ROS domain id in 1..100 is in use on this machine')
