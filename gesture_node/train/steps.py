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

"""One training step and a validation pass: the reconstruction losses and the adversarial game."""

import torch
import torch.nn.functional as F  # noqa: N812

from gesture_node.train.batches import PARTS
from gesture_node.train.batches import to_tensors


# -- losses -----------------------------------------------------------------------------------

def loss_scales(stats, units, device):
    """Per-channel factors (1, C, 1) from normalised to loss units for each part."""
    return {p: (torch.tensor(stats[p]['std'], device=device) if units == 'physical'
                else torch.ones(len(stats[p]['std']), device=device)).view(1, -1, 1)
            for p in PARTS}


def reconstruction_losses(outputs, batch, scales):
    """Masked L2 (face) and L1 (body, hands) errors, each the mean over valid entries."""
    losses = {}
    for part, prediction in zip(PARTS, outputs):
        diff = (prediction - batch[part]) * scales[part]
        error = diff.pow(2) if part == 'face' else diff.abs()
        mask = batch[f'{part}_mask']
        losses[part] = (error * mask).sum() / mask.sum().clamp_min(1e-8)
    return losses


def weighted_total(losses, weights):
    """Sum of ``losses`` times their ``weights`` (config ``loss`` section)."""
    return sum(weights[k] * v for k, v in losses.items())


def _real_motion(batch, body, hands):
    """(body, hands) of the targets, the entries the masks mark lost filled with the fakes."""
    real = []
    for part, fake in (('body', body), ('hands', hands)):
        mask = batch[f'{part}_mask']
        real.append(mask * batch[part] + (1 - mask) * fake.detach())
    return real


def train_step(generator, discriminator, opt_g, opt_d, batch, scales, weights):
    """
    One iteration: a discriminator update (GAN methods), then a generator update.

    Returns the losses as floats: face, body, hands (unweighted), adversarial and
    discriminator (GAN methods) and total (what the generator minimised).
    """
    face, body, hands = generator(batch['mfcc'])
    rec = reconstruction_losses((face, body, hands), batch, scales)
    loss_g = weighted_total(rec, weights)
    losses = {k: v.item() for k, v in rec.items()}
    if discriminator is not None:
        mfcc = batch['mfcc']
        d_real = discriminator(mfcc, *_real_motion(batch, body, hands))
        d_fake = discriminator(mfcc, body.detach(), hands.detach())
        loss_d = (F.binary_cross_entropy_with_logits(d_real, torch.ones_like(d_real))
                  + F.binary_cross_entropy_with_logits(d_fake, torch.zeros_like(d_fake)))
        opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        opt_d.step()
        g_fake = discriminator(mfcc, body, hands)
        adversarial = F.binary_cross_entropy_with_logits(g_fake, torch.ones_like(g_fake))
        loss_g = loss_g + weights['adversarial'] * adversarial
        losses.update(adversarial=adversarial.item(), discriminator=loss_d.item())
    opt_g.zero_grad(set_to_none=True)
    loss_g.backward()
    opt_g.step()
    losses['total'] = loss_g.item()
    return losses


def validate(generator, data, stats, scales, weights, device, batch_size):
    """Mean weighted reconstruction losses over all windows of ``data`` (eval mode)."""
    generator.eval()
    sums, count = {p: 0.0 for p in PARTS}, 0
    with torch.no_grad():
        for batch in data.batches(batch_size, shuffle=False, stats=stats):
            b = to_tensors(batch, device)
            losses = reconstruction_losses(generator(b['mfcc']), b, scales)
            n = batch['mfcc'].shape[0]
            for p in PARTS:
                sums[p] += float(losses[p]) * n
            count += n
    generator.train()
    out = {p: sums[p] / count for p in PARTS}
    out['total'] = weighted_total(out, weights)
    return out
