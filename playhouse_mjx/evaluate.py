"""Batch evaluation of a policy on the scripted probe tasks, with 95% Wilson intervals.

    from playhouse_mjx import evaluate as ev
    res = ev.evaluate(ev.expert_policy(), probes=('go', 'lift'), episodes=100, key=jax.random.key(0))
    # {'go': {'success': 0.97, 'ci95': (0.92, 0.99), 'n': 100}, ...}

CLI: `python -m playhouse_mjx.evaluate --policy random|expert --probes go,lift --episodes 100
--out DIR` writes results.csv, results.md, results.json and results.png (bars with CI error
bars, like the paper's Figure 3C).

A policy is an object with
  `init(key, batch_size[, states][, env]) -> carry`  (states: the batch just reset, env: the env;
                                                      passed only if the signature takes them)
  `advance(env, states, carry, key) -> (states, carry)`  advancing the batch by one macro step (8 steps)
  `needs_pixels` (bool)                                  False lets env steps skip rendering.
Episodes are vmapped in batches; each batch's rollout is a jitted `lax.scan` over macro steps, run
in chunks of CHUNK macro steps so the tqdm bar moves (an episode runs whole chunks: a few steps
past the probe's limit, which the game ignores since its one instruction has ended by then).
JAX's default backend is used (GPU when present, else CPU).
Several processes (`jax.distributed`, see experiments.common.initialize): batch b of every probe runs
on process b % process_count and the outcomes are gathered on all, so the results are those of
one process for the same key and batch size (each batch's keys depend only on b).
A probe episode succeeds when the judge scored its one instruction a success (`n_success > 0`).
Beside success, each probe's result has 'phases' (`playhouse_mjx.phases`: for go the closest
distance reached and the share ending within the judge's distance; for lift and position the
shares of episodes that got the object within reach, aimed at, grabbed, lifted, released), read
from the true state after every env step of the rollout ({} for the other probes).
"""
from __future__ import annotations

import argparse
import csv
import inspect
import json
import math
import os
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from tqdm.auto import tqdm

from playhouse_mjx import config as config_lib
from playhouse_mjx import house as house_lib
from playhouse_mjx import phases as phases_lib
from playhouse_mjx import probes as probes_lib
from playhouse_mjx import specs
from playhouse_mjx.language import prompts
from playhouse_mjx.language import game as game_lib

CHUNK = 8  # macro steps per jitted call (progress granularity)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
  """Wilson score interval of k successes in n trials."""
  if n <= 0:
    return (0.0, 1.0)
  p = k / n
  den = 1 + z * z / n
  centre = (p + z * z / (2 * n)) / den
  half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
  # min/max with p: at k = n rounding gives an upper bound of 0.9999999999999999 < p
  return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


# ---- policies ----------------------------------------------------------------------------------
def _steps(env, states, carry, key, act_fn):
  """8 env steps (no rendering needed) with per-step actions from act_fn(states, carry, key)."""

  def body(sc, k):
    s, c = sc
    a, c = act_fn(s, c, k)
    return (jax.vmap(env.step)(s, a), c), None

  (states, carry), _ = jax.lax.scan(body, (states, carry), jax.random.split(key, specs.MACRO))
  return states, carry


class RandomPolicy:
  """Uniformly random actions every step (movement and utterance; speaks half the time)."""
  needs_pixels = False

  def init(self, key, batch_size, states=None, env=None):
    del key, states, env
    return jnp.zeros((batch_size,), jnp.int32)

  def step_actions(self, env, states, carry, key):
    """The batch's actions for one env step -> (actions, carry)."""
    del env
    b = states.t.shape[0]
    ks = jax.random.split(key, len(specs.ACTION_SPEC))
    a = {
        name: jax.random.randint(kk, (b,) + shape, 0, n, jnp.int32)
        for kk, (name, (shape, n)) in zip(ks, specs.ACTION_SPEC.items())
    }
    return a, carry

  def advance(self, env, states, carry, key):
    return _steps(env, states, carry, key, lambda s, c, k: self.step_actions(env, s, c, k))


