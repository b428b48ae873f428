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

from playhouse_mjx import specs
from playhouse_mjx.language import prompts

PROBES = {
    'go': dict(variants=('go_obj', 'go_furn'), seconds=30),
    'lift': dict(variants=('lift',), seconds=30),
    'position': dict(variants=('position_on', 'position_in', 'position_near_obj',
                               'position_near_furn'), seconds=60),
    'color': dict(variants=('color',), seconds=20),
    'count': dict(variants=('count_house',), seconds=40),
    'exist': dict(variants=('exist_room', 'exist_on', 'exist_in', 'exist_house'), seconds=30),
    'drum_color': dict(variants=('color',), seconds=20, drum=True),
    'drum_lift': dict(variants=('lift',), seconds=30, drum=True),
    'clear': dict(variants=('clear',), seconds=60, clear=True),
}
PROBE_NAMES = tuple(PROBES)
PAPER_PROBES = ('go', 'lift', 'position', 'color', 'count', 'exist')  # Figure 3C


DRUM_PROBES = tuple(n for n, p in PROBES.items() if p.get('drum'))
CLEAR_PROBES = tuple(n for n, p in PROBES.items() if p.get('clear'))
PROBE_STEPS = np.array([int(p['seconds'] * specs.STEP_HZ) for p in PROBES.values()], np.int32)
VARIANT_MASKS = np.array([[v in p['variants'] for v in prompts.VARIANT_NAMES] for p in PROBES.values()])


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
  from playhouse_mjx import config as config_lib  # pylint: disable=g-import-not-at-top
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


def ensure_drum(key, state):
  """Turn one object into a drum when the house has none (drum probes need one).

  Picks the active object with the largest footprint (it stood on a spot at least that big),
  swaps its category to the drum's and re-seats it on the same support height.
  """
  import jax  # pylint: disable=g-import-not-at-top
  import jax.numpy as jnp  # pylint: disable=g-import-not-at-top
  from playhouse_mjx import catalogue  # pylint: disable=g-import-not-at-top
  from playhouse_mjx.language import names  # pylint: disable=g-import-not-at-top
  del key
  ob = state.objects
  has = (ob.mask & (ob.category == names.DRUM)).any()
  foot = jnp.asarray(catalogue.OBJ_FOOT)[ob.category]
  o = jnp.argmax(jnp.where(ob.mask, foot, -1.0))
  dh = jnp.asarray(catalogue.OBJ_HALF, jnp.float32)[names.DRUM]
  bottom = ob.pos[o, 2] - ob.half[o, 2]
  new = ob.replace(category=ob.category.at[o].set(names.DRUM), half=ob.half.at[o].set(dh),
                   pos=ob.pos.at[o, 2].set(bottom + dh[2]))
  objects = jax.tree.map(lambda a, b: jnp.where(has | ~ob.mask.any(), a, b), ob, new)
  return state.replace(objects=objects)


def reset_probe(env, key, probe_id):
  """env.reset(key), then the probe's house fix-ups and forced instruction (probe_id may be traced)."""
  import jax  # pylint: disable=g-import-not-at-top
  import jax.numpy as jnp  # pylint: disable=g-import-not-at-top
  from playhouse_mjx.language import game as game_lib  # pylint: disable=g-import-not-at-top
  k_env, k_drum, k_game = jax.random.split(key, 3)
  state = env.reset(k_env)
  if env.cfg.get('enable_drum', False):
    drum_ids = jnp.asarray([PROBE_NAMES.index(d) for d in DRUM_PROBES])
    fixed = ensure_drum(k_drum, state)
    state = jax.tree.map(lambda a, b: jnp.where(jnp.isin(probe_id, drum_ids), a, b), fixed, state)
    if env.cfg.render_every_step:
      state = state.replace(obs={**state.obs, 'rgb': env.render(state)})
  game = game_lib.init_game(k_game, state, env.cfg, probe_id=probe_id)
  return state.replace(game=game, obs={**state.obs, 'text': game.setter_text})


def group_config(names_, base=None):
  """One env config that serves every probe in `names_` (drum/clear switches, longest limit)."""
  from playhouse_mjx import config as config_lib  # pylint: disable=g-import-not-at-top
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
    cfg.enable_drum = bool(cfg.get('enable_drum', False)) or any(PROBES[n].get('drum') for n in names_)
    cfg.enable_clear = bool(cfg.get('enable_clear', False)) or any(PROBES[n].get('clear') for n in names_)
  return cfg
