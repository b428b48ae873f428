"""Can the play server keep 15 Hz real time on this machine, and where does a step's time go?

One process, same house, same start state and keys for both paths, timed in alternating blocks
of 10 ticks (CPU timings are noisy: read the before/after ratio, not the absolute numbers):
  before  the per-call path the server used to run: the solver's jitted act, `as_action` on the
          host, the jitted env step, the recorder and the conversation pulling ~25 arrays off the
          device one by one, the first-person JPEG; third-person view at the env's `human_view`,
          in a thread of the server (at most half that thread's time)
  after   `Session.tick` as served now: one fused jitted call (solver + step + step record), one
          device->host copy ('device' is where the step's compute is waited for), host
          bookkeeping, the JPEG; third-person view at the server's size, from its worker
`play_same_game` checks both paths recorded identical steps. `play_tick` gives ms per tick for
every phase, the no-sleep maximum rate, and the third-person view's cost per frame and per tick
at the rate the server would ask for it (<= `--third-person-hz`, duty-limited; a still scene is
not re-rendered at all). `--live S` then runs the real aiohttp server loop (15 Hz clock, one
websocket client in this process giving a lift instruction every 8 s) for S seconds and prints
the achieved frame rate, frame spacing, tick times and the page's status. One JSON line each.

  python benchmarks/play_loop.py --env tiny --steps 150 --live 30 --live-both
  python benchmarks/play_loop.py --env default --steps 150 --live 30
  python benchmarks/play_loop.py --env tiny --agent tiny --live 30      # random-weights agent
  python benchmarks/play_loop.py --env tiny --agent baseline --live 30  # the paper-sized one (57M)
"""
from __future__ import annotations

import argparse
import asyncio
import json
import tempfile
import time
import types

import jax
import numpy as np


def instructions(state, is_fake: bool) -> list[str]:
  """'lift the <colour> <thing>' for every object of the house (the expert then has work to do;
  a sentence naming nothing in the house leaves it standing still, which would time nothing)."""
  if is_fake:
    return ['lift the red duck']
  from experiments.play_app import grounding  # pylint: disable=g-import-not-at-top
  from playhouse_mjx.language import names  # pylint: disable=g-import-not-at-top
  f = grounding.scene_facts(state)
  return [
      f'lift the {names.COLOUR_NAMES[f["col"][o]]} {names.OBJECT_NAMES[f["cat"][o]]}'
      for o in np.flatnonzero(f['active'])
  ]


def _ms(d: dict, n: int) -> dict:
  return {k: round(v / n, 3) for k, v in d.items()}


def legacy_ticks(g, b, n: int, ph: dict) -> None:
  """`n` ticks of the old per-call body (solver act, as_action, step, record, conversation, done,
  JPEG) on the game `g` (state, key, rec, human_setter), adding ms per phase to `ph`."""
  from experiments.play_app import backend as backend_lib, server  # pylint: disable=g-import-not-at-top
  step = b.step_human_setter if g.human_setter else b.step

  def lap(name, t0):
    t1 = time.perf_counter()
    ph[name] = ph.get(name, 0.0) + 1000 * (t1 - t0)
    return t1

  for _ in range(n):
    t = time.perf_counter()
    state = g.state
    g.key, k = jax.random.split(g.key)
    t = lap('host_in', t)
    a = b.solver.act(state, k)
    jax.block_until_ready(a)
    t = lap('solver_act', t)
    a = backend_lib.as_action(a)
    t = lap('as_action', t)
    nxt = jax.block_until_ready(step(state, a))
    t = lap('env_step', t)
    g.rec.add_step(state, a, nxt)
    t = lap('record', t)
    _ = int(np.asarray(a['text_noop'])) == 0 and np.any(np.asarray(a['text']) != 0)
    _ = np.any(np.asarray(nxt.obs['text']) != 0), float(np.asarray(nxt.reward))
    g.state = nxt
    t = lap('conversation', t)
    if bool(nxt.done):
      raise SystemExit('episode ended during the benchmark: use fewer --steps')
    t = lap('done', t)
    server.jpeg(np.asarray(nxt.obs['rgb']), 90)
    lap('jpeg', t)