class ExpertPolicy:
  """The scripted expert: `expert.act` then `env.step` per step, no rendering."""
  needs_pixels = False

  def __init__(self, cfg=None):
    from playhouse_mjx import expert  # pylint: disable=g-import-not-at-top
    self.expert = expert
    self.cfg = cfg

  def init(self, key, batch_size, states=None, env=None):
    del key, batch_size
    if states is None:
      raise ValueError('ExpertPolicy.init needs the reset states (evaluate passes them)')
    cfg = self.cfg if self.cfg is not None else (env.cfg if env is not None else None)
    return jax.vmap(lambda s: self.expert.init(s, cfg))(states)

  def step_actions(self, env, states, carry, key):
    """The batch's actions for one env step -> (actions, carry: the expert states)."""
    cfg = self.cfg if self.cfg is not None else env.cfg
    ks = jax.random.split(key, states.t.shape[0])
    return jax.vmap(lambda es, st, kk: self.expert.act(es, st, kk, cfg))(carry, states, ks)

  def advance(self, env, states, carry, key):
    return _steps(env, states, carry, key, lambda s, c, k: self.step_actions(env, s, c, k))


class AgentPolicy:
  """A learned agent: `act_fn(params, carry, obs, key) -> (actions, carry)` on the batch.

  actions: movement fields [B, 8, ...] (one set per env step of the macro step), `text` [B, 25]
  and `text_noop` [B] (the utterance goes on the first of the 8 steps). `env.macro_step` renders
  once at the end, giving the next observation.
  """
  needs_pixels = True

  def __init__(self, act_fn, params, init_carry_fn):
    self.act_fn, self.params, self.init_carry_fn = act_fn, params, init_carry_fn

  def bind(self, params) -> 'AgentPolicy':
    """The same policy with other parameters (the compiled rollouts take them as an argument, so
    every checkpoint of a run reuses one compile; see `evaluate(cache=...)`)."""
    return AgentPolicy(self.act_fn, params, self.init_carry_fn)

  def init(self, key, batch_size, states=None, env=None):
    del states, env
    n = len(inspect.signature(self.init_carry_fn).parameters)
    return self.init_carry_fn(key, batch_size) if n >= 2 else self.init_carry_fn(batch_size)

  def macro_actions(self, states, carry, key):
    """The agent's actions for the next macro step, every field with a leading axis of 8 (the
    form `env.macro_step` takes) -> (actions, carry)."""
    acts, carry = self.act_fn(self.params, carry, states.obs, key)
    b = states.t.shape[0]
    first = (jnp.arange(specs.MACRO) == 0)[None, :]
    full = {}
    for name, (shape, _) in specs.ACTION_SPEC.items():
      if name == 'text':
        full[name] = jnp.where(first[..., None],
                               jnp.asarray(acts['text'], jnp.int32)[:, None, :], 0)
      elif name == 'text_noop':
        full[name] = jnp.where(first, jnp.asarray(acts['text_noop'], jnp.int32)[:, None], 1)
      else:
        full[name] = jnp.broadcast_to(jnp.asarray(acts[name], jnp.int32), (b, specs.MACRO) + shape)
    return full, carry

  def advance(self, env, states, carry, key):
    full, carry = self.macro_actions(states, carry, key)
    return jax.vmap(env.macro_step)(states, full), carry


def random_policy() -> RandomPolicy:
  return RandomPolicy()


def expert_policy(cfg: ml_collections.ConfigDict | None = None) -> ExpertPolicy:
  return ExpertPolicy(cfg)


def agent_policy(act_fn: Callable, params: Any, init_carry_fn: Callable[[int], Any]) -> AgentPolicy:
  return AgentPolicy(act_fn, params, init_carry_fn)


# ---- evaluation --------------------------------------------------------------------------------
def _check(probes, episodes, batch_size):
  if isinstance(probes, str):
    probes = tuple(p for p in probes.split(',') if p)
  if not probes:
    raise ValueError(f'no probes given; valid probes: {", ".join(probes_lib.PROBE_NAMES)}')
  bad = [p for p in probes if p not in probes_lib.PROBES]
  if bad:
    raise ValueError(f'unknown probe(s) {bad}; valid probes: {", ".join(probes_lib.PROBE_NAMES)}')
  if not isinstance(episodes, (int, np.integer)) or isinstance(episodes, bool) or episodes < 1:
    raise ValueError(f'episodes must be an integer >= 1, got {episodes!r}')
  if batch_size is not None and (not isinstance(batch_size, (int, np.integer)) or batch_size < 1):
    raise ValueError(f'batch_size must be an integer >= 1 or None, got {batch_size!r}')
  return tuple(probes)


