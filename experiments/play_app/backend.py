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

import os

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs

ENVS = ('tiny', 'default', 'fake')
SOLVERS = ('expert', 'agent', 'human')


def as_action(a: dict) -> dict:
  """Any contract action -> numpy int32 fields, so every solver feeds the jitted step the same
  input types (a human taking over from the expert mid-game must not trigger a recompilation)."""
  return {k: np.asarray(a[k], np.int32).reshape(shape) for k, (shape, _) in specs.ACTION_SPEC.items()}


class PlayError(ValueError):
  """A bad command-line choice (names the option, its allowed values and how to fix it)."""


def make_env(env_name: str, episode_steps: int | None = None):
  """(env, cfg, is_fake) for --env (and --episode-steps, default: the config's)."""
  import playhouse_mjx as ph  # pylint: disable=g-import-not-at-top
  if env_name not in ENVS:
    raise PlayError(f'--env {env_name!r}: choose one of {", ".join(ENVS)}')
  if env_name == 'fake':
    from playhouse_mjx.datasets import fake  # pylint: disable=g-import-not-at-top
    cfg = fake.fake_config(episode_steps=episode_steps or 600)
    return fake.FakeEnv(cfg, fail_prob=0.0, instr_every=150), cfg, True
  from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
  cfg = ph.tiny_config() if env_name == 'tiny' else ph.default_config()
  if episode_steps is not None:
    if episode_steps < 1:
      raise PlayError(f'--episode-steps {episode_steps}: must be >= 1 (15 steps = 1 s)')
    cfg.episode_steps = int(episode_steps)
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


class AgentSolver:
  """A MIA checkpoint acting at 15 Hz: one observation every 8 steps, 8 movement actions each.

  `checkpoint_dir` is a run workdir: `config.json` (the experiment config, experiments/common.py)
  and Orbax checkpoints in `ckpt/` (mia_jax.checkpoint; the latest step is used). The actor is
  `mia_jax.make_actor(config)` for one environment; its utterance is emitted on the high-level
  step (the first of the 8).
  """
  name = 'agent'

  def __init__(self, checkpoint_dir: str, greedy: bool = False):
    if not checkpoint_dir or not os.path.isdir(checkpoint_dir):
      raise PlayError(f'--checkpoint {checkpoint_dir!r} is not a directory; give a run workdir '
                      '(the folder holding config.json and ckpt/)')
    path = os.path.join(checkpoint_dir, 'config.json')
    if not os.path.exists(path):
      raise PlayError(f'--checkpoint {checkpoint_dir!r} holds no config.json: not a run workdir')
    ckpt_dir = os.path.join(checkpoint_dir, 'ckpt')
    if not os.path.isdir(ckpt_dir):
      raise PlayError(f'--checkpoint {checkpoint_dir!r} holds no ckpt/ folder: train it first')
    from experiments import common  # pylint: disable=g-import-not-at-top
    import mia_jax  # pylint: disable=g-import-not-at-top
    from mia_jax import checkpoint as ckpt_lib  # pylint: disable=g-import-not-at-top
    with open(path) as f:
      self.config = common._from_json(f.read())  # pylint: disable=protected-access
    template = mia_jax.create_train_state(self.config, jax.random.PRNGKey(0))
    ck = ckpt_lib.Checkpointer(ckpt_dir, every=1, keep=1 << 30, use_async=False)
    try:
      if ck.latest_step() is None:
        raise PlayError(f'--checkpoint {checkpoint_dir!r}: ckpt/ holds no checkpoint yet')
      self.step = int(ck.latest_step())
      state, _ = ck.restore(template)
    finally:
      ck.close()
    self.params = state.params
    self.init_carry, act = mia_jax.make_actor(self.config)
    self._act = jax.jit(lambda p, c, o, k: act(p, c, o, k, greedy))
    self.carry, self.queue, self.first = None, None, False

  def reset(self, state) -> None:
    del state
    self.carry = jax.tree.map(lambda x: x[0], self.init_carry(1))
    self.queue = None

  def act(self, state, key) -> dict:
    i = int(state.t) % specs.MACRO
    if self.queue is None or i == 0:
      obs = {'rgb': state.obs['rgb'], 'text': state.obs['text']}
      acts, self.carry = self._act(self.params, self.carry, obs, key)
      self.queue, self.first, i = jax.device_get(acts), True, 0 if self.queue is None else i
    a = {k: np.asarray(self.queue[k][i] if k in specs.MOVEMENT_KEYS else self.queue[k], np.int32)
         for k in specs.ACTION_SPEC}
    if not self.first:  # the agent speaks on its high-level step only
      a['text_noop'] = np.asarray(1, np.int32)
      a['text'] = np.zeros_like(a['text'])
    self.first = False
    return a


class Backend:
  """Env + solver for one server (see module doc)."""

  def __init__(self, env_name: str = 'tiny', solver: str = 'expert', checkpoint: str | None = None,
               episode_steps: int | None = None):
    if solver not in SOLVERS:
      raise PlayError(f'solver {solver!r}: choose one of {", ".join(SOLVERS)}')
    self.env_name = env_name
    self.env, self.cfg, self.is_fake = make_env(env_name, episode_steps)
    self.reset = jax.jit(self.env.reset)
    self.step = jax.jit(self.env.step)
    self.step_human_setter = jax.jit(self._step_human_setter)
    if self.is_fake or not hasattr(self.env, 'render_human'):
      self.third_person = lambda s: np.kron(np.asarray(s.obs['rgb']), np.ones((3, 3, 1), np.uint8))
    else:
      self.third_person = jax.jit(self.env.render_human)
    if solver == 'agent':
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
  def set_instruction(state, ids: np.ndarray, grounded, new: bool = True):
    """The human's utterance becomes the active instruction (host side, fixed shapes/dtypes).

    `new=False` (the start of a human-setter episode) clears the scripted setter's first
    instruction without counting one.
    """
    g = state.game
    i32 = lambda x: jnp.asarray(np.asarray(x, np.int32))
    extra = g.extra
    if isinstance(extra, dict) and 'accept' in extra:
      extra = dict(extra, accept=i32(grounded.accept))
    game = g.replace(prompt=i32(grounded.prompt), args=i32(grounded.args), answer=i32(grounded.answer),
                     setter_text=i32(ids), t_instr=i32(0), dwell=i32(0),
                     n_instr=g.n_instr + 1 if new else g.n_instr,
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
    a = as_action(a)
    times['solver'] = time.time() - t
    t = time.time()
    if human_setter:
      from experiments.play_app import grounding  # pylint: disable=g-import-not-at-top
      g = grounding.Grounded(-1, [-1] * 4, -1, [-1] * 4, 'other', '')
      s1 = self.set_instruction(state, np.zeros((specs.SETTER_TEXT_LEN,), np.int32), g, new=False)
      s1 = self.set_instruction(s1, np.zeros((specs.SETTER_TEXT_LEN,), np.int32), g)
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
