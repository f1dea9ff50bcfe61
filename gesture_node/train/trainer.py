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
The training loop of ``gesture train`` (needs torch): the paper's objective, resumable.

The objective is the paper's (Habibie et al. 2021)::

    L = 0.37 L2(face) + 600 L1(body) + 840 L1(hands) + 5 L_adv

each regression term a mean over the valid entries, weighted by the per-frame confidence masks
of the dataset (a lost hand weighs 0). The weights live in the config (``loss``). The network
works in normalised units, but with ``loss.units: physical`` (the default) the errors are
measured in the data's own units (metres, radians, blendshape weights), where the paper's
weights were tuned: (prediction - target) x std. ``units: normalised`` takes the errors in
standard deviations instead (the weights then need retuning: every dimension counts alike).

L_adv is the standard GAN loss with BCE on logits: the discriminator minimises
BCE(D(real), 1) + BCE(D(fake), 0), the generator the non-saturating BCE(D(fake), 1). Real and
fake windows pair the same MFCC with target or predicted body and hands (normalised units);
entries of a real window that the masks mark as lost are filled with the generator's own
(detached) output, so tracking gaps are neither realistic nor a tell.

Adam, lr 5e-4, betas (0.5, 0.999) (the usual GAN setting, DCGAN: the paper gives the learning
rate only) for generator and discriminator alike and for every method, so that the baselines
differ from the paper only in what they name. Batch 25 windows of 64 frames.

The run folder RUN holds ``config.yaml`` (the resolved config), ``stats.json`` (normalisation,
train split only), ``split.json`` (the clip segments of train / val / test), ``log.csv``
(TensorBoard events in ``tensorboard/`` when the tensorboard package is installed) and
``checkpoints/last.pt`` and ``checkpoints/best.pt`` (lowest validation loss). Checkpoints are
written atomically every ``checkpoint_every`` iterations, at the end and on SIGINT / SIGTERM;
``--resume`` continues exactly: the data order is a function of (seed, iteration), and the
models, optimisers, RNG states and iteration are restored (bit-for-bit on CPU).

