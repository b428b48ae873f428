"""The training loop: jitted shard_map step over local devices, logging, validation, checkpoints,
automatic resume and a clean stop on non-finite losses.

`make_batches(start_step)` must return an iterator of GLOBAL numpy batches (see mia_jax.data)
whose first item is the batch of step `start_step`; resume calls it with the restored step.
In a multi-process run (`experiments.common.initialize`) each process's iterator yields only that
process's rows of the global batch (`parallel.local_rows`); every process runs this loop, the
mesh spans all their devices, checkpoints are written by all, logs by process 0 only.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterator, Sequence

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import tqdm
from jax.sharding import PartitionSpec as P

from mia_jax import data as data_lib
from mia_jax import parallel
from mia_jax.checkpoint import Checkpointer
from mia_jax.train_step import TrainState, create_train_state, make_eval_step, make_train_step
from playhouse_mjx import specs


class NonFiniteLoss(RuntimeError):
  """A loss or gradient was not finite (the step was skipped; the last checkpoint is good)."""


class DataExhausted(RuntimeError):
  """`make_batches`' iterator ended before the last step."""


_COMPILED = {}  # (config json, device ids, kind) -> jitted fn: a resumed run in the same process
# (tests, notebooks) reuses the compiled step instead of tracing it again.


def _cached(config, mesh, kind, build):
  key = (config.to_json_best_effort(), tuple(d.id for d in mesh.devices.flat), kind)
  if key not in _COMPILED:
    _COMPILED[key] = build()
  return _COMPILED[key]


def _scalars(tree):
  return {k: float(v) for k, v in jax.device_get(tree).items()}


class _NoLog:
  """Stands for the TensorBoard writer and metrics.jsonl on processes other than 0."""

  def add_scalar(self, *a):
    del a

  def write(self, *a):
    del a

  def flush(self):
    pass

  def close(self):
    pass


def _agreed(flag: bool) -> bool:
  """Process 0's `flag` on every process (a stop decision all must take at the same step)."""
  if jax.process_count() == 1:
    return flag
  from jax.experimental import multihost_utils
  parallel.barrier('agree')
  return bool(multihost_utils.broadcast_one_to_all(np.bool_(flag)))


class _StopSignal:
  """SIGTERM sets `received` (the loop then checkpoints and stops) instead of killing the process
  mid-save; only in the main thread, where Python delivers signals. `restore()` puts the previous
  handler back."""

  def __init__(self):
    self.received, self._installed, self._old = False, False, None
    if threading.current_thread() is threading.main_thread():
      self._old = signal.signal(signal.SIGTERM, self._on)
      self._installed = True

  def _on(self, signum, frame):
    del signum, frame
    self.received = True

  def restore(self):
    if self._installed:
      signal.signal(signal.SIGTERM, signal.SIG_DFL if self._old is None else self._old)
      self._installed = False


def _validate(eval_fn, params, make_val_batches, n, mesh):
  acc, count = {}, 0
  for i, batch in enumerate(make_val_batches(0)):
    if i >= n:
      break
    m = _scalars(eval_fn(params, parallel.put_batch(batch, mesh)))
    for k, v in m.items():
      acc[k] = acc.get(k, 0.0) + v
    count += 1
  return {f'val/{k}': v / max(count, 1) for k, v in acc.items()}


def _compiled_steps(config, mesh, state, with_eval: bool):
  """(train step, eval step or None), jitted over `mesh` and cached per config and devices."""
  step_fn = parallel.synced_first_call(
      _cached(
          config, mesh, 'train', lambda: parallel.shard_map_step(
              make_train_step(config, 'data'), mesh, state, donate=True)), 'train_step')
  if not with_eval:
    return step_fn, None
  eval_fn = parallel.synced_first_call(
      _cached(
          config, mesh, 'eval', lambda: jax.jit(
              jax.shard_map(make_eval_step(config, 'data'),
                            mesh=mesh,
                            in_specs=(P(), P('data')),
                            out_specs=P(),
                            check_vma=False))), 'eval_step')
  return step_fn, eval_fn


class _Meter:
  """The log row of one interval: each metric's mean over its steps (summed on the device, so
  the loop never waits for a step), step and frame rates, and the cumulative wall time and
  frames over resumed runs."""

  def __init__(self, start: int, wall_before: float, frames_per_step: int):
    self.wall_before, self.frames_per_step = wall_before, frames_per_step
    self.wall0 = self.t0 = time.time()
    self.s0, self.acc, self.n = start, None, 0

  def add(self, metrics):
    self.acc = metrics if self.acc is None else jax.tree.map(jnp.add, self.acc, metrics)
    self.n += 1

  def wall_s(self) -> float:
    return self.wall_before + time.time() - self.wall0

  def row(self, done: int) -> dict:
    out = {k: v / self.n for k, v in _scalars(self.acc).items()}
    el = time.time() - self.t0
    out['steps_per_s'] = (done - self.s0) / max(el, 1e-9)
    out['frames_per_s'] = out['steps_per_s'] * self.frames_per_step
    out['wall_s'] = self.wall_s()
    out['frames'] = done * self.frames_per_step
    self.t0, self.s0, self.acc, self.n = time.time(), done, None, 0
    return out


