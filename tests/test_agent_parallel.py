"""1-device jit, shard_map and pmap train steps give the same parameters (4 fake CPU devices).

Runs in a subprocess: XLA_FLAGS must be set before jax initialises.
"""
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent('''
  import jax, numpy as np
  import mia_jax
  from mia_jax import parallel
  from experiments.configs import mia
  assert jax.device_count() == 4, jax.devices()
  c = mia.get_config('tiny')
  # text_rows=1: with fewer rows each device keeps its own speaking rows, and where a fake batch
  # (half its steps speak) overflows the cap, layouts drop different rows (text_rows_dropped).
  c.train.update(batch_size=8, unroll=2, lr=3e-3, warmup=1, steps=10, text_rows=1.0)
  state = mia_jax.create_train_state(c, jax.random.key(0))
  batches = [mia_jax.fake_batch(c, jax.random.key(i)) for i in range(2)]

  single = jax.jit(mia_jax.make_train_step(c, axis_name=None))
  s1 = state
  for b in batches:
    s1, m1 = single(s1, b)

  mesh = parallel.make_mesh()
  sm = parallel.shard_map_step(mia_jax.make_train_step(c, 'data'), mesh, state)
  s2 = state
  for b in batches:
    s2, b2 = parallel.place(s2, b, mesh)
    s2, m2 = sm(s2, b2)

  pm = parallel.pmap_step(mia_jax.make_train_step(c, 'data'))
  s3 = parallel.replicate(state, 4)
  for b in batches:
    s3, m3 = pm(s3, parallel.split_batch(b, 4))
  s3 = parallel.unreplicate(s3)

  flat = lambda p: np.concatenate([np.asarray(x, np.float64).ravel() for x in jax.tree.leaves(p)])
  p0, p1, p2, p3 = (flat(s.params) for s in (state, s1, s2, s3))
  # Difference between the runs relative to the size of the update they made (float32
  # reduction order differs between the layouts, so bitwise equality is not expected).
  rel = lambda p: float(np.linalg.norm(p - p1) / np.linalg.norm(p1 - p0))
  worst = lambda p: float(np.abs(p - p1).max())
  print('RESULT', float(np.linalg.norm(p1 - p0)), rel(p2), rel(p3), worst(p2), worst(p3),
        float(m1['loss/total']), float(m2['loss/total']), float(m3['loss/total'][0]))
''')


@pytest.mark.slow  # three compiles on 4 fake devices: ~3 CPU-minutes
def test_single_shard_map_pmap_agree():
  env = dict(os.environ, XLA_FLAGS='--xla_force_host_platform_device_count=4', JAX_PLATFORMS='cpu')
  out = subprocess.run([sys.executable, '-c', SCRIPT],
                       env=env,
                       capture_output=True,
                       text=True,
                       timeout=900)
  assert out.returncode == 0, out.stderr[-4000:]
  line = [l for l in out.stdout.splitlines() if l.startswith('RESULT')][0].split()
  moved, rel2, rel3, worst2, worst3, l1, l2, l3 = map(float, line[1:])
  assert moved > 1e-3, line  # the steps did update the parameters
  assert rel2 < 1e-3 and rel3 < 1e-3, line  # shard_map / pmap == single device
  assert worst2 < 1e-3 and worst3 < 1e-3, line
  assert abs(l1 - l2) < 1e-4 * abs(l1) and abs(l1 - l3) < 1e-4 * abs(l1), line
