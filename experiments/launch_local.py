"""Start N processes of one experiment command on this machine, as N hosts would run it.

  python -m experiments.launch_local --num_processes 2 --cpu_devices 2 -- \
    python -m experiments.train --config experiments/configs/mia.py:tiny --workdir runs/mp

Each process gets `--coordinator 127.0.0.1:PORT --num_processes N --process_id I` appended (PORT:
a free port of 127.0.0.1), its output lines prefixed with `[pI]` (and copied to
LOG_DIR/process_I.log with --log_dir). `--cpu_devices D` runs on the CPU with D fake devices per
process (XLA_FLAGS=--xla_force_host_platform_device_count=D --xla_cpu_multi_thread_eigen=false,
JAX_PLATFORMS=cpu: otherwise the devices of one process share XLA's CPU thread pool, a known
source of intermittent hangs). All processes are
killed when one fails or after --timeout seconds; the exit status is the first failure's (124 on
timeout). On real hosts run the command itself once per host instead (docs/multiprocess.md).
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time


def free_port(host: str = '127.0.0.1') -> int:
  """A TCP port free on `host` now (bound then released: another program could take it)."""
  with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
    s.bind((host, 0))
    return s.getsockname()[1]


EIGEN_FLAG = '--xla_cpu_multi_thread_eigen'


def process_env(base: dict, cpu_devices: int | None) -> dict:
  """Environment of one process: `base`, plus the fake CPU devices when asked for, each running
  its ops on its own thread (single-threaded Eigen) unless XLA_FLAGS already says otherwise."""
  env = dict(base)
  if cpu_devices:
    flags = [
        f for f in env.get('XLA_FLAGS', '').split()
        if not f.startswith('--xla_force_host_platform_device_count')
    ]
    flags.append(f'--xla_force_host_platform_device_count={cpu_devices}')
    if not any(f.startswith(EIGEN_FLAG) for f in flags):
      flags.append(f'{EIGEN_FLAG}=false')
    env['XLA_FLAGS'] = ' '.join(flags)
    env['JAX_PLATFORMS'] = 'cpu'
  return env


def _pump(proc, prefix: str, log):
  for line in iter(proc.stdout.readline, ''):
    sys.stdout.write(prefix + line)
    sys.stdout.flush()
    if log:
      log.write(line)
      log.flush()


def launch(cmd: list[str],
           num_processes: int,
           cpu_devices: int | None = None,
           timeout: float = 3600.0,
           log_dir: str | None = None,
           port: int | None = None) -> int:
  """Run `cmd` as processes 0..N-1 of one JAX run on 127.0.0.1; -> exit status (0 = all ok)."""
  port = port or free_port()
  env = process_env(os.environ, cpu_devices)
  if log_dir:
    os.makedirs(log_dir, exist_ok=True)
  procs, pumps, logs = [], [], []
  for i in range(num_processes):
    argv = cmd + [
        '--coordinator', f'127.0.0.1:{port}', '--num_processes',
        str(num_processes), '--process_id',
        str(i)
    ]
    log = open(os.path.join(log_dir, f'process_{i}.log'), 'w') if log_dir else None
    p = subprocess.Popen(argv,
                         env=env,
                         stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT,
                         text=True,
                         bufsize=1)
    t = threading.Thread(target=_pump, args=(p, f'[p{i}] ', log), daemon=True)
    t.start()
    procs.append(p), pumps.append(t), logs.append(log)
  deadline, rc = time.time() + timeout, 0
  try:
    while any(p.poll() is None for p in procs):
      failed = [p.returncode for p in procs if p.returncode not in (None, 0)]
      if failed:
        rc = failed[0]
        print(f'launch_local: a process exited with {rc}; stopping the others', file=sys.stderr)
        break
      if time.time() > deadline:
        rc = 124
        print(f'launch_local: still running after {timeout:.0f} s (--timeout); stopping all',
              file=sys.stderr)
        break
      time.sleep(0.2)
  finally:
    for p in procs:
      if p.poll() is None:
        p.kill()
    for p, t in zip(procs, pumps):
      p.wait()
      t.join(timeout=5)
    for log in logs:
      if log:
        log.close()
  return rc or next((p.returncode for p in procs if p.returncode), 0)


def _on_term(signum, frame):
  del frame
  raise SystemExit(128 + signum)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(
      description='Run one experiment command as N local JAX processes (127.0.0.1).',
      usage='python -m experiments.launch_local --num_processes N [options] -- COMMAND ...')
  p.add_argument('--num_processes', type=int, required=True)
  p.add_argument('--cpu_devices',
                 type=int,
                 default=None,
                 help='fake CPU devices per process (CPU only); default: the real devices')
  p.add_argument('--timeout', type=float, default=3600.0, help='seconds before all are killed')
  p.add_argument('--log_dir', default=None, help='also write LOG_DIR/process_I.log')
  p.add_argument('cmd', nargs=argparse.REMAINDER, help='-- then the command of one process')
  a = p.parse_args(argv)
  cmd = a.cmd[1:] if a.cmd[:1] == ['--'] else a.cmd
  if not cmd:
    p.error('no command given: put it after --, e.g. -- python -m experiments.train --workdir W')
  if a.num_processes < 1:
    p.error(f'--num_processes={a.num_processes} must be >= 1')
  if a.cpu_devices is not None and a.cpu_devices < 1:
    p.error(f'--cpu_devices={a.cpu_devices} must be >= 1')
  signal.signal(signal.SIGTERM, _on_term)  # a killed launcher kills its processes (finally)
  if cmd[0] == 'python':  # the interpreter running this launcher (its virtual environment)
    cmd = [sys.executable] + cmd[1:]
  return launch(cmd, a.num_processes, a.cpu_devices, a.timeout, a.log_dir)


if __name__ == '__main__':
  sys.exit(main())
