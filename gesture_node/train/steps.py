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

from gesture_node import frames
from gesture_node.evaluate import metrics
from gesture_node.train.batches import PARTS
from gesture_node.train.batches import to_tensors

# Body channels of the six arm joints (x, y, z each), the joints metrics.arm_speed averages.
ARM_CHANNELS = [3 * j + k for j in metrics.ARM_JOINTS for k in range(3)]
# Body channels of the head's rotation (axis-angle, radians), after the 13 keypoints.
HEAD_CHANNELS = list(range(3 * frames.SHAPES['body'][0], 3 * frames.SHAPES['body'][0] + 3))


# -- losses -----------------------------------------------------------------------------------

def loss_scales(stats, units, device, dtype=None):
    """Per-channel factors (1, C, 1) from normalised to loss units for each part."""
    return {p: (torch.tensor(stats[p]['std'], device=device, dtype=dtype) if units == 'physical'
                else torch.ones(len(stats[p]['std']), device=device, dtype=dtype)).view(1, -1, 1)
            for p in PARTS}


class LocalMeans:
    """Masked means over this process's batch (one process; see distributed.GlobalMeans)."""

    def denominator(self, count):
        """Return what a masked sum is divided by, for a mask summing to ``count``."""
        return count

    def batch_mean(self, values):
        """Return the mean of per-window ``values``."""
        return values.mean()

    def bce(self, logits, target):
        """Return the mean binary cross-entropy of ``logits`` (per window) against ``target``."""
        return F.binary_cross_entropy_with_logits(logits, target)


LOCAL = LocalMeans()


def reconstruction_losses(outputs, batch, scales, speed=False, motion=False, head=False,
                          means=LOCAL):
    """
    Masked L2 (face) and L1 (body, hands) errors, each the mean over valid entries.

    ``speed``: also the arm-speed term (:func:`speed_loss`), as ``losses['speed']``;
    ``motion``: the amount-of-motion term (:func:`motion_loss`), as ``losses['motion']``;
    ``head``: the head terms (:func:`head_speed_loss`, :func:`head_spread_loss`), as
    ``losses['head_speed']`` and ``losses['head_spread']``;
    ``means``: how a masked mean is taken (over this batch, or the global batch of a
    distributed run).
    """
    losses = {}
    for part, prediction in zip(PARTS, outputs):
        diff = (prediction - batch[part]) * scales[part]
        error = diff.pow(2) if part == 'face' else diff.abs()
        mask = batch[f'{part}_mask']
        losses[part] = (error * mask).sum() / means.denominator(mask.sum()).clamp_min(1e-8)
    if speed:
        losses['speed'] = speed_loss(outputs[1], outputs[2], batch, scales, means)
    if motion:
        losses['motion'] = motion_loss(outputs[1], outputs[2], batch, scales, means)
    if head:
        losses['head_speed'] = head_speed_loss(outputs[1], batch, scales, means)
        losses['head_spread'] = head_spread_loss(outputs[1], batch, scales, means)
    return losses


