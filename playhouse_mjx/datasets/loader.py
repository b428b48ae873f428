"""Training batches of random windows from a dataset on disk (TFDS ArrayRecord data source).

Each batch row is a window of K macro steps of one episode: a start offset o in 0..7 (the paper's
augmentation; `offsets=False`: o = 0, frames on the steps t % 8 == 0 as in closed loop) and a first
macro step k0 are drawn; macro step k covers env steps
[o + 8 (k0 + k), o + 8 (k0 + k) + 8). Steps past the episode's end (or a partial last macro step)
are padding with mask False; `is_first` is True on the episode's first macro step (k0 + k == 0).

`path_or_source` may be a list of data set paths, read as one set (records in list order); each
set is parsed by its own version's features (a 1.0.0 set, from before the RLDS reward, discount
and language_instruction fields, reads the same: only observations and actions are used).
Batch i is a pure function of (seed, process index, i), so `state()` / `restore()` (or
`start_step`) resume exactly. Each process reads only its own episodes (index % process_count ==
process_index) and yields `batch_size // process_count` rows; `split_for_devices` /
`to_global` hand them to pmap or a sharded jit. Episodes are decoded once into compact numpy
arrays (records are parsed straight from their bytes; frames stay zlib-compressed until used) and
kept in an LRU cache of `cache_mb` megabytes (a set that fits is read from disk once; a 64-episode
cache over 250 episodes made a `cpu`-config batch ~60 ms of reads and parses); with `pool_size` set,
windows of `pool_batches` consecutive batches come from one random pool of episodes, which keeps
the cache hot for long episodes.
"""
from __future__ import annotations

import collections
from typing import Sequence

import jax
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.datasets import features as feat
from playhouse_mjx.datasets import windows
from playhouse_mjx.datasets import writer

M = specs.MACRO


def compact_episode(ep: dict) -> dict:
  """One parsed (not decoded) episode -> the loader's compact arrays (frames stay zlib bytes)."""
  st = ep['steps']
  return {
      'rgb': list(st['observation']['rgb']),
      'text': np.asarray(st['observation']['text'], np.int32),
      'action': {
          k: np.asarray(st['action'][k], np.int32) for k in specs.ACTION_SPEC
      },
      'length': int(st['is_first'].shape[0])
  }


def _stack_episode(ep: dict) -> dict:
  """One decoded episode (steps as a TFDS PythonDataSource) -> compact numpy arrays."""
  steps = ep['steps']
  rows = [steps[t] for t in range(len(steps))]
  act = {k: np.stack([r['action'][k] for r in rows]).astype(np.int32) for k in specs.ACTION_SPEC}
  return {
      'rgb': [r['observation']['rgb'] for r in rows],  # zlib bytes per step
      'text': np.stack([r['observation']['text'] for r in rows]).astype(np.int32),
      'action': act,
      'length': len(rows)
  }


class ParsedSource:
  """The finished set at `path` as a sequence of parsed episodes (raw records, the parser of the
  set's own version)."""

  def __init__(self, path: str):
    self.version = writer.dataset_version(path)
    self.raw = writer.open_dataset(path, raw=True)
    self._parse = feat.parser(self.version).parse_example

  def __len__(self) -> int:
    return len(self.raw)

  def __getitem__(self, i: int) -> dict:
    return self._parse(self.raw[i])


class ConcatSource:
  """Several data sources as one: record i is record i - start[j] of the j-th source."""

  def __init__(self, sources):
    self.sources = list(sources)
    self.starts = np.cumsum([0] + [len(s) for s in self.sources])

  def __len__(self) -> int:
    return int(self.starts[-1])

  def __getitem__(self, i: int):
    if not 0 <= i < len(self):
      raise IndexError(f'record {i} of {len(self)}')
    j = int(np.searchsorted(self.starts, i, side='right')) - 1
    return self.sources[j][int(i - self.starts[j])]


