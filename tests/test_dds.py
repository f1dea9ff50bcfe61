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
Loopback-only DDS: two rclpy processes talk with the shipped profile, on 127.0.0.1 only.

While they run, the test reads the sockets each process holds (/proc/PID/fd inodes matched in
/proc/PID/net/{udp,udp6,tcp,tcp6}) and requires every bound address to be 127.0.0.1. A control
run without the profile shows that the same inspection does see Fast DDS's default binds.
"""

import os
import pathlib
import select
import socket
import subprocess
import sys
import time
import uuid

import pytest

from gesture_node.errors import GestureError
from gesture_node.ros import environment

# One rclpy process: 'talker' publishes the token at 10 Hz, 'listener' prints 'heard' once it
# has received it. Both keep running (sockets open) until the test closes their stdin.
PEER = r"""
import sys
import threading

import rclpy
from std_msgs.msg import String

role, topic, token = sys.argv[1:4]
rclpy.init()
node = rclpy.create_node('loopback_' + role)
if role == 'talker':
    publisher = node.create_publisher(String, topic, 10)
    node.create_timer(0.1, lambda: publisher.publish(String(data=token)))
else:
    heard = []

    def on_message(message):
        if message.data == token and not heard:
            heard.append(True)
            print('heard', flush=True)

    node.create_subscription(String, topic, on_message, 10)
stdin_closed = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stdin_closed.set()), daemon=True).start()
while not stdin_closed.is_set():
    rclpy.spin_once(node, timeout_sec=0.05)
node.destroy_node()
rclpy.shutdown()
"""

DDS_VARIABLES = environment.PROFILE_VARIABLES + (
    'RMW_IMPLEMENTATION', 'ROS_DOMAIN_ID', 'ROS_LOCALHOST_ONLY', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
    'ROS_STATIC_PEERS')


def peer_environment(tmp_path, with_profile=True):
    """Return a clean environment for a peer: this test's own domain, profile as asked."""
    env = {name: value for name, value in os.environ.items() if name not in DDS_VARIABLES}
    env['ROS_LOG_DIR'] = str(tmp_path / 'ros_log')
    if with_profile:
        environment.configure_ros_environment(domain_id=environment.free_domain_id(), environ=env)
    else:
        env.update(RMW_IMPLEMENTATION='rmw_fastrtps_cpp', ROS_DOMAIN_ID=str(
            environment.free_domain_id()))
    return env


def start_peer(role, topic, token, env, tmp_path):
    """Start one peer process; its stderr goes to a file in tmp_path."""
    with open(tmp_path / f'{role}.stderr', 'w') as stderr:
        return subprocess.Popen([sys.executable, '-c', PEER, role, topic, token], env=env,
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
                                text=True)


def stop_peers(peers):
    """Close the peers' stdin so they shut down; kill any that do not within 10 s."""
    for peer in peers:
        if peer.stdin and not peer.stdin.closed:
            peer.stdin.close()
    for peer in peers:
        try:
            peer.wait(timeout=10)
        except subprocess.TimeoutExpired:
            peer.kill()
            peer.wait()


def wait_for_line(process, timeout):
    """Return the next stdout line of process, or '' when none comes within timeout seconds."""
    ready, _, _ = select.select([process.stdout], [], [], timeout)
    return process.stdout.readline().strip() if ready else ''


def decode_address(hex_address):
    """Decode a /proc/net/{udp,tcp}[6] address: 32-bit words in host byte order."""
    raw = bytes.fromhex(hex_address)
    words = [raw[i:i + 4] for i in range(0, len(raw), 4)]
    if sys.byteorder == 'little':
        words = [word[::-1] for word in words]
    family = socket.AF_INET if len(raw) == 4 else socket.AF_INET6
    return socket.inet_ntop(family, b''.join(words))


def inet_sockets(pid):
    """List (table, local address, port) for every TCP/UDP socket that process pid holds."""
    inodes = set()
    for fd in pathlib.Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed while we looked
            continue
        if target.startswith('socket:['):
            inodes.add(target[len('socket:['):-1])
    found = []
    for table in ('udp', 'udp6', 'tcp', 'tcp6'):
        for line in pathlib.Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]:
            fields = line.split()
            address, port = fields[1].split(':')
            if fields[9] in inodes:
                found.append((table, decode_address(address), int(port, 16)))
    return found


def test_decode_address_reads_proc_net_format():
    """Decode the kernel's notation for 127.0.0.1, 0.0.0.0 and ::1 (host byte order words)."""
    loopback = socket.inet_aton('127.0.0.1')
    as_proc = loopback[::-1] if sys.byteorder == 'little' else loopback
    assert decode_address(as_proc.hex().upper()) == '127.0.0.1'
    assert decode_address('00000000') == '0.0.0.0'
    ipv6_loopback = '00000000000000000000000001000000' if sys.byteorder == 'little' else (
        '00000000000000000000000000000001')
    assert decode_address(ipv6_loopback) == '::1'


