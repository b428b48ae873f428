"""Probe definitions, Wilson intervals, argument errors, and the evaluate pipeline on a stand-in env."""
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import config
from playhouse_mjx import evaluate as ev
from playhouse_mjx import house
from playhouse_mjx import phases
from playhouse_mjx import probes
from playhouse_mjx import specs
from playhouse_mjx.language import answers
import fake_state
from playhouse_mjx.language import game as game_lib
from playhouse_mjx.language import prompts
from playhouse_mjx.language import tokenizer as tk


class StillEnv:
  """Objects and avatars never move; the language game runs as in the real env."""

  def __init__(self, cfg):
    self.cfg = cfg
    self._st = fake_state.fake_state(3, n_rooms=2, n_furn=6, n_obj=10)

  def reset(self, key):
    # ev.reset_probe gives the instruction (the real env also calls init_game here).
    return self._st.replace(key=key)

  def _step(self, state, action):
    key, k = jax.random.split(state.key)
    g, r = game_lib.step_game(state.game, state, specs.clip_action(action), k, self.cfg)
    return state.replace(game=g,
                         reward=r,
                         t=state.t + 1,
                         key=key,
                         obs={
                             **state.obs, 'text': g.setter_text
                         })

  def step(self, state, action):
    return self._step(state, action)

  def macro_step(self, state, actions):
    state, (r, d) = jax.lax.scan(lambda s, a: (lambda n: (n, (n.reward, n.done)))(self._step(s, a)),
                                 state, actions)
    return state.replace(reward=r.sum(), done=d.any())  # as Playhouse.macro_step ends

  def render(self, state):
    return state.obs['rgb']


class Answerer:
  """Says the right answer on the first step (a stand-in for a perfect question answerer)."""
  needs_pixels = False

  def init(self, key, batch_size, states=None):
    return jnp.zeros((batch_size,), jnp.int32)

  def advance(self, env, states, carry, key):
    b = states.t.shape[0]
    a = specs.noop_action((b,))
    a['text'] = jax.vmap(answers.answer_tokens)(states.game, jax.random.split(key, b))

    def body(s, i):
      quiet = ((carry > 0) | (i > 0)).astype(jnp.int32)
      return jax.vmap(env.step)(s, {**a, 'text_noop': quiet}), None

    states = jax.lax.scan(body, states, jnp.arange(specs.MACRO))[0]
    return states, carry + 1


class ScanOnly:
  """A policy with only `advance` (make_rollout's scan path), wrapping one that runs stepwise."""

  def __init__(self, policy):
    self.policy, self.needs_pixels = policy, policy.needs_pixels

  def init(self, key, batch_size, states=None, env=None):
    return ev.call_init(self.policy, key, batch_size, states, env)

  def advance(self, env, states, carry, key):
    return self.policy.advance(env, states, carry, key)


def noisy_agent(params, carry, obs, key):
  """A stand-in agent's act_fn: random moves and words from `key`, shifted by `params`."""
  b = obs['text'].shape[0]
  ks = jax.random.split(key, len(specs.ACTION_SPEC))
  a = {
      name: (jax.random.randint(k, (b,) + ((specs.MACRO,) if name not in ('text', 'text_noop') else
                                           ()) + shape, 0, n, jnp.int32) + params) %
            n for k, (name, (shape, n)) in zip(ks, specs.ACTION_SPEC.items())
  }
  return a, carry + obs['text'][:, 0]


