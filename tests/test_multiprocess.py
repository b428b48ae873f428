"""Multi-process JAX on the CPU: 2 processes x 2 fake devices give what 1 process x 4 gives.

Training (tests/mp_train_driver.py): the `tiny` agent, 4 steps on the same synthetic global
batches, ends with the same parameters and logs the same losses in 1 x 4 and in 2 x 2 stopped at
step 2 (checkpoint) and resumed by a new pair of processes. Probe evaluation: the episodes split
over 2 processes score exactly what one process scores. Each process is a subprocess with its
own JAX runtime, joined on 127.0.0.1 at a free port, killed at its time limit.
"""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from experiments import launch_local

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DRIVER = os.path.join(ROOT, 'tests', 'mp_train_driver.py')
TIMEOUT = 600  # s per launch; cold compiles on a loaded 2-core machine take minutes
DUMP_AFTER = str(TIMEOUT - 60)  # the drivers print every thread's stack then (MIA_MP_DUMP_AFTER)


def _env(devices: int) -> dict:
  env = launch_local.process_env(os.environ, devices)
  env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
  env['MIA_MP_DUMP_AFTER'] = DUMP_AFTER
  return env


def _one_process(argv: list[str], devices: int = 4) -> str:
  out = subprocess.run([sys.executable] + argv,
                       env=_env(devices),
                       capture_output=True,
                       text=True,
                       timeout=TIMEOUT,
                       cwd=ROOT)
  assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
  return out.stdout


def _two_processes(argv: list[str], capfd) -> str:
  env = dict(os.environ,
             PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''),
             MIA_MP_DUMP_AFTER=DUMP_AFTER)
  old = dict(os.environ)
  os.environ.update(env)
  try:
    rc = launch_local.launch([sys.executable] + argv, 2, cpu_devices=2, timeout=TIMEOUT)
  finally:
    os.environ.clear()
    os.environ.update(old)
  text = capfd.readouterr().out
  assert rc == 0, text[-6000:]
  return text


def _losses(workdir) -> dict:
  rows = [json.loads(l) for l in open(os.path.join(workdir, 'metrics.jsonl'))]
  return {r['step']: r['loss/total'] for r in rows}


def _params(workdir) -> np.ndarray:
  return np.load(os.path.join(workdir, 'params.npz'))['flat'].astype(np.float64)


def test_free_port_and_launcher_flags():
  p = launch_local.free_port()
  assert 1024 <= p < 65536
  env = launch_local.process_env({'XLA_FLAGS': '--xla_force_host_platform_device_count=8 --foo'}, 2)
  assert env['XLA_FLAGS'].split() == [
      '--foo', '--xla_force_host_platform_device_count=2', '--xla_cpu_multi_thread_eigen=false'
  ]
  assert env['JAX_PLATFORMS'] == 'cpu'
  kept = launch_local.process_env({'XLA_FLAGS': '--xla_cpu_multi_thread_eigen=true'}, 2)
  assert '--xla_cpu_multi_thread_eigen=false' not in kept['XLA_FLAGS'], kept  # the user's choice
  with pytest.raises(SystemExit):
    launch_local.main(['--num_processes', '2'])  # no command


def test_bad_process_flags_say_what_to_fix():
  from experiments import common
  for args, why in (((None, 2, 0), '--coordinator missing'), (('localhost', 2, 0), 'HOST:PORT'),
                    (('127.0.0.1:1', 2, 2), r'--process_id=2 must be in \[0')):
    with pytest.raises(ValueError, match=why):
      common.initialize(*args)


@pytest.mark.slow  # 3 launches of the tiny agent (cold compiles: minutes; cached: ~1 min)
def test_two_processes_train_like_one(tmp_path, capfd):
  """Steps 1-2 of the 2 x 2 run are an uninterrupted two-process run, steps 3-4 a resumed one:
  matching the 1 x 4 run at every step checks both (a separate uninterrupted 2 x 2 run to step 4
  was a fourth launch that checked nothing more)."""
  one, resumed = (str(tmp_path / n) for n in ('one', 'resumed'))
  _one_process([DRIVER, one, '4'])
  _two_processes([DRIVER, resumed, '4', '2'], capfd)  # stops (and checkpoints) at step 2
  assert sorted(_losses(resumed)) == [1, 2]
  text = _two_processes([DRIVER, resumed, '4'], capfd)  # a new pair of processes resumes
  assert 'SUMMARY 0 2 4 2' in text and 'SUMMARY 1 2 4 2' in text, text[-3000:]
  ref, l_ref = _params(one), _losses(one)
  assert sorted(l_ref) == [1, 2, 3, 4]
  # 4 Adam steps at lr 3e-3 move a parameter by up to ~1.2e-2; runs on other batches differ by
  # that much. Seen: max 5.6e-4 (float32 sums in another order, amplified by Adam's early steps),
  # relative norm 1e-5, losses equal to 1e-7.
  p, l = _params(resumed), _losses(resumed)
  assert sorted(l) == [1, 2, 3, 4], l
  for s in l_ref:
    assert abs(l[s] - l_ref[s]) <= 1e-4 * abs(l_ref[s]), (s, l[s], l_ref[s])
  assert np.abs(p - ref).max() < 2e-3, np.abs(p - ref).max()
  assert np.linalg.norm(p - ref) < 1e-4 * np.linalg.norm(ref)
  # The losses move: equal numbers are not an artefact of a run that did nothing.
  assert l_ref[4] < 0.95 * l_ref[1], l_ref


EVAL = textwrap.dedent('''
  import faulthandler, json, os, sys
  faulthandler.dump_traceback_later(float(os.environ['MIA_MP_DUMP_AFTER']))  # before a kill
  from experiments import common
  args = sys.argv[1:]
  if args:
    common.initialize(args[1], int(args[3]), int(args[5]))
  import jax
  from playhouse_mjx import config as config_lib, evaluate as ev
  cfg = config_lib.tiny_config()
  res = ev.evaluate(ev.expert_policy(), ('go',), 5, jax.random.key(3), 2, cfg, progress=False,
                    outcomes=True)
  print('RESULT', jax.process_index(), json.dumps({p: r['won'] for p, r in res.items()}))
  print('PHASES', jax.process_index(), json.dumps({p: r['phases'] for p, r in res.items()}))
''')


@pytest.mark.slow  # a rollout compile per process (minutes on a loaded 2-core machine)
def test_two_processes_evaluate_like_one(tmp_path, capfd):
  script = tmp_path / 'eval_driver.py'
  script.write_text(EVAL)
  one = _one_process([str(script)], devices=1)
  two = _two_processes([str(script)], capfd)
  res = lambda text, i, tag='RESULT': next(
      l.split(f'{tag} {i} ', 1)[1]
      for l in text.splitlines()
      if l.startswith((f'{tag} {i} ', f'[p{i}] {tag} {i} ')))
  ref = json.loads(res(one, 0))
  assert all(len(w) == 5 for w in ref.values()), ref  # 3 batches of 2: process 0 runs 2, 1 runs 1
  assert json.loads(res(two, 0)) == ref and json.loads(res(two, 1)) == ref
  # the phases are gathered like the outcomes (`_gather_values`): the same means on every process
  ph = lambda text, i: json.loads(res(text, i, 'PHASES'))
  assert set(ph(one, 0)['go']) == {'min_dist', 'end_within_reach'}
  assert ph(two, 0) == ph(one, 0) == ph(two, 1)
