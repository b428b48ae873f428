"""DAgger rollouts: the learner drives, the expert's labels are what it does in the states visited."""
import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.datasets import dagger, fake, rollout

STEPS = 48
B = 3


class RandomDriver:
  """A stand-in learner: random movement from its key, silent, counting its macro steps."""

  @staticmethod
  def init(key):
    del key
    return jnp.int32(0)

  @staticmethod
  def act(params, dcarry, obs, key):
    del obs
    ks = jax.random.split(key, len(specs.MOVEMENT_KEYS))
    acts = {
        k: (jax.random.randint(kk, (specs.MACRO,) + shape, 0, n, jnp.int32) + params) % n
        for kk, (k, (shape, n)) in zip(ks, ((k, specs.ACTION_SPEC[k]) for k in specs.MOVEMENT_KEYS))
    }
    acts['text'] = jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32)
    acts['text_noop'] = jnp.int32(1)
    return acts, dcarry + 1


def _keys():
  return jax.vmap(lambda e: rollout.episode_key(0, e))(jnp.arange(B, dtype=jnp.uint32))


def _setup():
  cfg = fake.fake_config(STEPS)
  return cfg, fake.FakeEnv(cfg), fake.FakeExpert


def test_with_the_expert_driving_it_is_the_expert_rollout():
  cfg, env, ex = _setup()
  want, _ = rollout.Rollout(env, ex, B, chunk=16).run(_keys())
  got, _ = dagger.DaggerRollout(env, ex, RandomDriver, B, chunk=16, beta=1.0).run(_keys(), 0)
  for w, g in zip(want, got):
    jax.tree.map(np.testing.assert_array_equal, w, {k: g[k] for k in w})
    jax.tree.map(np.testing.assert_array_equal, g['executed'], g['action'])


def test_labels_are_what_the_expert_does_in_the_states_the_driver_visits():
  """Replayed step by step in Python from the same reset: the expert, fed each visited state with
  its memory, gives the recorded label; the env, fed the executed action, the next state."""
  cfg, env, ex = _setup()
  raws, _ = dagger.DaggerRollout(env, ex, RandomDriver, B, chunk=16).run(_keys(), 1)
  act = jax.jit(ex.act)
  step = jax.jit(env.step)
  for b, raw in enumerate(raws):
    k_reset, key = jax.random.split(_keys()[b])
    state = env.reset(k_reset)
    es = ex.init(state)
    for t in range(STEPS):
      np.testing.assert_array_equal(raw['observation']['rgb'][t], state.obs['rgb'])
      key, k = jax.random.split(key)
      label, es = act(es, state, k)
      label = specs.clip_action(label)
      for name in specs.ACTION_SPEC:
        np.testing.assert_array_equal(raw['action'][name][t], label[name], err_msg=f'{name} {t}')
      state = step(state, {k: raw['executed'][k][t] for k in specs.ACTION_SPEC})
    # the driver drove: its moves are not the expert's
    assert np.mean(raw['executed']['move'] != raw['action']['move']) > 0.5
  eps = dagger.dagger_episodes(dagger.DaggerRollout(env, ex, RandomDriver, B, chunk=16),
                               1,
                               0, [0, 1],
                               env_name='fake')
  assert len(eps) == 2 and all(ok for _, ok in eps)
  np.testing.assert_array_equal(eps[0][0]['steps']['action']['move'], raws[0]['action']['move'])
