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

"""``gesture train DATA -o RUN`` and ``gesture export RUN -o MODEL.onnx`` (needs torch)."""

import os
import sys

from gesture_node.errors import GestureError
from gesture_node.model import baselines
from gesture_node.model import card as card_mod
from gesture_node.model import export
from gesture_node.train.batches import normalizers
from gesture_node.train.batches import stats_from_json
from gesture_node.train.checkpoints import load_checkpoint
from gesture_node.train.checkpoints import load_state
from gesture_node.train.config import lstm_config
from gesture_node.train.config import model_config
from gesture_node.train.config import saved_config
from gesture_node.train.trainer import train


# -- export -----------------------------------------------------------------------------------

def export_run(run_dir, path, checkpoint='best', name=None, smoothing_sigma=None,
               smoothing_note=None):
    """
    Export RUN's best (or last) checkpoint to ``path`` (NAME.onnx + NAME.json); return card.

    ``smoothing_sigma``: the σ (frames) the card records for the model's motion (None: 1.5),
    with ``smoothing_note`` saying how it was chosen.
    """
    run_dir = os.fspath(run_dir)
    if checkpoint not in ('best', 'last'):
        raise GestureError(f'--checkpoint must be best or last, not {checkpoint!r}')
    if not os.path.isdir(run_dir):
        raise GestureError(f'{run_dir}: no such run folder')
    ckpt = os.path.join(run_dir, 'checkpoints', f'{checkpoint}.pt')
    if checkpoint == 'best' and not os.path.isfile(ckpt):
        last = os.path.join(run_dir, 'checkpoints', 'last.pt')
        if os.path.isfile(last):
            print(f'{run_dir}: no best.pt (no validation yet): exporting last.pt',
                  file=sys.stderr)
            ckpt, checkpoint = last, 'last'
    state = load_checkpoint(ckpt)
    cfg = saved_config(state['config'], ckpt)
    generator, _ = baselines.build_models(cfg['method'], model_config(cfg), lstm_config(cfg))
    load_state(generator, state['generator'], 'generator', ckpt)
    stats = stats_from_json(state['stats'])
    channel = model_config(cfg).channel() if cfg['method'] != 'lstm' else None
    input_norm, output_norm = normalizers(stats, channel)
    info = dict(state['data_info'])
    info.update({
        'method': cfg['method'], 'iterations': state['iteration'],
        'wall_time_s': round(state['wall_time'], 1), 'seed': cfg['seed'],
        'checkpoint': checkpoint, 'final_losses': state['losses'],
        'validation_losses': state['val'],
        'objective': dict(cfg['loss']),
        'optimizer': cfg['optimizer'], 'data_config': cfg['data'],
    })
    metrics = {}
    if state['val']:
        metrics['validation_loss'] = state['val']
    if cfg['method'] == 'lstm':
        return baselines.export_lstm(generator, path, input_norm, output_norm,
                                     receptive_field=cfg['data']['window'],
                                     training_info=info, metrics=metrics, name=name)
    smoothing = None
    if smoothing_sigma is not None:
        smoothing = {'sigma': float(smoothing_sigma)}
        if smoothing_note:
            smoothing['note'] = str(smoothing_note)
    return export.export_onnx(generator, model_config(cfg), path, input_norm, output_norm,
                              training_info=info, metrics=metrics, name=name,
                              smoothing=smoothing)


# -- command line -----------------------------------------------------------------------------