class _FiniteCheck:
  """The `finite` flags of the steps since the last look, read only at log / checkpoint /
  validation / probe steps (reading one waits for its step)."""

  def __init__(self, ckpt, workdir: str):
    self.ckpt, self.workdir, self.pending = ckpt, workdir, []

  def add(self, step: int, finite):
    self.pending.append((step, finite))

  def check(self):
    bad = [s for s, f in self.pending if float(f) < 0.5]
    self.pending = []
    if bad:
      self.ckpt.wait()
      raise NonFiniteLoss(
          f'non-finite loss or gradient at step {bad[0]}; stopping. The parameters were not '
          f'updated by that step; last good checkpoint: step {self.ckpt.latest_step()} in '
          f'{self.workdir}/ckpt (lower train.lr, check the data, or enable train.clip)')


def _due(t, done: int, end: int, has_val: bool, has_probe: bool) -> tuple[bool, bool, bool, bool]:
  """Which periodic actions step `done` takes: (log, checkpoint, validate, probe); the last step
  takes them all."""
  last = done == end
  return (done % t.log_every == 0 or last, done % t.ckpt_every == 0 or last, has_val and
          (done % t.val_every == 0 or last), has_probe and t.probe_every > 0 and
          (done % t.probe_every == 0 or last))


def _next_batch(batches, step: int, start: int, end: int, ckpt, workdir: str):
  try:
    return next(batches)
  except StopIteration:
    raise DataExhausted(
        f'make_batches({start}) ran out after {step - start} batches, before step '
        f'{end}; last checkpoint: step {ckpt.latest_step()} in {workdir}/ckpt') from None


def _initial_state(config, mesh, ckpt) -> tuple[TrainState, int, float]:
  """(state on the mesh, its step, wall seconds spent so far): the latest checkpoint's, restored
  straight into the mesh layout (every process), else a fresh one from `train.seed`."""
  state = parallel.put_state(create_train_state(config, jax.random.key(config.train.seed)), mesh)
  if ckpt.latest_step() is None:
    return state, 0, 0.0
  state, meta = ckpt.restore_intact(state, log=lambda m: print(m, file=sys.stderr))
  return state, int(meta['step']), float(meta.get('wall_s', 0.0))


def _write_row(writer, log, bar, done: int, row: dict):
  """One row to TensorBoard and metrics.jsonl (flushed: a crash loses no logged row)."""
  for k, v in row.items():
    writer.add_scalar(k, v, done)
  log.write(json.dumps({'step': done, **row}) + '\n')
  log.flush()
  bar.set_postfix(loss=f"{row.get('loss/total', math.nan):.3f}")


def _stop_reason(t, done: int, wall_s: float, time_limit_s: float | None, stop_signal) -> str:
  """Why training stops after step `done` ('' = it goes on): out of wall time or SIGTERM. Several
  processes agree through a collective: without a time limit only at log steps."""
  out_of_time = time_limit_s is not None and wall_s > time_limit_s
  ask = time_limit_s is not None or jax.process_count() == 1 or done % t.log_every == 0
  if not (ask and _agreed(out_of_time or stop_signal.received)):
    return ''
  return f'time limit ({time_limit_s:.0f} s) at step {done}' if out_of_time else (
      f'SIGTERM at step {done}')


@dataclasses.dataclass
class _Loop:
  """What the periodic actions of the training loop write to and call."""
  mesh: Any
  meter: _Meter
  finite: _FiniteCheck
  ckpt: Checkpointer
  writer: Any
  log: Any
  bar: Any
  eval_fn: Callable | None
  make_val_batches: Callable | None
  probe_fn: Callable | None


def _periodic(t, done: int, end: int, state: TrainState, last: dict, loop: _Loop) -> dict:
  """After step `done`, what is due (`_due`): log, validate, probe, checkpoint. -> the latest
  metrics row."""
  is_log, is_ckpt, is_val, is_probe = _due(t, done, end, loop.eval_fn is not None, loop.probe_fn
                                           is not None)
  if is_log or is_ckpt or is_val or is_probe:
    loop.finite.check()
  if is_log:
    last = loop.meter.row(done)
  if is_val:
    last.update(
        _validate(loop.eval_fn, state.params, loop.make_val_batches, t.val_batches, loop.mesh))
  if is_probe:
    last.update(loop.probe_fn(state.params))
  if is_log or is_val or is_probe:
    _write_row(loop.writer, loop.log, loop.bar, done, last)
  if is_ckpt:
    loop.ckpt.maybe_save(done,
                         state, {
                             'data_step': done,
                             'wall_s': loop.meter.wall_s()
                         },
                         force=done == end)
  return last


