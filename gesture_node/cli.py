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
The ``gesture`` command: one subcommand per job, each a thin layer over a core module.

Every subcommand lives in the module named in :data:`COMMANDS`, which owns its options
(``add_arguments(parser)``) and its work (``main(args)``). Only the module of the command being
run is imported, so ``gesture --help`` is instant and a missing optional extra (torch, for
training) affects only the commands that need it. Errors for bad input are one line on stderr
(``gesture: error: ...``) and exit status 1; an interrupted command exits 130.
"""

import argparse
import importlib
import importlib.util
import sys

from gesture_node import __version__
from gesture_node.errors import GestureError

# name -> (module, one-line help[, options function, main function]), or
# name -> {sub-name: (module, help)} for command groups.
COMMANDS = {
    'generate': ('gesture_node.stream.generate', 'speech audio -> gesture sequence (.npz)'),
    'render': ('gesture_node.render.video',
               'gesture sequence -> video of the character (and robot)'),
    'demo': ('gesture_node.demo', 'speak a sentence, generate gestures, render out/demo.mp4'),
    'run': ('gesture_node.ros.run', 'run a ROS 2 graph config in one process'),
    'annotate': ('gesture_node.data.annotate', 'videos of a person talking -> training clips'),
    'synth-corpus': ('gesture_node.data.synth.corpus', 'make the synthetic TTS + motion corpus'),
    'train': ('gesture_node.train.cli', 'train a model on a clip folder'),
    'export': ('gesture_node.train.cli', 'export a training run to NAME.onnx + NAME.json',
               'add_export_arguments', 'export_main'),
    'make-live': ('gesture_node.evaluate.live_emphasis',
                  'offline model -> windowed live model for microphones (no training)'),
    'boost-head': ('gesture_node.evaluate.head_boost_fit',
                   "model -> a copy whose head spreads as far as the teacher's (no training)"),
    'evaluate': ('gesture_node.evaluate.evaluation', 'metrics table of a model on held-out clips'),
    'bench': ('gesture_node.bench.cli', 'speed and memory benchmarks (JSON)'),
    'dataset': {
        'info': ('gesture_node.data.dataset', 'minutes, clips, subjects and coverage of a folder'),
    },
    'robot': {
        'init': ('gesture_node.robot.robot_init',
                 'URDF -> a joint map that drives it by kinematics'),
        'check': ('gesture_node.robot.robot_check',
                  'how well a joint map follows a person: direction errors, limit clipping'),
    },
    'import': {
        'beat2': ('gesture_node.data.importers.beat2', 'BEAT2 SMPL-X take -> training clips'),
    },
    'emulate': ('gesture_node.drivers.emulate',
                'servo buses without hardware: emulate dynamixel|maestro'),
}


# Real examples at the end of each command's --help (a command's own epilog, if it sets one,
# takes their place).
EXAMPLES = {
    'gesture': ['gesture demo -o out', 'gesture generate speech.wav -o speech.npz && '
                'gesture render speech.npz -o speech.mp4 --robot social_robot'],
    'generate': ['gesture generate speech.wav -o speech.npz',
                 'gesture generate speech.wav -o live.npz --streaming --lookahead-ms 300'],
    'render': ['gesture render speech.npz -o speech.mp4 --robot social_robot',
               'gesture render speech.npz -o still.png --time 2.5 --joint-map my_robot.yaml'],
    'demo': ['gesture demo -o out'],
    'run': ['gesture run sim --say "Hello there"',
            'gesture run sim --mic --robot config/robots/pepper.yaml'],
    'annotate': ['gesture annotate talk*.mp4 -o data/me --face-model '
                 'face_landmarker_v2_with_blendshapes.task'],
    'synth-corpus': ['gesture synth-corpus -o corpus --minutes 100 --jobs 2'],
    'train': ['gesture train data/me -o runs/me --init-model models/default.onnx'],
    'export': ['gesture export runs/me -o models/me.onnx'],
    'make-live': ['gesture make-live models/me.onnx -o models/me_live.onnx '
                  '--match-speed val_speech/'],
    'boost-head': ['gesture boost-head models/me.onnx -o models/me.onnx --match-clips data/me_val',
                   'gesture boost-head models/default.onnx -o models/mine.onnx '
                   '--match-teacher val_speech/'],
    'evaluate': ['gesture evaluate models/default.onnx data/me'],
    'bench': ['gesture bench --json out/bench.json', 'gesture bench --curve --plot'],
    'dataset info': ['gesture dataset info data/me'],
    'import beat2': ['gesture import beat2 take.npz --wav take.wav -o data/beat2'],
    'emulate': ['gesture emulate dynamixel --joint-map social_robot',
                'gesture emulate maestro --usb'],
}


def _examples(command):
    lines = EXAMPLES.get(command, [])
    return ('examples:\n' + '\n'.join(f'  {line}' for line in lines)) if lines else None


def _load(module_name, command):
    try:
        return importlib.import_module(module_name)
    except ImportError as e:
        missing = str(getattr(e, 'name', None) or e).split('.')[0]
        extra = {'torch': 'pip install -r requirements-train.txt (or -e .[train])',
                 'mediapipe': 'pip install --no-deps -r requirements-video.txt'}.get(missing)
        if extra is None:
            raise
        raise GestureError(f'`gesture {command}` needs the optional {missing} package: '
                           f'{extra}') from None


def _available(module_name):
    """Tell whether a command's module is part of this installation."""
    try:
        return importlib.util.find_spec(module_name) is not None
    except ImportError:
        return False


