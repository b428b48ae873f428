"""One process of the multi-process equivalence test (tests/test_multiprocess.py).

  python tests/mp_train_driver.py WORKDIR STEPS [STOP_AT] [--coordinator ... --num_processes N
  --process_id I]

Trains the `tiny` agent on synthetic global batches (batch i = mia_jax.fake_batch of key
fold_in(7, i), whatever the process count; each process feeds its rows) and, on process 0,
writes WORKDIR/params.npz (the final parameters, flattened in tree order).
"""
import argparse
import faulthandler
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402


def config(steps: int):
  from experiments.configs import mia
  c = mia.get_config('tiny')
  c.train.update(batch_size=8,
                 unroll=2,
                 steps=steps,
                 warmup=1,
                 lr=3e-3,
                 log_every=1,
                 ckpt_every=2,
                 keep=3)
  return c


def main():
  p = argparse.ArgumentParser()
  p.add_argument('workdir')
  p.add_argument('steps', type=int)
  p.add_argument('stop_at', type=int, nargs='?')
  p.add_argument('--coordinator')
  p.add_argument('--num_processes', type=int)
  p.add_argument('--process_id', type=int)
  a = p.parse_args()
  # A launch that outlives its time limit is killed: the test sets MIA_MP_DUMP_AFTER a little
  # below it, so a hang prints every thread's stack (where it is) before the kill.
  if 'MIA_MP_DUMP_AFTER' in os.environ:
    faulthandler.dump_traceback_later(float(os.environ['MIA_MP_DUMP_AFTER']))
  from experiments import common
  common.initialize(a.coordinator, a.num_processes, a.process_id)  # before importing mia_jax
  from mia_jax import parallel
  # Only process 0 writes JAX's persistent cache, so a resumed pair met process 0 loading its
  # step in seconds and process 1 compiling it for a minute; in one CI run such a pair hung (each
  # waiting in a step for the other). Two-process launches compile alike, without the cache.
  cache = os.environ.get('MIA_TEST_JAX_CACHE') if a.num_processes is None else None
  if cache:
    jax.config.update('jax_compilation_cache_dir', os.path.abspath(cache))
    jax.config.update('jax_persistent_cache_min_compile_time_secs', 1.0)
  import mia_jax
  from mia_jax import trainer
  assert jax.device_count() == 4, jax.devices()
  c = config(a.steps)
  # The global batches are made here, before training: the trainer's prefetch thread then only
  # hands numpy rows over (as the disk loader does) and runs no JAX op beside the step.
  made = mia_jax.fake_batches(c, seed=7)(0)
  rows = [parallel.local_rows(next(made)) for _ in range(a.steps)]

  def make(start):
    yield from rows[start:]

  state, summary = trainer.train(c, a.workdir, make, stop_at=a.stop_at, progress=False)
  leaves = [
      np.asarray(jax.device_get(x), np.float32).ravel() for x in jax.tree.leaves(state.params)
  ]
  if parallel.is_main():
    np.savez(os.path.join(a.workdir, 'params.npz'), flat=np.concatenate(leaves))
  print('SUMMARY',
        jax.process_index(),
        summary['start_step'],
        summary['end_step'],
        summary['processes'],
        flush=True)


if __name__ == '__main__':
  main()
