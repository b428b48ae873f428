"""Stage 1: write the run's expert demonstration sets (train + validation) to disk.

  python -m experiments.generate --config experiments/configs/mia.py:tiny --workdir runs/tiny

Skipped for `data.source='stream'` (the expert generates batches on the device during training).
Data go to `data.dir` when set (share one set between runs, e.g. the scaling grid), else to
`WORKDIR/data`. An interrupted generation continues where it stopped when rerun.

  python -m experiments.generate --workdir runs/tiny --verify

reads every shard of both sets (checksums, counts), names each damaged one, moves it to
SET/.damaged/ and writes just those shards again: the same episodes, since a shard depends only on
the seed, its index and the generation arguments.
"""
from __future__ import annotations

import os

from experiments import common


def run(cfg, workdir: str, verify: bool = False) -> dict:
  """Write the sets (`verify`: check and mend them first); with several processes process 0
  writes while the others wait."""
  if cfg.data.source == 'stream':
    return {'skipped': 'stream'}
  if not common.is_main():
    common.wait_for_all('generate')
    return {'skipped': 'written by process 0'}
  info = _generate(cfg, workdir, verify)
  common.wait_for_all('generate')
  return info


def _set_aside_damaged(out: str) -> int:
  """--verify: damaged shards of the set at `out` moved aside (the generation below rewrites
  them); -> how many."""
  from playhouse_mjx.datasets import verify as verify_lib
  from playhouse_mjx.datasets import writer
  if not os.path.exists(os.path.join(out, writer.PROGRESS)):
    return 0  # not written yet: generation writes it whole
  damaged = verify_lib.check(out)
  if damaged:
    aside = verify_lib.set_aside(out, damaged)
    print(f'{out}: {len(damaged)} damaged, moved to {aside} and written again:\n' +
          verify_lib.describe(damaged))
  else:
    print(f'{out}: every shard intact')
  return len(damaged)


def _generate(cfg, workdir: str, verify: bool = False) -> dict:
  from playhouse_mjx import config as config_lib
  from playhouse_mjx import evaluate as ev
  from playhouse_mjx.datasets import generate as gen
  from playhouse_mjx.datasets import verify as verify_lib
  d = cfg.data
  train_dir, val_dir = common.data_dirs(cfg, workdir)
  ecfg = common.playhouse_config(cfg)
  os.makedirs(os.path.dirname(train_dir), exist_ok=True)
  mended = {}
  for out, n, seed in ((train_dir, d.episodes, d.seed), (val_dir, d.val_episodes, d.seed + 10_007)):
    if verify:
      mended[out] = _set_aside_damaged(out)
    rc = gen.generate(ecfg,
                      out,
                      episodes=int(n),
                      seed=int(seed),
                      env_name=config_lib.house_name(ecfg),
                      batch=int(d.gen_batch),
                      compiler_options=ev.cpu_compiler_options(cfg.xla_cpu_opt_level),
                      file_formats=tuple(d.file_formats))
    if rc:
      raise SystemExit(f'error: generating {out} failed (exit {rc}); see the message above')
    still = verify_lib.check(out) if verify else []
    if still:
      raise SystemExit(f'error: {out} is still damaged after mending:\n' +
                       verify_lib.describe(still))
  info = {'train': train_dir, 'val': val_dir, 'episodes': int(d.episodes)}
  if verify:
    info['mended_shards'] = mended
  return info


if __name__ == '__main__':
  from absl import flags
  flags.DEFINE_bool(
      'verify', False, 'Read every shard of both sets first (checksums, counts); write damaged '
      'ones again (moved to SET/.damaged/), the same episodes.')
  common.launch(run, {'verify': 'verify'})
