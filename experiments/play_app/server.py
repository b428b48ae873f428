"""The aiohttp app: the page, one websocket per client, the 15 Hz game loop, the summary page.

Every request needs the token printed at start and a websocket only opens from the page's own
origin (access.py); every client message is checked before it reaches the session (messages.py).

Routes:
  GET /?token=...    the page (static/index.html); `?role=setter|solver|watch` picks a role
  GET /static/...    its JS and CSS
  GET /ws?role=...   websocket: JSON messages both ways, frames as binary messages
                     (byte 0 = view: 0 first-person, 1 third-person; the rest a JPEG)
  GET /summary       success rates by prompt kind with Wilson 95% intervals (HTML; ?format=json)
  GET /api/status    the session's status as JSON
Client -> server: {type: controls|say|judge|save, ...} (messages.py; a refused one gets a
notice back). Server -> client: status, line, notice, interaction, judged, saved (session.py).
The env is compiled in a worker thread at start; until it is ready every client sees
status.ready = false ('compiling...').

Real time: the game keeps a fixed 1/hz clock. A producer computes the ticks, a deliverer sends
each tick's events, frame and status when it is due. A slow tick (a busy CPU) is caught up by the
next ones, up to `max_lag_s` behind; beyond that the backlog is dropped and the game runs slower
than real time. While an agent plays the solver the game may also run up to `max_lead_s` (7
steps) ahead of the page, so its forward pass every 8 steps is absorbed and the page still gets
evenly spaced frames (what the page shows lags the game by up to that much; never while a human
plays the solver, whose controls must act at once). The status carries the achieved
rate (`rate_hz`), the mean tick time and `realtime` (rate >= 90% of the target); the page shows a
warning when it is false. The step and its JPEG run in one worker thread. The third-person view
is asked for from another, at most `third_person_hz` and only when the scene changed (a still
scene is not re-rendered); on a CPU it renders in a low-priority child process (viewer.py) busy
at most 2/3 of the time, else in that thread at most 1/3 of the time (it shares the step's XLA
threads there).
"""
from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import html
import json
import logging
import os
import time

import numpy as np
from aiohttp import web, WSMsgType

from experiments.play_app import access
from experiments.play_app import messages
from experiments.play_app import recorder as recorder_lib
from experiments.play_app import viewer

STATIC = os.path.join(os.path.dirname(__file__), 'static')
VIEW_SOLVER, VIEW_THIRD = 0, 1
MACRO = 8  # specs.MACRO (not imported: the server module stays free of the env's imports)
log = logging.getLogger('play')

jpeg = viewer.jpeg