def _raw(tree):
  """PRNG keys as their data, so trees compare with numpy."""
  return jax.tree.map(
      lambda x: jax.random.key_data(x)
      if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x, tree)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_stepwise_rollout_equals_the_scan_and_compiles_the_env_step_once():
  """Random and agent policies run stepwise (separate env-step, action and render programs); the
  states, carries and traced first episode equal those of one jitted scan over env + policy, and
  the two policies share one compile of the env step (`programs`)."""
  cfg = probes.group_config(['exist'], config.tiny_config())
  env = StillEnv(cfg)
  reset = jax.jit(jax.vmap(lambda k: ev.reset_probe(env, k, probes.PROBE_NAMES.index('exist'))))
  st = reset(jax.random.split(jax.random.key(2), 4))
  programs, key = {}, jax.random.key(9)
  agent = ev.agent_policy(noisy_agent, jnp.int32(3), lambda b: jnp.zeros((b,), jnp.int32))
  acc = phases.init(st, cfg)
  for pol in (ev.random_policy(), agent):
    carry = pol.init(jax.random.key(0), 4)
    got = ev.make_rollout(env, pol, 3, step_env=env, programs=programs)(st,
                                                                        carry,
                                                                        key,
                                                                        trace=True,
                                                                        acc=acc)
    want = ev.make_rollout(env, ScanOnly(pol), 3)(st, carry, key, trace=True, acc=acc)
    chex.assert_trees_all_equal(_raw(got), _raw(want))  # nothing moves: the phases agree too
    assert int(np.asarray(got[0].t)[0]) == 3 * specs.MACRO
    assert len(got) == 4 and set(got[-1]) == set(acc)
  assert programs['step']._cache_size() == 1
  assert not np.array_equal(np.asarray(got[0].game.solver_text), np.asarray(st.game.solver_text))


def test_wilson():
  lo, hi = ev.wilson(0, 10)
  assert lo == 0.0 and 0.25 < hi < 0.35
  lo, hi = ev.wilson(95, 100)
  assert 0.88 < lo < 0.9 and 0.97 < hi < 0.99
  lo, hi = ev.wilson(50, 100)
  assert abs((lo + hi) / 2 - 0.5) < 1e-9
  for n in (1, 7, 100, 1000):  # always contains k/n (rounding gave 0.9999999999999999 at k = n)
    for k in range(n + 1):
      lo, hi = ev.wilson(k, n)
      assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n, lo, hi)


def test_probe_config_and_masks():
  cfg = probes.probe_config('drum_lift', config.tiny_config())
  assert cfg.probe == 'drum_lift' and cfg.enable_drum and cfg.instr_per_episode == 1
  assert cfg.episode_steps == probes.probe_steps('drum_lift') == 450
  assert probes.probe_config('clear').enable_clear
  m = probes.variant_mask('position')
  assert {prompts.VARIANT_NAMES[i] for i in np.nonzero(m)[0]
         } == set(probes.PROBES['position']['variants'])
  assert probes.variant_mask('').all()
  g = probes.group_config(['go', 'drum_color'])
  assert g.enable_drum and g.episode_steps == max(probes.probe_steps('go'),
                                                  probes.probe_steps('drum_color'))


def test_bad_arguments_list_valid_values():
  with pytest.raises(ValueError, match='valid probes: go, lift'):
    ev.evaluate(ev.random_policy(), probes=('go', 'jump'), episodes=2)
  with pytest.raises(ValueError, match='episodes must be an integer >= 1'):
    ev.evaluate(ev.random_policy(), probes=('go',), episodes=0)
  with pytest.raises(ValueError, match='valid probes'):
    probes.probe_config('fly')
  with pytest.raises(ValueError, match='batch_size'):
    ev.evaluate(ev.random_policy(), probes='go', episodes=3, batch_size=-1)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_evaluate_pipeline_scores_and_reports(tmp_path):
  cfg = config.tiny_config()
  res = ev.evaluate(Answerer(),
                    probes=('color', 'count', 'exist', 'lift'),
                    episodes=6,
                    batch_size=4,
                    env_config=cfg,
                    progress=False,
                    env_factory=StillEnv,
                    key=jax.random.key(1))
  assert list(res) == ['color', 'count', 'exist', 'lift']
  for p in ('color', 'count', 'exist'):
    assert res[p]['success'] == 1.0 and res[p]['n'] == 6, (p, res[p])
  assert res['lift']['success'] == 0.0  # nothing moves: nothing is lifted
  lo, hi = res['lift']['ci95']
  assert lo == 0.0 and 0.3 < hi < 0.5
  # phases (the scan path: Answerer has only `advance`): nothing moves, so nothing is held
  assert res['color']['phases'] == {} and list(res['lift']['phases']) == list(phases.LIFT)
  assert res['lift']['phases']['grabbed'] == res['lift']['phases']['lifted'] == 0.0
  assert res['lift']['phases']['min_dist'] > 0.0
  paths = ev.write_report(res, str(tmp_path), 'stand-in')
  text = open(paths['csv']).read().splitlines()
  assert text[0] == 'probe,success,ci95_lo,ci95_hi,n,' + ','.join(phases.LIFT)
  assert text[1].startswith('color,1.0000') and text[1].endswith(',6' + ',' * len(phases.LIFT))
  assert text[4].startswith('lift,0.0000') and text[4].endswith(',0.0000,0.0000')
  md = open(paths['md']).read()
  assert '| lift | 0.0% |' in md and '| probe | ' + ' | '.join(phases.LIFT) + ' |' in md
  assert json.load(open(paths['json']))['lift']['phases'] == res['lift']['phases']
  assert open(paths['png'], 'rb').read(4) == b'\x89PNG'