def call_init(policy: Any, key: jax.Array, batch_size: int, states: Any, env: Any) -> Any:
  """policy.init with the optional states/env arguments its signature accepts."""
  params = inspect.signature(policy.init).parameters
  kw = {k: v for k, v in (('states', states), ('env', env)) if k in params}
  return policy.init(key, batch_size, **kw)


def first_episode(states: Any) -> Any:
  """Episode 0 of a batch of states, with PRNG keys as their raw data (so it can go to numpy)."""

  def one(x):
    x = x[0]
    return jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x

  return jax.tree.map(one, states)


def make_rollout(env: Any,
                 policy: Any,
                 n_chunk: int,
                 trace: bool = False,
                 compiler_options: dict | None = None,
                 step_env: Any = None,
                 programs: dict | None = None) -> Callable:
  """(states, carry, key[, params][, trace=]) -> (states, carry[, first]) over n_chunk macro steps.

  A policy with `step_actions(env, states, carry, key)` (per env step: RandomPolicy, ExpertPolicy)
  or `macro_actions(states, carry, key)` (per macro step: AgentPolicy) runs *stepwise*: a Python
  loop over separately compiled programs, the env's batched `step` (of `step_env`, an env of the
  same config that does not render; default `env`), the policy's actions and, for a policy that
  needs pixels, the end-of-macro-step render. `programs` (a dict kept by the caller, e.g.
  `evaluate`'s cache) holds the env programs, so the agent, the expert and the random policy of
  one evaluation compile the env step once between them: on a 2-core CPU the env step is a ~45-s
  compile, the policies' own programs a few seconds each, and a scan over env + policy was one
  ~45-75-s compile per policy. The loop adds two dispatches per env step (~0.1 ms each), small
  beside a batch's step. Results equal the scan's (same key splits, same functions).
  Any other policy (only `advance(env, states, carry, key)`) runs as one jitted `lax.scan`.

  A policy with `params` and `bind(params)` (AgentPolicy) gets them as a traced argument (default:
  its own), not as constants folded into the program, so one compile serves any parameters.
  `trace` (default of the call's `trace=`): also return the first episode's state after each macro
  step (leading axis n_chunk), so a GIF can be drawn from a scored episode without a second
  rollout. `acc=` (a `phases.init` accumulator): also return it (last) with every env step of the
  chunk folded in (`phases.update`, one more small program per env step; the scan path folds in
  each macro step's end state). `compiler_options`: XLA options of the compiles (see
  `cpu_compiler_options`). `rollout.jitted` is the policy's compiled program (tests count its
  compiles)."""
  bindable = hasattr(policy, 'bind')
  pol_at = lambda params: policy.bind(params) if bindable else policy
  jit = lambda f: jax.jit(f, compiler_options=compiler_options)
  per_step = hasattr(policy, 'step_actions')
  if not (per_step or hasattr(policy, 'macro_actions')):
    return _scan_rollout(env, pol_at, n_chunk, trace, compiler_options, bindable, policy)
  step_env = env if step_env is None else step_env
  progs = {} if programs is None else programs
  if 'step' not in progs:
    progs['step'] = jit(jax.vmap(step_env.step))
    progs['first'] = jit(first_episode)
  if 'phases' not in progs:
    progs['phases'] = jit(lambda acc, st: phases_lib.update(acc, st, step_env.cfg))
  pixels = bool(getattr(policy, 'needs_pixels', True))
  fk = 'finish' if pixels else 'finish_no_render'
  if not per_step and fk not in progs:
    progs[fk] = jit(lambda st, r, d: _finish_macro(env, st, r, d, pixels))
  step, first_of, fold = progs['step'], progs['first'], progs['phases']
  if per_step:
    act = jit(lambda st, c, k, p: pol_at(p).step_actions(step_env, st, c, k))
  else:

    def _macro(st, c, k, p):
      full, c = pol_at(p).macro_actions(st, c, k)
      return [jax.tree.map(lambda x, i=i: x[:, i], full) for i in range(specs.MACRO)], c

    act = jit(_macro)
    finish = progs[fk]

  def advance(states, carry, key, params, acc):
    if per_step:
      for k in jax.random.split(key, specs.MACRO):
        a, carry = act(states, carry, k, params)
        states = step(states, a)
        acc = acc if acc is None else fold(acc, states)
      return states, carry, acc
    actions, carry = act(states, carry, key, params)
    rewards, dones = [], []
    for a in actions:
      states = step(states, a)
      acc = acc if acc is None else fold(acc, states)
      rewards.append(states.reward)
      dones.append(states.done)
    return finish(states, rewards, dones), carry, acc

  def rollout(states, carry, key, params=None, trace=trace, acc=None):
    if params is None and bindable:
      params = policy.params
    path = []
    for k in jax.random.split(key, n_chunk):
      states, carry, acc = advance(states, carry, k, params, acc)
      if trace:
        path.append(first_of(states))
    out = (states, carry)
    if trace:
      out += (jax.tree.map(lambda *x: jnp.stack(x), *path),)
    return out if acc is None else out + (acc,)

  rollout.jitted = act
  rollout.programs = progs
  return rollout


