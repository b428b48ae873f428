"""DAgger rollouts: a learner drives the Playhouse, the scripted expert labels every state it visits.

Plain behavioural cloning sees only the expert's own states; a learner that drifts off them meets
states no demonstration covers. DAgger (Ross et al. 2011) rolls the learner out and asks the
expert what it would do in each state visited, then trains on the union. Our expert is a pure
function of (its memory, the true state), so it labels any state at simulation speed.

`DaggerRollout(env, expert, driver, batch_size)` is `rollout.Rollout` with another hand on the
controls. Per macro step (8 env steps) the driver is called once on the observation:
`driver.act(params, dcarry, obs, key) -> (actions, dcarry)`, actions as the agent's actor gives
them (movement fields with a leading axis of 8, `text` [25] and `text_noop` [] said on the first
of the 8 steps); `driver.init(key) -> dcarry` per episode. At every env step the expert acts on the
current state with its memory as in `Rollout` (same keys: with `beta` = 1 the rollout is the
expert's own, bit for bit), its action becomes the recorded label, and the env steps with the
driver's action (or, per macro step with probability `beta`, the expert's: DAgger's mixture).
The expert's memory follows its own decisions (e.g. its reaction countdown), not the driver's.
`run(keys, params)` returns the raw episodes of `Rollout.run`, each with the executed actions in
'executed' too (not written to disk); `rollout.to_episode` turns them into RLDS episodes whose
`action` is the expert's label. The world never imports the agent: the driver is passed in.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.datasets import rollout as rollout_lib

M = specs.MACRO


def agent_step_action(actions: dict, i) -> dict:
  """Env step i (0..7, may be traced) of an actor's macro-step actions: movement set i, the
  utterance on step 0 only (as `evaluate.AgentPolicy` feeds `env.macro_step`)."""
  first = i == 0
  out = {k: jnp.asarray(actions[k], jnp.int32)[i] for k in specs.MOVEMENT_KEYS}
  out['text'] = jnp.where(first, jnp.asarray(actions['text'], jnp.int32), 0)
  out['text_noop'] = jnp.where(first, jnp.asarray(actions['text_noop'], jnp.int32), 1)
  return out


class DaggerRollout(rollout_lib.Rollout):
  """Batched learner-driven, expert-labelled rollouts (see the module doc)."""

  def __init__(self,
               env,
               expert,
               driver,
               batch_size: int,
               chunk: int = 128,
               beta: float = 0.0,
               max_steps: int | None = None,
               compiler_options: dict | None = None):
    if chunk % M:
      raise ValueError(f'chunk ({chunk}) must be a multiple of the macro step ({M})')
    if not 0.0 <= beta <= 1.0:
      raise ValueError(f'beta ({beta}) is the share of macro steps the expert drives: [0, 1]')
    self.driver, self.beta = driver, float(beta)
    super().__init__(env,
                     expert,
                     batch_size,
                     chunk=chunk,
                     max_steps=max_steps,
                     compiler_options=compiler_options)
    self._chunk = jax.jit(jax.vmap(self._chunk_driven, in_axes=(0, None)),
                          compiler_options=compiler_options)

  def _init_one(self, key):
    (state, estate, k_act), drum = super()._init_one(key)
    k_drv = jax.random.fold_in(key, 1)  # the expert keeps Rollout's key stream
    return (state, estate, k_act, self.driver.init(k_drv), k_drv), drum

  def _macro(self, carry, params):
    state, estate, key, dcarry, k_drv = carry
    k_drv, k_act, k_mix = jax.random.split(k_drv, 3)
    acts, dcarry = self.driver.act(params, dcarry, state.obs, k_act)
    expert_drives = jax.random.uniform(k_mix) < self.beta

    def step(c, i):
      state, estate, key = c
      key, k_act = jax.random.split(key)  # the expert's keys, split as in Rollout._step_one
      label, estate = self.expert.act(estate, state, k_act)
      label = specs.clip_action(label)
      mine = specs.clip_action(agent_step_action(acts, i))
      executed = jax.tree.map(lambda e, a: jnp.where(expert_drives, e, a), label, mine)
      nxt = self.env.step(state, executed)
      out = rollout_lib.step_record(state, label, nxt)
      out['executed'] = executed
      return (nxt, estate, key), out

    (state, estate, key), out = jax.lax.scan(step, (state, estate, key), jnp.arange(M))
    return (state, estate, key, dcarry, k_drv), out

  def _chunk_driven(self, carry, params):
    carry, out = jax.lax.scan(lambda c, _: self._macro(c, params), carry, None, self.chunk // M)
    return carry, jax.tree.map(lambda x: x.reshape((self.chunk,) + x.shape[2:]), out)

  def run(self, keys: jax.Array, params=None) -> tuple[list[dict], np.ndarray]:
    """keys [batch_size], the driver's params -> (raw episodes, has_drum), as `Rollout.run`."""
    return super().run(keys, params)


def dagger_episodes(ro: DaggerRollout, params, seed: int, episode_ids, *, env_name: str):
  """RLDS episodes (expert labels on the driver's states) of the given ids, as
  `rollout.rollout_episodes`, each kept (flag True) whoever failed its instructions: every
  labelled state is a right label."""
  eps = rollout_lib.rollout_episodes(ro,
                                     seed,
                                     episode_ids,
                                     env_name=env_name,
                                     run=lambda keys: ro.run(keys, params))
  return [(ep, True) for ep, _ in eps]
