"""The scripted expert solver (our stand-in for the paper's human demonstrators).

Pure JAX, fixed shapes, vmappable; reads privileged state and emits contract actions.

  es = expert.init(state, cfg)                    # per episode (room/door graph precomputed)
  action, es = expert.act(es, state, key, cfg)    # one env step
  ex = expert.Expert(cfg); ex.init(state); ex.act(es, state, key)   # same, cfg bound

`cfg` defaults to `playhouse_mjx.default_config()`; the expert's knobs are the `expert_*` fields
of the config (see `playhouse_mjx/config.py`).
"""
from __future__ import annotations

import jax
import ml_collections

from playhouse_mjx.expert import policy
from playhouse_mjx.expert.policy import ExpertState
from playhouse_mjx.types import State


def _cfg(cfg):
  if cfg is None:
    from playhouse_mjx.config import default_config  # pylint: disable=g-import-not-at-top
    cfg = default_config()
  return cfg


def init(state: State, cfg: ml_collections.ConfigDict | None = None) -> ExpertState:
  """Expert memory for a fresh episode (`state` from `env.reset`)."""
  return policy.init(state, _cfg(cfg))


def act(estate: ExpertState,
        state: State,
        key: jax.Array,
        cfg: ml_collections.ConfigDict | None = None) -> tuple[dict, ExpertState]:
  """(action, estate): the expert's contract action for this step."""
  return policy.act(estate, state, key, _cfg(cfg))


class Expert:
  """The expert with its config bound: `init(state)`, `act(estate, state, key)`."""

  def __init__(self, cfg: ml_collections.ConfigDict | None = None):
    from playhouse_mjx import config as config_lib  # pylint: disable=g-import-not-at-top
    self.cfg = _cfg(cfg)
    config_lib.validate(self.cfg)

  def init(self, state: State) -> ExpertState:
    return policy.init(state, self.cfg)

  def act(self, estate: ExpertState, state: State, key: jax.Array) -> tuple[dict, ExpertState]:
    return policy.act(estate, state, key, self.cfg)


__all__ = ['Expert', 'ExpertState', 'init', 'act']
