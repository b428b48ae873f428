"""Expert gate: success of the scripted expert per prompt type, scored by the game's own judge.

For every prompt type, `--games` fresh houses each get one instruction of that type (the setter's
own sampler restricted to that prompt's variants; `instr_per_episode = 1`), the expert acts until
the judge ends it (success, wrong answer or `instr_timeout`), and `Game.n_success` says whether it
succeeded. Rollouts are `jit(vmap(lax.scan))` in batches of `--batch`, without rendering (the
expert reads privileged state only). Prints one JSON line per prompt type and a summary line:

  {"prompt": "go", "games": 1000, "success": 0.993, "failures": [seed, ...], ...}
  {"summary": true, "min_success": ..., "gate": 0.98, "passed": ..., ...}

Usage: python benchmarks/bench_expert_gate.py --games 1000 [--config default|tiny] [--batch 256]
       [--prompts go,lift,...] [--seed 0]
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import playhouse_mjx as ph
from playhouse_mjx import expert as expert_lib
from playhouse_mjx import specs
from playhouse_mjx.env import Playhouse
from playhouse_mjx.language import prompts as P
from playhouse_mjx.language import setter as setter_lib

GATE = 0.98


def prompt_variants(prompt: str) -> np.ndarray:
  """bool[len(VARIANTS)]: the setter variants of one prompt type."""
  if prompt not in P.PROMPTS:
    raise ValueError(f'unknown prompt {prompt!r}; valid prompts: {", ".join(P.PROMPTS)}')
  return np.array([P.VARIANTS[v][0] == prompt for v in P.VARIANT_NAMES])


def force_instruction(state, key, cfg, mask):
  """Replace the episode's first instruction by one drawn from the variants in `mask`."""
  s = setter_lib.sample_instruction(key, state, cfg, jnp.asarray(mask), probe_mode=False)
  g = state.game
  ok = s['ok']
  pick = lambda new, old: jnp.where(ok, new, old)
  game = g.replace(
      prompt=pick(s['prompt'], -1), args=pick(s['args'], g.args), answer=pick(s['answer'], g.answer),
      setter_text=pick(s['text'], g.setter_text), t_instr=jnp.zeros((), jnp.int32),
      dwell=jnp.zeros((), jnp.int32), n_instr=ok.astype(jnp.int32), success=jnp.zeros((), bool),
      extra={**g.extra, 'accept': pick(s['accept'], g.extra['accept']),
             'variant': pick(s['variant'], g.extra['variant']), 'tpl': pick(s['tpl'], g.extra['tpl'])})
  return state.replace(game=game, obs={**state.obs, 'text': game.setter_text}), ok


