"""Parameter counting without allocation (jax.eval_shape of the model's init)."""
from __future__ import annotations

import jax
import numpy as np

from mia_jax.model import build_model, initial_carry
from mia_jax.data import example_batch


def abstract_params(config):
  """ShapeDtypeStructs of the model parameters."""
  model = build_model(config)
  batch = example_batch(config, 1, 1)
  carry = initial_carry(config, 1)
  text = batch['obs']['text']
  return jax.eval_shape(lambda k: model.init(k, batch, carry, text)['params'], jax.random.key(0))


def count_parameters(config, by_module: bool = False):
  """Total parameter count (int), or a {top-level module: count} dict when `by_module`."""
  shapes = abstract_params(config)
  if by_module:
    return {k: int(sum(np.prod(x.shape) for x in jax.tree.leaves(v))) for k, v in shapes.items()}
  return int(sum(np.prod(x.shape) for x in jax.tree.leaves(shapes)))