class App:
  """Holds the session, the clients and the loop task (one game per server)."""

  def __init__(self,
               session,
               out_dir: str,
               hz: float = 15.0,
               third_person_hz: float = 4.0,
               max_lag_s: float = 0.5,
               max_lead_s: float | None = None,
               token: str | None = None):
    self.session, self.out_dir = session, out_dir
    self.token = token or access.new_token()
    self.hz, self.third_person_hz = float(hz), float(third_person_hz)
    self.max_lag_s = float(max_lag_s)
    # an agent's 8-step cycle: one slow step (its forward pass), 7 fast ones
    self.max_lead_s = (MACRO - 1) / self.hz if max_lead_s is None else float(max_lead_s)
    self.frames: asyncio.Queue = asyncio.Queue(maxsize=64)  # (due, frame, events, status) per tick
    self.clients: dict[web.WebSocketResponse, str] = {}
    self.step_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='play-step')
    self.view_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='play-view')
    self.view_busy = False
    self.last_view = 0.0
    self.view_cost = 0.0
    self.view_key = None  # (episode, view signature) of the last third-person frame
    self.rate = 0.0
    self.tick_ms = 0.0
    self.tick_log = collections.deque(maxlen=4096)  # seconds per tick, for benchmarks
    self.view_rate = 0.0
    self.n_views = 0
    self.behind = False
    self.compile_times: dict = {}
    self.error = ''
    self.task = None

  # --- lifecycle --------------------------------------------------------------------------------
  def launch(self):
    """Start compiling and then the game loop (call once the socket is bound)."""
    if self.task is None:
      self.task = asyncio.get_running_loop().create_task(self.run())

  async def on_startup(self, app):
    if app.get('play_autostart', True):
      self.launch()

  async def on_shutdown(self, app):
    del app
    for ws in list(self.clients):
      await ws.close(code=1001, message=b'server shutting down')

  async def on_cleanup(self, app):
    del app
    if self.task:
      self.task.cancel()
      try:
        await self.task
      except asyncio.CancelledError:
        pass
    await asyncio.get_running_loop().run_in_executor(self.step_pool, self.session.close)
    self.step_pool.shutdown(wait=True)
    self.view_pool.shutdown(wait=True)
    self.session.backend.close()

  async def run(self):
    loop = asyncio.get_running_loop()
    try:
      t = time.time()
      self.compile_times = await loop.run_in_executor(self.step_pool, self.session.start)
      log.info('compiled in %.1fs: %s', time.time() - t, self.compile_times)
      await self.broadcast_json(self.status())
    except Exception as e:  # pylint: disable=broad-except
      log.exception('start-up failed')
      self.error = f'start-up failed: {type(e).__name__}: {e}'
      await self.broadcast_json(self.status())
      return
    sender = loop.create_task(self.deliver())
    try:
      await self.produce(loop)
    finally:
      sender.cancel()

  def lead_s(self) -> float:
    """How far the game may run ahead of what the page shows (see module doc): only while an
    agent plays (its forward pass every 8 steps costs many steps' time), never while a human does
    (their controls must act at once)."""
    if self.session.human_solver or self.session.backend.solver_name.split(':')[0] != 'agent':
      return 0.0
    return self.max_lead_s

  async def produce(self, loop):
    """The game clock: tick n is due on the page at t0 + n / hz; it is computed no earlier than
    `lead_s` before that, and a backlog beyond `max_lag_s` is dropped (the game then runs slow)."""
    period = 1.0 / self.hz
    t_start, n = time.perf_counter(), 0
    while True:
      if not self.session.should_run() and not self.session.save_requested:
        await self.frames.put((time.perf_counter(), None, self.take_events(), None))
        await asyncio.sleep(0.05)
        t_start, n = time.perf_counter(), 0
        continue
      due = t_start + n * period
      wait = due - self.lead_s() - time.perf_counter()
      if wait > 0:
        await asyncio.sleep(wait)
      t0 = time.perf_counter()
      try:
        frame = await loop.run_in_executor(self.step_pool, self.tick_frame)
      except Exception as e:  # pylint: disable=broad-except
        log.exception('step failed')
        self.session.events.append({'type': 'notice', 'text': f'step failed: {e}'})
        frame = None
      now = time.perf_counter()
      self.tick_log.append(now - t0)
      status = self.session.status() if n % 3 == 0 else None
      await self.frames.put((due, frame, self.take_events(), status))
      n += 1
      if now - (t_start + n * period) > self.max_lag_s:  # too far behind: drop the backlog
        t_start, n = now, 0
      await asyncio.sleep(0)

  def take_events(self) -> list:
    evs, self.session.events = self.session.events, []
    return evs

  async def deliver(self):
    """Sends each tick's events, frame and status when it is due; measures the rate shown."""
    loop = asyncio.get_running_loop()
    n, t_rate, views0 = 0, time.perf_counter(), self.n_views
    while True:
      due, frame, events, status = await self.frames.get()
      delay = due - time.perf_counter()
      if delay > 0:
        await asyncio.sleep(delay)
      for ev in events:
        await self.broadcast_json(ev)
      if frame is not None:
        await self.broadcast_bytes(frame)
        self.maybe_third_person(loop)
      if status is not None:
        await self.broadcast_json(self.status(status))
      if frame is not None or status is not None:  # a tick (idle items carry neither)
        n += 1
      now = time.perf_counter()
      if now - t_rate >= 1.0:
        ticks = list(self.tick_log)[-n:] if n else []
        self.rate, self.tick_ms = n / (now - t_rate), 1000.0 * sum(ticks) / max(1, len(ticks))
        self.view_rate = (self.n_views - views0) / (now - t_rate)
        n, t_rate, views0 = 0, now, self.n_views
        behind = self.session.should_run() and self.rate < 0.9 * self.hz
        if behind != self.behind:
          log.warning('game loop %s: %.1f Hz of %.1f (mean tick %.1f ms)',
                      'below real time' if behind else 'back to real time', self.rate, self.hz,
                      self.tick_ms)
        self.behind = behind

  def tick_frame(self) -> bytes | None:
    """Worker thread: one session tick and its first-person JPEG (kept off the event loop)."""
    rgb = self.session.tick()
    if rgb is None:
      return None
    t0 = time.perf_counter()
    out = bytes([VIEW_SOLVER]) + jpeg(rgb, 90)
    self.session.phase('jpeg', t0)
    return out

  def maybe_third_person(self, loop):
    """Ask for a third-person frame from the view thread (see module doc): at most
    `third_person_hz`, at most a duty of 2/3 (child process) or 1/3 (in this process: on a CPU a
    frame costs many steps and must not starve them), only when the scene changed."""
    duty = 2 / 3 if self.session.backend.view is not None else 1 / 3
    gap = max(1.0 / self.third_person_hz, self.view_cost / duty)
    if self.view_busy or time.time() - self.last_view < gap or not self.clients:
      return
    sess = self.session
    view = sess.host.get('view')
    key = (sess.episode, None if view is None else np.asarray(view).tobytes())
    if view is not None and key == self.view_key:
      return
    self.view_busy, self.last_view, self.view_key = True, time.time(), key
    state = sess.state

    def render():
      t = time.time()
      out = sess.backend.third_person_jpeg(state, 85)
      self.view_cost = time.time() - t
      return out

    fut = loop.run_in_executor(self.view_pool, render)

    def done(f):
      self.view_busy = False
      if not f.cancelled() and f.exception() is None:
        self.n_views += 1
        asyncio.ensure_future(self.broadcast_bytes(bytes([VIEW_THIRD]) + f.result()))
      else:
        self.view_key = None

    fut.add_done_callback(done)

  def status(self, session_status: dict | None = None) -> dict:
    st = dict(session_status or self.session.status())
    st.update(rate_hz=round(self.rate, 1),
              target_hz=self.hz,
              realtime=not self.behind,
              tick_ms=round(self.tick_ms, 1),
              third_person_hz=round(self.view_rate, 1),
              third_person_ms=round(1000 * self.view_cost),
              compile_s=self.compile_times,
              error=self.error,
              out_dir=self.out_dir,
              session_dir=self.session.rec.dir)
    return st

  # --- sending ----------------------------------------------------------------------------------
  async def broadcast_json(self, obj):
    await self._send_all(json.dumps(obj), False)

  async def broadcast_bytes(self, data: bytes):
    await self._send_all(data, True)

  async def _send_all(self, data, binary: bool):
    for ws in list(self.clients):
      if ws.closed:
        continue
      try:
        await (ws.send_bytes(data) if binary else ws.send_str(data))
      except (ConnectionResetError, RuntimeError):
        pass

  # --- handlers ---------------------------------------------------------------------------------
  async def index(self, request):
    del request
    return web.FileResponse(os.path.join(STATIC, 'index.html'))

  async def api_status(self, request):
    del request
    return web.json_response(self.status())

  async def summary(self, request):
    summ = await asyncio.get_running_loop().run_in_executor(None, recorder_lib.summarize,
                                                            self.out_dir)
    if request.query.get('format') == 'json':
      return web.json_response(summ)
    return web.Response(text=summary_html(summ, self.out_dir), content_type='text/html')

  async def websocket(self, request):
    ws = web.WebSocketResponse(heartbeat=20, max_msg_size=1 << 16)
    await ws.prepare(request)
    role = self.session.join(request.query.get('role', ''))
    self.clients[ws] = role
    try:
      await ws.send_str(
          json.dumps({
              'type': 'hello',
              'role': role,
              'mode': self.session.mode,
              'history': self.session.conversation[-200:]
          }))
      await ws.send_str(json.dumps(self.status()))
      async for msg in ws:
        if msg.type not in (WSMsgType.TEXT, WSMsgType.BINARY):
          continue
        refused = self.handle(role, msg.data)
        if refused:
          await ws.send_str(json.dumps({'type': 'notice', 'text': f'message refused: {refused}'}))
    finally:
      self.clients.pop(ws, None)
      self.session.leave(role)
    return ws

  def handle(self, role: str, data) -> str | None:
    """One client message, checked by `messages.parse` before anything of it reaches the session
    (a refused one is logged and never recorded); returns why it was refused, None if taken."""
    try:
      msg = messages.parse(data, role)
    except messages.Refused as e:
      log.warning('refused a message from the %s: %s', role, e)
      return str(e)
    kind = msg['type']
    if kind == 'controls':
      self.session.set_controls({k: v for k, v in msg.items() if k != 'type'})
    elif kind == 'say':
      self.session.say(role, msg['text'])
    elif kind == 'judge':
      self.session.judge(msg['verdict'], msg.get('id'))
    elif kind == 'save':
      self.session.request_save()
    return None


