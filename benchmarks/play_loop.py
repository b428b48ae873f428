"""How fast the play server's game loop can step: is 15 Hz real time reachable on this machine?

Runs the session body (`Session.tick`: solver action, env step, recording, conversation) with no
sleeping, in setter mode with a grounded human instruction, and times the third-person view and
the JPEG encoding separately. Prints one JSON line per measurement.

  python benchmarks/play_loop.py --env tiny --steps 150
  python benchmarks/play_loop.py --env default --mode solver --steps 150
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time

import jax
import numpy as np


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--env', default='tiny', choices=('tiny', 'default', 'fake'))
  p.add_argument('--mode', default='setter', choices=('setter', 'solver'))
  p.add_argument('--steps', type=int, default=150)
  p.add_argument('--views', type=int, default=5, help='third-person frames to time')
  a = p.parse_args()
  from experiments.play_app import backend as backend_lib, recorder, server, session as session_lib
  dev = str(jax.devices()[0])
  solver = 'human' if a.mode == 'solver' else 'expert'
  t = time.time()
  b = backend_lib.Backend(a.env, solver)
  s = session_lib.Session(b, a.mode, recorder.SessionRecorder(tempfile.mkdtemp(), 'bench', {}), seed=0)
  times = s.start()
  print(json.dumps({'bench': 'play_compile', 'env': a.env, 'mode': a.mode, 'device': dev,
                    'total_s': round(time.time() - t, 2), **{k: round(v, 2) for k, v in times.items()}}), flush=True)
  s.join('setter' if a.mode == 'setter' else 'solver')
  if a.mode == 'setter':
    s.say('setter', 'lift the duck')
  else:
    s.set_controls({'move': [0, 1], 'look': [0.3, 0]})
  dts = []
  for _ in range(a.steps):
    t0 = time.perf_counter()
    rgb = s.tick()
    if rgb is not None:
      np.asarray(rgb)
    dts.append(time.perf_counter() - t0)
  dts = np.asarray(dts[5:]) * 1000
  print(json.dumps({'bench': 'play_tick', 'env': a.env, 'mode': a.mode, 'device': dev,
                    'steps': int(dts.size), 'ms_p50': round(float(np.median(dts)), 2),
                    'ms_p95': round(float(np.percentile(dts, 95)), 2),
                    'max_hz': round(1000.0 / float(np.mean(dts)), 1)}), flush=True)
  vt = []
  for _ in range(a.views):
    t0 = time.perf_counter()
    np.asarray(b.third_person(s.state))
    vt.append(time.perf_counter() - t0)
  rgb = np.asarray(s.state.obs['rgb'])
  t0 = time.perf_counter()
  for _ in range(50):
    server.jpeg(rgb, 90)
  print(json.dumps({'bench': 'play_views', 'env': a.env, 'device': dev,
                    'third_person_ms': round(1000 * float(np.median(vt)), 1),
                    'third_person_shape': list(np.asarray(b.third_person(s.state)).shape),
                    'jpeg_first_person_ms': round((time.perf_counter() - t0) * 1000 / 50, 3)}), flush=True)


if __name__ == '__main__':
  main()