class Runner:
  """Batched games of one prompt type, stepped in jitted chunks until every game has ended."""

  def __init__(self, cfg, mask, steps, chunk=32):
    self.env, self.ex = Playhouse(cfg), expert_lib.Expert(cfg)
    self.cfg, self.mask, self.steps, self.chunk = cfg, mask, steps, chunk
    self._start = jax.jit(jax.vmap(self._start_one))
    self._run = jax.jit(jax.vmap(self._chunk_one))

  def _start_one(self, key):
    k_reset, k_instr, k_act = jax.random.split(key, 3)
    state = self.env.reset(k_reset)
    state, ok = force_instruction(state, k_instr, self.cfg, self.mask)
    return (state, self.ex.init(state), k_act, jnp.full((), -1, jnp.int32)), ok

  def _chunk_one(self, carry):
    def body(c, _):
      st, es, key, t_end = c
      key, k = jax.random.split(key)
      a, es = self.ex.act(es, st, k)
      nxt = self.env.step(st, a)
      ended = (st.game.prompt >= 0) & (nxt.game.prompt < 0)
      t_end = jnp.where(ended & (t_end < 0), st.t + 1, t_end)
      return (nxt, es, key, t_end), None
    return jax.lax.scan(body, carry, None, length=self.chunk)[0]

  def __call__(self, keys):
    carry, ok = self._start(keys)
    done_steps = 0
    while done_steps < self.steps:
      carry = self._run(carry)
      done_steps += self.chunk
      st, t_end = carry[0], carry[3]
      if bool(jnp.all((t_end >= 0) | ~ok)):
        break
    st, t_end = carry[0], carry[3]
    return jax.device_get({'ok': ok, 'success': st.game.n_success > 0, 't_end': t_end,
                           'variant': st.game.extra['variant'], 'args': st.game.args})


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
  ap.add_argument('--games', type=int, default=1000, help='games per prompt type')
  ap.add_argument('--batch', type=int, default=256)
  ap.add_argument('--config', choices=('default', 'tiny'), default='default')
  ap.add_argument('--prompts', default='', help='comma list (default: every enabled prompt)')
  ap.add_argument('--seed', type=int, default=0)
  ap.add_argument('--steps', type=int, default=0, help='steps per game (default instr_timeout)')
  args = ap.parse_args(argv)
  if args.games < 1 or args.batch < 1:
    raise SystemExit(f'--games ({args.games}) and --batch ({args.batch}) must be >= 1')
  cfg = ph.default_config() if args.config == 'default' else ph.tiny_config()
  with cfg.unlocked():
    cfg.render_every_step = False  # the expert reads privileged state; pixels are not needed
    cfg.instr_per_episode = 1
  names = [p for p in (args.prompts.split(',') if args.prompts else P.PROMPTS) if p]
  if not args.prompts and not cfg.enable_clear:
    names = [p for p in names if p != 'clear']
  steps = args.steps or int(cfg.instr_timeout)
  batch = min(args.batch, args.games)
  results = []
  for name in names:
    run = Runner(cfg, prompt_variants(name), steps)
    t0 = time.time()
    oks, succ, t_end, seeds, variants = [], [], [], [], []
    for start in range(0, args.games, batch):
      ids = np.arange(start, start + batch)
      keys = jax.vmap(lambda i: jax.random.fold_in(
          jax.random.fold_in(jax.random.PRNGKey(args.seed), P.PROMPT_ID[name]), i))(jnp.asarray(ids))
      out = run(keys)
      n = min(batch, args.games - start)
      oks.append(out['ok'][:n]); succ.append(out['success'][:n]); t_end.append(out['t_end'][:n])
      seeds.append(ids[:n]); variants.append(out['variant'][:n])
    ok, sc = np.concatenate(oks), np.concatenate(succ)
    te, sd, va = np.concatenate(t_end), np.concatenate(seeds), np.concatenate(variants)
    valid = ok.astype(bool)
    n_valid = int(valid.sum())
    rate = float(sc[valid].mean()) if n_valid else float('nan')
    fails = sd[valid & ~sc.astype(bool)]
    per_var = {}
    for v in np.unique(va[valid]):
      m = valid & (va == v)
      per_var[P.VARIANT_NAMES[int(v)]] = {'games': int(m.sum()), 'success': float(sc[m].mean())}
    row = {'prompt': name, 'games': n_valid, 'infeasible': int((~valid).sum()),
           'success': round(rate, 4), 'failures': fails[:20].tolist(),
           'n_failures': int(len(fails)), 'by_variant': per_var,
           'mean_steps_to_end': float(te[valid & (te >= 0)].mean()) if (valid & (te >= 0)).any() else None,
           'seconds': round(time.time() - t0, 1)}
    print(json.dumps(row), flush=True)
    results.append(row)
  rates = [r['success'] for r in results if r['games']]
  print(json.dumps({'summary': True, 'config': args.config, 'games_per_prompt': args.games,
                    'steps': steps, 'seed': args.seed, 'min_success': min(rates) if rates else None,
                    'gate': GATE, 'passed': bool(rates) and min(rates) >= GATE,
                    'backend': jax.default_backend(), 'device': str(jax.devices()[0]),
                    'host': platform.node()}), flush=True)
  return 0


if __name__ == '__main__':
  sys.exit(main())
