"""`scripts/gpu.sh all` is rehearsed on the CPU before a GPU call ever runs it: MIA_GPU_DRY=1 runs
every phase (both backends' env-steps/s, the train step's MFU line, the playroom recipe on the
expert stream for 3 steps, its lift probe on 2 episodes, the publish) at tiny sizes, in a scratch
directory that holds links to the repo's code, so its runs/ is the test's own."""
import json
import os
import subprocess
import sys
import tarfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow  # six CPU compiles (two env backends, a train step, the stream, the rollouts)
def test_gpu_all_runs_every_phase_on_the_cpu(tmp_path):
  work, out = tmp_path / 'work', tmp_path / 'out'
  work.mkdir()
  out.mkdir()
  for d in ('scripts', 'benchmarks', 'experiments', 'mia_jax', 'playhouse_mjx'):
    os.symlink(os.path.join(ROOT, d), work / d)
  env = dict(os.environ,
             MIA_GPU_DRY='1',
             OUT=str(out),
             JAX_PLATFORMS='cpu',
             PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ['PATH'])
  r = subprocess.run(['bash', 'scripts/gpu.sh', 'all', '3000'],
                     cwd=work,
                     env=env,
                     capture_output=True,
                     text=True,
                     timeout=3300)
  phases = (out / 'phases.txt').read_text()
  assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:], phases)
  for name in ('env', 'env_mjx', 'train_mfu', 'train', 'eval', 'publish'):
    assert f'] {name} rc=0' in phases, (name, phases)
  assert 'all done' in phases
  lines = [json.loads(x) for x in (out / 'bench.jsonl').read_text().splitlines()]
  physics = {x['physics'] for x in lines if x.get('measure') == 'env_steps_per_s'}
  assert physics == {'kinematic', 'mjx'}, lines
  assert any(x.get('measure') == 'frames_per_s' for x in lines), lines  # the kinematic render
  assert any(x.get('bench') == 'train_step' for x in lines), lines
  with tarfile.open(out / 'gpu_all.tgz') as t:
    names = t.getnames()
  assert 'publish/gpu_all/README.md' in names and 'all_agent/config.json' in names, names
  assert len(os.listdir(out)) <= 8  # what comes back through $OUT