def arm_speed_profile(body, hands, scales):
    """
    Mean speed per frame step of the six arm joints and the 42 hand keypoints, (B, T - 1).

    The training twin of ``metrics.arm_speed`` (whose minima are the motion beats), from
    (B, C, T) normalised outputs: forward differences in loss units per second.
    """
    points = torch.cat([body[:, ARM_CHANNELS] * scales['body'][:, ARM_CHANNELS],
                        hands * scales['hands']], dim=1)
    b, c, t = points.shape
    step = points.diff(dim=2).reshape(b, c // 3, 3, t - 1)
    return (step.pow(2).sum(dim=2) + 1e-10).sqrt().mean(dim=1) * frames.FPS


def _arm_steps_valid(batch):
    """(B, T - 1) 1 where every arm and hand target is valid on both frames of a step."""
    valid = torch.cat([batch['body_mask'][:, ARM_CHANNELS], batch['hands_mask']],
                      dim=1).amin(dim=1)
    return torch.minimum(valid[:, 1:], valid[:, :-1])


def speed_loss(body, hands, batch, scales, means=LOCAL):
    """
    L1 between the predicted and the target arm-speed profiles (``loss.speed``).

    Where a target's stroke, hold and retraction happen is a function of the audio, while its
    direction and size are the teacher's free choices; position L1 weighs both alike, this term
    only the first. Frame steps where an arm or hand target is masked out do not count.
    """
    valid = _arm_steps_valid(batch)
    error = (arm_speed_profile(body, hands, scales)
             - arm_speed_profile(batch['body'], batch['hands'], scales)).abs()
    return (error * valid).sum() / means.denominator(valid.sum()).clamp_min(1e-8)


def motion_loss(body, hands, batch, scales, means=None):
    """
    L1 between the predicted and the target mean arm speed of each window (``loss.motion``).

    Where the timing of a stroke is uncertain (a live model hears 133 ms ahead; the teacher's
    strokes begin earlier), L1 on positions and on the speed profile both pay least for a
    small, hedging motion. This term charges only how much the arms move in the window,
    whenever they do.
    """
    valid = _arm_steps_valid(batch)
    count = valid.sum(dim=1).clamp_min(1e-8)
    mean = [(arm_speed_profile(b, h, scales) * valid).sum(dim=1) / count
            for b, h in ((body, hands), (batch['body'], batch['hands']))]
    return (means or LOCAL).batch_mean((mean[0] - mean[1]).abs())


def _head_rotation(body, scales):
    """(B, 3, T) head rotation in radians from (B, C, T) normalised body outputs."""
    return body[:, HEAD_CHANNELS] * scales['body'][:, HEAD_CHANNELS]


def _head_valid(batch):
    """(B, T) 1 where the head rotation target is valid."""
    return batch['body_mask'][:, HEAD_CHANNELS].amin(dim=1)


def head_speed_profile(body, scales):
    """
    Head angular speed per frame step, (B, T - 1), rad/s.

    The training twin of ``metrics.head_motion``'s speed: the rotation-vector difference, which
    for the few degrees a head turns between frames is the angle of the relative rotation to
    well under 1 %.
    """
    step = _head_rotation(body, scales).diff(dim=2)
    return (step.pow(2).sum(dim=1) + 1e-10).sqrt() * frames.FPS


def head_speed_loss(body, batch, scales, means=LOCAL):
    """
    L1 between the predicted and the target head-speed profiles (``loss.head_speed``).

    The head's counterpart of :func:`speed_loss`: when a nod or a turn happens follows the
    audio, which way the teacher turns is its free choice, and position L1 pays least for a
    head that hardly moves.
    """
    valid = _head_valid(batch)
    valid = torch.minimum(valid[:, 1:], valid[:, :-1])
    error = (head_speed_profile(body, scales) - head_speed_profile(batch['body'], scales)).abs()
    return (error * valid).sum() / means.denominator(valid.sum()).clamp_min(1e-8)


def head_spread_loss(body, batch, scales, means=LOCAL):
    """
    L1 between the predicted and the target spread of the head's pose (``loss.head_spread``).

    Per window and axis, the standard deviation (radians) of the head rotation over the valid
    frames: how far the head turns away from its mean pose in the window, whichever way.
    """
    valid = _head_valid(batch).unsqueeze(1)
    count = valid.sum(dim=2).clamp_min(1.0)

    def spread(rotation):
        mean = (rotation * valid).sum(dim=2, keepdim=True) / count.unsqueeze(2)
        return ((((rotation - mean) * valid).pow(2).sum(dim=2) / count) + 1e-10).sqrt()

    error = (spread(_head_rotation(body, scales))
             - spread(_head_rotation(batch['body'], scales))).abs().mean(dim=1)
    has_head = (valid.sum(dim=2)[:, 0] > 1).to(error.dtype)
    return (error * has_head).sum() / means.denominator(has_head.sum()).clamp_min(1e-8)


def uses_head_terms(weights):
    """Tell whether the config's ``loss`` section weighs either head term."""
    return weights.get('head_speed', 0) > 0 or weights.get('head_spread', 0) > 0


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


def train_step(generator, discriminator, opt_g, opt_d, batch, scales, weights, means=LOCAL):
    """
    One iteration: a discriminator update (GAN methods), then a generator update.

    Returns the losses as floats: face, body, hands (unweighted), adversarial and
    discriminator (GAN methods) and total (what the generator minimised). ``means``: as in
    :func:`reconstruction_losses` (a distributed run returns this rank's share).
    """
    face, body, hands = generator(batch['mfcc'])
    rec = reconstruction_losses((face, body, hands), batch, scales, speed=weights['speed'] > 0,
                                motion=weights['motion'] > 0, head=uses_head_terms(weights),
                                means=means)
    loss_g = weighted_total(rec, weights)
    losses = {k: v.item() for k, v in rec.items()}
    if discriminator is not None:
        mfcc = batch['mfcc']
        d_real = discriminator(mfcc, *_real_motion(batch, body, hands))
        d_fake = discriminator(mfcc, body.detach(), hands.detach())
        loss_d = (means.bce(d_real, torch.ones_like(d_real))
                  + means.bce(d_fake, torch.zeros_like(d_fake)))
        opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        opt_d.step()
        g_fake = discriminator(mfcc, body, hands)
        adversarial = means.bce(g_fake, torch.ones_like(g_fake))
        loss_g = loss_g + weights['adversarial'] * adversarial
        losses.update(adversarial=adversarial.item(), discriminator=loss_d.item())
    opt_g.zero_grad(set_to_none=True)
    loss_g.backward()
    opt_g.step()
    losses['total'] = loss_g.item()
    return losses


def validate(generator, data, stats, scales, weights, device, batch_size, dtype=None):
    """Mean weighted reconstruction losses over all windows of ``data`` (eval mode)."""
    generator.eval()
    sums, count = {}, 0
    with torch.no_grad():
        for batch in data.batches(batch_size, shuffle=False, stats=stats):
            b = to_tensors(batch, device, dtype)
            losses = reconstruction_losses(generator(b['mfcc']), b, scales,
                                           speed=weights['speed'] > 0,
                                           motion=weights['motion'] > 0,
                                           head=uses_head_terms(weights))
            n = batch['mfcc'].shape[0]
            for name, value in losses.items():
                sums[name] = sums.get(name, 0.0) + float(value) * n
            count += n
    generator.train()
    out = {name: total / count for name, total in sums.items()}
    out['total'] = weighted_total(out, weights)
    return out