def fused_ticks(sess, n: int) -> None:
  """`n` x `Session.tick` plus its JPEG, as the server's worker thread runs them (phases land in
  `sess.phase_ms`)."""
  from experiments.play_app import server  # pylint: disable=g-import-not-at-top
  for _ in range(n):
    rgb = sess.tick()
    t0 = time.perf_counter()
    server.jpeg(rgb, 90)
    sess.phase('jpeg', t0)


def view_cost(render_jpeg, state, n: int) -> float:
  """Median ms of one third-person JPEG (already compiled)."""
  out = []
  for _ in range(n):
    t0 = time.perf_counter()
    render_jpeg(state)
    out.append(time.perf_counter() - t0)
  return 1000 * float(np.median(out))


def per_tick_view(ms: float, hz: float, tp_hz: float, duty: float) -> float:
  """ms of view rendering per game tick at the server's schedule (<= tp_hz, <= `duty` of its
  worker's time), for a scene that keeps changing (a still one is not re-rendered)."""
  rate = min(tp_hz, duty * 1000.0 / ms) if ms > 0 else tp_hz
  return ms * rate / hz


async def live(sess, seconds: float, hz: float, tp_hz: float, every: float) -> dict:
  """The real server loop with one websocket client; returns the achieved rates. In setter mode
  the client gives a new lift instruction every `every` seconds (cycling the house's objects)."""
  from aiohttp.test_utils import TestClient, TestServer  # pylint: disable=g-import-not-at-top
  from experiments.play_app import server  # pylint: disable=g-import-not-at-top
  app = server.make_app(sess, tempfile.mkdtemp(), hz, tp_hz)
  async with TestClient(TestServer(app)) as client:
    ws = await client.ws_connect(f"/ws?role=setter&token={app['play'].token}")
    n_fp = n_tp = 0
    t0, last, gaps, t_prev, said, texts = None, {}, [], None, 0, []
    while t0 is None or time.perf_counter() - t0 < seconds:
      if t0 is not None and sess.mode == 'setter' and time.perf_counter() - t0 >= said * every:
        await ws.send_str(json.dumps({'type': 'say', 'text': texts[said % len(texts)]}))
        said += 1
      msg = await ws.receive(timeout=600)
      if msg.type.name == 'BINARY':
        if t0 is not None and msg.data[0] == server.VIEW_SOLVER:
          now = time.perf_counter()
          if t_prev is not None:
            gaps.append(now - t_prev)
          n_fp, t_prev = n_fp + 1, now
        elif t0 is not None:
          n_tp += 1
      elif msg.type.name == 'TEXT':
        d = json.loads(msg.data)
        if d.get('type') == 'status' and d.get('ready') and d.get('compile_s'):
          if t0 is None:  # the server has (re)started its episode: name what is in it
            texts = instructions(sess.state, sess.backend.is_fake)
            t0 = time.perf_counter()
          last = d
      else:
        break
    dt = time.perf_counter() - t0
    await ws.close()
  ticks = 1000 * np.asarray(app['play'].tick_log or [0.0])
  gaps = 1000 * np.asarray(gaps or [0.0])
  return {
      'seconds': round(dt, 1),
      'frames_hz': round(n_fp / dt, 2),
      'third_person_hz': round(n_tp / dt, 2),
      'frame_gap_ms_p50': round(float(np.median(gaps)), 1),
      'frame_gap_ms_p95': round(float(np.percentile(gaps, 95)), 1),
      'frame_gap_ms_max': round(float(gaps.max()), 1),
      'instructions': said,
      'tick_ms_p50': round(float(np.median(ticks)), 1),
      'tick_ms_p95': round(float(np.percentile(ticks, 95)), 1),
      'tick_ms_max': round(float(ticks.max()), 1),
      'status': {
          k: last.get(k)
          for k in ('rate_hz', 'realtime', 'tick_ms', 'third_person_hz', 'third_person_ms')
      }
  }


