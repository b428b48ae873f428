"""The Playhouse environment API (MuJoCo-Playground style): pure reset/step on a State pytree.

    env = Playhouse(cfg)                 # validates a locked copy of cfg (ValueError naming the field)
    state = env.reset(key)               # same key -> same house and episode, bit for bit
    state = env.step(state, action)      # one 1/15 s step; renders obs['rgb'] if render_every_step
    state = env.macro_step(state, acts)  # 8 steps (leading axis specs.MACRO), renders once

All methods are pure and jit-/vmap-able. Out-of-range actions are clipped (`specs.clip_action`);
an action with a field missing, of another shape or not integer raises ValueError at trace time.
The language game (`playhouse_mjx.language.game`) is called at the end of reset (`init_game`) and
after physics on every step (`step_game`); its reward becomes `state.reward`. Physics is
`cfg.physics`: 'kinematic' (`physics.py`) or 'mjx' (`physics_mjx.py`), chosen in `physics_step`.
"""
from __future__ import annotations

from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections

from playhouse_mjx import config as config_lib
from playhouse_mjx import house as house_lib
from playhouse_mjx import physics
from playhouse_mjx import render as render_lib
from playhouse_mjx import specs
from playhouse_mjx import types
from playhouse_mjx.language import game as game_lib


def physics_step(cfg):
  """The physics backend's `step(house, objects, solver, setter, action, cfg)` for cfg.physics.

  The only place that looks at `cfg.physics`: both backends take and return the same pytrees
  (`physics.step`'s contract), so nothing above the physics branches on it. 'mjx' is imported
  only when asked for (it pulls in MuJoCo).
  """
  if cfg.physics == 'mjx':
    from playhouse_mjx import physics_mjx  # pylint: disable=g-import-not-at-top
    physics_mjx.template(cfg)  # build (and cache) the MuJoCo model once, outside any trace
    return physics_mjx.step
  return physics.step


class Playhouse:
  """The multi-room Playhouse. `game` overrides the language-game module (tests use stand-ins)."""

  def __init__(self,
               cfg: ml_collections.ConfigDict | None = None,
               game: ModuleType | Any | None = None):
    cfg = config_lib.default_config() if cfg is None else cfg.copy_and_resolve_references()
    config_lib.validate(cfg)
    cfg.lock()  # its own copy, locked: a misspelt field raises instead of reading a default
    self.cfg = cfg
    self.game = game_lib if game is None else game
    self.sizes = house_lib.sizes(cfg)
    self._physics_step = physics_step(cfg)

  # --- specs ----------------------------------------------------------------------------------
  @property
  def observation_spec(self) -> dict:
    """name -> (shape, dtype) of state.obs."""
    return dict(specs.OBS_SPEC)

  @property
  def action_spec(self) -> dict:
    """name -> (shape, number of values) of an action (all int32)."""
    return dict(specs.ACTION_SPEC)

  def noop_action(self, batch_shape: tuple[int, ...] = ()) -> dict:
    return specs.noop_action(batch_shape)

  # --- dynamics -------------------------------------------------------------------------------
  def reset(self, key: jax.Array) -> types.State:
    cfg = self.cfg
    k_house, k_game, k_next = jax.random.split(key, 3)
    house, objects, solver, setter, obj_surf = house_lib.generate(k_house, cfg)
    game = self.game.empty_game()
    rgb = render_lib.render_solver(house, objects, solver, setter, cfg)
    state = types.State(house=house,
                        objects=objects,
                        solver=solver,
                        setter=setter,
                        game=game,
                        obs={
                            'rgb': rgb,
                            'text': game.setter_text
                        },
                        reward=jnp.zeros((), jnp.float32),
                        done=jnp.zeros((), bool),
                        t=jnp.zeros((), jnp.int32),
                        key=k_next,
                        metrics=self._zero_metrics(),
                        info={'reset_surface': obj_surf})
    game = self.game.init_game(k_game, state, cfg)
    return state.replace(game=game, obs={'rgb': rgb, 'text': game.setter_text})

  def _zero_metrics(self):
    return {
        'grabbed': jnp.zeros((), bool),
        'released': jnp.zeros((), bool),
        'holding': jnp.zeros((), bool),
        'n_falling': jnp.zeros((), jnp.int32),
        'speed': jnp.zeros((), jnp.float32)
    }

  def _physics_and_game(self, state: types.State, action: dict) -> types.State:
    cfg = self.cfg
    action = specs.clip_action(action)
    objects, solver, metrics = self._physics_step(state.house, state.objects, state.solver,
                                                  state.setter, action, cfg)
    key, k_game = jax.random.split(state.key)
    t = state.t + 1
    state = state.replace(objects=objects, solver=solver, t=t, key=key, metrics=metrics)
    game, reward = self.game.step_game(state.game, state, action, k_game, cfg)
    return state.replace(game=game,
                         reward=jnp.asarray(reward, jnp.float32),
                         done=t >= cfg.episode_steps,
                         obs={
                             'rgb': state.obs['rgb'],
                             'text': game.setter_text
                         })

  def step(self, state: types.State, action: dict[str, jax.Array]) -> types.State:
    """One env step. Renders obs['rgb'] unless cfg.render_every_step is False."""
    specs.check_fields(action, specs.ACTION_SPEC, (), 'action',
                       'one env step (vmap env.step over a batch of states and actions)')
    state = self._physics_and_game(state, action)
    if self.cfg.render_every_step:
      state = state.replace(obs={'rgb': self.render(state), 'text': state.obs['text']})
    return state

  def macro_step(self, state: types.State, actions: dict[str, jax.Array]) -> types.State:
    """specs.MACRO steps (every action field has a leading axis of 8), rendering once at the end.

    The returned state's reward is the sum of the 8 rewards; done is set if any step ended it.
    """
    specs.check_fields(actions, specs.ACTION_SPEC, (specs.MACRO,), 'actions',
                       f'a macro step (a leading axis of {specs.MACRO}, one action per env step)')

    def body(s, a):
      s = self._physics_and_game(s, a)
      return s, (s.reward, s.done)

    state, (rewards, dones) = jax.lax.scan(body, state, actions, length=specs.MACRO)
    return state.replace(reward=jnp.sum(rewards),
                         done=jnp.any(dones),
                         obs={
                             'rgb': self.render(state),
                             'text': state.obs['text']
                         })

  # --- cameras --------------------------------------------------------------------------------
  def render(self, state: types.State) -> jax.Array:
    """The solver's 96x72 view u8[72, 96, 3]."""
    return render_lib.render(state, self.cfg)

  def render_human(self, state: types.State, mode: str | None = None) -> jax.Array:
    """A larger view for people, u8[*cfg.human_view, 3] ('chase' or 'top')."""
    return render_lib.render_human(state, self.cfg, mode)
