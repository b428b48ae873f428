"""XLA's CPU backend optimisation level: compile time against run time of the probe rollout's core.

  python benchmarks/bench_cpu_opt_level.py --levels 3,1,0 --out benchmarks/results/cpu_opt_level_cpu.jsonl

Compiles (in a fresh process per level, so no cache is shared) a jitted scan of 8 vmapped tiny-house
env steps (batch 4, no rendering: the inner loop of every probe rollout) with
`compiler_options={'xla_backend_optimization_level': L}`, then times 5 calls. One JSON line per
level. Why: on a 2-core CPU the short evaluations of small configs spend most of their time in
XLA compiles, so the config key `xla_cpu_opt_level` picks the level of the env-side programs.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def one(level: int) -> dict:
  import jax
  from playhouse_mjx import config, specs
  from playhouse_mjx.env import Playhouse
  cfg = config.tiny_config()
  cfg.render_every_step = False
  env = Playhouse(cfg)
  s = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 4))
  a = specs.random_action(jax.random.key(1), (4,))

  def eight(s, a):
    return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, a), None), s, None, length=8)[0]

  f = jax.jit(eight, compiler_options={'xla_backend_optimization_level': level})
  t0 = time.perf_counter()
  jax.block_until_ready(f(s, a))
  t1 = time.perf_counter()
  for _ in range(5):
    s = f(s, a)
  jax.block_until_ready(s)
  return dict(level=level,
              first_call_s=round(t1 - t0, 2),
              run_5_calls_s=round(time.perf_counter() - t1, 4),
              machine=platform.node(),
              cpus=os.cpu_count(),
              jax=jax.__version__)


def main():
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--levels', default='3,1,0')
  p.add_argument('--out', default='')
  p.add_argument('--one', type=int, default=None, help=argparse.SUPPRESS)
  a = p.parse_args()
  if a.one is not None:
    print(json.dumps(one(a.one)))
    return
  for lv in a.levels.split(','):
    r = subprocess.run([sys.executable, __file__, '--one', lv], capture_output=True, text=True)
    line = r.stdout.strip().splitlines()[-1] if r.returncode == 0 else json.dumps(
        dict(level=int(lv), error=r.stderr[-500:]))
    print(line, flush=True)
    if a.out:
      with open(a.out, 'a') as f:
        f.write(line + '\n')


if __name__ == '__main__':
  main()
