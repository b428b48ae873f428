"""The env and the automatic solver behind a play session, jitted and compiled once at start.

`Backend(env_name, solver, checkpoint)`:
  reset(key) -> state                      jit(env.reset)
  step(state, action) -> state             jit(env.step)                   (scripted setter)
  step_human_setter(state, action)         jit: env.step with the setter's fields frozen to what
                                           the human said, judged by the scripted judge
  set_instruction(state, ids, grounded)    host side: a human utterance becomes the game's
                                           instruction (same shapes/dtypes: no recompilation)
  third_person(state) -> u8[H, W, 3]       jit(env.render_human)
  solver: ExpertSolver | AgentSolver | None (human)
`warmup(human_setter)` runs every function once so nothing compiles during play.

`env_name` 'tiny' / 'default' build `playhouse_mjx.env.Playhouse`; 'fake' uses the dataset tests'
FakeEnv/FakeExpert (same interfaces, no house: instant compile, for tests and UI work). The
third-person view of the fake is the first-person view scaled up.
"""
from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs

ENVS = ('tiny', 'default', 'fake')
SOLVERS = ('expert', 'agent', 'human')


class PlayError(ValueError):
  """A bad command-line choice (names the option, its allowed values and how to fix it)."""


def make_env(env_name: str):
  """(env, cfg, is_fake) for --env."""
  import playhouse_mjx as ph  # pylint: disable=g-import-not-at-top
  if env_name not in ENVS:
    raise PlayError(f'--env {env_name!r}: choose one of {", ".join(ENVS)}')
  if env_name == 'fake':
    from playhouse_mjx.datasets import fake  # pylint: disable=g-import-not-at-top
    cfg = fake.fake_config(episode_steps=600)
    return fake.FakeEnv(cfg, fail_prob=0.0, instr_every=150), cfg, True
  from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
  cfg = ph.tiny_config() if env_name == 'tiny' else ph.default_config()
  return Playhouse(cfg), cfg, False


class ExpertSolver:
  """The scripted expert acting every step (privileged state; needs grounded instructions)."""
  name = 'expert'

  def __init__(self, cfg, is_fake: bool):
    if is_fake:
      from playhouse_mjx.datasets.fake import FakeExpert  # pylint: disable=g-import-not-at-top
      ex = FakeExpert
    else:
      from playhouse_mjx import expert  # pylint: disable=g-import-not-at-top
      ex = expert.Expert(cfg)
    self._init, self._act = jax.jit(ex.init), jax.jit(ex.act)
    self.es = None

  def reset(self, state) -> None:
    self.es = self._init(state)

  def act(self, state, key) -> dict:
    a, self.es = self._act(self.es, state, key)
    return a


def _find(module, names):
  for n in names:
    fn = getattr(module, n, None)
    if callable(fn):
      return fn
  return None


class AgentSolver:
  """A MIA checkpoint acting at 15 Hz: one observation every 8 steps, 8 movement actions each.

  Built against `mia_jax`'s actor interface: `make_actor(config) -> (init_carry(batch), act(params,
  carry, obs, key) -> (actions, carry))`, movement fields with a leading axis of 8, and the
  params restored from the run workdir's checkpoints (`mia_jax.checkpoint`).
  """
  name = 'agent'

  def __init__(self, checkpoint_dir: str):
    if not checkpoint_dir or not os.path.isdir(checkpoint_dir):
      raise PlayError(f'--checkpoint {checkpoint_dir!r} is not a directory; give a run workdir '
                      '(the folder holding config.json and the checkpoints)')
    path = os.path.join(checkpoint_dir, 'config.json')
    if not os.path.exists(path):
      raise PlayError(f'--checkpoint {checkpoint_dir!r} holds no config.json: not a run workdir')
    from experiments import common  # pylint: disable=g-import-not-at-top
    with open(path) as f:
      self.config = common._from_json(f.read())  # pylint: disable=protected-access
    try:
      import mia_jax  # pylint: disable=g-import-not-at-top
      from mia_jax import checkpoint as ckpt  # pylint: disable=g-import-not-at-top
    except ImportError as e:
      raise PlayError(f'--checkpoint needs mia_jax.checkpoint, which is not importable ({e})') from e
    make_actor = getattr(mia_jax, 'make_actor', None)
    if make_actor is None:
      try:
        from mia_jax import actor as actor_mod  # pylint: disable=g-import-not-at-top
        make_actor = actor_mod.make_actor
      except (ImportError, AttributeError) as e:
        raise PlayError(f'--checkpoint needs mia_jax.make_actor (or mia_jax.actor.make_actor): {e}') from e
    restore = _find(ckpt, ('restore_params', 'load_params', 'restore_latest', 'restore'))
    if restore is None:
      raise PlayError('mia_jax.checkpoint has no restore_params/load_params/restore function')
    params = restore(checkpoint_dir)
    if isinstance(params, tuple):
      params = params[0]
    self.params = getattr(params, 'params', params)
    self.init_carry, act = make_actor(self.config)
    self._act = jax.jit(act)
    self.carry, self.queue = None, None

  def reset(self, state) -> None:
    del state
    self.carry, self.queue = self.init_carry(1), None

  def act(self, state, key) -> dict:
    i = int(state.t) % specs.MACRO
    if self.queue is None or i == 0:
      obs = {k: jnp.asarray(state.obs[k])[None] for k in ('rgb', 'text')}
      acts, self.carry = self._act(self.params, self.carry, obs, key)
      self.queue = jax.device_get(acts)
      self.first = True
    a = {}
    for k, (shape, _) in specs.ACTION_SPEC.items():
      v = np.asarray(self.queue[k])
      v = v[0] if v.ndim > len(shape) and v.shape[0] == 1 else v  # drop the batch axis
      if k in specs.MOVEMENT_KEYS and v.ndim > len(shape):
        v = v[i]
      a[k] = v.astype(np.int32)
    if not self.first:  # the agent speaks on its high-level step only
      a['text_noop'] = np.asarray(1, np.int32)
    self.first = False
    return a


