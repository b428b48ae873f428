"""Train state, optimizer and the per-device jitted train step (BC + CR, data parallel).

`make_train_step(config, axis_name)` returns `step(state, batch) -> (state, metrics)`, a
per-device function: gradients and metrics are `lax.pmean`-ed over `axis_name` (None = no
collectives, a plain single-device step). Run it under `jax.shard_map` or `jax.pmap` with the
same axis name (see mia_jax.parallel). A step whose loss or gradient is not finite leaves the
state unchanged and reports `finite = 0` so the trainer can stop with the last good state.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp
import ml_collections
import optax

from mia_jax.data import example_batch
from mia_jax.layers import lstm_zeros
from mia_jax.losses import losses
from mia_jax.model import build_model
from mia_jax.validate import validate_train


class TrainState(flax.struct.PyTreeNode):
  step: jax.Array
  params: Any
  opt_state: Any
  carry: Any = None  # memory state per batch row, only with train.carry_state


def learning_rate(config: ml_collections.ConfigDict) -> optax.Schedule:
  t = config.train
  if t.decay == 'cosine':
    return optax.warmup_cosine_decay_schedule(0.0, t.lr, max(t.warmup, 1),
                                              max(t.steps, t.warmup + 1), t.lr * t.end_lr_frac)
  if t.decay == 'linear':
    return optax.join_schedules([
        optax.linear_schedule(0.0, t.lr, max(t.warmup, 1)),
        optax.linear_schedule(t.lr, t.lr * t.end_lr_frac, max(t.steps - t.warmup, 1))
    ], [t.warmup])
  if t.decay == 'constant':
    return optax.join_schedules(
        [optax.linear_schedule(0.0, t.lr, max(t.warmup, 1)),
         optax.constant_schedule(t.lr)], [t.warmup])
  raise ValueError(f"train.decay={t.decay!r}; valid: 'cosine', 'linear', 'constant'")


def _is_matrix(x) -> bool:
  return x.ndim >= 2


def _two_vectors(tree) -> dict:
  """The leaves of `tree` as two flat vectors: 'decay' (the matrices, in tree order) and
  'plain' (the rest)."""
  leaves = jax.tree.leaves(tree)
  cat = lambda xs: jnp.concatenate([x.reshape(-1) for x in xs]) if xs else jnp.zeros((0,))
  return {
      'decay': cat([x for x in leaves if _is_matrix(x)]),
      'plain': cat([x for x in leaves if not _is_matrix(x)])
  }


def _from_two_vectors(vectors: dict, like):
  """Inverse of `_two_vectors`: arrays shaped as the leaves of `like`."""
  leaves, treedef = jax.tree.flatten(like)
  offset, out = {'decay': 0, 'plain': 0}, []
  for x in leaves:
    k = 'decay' if _is_matrix(x) else 'plain'
    out.append(vectors[k][offset[k]:offset[k] + x.size].reshape(x.shape))
    offset[k] += x.size
  return jax.tree.unflatten(treedef, out)


def _on_two_vectors(inner: optax.GradientTransformation) -> optax.GradientTransformation:
  """`inner` run on `_two_vectors` of the gradients and parameters (updates come back as trees)."""

  def update(grads, state, params=None):
    p = None if params is None else _two_vectors(params)
    u, state = inner.update(_two_vectors(grads), state, p)
    return _from_two_vectors(u, grads), state

  return optax.GradientTransformation(lambda params: inner.init(_two_vectors(params)), update)


def make_optimizer(config: ml_collections.ConfigDict) -> optax.GradientTransformation:
  """AdamW (decay on matrices only) after global-norm clipping.

  With `train.flat_optimizer` the same optimizer runs on two concatenated vectors (the decayed
  matrices, the rest) instead of per parameter array: the same elementwise maths (the global
  norm sums in another order), but a few large ops in place of ~20 per array (236 arrays in the
  baseline), which took about 40 % of the train step's compile time
  (benchmarks/results/compile_cpu.md). The optimizer state is then two vectors, so
  checkpoints of one layout do not restore into the other (old runs migrate to False,
  experiments.common).
  """
  t = config.train
  lr = learning_rate(config)
  if not t.flat_optimizer:
    decay_mask = lambda p: jax.tree.map(_is_matrix, p)
    return optax.chain(optax.clip_by_global_norm(t.clip),
                       optax.adamw(lr, t.b1, t.b2, weight_decay=t.weight_decay, mask=decay_mask))
  return _on_two_vectors(
      optax.chain(
          optax.clip_by_global_norm(t.clip),
          optax.adamw(lr,
                      t.b1,
                      t.b2,
                      weight_decay=t.weight_decay,
                      mask={
                          'decay': True,
                          'plain': False
                      })))


def init_params(config: ml_collections.ConfigDict, key: jax.Array) -> dict:
  model = build_model(config)
  batch = example_batch(config, 1, 1)
  return model.init(key, batch, lstm_zeros(1, tuple(config.model.memory_sizes)),
                    batch['obs']['text'])['params']


def create_train_state(config: ml_collections.ConfigDict,
                       key: jax.Array,
                       batch_size: int | None = None) -> TrainState:
  """Fresh state; with train.carry_state it holds a zero memory state for `batch_size` rows
  (default train.batch_size, the global batch).

  Built by one jitted program, not op by op: on a 2-core CPU the tiny agent's state took 64 s
  eagerly and 29 s to compile, and a compiled program is kept by JAX's persistent compilation
  cache (when one is set), so the next process with the same config loads it in ~3 s."""
  validate_train(config.train)

  def build(key):
    params = init_params(config, key)
    carry = None
    if config.train.carry_state:
      carry = lstm_zeros(batch_size or config.train.batch_size, tuple(config.model.memory_sizes))
    return TrainState(jnp.zeros((), jnp.int32), params, make_optimizer(config).init(params), carry)

  return jax.jit(build)(key)


def shift_batch(x, axis_name):
  """Modular shift n -> n+1 (mod global B) along axis 0 of the global batch, whose rows are split
  in order over the devices of `axis_name`: local roll plus the next device's first row."""
  rolled = jnp.roll(x, -1, axis=0)
  if axis_name is None:
    return rolled
  n = jax.lax.axis_size(axis_name)
  if n == 1:
    return rolled
  nxt = jax.lax.ppermute(x[:1], axis_name, [(i, (i - 1) % n) for i in range(n)])
  return rolled.at[-1:].set(nxt)


