"""Episode subsets for the experiments: data fractions, base data, transfer sets in hours of play.

All functions take the per-episode table (`writer.episode_table(path)`: one dict per record, in
record order, with `num_steps`, `prompts`, `has_drum`) and return sorted record indices for
`Loader(episodes=...)`. Subsets are prefixes of one seeded permutation, so they are nested: the
1/16 subset is inside the 1/8 one, the 1 h transfer set inside the 2 h one, and so on.
"""
from __future__ import annotations

import numpy as np

from playhouse_mjx import specs

FRACTIONS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)  # the paper's data-scaling sizes (Figure 4)
TRANSFER_HOURS = (1, 2, 4, 8, 12, 16)  # hours of play (Figure 5)
TRANSFER_KINDS = ('drum', 'clear')


def _perm(n: int, seed: int) -> np.ndarray:
  return np.random.default_rng([seed, 0x5EED]).permutation(n)


def hours(table: list[dict], idx=None) -> float:
  """Hours of play (15 steps/s) in the given episodes (all when idx is None)."""
  idx = range(len(table)) if idx is None else idx
  return sum(table[int(i)]['num_steps'] for i in idx) / specs.STEP_HZ / 3600.0


def is_base(ep: dict) -> bool:
  """Base data: no drum in the house and no 'clear' instruction."""
  return not ep['has_drum'] and 'clear' not in ep['prompts']


def base(table: list[dict]) -> np.ndarray:
  return np.array([i for i, ep in enumerate(table) if is_base(ep)], np.int64)


def fraction(indices, frac: float, seed: int = 0) -> np.ndarray:
  """The first round(frac * n) of a seeded permutation of `indices` (nested across fractions)."""
  indices = np.asarray(indices, np.int64)
  if not 0.0 < frac <= 1.0:
    raise ValueError(f'frac must be in (0, 1], got {frac} (the paper uses {FRACTIONS})')
  n = max(1, int(round(frac * indices.size))) if indices.size else 0
  return np.sort(indices[_perm(indices.size, seed)[:n]])


def transfer_candidates(table: list[dict], kind: str) -> np.ndarray:
  if kind == 'drum':
    return np.array([i for i, ep in enumerate(table) if ep['has_drum']], np.int64)
  if kind == 'clear':
    return np.array([i for i, ep in enumerate(table) if 'clear' in ep['prompts']], np.int64)
  raise ValueError(f'transfer kind must be one of {TRANSFER_KINDS}, got {kind!r}')


def transfer(table: list[dict], kind: str, hours_of_play: float, seed: int = 0) -> np.ndarray:
  """The smallest seeded-permutation prefix of `kind` episodes with >= hours_of_play of play."""
  cand = transfer_candidates(table, kind)
  if hours_of_play <= 0:
    raise ValueError(f'hours_of_play must be > 0, got {hours_of_play}')
  order = cand[_perm(cand.size, seed)]
  cum = np.cumsum([table[int(i)]['num_steps'] for i in order]) / specs.STEP_HZ / 3600.0
  if cum.size == 0 or cum[-1] < hours_of_play - 1e-9:
    have = float(cum[-1]) if cum.size else 0.0
    flag = '--drum' if kind == 'drum' else '--clear'
    raise ValueError(f'only {have:.3f} h of {kind!r} episodes ({cand.size} episodes), asked for '
                     f'{hours_of_play} h; generate more with `generate ... {flag}`')
  n = int(np.searchsorted(cum, hours_of_play - 1e-9)) + 1
  return np.sort(order[:n])


def mixed(table: list[dict], kind: str, hours_of_play: float, seed: int = 0) -> np.ndarray:
  """Base data plus a transfer set (the co-training mix of the transfer experiments)."""
  return np.union1d(base(table), transfer(table, kind, hours_of_play, seed))
