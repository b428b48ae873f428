"""Today's disk loader beside a Grain pipeline over the same ArrayRecord shards; one JSON line each.

  pip install grain        # not a dependency of the package; this script needs it
  python benchmarks/bench_loader_grain.py --data runs/tiny/data/train --batch 32 --seq-len 10
  python benchmarks/bench_loader_grain.py --fake-episodes 16      # writes a fake set first

`playhouse_mjx.datasets.loader` hand-writes what Grain provides (index sampling, sharding by
process, checkpointable iteration, read-ahead workers). Pipelines, each giving batches of the
loader's layout (`windows.empty_batch`; rows filled by `loader.fill_window`):
  loader         `loader.Loader` (its decoded-episode cache) read ahead by `mia_jax.data.Prefetch`
                 (depth `--prefetch`), as `experiments.train` runs it
  grain_threads  Grain: source -> this process's slice -> shuffle -> repeat -> parse + one random
                 window per record -> batch, read by `--threads` threads
  grain_procs    the same pipeline in `--workers` worker processes (`mp_prefetch`)
Grain samples episodes by epochs of a shuffle (the loader: independently per row) and parses the
record of every window (no cache), so its batches are other batches of the same layout. Each line:
`first_batch_s` (pipeline built, first batch out: opening, worker start, first reads),
`windows_per_s` over the next `--batches` batches, and for Grain whether a restored iterator state
gives the same next batch (`resume_exact`).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

PIPELINES = ('loader', 'grain_threads', 'grain_procs')


def _emit(**kw):
  print(json.dumps(dict(kw, cpus=os.cpu_count())), flush=True)


def _shards(path: str) -> list[str]:
  """The set's ArrayRecord shard files in record order."""
  from playhouse_mjx.datasets import writer
  with open(os.path.join(path, writer.PROGRESS)) as f:
    n = len(json.load(f)['shards'])
  return [os.path.join(path, writer.shard_name(j, n)) for j in range(n)]


def _stack_rows(rows):
  import jax
  return jax.tree.map(lambda *x: np.stack(x), *rows)


class Window:
  """Grain random map: one serialized episode -> one random window (a batch row, leading axis
  dropped). The parser is made in the process that maps (it does not pickle)."""

  def __init__(self, version: str, seq_len: int):
    self.version, self.seq_len, self._parse = version, seq_len, None

  def __getstate__(self):
    return {'version': self.version, 'seq_len': self.seq_len}

  def __setstate__(self, s):
    self.__init__(s['version'], s['seq_len'])

  def __call__(self, record: bytes, rng: np.random.Generator) -> dict:
    import jax
    from playhouse_mjx.datasets import features, loader, windows
    if self._parse is None:
      self._parse = features.parser(self.version).parse_example
    ep = loader.compact_episode(self._parse(record))
    row = windows.empty_batch(1, self.seq_len)
    loader.fill_window(row, 0, ep, *loader.draw_window(rng, ep['length']))
    return jax.tree.map(lambda x: x[0], row)


def grain_dataset(path: str, batch_size: int, seq_len: int, seed: int, process_index: int,
                  process_count: int):
  """The Grain MapDataset of batches over the ArrayRecord shards of the set at `path`."""
  import grain
  from playhouse_mjx.datasets import writer
  src = grain.sources.ArrayRecordDataSource(_shards(path))
  ds = grain.MapDataset.source(src)[process_index::process_count]
  ds = ds.shuffle(seed=seed).repeat(None)
  ds = ds.random_map(Window(writer.dataset_version(path), seq_len), seed=seed)
  return ds.batch(batch_size // process_count, batch_fn=_stack_rows)


def _grain_iter(a, pipeline: str):
  import grain
  ds = grain_dataset(a.data, a.batch, a.seq_len, a.seed, 0, 1)
  if pipeline == 'grain_threads':
    return iter(
        ds.to_iter_dataset(grain.ReadOptions(num_threads=a.threads,
                                             prefetch_buffer_size=a.prefetch)))
  return iter(
      ds.to_iter_dataset(grain.ReadOptions(num_threads=1, prefetch_buffer_size=1)).mp_prefetch(
          grain.MultiprocessingOptions(num_workers=a.workers, per_worker_buffer_size=a.prefetch)))


def _same(x, y) -> bool:
  import jax
  return all(jax.tree.leaves(jax.tree.map(np.array_equal, x, y)))


def run(a, pipeline: str) -> dict:
  t = time.time()
  if pipeline == 'loader':
    from mia_jax.data import Prefetch
    from playhouse_mjx.datasets import loader
    it = loader.Loader(a.data, batch_size=a.batch, seq_len=a.seq_len, seed=a.seed)
    it = Prefetch(it, depth=a.prefetch) if a.prefetch else it
  else:
    it = _grain_iter(a, pipeline)
  next(it)
  first_s = time.time() - t
  t = time.time()
  for _ in range(a.batches):
    next(it)
  wall = time.time() - t
  out = dict(pipeline=pipeline,
             first_batch_s=first_s,
             windows_per_s=a.batches * a.batch / wall,
             wall_s=wall)
  if pipeline != 'loader':
    state = it.get_state()
    want = next(it)
    it.set_state(state)
    out['resume_exact'] = _same(want, next(it))
  if hasattr(it, 'close'):
    it.close()
  return out


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
  p.add_argument('--data', default=None, help='a finished data set (default: a fake one)')
  p.add_argument('--fake-episodes', type=int, default=16, help='episodes of the fake set')
  p.add_argument('--episode-steps', type=int, default=600, help='steps of a fake episode')
  p.add_argument('--pipelines', default=','.join(PIPELINES), help=f'from {",".join(PIPELINES)}')
  p.add_argument('--batch', type=int, default=32)
  p.add_argument('--seq-len', type=int, default=10)
  p.add_argument('--batches', type=int, default=20, help='timed batches after the first')
  p.add_argument('--prefetch', type=int, default=2, help='batches (loader) / elements read ahead')
  p.add_argument('--threads', type=int, default=2, help='grain_threads: reading threads')
  p.add_argument('--workers', type=int, default=2, help='grain_procs: worker processes')
  p.add_argument('--seed', type=int, default=0)
  a = p.parse_args(argv)
  names = [n for n in a.pipelines.split(',') if n]
  bad = [n for n in names if n not in PIPELINES]
  if bad:
    p.error(f'--pipelines: unknown {bad}; choose from {PIPELINES}')
  if any(n.startswith('grain') for n in names):
    try:
      import grain  # noqa: F401
    except ImportError:
      p.error('the grain pipelines need Grain: pip install grain')
  if a.data is None:
    from playhouse_mjx.datasets import fake
    a.data = os.path.join(tempfile.mkdtemp(prefix='bench_grain_'), 'data')
    fake.write_fake_dataset(a.data,
                            episodes=a.fake_episodes,
                            shard_size=8,
                            batch_size=4,
                            episode_steps=a.episode_steps,
                            file_formats=('array_record',))
  from playhouse_mjx.datasets import writer
  episodes = sum(1 for _ in writer.episode_table(a.data))
  for n in names:
    _emit(bench='loader_grain',
          data=a.data,
          episodes=episodes,
          batch=a.batch,
          seq_len=a.seq_len,
          batches=a.batches,
          prefetch=a.prefetch,
          threads=a.threads if n == 'grain_threads' else None,
          workers=a.workers if n == 'grain_procs' else None,
          **run(a, n))
  return 0


if __name__ == '__main__':
  sys.exit(main())