def draw_window(rng: np.random.Generator, length: int, offsets: bool = True) -> tuple[int, int]:
  """A random window's (offset o, first macro step k0) in an episode of `length` env steps
  (`offsets=False`: o = 0)."""
  o = int(rng.integers(min(M - 1, max(length - M, 0)) + 1)) if offsets else 0
  n_full = max((length - o) // M, 1)
  return o, int(rng.integers(n_full))


def fill_window(batch: dict, r: int, ep: dict, o: int, k0: int) -> None:
  """Row r of `batch` (windows.empty_batch layout) <- the window (o, k0) of the compact episode
  `ep` (`compact_episode`): K macro steps, padding past the episode's end left as it is."""
  K = batch['mask'].shape[1]
  act = batch['action']
  L = ep['length']
  n = min(K, max((L - o) // M - k0, 0))  # full macro steps left in the episode
  if n == 0:
    return
  t0 = o + M * k0
  sl = slice(t0, t0 + M * n)
  for k in windows.MOVEMENT_KEYS:
    a = ep['action'][k][sl]
    act[k][r, :n] = a.reshape((n, M) + a.shape[1:])
  txt, noop = windows.macro_text(ep['action']['text'][sl].reshape(n, M, -1),
                                 ep['action']['text_noop'][sl].reshape(n, M))
  act['text'][r, :n], act['text_noop'][r, :n] = txt, noop
  firsts = t0 + M * np.arange(n)
  batch['obs']['text'][r, :n] = ep['text'][firsts]
  for k, t in enumerate(firsts):
    batch['obs']['rgb'][r, k] = feat.decode_rgb(ep['rgb'][t])
  batch['mask'][r, :n] = True
  batch['is_first'][r, 0] = k0 == 0


def _nbytes(ep: dict) -> int:
  """Memory held by one cached episode (compressed frames and action / text arrays)."""
  return (sum(len(f) for f in ep['rgb']) + ep['text'].nbytes +
          sum(a.nbytes for a in ep['action'].values()))


class Loader:
  """Iterator of training batches (see module doc); `next(loader)` -> batch dict of numpy."""

  def __init__(self,
               path_or_source,
               *,
               batch_size: int,
               seq_len: int,
               seed: int = 0,
               episodes: Sequence[int] | None = None,
               start_step: int = 0,
               process_index: int | None = None,
               process_count: int | None = None,
               cache_mb: float = 4096.0,
               pool_size: int | None = None,
               pool_batches: int = 1,
               offsets: bool = True):
    self.pi = jax.process_index() if process_index is None else int(process_index)
    self.pc = jax.process_count() if process_count is None else int(process_count)
    if not 0 <= self.pi < self.pc:
      raise ValueError(f'process_index {self.pi} must be in [0, process_count={self.pc})')
    if batch_size < 1 or batch_size % self.pc:
      raise ValueError(f'batch_size ({batch_size}) must be a positive multiple of process_count '
                       f'({self.pc}); it is the global batch, split over processes')
    if seq_len < 1:
      raise ValueError(f'seq_len (K) must be >= 1, got {seq_len}')
    if pool_batches < 1 or (pool_size is not None and pool_size < 1):
      raise ValueError(f'pool_size ({pool_size}) and pool_batches ({pool_batches}) must be >= 1')
    if isinstance(path_or_source, str):  # raw records + our parser: fastest path
      self.source, self._parsed = ParsedSource(path_or_source), True
    elif isinstance(path_or_source, (list, tuple)):  # several sets read as one (e.g. + DAgger)
      self.source = ConcatSource([ParsedSource(p) for p in path_or_source])
      self._parsed = True
    else:  # a data source opened with features.skip_rgb_decoders()
      self.source, self._parsed = path_or_source, False
    all_eps = np.arange(len(self.source)) if episodes is None else np.asarray(episodes, np.int64)
    if all_eps.size and (all_eps.min() < 0 or all_eps.max() >= len(self.source)):
      raise ValueError(f'episode indices must be in [0, {len(self.source)})')
    self.episodes = all_eps[self.pi::self.pc]
    if self.episodes.size == 0:
      raise ValueError(f'process {self.pi}/{self.pc} has no episodes (dataset/subset has '
                       f'{all_eps.size}); use fewer processes or more data')
    self.batch_size, self.local_batch, self.seq_len = batch_size, batch_size // self.pc, seq_len
    self.seed, self.step = int(seed), int(start_step)
    self.pool_size, self.pool_batches = pool_size, pool_batches
    self.offsets = bool(offsets)
    self._cache: collections.OrderedDict = collections.OrderedDict()
    if cache_mb <= 0:
      raise ValueError(f'cache_mb must be > 0, got {cache_mb}')
    self._cache_bytes, self._cache_limit = 0, float(cache_mb) * 2**20

  # --- iterator state -------------------------------------------------------------------------
  def state(self) -> dict:
    return {'step': self.step, 'seed': self.seed}

  def restore(self, s: dict) -> None:
    if int(s['seed']) != self.seed:
      raise ValueError(f"loader state has seed {s['seed']}, this loader {self.seed}")
    self.step = int(s['step'])

  def __iter__(self):
    return self

  def __next__(self) -> dict:
    b = self.get_batch(self.step)
    self.step += 1
    return b

  # --- sampling -------------------------------------------------------------------------------
  def _episode(self, idx: int) -> dict:
    if idx in self._cache:
      self._cache.move_to_end(idx)
      return self._cache[idx]
    rec = self.source[int(idx)]
    ep = compact_episode(rec) if self._parsed else _stack_episode(rec)
    ep['nbytes'] = _nbytes(ep)
    self._cache[idx] = ep
    self._cache_bytes += ep['nbytes']
    while self._cache_bytes > self._cache_limit and len(self._cache) > 1:  # the newest stays
      self._cache_bytes -= self._cache.popitem(last=False)[1]['nbytes']
    return ep

  def windows_of(self, i: int) -> list[tuple[int, int, int]]:
    """The (episode index, offset o, first macro step k0) of each row of batch i."""
    cand = self.episodes
    if self.pool_size is not None and self.pool_size < cand.size:
      prng = np.random.default_rng([self.seed, self.pi, 1, i // self.pool_batches])
      cand = np.sort(prng.choice(cand, self.pool_size, replace=False))
    rng = np.random.default_rng([self.seed, self.pi, 0, i])
    out = []
    for _ in range(self.local_batch):
      e = int(cand[rng.integers(cand.size)])
      out.append((e, *draw_window(rng, self._length(e), self.offsets)))
    return out

  def _length(self, e: int) -> int:
    if e in self._cache:
      return self._cache[e]['length']
    return self._episode(e)['length']

  def get_batch(self, i: int) -> dict:
    """Batch number i (pure function of seed, process index and i)."""
    batch = windows.empty_batch(self.local_batch, self.seq_len)
    for r, (e, o, k0) in enumerate(self.windows_of(i)):
      fill_window(batch, r, self._episode(e), o, k0)
    return batch


def split_for_devices(batch: dict, n_devices: int | None = None) -> dict:
  """[B, ...] -> [n_devices, B / n_devices, ...] (for jax.pmap over the local devices)."""
  n = jax.local_device_count() if n_devices is None else n_devices

  def f(x):
    if x.shape[0] % n:
      raise ValueError(f'local batch {x.shape[0]} is not divisible by {n} devices')
    return x.reshape((n, x.shape[0] // n) + x.shape[1:])

  return jax.tree.map(f, batch)


def to_global(batch: dict, sharding: jax.sharding.Sharding) -> dict:
  """This process's rows -> global jax.Arrays laid out by `sharding` (batch axis sharded)."""
  return jax.tree.map(lambda x: jax.make_array_from_process_local_data(sharding, x), batch)


def make_batches(path_or_source, *, batch_size: int, seq_len: int, seed: int = 0, **kw):
  """`make(start_step)` -> iterator of batches from disk (the `mia_jax.trainer` data interface).

  Batch i is the same whatever `start_step` the iterator was made with: resume is exact.
  """

  def make(start_step: int = 0):
    return Loader(path_or_source,
                  batch_size=batch_size,
                  seq_len=seq_len,
                  seed=seed,
                  start_step=start_step,
                  **kw)

  return make
