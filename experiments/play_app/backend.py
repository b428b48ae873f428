"""The env and the automatic solver behind a play session, jitted and compiled once at start.

`Backend(env_name, solver, checkpoint)`:
  tick(aux, state, scarry, key, human_action, use_human, human_setter=...)
      -> (next state, next solver carry, record)
                                           ONE jitted call per live step: the solver's action
                                           (expert / agent, or the human's when use_human), the
                                           env step (or the human-setter step) and the recorder's
                                           step record plus what the host loop needs (`record`),
                                           so a tick is one dispatch and one device->host copy
  reset(key) -> state                      jit(env.reset)
  step(state, action) -> state             jit(env.step)                   (scripted setter)
  step_human_setter(state, action)         jit: env.step with the setter's fields frozen to what
                                           the human said, judged by the scripted judge
  set_instruction(state, ids, grounded)    host side: a human utterance becomes the game's
                                           instruction (same shapes/dtypes: no recompilation)
  third_person(state) -> u8[H, W, 3]       jit(env.render_human) at `third_person_size`
  third_person_jpeg(state) -> bytes        that view as a JPEG, from a low-priority child process
                                           on a CPU (viewer.ViewProcess: it must not share the
                                           step's XLA threads), else in the calling thread
  solver: ExpertSolver | AgentSolver | None (human)
`warmup(human_setter)` compiles reset, the tick, the solver's init and the third-person view
once, so nothing compiles during play. `step`, `step_human_setter` and `solver.act` are the
per-call reference the tick is tested against (compiled only if called).

`env_name` 'tiny' / 'default' build `playhouse_mjx.env.Playhouse`; 'fake' uses the dataset tests'
FakeEnv/FakeExpert (same interfaces, no house: instant compile, for tests and UI work). The
third-person view of the fake is the first-person view scaled up.
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from experiments.play_app import recorder as recorder_lib
from experiments.play_app import viewer
# The env builders live in envs.py (the view's child process needs them without the backend);
# re-exported here for the server, play.py and the tests.
from experiments.play_app.envs import ENVS, PlayError, make_env, third_person_fn  # noqa: F401
from playhouse_mjx import specs

SOLVERS = ('expert', 'agent', 'human')


def as_action(a: dict) -> dict:
  """Any contract action -> numpy int32 fields, so every solver feeds the jitted step the same
  input types (a human taking over from the expert mid-game must not trigger a recompilation)."""
  return {
      k: np.asarray(a[k], np.int32).reshape(shape) for k, (shape, _) in specs.ACTION_SPEC.items()
  }


def as_action_jnp(a: dict) -> dict:
  """`as_action` inside jit (int32, contract shapes)."""
  return {
      k: jnp.asarray(a[k], jnp.int32).reshape(shape) for k, (shape, _) in specs.ACTION_SPEC.items()
  }


def commit(tree):
  """Every array of `tree` committed to the default device. The tick's outputs are committed
  and restored checkpoints are too; an uncommitted input (a fresh reset, a host-made instruction)
  would be a new jit signature, i.e. a recompile (seconds) in the middle of play."""
  return jax.device_put(tree, jax.devices()[0])


def view_signature(state) -> jax.Array:
  """f32[n]: everything the third-person view depends on within an episode (avatars, objects);
  the server skips re-rendering it while this is unchanged (a still scene)."""
  parts = [
      state.solver.pos, state.solver.yaw, state.solver.pitch, state.solver.held, state.setter.pos,
      state.setter.yaw
  ]
  if state.objects is not None:
    parts += [state.objects.pos, state.objects.quat, state.objects.mask]
  return jnp.concatenate([jnp.ravel(jnp.asarray(x, jnp.float32)) for x in parts])


class ExpertSolver:
  """The scripted expert acting every step (privileged state; needs grounded instructions).

  Pure form for the fused tick: `init_carry(state) -> carry`, `act_pure(aux, carry, state, key)
  -> (action, carry)` with `aux()` None; `reset`/`act` keep the carry here (reference path).
  """
  name = 'expert'

  def __init__(self, cfg, is_fake: bool):
    if is_fake:
      from playhouse_mjx.datasets.fake import FakeExpert  # pylint: disable=g-import-not-at-top
      ex = FakeExpert
    else:
      from playhouse_mjx import expert  # pylint: disable=g-import-not-at-top
      ex = expert.Expert(cfg)
    self._ex = ex
    self.init_carry = jax.jit(ex.init)
    self._act = jax.jit(ex.act)
    self.es = None

  def aux(self):
    return None

  def act_pure(self, aux, es, state, key):
    del aux
    a, es = self._ex.act(es, state, key)
    return as_action_jnp(a), es

  def reset(self, state) -> None:
    self.es = self.init_carry(state)

  def act(self, state, key) -> dict:
    a, self.es = self._act(self.es, state, key)
    return a


class AgentSolver:
  """A MIA checkpoint acting at 15 Hz: one observation every 8 steps, 8 movement actions each.

  `checkpoint_dir` is a run workdir: `config.json` (the experiment config, experiments/common.py)
  and Orbax checkpoints in `ckpt/` (mia_jax.checkpoint; the latest step is used). The actor is
  `mia_jax.make_actor(config)` for one environment; its utterance is emitted on the high-level
  step (the first of the 8). `from_params(config, params)` skips the checkpoint (benchmarks,
  tests with random weights).

  Pure form for the fused tick: the carry is {actor carry, queue of 8 actions, has_queue}; on a
  high-level step (t % 8 == 0, or no queue yet) the actor runs under `lax.cond`, otherwise the
  queued action of this step is used, exactly as `act` (the reference path) does on the host.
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
      config = common.config_from_json(f.read())
    template = mia_jax.create_train_state(config, jax.random.PRNGKey(0))
    ck = ckpt_lib.Checkpointer(ckpt_dir, every=1, keep=1 << 30, use_async=False)
    try:
      if ck.latest_step() is None:
        raise PlayError(f'--checkpoint {checkpoint_dir!r}: ckpt/ holds no checkpoint yet')
      self.step = int(ck.latest_step())
      state, _ = ck.restore(template)
    finally:
      ck.close()
    self._setup(config, state.params, greedy)

  @classmethod
  def from_params(cls, config, params, greedy: bool = False) -> 'AgentSolver':
    self = cls.__new__(cls)
    self.step = None
    self._setup(config, params, greedy)
    return self

  def _setup(self, config, params, greedy: bool) -> None:
    import mia_jax  # pylint: disable=g-import-not-at-top
    self.config, self.params = config, commit(params)
    self._init_actor, act = mia_jax.make_actor(config)
    self._actor = lambda p, c, o, k: act(p, c, o, k, greedy)
    self._act = jax.jit(self._actor)
    self.carry, self.queue, self.first = None, None, False

  def init_carry(self, state) -> dict:
    del state
    carry = jax.tree.map(lambda x: x[0], self._init_actor(1))
    queue = jax.tree.map(
        lambda x: jnp.zeros(x.shape, x.dtype),
        jax.eval_shape(self._actor, self.params, carry, self._obs_spec(), jax.random.PRNGKey(0))[0])
    return {'carry': carry, 'queue': queue, 'has_queue': jnp.zeros((), bool)}

  @staticmethod
  def _obs_spec():
    return {
        'rgb': jax.ShapeDtypeStruct((specs.IMG_H, specs.IMG_W, 3), jnp.uint8),
        'text': jax.ShapeDtypeStruct((specs.SETTER_TEXT_LEN,), jnp.int32)
    }

  def aux(self):
    return self.params

  def act_pure(self, params, sc, state, key):
    i = state.t % specs.MACRO
    fresh = (i == 0) | ~sc['has_queue']
    obs = {'rgb': state.obs['rgb'], 'text': state.obs['text']}
    queue, carry = jax.lax.cond(fresh, lambda: self._actor(params, sc['carry'], obs, key), lambda:
                                (sc['queue'], sc['carry']))
    i = jnp.where(fresh, 0, i)
    a = {k: queue[k][i] if k in specs.MOVEMENT_KEYS else queue[k] for k in specs.ACTION_SPEC}
    a = as_action_jnp(a)
    a['text_noop'] = jnp.where(fresh, a['text_noop'], 1)  # it speaks on its high-level step only
    a['text'] = jnp.where(fresh, a['text'], 0)
    return a, {'carry': carry, 'queue': queue, 'has_queue': jnp.ones((), bool)}

  def reset(self, state) -> None:
    del state
    self.carry = jax.tree.map(lambda x: x[0], self._init_actor(1))
    self.queue = None

  def act(self, state, key) -> dict:
    i = int(state.t) % specs.MACRO
    if self.queue is None or i == 0:
      obs = {'rgb': state.obs['rgb'], 'text': state.obs['text']}
      acts, self.carry = self._act(self.params, self.carry, obs, key)
      self.queue, self.first, i = jax.device_get(acts), True, 0 if self.queue is None else i
    a = {
        k: np.asarray(self.queue[k][i] if k in specs.MOVEMENT_KEYS else self.queue[k], np.int32)
        for k in specs.ACTION_SPEC
    }
    if not self.first:  # the agent speaks on its high-level step only
      a['text_noop'] = np.asarray(1, np.int32)
      a['text'] = np.zeros_like(a['text'])
    self.first = False
    return a