def add_arguments(parser):
    """Add the ``gesture train DATA -o RUN`` arguments to ``parser``."""
    parser.add_argument('data', nargs='+', help='dataset folder(s) of .npz training clips')
    parser.add_argument('-o', '--output', required=True,
                        help='run folder (config.yaml, stats.json, checkpoints/, log.csv)')
    parser.add_argument('--config', help='training config YAML (default: the built-in '
                                         'config/train/default.yaml values)')
    parser.add_argument('--resume', action='store_true',
                        help='continue the run in -o from checkpoints/last.pt, exactly')
    parser.add_argument('--init-model', metavar='M.onnx|RUN',
                        help='fine-tune: start from an exported model or a run folder')
    parser.add_argument('--device', choices=('cpu', 'cuda'), default='cpu',
                        help='where to train (default cpu)')
    parser.add_argument('--seed', type=int, help='random seed (overrides the config)')
    parser.add_argument('--iterations', type=int,
                        help='total iterations (overrides the config; with --resume, extends)')
    parser.add_argument('--threads', type=int,
                        help="torch CPU threads (default: torch's choice, one per core)")
    parser.add_argument('--val', type=float, metavar='FRACTION',
                        help='share of the frames held out for validation (default 0.1)')
    parser.add_argument('--test', type=float, metavar='FRACTION',
                        help='share of the frames held out for testing (default 0.1; 0: none)')
    parser.add_argument('--val-data', nargs='+', metavar='FOLDER',
                        help='validation clips from these folders instead of a share of DATA')
    parser.add_argument('--distributed', action='store_true',
                        help='one rank of a run under torchrun (torchrun --nproc-per-node N '
                             '--no-python gesture train ... --distributed): optimizer.'
                             'batch_size is the global batch, split over the ranks; gloo on '
                             'CPU, nccl on CUDA (docs/scale.md)')


def main(args):
    """Run ``gesture train`` with parsed ``args``; KeyboardInterrupt after a signal."""
    result = train(args.data, args.output, config=args.config, resume=args.resume,
                   init_model=args.init_model, device=args.device, seed=args.seed,
                   iterations=args.iterations, threads=args.threads, val=args.val,
                   test=args.test, val_data=args.val_data, distributed=args.distributed)
    if result['interrupted']:
        raise KeyboardInterrupt
    if args.distributed and os.environ.get('RANK', '0') != '0':
        return
    val = result['val']
    print(f'{args.output}: {result["iteration"]} iterations in {result["wall_time"]:.0f} s; '
          f'train loss {result["losses"].get("total", float("nan")):.4g}'
          + (f', val loss {val["total"]:.4g} (best {result["best_val"]:.4g})' if val else ''),
          file=sys.stderr)


def add_export_arguments(parser):
    """Add the ``gesture export RUN -o MODEL.onnx`` arguments to ``parser``."""
    parser.add_argument('run', help='training run folder (gesture train -o RUN)')
    parser.add_argument('-o', '--output', required=True,
                        help='model file NAME.onnx (its card NAME.json is written beside it)')
    parser.add_argument('--checkpoint', choices=('best', 'last'), default='best',
                        help='best validation loss (default) or the last checkpoint')
    parser.add_argument('--name', help='model name in the card (default: the file name)')
    parser.add_argument('--smoothing-sigma', type=float, metavar='FRAMES',
                        help='the Gaussian (sigma in frames, 0 = none) the card records for '
                             "the model's motion, the one it was chosen with; offline, "
                             'streaming and live runs use it (default 1.5)')
    parser.add_argument('--smoothing-note', metavar='TEXT',
                        help='how that sigma was chosen (stored in the card)')


def _init_had_head_boost(init_model):
    """Tell whether a run's --init-model is a model file whose card has a head boost."""
    if not init_model or not str(init_model).endswith('.onnx') or not os.path.isfile(init_model):
        return False
    try:
        return card_mod.card_head_boost(card_mod.load_model_files(init_model)[0]) is not None
    except GestureError:
        return False


def export_main(args):
    """Run ``gesture export`` with parsed ``args``."""
    if args.smoothing_sigma is not None and not 0.0 <= args.smoothing_sigma <= 10.0:
        raise GestureError(f'--smoothing-sigma must be 0 to 10 frames, not '
                           f'{args.smoothing_sigma:g}')
    card = export_run(args.run, args.output, checkpoint=args.checkpoint, name=args.name,
                      smoothing_sigma=args.smoothing_sigma, smoothing_note=args.smoothing_note)
    t = card['training']
    print(f'{args.output}: {t["method"]} model, {t["iterations"]} iterations '
          f'({t["checkpoint"]} checkpoint), card {card_mod.card_path(args.output)}',
          file=sys.stderr)
    if _init_had_head_boost(t.get('init_model')):
        print(f'{args.output}: its --init-model {t["init_model"]} has a head boost and this model '
              f'has none yet: gesture boost-head {args.output} -o {args.output} --match-clips '
              'VALIDATION_CLIPS (or --match-teacher SPEECH) gives it one', file=sys.stderr)
