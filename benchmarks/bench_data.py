"""Benchmarks of the demonstration data paths; prints one JSON line per measurement.

  python benchmarks/bench_data.py stream --env default --batch 256 --seq-len 10 --calls 3
      hours of play (15 env steps/s) generated per wall-clock hour by the in-jit stream
  python benchmarks/bench_data.py write --env tiny --episodes 4 --batch 4
      hours of play per wall-clock hour written to disk (rollout + serialise + ArrayRecord)
  python benchmarks/bench_data.py loader [--data DIR] --batch 32 --seq-len 10 --batches 20
      windows/s of the disk loader (a fake dataset is written first when --data is omitted)

Compile time is reported separately (`compile_s`) and excluded from the rates.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import jax

HZ = 15.0


def _device() -> dict:
  d = jax.devices()[0]
  return {
      'backend': jax.default_backend(),
      'device': getattr(d, 'device_kind', str(d)),
      'n_devices': jax.device_count()
  }


def _emit(**kw):
  print(json.dumps(dict(kw, **_device())), flush=True)


def bench_stream(a):
  from playhouse_mjx.datasets import generate, stream
  cfg = generate.make_config(a.env, episode_steps=a.episode_steps)
  cfg.render_every_step = False  # the stream renders once per macro step itself
  env, expert = generate.make_env_expert(a.env, cfg)
  st = stream.Stream(env, expert, batch_size=a.batch, seq_len=a.seq_len, offsets=not a.no_offsets)
  t = time.time()
  ss = st.init(jax.random.PRNGKey(a.seed))
  b, ss = st.next(ss)
  jax.block_until_ready((b, ss))
  compile_s = time.time() - t
  t = time.time()
  for _ in range(a.calls):
    b, ss = st.next(ss)
  jax.block_until_ready((b, ss))
  wall = time.time() - t
  steps = a.calls * a.batch * a.seq_len * 8
  _emit(bench='stream',
        env=a.env,
        offsets=not a.no_offsets,
        batch=a.batch,
        seq_len=a.seq_len,
        calls=a.calls,
        env_steps=steps,
        wall_s=wall,
        compile_s=compile_s,
        env_steps_per_s=steps / wall,
        play_hours_per_hour=steps / HZ / wall,
        windows_per_s=a.calls * a.batch / wall,
        episode_steps=int(cfg.episode_steps))


def bench_write(a):
  from playhouse_mjx.datasets import generate, rollout, writer
  cfg = generate.make_config(a.env, episode_steps=a.episode_steps)
  env, expert = generate.make_env_expert(a.env, cfg)
  ro = rollout.Rollout(env, expert, batch_size=a.batch, chunk=min(a.chunk, cfg.episode_steps))
  t = time.time()
  ro.run(jax.random.split(jax.random.PRNGKey(99), a.batch))  # compile (not written)
  compile_s = time.time() - t
  n_gen = [0]

  def gen(ids):
    n_gen[0] += len(ids)
    return rollout.rollout_episodes(ro, a.seed, ids, env_name=a.env)

  out = a.out or tempfile.mkdtemp(prefix='bench_write_')
  t = time.time()
  table = writer.write_dataset(out,
                               gen,
                               num_episodes=a.episodes,
                               shard_size=a.shard_size,
                               batch_size=a.batch,
                               args={
                                   'seed': a.seed,
                                   'env': a.env
                               })
  wall = time.time() - t
  gen_hours = n_gen[0] * cfg.episode_steps / HZ / 3600
  _emit(bench='write',
        env=a.env,
        batch=a.batch,
        episodes=table['episodes'],
        dropped=table['dropped_episodes'],
        rolled_out=n_gen[0],
        hours_kept=table['hours'],
        wall_s=wall,
        compile_s=compile_s,
        kept_play_hours_per_hour=table['hours'] * 3600 / wall,
        rolled_play_hours_per_hour=gen_hours * 3600 / wall,
        mb_per_hour=table['mb_per_hour'],
        bytes=table['bytes'],
        out=out,
        episode_steps=int(cfg.episode_steps))


def bench_loader(a):
  from playhouse_mjx.datasets import fake, loader
  data = a.data
  if data is None:
    data = os.path.join(tempfile.mkdtemp(prefix='bench_loader_'), 'data')
    fake.write_fake_dataset(data,
                            episodes=a.episodes,
                            shard_size=8,
                            batch_size=4,
                            episode_steps=a.episode_steps or 600)
  ld = loader.Loader(data,
                     batch_size=a.batch,
                     seq_len=a.seq_len,
                     seed=a.seed,
                     pool_size=a.pool_size,
                     pool_batches=a.pool_batches)
  t = time.time()
  next(ld)
  first_s = time.time() - t
  t = time.time()
  for _ in range(a.batches):
    next(ld)
  wall = time.time() - t
  _emit(bench='loader',
        data=data,
        episodes=len(ld.source),
        batch=a.batch,
        seq_len=a.seq_len,
        batches=a.batches,
        pool_size=a.pool_size,
        pool_batches=a.pool_batches,
        wall_s=wall,
        first_batch_s=first_s,
        windows_per_s=a.batches * a.batch / wall,
        macro_steps_per_s=a.batches * a.batch * a.seq_len / wall)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
  p.add_argument('mode', choices=('stream', 'write', 'loader'))
  p.add_argument('--env', default='tiny', choices=('tiny', 'default', 'fake'))
  p.add_argument('--batch', type=int, default=8)
  p.add_argument('--seq-len', type=int, default=10)
  p.add_argument('--calls', type=int, default=3)
  p.add_argument('--episodes', type=int, default=4)
  p.add_argument('--shard-size', type=int, default=4)
  p.add_argument('--chunk', type=int, default=150)
  p.add_argument('--episode-steps', type=int, default=None)
  p.add_argument('--batches', type=int, default=20)
  p.add_argument('--pool-size', type=int, default=None)
  p.add_argument('--pool-batches', type=int, default=1)
  p.add_argument('--data', default=None)
  p.add_argument('--out', default=None)
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--no-offsets',
                 action='store_true',
                 help='stream: windows on the closed-loop frames (data.window_offsets=False)')
  a = p.parse_args(argv)
  {'stream': bench_stream, 'write': bench_write, 'loader': bench_loader}[a.mode](a)
  return 0


if __name__ == '__main__':
  sys.exit(main())
