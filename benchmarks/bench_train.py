"""Benchmark the MIA train step: steps/s, frames/s and model FLOPs utilisation (MFU).

  python benchmarks/bench_train.py --config baseline            # GPU, bf16 (config default)
  python benchmarks/bench_train.py --config tiny --steps 3      # CPU smoke test

Runs the data-parallel (shard_map) step over all local devices on a fixed fake batch already on
device (so it measures the model, not the input pipeline). FLOPs per step are counted two ways:
`flops_xla` = XLA cost analysis of the compiled step (its while-loop bodies are counted once, so
the LSTM scans are undercounted) and `flops_analytic` = matmul+conv FLOPs from the jaxpr with
scan trip counts (mia_jax.flops). MFU uses the analytic count over the devices' dense bf16 peak
(H100/H200 SXM: 989e12 FLOP/s each). frames/s counts env steps (B * K * 8 per train step).
Prints one JSON line (and appends it to --out if given).
"""
from __future__ import annotations

import argparse
import glob
import gzip
import json
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import mia_jax  # noqa: E402
from experiments.configs import mia as mia_configs  # noqa: E402
from mia_jax import parallel  # noqa: E402
from mia_jax.flops import count_flops  # noqa: E402
from playhouse_mjx import specs  # noqa: E402

PEAK_BF16 = {'H100': 989e12, 'H200': 989e12, 'A100': 312e12}


def profile_summary(trace_dir: str, steps: int, top: int = 25) -> dict:
  """Where a step's time goes: total duration per op name over the trace's device tracks (GPU
  streams; all tracks if there is no device track, e.g. on CPU), per step, largest first."""
  paths = glob.glob(os.path.join(trace_dir, '**', '*.trace.json.gz'), recursive=True)
  if not paths:
    return {'error': f'no perfetto trace under {trace_dir}'}
  with gzip.open(max(paths, key=os.path.getmtime), 'rt') as f:
    trace = json.load(f)
  events = trace['traceEvents'] if isinstance(trace, dict) else trace
  names = {
      e['pid']: e['args']['name']
      for e in events
      if e.get('ph') == 'M' and e.get('name') == 'process_name'
  }
  dev = {p for p, n in names.items() if 'gpu' in n.lower() or 'device:' in n.lower()}
  per_op, total = {}, 0.0
  for e in events:
    if e.get('ph') != 'X' or (dev and e.get('pid') not in dev):
      continue
    d = float(e.get('dur', 0.0)) / steps / 1e3  # us -> ms per step
    per_op[e['name']] = per_op.get(e['name'], 0.0) + d
    total += d
  kinds = {}  # 'fusion.12', 'fusion.40' -> 'fusion': which kind of kernel the time goes to
  for n, v in per_op.items():
    k = re.sub(r'[._]\d+$', '', n)
    kinds[k] = kinds.get(k, 0.0) + v
  rank = lambda d: [[n[:120], round(v, 4)]
                    for n, v in sorted(d.items(), key=lambda kv: -kv[1])[:top]]
  return {
      'tracks': sorted(names[p] for p in dev) or ['(all)'],
      'busy_ms_per_step': total,
      'top_ms_per_step': rank(per_op),
      'kinds_ms_per_step': rank(kinds)
  }


def peak_flops(device) -> float | None:
  kind = device.device_kind
  for k, v in PEAK_BF16.items():
    if k in kind:
      return v
  return None


def _override(p, c, item: str) -> None:
  """`a.b=value` of --set onto config `c` (a literal of the field's type), or a usage error."""
  import ast
  key, sep, text = item.partition('=')
  *parents, leaf = key.split('.')
  try:
    parent = c
    for k in parents:
      parent = parent[k]
    old = parent[leaf]
  except (KeyError, AttributeError):
    p.error(f'--set {item!r}: {key!r} is not a field of mia.py:{c.variant}')
  try:
    value = ast.literal_eval(text)
  except (ValueError, SyntaxError):
    value = text  # a bare word: a string field
  if not sep or type(value) is not type(old) and not (isinstance(old, float) and
                                                      isinstance(value, int)):
    p.error(f'--set {item!r}: expected {key}=<{type(old).__name__}> (now {old!r})')
  parent[leaf] = type(old)(value)


