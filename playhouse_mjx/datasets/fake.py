"""A fake Playhouse and expert with the real interfaces and shapes, for fast dataset tests.

`FakeEnv(cfg)` has `reset(key)`, `step(state, action)`, `render(state)` and fills the parts of
`types.State` the dataset code reads (solver pose, game counters, sticky texts, obs, done, t).
`FakeExpert` has `init(state)` and `act(estate, state, key)`. Everything is pure and deterministic
from the key. Instructions arrive every `instr_every` steps; the judge marks one a success after a
key-dependent delay, and an episode's instructions fail with probability `fail_prob` (so dropping
failed episodes can be tested). Frames are smooth images that depend on the pose, so they compress
roughly like rendered ones.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from playhouse_mjx import specs, types


class FakeEnv:
  """Stand-in for `playhouse_mjx.env.Playhouse` with the same method signatures."""

  def __init__(self, cfg, fail_prob: float = 0.25, instr_every: int = 40):
    self.cfg = cfg
    self.fail_prob = fail_prob
    self.instr_every = instr_every

  def render(self, state: types.State) -> jax.Array:
    yy, xx = jnp.mgrid[0:specs.IMG_H, 0:specs.IMG_W].astype(jnp.float32)
    s = state.solver
    r = 128 + 100 * jnp.sin(xx / 17.0 + s.yaw * 3.0)
    g = 128 + 100 * jnp.cos(yy / 11.0 + s.pos[0])
    b = jnp.where((jnp.abs(xx - 48 - 20 * jnp.sin(s.pos[1])) < 8) & (jnp.abs(yy - 36) < 8), 250.0,
                  40.0)
    return jnp.stack([r, g, b], -1).astype(jnp.uint8)

  def _obs(self, state: types.State) -> dict:
    return {'rgb': self.render(state), 'text': state.game.setter_text}

  def reset(self, key: jax.Array) -> types.State:
    k_fail, k_next = jax.random.split(key)
    fails = jax.random.uniform(k_fail) < self.fail_prob
    z = jnp.zeros((), jnp.int32)
    game = types.Game(prompt=jnp.int32(-1),
                      args=jnp.full((4,), -1, jnp.int32),
                      answer=jnp.int32(-1),
                      setter_text=jnp.zeros((specs.SETTER_TEXT_LEN,), jnp.int32),
                      solver_text=jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32),
                      t_instr=z,
                      dwell=z,
                      n_instr=z,
                      n_success=z,
                      success=jnp.bool_(False),
                      extra={
                          'fails': fails,
                          'due': jnp.int32(1 << 30)
                      })
    solver = types.Solver(pos=jnp.zeros((2,)),
                          yaw=jnp.float32(0),
                          pitch=jnp.float32(0),
                          vel=jnp.zeros((2,)),
                          held=jnp.int32(-1),
                          hold_dist=jnp.float32(1),
                          hold_quat=jnp.array([1.0, 0, 0, 0]),
                          grab_prev=jnp.bool_(False))
    setter = types.Setter(pos=jnp.ones((2,)), yaw=jnp.float32(0))
    st = types.State(house=None,
                     objects=None,
                     solver=solver,
                     setter=setter,
                     game=game,
                     obs={},
                     reward=jnp.float32(0),
                     done=jnp.bool_(False),
                     t=z,
                     key=k_next)
    return st.replace(obs=self._obs(st))

  def step(self, state: types.State, action: dict) -> types.State:
    action = specs.clip_action(action)
    s, g = state.solver, state.game
    key, k_instr, k_due = jax.random.split(state.key, 3)
    moving = action['move_noop'] == 0
    mv = specs.bin_to_unit(action['move'], specs.MOVE_BINS) * moving
    lk = specs.bin_to_unit(action['look'], specs.LOOK_BINS) * moving
    yaw = s.yaw + 0.2 * lk[0]
    pos = s.pos + 0.1 * mv[1] * jnp.array([jnp.cos(yaw), jnp.sin(yaw)])
    held = jnp.where(moving & (action['grab'] == 1), 0, -1).astype(jnp.int32)
    t = state.t + 1
    # Judge: the current instruction succeeds when its due step comes (never if the episode fails).
    hit = (t == g.extra['due']) & ~g.extra['fails'] & (g.prompt >= 0)
    n_success = g.n_success + hit.astype(jnp.int32)
    # Setter: a new instruction every `instr_every` steps, up to cfg.instr_per_episode.
    new = (t % self.instr_every == 1) & (g.n_instr < self.cfg.instr_per_episode)
    words = jax.random.randint(k_instr, (6,), 2500, 2800)
    text = jnp.zeros((specs.SETTER_TEXT_LEN,), jnp.int32).at[:6].set(words)
    due = t + jax.random.randint(k_due, (), 5, self.instr_every - 5)
    said = action['text_noop'] == 0
    game = g.replace(prompt=jnp.where(new, words[0] % 5, g.prompt),
                     setter_text=jnp.where(new, text, g.setter_text),
                     solver_text=jnp.where(said, action['text'], g.solver_text),
                     t_instr=jnp.where(new, 0, g.t_instr + 1),
                     n_instr=g.n_instr + new.astype(jnp.int32),
                     n_success=n_success,
                     success=jnp.where(new, False, g.success | hit),
                     extra={
                         'fails': g.extra['fails'],
                         'due': jnp.where(new, due, g.extra['due'])
                     })
    solver = s.replace(pos=pos, yaw=yaw, held=held)
    st = state.replace(solver=solver,
                       game=game,
                       reward=hit.astype(jnp.float32),
                       t=t,
                       key=key,
                       done=t >= self.cfg.episode_steps)
    obs = {
        'rgb': self.render(st) if self.cfg.render_every_step else state.obs['rgb'],
        'text': game.setter_text
    }
    return st.replace(obs=obs)


@struct.dataclass
class FakeExpertState:
  n_said: jax.Array


class FakeExpert:
  """Stand-in for `playhouse_mjx.expert` (`init`, `act`): random moves, idles, short replies."""

  @staticmethod
  def init(state: types.State) -> FakeExpertState:
    return FakeExpertState(n_said=jnp.int32(0))

  @staticmethod
  def act(estate: FakeExpertState, state: types.State, key: jax.Array):
    k_idle, k_move, k_say, k_words = jax.random.split(key, 4)
    a = specs.noop_action()
    idle = jax.random.uniform(k_idle) < 0.6
    a['move'] = jax.random.randint(k_move, (2,), 0, specs.MOVE_BINS)
    a['look'] = jax.random.randint(k_move, (2,), 0, specs.LOOK_BINS)
    a['grab'] = (state.t % 50 > 25).astype(jnp.int32)
    a['move_noop'] = idle.astype(jnp.int32)
    say = (state.game.t_instr == 3) & (state.game.prompt >= 0)
    words = jax.random.randint(k_words, (specs.SOLVER_TEXT_LEN,), 2500, 2800)
    a['text'] = jnp.where(say & (jnp.arange(specs.SOLVER_TEXT_LEN) < 2), words, 0)
    a['text_noop'] = 1 - say.astype(jnp.int32)
    return a, estate.replace(n_said=estate.n_said + say.astype(jnp.int32))


def fake_config(episode_steps: int = 80):
  """The tiny config with short episodes, for tests."""
  from playhouse_mjx.config import tiny_config
  cfg = tiny_config()
  cfg.episode_steps = episode_steps
  return cfg


@functools.lru_cache(maxsize=8)
def fake_rollout(episode_steps: int = 80, batch_size: int = 4):
  """A cached `Rollout` of the fake env/expert (so tests compile it once)."""
  from playhouse_mjx.datasets import rollout
  cfg = fake_config(episode_steps)
  return rollout.Rollout(FakeEnv(cfg),
                         FakeExpert,
                         batch_size=batch_size,
                         chunk=min(64, episode_steps))


def write_fake_dataset(out_dir: str,
                       episodes: int = 6,
                       shard_size: int = 2,
                       batch_size: int = 4,
                       episode_steps: int = 80,
                       seed: int = 0,
                       generate_hook=None,
                       file_formats=('array_record', 'tfrecord')) -> dict:
  """Write a small dataset of fake episodes with the real writer; returns its stats table.

  `generate_hook(ids)`, if given, is called before each rollout batch (tests use it to interrupt).
  """
  from playhouse_mjx.datasets import rollout, writer
  ro = fake_rollout(episode_steps, batch_size)

  def gen(ids):
    if generate_hook is not None:
      generate_hook(ids)
    return rollout.rollout_episodes(ro, seed, ids, env_name='fake')

  args = {'seed': seed, 'env': 'fake', 'episode_steps': episode_steps, 'batch': batch_size}
  return writer.write_dataset(out_dir,
                              gen,
                              num_episodes=episodes,
                              shard_size=shard_size,
                              batch_size=batch_size,
                              args=args,
                              file_formats=file_formats)
