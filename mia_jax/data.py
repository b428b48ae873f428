"""The training batch layout and fake batches for tests and benchmarks.

Per device, B windows x K high-level steps (each step = one observation + 8 movement actions):
  obs.rgb u8[B,K,72,96,3], obs.text i32[B,K,32],
  action.{move i32[B,K,8,2], look i32[B,K,8,2], rotate i32[B,K,8,3], push_pull/grab/move_noop
  i32[B,K,8], text i32[B,K,25], text_noop i32[B,K]},
  is_first bool[B,K] (reset the memory before this step), mask bool[B,K] (False = padding).
The flat agent uses the same batch: each frame is fed on its 8 low-level steps (see model.py).
"""
from __future__ import annotations

import queue
import threading
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from playhouse_mjx import specs

M = specs.MACRO


def data_spec(config: ml_collections.ConfigDict,
              batch_size: int | None = None,
              unroll: int | None = None) -> dict:
  """{name: jax.ShapeDtypeStruct} tree of one batch (defaults: config.train sizes)."""
  b = batch_size or config.train.batch_size
  k = unroll or config.train.unroll
  s = lambda shape, dt: jax.ShapeDtypeStruct((b, k) + tuple(shape), dt)
  return {
      'obs': {
          'rgb': s((specs.IMG_H, specs.IMG_W, 3), jnp.uint8),
          'text': s((specs.SETTER_TEXT_LEN,), jnp.int32)
      },
      'action': {
          'move': s((M, 2), jnp.int32),
          'look': s((M, 2), jnp.int32),
          'rotate': s((M, 3), jnp.int32),
          'push_pull': s((M,), jnp.int32),
          'grab': s((M,), jnp.int32),
          'move_noop': s((M,), jnp.int32),
          'text': s((specs.SOLVER_TEXT_LEN,), jnp.int32),
          'text_noop': s((), jnp.int32)
      },
      'is_first': s((), jnp.bool_),
      'mask': s((), jnp.bool_),
  }


def example_batch(config: ml_collections.ConfigDict, batch_size: int = 1, unroll: int = 1) -> dict:
  """All-zeros batch of the right shapes (for init)."""
  return jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), data_spec(config, batch_size, unroll))


def _tokens(key, shape, max_len, vocab=specs.VOCAB_SIZE):
  """Random utterances: 1..max_len tokens in [1, vocab), then pads."""
  k1, k2 = jax.random.split(key)
  n = jax.random.randint(k1, shape[:-1] + (1,), 1, max_len + 1)
  tok = jax.random.randint(k2, shape, 1, vocab)
  return jnp.where(jnp.arange(shape[-1]) < n, tok, 0).astype(jnp.int32)


def fake_batch(config: ml_collections.ConfigDict,
               key: jax.Array,
               batch_size: int | None = None,
               unroll: int | None = None,
               pad_tail: int = 0):
  """A random but valid batch (same key -> same batch). The first step of each window starts
  an episode; the last `pad_tail` steps of every window are padding (mask False)."""
  spec = data_spec(config, batch_size, unroll)
  b, k = spec['is_first'].shape
  ks = iter(jax.random.split(key, 16))
  r = lambda shp, n: jax.random.randint(next(ks), shp, 0, n).astype(jnp.int32)
  a = spec['action']
  action = {
      'move': r(a['move'].shape, specs.MOVE_BINS),
      'look': r(a['look'].shape, specs.LOOK_BINS),
      'rotate': r(a['rotate'].shape, specs.TERNARY_BINS),
      'push_pull': r(a['push_pull'].shape, specs.TERNARY_BINS),
      'grab': r(a['grab'].shape, 2),
      'move_noop': r(a['move_noop'].shape, 2),
      'text': _tokens(next(ks), a['text'].shape, specs.SOLVER_TEXT_LEN),
      'text_noop': r(a['text_noop'].shape, 2),
  }
  obs = {
      'rgb': jax.random.randint(next(ks), spec['obs']['rgb'].shape, 0, 256).astype(jnp.uint8),
      'text': _tokens(next(ks), spec['obs']['text'].shape, 12)
  }
  is_first = jnp.zeros((b, k), bool).at[:, 0].set(True)
  mask = jnp.broadcast_to(jnp.arange(k) < k - pad_tail, (b, k))
  return {'obs': obs, 'action': action, 'is_first': is_first, 'mask': mask}


def fake_batches(config: ml_collections.ConfigDict,
                 seed: int = 0,
                 batch_size: int | None = None) -> Callable[[int], Iterator[dict]]:
  """`make_batches(start_step)` for the trainer: batch i is fake_batch(fold_in(seed, i)), so
  the data order is a pure function of the step (resume-exact). Yields numpy trees."""

  def make(start_step: int):
    base = jax.random.key(seed)
    step = start_step
    while True:
      yield jax.tree.map(np.asarray, fake_batch(config, jax.random.fold_in(base, step), batch_size))
      step += 1

  return make


class Prefetch:
  """`it` read `depth` batches ahead in a background thread, so that reading and decoding the
  next batches overlaps the current train step (on a 2-core CPU the disk loader's episode misses
  otherwise add ~30 % to a `cpu`-config step). The batches and their order are those of `it`:
  a loader whose batch i is a function of i resumes exactly as without it. An exception in the
  thread (`StopIteration` included) is raised by the `next` that would have returned that batch.
  `close()` stops the thread (it may still finish the batch it is reading)."""

  _END = object()

  def __init__(self, it: Iterator[dict], depth: int = 2):
    if depth < 1:
      raise ValueError(f'prefetch depth must be >= 1, got {depth}')
    self._q = queue.Queue(maxsize=depth)
    self._stop = threading.Event()
    self._thread = threading.Thread(target=self._fill, args=(it,), daemon=True, name='prefetch')
    self._thread.start()

  def _fill(self, it):
    while not self._stop.is_set():
      try:
        item = (next(it), None)
      except BaseException as e:  # pylint: disable=broad-except  (re-raised by __next__)
        item = (self._END, e)
      while not self._stop.is_set():
        try:
          self._q.put(item, timeout=0.1)
          break
        except queue.Full:  # check _stop, then try again
          continue
      if item[0] is self._END:
        return

  def __iter__(self):
    return self

  def __next__(self) -> dict:
    batch, err = self._q.get()
    if batch is self._END:
      self._q.put((batch, err))  # every later call raises the same
      raise err
    return batch

  def close(self):
    self._stop.set()
    self._thread.join(timeout=5.0)
