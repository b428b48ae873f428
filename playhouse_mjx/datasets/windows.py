"""Env steps -> high-level (macro) steps: the shared rules of the loader and the stream.

A macro step covers 8 env steps [t, t + 8). Its observation is the frame/text at t, its movement
actions are the 8 env-step actions, and its text action is the first utterance the solver emitted
during those 8 steps (`text_noop = 1` when it said nothing). Works with numpy and jax.numpy.
"""
from __future__ import annotations

import functools

import numpy as np

from playhouse_mjx import specs

MOVEMENT_KEYS = specs.MOVEMENT_KEYS


def macro_text(text, text_noop, xp=np):
  """text [..., 8, 25], text_noop [..., 8] -> (text [..., 25], text_noop [...]), first utterance."""
  said = text_noop == 0
  first = xp.argmax(said, axis=-1)
  any_said = xp.any(said, axis=-1)
  picked = xp.take_along_axis(text, first[..., None, None], axis=-2)[..., 0, :]
  picked = xp.where(any_said[..., None], picked, 0)
  return picked.astype(xp.int32), (1 - any_said.astype(xp.int32))


def batch_spec(batch_size: int, seq_len: int) -> dict:
  """name -> (shape, dtype) of one training batch (the format the agent consumes)."""
  B, K, M = batch_size, seq_len, specs.MACRO
  act = {
      k: ((B, K, M) + shape, np.int32)
      for k, (shape, _) in specs.ACTION_SPEC.items()
      if k in MOVEMENT_KEYS
  }
  act['text'] = ((B, K, specs.SOLVER_TEXT_LEN), np.int32)
  act['text_noop'] = ((B, K), np.int32)
  return {
      'obs': {
          'rgb': ((B, K) + specs.OBS_SPEC['rgb'][0], np.uint8),
          'text': ((B, K, specs.SETTER_TEXT_LEN), np.int32)
      },
      'action': act,
      'is_first': ((B, K), np.bool_),
      'mask': ((B, K), np.bool_)
  }


@functools.lru_cache(maxsize=None)
def _noop_values() -> dict:
  return {k: int(np.asarray(v).reshape(-1)[0]) for k, v in specs.noop_action().items()}


def empty_batch(batch_size: int, seq_len: int) -> dict:
  """A padding batch: zero observations, no-op actions, mask False."""
  spec = batch_spec(batch_size, seq_len)
  noop = _noop_values()

  def fill(path, sd):
    shape, dt = sd
    if path[0] == 'action':
      return np.full(shape, noop[path[1]], dt)
    return np.zeros(shape, dt)

  return {
      g: ({
          k: fill((g, k), v) for k, v in sub.items()
      } if isinstance(sub, dict) else fill((g,), sub)) for g, sub in spec.items()
  }
