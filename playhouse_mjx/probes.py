"""Scripted probe tasks: one templated instruction in a fresh house, a time limit, the judge's verdict.

A probe is an env config plus a forced prompt: `probe_config(name, base)` returns a copy of the
config with `probe = name`, one instruction per episode, `episode_steps` = the probe's time limit
(`instr_timeout` the same) and the drum/clear switches the probe needs. `Playhouse(cfg)` with such
a config gives probe episodes: `language.game.init_game` reads `cfg.probe`, restricts the setter to
the probe's variants, uses the variant's first (canonical) template and no politeness wrapper, and
`Game.n_success > 0` at the end of the episode is the probe's success.

  probe       variants (prompts.VARIANTS)                           time limit
  go          go_obj, go_furn                                        30 s
  lift        lift                                                   30 s
  position    position_on, position_in, position_near_obj/_furn     60 s
  color       color                                                  20 s
  count       count_house                                            40 s
  exist       exist_room, exist_on, exist_in, exist_house            30 s
  drum_color  color of the drum (enable_drum)                        20 s
  drum_lift   lift the drum (enable_drum)                            30 s
  clear       clear (enable_clear)                                   60 s
"""
from __future__ import annotations

import numpy as np

from playhouse_mjx import config as config_lib
from playhouse_mjx import specs
from playhouse_mjx.config import PROBE_NAMES, PROBES  # noqa: F401  (the table lives with the config)
from playhouse_mjx.language import prompts

PAPER_PROBES = ('go', 'lift', 'position', 'color', 'count', 'exist')  # Figure 3C

DRUM_PROBES = tuple(n for n, p in PROBES.items() if p.get('drum'))
CLEAR_PROBES = tuple(n for n, p in PROBES.items() if p.get('clear'))
PROBE_STEPS = np.array([int(p['seconds'] * specs.STEP_HZ) for p in PROBES.values()], np.int32)
VARIANT_MASKS = np.array(
    [[v in p['variants'] for v in prompts.VARIANT_NAMES] for p in PROBES.values()])


def check_probe(name: str) -> None:
  if name not in PROBES:
    raise ValueError(f'unknown probe {name!r}; valid probes: {", ".join(PROBE_NAMES)}')


def variant_mask(name: str) -> np.ndarray:
  """bool[len(VARIANTS)]: the setter variants a probe may use (all True for '' = no probe)."""
  if not name:
    return np.ones((len(prompts.VARIANT_NAMES),), bool)
  check_probe(name)
  return np.array([v in PROBES[name]['variants'] for v in prompts.VARIANT_NAMES])


def probe_steps(name: str) -> int:
  check_probe(name)
  return int(PROBES[name]['seconds'] * specs.STEP_HZ)


def probe_config(name: str, base=None):
  """A copy of `base` (default: default_config()) that makes `Playhouse` run probe `name`."""
  check_probe(name)
  cfg = (base if base is not None else config_lib.default_config()).copy_and_resolve_references()
  p = PROBES[name]
  steps = probe_steps(name)
  with cfg.unlocked():
    cfg.probe = name
    cfg.instr_per_episode = 1
    cfg.episode_steps = steps
    cfg.instr_timeout = steps
    cfg.clarify_prob = 0.0  # probes never ask for a clarification (the setter forces it too)
    if p.get('drum'):
      cfg.enable_drum = True
    if p.get('clear'):
      cfg.enable_clear = True
  return cfg


def group_config(names_, base=None):
  """One env config that serves every probe in `names_` (drum/clear switches, longest limit)."""
  for n in names_:
    check_probe(n)
  cfg = (base if base is not None else config_lib.default_config()).copy_and_resolve_references()
  steps = max(probe_steps(n) for n in names_)
  with cfg.unlocked():
    cfg.probe = ''
    cfg.instr_per_episode = 1
    cfg.episode_steps = steps
    cfg.instr_timeout = steps
    cfg.clarify_prob = 0.0  # probes never ask for a clarification (the setter forces it too)
    cfg.enable_drum = bool(cfg.enable_drum) or any(PROBES[n].get('drum') for n in names_)
    cfg.enable_clear = bool(cfg.enable_clear) or any(PROBES[n].get('clear') for n in names_)
  return cfg
