"""The train step's compile-time changes (issue 16) keep its maths: the flat optimizer against the
per-array one, the step against a direct value_and_grad + optax reference; the program stays
small; old runs keep their optimizer layout."""
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import mia_jax
from benchmarks.bench_compile import stablehlo_counts
from experiments import common
from experiments.configs import mia as mia_configs
from mia_jax import train_step
from mia_jax.layers import lstm_zeros
from mia_jax.losses import losses


def tiny(flat: bool):
  c = mia_configs.get_config('tiny')
  c.train.update(batch_size=2, unroll=3, lr=3e-3, warmup=1, steps=50, flat_optimizer=flat)
  return c


def close(a, b, tol=1e-6):
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=tol, atol=tol)


def per_array_adamw(c):
  """The optimizer as it was before `train.flat_optimizer` (the reference)."""
  t = c.train
  return optax.chain(
      optax.clip_by_global_norm(t.clip),
      optax.adamw(train_step.learning_rate(c),
                  t.b1,
                  t.b2,
                  weight_decay=t.weight_decay,
                  mask=lambda p: jax.tree.map(lambda x: x.ndim >= 2, p)))


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_flat_optimizer_is_the_per_array_one():
  """Same gradients in, same parameters out (3 updates, random gradients on the tiny agent)."""
  params = mia_jax.create_train_state(tiny(True), jax.random.key(0)).params
  out = {}
  for flat in (False, True):
    c = tiny(flat)
    tx = train_step.make_optimizer(c)
    p, st, update = params, tx.init(params), jax.jit(tx.update)
    for i in range(3):
      g = jax.tree.map(lambda x: jax.random.normal(jax.random.key(i), x.shape), p)
      u, st = update(g, st, p)
      p = optax.apply_updates(p, u)
    out[flat] = p
  close(out[False], out[True], tol=1e-7)


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_train_step_matches_a_direct_reference():
  """Loss, gradient norm and the updated parameters of one step against value_and_grad of the
  losses and the per-array optimizer. Adam's first step is ~lr * sign(g), so entries whose
  gradient is at rounding level (|g| < 1e-6, where two programs may disagree on the sign) are
  left out of the parameter check."""
  c = tiny(True)
  state = mia_jax.create_train_state(c, jax.random.key(0))
  batch = mia_jax.fake_batch(c, jax.random.key(1))
  new, metrics = jax.jit(mia_jax.make_train_step(c, None))(state, batch)

  model = mia_jax.build_model(c)

  def loss(p):
    cr_text = jnp.roll(batch['obs']['text'], -1, axis=0)
    out, _ = model.apply({'params': p}, batch, lstm_zeros(2, tuple(c.model.memory_sizes)), cr_text,
                         train_step.text_rows(c.train, batch['mask'].shape))
    return losses(out, batch, c.loss, c.train.burn_in, cr_text)[0]

  value, grads = jax.jit(jax.value_and_grad(loss))(state.params)
  tx = per_array_adamw(c)
  updates, _ = tx.update(grads, tx.init(state.params), state.params)
  want = optax.apply_updates(state.params, updates)
  np.testing.assert_allclose(float(metrics['loss/total']), float(value), rtol=1e-6)
  np.testing.assert_allclose(float(metrics['grad_norm']), float(optax.tree.norm(grads)), rtol=1e-5)
  for got, ref, g in zip(*(jax.tree.leaves(x) for x in (new.params, want, grads))):
    sure = np.abs(np.asarray(g)) > 1e-6
    np.testing.assert_allclose(np.asarray(got)[sure], np.asarray(ref)[sure], rtol=1e-5, atol=1e-6)


def test_train_step_program_stays_small():
  """12,658 StableHLO ops before the flat optimizer, ~6,850 after (bench_compile.py): a
  per-parameter-array loop coming back would show here."""
  c = tiny(True)
  state = jax.eval_shape(lambda k: mia_jax.create_train_state(c, k), jax.random.key(0))
  batch = jax.eval_shape(lambda k: mia_jax.fake_batch(c, k), jax.random.key(1))
  counts = stablehlo_counts(jax.jit(mia_jax.make_train_step(c, None)).lower(state, batch).as_text())
  assert counts['stablehlo_ops'] < 8_000, counts


def test_old_runs_keep_the_per_array_optimizer():
  old = mia_configs.get_config('tiny')
  del old.train['flat_optimizer']
  migrated = common._migrate(old)  # pylint: disable=protected-access
  assert migrated.train.flat_optimizer is False
  assert mia_configs.get_config('tiny').train.flat_optimizer is True
