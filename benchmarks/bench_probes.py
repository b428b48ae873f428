"""Probe-suite benchmark: the six paper probes x N episodes with a policy; JSON lines on stdout.

    python benchmarks/bench_probes.py                      # expert, 6 x 100, default house
    python benchmarks/bench_probes.py --policy random --episodes 100 --config tiny

Prints one JSON line per probe (success, 95% CI, n, seconds) and a summary line with the wall
time (compile included: it lands in the first probe of each group), backend and device. Target (issue 4): expert
6 x 100 on the 2-core CPU in <= 15 minutes, >= 95% on every probe; random <= 10%.
"""
from __future__ import annotations

import argparse
import json
import platform
import time

import jax

from playhouse_mjx import config as config_lib
from playhouse_mjx import evaluate as ev
from playhouse_mjx import probes


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument('--policy', choices=('expert', 'random'), default='expert')
  p.add_argument('--probes', default=','.join(probes.PAPER_PROBES))
  p.add_argument('--episodes', type=int, default=100)
  p.add_argument('--batch-size', type=int, default=100)
  p.add_argument('--config', choices=tuple(config_lib.PRESETS), default='default')
  p.add_argument('--physics',
                 choices=('kinematic', 'mjx'),
                 default='kinematic',
                 help='cfg.physics backend the episodes run on')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--out', default='', help='also write results.{csv,md,json,png} here')
  a = p.parse_args(argv)
  cfg = config_lib.preset(a.config)
  cfg.physics = a.physics
  policy = ev.expert_policy() if a.policy == 'expert' else ev.random_policy()
  t0 = time.time()
  res = ev.evaluate(policy,
                    a.probes,
                    a.episodes,
                    jax.random.key(a.seed),
                    a.batch_size,
                    cfg,
                    progress=True)  # tqdm bars on stderr; the JSON lines stay on stdout
  wall = time.time() - t0
  for name, r in res.items():
    print(json.dumps({'bench': 'probes', 'probe': name, 'policy': a.policy, **r}), flush=True)
  run_s = sum(r['seconds'] for r in res.values())
  print(json.dumps({
      'bench':
          'probes_summary',
      'policy':
          a.policy,
      'config':
          a.config,
      'physics':
          a.physics,
      'episodes':
          a.episodes,
      'batch_size':
          a.batch_size,
      'probes':
          list(res),
      'wall_s':
          round(wall, 1),
      'probe_s_sum':
          round(run_s, 1),
      'setup_s':
          round(wall - run_s, 1),
      'note':
          'each probe group compiles on its first probe, so that probe\'s seconds include compile',
      'min_success':
          min(r['success'] for r in res.values()),
      'max_success':
          max(r['success'] for r in res.values()),
      'backend':
          jax.default_backend(),
      'device':
          str(jax.devices()[0]),
      'cpu_count':
          __import__('os').cpu_count(),
      'machine':
          platform.machine()
  }),
        flush=True)
  if a.out:
    ev.write_report(res, a.out, f'{a.policy} policy, {a.episodes} episodes per probe')


if __name__ == '__main__':
  main()