def _wanted(argv, names):
    """Return the first token of argv that names one of ``names`` (the command to be run)."""
    for token in argv:
        if not token.startswith('-'):
            return token if token in names else None
    return None


def build_parser(argv=()):
    """Build the parser; only the command named in ``argv`` gets its options (its import)."""
    parser = argparse.ArgumentParser(
        prog='gesture', description='Co-speech gestures for robots and avatars '
                                    '(Habibie et al., IVA 2021) on ROS 2.',
        epilog=_examples('gesture'), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--version', action='version', version=f'gesture_node {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    chosen = _wanted(argv, COMMANDS)
    for name, entry in COMMANDS.items():
        if isinstance(entry, dict):
            entry = {key: spec for key, spec in entry.items() if _available(spec[0])}
            if not entry:
                continue
            group = sub.add_parser(name, help=f'{name} {"|".join(entry)}')
            group_sub = group.add_subparsers(dest='subcommand', metavar='SUBCOMMAND')
            group_sub.required = True
            rest = list(argv)[list(argv).index(name) + 1:] if name == chosen else []
            chosen_sub = _wanted(rest, entry)
            for sub_name, spec in entry.items():
                p = group_sub.add_parser(sub_name, help=spec[1], description=spec[1])
                if sub_name == chosen_sub:
                    _attach(p, spec, f'{name} {sub_name}')
            continue
        if not _available(entry[0]):
            continue
        p = sub.add_parser(name, help=entry[1], description=entry[1])
        if name == chosen:
            _attach(p, entry, name)
    return parser


def _attach(parser, spec, command):
    module_name, _, add_name, main_name = (tuple(spec) + ('add_arguments', 'main'))[:4]
    module = _load(module_name, command)
    getattr(module, add_name)(parser)
    if parser.epilog is None and _examples(command):
        parser.epilog = _examples(command)
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.set_defaults(run_command=getattr(module, main_name))


def main(argv=None):
    """Entry point of the ``gesture`` console script; return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if _wanted(argv, COMMANDS) == 'run':
        # gesture run hosts the nodes: the same one-BLAS-thread rule as the node executables.
        from gesture_node.blas_threads import limit_blas_threads
        limit_blas_threads()
    try:
        parser = build_parser(argv)
        args = parser.parse_args(argv)
        status = args.run_command(args)
    except GestureError as e:
        print(f'gesture: error: {e}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('gesture: interrupted', file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == '__main__':
    sys.exit(main())