def _split(tree, n):
  return jax.tree.map(lambda x: x.reshape((n, x.shape[0] // n) + x.shape[1:]), tree)


def _merge(tree):
  return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)


def text_rows(t, shape) -> int | None:
  """Macro steps of a (micro-)batch of `shape` (B, K) the language policy is trained on:
  ceil(train.text_rows * B * K), speaking ones first (None = all; see MIA.__call__)."""
  n = shape[0] * shape[1]
  r = math.ceil(float(t.text_rows) * n)
  return None if r >= n else max(r, 1)


def make_train_step(config: ml_collections.ConfigDict,
                    axis_name: str | None = 'data') -> Callable[[TrainState, dict], tuple]:
  """Per-device train step `(state, batch) -> (state, metrics)`; see the module docstring."""
  model = build_model(config)
  tx = make_optimizer(config)
  t, loss_cfg = config.train, config.loss
  lr_fn = learning_rate(config)
  accum = int(t.grad_accum)
  use_cr = bool(config.model.use_cr)
  sizes = tuple(config.model.memory_sizes)

  def loss_fn(params, batch, carry):
    cr_text = shift_batch(batch['obs']['text'], axis_name) if use_cr else None
    out, carry = model.apply({'params': params}, batch, carry, cr_text,
                             text_rows(t, batch['mask'].shape))
    total, metrics = losses(out, batch, loss_cfg, t.burn_in, cr_text)
    return total, (metrics, carry)

  grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

  def step(state: TrainState, batch):
    b = batch['mask'].shape[0]
    validate_train(t, b)
    carry = state.carry if t.carry_state else lstm_zeros(b, sizes)
    micro, mcarry = _split(batch, accum), _split(carry, accum)

    def one(acc, xs):
      mb, c = xs
      (loss, (metrics, c)), g = grad_fn(state.params, mb, c)
      return jax.tree.map(jnp.add, acc, g), (metrics, c)

    if accum == 1:  # the scan below with one micro-batch, without its per-array zeros and adds
      (_, (metrics, new_carry)), grads = grad_fn(state.params, batch, carry)
      new_carry = _split(new_carry, 1)
    else:
      zeros = jax.tree.map(jnp.zeros_like, state.params)
      grads, (metrics, new_carry) = jax.lax.scan(one, zeros, (micro, mcarry))
      grads = jax.tree.map(lambda g: g / accum, grads)
      metrics = jax.tree.map(lambda x: x.mean(0), metrics)
    if axis_name is not None:
      grads = jax.lax.pmean(grads, axis_name)
      metrics = jax.lax.pmean(metrics, axis_name)
    gnorm = optax.tree.norm(grads)
    finite = jnp.isfinite(metrics['loss/total']) & jnp.isfinite(gnorm)
    updates, opt_state = tx.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    keep = lambda new, old: jax.tree.map(lambda a, b_: jnp.where(finite, a, b_), new, old)
    new_carry = jax.lax.stop_gradient(_merge(new_carry))
    new_state = state.replace(step=state.step + finite.astype(jnp.int32),
                              params=keep(params, state.params),
                              opt_state=keep(opt_state, state.opt_state),
                              carry=keep(new_carry, state.carry) if t.carry_state else state.carry)
    metrics.update({
        'grad_norm': gnorm,
        'lr': lr_fn(state.step),
        'finite': finite.astype(jnp.float32)
    })
    return new_state, metrics

  return step


def make_eval_step(config: ml_collections.ConfigDict,
                   axis_name: str | None = 'data') -> Callable[[dict, dict], dict]:
  """Per-device loss-only step `(params, batch) -> metrics` (validation), pmean-ed over the axis."""
  model = build_model(config)
  t, loss_cfg = config.train, config.loss
  sizes = tuple(config.model.memory_sizes)

  def step(params, batch):
    b = batch['mask'].shape[0]
    cr_text = shift_batch(batch['obs']['text'], axis_name) if config.model.use_cr else None
    out, _ = model.apply({'params': params}, batch, lstm_zeros(b, sizes), cr_text)
    _, metrics = losses(out, batch, loss_cfg, t.burn_in, cr_text)
    return metrics if axis_name is None else jax.lax.pmean(metrics, axis_name)

  return step
