"""Play the Playhouse in a browser: be the setter (score a solver) or the solver (demonstrate).

  python -m experiments.play                         # setter mode, tiny house, expert solver
  python -m experiments.play --checkpoint WORKDIR    # setter mode against a trained agent
  python -m experiments.play --mode solver           # a scripted setter instructs you
  open http://127.0.0.1:PORT/?role=solver in a second tab (setter mode) to play both roles

Serves on loopback by default and prints the address with a token made at start
(http://127.0.0.1:PORT/?token=...): every request needs it (the first visit leaves it in a
cookie), and the websocket opens only from the page's own origin, so other pages open in the
same browser cannot play or record into the session. Sessions go to --out DIR/<session id>/
(episodes as a TFDS/RLDS dataset, judgements.jsonl); /summary shows success rates by prompt kind
with Wilson 95% intervals. Everything is compiled once at start (the page says 'compiling...').
The page shows the loop's achieved rate and warns when it falls below real time (15 Hz);
`python benchmarks/play_loop.py` measures where a step's time goes on this machine.
"""
from __future__ import annotations

import argparse
import asyncio
import datetime
import logging
import os
import secrets
import shutil
import signal
import sys

from experiments import common


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(prog='python -m experiments.play', description=__doc__.split('\n')[0])
  p.add_argument('--checkpoint',
                 default=None,
                 help='run workdir of a trained agent (config.json + '
                 'checkpoints); the agent plays the solver. Default: the scripted expert')
  p.add_argument('--port', type=int, default=8765, help='TCP port (0 = any free port)')
  p.add_argument('--host', default='127.0.0.1', help='address to listen on (loopback by default)')
  p.add_argument('--out', default='play_sessions', help='directory for session recordings')
  p.add_argument('--env',
                 default='tiny',
                 choices=('tiny', 'default', 'fake'),
                 help="house config ('fake': the tests' stand-in env, no house)")
  p.add_argument('--mode',
                 default='setter',
                 choices=('setter', 'solver'),
                 help='setter: you instruct, the agent/expert solves; solver: you play')
  p.add_argument(
      '--episode-steps',
      type=int,
      default=None,
      help='episode length in steps (15 = 1 s); default: the env config (tiny 600, default 4500)')
  p.add_argument('--seed',
                 type=int,
                 default=0,
                 help='seed of the houses (episode i uses fold_in(seed, i))')
  p.add_argument('--hz', type=float, default=15.0, help='steps per second (the contract: 15)')
  p.add_argument('--third-person-hz',
                 type=float,
                 default=4.0,
                 help='max rate of the third-person view')
  p.add_argument('--third-person-size',
                 default=None,
                 help="HxW of the third-person view, e.g. 120x160 (default: the env config's "
                 'human_view, 240x320; the page shows it at 240x320). Its CPU cost grows with the '
                 'pixel count: a smaller one leaves more CPU to the game on a slow machine')
  p.add_argument(
      '--third-person-worker',
      default='auto',
      choices=('auto', 'process', 'thread'),
      help='where the third-person view renders: a low-priority child process (auto on a '
      'CPU: it then cannot slow the game loop) or a thread of the server')
  a = p.parse_args(argv)
  if not 0 <= a.port <= 65535:
    p.error(f'--port {a.port}: must be in 0..65535')
  if not 0.5 <= a.hz <= 60:
    p.error(f'--hz {a.hz}: must be in [0.5, 60]')
  if a.episode_steps is not None and a.episode_steps < 1:
    p.error(f'--episode-steps {a.episode_steps}: must be >= 1')
  if a.checkpoint and a.mode == 'solver':
    p.error(
        '--checkpoint is for --mode setter (the agent plays the solver); in solver mode you play it'
    )
  if a.third_person_hz <= 0:
    p.error(f'--third-person-hz {a.third_person_hz}: must be > 0')
  from experiments.play_app import backend as backend_lib  # pylint: disable=g-import-not-at-top
  try:
    if a.third_person_size is not None:
      a.third_person_size = backend_lib.parse_size(a.third_person_size)
  except backend_lib.PlayError as e:
    p.error(str(e))
  return a


async def serve(args) -> None:
  from aiohttp import web  # pylint: disable=g-import-not-at-top
  from experiments.play_app import access  # pylint: disable=g-import-not-at-top
  from experiments.play_app import backend as backend_lib  # pylint: disable=g-import-not-at-top
  from experiments.play_app import recorder as recorder_lib  # pylint: disable=g-import-not-at-top
  from experiments.play_app import server  # pylint: disable=g-import-not-at-top
  from experiments.play_app import session as session_lib  # pylint: disable=g-import-not-at-top

  solver = 'agent' if args.checkpoint else ('human' if args.mode == 'solver' else 'expert')
  try:
    backend = backend_lib.Backend(args.env,
                                  solver,
                                  args.checkpoint,
                                  args.episode_steps,
                                  third_person_size=args.third_person_size,
                                  third_person_worker=args.third_person_worker)
  except backend_lib.PlayError as e:
    raise common.UsageError(f'error: {e}') from e
  os.makedirs(args.out, exist_ok=True)
  sid = datetime.datetime.now(
      datetime.timezone.utc).strftime('%Y%m%d-%H%M%S-') + secrets.token_hex(2)
  rec = recorder_lib.SessionRecorder(
      args.out, sid, {
          'mode': args.mode,
          'env': args.env,
          'solver': backend.solver_name,
          'seed': args.seed,
          'checkpoint': args.checkpoint,
          'argv': sys.argv
      })
  sess = session_lib.Session(backend, args.mode, rec, seed=args.seed)
  token = secrets.token_urlsafe(24)
  app = server.make_app(sess,
                        os.path.abspath(args.out),
                        args.hz,
                        args.third_person_hz,
                        token=token,
                        host=args.host)
  app['play_autostart'] = False  # compile only once the port is ours
  runner = web.AppRunner(app, handle_signals=False)
  await runner.setup()
  site = web.TCPSite(runner, args.host, args.port)
  try:
    await site.start()
  except OSError as e:
    await runner.cleanup()
    shutil.rmtree(rec.dir, ignore_errors=True)  # nothing was recorded
    raise common.UsageError(
        f'error: cannot listen on {args.host}:{args.port} ({e.strerror}); pick another '
        '--port (0 = any free one) or --host') from e
  app['play'].launch()
  port = runner.addresses[0][1]  # the bound port (--port 0 picks a free one)
  host = f'[{args.host}]' if ':' in args.host else args.host
  if not access.is_loopback(args.host):
    print(
        f'warning: listening on {args.host}, reachable beyond this machine: the token is what '
        f'protects this server (whoever has it can play and record into the session); '
        f'token {token}',
        flush=True)
  print(
      f'serving on http://{host}:{port}/?token={token}  (mode {args.mode}, env {args.env}, solver '
      f'{backend.solver_name}; session {rec.dir}; compiling...)',
      flush=True)
  stop = asyncio.Event()
  loop = asyncio.get_running_loop()
  for sig in (signal.SIGINT, signal.SIGTERM):
    try:
      loop.add_signal_handler(sig, stop.set)
    except NotImplementedError:
      pass
  await stop.wait()
  print('stopping: saving the episode in progress...', flush=True)
  await runner.cleanup()
  print(f'saved under {rec.dir}', flush=True)


@common.usage_errors
def main(argv=None) -> None:
  args = parse_args(argv)
  logging.basicConfig(level=logging.INFO, format='%(asctime)s %(name)s %(message)s')
  logging.getLogger('aiohttp.access').setLevel(logging.WARNING)
  asyncio.run(serve(args))


if __name__ == '__main__':
  main()
