"""The action path from the expert's demonstrations to the agent's actions, stage by stage.

Cheap checks that need no trained agent (the memorise-and-replay run is experiments/overfit.py):
the demonstrations replayed open loop through the evaluation's macro steps reproduce the
expert's frames and successes, and the actor's greedy decoding is the argmax of the training
forward on the same inputs.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mia_jax
from experiments import common, overfit
from experiments.configs import mia as mia_configs
from mia_jax import losses
from mia_jax.layers import lstm_zeros
from playhouse_mjx import env as env_lib
from playhouse_mjx import expert as expert_lib
from playhouse_mjx import specs


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_demonstrations_replay_through_the_evaluation_path():
  cfg = mia_configs.get_config('overfit')
  cfg.env.episode_steps = 96  # 12 macro steps, enough for the first instruction to be solved
  ecfg = common.playhouse_config(cfg)
  ecfg.render_every_step = False
  env = env_lib.Playhouse(ecfg)
  batch, reset_keys, expert_game = overfit.demo_batch(env, expert_lib.Expert(ecfg),
                                                      jax.random.key(0), 2)
  k = batch['mask'].shape[1]
  fn, carry = overfit.recorded_actions(batch)
  acts, rgb, game = overfit.replay(env, reset_keys, k, fn, carry, jax.random.key(1))
  np.testing.assert_array_equal(game.n_instr, expert_game.n_instr)
  np.testing.assert_array_equal(game.n_success, expert_game.n_success)
  assert int(np.asarray(expert_game.n_success).sum()) >= 1  # the check has something to compare
  # Same frames (two compiled programs may round a shade differently, never more).
  diff = np.abs(np.asarray(rgb, np.int32) - np.asarray(batch['obs']['rgb'], np.int32))
  assert diff.max() <= overfit.FRAME_TOL, diff.max()
  cmp = overfit.compare(acts, rgb, batch, k)
  assert all(cmp[f] == 1.0 for f in ('move', 'look', 'grab', 'move_noop', 'text', 'text_noop'))


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_greedy_actor_is_the_argmax_of_the_training_forward():
  """Run the actor greedily on a sequence of observations, then feed its own actions back as
  teacher labels: every head's argmax must equal what the actor chose (memory carried the same
  way, the same autoregressive order, the same macro-step layout)."""
  cfg = mia_configs.get_config('tiny')
  e, k = 2, 3
  batch = jax.tree.map(np.array, mia_jax.fake_batch(cfg, jax.random.key(3), e, k))
  batch['is_first'][:] = False
  batch['is_first'][:, 0] = True
  params = mia_jax.create_train_state(cfg, jax.random.key(0)).params
  init_carry, act = mia_jax.make_actor(cfg)
  step = jax.jit(jax.vmap(lambda p, c, o, kk: act(p, c, o, kk, True), in_axes=(None, 0, 0, 0)))
  carry, acts = init_carry(e), []
  for t in range(k):
    obs = {'rgb': batch['obs']['rgb'][:, t], 'text': batch['obs']['text'][:, t]}
    a, carry = step(params, carry, obs, jax.random.split(jax.random.key(t), e))
    acts.append(a)
  acts = jax.tree.map(lambda *x: np.stack(x, 1), *acts)
  batch['action'] = {n: acts[n] for n in batch['action']}
  out, _ = mia_jax.build_model(cfg).apply({'params': params}, batch,
                                          lstm_zeros(e, tuple(cfg.model.memory_sizes)))
  mv = out['movement']
  argmax = lambda x: np.asarray(jnp.argmax(x, -1))
  for name in ('move_noop', 'grab', 'move', 'look'):
    np.testing.assert_array_equal(argmax(mv[name]), acts[name], err_msg=name)
  for name in ('rotate', 'push_pull'):
    np.testing.assert_array_equal(argmax(mv[name]),
                                  np.asarray(specs.ternary_digits(acts[name])),
                                  err_msg=name)
  np.testing.assert_array_equal(argmax(out['text_noop']), acts['text_noop'])
  # Text: teacher forcing on the actor's own utterance reproduces it up to its stop token.
  speak = (acts['text_noop'] == 0)[..., None] & np.asarray(losses.text_token_mask(acts['text']))
  assert speak.any()
  np.testing.assert_array_equal(argmax(out['text'])[speak], acts['text'][speak])


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_greedy_heads_take_the_argmax_and_the_others_sample():
  """`greedy=('grab', 'text_noop')`: those heads give the all-greedy actor's values whatever the
  key; move (sampled from 101 bins, 8 steps x 2 envs) changes with the key."""
  cfg = mia_configs.get_config('tiny')
  e = 2
  batch = jax.tree.map(np.array, mia_jax.fake_batch(cfg, jax.random.key(3), e, 1))
  obs = {'rgb': batch['obs']['rgb'][:, 0], 'text': batch['obs']['text'][:, 0]}
  params = mia_jax.create_train_state(cfg, jax.random.key(0)).params
  init_carry, act = mia_jax.make_actor(cfg)

  def run(greedy, seed):
    f = jax.vmap(lambda p, c, o, k: act(p, c, o, k, greedy, 1.0), in_axes=(None, 0, 0, 0))
    return f(params, init_carry(e), obs, jax.random.split(jax.random.key(seed), e))[0]

  every = run(True, 0)
  a, b = run(('grab', 'text_noop'), 1), run(('grab', 'text_noop'), 2)
  for name in ('grab', 'text_noop'):
    np.testing.assert_array_equal(a[name], every[name], err_msg=name)
    np.testing.assert_array_equal(b[name], every[name], err_msg=name)
  assert not np.array_equal(a['move'], b['move'])
  assert not np.array_equal(run(False, 1)['rotate'], run(False, 2)['rotate'])


def test_decoding_config_names_the_bad_head():
  from experiments import evaluate
  e = mia_configs.get_config('tiny').eval
  assert evaluate.decoding(e) == (False, 1.0)
  e.greedy_heads = ('grab',)
  assert evaluate.decoding(e) == (('grab',), 1.0)
  e.decoding = 'greedy'
  assert evaluate.decoding(e) == (True, 1.0)
  e.decoding, e.greedy_heads = 'sample', ('grip',)
  with pytest.raises(ValueError, match="greedy_heads.*grip.*move_noop"):
    evaluate.decoding(e)