def _parse(argv):
  """Flags -> (flags, the experiment config with their overrides)."""
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--config', default='baseline', help=f'one of {mia_configs.VARIANTS}')
  p.add_argument('--batch_size', type=int, default=None, help='global batch (default: config)')
  p.add_argument('--unroll', type=int, default=None, help='K (default: config)')
  p.add_argument('--bf16', type=int, default=None, help='1/0 to override train.bf16')
  p.add_argument('--grad_accum', type=int, default=None)
  p.add_argument('--onehot_embed',
                 type=int,
                 default=None,
                 help='1/0 to override model.onehot_embed (vocab lookups as one-hot matmuls)')
  p.add_argument('--steps', type=int, default=20, help='timed steps')
  p.add_argument('--warmup', type=int, default=3, help='untimed steps after compile')
  p.add_argument('--profile',
                 default=None,
                 help='write a jax.profiler trace of 3 steps here '
                 '(and put the top ops by device time, from its perfetto trace, in the JSON line)')
  p.add_argument('--out', default=None, help='append the JSON line to this file')
  p.add_argument('--set',
                 action='append',
                 default=[],
                 metavar='A.B=VALUE',
                 help='override a config field (a Python literal, typed like the default), e.g. '
                 '--set model.width=128 --set "model.vision_strides=(2,2,2,1)"; repeatable')
  a = p.parse_args(argv)

  c = mia_configs.get_config(a.config)
  for item in a.set:
    _override(p, c, item)
  if a.batch_size:
    c.train.batch_size = a.batch_size
  if a.unroll:
    c.train.unroll = a.unroll
  if a.bf16 is not None:
    c.train.bf16 = bool(a.bf16)
  if a.grad_accum:
    c.train.grad_accum = a.grad_accum
  if a.onehot_embed is not None:
    c.model.onehot_embed = bool(a.onehot_embed)
  return a, c


def _time(compiled, state, batch, a):
  """`a.warmup` untimed then `a.steps` timed steps (and a profile of 3 with `a.profile`) ->
  (seconds a step, the last metrics)."""
  for _ in range(a.warmup):
    state, m = compiled(state, batch)
  jax.block_until_ready(m)
  t0 = time.time()
  for _ in range(a.steps):
    state, m = compiled(state, batch)
  jax.block_until_ready(m)
  dt = (time.time() - t0) / a.steps
  if a.profile:
    with jax.profiler.trace(a.profile, create_perfetto_trace=True):
      for _ in range(3):
        state, m = compiled(state, batch)
      jax.block_until_ready(m)
  return dt, m


def main(argv=None):
  a, c = _parse(argv)
  devices = jax.local_devices()
  mesh = parallel.make_mesh(devices)
  n = len(devices)
  b, k = c.train.batch_size, c.train.unroll

  state = mia_jax.create_train_state(c, jax.random.key(0))
  batch = mia_jax.fake_batch(c, jax.random.key(1))
  # Model FLOPs are those of the gather lookup: a one-hot embedding's matmul is not model work.
  c_flops = c.copy_and_resolve_references()
  c_flops.model.onehot_embed = False
  per_device_step = mia_jax.make_train_step(c_flops, axis_name=None)
  local = jax.tree.map(lambda x: jax.ShapeDtypeStruct((x.shape[0] // n,) + x.shape[1:], x.dtype),
                       batch)
  flops_analytic = count_flops(per_device_step, state, local) * n

  step = parallel.shard_map_step(mia_jax.make_train_step(c, 'data'), mesh, state, donate=True)
  state, batch = parallel.place(state, batch, mesh)
  t0 = time.time()
  compiled = step.lower(state, batch).compile()
  compile_s = time.time() - t0
  cost = compiled.cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  flops_xla = float(cost.get('flops', float('nan'))) * n if cost else float('nan')

  dt, m = _time(compiled, state, batch, a)
  peak = peak_flops(devices[0])
  res = {
      'bench': 'train_step',
      'config': a.config,
      'overrides': a.set,
      'device': devices[0].device_kind,
      'platform': devices[0].platform,
      'n_devices': n,
      'global_batch': b,
      'unroll': k,
      'bf16': bool(c.train.bf16),
      'grad_accum': int(c.train.grad_accum),
      'onehot_embed': bool(c.model.onehot_embed),
      'params': mia_jax.count_parameters(c),
      'compile_s': round(compile_s, 2),
      'step_s': dt,
      'steps_per_s': 1.0 / dt,
      'frames_per_s': b * k * specs.MACRO / dt,
      'observations_per_s': b * k / dt,
      'flops_analytic_per_step': flops_analytic,
      'flops_xla_per_step': flops_xla,
      'mfu_analytic': (flops_analytic / dt / (peak * n)) if peak else None,
      'mfu_xla': (flops_xla / dt / (peak * n)) if peak else None,
      'peak_flops_per_device': peak,
      'loss': float(np.asarray(m['loss/total'])),
      'jax': jax.__version__,
  }
  if a.profile:
    res['profile_top'] = profile_summary(a.profile, steps=3)
  line = json.dumps(res)
  print(line, flush=True)
  if a.out:
    with open(a.out, 'a') as f:
      f.write(line + '\n')
  return res


if __name__ == '__main__':
  main()
