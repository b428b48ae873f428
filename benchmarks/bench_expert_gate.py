"""Expert gate benchmark: success of the scripted expert per prompt type, scored by the judge.

See `playhouse_mjx.expert.gate` for how games are made and scored. Prints one JSON line per prompt
type (success over feasible games, failure game ids, per-variant success, mean steps to success)
and a summary line with the gate (>= 0.98 on every prompt type).

Usage: python benchmarks/bench_expert_gate.py --games 1000 [--config default|tiny|playroom] [--batch 256]
       [--physics kinematic|mjx] [--prompts go,lift,clear,drum_lift,...] [--seed 0] [--steps N]
       [--out results.jsonl]
       python benchmarks/bench_expert_gate.py --speed 256   # ms per expert.act vs env.step
A failing game is reproduced by its prompt, id and seed (`gate.game_keys(seed, prompt, [id])`).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax

import playhouse_mjx as ph
from playhouse_mjx.expert import gate


def speed(cfg, batch: int, reps: int = 20) -> dict:
  """Seconds per batched call of expert.act vs env.step (no rendering), to show the expert's
  share of a data-stream step."""
  from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
  from playhouse_mjx import expert as expert_lib  # pylint: disable=g-import-not-at-top
  cfg = gate.gate_config(cfg)
  env, ex = Playhouse(cfg), expert_lib.Expert(cfg)
  keys = jax.random.split(jax.random.PRNGKey(0), batch)
  st = jax.jit(jax.vmap(env.reset))(keys)
  es = jax.jit(jax.vmap(ex.init))(st)
  act = jax.jit(jax.vmap(ex.act))
  step = jax.jit(jax.vmap(env.step))
  a, _ = act(es, st, keys)
  jax.block_until_ready(step(st, a))
  t0 = time.time()
  for _ in range(reps):
    a, es2 = act(es, st, keys)
  jax.block_until_ready(a)
  t_act = (time.time() - t0) / reps
  t0 = time.time()
  for _ in range(reps):
    s2 = step(st, a)
  jax.block_until_ready(s2.t)
  t_step = (time.time() - t0) / reps
  return {
      'speed': True,
      'batch': batch,
      'act_ms': round(t_act * 1e3, 2),
      'env_step_ms': round(t_step * 1e3, 2),
      'act_per_s': round(batch / t_act, 1),
      'backend': jax.default_backend()
  }


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
  ap.add_argument('--games', type=int, default=1000, help='games per prompt type')
  ap.add_argument('--batch', type=int, default=256)
  ap.add_argument('--config', choices=tuple(ph.PRESETS), default='default')
  ap.add_argument('--physics',
                  choices=('kinematic', 'mjx'),
                  default='kinematic',
                  help='cfg.physics backend the games run on')
  ap.add_argument(
      '--prompts',
      default='',
      help='comma list of gate types (default: all of gate.TYPES, the transfer ones too)')
  ap.add_argument('--seed', type=int, default=0)
  ap.add_argument('--steps', type=int, default=0, help='steps per game (default instr_timeout)')
  ap.add_argument('--out',
                  default='',
                  help='also write the JSON lines here, after a first line with the command')
  ap.add_argument('--speed',
                  type=int,
                  default=0,
                  help='only time expert.act vs env.step at this batch size')
  args = ap.parse_args(argv)
  cfg = ph.preset(args.config)
  cfg.physics = args.physics
  if args.speed:
    print(json.dumps(speed(cfg, args.speed)), flush=True)
    return 0
  names = [p for p in args.prompts.split(',') if p] or None
  # pylint: disable-next=consider-using-with
  out = open(args.out, 'w', encoding='utf-8') if args.out else None

  def emit(row):
    print(json.dumps(row), flush=True)
    if out:
      out.write(json.dumps(row) + '\n')
      out.flush()

  emit({
      'command':
          ' '.join(['python', 'benchmarks/bench_expert_gate.py'] +
                   list(sys.argv[1:] if argv is None else argv))
  })
  t0 = time.time()
  try:
    rows = gate.evaluate(cfg,
                         names,
                         games=args.games,
                         batch=args.batch,
                         seed=args.seed,
                         steps=args.steps or None,
                         log=emit)
  except ValueError as e:
    raise SystemExit(str(e)) from e
  rates = [r['success'] for r in rows if r['success'] is not None]
  emit({
      'summary': True,
      'config': args.config,
      'physics': args.physics,
      'games_per_prompt': args.games,
      'batch': args.batch,
      'seed': args.seed,
      'min_success': min(rates) if rates else None,
      'gate': gate.GATE,
      'passed': bool(rates) and min(rates) >= gate.GATE,
      'seconds': round(time.time() - t0, 1),
      'backend': jax.default_backend(),
      'device': str(jax.devices()[0]),
      'host': platform.node()
  })
  if out:
    out.close()
  return 0


if __name__ == '__main__':
  sys.exit(main())
