"""Orbax checkpoints of the train state plus the data position (exact resume).

What is saved at step s: the whole TrainState (params, optimizer state, step counter, the
carried memory state if any) and a JSON `meta` dict with at least {'step': s}; the trainer
restarts its data iterator with `make_batches(s)`, so data order continues identically.
With several processes every process saves and restores (each its shards); Orbax coordinates.
"""
from __future__ import annotations

import os

import jax
import orbax.checkpoint as ocp


class NoIntactCheckpoint(RuntimeError):
  """Checkpoints exist but none restores (`Checkpointer.restore_intact`)."""


class Checkpointer:
  """CheckpointManager with every-N saving, keep-k retention and async saves where available."""

  def __init__(self, directory: str, every: int, keep: int, use_async: bool = True):
    if every < 1 or keep < 1:
      raise ValueError(f'train.ckpt_every={every} and train.keep={keep} must both be >= 1')
    self.every = int(every)
    from mia_jax import parallel
    parallel.barrier('checkpointer')  # Orbax's first cross-process collective is next
    opts = ocp.CheckpointManagerOptions(max_to_keep=int(keep),
                                        save_interval_steps=1,
                                        enable_async_checkpointing=bool(use_async),
                                        create=True)
    self.manager = ocp.CheckpointManager(os.path.abspath(directory), options=opts)

  def latest_step(self):
    return self.manager.latest_step()

  def all_steps(self):
    return list(self.manager.all_steps())

  def maybe_save(self, step: int, state, meta: dict, force: bool = False) -> bool:
    """Save at multiples of `every` (or when `force`). Returns whether it saved."""
    if not force and step % self.every:
      return False
    if step in self.manager.all_steps():
      return False
    self.manager.save(step,
                      args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                              meta=ocp.args.JsonSave(dict(meta, step=int(step)))))
    return True

  def restore(self, template, step: int | None = None):
    """-> (state, meta) at `step` (default latest). `template`: a state with the target
    shapes/shardings (e.g. a freshly created one)."""
    step = self.latest_step() if step is None else step
    if step is None:
      raise FileNotFoundError('no checkpoint to restore')
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
    out = self.manager.restore(step,
                               args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                       meta=ocp.args.JsonRestore()))
    return out['state'], dict(out['meta'])

  def restore_intact(self, template, log=print):
    """-> (state, meta) of the newest checkpoint that restores. A step that fails (a file cut
    short by a full disk or a copy, a missing shard) is reported in one line through `log` and
    moved aside to `<directory>.damaged/<step>` (kept, not deleted); the next newest is tried.
    Raises NoIntactCheckpoint (naming each step tried) when none restores."""
    tried = []
    for step in sorted(self.all_steps(), reverse=True):
      try:
        return self.restore(template, step)
      except Exception as e:  # pylint: disable=broad-except  (any failure: try the next one)
        reason = ' '.join(f'{type(e).__name__}: {e}'.split()).split(' See full')[0][:160]
        aside = self._move_aside(step)
        tried.append(f'step {step} ({reason})')
        log(f'checkpoint step {step} in {self.manager.directory} does not restore ({reason}); '
            f'moved to {aside}, trying the one before')
    raise NoIntactCheckpoint(
        f'no checkpoint in {self.manager.directory} restores; tried ' + '; '.join(tried) +
        '. Start afresh with --overwrite, or move the workdir away (the damaged steps are in '
        f'{self.manager.directory}.damaged)')

  def _move_aside(self, step: int) -> str:
    import shutil  # pylint: disable=g-import-not-at-top
    src = os.path.join(str(self.manager.directory), str(step))
    if not os.path.exists(src):  # another process of the run moved it first
      self.manager.reload()
      return str(self.manager.directory) + '.damaged'
    dst_dir = str(self.manager.directory) + '.damaged'
    os.makedirs(dst_dir, exist_ok=True)
    dst = os.path.join(dst_dir, str(step))
    n = 1
    while os.path.exists(dst):
      dst, n = os.path.join(dst_dir, f'{step}.{n}'), n + 1
    shutil.move(src, dst)
    self.manager.reload()
    return dst

  def wait(self):
    self.manager.wait_until_finished()

  def close(self):
    self.manager.wait_until_finished()
    self.manager.close()