def test_agent_policy_speaks_on_first_step_and_carries_state():
  yes = jnp.asarray(tk.encode('yes', 25))

  def act_fn(params, carry, obs, key):
    b = obs['text'].shape[0]
    a = {
        k: v
        for k, v in specs.noop_action((b, specs.MACRO)).items()
        if k not in ('text', 'text_noop')
    }
    a['text'] = jnp.broadcast_to(yes, (b, 25))
    a['text_noop'] = jnp.zeros((b,), jnp.int32)
    assert obs['rgb'].shape == (b, specs.IMG_H, specs.IMG_W, 3)
    return a, carry + params

  pol = ev.agent_policy(act_fn, jnp.int32(1), lambda batch_size: jnp.zeros(
      (batch_size,), jnp.int32))
  cfg = probes.group_config(['exist'], config.tiny_config())
  env = StillEnv(cfg)
  reset = jax.jit(jax.vmap(lambda k: ev.reset_probe(env, k, probes.PROBE_NAMES.index('exist'))))
  st = reset(jax.random.split(jax.random.key(2), 8))
  carry = pol.init(jax.random.key(0), 8)
  st, carry = jax.jit(lambda s, c, k: pol.advance(env, s, c, k))(st, carry, jax.random.key(1))
  assert (np.asarray(carry) == 1).all()
  assert (np.asarray(st.game.solver_text) == np.asarray(yes)).all()
  assert (np.asarray(st.t) == specs.MACRO).all()
  won = np.asarray(st.game.n_success) > 0
  want = np.asarray(st.game.answer) == prompts.answer_id('yes', 1)
  assert (won == want).all() and (won == np.asarray(st.game.success)).all()
  assert 0 < won.sum() < 8


def test_ensure_drum_swaps_one_object_and_keeps_its_support():
  from playhouse_mjx.language import names
  st = fake_state.fake_state(4, n_obj=6)
  assert not (np.asarray(st.objects.category) == names.DRUM).any()
  out = house.ensure_drum(st)
  cat = np.asarray(out.objects.category)
  assert (cat == names.DRUM).sum() == 1
  o = int(np.argmax(cat == names.DRUM))
  bottom = lambda s: float(s.objects.pos[o, 2] - s.objects.half[o, 2])
  assert abs(bottom(out) - bottom(st)) < 1e-6
  again = house.ensure_drum(out)
  assert (np.asarray(again.objects.category) == cat).all()


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_recorded_episode_is_the_first_scored_one_and_resets_are_shared():
  """`record` keeps episode 0's states from the scoring rollout itself (reset, then one per macro
  step up to the limit), so its last success flag is that episode's outcome; a second policy on
  the same cache reuses the reset program."""
  cfg, traj, cache = config.tiny_config(), {}, {}
  run = lambda pol, **kw: ev.evaluate(pol,
                                      probes=('color', 'lift'),
                                      episodes=3,
                                      batch_size=2,
                                      env_config=cfg,
                                      progress=False,
                                      env_factory=StillEnv,
                                      key=jax.random.key(2),
                                      cache=cache,
                                      **kw)
  res = run(Answerer(), outcomes=True, trajectories=traj, record=('color', 'lift'))
  for p in ('color', 'lift'):
    t = np.asarray(traj[p].t)
    assert len(t) == probes.probe_steps(p) // specs.MACRO + 1
    np.testing.assert_array_equal(t, specs.MACRO * np.arange(len(t)))
    assert bool(traj[p].game.n_success[-1] > 0) == bool(res[p]['won'][0])
  assert res['color']['won'][0] == 1 and res['lift']['won'][0] == 0  # both outcomes are seen
  assert 0 < res['color']['answer_prior']['share'] <= 1 and 'answer_prior' not in res['lift']
  resets = sorted(k for k in cache if k[0] == 'reset')
  run(ev.random_policy())
  assert sorted(k for k in cache if k[0] == 'reset') == resets and len(resets) == 1
  with pytest.raises(ValueError, match='record'):
    run(Answerer(), trajectories={}, record=('go',))


