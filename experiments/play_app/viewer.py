"""The third-person view, rendered where it cannot slow the 15 Hz game loop.

On a CPU a third-person frame costs several game steps (240x320: ~15 ms in the tiny house, ~25 ms
in the default one, 2-core CPU; 0.2-1 s before the renderer's speed-up) and XLA shares one
intra-op thread pool per process, so a view rendering in a thread of the server competes with the
step's work (measured with the old renderer: ticks overlapping a view took a median 34 ms against
13 ms). `ViewProcess` renders in a child process at a lower OS priority (nice `NICE`): the kernel
gives the game loop's threads the CPU first and the view takes what is left. The child builds the
same env, compiles `render_human` at the server's size once (while the server compiles its tick)
and answers JPEG bytes for host-copied states (~30 KB each way per frame; the child holds ~430 MB).
`jpeg` is the one JPEG encoder of the app.
"""
from __future__ import annotations

import io
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection

import numpy as np

from experiments.play_app import envs

NICE = 10  # the view yields to the game loop (nice 0) and takes the leftover CPU
log = logging.getLogger('play')


def jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
  from PIL import Image  # pylint: disable=g-import-not-at-top
  buf = io.BytesIO()
  Image.fromarray(np.asarray(rgb, np.uint8)).save(buf, format='JPEG', quality=quality)
  return buf.getvalue()


def _child(fd: int, spec: dict) -> None:
  """The child's loop: (host state) -> (True, jpeg bytes, render s) or (False, error text, 0)."""
  signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the server's; the child ends on EOF
  conn = Connection(fd)
  try:
    os.nice(int(spec['nice']))
  except OSError:
    pass
  try:
    env, cfg, is_fake = envs.make_env(spec['env'], spec['episode_steps'])
    render = envs.third_person_fn(env, cfg, is_fake, tuple(spec['size']))
  except Exception as e:  # pylint: disable=broad-except
    try:
      conn.send((False, f'{type(e).__name__}: {e}', 0.0))
    except OSError:
      pass
    return
  while True:
    try:
      state = conn.recv()
    except (EOFError, OSError):
      return
    if state is None:
      return
    t0 = time.perf_counter()
    try:
      reply = (True, jpeg(np.asarray(render(state)),
                          int(spec['quality'])), time.perf_counter() - t0)
    except Exception as e:  # pylint: disable=broad-except
      reply = (False, f'{type(e).__name__}: {e}', 0.0)
    try:
      conn.send(reply)
    except OSError:  # the server has gone
      return


class ViewProcess:
  """A child process rendering third-person JPEGs (see module doc). Thread-safe, blocking calls:
  call `render_jpeg` from a worker thread, never from the event loop. The child is a fresh
  `python -m experiments.play_app.viewer` (not multiprocessing's spawn, which re-imports the
  caller's main module) talking pickles over a socket pair; it ends when the socket closes."""

  def __init__(self, env_name: str, episode_steps, size, quality: int = 85, nice: int = NICE):
    ours, theirs = socket.socketpair()
    spec = {
        'env': env_name,
        'episode_steps': episode_steps,
        'size': list(size),
        'quality': quality,
        'nice': nice
    }
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(x for x in (root, env.get('PYTHONPATH', '')) if x)
    self.proc = subprocess.Popen([
        sys.executable, '-m', 'experiments.play_app.viewer',
        str(theirs.fileno()),
        json.dumps(spec)
    ],
                                 pass_fds=(theirs.fileno(),),
                                 env=env,
                                 stdin=subprocess.DEVNULL)
    theirs.close()
    self.conn = Connection(ours.detach())
    self.lock = threading.Lock()
    self.pending = 0  # replies not read yet (the warm-up frame)
    self.render_s = 0.0  # the child's own time for the last frame (the rest is waiting)

  def _send(self, state) -> None:
    import jax  # pylint: disable=g-import-not-at-top
    self.conn.send(jax.device_get(state))
    self.pending += 1

  def _recv(self) -> bytes:
    try:
      ok, out, dt = self.conn.recv()
    except EOFError as e:
      raise RuntimeError(f'the third-person view process exited (code {self.proc.poll()})') from e
    self.pending -= 1
    if not ok:
      raise RuntimeError(f'third-person view process: {out}')
    self.render_s = dt
    return out

  def warmup(self, state) -> None:
    """Start the child's compile on `state` without waiting for it."""
    with self.lock:
      self._send(state)

  def render_jpeg(self, state) -> bytes:
    with self.lock:
      while self.pending:
        self._recv()
      self._send(state)
      return self._recv()

  def close(self) -> None:
    with self.lock:
      try:
        self.conn.send(None)
      except (OSError, ValueError):
        pass
      self.conn.close()
    try:
      self.proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
      self.proc.terminate()
      self.proc.wait(timeout=5)


if __name__ == '__main__':
  _child(int(sys.argv[1]), json.loads(sys.argv[2]))
