"""The observation/action contract shared by the Playhouse, the expert, datasets and the agent.

This module depends on nothing but numpy/jax so the agent (`mia_jax`) can import it without
pulling in the simulator. Tables of every field, its range and its effect: docs/architecture.md,
"The observation/action contract".
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

STEP_HZ = 15  # one env step is 1/15 s
MACRO = 8  # the hierarchical agent observes every 8 steps (3.75 Hz)

IMG_H, IMG_W = 72, 96
SETTER_TEXT_LEN = 32
SOLVER_TEXT_LEN = 25
VOCAB_SIZE = 4000

MOVE_BINS = 101  # over (-1, 1), 50 = still
LOOK_BINS = 51  # over (-1, 1), 25 = still
TERNARY_BINS = 27  # three nested ternary choices, 13 = still
MOVE_STILL = MOVE_BINS // 2
LOOK_STILL = LOOK_BINS // 2
TERNARY_STILL = TERNARY_BINS // 2

# name -> (shape, number of values). Order is the agent's autoregressive order where it matters.
ACTION_SPEC = {
    'move': ((2,), MOVE_BINS),
    'look': ((2,), LOOK_BINS),
    'rotate': ((3,), TERNARY_BINS),
    'push_pull': ((), TERNARY_BINS),
    'grab': ((), 2),
    'move_noop': ((), 2),
    'text': ((SOLVER_TEXT_LEN,), VOCAB_SIZE),
    'text_noop': ((), 2),
}
MOVEMENT_KEYS = ('move', 'look', 'rotate', 'push_pull', 'grab', 'move_noop')

OBS_SPEC = {
    'rgb': ((IMG_H, IMG_W, 3), np.uint8),
    'text': ((SETTER_TEXT_LEN,), np.int32),
}


def noop_action(batch_shape: tuple[int, ...] = ()) -> dict[str, jax.Array]:
  """An action that does nothing: still bins, grab released, no movement, no utterance."""
  still = {
      'move': MOVE_STILL,
      'look': LOOK_STILL,
      'rotate': TERNARY_STILL,
      'push_pull': TERNARY_STILL,
      'grab': 0,
      'move_noop': 1,
      'text': 0,
      'text_noop': 1
  }
  return {
      k: jnp.full(batch_shape + shape, still[k], jnp.int32) for k, (shape, _) in ACTION_SPEC.items()
  }


def random_action(key: jax.Array, batch_shape: tuple[int, ...] = ()) -> dict[str, jax.Array]:
  """Every field uniform over its bins (field i from `fold_in(key, i)`), with `move_noop` 0 so
  the movement fields act: the fuzz input of the env and physics tests and soaks."""
  out = {
      k: jax.random.randint(jax.random.fold_in(key, i), batch_shape + shape, 0, n, jnp.int32)
      for i, (k, (shape, n)) in enumerate(ACTION_SPEC.items())
  }
  out['move_noop'] = jnp.zeros(batch_shape, jnp.int32)
  return out


def check_fields(x, spec: dict, lead: tuple[int, ...], what: str, hint: str) -> None:
  """Raise ValueError naming the first field of `x` that is missing, not shaped lead + its spec
  shape, or not integer (uint8 for `rgb`): the boundary check of `Playhouse.step` / `macro_step`
  and the actor, run at trace time on static shapes. `hint` says how the call is meant."""
  if not isinstance(x, dict):
    raise ValueError(f'{what} must be a dict of arrays with the keys {sorted(spec)}, got '
                     f'{type(x).__name__}')
  missing = [k for k in spec if k not in x]
  if missing:
    raise ValueError(f'{what} lacks the fields {missing}; it needs all of {list(spec)} '
                     '(specs.noop_action() gives a complete one to start from)')
  for k, entry in spec.items():
    v = x[k]
    a = v if hasattr(v, 'dtype') else np.asarray(v)  # tracers stay tracers: static shape, dtype
    shape, dtype = tuple(a.shape), np.dtype(a.dtype)
    want = tuple(lead) + tuple(entry[0])
    if shape != want:
      raise ValueError(f"{what}['{k}'] has shape {shape}; {hint} takes {want}")
    ok = dtype == np.uint8 if k == 'rgb' else dtype.kind in 'iub'
    if not ok:
      kind = 'uint8 (0-255)' if k == 'rgb' else 'integer bin indices'
      conv = '' if k == 'rgb' else ' (specs.unit_to_bin / unit_to_ternary map values in [-1, 1])'
      raise ValueError(f"{what}['{k}'] is {dtype}; the contract's {k} is {kind}{conv}")


def clip_action(action: dict[str, jax.Array]) -> dict[str, jax.Array]:
  """Clip every field into its valid range (out-of-range actions are clipped, never NaN)."""
  return {
      k: jnp.clip(jnp.asarray(action[k], jnp.int32), 0, n - 1) for k, (_, n) in ACTION_SPEC.items()
  }


def bin_to_unit(b: jax.Array, n: int) -> jax.Array:
  """Bin index in [0, n) -> value in [-1, 1] (centre bin -> 0)."""
  return b.astype(jnp.float32) / ((n - 1) / 2.0) - 1.0


def unit_to_bin(x: jax.Array, n: int) -> jax.Array:
  """Value in [-1, 1] -> nearest bin index in [0, n)."""
  return jnp.clip(jnp.round((jnp.clip(x, -1, 1) + 1.0) * ((n - 1) / 2.0)), 0,
                  n - 1).astype(jnp.int32)


def ternary_to_unit(code: jax.Array) -> jax.Array:
  """Ternary code 0..26 -> value in [-1, 1]: three nested choices (coarse to fine).

  digit d_i in {0, 1, 2} means (-, 0, +); value = sum_i (d_i - 1) * 3^-i * (9/13) so that the
  code 26 maps to +1, 0 to -1, and 13 (all digits 1) to 0.
  """
  code = code.astype(jnp.int32)
  d0, d1, d2 = code // 9, (code // 3) % 3, code % 3
  v = (d0 - 1) * 9 + (d1 - 1) * 3 + (d2 - 1)
  return v.astype(jnp.float32) / 13.0


def unit_to_ternary(x: jax.Array) -> jax.Array:
  """Inverse of `ternary_to_unit` (nearest code)."""
  v = jnp.clip(jnp.round(jnp.clip(x, -1, 1) * 13.0), -13, 13).astype(jnp.int32)
  return v + 13


def ternary_digits(code: jax.Array) -> jax.Array:
  """Code 0..26 -> its three digits [..., 3] (coarse first), as the agent's recursive head emits."""
  code = code.astype(jnp.int32)
  return jnp.stack([code // 9, (code // 3) % 3, code % 3], axis=-1)