def _parse_args():
  p = argparse.ArgumentParser()
  p.add_argument('--env', default='tiny', choices=('tiny', 'default', 'fake'))
  p.add_argument('--mode', default='setter', choices=('setter', 'solver'))
  p.add_argument('--agent',
                 default=None,
                 help="mia config variant with random weights ('tiny', "
                 "'baseline', ...) as the solver; default: the scripted expert")
  p.add_argument('--steps', type=int, default=150, help='ticks timed per path')
  p.add_argument('--views', type=int, default=5, help='third-person frames timed per size')
  p.add_argument('--third-person-size',
                 default=None,
                 help="the server's view size (HxW); default the env's human_view, as the server")
  p.add_argument('--third-person-hz', type=float, default=4.0)
  p.add_argument('--third-person-worker', default='auto', choices=('auto', 'process', 'thread'))
  p.add_argument('--hz', type=float, default=15.0)
  p.add_argument('--live',
                 type=float,
                 default=0.0,
                 help='seconds of the real server loop (0 = skip)')
  p.add_argument('--live-both',
                 action='store_true',
                 help='run the live loop twice: third-person view in a thread, then in its process')
  p.add_argument('--instruct-every',
                 type=float,
                 default=8.0,
                 help='seconds between live instructions')
  a = p.parse_args()
  if a.mode == 'solver' and a.agent:
    raise SystemExit('--agent is for --mode setter (in solver mode a human plays)')
  return a


def _emit(bench: str, tag: dict, **fields) -> None:
  print(json.dumps({'bench': bench, **tag, **fields}), flush=True)


def start_session(a, tag: dict):
  """The server's backend and session for the flags (a random-weights agent with --agent),
  started (compiled): -> (backend, session). Prints the compile times."""
  from experiments.play_app import backend as backend_lib, recorder, session as session_lib  # pylint: disable=g-import-not-at-top
  t = time.time()
  agent = None
  if a.agent:
    import mia_jax  # pylint: disable=g-import-not-at-top
    from experiments.configs import mia  # pylint: disable=g-import-not-at-top
    cfg = mia.get_config(a.agent)
    params = mia_jax.create_train_state(cfg, jax.random.PRNGKey(0)).params
    agent = backend_lib.AgentSolver.from_params(cfg, params)
    tag['agent_params_m'] = round(sum(x.size for x in jax.tree.leaves(params)) / 1e6, 2)
  solver = 'human' if a.mode == 'solver' else ('agent' if agent else 'expert')
  size = backend_lib.parse_size(a.third_person_size) if a.third_person_size else None
  b = backend_lib.Backend(a.env,
                          solver,
                          third_person_size=size,
                          agent=agent,
                          third_person_worker=a.third_person_worker)
  sess = session_lib.Session(b,
                             a.mode,
                             recorder.SessionRecorder(tempfile.mkdtemp(), 'bench', {}),
                             seed=0)
  times = sess.start()
  _emit('play_compile',
        tag,
        total_s=round(time.time() - t, 2),
        **{
            f'{k}_s': round(v, 2) for k, v in times.items()
        })
  sess.join('setter' if a.mode == 'setter' else 'solver')
  if a.mode == 'setter':
    sess.say('setter', instructions(sess.state, b.is_fake)[0])
  else:
    sess.set_controls({'move': [0, 1], 'look': [0.3, 0]})
  sess.tick()  # applies the instruction
  return b, sess