def _finish_macro(env, states, rewards, dones, render):
  """The end of a stepwise macro step, as `env.macro_step` ends it: the reward is the sum of the 8
  steps', done is set if any step ended the episode, and (render) the observation is re-drawn."""
  states = states.replace(reward=jnp.sum(jnp.stack(rewards), 0), done=jnp.any(jnp.stack(dones), 0))
  if render:
    states = states.replace(obs={**states.obs, 'rgb': jax.vmap(env.render)(states)})
  return states


def _scan_rollout(env, pol_at, n_chunk, trace, compiler_options, bindable, policy):
  """make_rollout for a policy with only `advance`: one jitted scan over env + policy (phases, if
  asked for, are folded in at the end of each macro step: `advance` hides the env steps)."""

  def run(states, carry, key, params, trace, acc):
    pol = pol_at(params)

    def body(sc, k):
      states, carry = pol.advance(env, sc[0], sc[1], k)
      acc = sc[2] if sc[2] is None else phases_lib.update(sc[2], states, env.cfg)
      return (states, carry, acc), (first_episode(states) if trace else None)

    (states, carry, acc), first = jax.lax.scan(body, (states, carry, acc),
                                               jax.random.split(key, n_chunk))
    out = (states, carry) + ((first,) if trace else ())
    return out if acc is None else out + (acc,)

  jitted = jax.jit(run, static_argnums=4, compiler_options=compiler_options)

  def rollout(states, carry, key, params=None, trace=trace, acc=None):
    if params is None and bindable:
      params = policy.params
    return jitted(states, carry, key, params, bool(trace), acc)

  rollout.jitted = jitted
  rollout.programs = {}
  return rollout


def reset_probe(env, key, probe_id):
  """env.reset(key), then the probe's house fix-ups and forced instruction (probe_id may be traced)."""
  k_env, k_drum, k_game = jax.random.split(key, 3)
  state = env.reset(k_env)
  if env.cfg.enable_drum:
    drum_ids = jnp.asarray([probes_lib.PROBE_NAMES.index(d) for d in probes_lib.DRUM_PROBES])
    del k_drum  # (split all the same: a probe episode's keys are as before)
    fixed = house_lib.ensure_drum(state)
    state = jax.tree.map(lambda a, b: jnp.where(jnp.isin(probe_id, drum_ids), a, b), fixed, state)
    if env.cfg.render_every_step:
      state = state.replace(obs={**state.obs, 'rgb': env.render(state)})
  game = game_lib.init_game(k_game, state, env.cfg, probe_id=probe_id)
  return state.replace(game=game, obs={**state.obs, 'text': game.setter_text})


def _groups(probes):
  """Probes sharing one compiled env: same drum/clear switches (house generation differs)."""
  out = {}
  for p in probes:
    spec = probes_lib.PROBES[p]
    out.setdefault((bool(spec.get('drum')), bool(spec.get('clear'))), []).append(p)
  return list(out.values())