def parse_size(text: str) -> tuple[int, int]:
  """'HxW' (e.g. '120x160') -> (H, W); PlayError naming --third-person-size otherwise."""
  try:
    h, w = (int(x) for x in str(text).lower().split('x'))
  except ValueError:
    h = w = 0
  if not (8 <= h <= 1080 and 8 <= w <= 1920):
    raise PlayError(f'--third-person-size {text!r}: give HxW with 8 <= H <= 1080, 8 <= W <= 1920, '
                    'e.g. 120x160')
  return h, w


VIEW_WORKERS = ('auto', 'process', 'thread')


class Backend:
  """Env + solver for one server (see module doc).

  `third_person_size` (H, W) of the people's view; None = the env config's `human_view` (its cost
  grows with the pixel count: a smaller one leaves more CPU to the game on a slow machine).
  `agent` gives a ready AgentSolver (random weights in benchmarks) instead of a checkpoint.
  `third_person_worker`: 'process' renders the view in a child process (viewer.py), 'thread' in
  the caller; 'auto' = process for a real house on a CPU. Call `close()` to stop the child.
  """

  def __init__(self,
               env_name: str = 'tiny',
               solver: str = 'expert',
               checkpoint: str | None = None,
               episode_steps: int | None = None,
               third_person_size: tuple[int, int] | None = None,
               agent: AgentSolver | None = None,
               third_person_worker: str = 'auto'):
    if solver not in SOLVERS:
      raise PlayError(f'solver {solver!r}: choose one of {", ".join(SOLVERS)}')
    if third_person_worker not in VIEW_WORKERS:
      raise PlayError(f'--third-person-worker {third_person_worker!r}: choose one of '
                      f'{", ".join(VIEW_WORKERS)}')
    self.env_name = env_name
    self.env, self.cfg, self.is_fake = make_env(env_name, episode_steps)
    reset = jax.jit(self.env.reset)
    self.reset = lambda key: commit(reset(key))
    self.step = jax.jit(self.env.step)
    self.step_human_setter = jax.jit(self._step_human_setter)
    self.tick = jax.jit(self._tick, static_argnames=('human_setter',))
    self.third_person_size = tuple(third_person_size or self.cfg.human_view)
    self.third_person = third_person_fn(self.env, self.cfg, self.is_fake, self.third_person_size)
    if third_person_worker == 'auto':
      third_person_worker = 'thread' if self.is_fake or jax.default_backend(
      ) != 'cpu' else 'process'
    self.view = None
    if third_person_worker == 'process':
      self.view = viewer.ViewProcess(env_name, episode_steps, self.third_person_size)
    self.third_person_worker = third_person_worker
    if solver == 'agent':
      self.solver = agent if agent is not None else AgentSolver(checkpoint)
    elif solver == 'expert':
      self.solver = ExpertSolver(self.cfg, self.is_fake)
    else:
      self.solver = None
    self.solver_name = 'human' if self.solver is None else (
        f'agent:{checkpoint or "random weights"}'
        if isinstance(self.solver, AgentSolver) else 'expert')

  def third_person_jpeg(self, state, quality: int = 85) -> bytes:
    """The people's view of `state` as a JPEG (blocking: call it from a worker thread). If the
    view process fails it is dropped, with a log line, and the view renders here from then on."""
    if self.view is not None:
      try:
        return self.view.render_jpeg(state)
      except (RuntimeError, OSError) as e:
        self._drop_view(e)
    return viewer.jpeg(np.asarray(self.third_person(state)), quality)

  def _drop_view(self, err) -> None:
    import logging  # pylint: disable=g-import-not-at-top
    logging.getLogger('play').warning(
        'third-person view process failed (%s); rendering it in '
        'the server from now on', err)
    view, self.view, self.third_person_worker = self.view, None, 'thread'
    view.close()

  def close(self) -> None:
    if self.view is not None:
      self.view.close()
      self.view = None

  # --- the live step ------------------------------------------------------------------------------
  def solver_aux(self):
    """What the solver's pure act needs besides its carry (the agent's params; None otherwise)."""
    return None if self.solver is None else self.solver.aux()

  def init_solver_carry(self, state):
    return None if self.solver is None else commit(self.solver.init_carry(state))

  def _tick(self, aux, state, scarry, key, human_action, use_human, human_setter: bool):
    """One live step (see module doc): action, env step, record; one jitted call."""
    human_action = as_action_jnp(human_action)
    if self.solver is None:
      action = human_action
    else:
      action, scarry = jax.lax.cond(use_human, lambda: (human_action, scarry),
                                    lambda: self.solver.act_pure(aux, scarry, state, key))
    nxt = self._step_human_setter(state, action) if human_setter else self.env.step(state, action)
    record = recorder_lib.step_record(state, action, nxt, jnp)
    record['next'] = {
        'rgb': nxt.obs['rgb'],
        'text': nxt.obs['text'],
        'reward': nxt.reward,
        'done': nxt.done,
        't': nxt.t,
        'held': nxt.solver.held,
        'view': view_signature(nxt)
    }
    return nxt, scarry, record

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
    game = g0.replace(solver_text=solver_text,
                      t_instr=g0.t_instr + 1,
                      dwell=dwell,
                      success=g0.success | hit,
                      n_success=g0.n_success + hit.astype(jnp.int32))
    return nxt.replace(game=game,
                       reward=hit.astype(jnp.float32),
                       obs={
                           'rgb': nxt.obs['rgb'],
                           'text': g0.setter_text
                       })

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
    if isinstance(extra, dict) and 'ambiguous' in extra:  # a human's words need no clarification
      extra = dict(extra, ambiguous=jnp.asarray(np.asarray(False)))
    game = g.replace(prompt=i32(grounded.prompt),
                     args=i32(grounded.args),
                     answer=i32(grounded.answer),
                     setter_text=i32(ids),
                     t_instr=i32(0),
                     dwell=i32(0),
                     n_instr=g.n_instr + 1 if new else g.n_instr,
                     success=jnp.asarray(np.asarray(False)),
                     extra=extra)
    return commit(state.replace(game=game, obs={'rgb': state.obs['rgb'], 'text': i32(ids)}))

  # --- start-up ----------------------------------------------------------------------------------
  def warmup(self, human_setter: bool, key=None) -> dict:
    """Compile everything once (reset, the tick of the mode, the solver, the third-person view)."""
    import time  # pylint: disable=g-import-not-at-top
    key = jax.random.PRNGKey(0) if key is None else key
    times = {}
    t = time.time()
    state = jax.block_until_ready(self.reset(key))
    times['reset'] = time.time() - t
    if self.view is not None:
      try:
        self.view.warmup(state)  # the child compiles its view while this process compiles the tick
      except OSError as e:
        self._drop_view(e)
    t = time.time()
    scarry = jax.block_until_ready(self.init_solver_carry(state))
    times['solver'] = time.time() - t
    t = time.time()
    if human_setter:
      from experiments.play_app import grounding  # pylint: disable=g-import-not-at-top
      g = grounding.Grounded(-1, [-1] * 4, -1, [-1] * 4, 'other', '')
      state = self.set_instruction(state,
                                   np.zeros((specs.SETTER_TEXT_LEN,), np.int32),
                                   g,
                                   new=False)
      state = self.set_instruction(state, np.zeros((specs.SETTER_TEXT_LEN,), np.int32), g)
      if not self.is_fake:
        grounding.scene_facts(state)
    out = self.tick(self.solver_aux(),
                    state,
                    scarry,
                    key,
                    as_action(specs.noop_action()),
                    np.asarray(self.solver is None),
                    human_setter=human_setter)
    jax.device_get(out[2])
    times['tick'] = time.time() - t
    t = time.time()
    if self.view is None:
      np.asarray(self.third_person(state))
      times['third_person'] = time.time() - t
    return times