class BareEnv(StillEnv):
  """One room, no furniture, one object: the house poses lift but no position instruction."""

  def __init__(self, cfg):
    self.cfg = cfg
    self._st = fake_state.fake_state(0, n_rooms=1, n_furn=0, n_obj=1)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_a_probe_the_house_cannot_pose_is_not_scored_and_never_replaced():
  """No feasible position instruction at reset: the episode stays without one (a retry drew from
  every prompt and scored another task as `position`) and the evaluation leaves it unscored."""
  cfg = probes.group_config(('position', 'lift'), config.tiny_config())
  st = fake_state.fake_state(0, n_rooms=1, n_furn=0, n_obj=1)
  pid = lambda n: jnp.int32(probes.PROBE_NAMES.index(n))
  lift = game_lib.init_game(jax.random.key(0), st, cfg, probe_id=pid('lift'))
  assert int(lift.prompt) == prompts.PROMPT_ID['lift']
  g = game_lib.init_game(jax.random.key(0), st, cfg, probe_id=pid('position'))
  assert int(g.prompt) < 0
  step = jax.jit(lambda g, k: game_lib.step_game(g, st.replace(game=g), specs.noop_action(
      ()), k, cfg)[0])
  for t in range(cfg.instr_gap + 4):
    g = step(g, jax.random.key(t))
  assert int(g.prompt) < 0, prompts.PROMPTS[int(g.prompt)]
  res = ev.evaluate(Answerer(),
                    probes=('position', 'lift'),
                    episodes=4,
                    batch_size=4,
                    env_config=config.tiny_config(),
                    progress=False,
                    env_factory=BareEnv,
                    key=jax.random.key(2))
  assert res['position']['n'] == 0 and res['position']['posed'] == 0.0
  assert res['position']['success'] == 0.0 and np.isnan(res['position']['phases']['grabbed'])
  assert res['lift']['n'] == res['lift']['episodes'] == 4 and res['lift']['posed'] == 1.0


def test_answer_prior_is_the_best_single_answer_share():
  """The question base rate: always answering the most often accepted answer; an episode that
  accepts several answers counts once for each; no question, no base rate."""
  red, blue = prompts.answer_id('colour', 0), prompts.answer_id('colour', 1)
  yes = prompts.answer_id('yes', 1)
  acc = np.full((5, 4), -1, np.int32)
  acc[:3, 0] = red
  acc[3:, 0] = blue
  acc[4, 1] = red  # accepts either
  pr = ev.answer_prior(acc)
  assert pr['answer_id'] == red and pr['share'] == 4 / 5 and pr['answer'] == prompts.answer_words(
      red)[0]
  assert ev.answer_prior(np.full((3, 4), -1)) is None and ev.answer_prior(np.zeros((0, 4))) is None
  assert ev.answer_prior(np.array([[yes, -1, -1, -1]]))['share'] == 1.0
  assert len(ev.ACCEPT_KEYS) == game_lib.empty_game().extra['accept'].shape[-1]