def summary_html(summ: dict, out_dir: str) -> str:
  rows = ''.join(
      f'<tr><td>{html.escape(r["kind"])}</td><td>{r["n"]}</td><td>{r["success"]}</td>'
      f'<td>{100 * r["rate"]:.1f}%</td><td>[{100 * r["lo"]:.1f}%, {100 * r["hi"]:.1f}%]</td>'
      f'<td>{r["scripted_agree"]}</td></tr>' for r in summ['rows'])
  return f'''<!doctype html><html><head><meta charset="utf-8"><title>Human evaluation summary</title>
<link rel="stylesheet" href="/static/style.css"></head><body class="summary">
<h1>Human evaluation: success by prompt kind</h1>
<p>{summ["sessions"]} session(s) under <code>{html.escape(out_dir)}</code>. Intervals: Wilson score, 95%.
"scripted agrees" counts interactions where the scripted judge's verdict matched the human's.</p>
<table id="summary"><tr><th>prompt kind</th><th>judged</th><th>successes</th><th>rate</th>
<th>95% interval</th><th>scripted agrees</th></tr>{rows}</table>
<p><a href="/">back to the game</a></p></body></html>'''


def make_app(session,
             out_dir: str,
             hz: float = 15.0,
             third_person_hz: float = 4.0,
             max_lag_s: float = 0.5,
             max_lead_s: float | None = None,
             token: str | None = None,
             host: str = '127.0.0.1') -> web.Application:
  """The app; every request needs `token` (a new random one if None: read `app['play'].token`)
  and a page origin of `host` or loopback (access.py)."""
  a = App(session, out_dir, hz, third_person_hz, max_lag_s, max_lead_s, token)
  app = web.Application(middlewares=[access.middleware(a.token, access.own_hosts(host))])
  app['play'] = a
  app.router.add_get('/', a.index)
  app.router.add_get('/ws', a.websocket)
  app.router.add_get('/summary', a.summary)
  app.router.add_get('/api/status', a.api_status)
  app.router.add_static('/static', STATIC)
  app.on_startup.append(a.on_startup)
  app.on_shutdown.append(a.on_shutdown)
  app.on_cleanup.append(a.on_cleanup)
  return app
