"""Closed-loop probes during training: the trainer's schedule, and the evaluator's compile cache
that lets every checkpoint reuse one compiled rollout (parameters are an argument, not constants)."""
import json

import jax
import numpy as np
import pytest

import mia_jax
from experiments import common
from experiments import evaluate as exp_eval
from experiments.configs import mia as mia_configs
from mia_jax import trainer
from playhouse_mjx import evaluate as ev


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_probe_rows_join_metrics_every_probe_every_steps_and_at_the_end(tmp_path):
  c = mia_configs.get_config('tiny')
  c.train.update(batch_size=2, unroll=2, steps=7, log_every=2, probe_every=3, val_every=100)
  seen = []

  def probe_fn(params):
    seen.append(jax.tree.leaves(params)[0].shape)
    return {'probe/go': 0.25 * len(seen), 'probe/mean': 0.5}

  trainer.train(c,
                str(tmp_path),
                mia_jax.fake_batches(c, seed=1),
                progress=False,
                probe_fn=probe_fn)
  rows = [json.loads(l) for l in open(tmp_path / 'metrics.jsonl')]
  probed = [(r['step'], r['probe/go']) for r in rows if 'probe/go' in r]
  assert probed == [(3, 0.25), (6, 0.5), (7, 0.75)]
  assert [r['step'] for r in rows] == [2, 3, 4, 6, 7]  # log steps plus the probe-only step 3


def test_probe_config_is_checked_and_old_runs_migrate(tmp_path):
  c = mia_configs.get_config('tiny')
  c.train.probe_every = 10
  c.train.probes = ('go', 'fly')
  with pytest.raises(SystemExit, match='train.probes'):
    common.validate(c)
  c.train.probes = ('go',)
  common.validate(c)
  c.train.probe_every = -1
  with pytest.raises(SystemExit, match='train.probe_every'):
    common.validate(c)
  old = json.loads(common._to_json(mia_configs.get_config('tiny')))
  for k in ('probe_every', 'probe_episodes', 'probes'):
    del old['train'][k]
  (tmp_path / 'config.json').write_text(json.dumps(old))
  assert common.resolve_config(None, str(tmp_path)).train.probe_every == 0


@pytest.fixture(scope='module')
def agent():
  cfg = mia_configs.get_config('tiny')
  p0 = mia_jax.create_train_state(cfg, jax.random.key(0)).params
  p1 = mia_jax.create_train_state(cfg, jax.random.key(1)).params
  return cfg, p0, p1


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_a_compiled_rollout_follows_the_parameters_it_is_given(agent):
  """The cached rollout must not keep the first parameters: the same states and key with other
  parameters give the states a fresh rollout of those parameters gives, and differ from the
  first parameters' (so the check can fail)."""
  cfg, p0, p1 = agent
  ecfg = cfg.env.copy_and_resolve_references()
  from playhouse_mjx.env import Playhouse
  env = Playhouse(ecfg)
  pol0 = exp_eval.agent_policy(cfg, p0)
  rollout = ev.make_rollout(env, pol0, 2)
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(5), 3))
  carry = pol0.init(jax.random.key(6), 3)
  k = jax.random.key(7)
  a0, _ = rollout(states, carry, k)
  a1, _ = rollout(states, carry, k, p1)
  fresh, _ = ev.make_rollout(env, exp_eval.agent_policy(cfg, p1), 2)(states, carry, k)
  np.testing.assert_array_equal(np.asarray(a1.solver.yaw), np.asarray(fresh.solver.yaw))
  np.testing.assert_array_equal(np.asarray(a1.solver.pos), np.asarray(fresh.solver.pos))
  assert not np.array_equal(np.asarray(a0.solver.yaw), np.asarray(a1.solver.yaw))


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_evaluate_with_a_cache_traces_once_and_matches_a_fresh_evaluation(agent):
  cfg, p0, p1 = agent
  ecfg = cfg.env.copy_and_resolve_references()
  traces = []
  policy = exp_eval.agent_policy(cfg, None)
  act_fn = policy.act_fn

  def counting(*a):
    traces.append(1)  # Python runs only while JAX traces
    return act_fn(*a)

  policy = ev.agent_policy(counting, None, policy.init_carry_fn)
  cache, key = {}, jax.random.key(3)
  run = lambda pol, cache: ev.evaluate(
      pol, ('go',), 3, key, 3, ecfg, progress=False, outcomes=True, cache=cache)
  run(policy.bind(p0), cache)
  n, built = len(traces), set(cache)
  got = run(policy.bind(p1), cache)
  assert len(traces) == n and set(cache) == built  # no new trace for new parameters
  want = run(exp_eval.agent_policy(cfg, p1), None)
  assert got['go']['won'] == want['go']['won']


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_rollout_compiles_once_with_parameters_committed_to_a_device(agent):
  """Checkpoint parameters are committed jax arrays, which commit the rollout's outputs; before
  the reset states were committed too, the second chunk compiled the whole rollout again."""
  cfg, p0, _ = agent
  params = jax.device_put(p0, jax.local_devices()[0])
  cache = {}
  ev.evaluate(exp_eval.agent_policy(cfg, params), ('go',),
              2,
              jax.random.key(0),
              2,
              cfg.env.copy_and_resolve_references(),
              progress=False,
              cache=cache)
  (rollout, _), = [v for k, v in cache.items() if k[0] == 'policy']
  assert rollout.jitted._cache_size() == 1
  assert rollout.programs['step']._cache_size() == rollout.programs['finish']._cache_size() == 1
