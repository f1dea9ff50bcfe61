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

"""The emulated bus as a process: servos of IDs or a joint map, CLI options, a child process."""

import argparse
import os
import select
import subprocess
import sys

from gesture_node import share
from gesture_node.drivers.emulators import protocol2 as p2
from gesture_node.drivers.emulators.dynamixel_tables import MODELS
from gesture_node.errors import GestureError
from gesture_node.robot.joint_map import load_joint_map


def bus_servos(ids, model):
    """
    Return the (id, model name) pairs of a bus, checked: `ids` all of `model`, or per-ID models.

    `model` is one model name (then `ids` defaults to 1..13), or {id: model} / (id, model)
    pairs (then `ids`, when given, must list the same IDs).
    """
    if isinstance(model, str):
        servos = [(i, model) for i in (range(1, 14) if ids is None else ids)]
    else:
        try:
            pairs = model.items() if hasattr(model, 'items') else model
            servos = [(i, name) for i, name in pairs]
        except (TypeError, ValueError):
            raise GestureError('per-servo models must be {id: model} or (id, model) pairs') \
                from None
        if ids is not None and sorted(ids) != sorted(i for i, _ in servos):
            raise GestureError(f'servo IDs {format_ids(ids)} do not match the IDs that have a '
                               f'model ({format_ids(i for i, _ in servos)})')
    numbers = [i for i, _ in servos]
    if not servos or len(set(numbers)) != len(numbers) or not all(
            isinstance(i, int) and 0 <= i <= p2.MAX_ID for i in numbers):
        raise GestureError(f'servo IDs must be distinct and within 0..252, got {numbers}')
    for i, name in servos:
        if name not in MODELS:
            raise GestureError(f'unknown Dynamixel model {name!r} for ID {i} (emulated: '
                               f'{", ".join(MODELS)})')
    return sorted(servos)


def servos_of_joint_map(joint_map):
    """Return the (id, model) pairs of a joint map's Dynamixel joints (YAML path or robot name)."""
    loaded = load_joint_map(joint_map)
    servos = [(s.dynamixel.servo_id, s.dynamixel.model) for s in loaded.joints.values()
              if s.dynamixel is not None]
    if not servos:
        raise GestureError(f'{loaded.path}: no joint has a dynamixel binding')
    return bus_servos(None, servos)


def format_ids(ids):
    """Write IDs in the form parse_ids reads, with ranges: [1, 2, 3, 5] -> '1-3,5'."""
    runs = []
    for i in sorted(ids):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ','.join(str(a) if a == b else f'{a}-{b}' for a, b in runs)


def parse_ids(text):
    """Parse an ID list such as '1-13' or '1,2,5-7' into a sorted list of ints."""
    ids = set()
    try:
        for part in text.split(','):
            first, _, last = part.strip().partition('-')
            ids.update(range(int(first), int(last or first) + 1))
    except ValueError:
        raise GestureError(f'bad servo ID list {text!r}: use a form like 1-13 or 1,2,5-7')
    if not ids or min(ids) < 0 or max(ids) > p2.MAX_ID:
        raise GestureError(f'bad servo ID list {text!r}: IDs are 0..252')
    return sorted(ids)


class _JointMapServos(argparse.Action):
    """``--joint-map MAP``: shorthand for the IDs and per-ID models of that map's servos."""

    def __call__(self, parser, namespace, values, option_string=None):
        if namespace.ids != parser.get_default('ids'):
            raise argparse.ArgumentError(self, 'give either --ids or --joint-map')
        try:
            servos = servos_of_joint_map(values)
        except GestureError as e:
            raise argparse.ArgumentError(self, str(e)) from None
        namespace.joint_map = values
        namespace.ids = format_ids(i for i, _ in servos)
        namespace.model = dict(servos)


def add_emulator_arguments(parser):
    """Add the options of `gesture emulate dynamixel` to an argparse parser."""
    parser.add_argument('--ids', default='1-13', help='servo IDs, e.g. 1-13 or 1,2,5-7')
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--model', default='XM430-W350', choices=sorted(MODELS),
                       help='servo model of every ID (default XM430-W350)')
    which.add_argument('--joint-map', action=_JointMapServos, metavar='MAP',
                       help='the bus of a joint map (bundled robot name such as social_robot, '
                            'or a YAML path): the IDs and models of its servos, instead of '
                            '--ids and --model')
    parser.add_argument('--baud', type=int, default=1_000_000,
                        help='baud rate the servos are set to (default 1000000)')
    parser.add_argument('--link', default=None,
                        help='path of the port symlink (default /tmp/gesture_dxl_...)')
    return parser


class EmulatorProcess:
    """
    The emulator in a child process (as `gesture emulate dynamixel` runs it).

    A separate process keeps the emulator's threads off the driver's interpreter lock, which is
    what timing measurements need. `port` is the path to open; close() stops the child.
    """

    def __init__(self, ids='1-13', model='XM430-W350', baud_rate=1_000_000, timeout_s=20.0,
                 joint_map=None):
        """Start the child and wait until it prints its port path; `joint_map`: its bus."""
        env = dict(os.environ)
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(share.PACKAGE_PARENT),
                                                          env.get('PYTHONPATH')]))
        code = ('import sys; from gesture_node.drivers.emulate import main; '
                "sys.exit(main(['dynamixel', *sys.argv[1:]]))")
        servos = ['--joint-map', str(joint_map)] if joint_map is not None else [
            '--ids', str(ids), '--model', model]
        self.process = subprocess.Popen(
            [sys.executable, '-c', code, *servos, '--baud', str(baud_rate)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
        ready, _, _ = select.select([self.process.stdout], [], [], timeout_s)
        line = self.process.stdout.readline().strip() if ready else ''
        if not line:
            self.process.kill()
            err = self.process.stderr.read().strip().splitlines()
            raise GestureError('the Dynamixel emulator process did not start: '
                               + (err[-1] if err else 'no output'))
        self.port = line

    def __enter__(self):
        """Return self."""
        return self

    def __exit__(self, *exc):
        """Stop the child."""
        self.close()

    def close(self):
        """Stop the child with Ctrl-C (SIGINT), as a user would."""
        if self.process.poll() is None:
            self.process.send_signal(2)
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process.stdout.close()
        self.process.stderr.close()
