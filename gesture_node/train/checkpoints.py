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

"""Training checkpoints: written atomically, read back with every state a resume needs."""

import os

import torch

from gesture_node.errors import GestureError


CHECKPOINT_FORMAT = 'gesture_node training checkpoint'
CHECKPOINT_VERSION = 1


# -- checkpoints ------------------------------------------------------------------------------

def atomic_write_text(path, text):
    tmp = f'{path}.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(text)
    os.replace(tmp, path)


def save_checkpoint(path, state):
    """torch.save ``state`` to ``path`` atomically (tmp file + os.replace)."""
    tmp = f'{path}.tmp'
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path, device='cpu'):
    """Read a training checkpoint; GestureError if it is missing, corrupt or not one."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise GestureError(f'{path}: no such checkpoint')
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # zip, pickle and storage errors all mean "unreadable"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise GestureError(f'{path}: corrupt or unreadable checkpoint ({first[:200]})') from None
    if not isinstance(state, dict) or state.get('format') != CHECKPOINT_FORMAT:
        raise GestureError(f'{path}: not a gesture_node training checkpoint')
    if state.get('version') != CHECKPOINT_VERSION:
        raise GestureError(f'{path}: checkpoint version {state.get("version")!r} is not '
                           f'supported (this gesture_node writes {CHECKPOINT_VERSION})')
    return state


def load_state(module, state, what, path):
    try:
        module.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as e:
        first = str(e).strip().splitlines()[0]
        raise GestureError(f'{path}: {what} weights do not fit the config ({first})') from None


def rng_state(device):
    state = {'torch': torch.get_rng_state()}
    if device.type == 'cuda':
        state['cuda'] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state, device):
    torch.set_rng_state(state['torch'].cpu())
    if device.type == 'cuda' and 'cuda' in state:
        torch.cuda.set_rng_state_all([s.cpu() for s in state['cuda']])