def test_two_processes_exchange_a_message_on_loopback_only(tmp_path):
    """Talker and listener meet and talk; every socket either holds is bound to 127.0.0.1."""
    env = peer_environment(tmp_path)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(environment.loopback_profile_path())
    topic, token = f'loopback_check_{os.getpid()}', uuid.uuid4().hex
    listener = start_peer('listener', topic, token, env, tmp_path)
    talker = start_peer('talker', topic, token, env, tmp_path)
    try:
        heard = wait_for_line(listener, timeout=30)
        sockets = {role: inet_sockets(peer.pid)
                   for role, peer in (('listener', listener), ('talker', talker))}
    finally:
        stop_peers([listener, talker])
    logs = {role: (tmp_path / f'{role}.stderr').read_text() for role in ('listener', 'talker')}
    assert heard == 'heard', f'no message within 30 s on domain {env["ROS_DOMAIN_ID"]}: {logs}'
    for role, held in sockets.items():
        assert any(table == 'udp' for table, _, _ in held), f'{role} holds no UDP socket'
        exposed = [entry for entry in held if entry[1] != '127.0.0.1']
        assert not exposed, f'{role} has sockets bound beyond loopback: {exposed}'


def test_without_the_profile_fast_dds_binds_beyond_loopback(tmp_path):
    """Control: Fast DDS's default transports bind 0.0.0.0, and the inspection sees it."""
    env = peer_environment(tmp_path, with_profile=False)
    peer = start_peer('listener', f'control_{os.getpid()}', 'unused', env, tmp_path)
    try:
        deadline = time.monotonic() + 20
        held = []
        while time.monotonic() < deadline and not any(a != '127.0.0.1' for _, a, _ in held):
            time.sleep(0.2)
            held = inet_sockets(peer.pid)
    finally:
        stop_peers([peer])
    assert any(address == '0.0.0.0' for _, address, _ in held), held


def test_configure_sets_both_profile_variables_rmw_and_domain():
    """Point FASTRTPS_ (Fast DDS 2.x) and FASTDDS_ (3.x) at the shipped profile."""
    env = {}
    in_force = environment.configure_ros_environment(domain_id=42, environ=env)
    profile = str(environment.loopback_profile_path())
    assert env == in_force == {
        'FASTRTPS_DEFAULT_PROFILES_FILE': profile, 'FASTDDS_DEFAULT_PROFILES_FILE': profile,
        'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp', 'ROS_DOMAIN_ID': '42'}
    assert 'udpv4' in pathlib.Path(profile).read_text().lower()


def test_configure_keeps_the_users_choices(tmp_path):
    """A user's profile (under either name) wins for both names; RMW and domain stay."""
    own = tmp_path / 'own_profile.xml'
    own.write_text('<dds/>')
    env = {'FASTDDS_DEFAULT_PROFILES_FILE': str(own), 'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp',
           'ROS_DOMAIN_ID': '7'}
    environment.configure_ros_environment(environ=env)
    assert env == {'FASTDDS_DEFAULT_PROFILES_FILE': str(own),
                   'FASTRTPS_DEFAULT_PROFILES_FILE': str(own),
                   'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp', 'ROS_DOMAIN_ID': '7'}


def test_configure_rejects_a_missing_profile_and_bad_domains(tmp_path):
    """Refuse a profile variable naming no file, and domain ids outside 0..101."""
    missing = tmp_path / 'nowhere.xml'
    with pytest.raises(GestureError, match='does not exist'):
        environment.configure_ros_environment(
            environ={'FASTRTPS_DEFAULT_PROFILES_FILE': str(missing)})
    for bad in (-1, 102, 1.5, '3', True):
        with pytest.raises(GestureError, match='domain id'):
            environment.configure_ros_environment(domain_id=bad, environ={})


def test_free_domain_id_skips_a_domain_in_use():
    """A domain whose first discovery port is taken on 127.0.0.1 counts as in use."""
    domain = environment.free_domain_id()
    assert 1 <= domain <= 100 and not environment.domain_in_use(domain)
    port = (environment.PORT_BASE + environment.DOMAIN_GAIN * domain
            + environment.METATRAFFIC_UNICAST_OFFSET)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(('127.0.0.1', port))
        assert environment.domain_in_use(domain)

        class OnlyThatDomainFirst:
            def shuffle(self, candidates):
                candidates.remove(domain)
                candidates.insert(0, domain)

        assert environment.free_domain_id(rng=OnlyThatDomainFirst()) != domain