def time_both_paths(b, sess, n: int, tag: dict) -> dict:
  """Both paths play the same game from the same state and keys, in alternating blocks of 10
  ticks (the machine's load drifts; blocks keep it fair), the old one on its own copy:
  -> {path: [ms per phase, wall seconds]}. Prints whether they recorded identical steps."""
  from experiments.play_app import recorder  # pylint: disable=g-import-not-at-top
  s0, key0, ep0 = sess.state, sess.key, sess.episode
  old = None
  if b.solver is not None:  # the per-call path needs an automatic solver
    old = types.SimpleNamespace(state=s0,
                                key=key0,
                                human_setter=sess.human_setter,
                                rec=recorder.SessionRecorder(tempfile.mkdtemp(), 'old', {}))
    b.solver.reset(s0)
    legacy_ticks(old, b, 3, {})  # compile the per-call functions (not timed)
    old.state, old.key, old.rec.steps = s0, key0, []
    b.solver.reset(s0)
  sess.state, sess.key, sess.scarry = s0, key0, b.init_solver_carry(s0)
  sess.rec.steps, sess.phase_ms = [], {}
  results = {'before': [{}, 0.0], 'after': [{}, 0.0]} if old else {'after': [{}, 0.0]}
  for i in range(0, n, 10):
    k = min(10, n - i)
    if old:
      t0 = time.perf_counter()
      legacy_ticks(old, b, k, results['before'][0])
      results['before'][1] += time.perf_counter() - t0
    t0 = time.perf_counter()
    fused_ticks(sess, k)
    results['after'][1] += time.perf_counter() - t0
  results['after'][0] = dict(sess.phase_ms)
  if sess.episode != ep0:
    raise SystemExit('episode ended during the benchmark: use fewer --steps')
  if old:  # the same game: identical records
    same = len(old.rec.steps) == len(sess.rec.steps) == n and all(
        np.array_equal(x, y)
        for r0, r1 in zip(old.rec.steps, sess.rec.steps)
        for x, y in zip(jax.tree.leaves(r0), jax.tree.leaves(r1)))
    _emit('play_same_game', tag, steps=n, identical_records=same)
  return results


def report_ticks(a, b, sess, results: dict, tag: dict) -> None:
  """One `play_tick` line per path (with its third-person view's cost) and their ratio."""
  from experiments.play_app import backend as backend_lib, server  # pylint: disable=g-import-not-at-top
  n = a.steps
  full = tuple(b.cfg.human_view)
  old_view = b.third_person if full == b.third_person_size else backend_lib.third_person_fn(
      b.env, b.cfg, b.is_fake, full)
  np.asarray(old_view(sess.state))  # compile
  views = {  # name: (size, state -> jpeg, duty of its worker, where)
      'before': (full, lambda s: server.jpeg(np.asarray(old_view(s)), 85), 1 / 2, 'thread'),
      'after': (b.third_person_size, b.third_person_jpeg, 2 / 3 if b.view else 1 / 3,
                b.third_person_worker)
  }
  for name, (ph, wall) in results.items():
    size, render_jpeg, duty, where = views[name]
    vms = view_cost(render_jpeg, sess.state, a.views)
    tick_ms = 1000 * wall / n
    _emit('play_tick', {
        'path': name,
        **tag
    },
          steps=n,
          phase_ms=_ms(ph, n),
          tick_ms=round(tick_ms, 2),
          max_hz_no_view=round(1000 / tick_ms, 1),
          third_person_size=list(size),
          third_person_worker=where,
          third_person_ms=round(vms, 1),
          third_person_ms_per_tick=round(per_tick_view(vms, a.hz, a.third_person_hz, duty), 1))
  if 'before' in results:
    before, after = (1000 * results[k][1] / n for k in ('before', 'after'))
    _emit('play_tick_ratio', tag, before_over_after=round(before / after, 2))


def run_live(a, b, sess, tag: dict) -> None:
  """--live S: the real server loop for S seconds (with --live-both, first with the view in a
  thread of this process, then in its own worker)."""
  runs = [b.third_person_worker] if a.live > 0 else []
  if a.live > 0 and a.live_both and b.view is not None:
    runs = ['thread'] + runs
  for where in runs:
    view = b.view
    if where == 'thread':
      b.view = None  # the view in a thread of this process, as before the child process
      np.asarray(b.third_person(sess.state))  # compile
    out = asyncio.run(live(sess, a.live, a.hz, a.third_person_hz, a.instruct_every))
    b.view = view
    _emit('play_live',
          tag,
          target_hz=a.hz,
          third_person_size=list(b.third_person_size),
          third_person_worker=where,
          **out)


def main():
  a = _parse_args()
  tag = {
      'env': a.env,
      'mode': a.mode,
      'solver': f'agent:{a.agent}' if a.agent else 'expert',
      'device': str(jax.devices()[0])
  }
  b, sess = start_session(a, tag)
  results = time_both_paths(b, sess, a.steps, tag)
  report_ticks(a, b, sess, results, tag)
  run_live(a, b, sess, tag)
  b.close()


if __name__ == '__main__':
  main()