log.csv columns: iteration, wall_time (s of training), split (train | val), total, face, body,
hands, adversarial, discriminator, speed (``loss.speed`` > 0 only). A val row's total is the
weighted regression loss (no adversarial term) over the whole validation split; it chooses
``best.pt``.
"""

import json
import math
import os
import sys
import time

import numpy as np
import torch
import tqdm
import yaml

from gesture_node.data import dataset as dataset_mod
from gesture_node.errors import GestureError
from gesture_node.model import baselines
from gesture_node.model import unet as model_mod
from gesture_node.train import distributed as distributed_mod
from gesture_node.train.batches import batch_indices
from gesture_node.train.batches import PARTS
from gesture_node.train.batches import prepare_data
from gesture_node.train.batches import stats_from_json
from gesture_node.train.batches import stats_to_json
from gesture_node.train.batches import to_tensors
from gesture_node.train.checkpoints import atomic_write_text
from gesture_node.train.checkpoints import CHECKPOINT_FORMAT
from gesture_node.train.checkpoints import CHECKPOINT_VERSION
from gesture_node.train.checkpoints import load_checkpoint
from gesture_node.train.checkpoints import load_state
from gesture_node.train.checkpoints import rng_state
from gesture_node.train.checkpoints import save_checkpoint
from gesture_node.train.checkpoints import set_rng_state
from gesture_node.train.config import check_config
from gesture_node.train.config import load_config
from gesture_node.train.config import lstm_config
from gesture_node.train.config import merge_config
from gesture_node.train.config import model_config
from gesture_node.train.config import saved_config
from gesture_node.train.finetune import init_conditioning
from gesture_node.train.finetune import init_from
from gesture_node.train.finetune import moves_channel_mean
from gesture_node.train.finetune import reads_prosody
from gesture_node.train.progress import RunLog
from gesture_node.train.progress import SHORT_NAMES
from gesture_node.train.progress import StopOnSignal
from gesture_node.train.steps import LOCAL
from gesture_node.train.steps import loss_scales
from gesture_node.train.steps import train_step
from gesture_node.train.steps import validate


FLOAT64_VARIABLE = 'GESTURE_TRAIN_FLOAT64'   # '1': train in float64 (the equivalence tests)


# -- the training loop ------------------------------------------------------------------------

def resolve_device(name):
    """torch.device for 'cpu' or 'cuda'; GestureError when CUDA is asked for but absent."""
    if name not in ('cpu', 'cuda'):
        raise GestureError(f'--device must be cpu or cuda, not {name!r}')
    if name == 'cuda' and not torch.cuda.is_available():
        raise GestureError(f'--device cuda: CUDA is not available (torch {torch.__version__}, '
                           f'{torch.cuda.device_count()} GPUs visible); use --device cpu')
    return torch.device(name)


def train(data, run_dir, config=None, resume=False, init_model=None, device='cpu', seed=None,
          iterations=None, progress=None, threads=None, val=None, test=None, val_data=None,
          distributed=False):
    """
    Train (or with ``resume`` continue) the run in ``run_dir`` on the dataset folders ``data``.

    ``config``: a YAML path or None (DEFAULTS); ``seed``, ``iterations`` and the split
    fractions ``val`` / ``test`` override it; ``val_data``: validation folder(s).
    ``threads``: torch CPU threads (None: torch's default). ``progress``: None shows the bar
    on a terminal only, True always, False never. ``distributed``: this process is one rank
    of a run under torchrun (:mod:`.distributed`: the same run, its global batch split over
    the ranks; rank 0 writes the files).
    Returns a dict: iteration, interrupted (a signal stopped it), losses (last train
    iteration), val (last validation), best_val, wall_time, checkpoint (path of last.pt).
    """
    device = resolve_device(device)
    if not distributed:
        return _train(data, run_dir, config, resume, init_model, device, seed, iterations,
                      progress, threads, val, test, val_data)
    context = distributed_mod.Context(device.type)
    try:
        return _train(data, run_dir, config, resume, init_model, context.device, seed,
                      iterations, progress, threads, val, test, val_data, context)
    except GestureError:
        if not context.is_main:
            raise SystemExit(1) from None   # rank 0 says why, in one line
        raise
    finally:
        context.close()


def _train(data, run_dir, config, resume, init_model, device, seed, iterations, progress,
           threads, val, test, val_data, context=None):
    """Run :func:`train` in this process (one rank of ``context``, or alone)."""
    data = [data] if isinstance(data, (str, os.PathLike)) else [os.fspath(d) for d in data]
    run_dir = os.fspath(run_dir)
    main = context is None or context.is_main
    world = context.world if context is not None else 1
    dtype = torch.float64 if os.environ.get(FLOAT64_VARIABLE) == '1' else None
    if threads is not None:
        if int(threads) < 1:
            raise GestureError(f'--threads must be >= 1, not {threads}')
        torch.set_num_threads(int(threads))
    ckpt_dir = os.path.join(run_dir, 'checkpoints')
    last_path, best_path = os.path.join(ckpt_dir, 'last.pt'), os.path.join(ckpt_dir, 'best.pt')
    state = None
    if resume:
        if config is not None or init_model is not None or seed is not None:
            raise GestureError('--resume continues RUN with its own config.yaml and seed: '
                               'drop --config / --init-model / --seed')
        state = load_checkpoint(last_path, device)
        distributed_mod.check_world(state, world, last_path)
        cfg = merge_config(saved_config(state['config'], last_path),
                           {'iterations': iterations} if iterations else {}, last_path)
        check_config(cfg, last_path)
    else:
        if os.path.isfile(last_path):
            raise GestureError(f'{run_dir} already holds a training run: pass --resume to '
                               f'continue it, or choose another -o')
        cfg = load_config(config, seed=seed, iterations=iterations)
        if init_model is not None and reads_prosody(init_model):
            # a model that reads the prosody channels keeps them (it cannot be narrowed); made
            # live, it reads the live ones (audio.live_prosody)
            cfg = merge_config(cfg, {'model': {'prosody': True}}, 'the init model')
        if init_model is not None and moves_channel_mean(init_model):
            # so does one trained on channel-moved rows: dropping it would change what it hears
            cfg = merge_config(cfg, {'model': {'channel_mean': True}}, 'the init model')
        if init_model is not None and not (cfg['model']['styles'] or cfg['model']['energy']):
            styles, energy = init_conditioning(init_model)      # a conditioned model stays so
            if styles or energy:
                cfg = merge_config(cfg, {'model': {'styles': list(styles), 'energy': energy}},
                                   'the init model')
        split = {k: v for k, v in (('val', val), ('test', test)) if v is not None}
        if split:
            cfg = merge_config(cfg, {'data': split}, 'the command line')
            check_config(cfg, 'the command line')
    if resume and (val is not None or test is not None or val_data):
        raise GestureError('--resume continues RUN on its own split: drop --val / --test / '
                           '--val-data')
    val_folders = ([val_data] if isinstance(val_data, (str, os.PathLike))
                   else [os.fspath(v) for v in val_data or []])
    if resume:
        val_folders = state['data_info'].get('val_folders', [])
    train_data, val_data, data_info, split_json = prepare_data(data, cfg, val_folders)
    init_states = (None, None)
    if state is not None:
        stats = stats_from_json(state['stats'])
        if state['data_info']['train_windows'] != data_info['train_windows']:
            raise GestureError(
                f'{" ".join(data)} gives {data_info["train_windows"]} training windows, the '
                f'run was started on {state["data_info"]["train_windows"]}: resuming needs the '
                f'same data')
        data_info = state['data_info']
    elif init_model is not None:
        gen_state, disc_state, stats, cfg = init_from(init_model, cfg, device, train_data,
                                                      config or 'config')
        init_states = (gen_state, disc_state)
    else:
        stats = dataset_mod.compute_stats(train_data)
    for part in ('mfcc',) + PARTS:
        for key in ('mean', 'std'):
            if not np.all(np.isfinite(stats[part][key])):
                raise GestureError(f'normalisation statistics of {part} are not finite: the '
                                   f'training data hold NaN or inf values')

    torch.manual_seed(cfg['seed'])
    generator, discriminator = baselines.build_models(cfg['method'], model_config(cfg),
                                                      lstm_config(cfg))
    generator.to(device, dtype).train()
    if discriminator is not None:
        discriminator.to(device, dtype).train()
    start, wall_time, best_val, val_losses, losses = 0, 0.0, math.inf, None, {}
    if state is not None:
        load_state(generator, state['generator'], 'generator', last_path)
        if discriminator is not None:
            load_state(discriminator, state['discriminator'], 'discriminator', last_path)
        start, wall_time, best_val = state['iteration'], state['wall_time'], state['best_val']
        val_losses, losses = state.get('val'), state.get('losses', {})
    else:
        if init_states[0] is not None:
            load_state(generator, init_states[0], 'generator', init_model)
        if init_states[1] is not None and discriminator is not None:
            load_state(discriminator, init_states[1], 'discriminator', init_model)
    # generator / discriminator: what trains (in DDP when distributed); gen_module /
    # disc_module: the models themselves (checkpoints, validation)
    gen_module, disc_module = generator, discriminator
    means = LOCAL
    if context is not None:
        generator = distributed_mod.wrap(generator, context)
        gen_module = generator.module
        if discriminator is not None:
            discriminator = distributed_mod.wrap(discriminator, context)
            disc_module = discriminator.module
        means = distributed_mod.GlobalMeans(context, cfg['optimizer']['batch_size'])
        data_info = dict(data_info, distributed={'processes': world,
                                                 'backend': context.backend})
    opt = cfg['optimizer']
    betas = tuple(opt['betas'])
    opt_g = torch.optim.Adam(gen_module.parameters(), lr=opt['lr'], betas=betas)
    opt_d = None
    if disc_module is not None:
        opt_d = torch.optim.Adam(disc_module.parameters(), lr=opt['lr'], betas=betas)
    if state is not None:
        load_state(opt_g, state['opt_g'], 'generator optimiser', last_path)
        if opt_d is not None:
            load_state(opt_d, state['opt_d'], 'discriminator optimiser', last_path)
        set_rng_state(state['rng'], device)
    elif main:
        os.makedirs(ckpt_dir, exist_ok=True)
        atomic_write_text(os.path.join(run_dir, 'stats.json'),
                          json.dumps(stats_to_json(stats)) + '\n')
        atomic_write_text(os.path.join(run_dir, 'split.json'), json.dumps(split_json) + '\n')
    if state is None:
        data_info['init_model'] = os.path.abspath(init_model) if init_model else None
    if main:
        atomic_write_text(os.path.join(run_dir, 'config.yaml'),
                          yaml.safe_dump(cfg, sort_keys=False))

    total_iterations = cfg['iterations']
    weights = cfg['loss']
    scales = loss_scales(stats, weights['units'], device, dtype)
    batch_size = opt['batch_size']
    sampler = None
    if context is not None:
        sampler = distributed_mod.WindowSampler(len(train_data), batch_size, cfg['seed'],
                                                world, context.rank)

    def checkpoint(path, iteration):
        if not main:
            return
        save_checkpoint(path, {
            'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION,
            'iteration': iteration, 'config': cfg, 'stats': stats_to_json(stats),
            'data_info': data_info, 'wall_time': wall_time, 'best_val': best_val,
            'losses': losses, 'val': val_losses, 'rng': rng_state(device),
            'world_size': world,
            'generator': gen_module.state_dict(), 'opt_g': opt_g.state_dict(),
            'discriminator': disc_module.state_dict() if disc_module is not None else None,
            'opt_d': opt_d.state_dict() if opt_d is not None else None,
        })

    if start >= total_iterations:
        if main:
            print(f'{run_dir}: already trained {start} iterations; pass --iterations N '
                  f'(> {start}) to train further', file=sys.stderr)
        return {'iteration': start, 'interrupted': False, 'losses': losses, 'val': val_losses,
                'best_val': best_val, 'wall_time': wall_time, 'checkpoint': last_path}
    if main:
        where = (f'{world} processes ({context.backend}), the {batch_size} windows of each '
                 'batch dealt out among them' if context else device)
        print(f'training {cfg["method"]} on {where}: {data_info["train_windows"]} train '
              f'windows ({data_info["train_minutes"]:.1f} min), {data_info["val_windows"]} val '
              f'windows, {model_mod.count_parameters(gen_module)} generator parameters; '
              f'iterations {start} -> {total_iterations}; run folder {run_dir}',
              file=sys.stderr)
    log = RunLog(run_dir, start) if main else None
    bar = tqdm.tqdm(total=total_iterations, initial=start, dynamic_ncols=True, file=sys.stderr,
                    disable=(None if progress is None else not progress) if main else True)
    iteration, interrupted = start, False
    t_last = time.perf_counter()
    try:
        with StopOnSignal() as stop:
            while iteration < total_iterations:
                if sampler is not None:
                    indices = sampler.batch(iteration)
                else:
                    indices = batch_indices(len(train_data), batch_size, cfg['seed'],
                                            iteration)
                batch = to_tensors(train_data.batch(indices, stats), device, dtype)
                losses = train_step(generator, discriminator, opt_g, opt_d, batch, scales,
                                    weights, means)
                stop_now = stop.signal is not None
                if context is not None:      # the global batch's losses; stop all together
                    losses = context.mean(dict(losses, _stop=float(stop_now)))
                    stop_now = losses.pop('_stop') > 0
                iteration += 1
                now = time.perf_counter()
                wall_time += now - t_last
                t_last = now
                if not math.isfinite(losses['total']):
                    raise GestureError(f'training diverged: the loss is {losses["total"]} at '
                                       f'iteration {iteration} (last checkpoint {last_path}); '
                                       f'try a lower optimizer.lr')
                if main and (iteration % cfg['log_every'] == 0
                             or iteration == total_iterations):
                    log.write(iteration, wall_time, 'train', losses)
                if main and val_data is not None and (iteration % cfg['validate_every'] == 0
                                                      or iteration == total_iterations):
                    val_losses = validate(gen_module, val_data, stats, scales, weights, device,
                                          batch_size, dtype)
                    log.write(iteration, wall_time, 'val', val_losses)
                    if val_losses['total'] < best_val:
                        best_val = val_losses['total']
                        checkpoint(best_path, iteration)
                bar.update(1)
                if iteration % cfg['log_every'] == 0:
                    shown = {SHORT_NAMES.get(k, k): f'{v:.3g}' for k, v in losses.items()}
                    if val_losses:
                        shown['val'] = f'{val_losses["total"]:.3g}'
                    bar.set_postfix(shown, refresh=False)
                if stop_now:
                    interrupted = True
                    break
                if iteration % cfg['checkpoint_every'] == 0 or iteration == total_iterations:
                    checkpoint(last_path, iteration)
            if interrupted:
                checkpoint(last_path, iteration)
    finally:
        bar.close()
        if log is not None:
            log.close()
    if context is not None:
        context.barrier()                    # rank 0 has written its last checkpoint
    if interrupted and main:
        print(f'interrupted at iteration {iteration}: checkpoint {last_path}; continue with '
              f'gesture train {" ".join(data)} -o {run_dir} --resume', file=sys.stderr)
    return {'iteration': iteration, 'interrupted': interrupted, 'losses': losses,
            'val': val_losses, 'best_val': best_val, 'wall_time': wall_time,
            'checkpoint': last_path}
