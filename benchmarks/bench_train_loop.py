"""Training throughput of the whole loop (disk loader + train step + logging), beside the step alone.

  python benchmarks/bench_train_loop.py --config cpu --steps 150
  python benchmarks/bench_train_loop.py --config cpu --data runs/data_cpu --variants fast,slow

`bench_train.py` times the jitted step on a batch already on the device; a real run also reads
windows from disk, decodes frames, logs and checkpoints. This runs `mia_jax.trainer.train` (the
code `experiments.train` runs) for `--steps` steps on a data set (by default a fake one of
`--episodes` 600-step episodes, written once under --workdir) in each variant, one after the
other in one process, and prints one JSON line per variant: the loop's steady seconds per step
(log intervals after the first, so compile and the first reads are left out), the step alone on
the same machine, and observations per second. Variants:
  fast  train.prefetch = 2, data.cache_mb = 4096 (the defaults)
  slow  no prefetch, a 64-episode-sized cache (what runs did before both existed)
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

VARIANTS = {
    'fast': dict(prefetch=2, cache_mb=4096.0),
    'slow': dict(prefetch=0, cache_mb=64 * 2.3),  # 64 fake 600-step episodes of ~2.3 MB
}


def step_alone(cfg, steps: int) -> float:
  """Seconds per jitted train step on a fixed batch already on the device."""
  import mia_jax
  from mia_jax import parallel
  mesh = parallel.make_mesh(jax.local_devices())
  state = mia_jax.create_train_state(cfg, jax.random.key(0))
  batch = mia_jax.fake_batch(cfg, jax.random.key(1))
  step = parallel.shard_map_step(mia_jax.make_train_step(cfg, 'data'), mesh, state, donate=True)
  state, batch = parallel.place(state, batch, mesh)
  for _ in range(3):
    state, m = step(state, batch)
  jax.block_until_ready(m)
  t0 = time.time()
  for _ in range(steps):
    state, m = step(state, batch)
  jax.block_until_ready(m)
  return (time.time() - t0) / steps


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--config', default='cpu', help='a variant of experiments/configs/mia.py')
  p.add_argument('--data',
                 default=None,
                 help='a data set written by experiments.generate '
                 '(its train/ folder); default: a fake set under --workdir')
  p.add_argument('--episodes', type=int, default=250, help='episodes of the fake set')
  p.add_argument('--steps', type=int, default=150, help='train steps per variant')
  p.add_argument('--log_every', type=int, default=25)
  p.add_argument('--variants', default='fast,slow')
  p.add_argument('--workdir', default='runs/bench_train_loop')
  p.add_argument('--out', default=None, help='append the JSON lines to this file')
  a = p.parse_args(argv)

  from experiments.configs import mia
  from mia_jax import trainer
  from playhouse_mjx.datasets import fake, loader
  cfg = mia.get_config(a.config)
  cfg.train.update(steps=a.steps, log_every=a.log_every, ckpt_every=10**9, val_every=10**9)
  data = a.data
  if data is None:
    data = os.path.join(a.workdir, f'fake{a.episodes}')
    if not os.path.isdir(data):
      os.makedirs(a.workdir, exist_ok=True)
      t0 = time.time()
      fake.write_fake_dataset(data,
                              episodes=a.episodes,
                              shard_size=25,
                              batch_size=50,
                              episode_steps=600)
      print(f'wrote {a.episodes} fake episodes in {time.time() - t0:.0f} s', file=sys.stderr)
  alone = step_alone(cfg, 20)
  lines = []
  for name in a.variants.split(','):
    v = VARIANTS[name]
    c = cfg.copy_and_resolve_references()
    c.train.prefetch = v['prefetch']
    work = os.path.join(a.workdir, f'run_{name}')
    shutil.rmtree(work, ignore_errors=True)
    make = lambda start, c=c, v=v: loader.Loader(data,
                                                 batch_size=c.train.batch_size,
                                                 seq_len=c.train.unroll,
                                                 seed=0,
                                                 start_step=start,
                                                 cache_mb=v['cache_mb'])
    t0 = time.time()
    trainer.train(c, work, make, progress=False)
    wall = time.time() - t0
    rows = [json.loads(r) for r in open(os.path.join(work, 'metrics.jsonl'))]
    steady = [r for r in rows[1:] if 'steps_per_s' in r]
    s_per_step = sum(1.0 / r['steps_per_s'] for r in steady) / max(len(steady), 1)
    obs = c.train.batch_size * c.train.unroll
    res = {
        'bench': 'train_loop',
        'config': a.config,
        'variant': name,
        'prefetch': v['prefetch'],
        'cache_mb': v['cache_mb'],
        'data': data,
        'steps': a.steps,
        'loop_s_per_step': s_per_step,
        'step_alone_s': alone,
        'loop_over_step': s_per_step / alone,
        'observations_per_s': obs / s_per_step,
        'wall_s': wall,
        'device': jax.devices()[0].device_kind,
        'jax': jax.__version__,
    }
    lines.append(res)
    print(json.dumps(res), flush=True)
  if a.out:
    with open(a.out, 'a') as f:
      for r in lines:
        f.write(json.dumps(r) + '\n')


if __name__ == '__main__':
  main()
