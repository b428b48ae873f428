"""The aiohttp app: the page, one websocket per client, the 15 Hz game loop, the summary page.

Routes:
  GET /              the page (static/index.html); `?role=setter|solver|watch` picks a role
  GET /static/...    its JS and CSS
  GET /ws?role=...   websocket: JSON messages both ways, frames as binary messages
                     (byte 0 = view: 0 first-person, 1 third-person; the rest a JPEG)
  GET /summary       success rates by prompt kind with Wilson 95% intervals (HTML; ?format=json)
  GET /api/status    the session's status as JSON
Client -> server: {type: controls|say|judge|save, ...}. Server -> client: status, line, notice,
interaction, judged, saved (see session.py). The env is compiled in a worker thread at start;
until it is ready every client sees status.ready = false ('compiling...').
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import html
import io
import json
import logging
import os
import time

import numpy as np
from aiohttp import web, WSMsgType

from experiments.play_app import recorder as recorder_lib

STATIC = os.path.join(os.path.dirname(__file__), 'static')
VIEW_SOLVER, VIEW_THIRD = 0, 1
log = logging.getLogger('play')


def jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
  from PIL import Image  # pylint: disable=g-import-not-at-top
  buf = io.BytesIO()
  Image.fromarray(np.asarray(rgb, np.uint8)).save(buf, format='JPEG', quality=quality)
  return buf.getvalue()


class App:
  """Holds the session, the clients and the loop task (one game per server)."""

  def __init__(self, session, out_dir: str, hz: float = 15.0, third_person_hz: float = 4.0):
    self.session, self.out_dir = session, out_dir
    self.hz, self.third_person_hz = float(hz), float(third_person_hz)
    self.clients: dict[web.WebSocketResponse, str] = {}
    self.step_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='play-step')
    self.view_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='play-view')
    self.view_busy = False
    self.last_view = 0.0
    self.view_cost = 0.0
    self.rate = 0.0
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
    period = 1.0 / self.hz
    next_t, n, t_rate = time.perf_counter(), 0, time.perf_counter()
    while True:
      if not self.session.should_run() and not self.session.save_requested:
        await self.flush_events()
        await asyncio.sleep(0.05)
        next_t = time.perf_counter()
        continue
      try:
        rgb = await loop.run_in_executor(self.step_pool, self.session.tick)
      except Exception as e:  # pylint: disable=broad-except
        log.exception('step failed')
        self.session.events.append({'type': 'notice', 'text': f'step failed: {e}'})
        rgb = None
      await self.flush_events()
      if rgb is not None:
        await self.broadcast_bytes(bytes([VIEW_SOLVER]) + jpeg(np.asarray(rgb), 90))
        self.maybe_third_person(loop)
      n += 1
      now = time.perf_counter()
      if now - t_rate >= 1.0:
        self.rate, n, t_rate = n / (now - t_rate), 0, now
      if n % 3 == 0:
        await self.broadcast_json(self.status())
      next_t += period
      delay = next_t - time.perf_counter()
      if delay < -period:  # running behind (slow machine): do not try to catch up
        next_t = time.perf_counter()
        delay = 0.0
      await asyncio.sleep(max(0.0, delay))

  def maybe_third_person(self, loop):
    """Render the third-person view in its own thread, at most `third_person_hz` and at most a
    third of the time (on a CPU one frame takes about a second; it must not starve the steps)."""
    gap = max(1.0 / self.third_person_hz, 2.0 * self.view_cost)
    if self.view_busy or time.time() - self.last_view < gap or not self.clients:
      return
    self.view_busy, self.last_view = True, time.time()
    state = self.session.state

    def render():
      t = time.time()
      out = jpeg(np.asarray(self.session.backend.third_person(state)), 85)
      self.view_cost = time.time() - t
      return out

    fut = loop.run_in_executor(self.view_pool, render)

    def done(f):
      self.view_busy = False
      if not f.cancelled() and f.exception() is None:
        asyncio.ensure_future(self.broadcast_bytes(bytes([VIEW_THIRD]) + f.result()))
    fut.add_done_callback(done)

  def status(self) -> dict:
    st = self.session.status()
    st.update(rate_hz=round(self.rate, 1), target_hz=self.hz, compile_s=self.compile_times,
              error=self.error, out_dir=self.out_dir, session_dir=self.session.rec.dir)
    return st

  # --- sending ----------------------------------------------------------------------------------
  async def flush_events(self):
    evs, self.session.events = self.session.events, []
    for ev in evs:
      await self.broadcast_json(ev)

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
    summ = await asyncio.get_running_loop().run_in_executor(None, recorder_lib.summarize, self.out_dir)
    if request.query.get('format') == 'json':
      return web.json_response(summ)
    return web.Response(text=summary_html(summ, self.out_dir), content_type='text/html')

  async def websocket(self, request):
    ws = web.WebSocketResponse(heartbeat=20, max_msg_size=1 << 16)
    await ws.prepare(request)
    role = self.session.join(request.query.get('role', ''))
    self.clients[ws] = role
    try:
      await ws.send_str(json.dumps({'type': 'hello', 'role': role, 'mode': self.session.mode,
                                    'history': self.session.conversation[-200:]}))
      await ws.send_str(json.dumps(self.status()))
      async for msg in ws:
        if msg.type != WSMsgType.TEXT:
          continue
        self.handle(role, msg.data)
    finally:
      self.clients.pop(ws, None)
      self.session.leave(role)
    return ws

  def handle(self, role: str, data: str) -> None:
    """One client message; malformed ones are ignored (never break the session)."""
    try:
      msg = json.loads(data)
    except (json.JSONDecodeError, TypeError):
      return
    if not isinstance(msg, dict):
      return
    kind = msg.get('type')
    if kind == 'controls' and role == 'solver':
      self.session.set_controls(msg)
    elif kind == 'say' and role in ('setter', 'solver'):
      self.session.say(role, str(msg.get('text', '')))
    elif kind == 'judge' and role == 'setter':
      ident = msg.get('id')
      self.session.judge(str(msg.get('verdict', '')), ident if isinstance(ident, int) else None)
    elif kind == 'save' and role in ('setter', 'solver'):
      self.session.request_save()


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


def make_app(session, out_dir: str, hz: float = 15.0, third_person_hz: float = 4.0) -> web.Application:
  a = App(session, out_dir, hz, third_person_hz)
  app = web.Application()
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