class Backend:
  """Env + solver for one server (see module doc)."""

  def __init__(self, env_name: str = 'tiny', solver: str = 'expert', checkpoint: str | None = None):
    if solver not in SOLVERS:
      raise PlayError(f'solver {solver!r}: choose one of {", ".join(SOLVERS)}')
    self.env_name = env_name
    self.env, self.cfg, self.is_fake = make_env(env_name)
    self.reset = jax.jit(self.env.reset)
    self.step = jax.jit(self.env.step)
    self.step_human_setter = jax.jit(self._step_human_setter)
    if self.is_fake or not hasattr(self.env, 'render_human'):
      self.third_person = lambda s: np.kron(np.asarray(s.obs['rgb']), np.ones((3, 3, 1), np.uint8))
    else:
      self.third_person = jax.jit(self.env.render_human)
    if solver == 'agent' or checkpoint:
      self.solver = AgentSolver(checkpoint)
    elif solver == 'expert':
      self.solver = ExpertSolver(self.cfg, self.is_fake)
    else:
      self.solver = None
    self.solver_name = 'human' if self.solver is None else (
        f'agent:{checkpoint}' if isinstance(self.solver, AgentSolver) else 'expert')

  # --- the human setter's game ------------------------------------------------------------------
  def _judge(self, game, state, action):
    if self.is_fake or state.house is None:
      return jnp.zeros((), bool)
    from playhouse_mjx.language import judge  # pylint: disable=g-import-not-at-top
    if not isinstance(game.extra, dict) or 'accept' not in game.extra:
      acc = jnp.full((4,), -1, jnp.int32).at[0].set(game.answer)
      extra = dict(game.extra or {}, accept=acc)
      game = game.replace(extra=extra)
    holds, _ = judge.condition(game, state, action)
    dwell = jnp.asarray(judge.DWELL)[jnp.clip(game.prompt, 0, len(judge.DWELL) - 1)]
    return holds, dwell

  def _step_human_setter(self, state, action):
    """env.step, then the setter's fields put back to what the human said; scripted judge on it."""
    g0 = state.game
    nxt = self.env.step(state, action)
    action = specs.clip_action(action)
    said = action['text_noop'] == 0
    solver_text = jnp.where(said, action['text'], g0.solver_text)
    judged = self._judge(g0, nxt, action)
    if isinstance(judged, tuple):
      holds, need = judged
      dwell = jnp.where(holds, g0.dwell + 1, 0)
      hit = (g0.prompt >= 0) & ~g0.success & (dwell >= need)
    else:
      dwell, hit = g0.dwell, jnp.zeros((), bool)
    game = g0.replace(solver_text=solver_text, t_instr=g0.t_instr + 1, dwell=dwell,
                      success=g0.success | hit, n_success=g0.n_success + hit.astype(jnp.int32))
    return nxt.replace(game=game, reward=hit.astype(jnp.float32),
                       obs={'rgb': nxt.obs['rgb'], 'text': g0.setter_text})

  @staticmethod
  def set_instruction(state, ids: np.ndarray, grounded):
    """The human's utterance becomes the active instruction (host side, fixed shapes/dtypes)."""
    g = state.game
    i32 = lambda x: jnp.asarray(np.asarray(x, np.int32))
    extra = g.extra
    if isinstance(extra, dict) and 'accept' in extra:
      extra = dict(extra, accept=i32(grounded.accept))
    game = g.replace(prompt=i32(grounded.prompt), args=i32(grounded.args), answer=i32(grounded.answer),
                     setter_text=i32(ids), t_instr=i32(0), dwell=i32(0), n_instr=g.n_instr + 1,
                     success=jnp.asarray(np.asarray(False)), extra=extra)
    return state.replace(game=game, obs={'rgb': state.obs['rgb'], 'text': i32(ids)})

  # --- start-up ----------------------------------------------------------------------------------
  def warmup(self, human_setter: bool, key=None) -> dict:
    """Compile everything once (reset, the step the mode uses, the solver, the third-person view)."""
    import time  # pylint: disable=g-import-not-at-top
    key = jax.random.PRNGKey(0) if key is None else key
    times = {}
    t = time.time()
    state = jax.block_until_ready(self.reset(key))
    times['reset'] = time.time() - t
    t = time.time()
    a = specs.noop_action()
    if self.solver is not None:
      self.solver.reset(state)
      a = self.solver.act(state, key)
      jax.block_until_ready(a)
    times['solver'] = time.time() - t
    t = time.time()
    if human_setter:
      from experiments.play_app import grounding  # pylint: disable=g-import-not-at-top
      g = grounding.Grounded(-1, [-1] * 4, -1, [-1] * 4, 'other', '')
      s1 = self.set_instruction(state, np.zeros((specs.SETTER_TEXT_LEN,), np.int32), g)
      jax.block_until_ready(self.step_human_setter(s1, a))
      if not self.is_fake:
        grounding.scene_facts(state)
    else:
      jax.block_until_ready(self.step(state, a))
    times['step'] = time.time() - t
    t = time.time()
    np.asarray(self.third_person(state))
    times['third_person'] = time.time() - t
    return times


def read_json(path: str) -> dict:
  with open(path) as f:
    return json.load(f)