def _gather(wins: dict, n_batches: int, batch_size: int) -> np.ndarray:
  """{batch b: outcomes} of this process -> all batches' outcomes in order (every process).

  Process p ran batches p, p + P, ...; each sends a fixed [ceil(n / P), batch] block (-1 where it
  had no batch) so the all-gather has one shape everywhere.
  """
  pc = jax.process_count()
  if pc == 1:
    return np.concatenate([wins[b] for b in range(n_batches)])
  from jax.experimental import multihost_utils  # pylint: disable=g-import-not-at-top
  from playhouse_mjx.multihost import barrier  # pylint: disable=g-import-not-at-top
  barrier('evaluate_gather')  # shares differ in length; gloo waits only 30 s
  slots = -(-n_batches // pc)
  mine = np.full((slots, batch_size), -1, np.int8)
  for b, w in wins.items():
    mine[b // pc] = w
  every = np.asarray(multihost_utils.process_allgather(mine))  # [P, slots, batch]
  out = np.concatenate([every[b % pc, b // pc] for b in range(n_batches)])
  assert (out >= 0).all(), 'a batch outcome is missing after the gather'
  return out.astype(bool)


def _gather_values(vals: dict, n_batches: int, batch_size: int, keys: Sequence[str]) -> dict:
  """{batch b: {name: f32[batch]}} of this process -> {name: every batch's values in order}, the
  float counterpart of `_gather` (NaN marks a batch a process did not run)."""
  if not keys:
    return {}
  rows = {b: np.stack([np.asarray(v[k], np.float32) for k in keys], -1) for b, v in vals.items()}
  pc = jax.process_count()
  if pc == 1:
    out = np.concatenate([rows[b] for b in range(n_batches)])
  else:
    from jax.experimental import multihost_utils  # pylint: disable=g-import-not-at-top
    from playhouse_mjx.multihost import barrier  # pylint: disable=g-import-not-at-top
    barrier('evaluate_gather_values')
    slots = -(-n_batches // pc)
    mine = np.full((slots, batch_size, len(keys)), np.nan, np.float32)
    for b, r in rows.items():
      mine[b // pc] = r
    every = np.asarray(multihost_utils.process_allgather(mine))  # [P, slots, batch, K]
    out = np.concatenate([every[b % pc, b // pc] for b in range(n_batches)])
    assert not np.isnan(out).any(), 'a batch phase value is missing after the gather'
  return {k: out[:, i] for i, k in enumerate(keys)}


def cpu_compiler_options(level: int | None) -> dict | None:
  """XLA options that set the CPU backend's optimisation level `level` (0-3; XLA's default is 3,
  None leaves it); None on other backends. On a 2-core CPU a short evaluation is mostly compiles:
  level 1 compiled the env's step faster than the default and ran as fast, level 0 faster still
  but ran ~4x slower (benchmarks/bench_cpu_opt_level.py; noisy figures, loaded machine)."""
  if level is None or jax.default_backend() != 'cpu':
    return None
  return {'xla_backend_optimization_level': int(level)}


def _compiled_group(group, env_config, env_factory, policy, batch_size, cache, options):
  """(env, rollout, reset, init) of one probe group for this kind of policy, built into `cache`.

  Compiled once per group for every policy: the reset (reset renders the first frame whatever
  `render_every_step` says, so every policy starts from the same reset states) and, for the
  stepwise policies (see `make_rollout`), the env step of a non-rendering env of the group's
  config and the end-of-macro-step render (`cache[('programs', group)]`)."""
  cfg = probes_lib.group_config(group, env_config)
  g = tuple(group)
  pixels = bool(getattr(policy, 'needs_pixels', True))
  # The env as configured (it resets and renders) and one that never renders (the shared step).
  for px in (True, False):
    if ('env', g, px) not in cache:
      c = cfg.copy_and_resolve_references()
      c.render_every_step = bool(c.render_every_step) and px
      cache[('env', g, px)] = env_factory(c)
  rk, env = ('reset', g, batch_size), cache[('env', g, pixels)]
  if rk not in cache:
    base = cache[('env', g, True)]
    cache[rk] = jax.jit(jax.vmap(lambda k, pid: reset_probe(base, k, pid), in_axes=(0, None)),
                        compiler_options=options)
  programs = cache.setdefault(('programs', g), {})
  pk = ('policy', g, batch_size, type(policy), getattr(policy, 'act_fn', None))
  if pk not in cache:
    cache[pk] = (make_rollout(env,
                              policy,
                              CHUNK,
                              compiler_options=options,
                              step_env=cache[('env', g, False)],
                              programs=programs),
                 jax.jit(lambda k, s: call_init(policy, k, batch_size, s, env),
                         compiler_options=options))
  rollout, init = cache[pk]
  fk = ('phases_init', g)
  if fk not in cache:
    cache[fk] = jax.jit(lambda s: phases_lib.init(s, env.cfg), compiler_options=options)
  return env, rollout, cache[rk], init, cache[fk]


def evaluate(policy: Any,
             probes: str | Sequence[str] = probes_lib.PAPER_PROBES,
             episodes: int = 100,
             key: jax.Array | None = None,
             batch_size: int | None = None,
             env_config: ml_collections.ConfigDict | None = None,
             progress: bool = True,
             env_factory: Callable[[ml_collections.ConfigDict], Any] | None = None,
             outcomes: bool = False,
             cache: dict | None = None,
             trajectories: dict | None = None,
             record: Sequence[str] = (),
             compiler_options: dict | None = None) -> dict:
  """Run `episodes` episodes of each probe; {probe: {'success', 'ci95', 'n', 'episodes', 'posed',
  'seconds', 'phases'}}.

  An episode whose house does not allow the probe's instruction (the setter finds no feasible
  one at reset: e.g. `position` in a playroom with no furniture) gets no instruction and is not
  scored: 'n' counts the scored episodes, 'posed' = n / episodes, 'success' is over those n.

  'phases': {name: value} of `playhouse_mjx.phases` (`phases.names(probe)`; {} for probes without
  phases), averaged over the episodes: shares of episodes, `min_dist` in metres.
  'answer_prior' (question probes only): `answer_prior` of the scored episodes, the success of
  always giving the one best answer: the base rate a question answered from habit alone gets.

  `outcomes`: also 'won', each episode's success (0/1) in episode order.
  `cache`: a dict kept by the caller between calls (e.g. an agent's checkpoints during training,
  `AgentPolicy.bind`, or the agent, expert and random policy of one evaluation): envs, resets and
  compiled rollouts are built on the first call that needs them and reused after.
  `record` + `trajectories`: for each probe named in `record`, `trajectories[probe]` gets the first
  episode's states (numpy, leading axis: the reset state, then one per macro step up to the
  probe's limit), read from the same compiled rollout (`experiments.videos` draws GIFs from it).
  `compiler_options`: XLA options of every compile (e.g. `cpu_compiler_options(1)`); a `cache`
  keeps the programs compiled with the options of the call that built them.

  Probes that need the same house switches share one env and one compiled rollout (the probe id
  is a traced argument of the reset; see reset_probe). `env_config` is the base config
  (default: default_config()); `env_factory(cfg)` builds the env (default: Playhouse). With
  several processes every process must call it alike: each runs its share of the batches and
  all return the gathered results (trajectories: on the process that ran batch 0).
  """
  probes = _check(probes, episodes, batch_size)
  bad = [p for p in record if p not in probes]
  if bad or isinstance(record, str):
    raise ValueError(f'record={record!r}: expected a tuple of the evaluated probes {probes}')
  if record and trajectories is None:
    raise ValueError('record needs a `trajectories` dict to fill')
  key = jax.random.key(0) if key is None else key
  batch_size = int(min(episodes, batch_size or 64))
  if env_factory is None:
    from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
    env_factory = Playhouse
  results = {}
  n_batches = -(-episodes // batch_size)
  pi, pc = jax.process_index(), jax.process_count()
  mine = range(pi, n_batches, pc)
  progress = progress and pi == 0
  cache = {} if cache is None else cache
  device = jax.local_devices()[0]
  for group in _groups(probes):
    env, rollout, reset, init, phase_init = _compiled_group(group, env_config, env_factory, policy,
                                                            batch_size, cache, compiler_options)
    params = getattr(policy, 'params', None)
    for name in group:
      pid = jnp.int32(probes_lib.PROBE_NAMES.index(name))
      n_chunks = -(-probes_lib.probe_steps(name) // (specs.MACRO * CHUNK))
      bar = tqdm(total=len(mine) * n_chunks, desc=name, disable=not progress)
      wins, posed, vals, accepts, t0 = {}, {}, {}, {}, time.time()
      pkey = jax.random.fold_in(key, probes_lib.PROBE_NAMES.index(name))
      for b in mine:
        wins[b], posed[b], accepts[b], v, path = _play_batch(
            (reset, init, rollout, phase_init), name, pid, jax.random.fold_in(pkey, b), batch_size,
            n_chunks, params, device, b == 0 and name in record, bar)
        if v is not None:
          vals[b] = v
        if path is not None:
          trajectories[name] = path
      bar.close()
      results[name] = _probe_result(name, (wins, posed, vals, accepts), n_batches, batch_size,
                                    episodes, outcomes)
      results[name]['seconds'] = time.time() - t0
  return {p: results[p] for p in probes}


def _play_batch(fns, name: str, pid, bkey, batch_size: int, n_chunks: int, params, device,
                record: bool, bar):
  """One batch of probe `name`'s episodes, played to the probe's limit in `n_chunks` compiled
  chunks: -> (won, posed, accepted answers, phase values or None, first episode's trajectory or
  None), numpy."""
  reset, init, rollout, phase_init = fns
  k_reset, k_init, k_run = jax.random.split(bkey, 3)
  # Committed to one device like the rollout's outputs (with committed parameters, e.g. from a
  # checkpoint), so the second chunk does not compile the rollout again.
  states = jax.device_put(reset(jax.random.split(k_reset, batch_size), pid), device)
  carry = jax.device_put(init(k_init, states), device)
  posed = np.asarray(states.game.prompt >= 0)  # the house allowed the probe's instruction
  accepts = {  # each question's accepted answers, for the constant-answer base rate
      k: np.asarray(states.game.extra['accept'][:, i], np.float32) for i, k in enumerate(ACCEPT_KEYS)
  }
  acc = phase_init(states) if phases_lib.names(name) else None
  path = [jax.tree.map(lambda x: x[None], first_episode(states))] if record else None
  for ci in range(n_chunks):
    out = rollout(states, carry, jax.random.fold_in(k_run, ci), params, trace=record, acc=acc)
    states, carry = out[:2]
    acc = acc if acc is None else out[-1]
    if path is not None:
      path.append(out[2])
    bar.update(1)
  vals = None if acc is None else jax.device_get(phases_lib.episode_values(acc))
  if path is not None:
    n = probes_lib.probe_steps(name) // specs.MACRO + 1
    path = jax.tree.map(lambda *x: np.concatenate(x)[:n], *jax.device_get(path))
  return np.asarray(states.game.n_success > 0), posed, accepts, vals, path


def _probe_result(name: str, per_batch, n_batches: int, batch_size: int, episodes: int,
                  outcomes: bool) -> dict:
  """One probe's entry of `evaluate`'s result (less 'seconds') from its batches' outputs
  (won, posed, phase values, accepted answers: {batch: ...} of this process), gathered over
  every process."""
  wins, posed, vals, accepts = per_batch
  won = _gather(wins, n_batches, batch_size)[:episodes].astype(bool)
  ok = _gather(posed, n_batches, batch_size)[:episodes].astype(bool)
  per_episode = _gather_values(vals, n_batches, batch_size, phases_lib.names(name))
  accepted = _gather_values(accepts, n_batches, batch_size, ACCEPT_KEYS)
  # Scored over the episodes whose house allowed the probe's instruction (a position probe in a
  # room with no furniture and every object already near another has none): the others measure
  # nothing, for any policy.
  n, k = int(ok.sum()), int((won & ok).sum())
  res = {
      'success': k / n if n else 0.0,
      'ci95': wilson(k, n),
      'n': n,
      'episodes': int(episodes),
      'posed': n / episodes,
      'phases': phases_lib.summary({
          p: v[:episodes][ok] for p, v in per_episode.items()
      }, name)
  }
  if n:
    prior = answer_prior(np.stack([accepted[a][:episodes][ok] for a in ACCEPT_KEYS], -1))
    if prior is not None:
      res['answer_prior'] = prior
  if outcomes:
    res['won'] = [int(w) for w in won]
  return res


# ---- reports -----------------------------------------------------------------------------------
# Game.extra['accept'] (a question's accepted answer ids, -1 = none): one key per slot, the
# same on every process (a test checks the count against language.game.empty_game).
ACCEPT_KEYS = ('accept0', 'accept1', 'accept2', 'accept3')


def answer_prior(accept: np.ndarray) -> dict | None:
  """The question base rate: the share of episodes a solver that always gives one answer would
  win, with the best such answer. `accept` i32[n, 4]: each scored episode's accepted answer ids
  (-1 = none; `Game.extra['accept']` at reset). None when no episode asks a question."""
  ids = np.asarray(accept, np.int64)
  if ids.size == 0 or (ids < 0).all():
    return None
  counts = np.zeros(int(ids.max()) + 1, np.int64)
  for row in ids:  # an episode counts once per answer it accepts
    for a in set(int(x) for x in row if x >= 0):
      counts[a] += 1
  best = int(counts.argmax())
  return {
      'share': float(counts[best] / len(ids)),
      'answer': prompts.answer_words(best)[0],
      'answer_id': best
  }


def phase_columns(results: dict) -> list[str]:
  """The phase names any probe of `results` reports, in `phases.ORDER` (results written before
  phases existed have none)."""
  seen = {k for r in results.values() for k in r.get('phases', {})}
  return [k for k in phases_lib.ORDER if k in seen]


def write_report(results: dict, out: str, title: str = '') -> dict:
  """results.csv, results.md, results.json and results.png (bars + 95% CI) under `out`; the csv
  has a column per phase (empty where a probe has none), the md a second table of them."""
  os.makedirs(out, exist_ok=True)
  names = list(results)
  cols = phase_columns(results)
  paths = {k: os.path.join(out, f'results.{k}') for k in ('csv', 'md', 'json', 'png')}
  with open(paths['csv'], 'w', newline='') as f:
    w = csv.writer(f)
    w.writerow(['probe', 'success', 'ci95_lo', 'ci95_hi', 'n'] + cols)
    for p in names:
      r, ph = results[p], results[p].get('phases', {})
      w.writerow([p, f"{r['success']:.4f}", f"{r['ci95'][0]:.4f}", f"{r['ci95'][1]:.4f}", r['n']] +
                 [f'{ph[c]:.4f}' if c in ph else '' for c in cols])
  with open(paths['md'], 'w') as f:
    f.write((f'### {title}\n\n' if title else '') + '| probe | success | 95% CI | n | always one '
            'answer |\n|---|---|---|---|---|\n')
    for p in names:
      r, pr = results[p], results[p].get('answer_prior')
      f.write(
          f"| {p} | {r['success']:.1%} | {r['ci95'][0]:.1%} – {r['ci95'][1]:.1%} | {r['n']} | " +
          (f"{pr['share']:.1%} ({pr['answer']})" if pr else '-') + ' |\n')
    if cols:
      f.write('\nPhases (share of episodes; min_dist: closest distance to the target, mean, m)\n\n'
              '| probe | ' + ' | '.join(cols) + ' |\n' + '|---' * (len(cols) + 1) + '|\n')
      for p in names:
        ph = results[p].get('phases', {})
        if ph:
          f.write(f'| {p} | ' +
                  ' | '.join(phases_lib.fmt(c, ph[c]) if c in ph else '-' for c in cols) + ' |\n')
  with open(paths['json'], 'w') as f:
    json.dump(results, f, indent=1)
  import matplotlib  # pylint: disable=g-import-not-at-top
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt  # pylint: disable=g-import-not-at-top
  fig, ax = plt.subplots(figsize=(1.1 * len(names) + 2, 3.2))
  s = np.array([results[p]['success'] for p in names])
  lo = np.array([results[p]['ci95'][0] for p in names])
  hi = np.array([results[p]['ci95'][1] for p in names])
  ax.bar(names, s, color='#4c72b0', yerr=[np.maximum(s - lo, 0), np.maximum(hi - s, 0)], capsize=4)
  ax.set_ylim(0, 1)
  ax.set_ylabel('success rate')
  ax.set_title(title or 'scripted probe tasks (95% Wilson CI)')
  fig.tight_layout()
  fig.savefig(paths['png'], dpi=120)
  plt.close(fig)
  return paths


def main(argv=None):
  p = argparse.ArgumentParser(description='Evaluate a policy on the scripted probe tasks.')
  p.add_argument('--policy', choices=('random', 'expert'), default='random')
  p.add_argument('--probes',
                 default=','.join(probes_lib.PAPER_PROBES),
                 help=f'comma-separated, from: {",".join(probes_lib.PROBE_NAMES)}')
  p.add_argument('--episodes', type=int, default=100)
  p.add_argument('--batch-size', type=int, default=None)
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--config', choices=tuple(config_lib.PRESETS), default='default')
  p.add_argument('--physics',
                 choices=('kinematic', 'mjx'),
                 default='kinematic',
                 help='cfg.physics backend of the probe episodes')
  p.add_argument('--out', default='eval_results')
  p.add_argument('--no-progress', action='store_true')
  a = p.parse_args(argv)
  cfg = config_lib.preset(a.config)
  cfg.physics = a.physics
  policy = random_policy() if a.policy == 'random' else expert_policy()
  try:
    res = evaluate(policy,
                   a.probes,
                   a.episodes,
                   jax.random.key(a.seed),
                   a.batch_size,
                   cfg,
                   progress=not a.no_progress)
  except ValueError as e:
    p.error(str(e))
  paths = write_report(
      res, a.out, f'{a.policy} policy, {a.episodes} episodes per probe, '
      f'{a.physics} physics')
  for name, r in res.items():
    print(json.dumps({'probe': name, **r}))
  print(json.dumps({'written': paths}))


if __name__ == '__main__':
  main()
