"""Stage 1: write the run's expert demonstration sets (train + validation) to disk.

  python -m experiments.generate --config experiments/configs/mia.py:tiny --workdir runs/tiny

Skipped for `data.source='stream'` (the expert generates batches on the device during training).
Data go to `data.dir` when set (share one set between runs, e.g. the scaling grid), else to
`WORKDIR/data`. An interrupted generation continues where it stopped when rerun.
"""
from __future__ import annotations

import os

from experiments import common


def run(cfg, workdir: str) -> dict:
  """Write the sets; with several processes process 0 writes while the others wait."""
  if cfg.data.source == 'stream':
    return {'skipped': 'stream'}
  if not common.is_main():
    common.wait_for_all('generate')
    return {'skipped': 'written by process 0'}
  info = _generate(cfg, workdir)
  common.wait_for_all('generate')
  return info


def _generate(cfg, workdir: str) -> dict:
  from playhouse_mjx import config as config_lib
  from playhouse_mjx import evaluate as ev
  from playhouse_mjx.datasets import generate as gen
  d = cfg.data
  train_dir, val_dir = common.data_dirs(cfg, workdir)
  ecfg = common.playhouse_config(cfg)
  os.makedirs(os.path.dirname(train_dir), exist_ok=True)
  for out, n, seed in ((train_dir, d.episodes, d.seed), (val_dir, d.val_episodes, d.seed + 10_007)):
    rc = gen.generate(ecfg,
                      out,
                      episodes=int(n),
                      seed=int(seed),
                      env_name=config_lib.house_name(ecfg),
                      batch=int(d.gen_batch),
                      compiler_options=ev.cpu_compiler_options(cfg.xla_cpu_opt_level))
    if rc:
      raise SystemExit(f'error: generating {out} failed (exit {rc}); see the message above')
  return {'train': train_dir, 'val': val_dir, 'episodes': int(d.episodes)}


if __name__ == '__main__':
  common.launch(run)
