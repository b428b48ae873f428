"""Probe evaluation in 1 vs N local JAX processes: episodes per second (issue 19).

    python benchmarks/bench_multiprocess_eval.py --processes 1,2 --episodes 64 \
      --out benchmarks/results/multiprocess_eval_cpu.json

Each setting runs this file's `--worker` mode as that many processes (experiments.launch_local,
127.0.0.1, one CPU device each): every process first evaluates once to compile, then the timed
evaluation splits the batches of each probe over the processes (playhouse_mjx.evaluate). The
figure is episodes (all probes) / wall seconds of the timed call on process 0; the success rates
must be the same in every setting (same key, same batch size), which is checked.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def worker(a) -> None:
  from experiments import common
  common.initialize(a.coordinator, a.num_processes, a.process_id)
  import jax
  # evaluate() jits afresh on each call: the persistent cache makes the timed call reuse the
  # warm-up's executables (loaded, not compiled), so the figure is mostly rollout time.
  jax.config.update('jax_compilation_cache_dir', os.path.abspath(a.cache_dir))
  jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)
  jax.config.update('jax_persistent_cache_min_entry_size_bytes', 0)
  from playhouse_mjx import config as config_lib
  from playhouse_mjx import evaluate as ev
  cfg = config_lib.tiny_config() if a.config == 'tiny' else config_lib.default_config()
  pol = ev.random_policy() if a.policy == 'random' else ev.expert_policy()
  probes = tuple(a.probes.split(','))
  run = lambda n: ev.evaluate(pol, probes, n, jax.random.key(0), a.batch_size, cfg, progress=False)
  run(a.batch_size * jax.process_count())  # compile (each process one batch)
  t0 = time.time()
  res = run(a.episodes)
  wall = time.time() - t0
  if jax.process_index() == 0:
    print('RESULT ' + json.dumps({
        'processes': jax.process_count(),
        'devices': jax.device_count(),
        'wall_s': wall,
        'episodes': a.episodes * len(probes),
        'episodes_per_s': a.episodes * len(probes) / wall,
        'success': {
            p: r['success'] for p, r in res.items()
        }
    }),
          flush=True)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument('--processes', default='1,2')
  p.add_argument('--episodes', type=int, default=64, help='per probe')
  p.add_argument('--batch_size', type=int, default=16)
  p.add_argument('--probes', default='go,lift')
  p.add_argument('--policy', choices=('random', 'expert'), default='random')
  p.add_argument('--config', choices=('tiny', 'default'), default='tiny')
  p.add_argument('--out', default=None)
  p.add_argument('--note', default='')
  p.add_argument('--timeout', type=float, default=1200)
  p.add_argument('--cache_dir', default='/tmp/mia_bench_jax_cache')
  p.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
  p.add_argument('--coordinator', help=argparse.SUPPRESS)
  p.add_argument('--num_processes', type=int, help=argparse.SUPPRESS)
  p.add_argument('--process_id', type=int, help=argparse.SUPPRESS)
  a = p.parse_args(argv)
  if a.worker:
    worker(a)
    return 0
  rows = []
  args = [
      os.path.abspath(__file__), '--worker', '--episodes',
      str(a.episodes), '--batch_size',
      str(a.batch_size), '--probes', a.probes, '--policy', a.policy, '--config', a.config,
      '--cache_dir', a.cache_dir
  ]
  for n in (int(x) for x in a.processes.split(',')):
    cmd = [
        sys.executable, '-m', 'experiments.launch_local', '--num_processes',
        str(n), '--cpu_devices', '1', '--timeout',
        str(a.timeout), '--'
    ] + [sys.executable] + args
    if n == 1:  # one process: no coordinator at all, the plain single-process path
      cmd = [sys.executable] + args
    env = dict(os.environ, JAX_PLATFORMS='cpu', PYTHONPATH=ROOT)
    out = subprocess.run(cmd,
                         env=env,
                         capture_output=True,
                         text=True,
                         cwd=ROOT,
                         timeout=a.timeout + 60)
    line = next((l for l in out.stdout.splitlines() if 'RESULT ' in l), None)
    if out.returncode or line is None:
      print(out.stdout[-3000:], out.stderr[-3000:], file=sys.stderr)
      raise SystemExit(f'error: the {n}-process run failed (exit {out.returncode})')
    rows.append(json.loads(line.split('RESULT ', 1)[1]))
    print(json.dumps(rows[-1]), flush=True)
  same = all(r['success'] == rows[0]['success'] for r in rows)
  summary = {
      'bench': 'multiprocess_eval',
      'policy': a.policy,
      'config': a.config,
      'probes': a.probes.split(','),
      'episodes_per_probe': a.episodes,
      'batch_size': a.batch_size,
      'cpus': os.cpu_count(),
      'same_results': same,
      'speedup': rows[-1]['episodes_per_s'] / rows[0]['episodes_per_s'],
      'runs': rows,
      'note': a.note
  }
  print(json.dumps(summary))
  if a.out:
    with open(a.out, 'w') as f:
      json.dump(summary, f, indent=2)
  return 0 if same else 1


if __name__ == '__main__':
  sys.exit(main())
