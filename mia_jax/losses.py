"""BC and CR losses of MIA with masks for padding, burn-in and no-op-gated heads.

Normalisation: each loss is a sum over valid terms divided by the static B*K of the (micro-)
batch, i.e. the paper's (1/B) sum_n sum_t with an extra 1/K so learning rates do not depend on
the window length. Static denominators make per-device losses average exactly to the global
loss under `pmean`, whatever the masks.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import optax

from playhouse_mjx import specs

MOVE_HEADS = ('move', 'look', 'rotate', 'push_pull', 'grab')


def _nll(logits, target):
  return optax.softmax_cross_entropy_with_integer_labels(logits.astype(jnp.float32), target)


def _acc(logits, target):
  return (jnp.argmax(logits, -1) == target).astype(jnp.float32)


def soft_bins(target, n: int, sigma: float):
  """Gaussian label smoothing over ordered bins: the target distribution puts weight
  exp(-(i - target)^2 / 2 sigma^2) on bin i (normalised). Move and look bins discretise a
  continuous value (the expert's proportional controller spreads them over many bins), so a
  prediction one bin off is nearly right; hard labels would score it like any other miss."""
  d = jnp.arange(n, dtype=jnp.float32) - target[..., None].astype(jnp.float32)
  return jax.nn.softmax(-0.5 * jnp.square(d / sigma), axis=-1)


def _soft_nll(logits, target, sigma: float):
  if sigma <= 0:
    return _nll(logits, target)
  return optax.softmax_cross_entropy(logits.astype(jnp.float32),
                                     soft_bins(target, logits.shape[-1], sigma))


def _masked_mean(x, m):
  m = jnp.broadcast_to(m, x.shape).astype(jnp.float32)
  return (x * m).sum() / jnp.maximum(m.sum(), 1.0)


def _majority(target, w, n, lead):
  """Accuracy of the majority-class predictor on mask `w`: each field (the axes of `target` after
  the first `lead`, e.g. move x and y) always predicts its most common value there. The base
  rate a head's accuracy means nothing without; comparable to `acc/*`, which pools the fields."""
  w = jnp.broadcast_to(w, target.shape).astype(jnp.float32)
  f = math.prod(target.shape[lead:])
  t = target.reshape(-1, f)
  field = jnp.broadcast_to(jnp.arange(f), t.shape)
  counts = jnp.zeros((f, n), jnp.float32).at[field.ravel(), t.ravel()].add(w.reshape(-1))
  return counts.max(-1).sum() / jnp.maximum(w.sum(), 1.0)


def grab_edges(grab, noop):
  """bool [B, K, 8]: the sub-steps where the grab the env applies changes (a press or a
  release). A no-op sub-step keeps the previous grab (physics.grab_and_hold), so edges are taken
  on the grab in force; the window's first sub-step has no predecessor and is no edge."""
  b, k, n = grab.shape
  g, acting = grab.reshape(b, k * n), noop.reshape(b, k * n) == 0
  idx = jnp.where(acting, jnp.arange(k * n)[None], 0)
  held = jnp.take_along_axis(g, jax.lax.cummax(idx, axis=1), axis=1)  # grab in force
  prev = jnp.concatenate([held[:, :1], held[:, :-1]], axis=1)
  return (acting & (held != prev)).reshape(b, k, n)


def text_token_mask(tokens):
  """Tokens up to and including the first pad (the stop token) count; later pads do not."""
  is_pad = (tokens == 0).astype(jnp.int32)
  return (jnp.cumsum(is_pad, -1) - is_pad) == 0


def step_mask(batch, burn_in: int = 0):
  """bool [B, K]: valid (not padding) and past the burn-in steps of the window."""
  k = batch['mask'].shape[1]
  return batch['mask'] & (jnp.arange(k) >= burn_in)[None]


def cr_masks(text, shifted, m):
  """Where the matched / mismatched CR terms count: the setter has spoken (a non-empty text), and
  for mismatches the shifted utterance is non-empty and differs from the own one."""
  own = (text != 0).any(-1)
  other = (shifted != 0).any(-1)
  differs = (text != shifted).any(-1)
  return m & own, m & own & other & differs


def losses(out, batch, loss_cfg, burn_in: int = 0, cr_text=None):
  """-> (total loss, metrics dict). `out` from MIA.__call__ on `batch`."""
  act = batch['action']
  b, k = batch['mask'].shape
  denom = float(b * k)
  m = step_mask(batch, burn_in)
  mf = m.astype(jnp.float32)
  mv = out['movement']
  metrics, terms = {}, {}

  sub = mf[:, :, None]  # [B, K, 1] over the 8 low-level steps
  terms['move_noop'] = (_nll(mv['move_noop'], act['move_noop']) * sub).sum() / denom
  metrics['acc/move_noop'] = _masked_mean(_acc(mv['move_noop'], act['move_noop']), sub > 0)
  moving = sub * (1.0 - act['move_noop'].astype(jnp.float32))  # [B, K, 8]
  targets = {
      'move': act['move'],
      'look': act['look'],
      'rotate': specs.ternary_digits(act['rotate']),  # [B, K, 8, 3 axes, 3 digits]
      'push_pull': specs.ternary_digits(act['push_pull']),  # [B, K, 8, 3 digits]
      'grab': act['grab'],
  }
  for h in MOVE_HEADS:
    # move / look are ordered bins of a continuous value: optionally smoothed (loss.bin_sigma).
    nll = _soft_nll(mv[h], targets[h], loss_cfg.bin_sigma) if h in ('move', 'look') else _nll(
        mv[h], targets[h])
    extra = nll.ndim - 3
    w = moving.reshape(moving.shape + (1,) * extra)
    if h == 'grab':  # presses and releases are rare decisions among long holds (loss.grab_edge)
      edge = grab_edges(act['grab'], act['move_noop']) & (moving > 0)
      w = w * jnp.where(edge, loss_cfg.grab_edge, 1.0)
      metrics['acc/grab_edge'] = _masked_mean(_acc(mv[h], targets[h]), edge)
      metrics['frac/grab_edge'] = edge.astype(jnp.float32).sum() / jnp.maximum(moving.sum(), 1.0)
    terms[h] = (nll * w).sum() / denom
    metrics[f'acc/{h}'] = _masked_mean(_acc(mv[h], targets[h]), w > 0)
    metrics[f'base/{h}'] = _majority(targets[h], w > 0, mv[h].shape[-1], 3)
    if h in ('move', 'look'):  # within 2 bins (move: 0.04 of full speed; look: 0.08)
      near = (jnp.abs(jnp.argmax(mv[h], -1) - targets[h]) <= 2).astype(jnp.float32)
      metrics[f'acc2/{h}'] = _masked_mean(near, w > 0)
  metrics['base/move_noop'] = _majority(act['move_noop'], sub > 0, 2, 3)

  terms['text_noop'] = (_nll(out['text_noop'], act['text_noop']) * mf).sum() / denom
  metrics['acc/text_noop'] = _masked_mean(_acc(out['text_noop'], act['text_noop']), m)
  metrics['base/text_noop'] = _majority(act['text_noop'], m, 2, 2)
  speaking = mf * (1.0 - act['text_noop'].astype(jnp.float32))
  tokens = act['text']
  if 'text_rows' in out:  # the language policy ran on these macro steps only (MIA.__call__)
    rows = out['text_rows']
    metrics['text_rows_dropped'] = jnp.maximum(speaking.sum() - rows.shape[0], 0.0)
    speaking = speaking.reshape(-1)[rows]
    tokens = tokens.reshape((-1,) + tokens.shape[2:])[rows]
  tmask = text_token_mask(tokens).astype(jnp.float32) * speaking[..., None]
  terms['text'] = (_nll(out['text'], tokens) * tmask).sum() / denom
  metrics['acc/text'] = _masked_mean(_acc(out['text'], tokens), tmask > 0)
  metrics['base/text'] = _majority(tokens[..., None], (tmask > 0)[..., None], out['text'].shape[-1],
                                   tokens.ndim)

  total = sum(loss_cfg[h] * v for h, v in terms.items())
  if 'cr_match' in out:
    text = batch['obs']['text']
    shifted = jnp.roll(text, -1, axis=0) if cr_text is None else cr_text
    mm, mx = cr_masks(text, shifted, m)
    pos = -jax.nn.log_sigmoid(out['cr_match'].astype(jnp.float32))
    neg = -jax.nn.log_sigmoid(-out['cr_mismatch'].astype(jnp.float32))
    terms['cr'] = ((pos * mm).sum() + (neg * mx).sum()) / denom
    total = total + loss_cfg.cr * terms['cr']
    correct = jnp.concatenate([(out['cr_match'] > 0).ravel(), (out['cr_mismatch'] <= 0).ravel()])
    metrics['acc/cr'] = _masked_mean(correct.astype(jnp.float32),
                                     jnp.concatenate([mm.ravel(), mx.ravel()]))
  metrics.update({f'loss/{h}': v for h, v in terms.items()})
  metrics['loss/total'] = total
  return total, metrics
