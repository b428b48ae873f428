"""How long the train step takes to lower and compile, and how big its program is.

  python benchmarks/bench_compile.py --config baseline                # 57.2 M, bf16, 32 x 16
  python benchmarks/bench_compile.py --config cpu --out results.jsonl
  python benchmarks/bench_compile.py --config size_16m --batch_size 64 --no_compile --flops

The GPU window's budget is compile time (80-160 s per train step on the H100/H200 of 2026-12-16);
the program structure that costs it (unrolled Python loops, scans, fusions) is the same on this
CPU. Times the single-device step `jax.jit(make_train_step(cfg, None)).lower(state, batch)` and
its `.compile()` with the persistent compilation cache off, and counts ops in the lowered
StableHLO (`stablehlo_ops`, `while_loops`) and in the compiled HLO (`hlo_instructions`,
`hlo_while`). The state and batch are shape-only (no parameters are initialised). `--flops` adds
the analytic matmul + conv FLOPs of the step (mia_jax.flops, scan trip counts included). Prints
one JSON line (and appends it to --out if given).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

import mia_jax  # noqa: E402
from experiments.configs import mia as mia_configs  # noqa: E402
from mia_jax.flops import count_flops  # noqa: E402


def stablehlo_counts(text: str) -> dict:
  """Op counts of a lowered module's StableHLO text: all ops, while loops, dots, convolutions."""
  ops = re.findall(r'= (?:"?)([a-z_]+\.[a-z_]+)', text)
  count = lambda name: sum(o == name for o in ops)
  return {
      'stablehlo_ops': len(ops),
      'while_loops': count('stablehlo.while'),
      'dots': count('stablehlo.dot_general'),
      'convolutions': count('stablehlo.convolution'),
      'stablehlo_chars': len(text),
  }


def hlo_counts(text: str) -> dict:
  """Instruction counts of a compiled module's HLO text (after XLA's passes and fusion)."""
  lines = [ln for ln in text.splitlines() if re.match(r'\s+(ROOT )?%?[\w.-]+ = ', ln)]
  return {
      'hlo_instructions': len(lines),
      'hlo_while': sum(' while(' in ln for ln in lines),
      'hlo_fusions': sum(' fusion(' in ln for ln in lines),
  }


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--config', default='baseline', help=f'one of {mia_configs.VARIANTS}')
  p.add_argument('--batch_size', type=int, default=None, help='batch (default: config)')
  p.add_argument('--unroll', type=int, default=None, help='K (default: config)')
  p.add_argument('--no_compile', action='store_true', help='lower only (HLO counts, no compile)')
  p.add_argument('--flops', action='store_true', help='add the analytic FLOPs per step')
  p.add_argument('--label', default='', help='free text put in the JSON line (the change)')
  p.add_argument('--out', default=None, help='append the JSON line to this file')
  a = p.parse_args(argv)
  jax.config.update('jax_enable_compilation_cache', False)

  c = mia_configs.get_config(a.config)
  if a.batch_size:
    c.train.batch_size = a.batch_size
  if a.unroll:
    c.train.unroll = a.unroll
  state = jax.eval_shape(lambda k: mia_jax.create_train_state(c, k), jax.random.key(0))
  batch = jax.eval_shape(lambda k: mia_jax.fake_batch(c, k), jax.random.key(1))
  step = jax.jit(mia_jax.make_train_step(c, None))
  t0 = time.time()
  lowered = step.lower(state, batch)
  lower_s = time.time() - t0
  res = {
      'bench': 'train_step_compile',
      'label': a.label,
      'config': a.config,
      'platform': jax.devices()[0].platform,
      'batch': c.train.batch_size,
      'unroll': c.train.unroll,
      'bf16': bool(c.train.bf16),
      'lower_s': round(lower_s, 2),
      'params': mia_jax.count_parameters(c),
      **stablehlo_counts(lowered.as_text()),
  }
  if a.flops:
    f = count_flops(mia_jax.make_train_step(c, None), state, batch)
    res.update(flops_per_step=f, gflop_per_observation=f / (res['batch'] * res['unroll']) / 1e9)
  if not a.no_compile:
    t0 = time.time()
    compiled = lowered.compile()
    res['compile_s'] = round(time.time() - t0, 2)
    res.update(hlo_counts(compiled.as_text()))
  res['jax'] = jax.__version__
  line = json.dumps(res)
  print(line, flush=True)
  if a.out:
    with open(a.out, 'a') as f:
      f.write(line + '\n')
  return res


if __name__ == '__main__':
  main()