def train(config: ml_collections.ConfigDict,
          workdir: str,
          make_batches: Callable[[int], Iterator[dict]],
          make_val_batches: Callable[[int], Iterator[dict]] | None = None,
          devices: Sequence[jax.Device] | None = None,
          stop_at: int | None = None,
          progress: bool = True,
          time_limit_s: float | None = None,
          probe_fn: Callable[[Any], dict] | None = None) -> tuple[TrainState, dict]:
  """Train to config.train.steps (or stop early at `stop_at`, saving a checkpoint there).

  `time_limit_s` stops (checkpoint, clean exit) at the first step after that many seconds of wall
  time, so a chained run fits a fixed-length device call without losing work. SIGTERM (what
  schedulers send before preempting, and `kill`'s default) does the same at the next step.

  `probe_fn(params) -> {name: float}` (closed-loop probe success, see experiments.train) runs every
  `train.probe_every` steps and at the end, on every process alike; its values join that step's
  row of metrics.jsonl and TensorBoard.

  Resumes from the latest checkpoint in `workdir/ckpt` if there is one. Logs to
  `workdir/metrics.jsonl` and TensorBoard `workdir/tb`. Returns (state, summary dict). Raises
  NonFiniteLoss (after keeping the last good checkpoint) when a loss/gradient is not finite, and
  DataExhausted when `make_batches` ends early. Whatever ends the loop (Ctrl-C too), the log files
  and the checkpointer are closed first, and the exception carries the summary (`e.summary`, with
  'stopped' saying why and 'last_checkpoint').
  """
  from tensorboardX import SummaryWriter
  t = config.train
  os.makedirs(workdir, exist_ok=True)
  mesh = parallel.make_mesh(devices)
  n_dev = mesh.devices.size
  if t.batch_size % n_dev:
    raise ValueError(f'train.batch_size={t.batch_size} must be divisible by the {n_dev} devices')
  main = parallel.is_main()
  ckpt = Checkpointer(os.path.join(workdir, 'ckpt'), t.ckpt_every, t.keep, t.async_ckpt)
  state, start, wall_before = _initial_state(config, mesh, ckpt)
  step_fn, eval_fn = _compiled_steps(config, mesh, state, make_val_batches is not None)
  end = t.steps if stop_at is None else min(stop_at, t.steps)
  summary = {'start_step': start, 'stopped': 'done'}
  meter = _Meter(start, wall_before, t.batch_size * t.unroll * specs.MACRO)
  finite = _FiniteCheck(ckpt, workdir)
  last, done = {}, start
  writer = log = bar = prefetch = None
  stop_signal = _StopSignal()
  # Everything opened here is closed in `finally`, however the loop ends (done, non-finite loss,
  # data exhausted, Ctrl-C): metrics.jsonl keeps whole rows and the checkpointer finishes the
  # saves it started, so the last checkpoint is restorable.
  try:
    writer = SummaryWriter(os.path.join(workdir, 'tb')) if main else _NoLog()
    log = open(os.path.join(workdir, 'metrics.jsonl'), 'a') if main else _NoLog()
    bar = tqdm.tqdm(total=end, initial=start, disable=not (progress and main), desc='train')
    loop = _Loop(mesh, meter, finite, ckpt, writer, log, bar, eval_fn, make_val_batches, probe_fn)
    batches = make_batches(start)
    if t.prefetch:
      batches = prefetch = data_lib.Prefetch(batches, int(t.prefetch))
    for step in range(start, end):
      if step >= end:
        break
      batch = parallel.put_batch(_next_batch(batches, step, start, end, ckpt, workdir), mesh)
      state, metrics = step_fn(state, batch)
      finite.add(step, metrics['finite'])
      meter.add(metrics)
      done = step + 1
      bar.update(1)
      if done < end:
        why = _stop_reason(t, done, meter.wall_s() - wall_before, time_limit_s, stop_signal)
        if why:
          end = done  # out of wall time or told to stop: log, validate and checkpoint, then stop
          summary['stopped'] = why
      last = _periodic(t, done, end, state, last, loop)
  except BaseException as e:
    # The summary travels with the exception (`e.summary`), with why the run stopped.
    summary.update(stopped=f'{type(e).__name__}: {e}', end_step=done)
    e.summary = summary
    raise
  finally:
    stop_signal.restore()
    for f in (bar, writer, log, prefetch):
      if f is not None:
        f.close()
    ckpt.close()
    summary['last_checkpoint'] = ckpt.latest_step()
  summary.update({
      'end_step': end,
      'metrics': last,
      'wall_s': meter.wall_s(),
      'devices': n_dev,
      'processes': jax.process_count()
  })
  return state, summary
