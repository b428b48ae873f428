"""The play server serves its own user only: the printed token on every request, the page's own
origin on the websocket, and type-checked messages (nothing refused is recorded).

A real aiohttp server on a free loopback port, the dataset tests' fake env behind it, the game
loop not started (the tests tick the session themselves), clients without a cookie jar (every
cookie is sent by hand).
"""
from __future__ import annotations

import asyncio
import json

import aiohttp
import pytest
from aiohttp import test_utils

from experiments.play_app import access, backend as backend_lib, messages, recorder, server
from experiments.play_app import session as session_lib

TOKEN = 'the-right-token'
PATHS = ('/', '/summary', '/api/status', '/static/app.js', '/static/style.css', '/no-such-page')


@pytest.fixture(scope='module')
def fake_backend():
  return backend_lib.Backend('fake', 'expert')


@pytest.fixture
def sess(fake_backend, tmp_path):
  rec = recorder.SessionRecorder(str(tmp_path), 'sess', {'mode': 'setter'})
  s = session_lib.Session(fake_backend, 'setter', rec, seed=0)
  s.start()
  return s


def _serve(sess, tmp_path, body, host='127.0.0.1'):
  """Runs `await body(url_base, port)` against the server (its loop not started)."""

  async def main():
    app = server.make_app(sess, str(tmp_path), token=TOKEN, host=host)
    app['play_autostart'] = False
    srv = test_utils.TestServer(app, host='127.0.0.1')
    await srv.start_server()
    try:
      async with aiohttp.ClientSession(cookie_jar=aiohttp.DummyCookieJar()) as http:
        return await body(http, f'http://127.0.0.1:{srv.port}', srv.port)
    finally:
      await srv.close()

  return asyncio.run(main())


async def _status(http, url, **kw):
  async with http.get(url, allow_redirects=False, **kw) as r:
    return r.status, await r.text(), r.cookies


async def _ws_status(http, url, **kw):
  """The handshake's status: 101 when the websocket opened (then closed at once)."""
  try:
    ws = await http.ws_connect(url, **kw)
  except aiohttp.WSServerHandshakeError as e:
    return e.status
  await ws.close()
  return 101


def test_http_needs_the_token(sess, tmp_path):
  """No token and a wrong one: 403 with the one-line hint on every path; the right one in the
  query serves and sets the cookie (HttpOnly, SameSite=Strict), which then serves alone."""

  async def body(http, base, port):
    for path in PATHS:
      for q in ('', '?token=', '?token=wrong', '?token=the-right-token-and-more', '?token=☃'):
        st, text, _ = await _status(http, base + path + q)
        assert st == 403 and 'open the URL the play server printed' in text, (path, q, st)
        assert text.count('\n') == 1 and TOKEN not in text
      st, _, _ = await _status(http,
                               base + path,
                               headers={'Cookie': f'{access.cookie_name(port)}=x'})
      assert st == 403, path
      # the right token, in the cookie of another port (cookies do not tell ports apart): refused
      st, _, _ = await _status(http,
                               base + path,
                               headers={'Cookie': f'{access.cookie_name(port + 1)}={TOKEN}'})
      assert st == 403, path
    for path in PATHS:
      st, _, cookies = await _status(http, f'{base}{path}?token={TOKEN}')
      assert st == (404 if path == '/no-such-page' else 200), (path, st)
    st, text, cookies = await _status(http, f'{base}/?token={TOKEN}')
    assert st == 200 and 'app.js' in text
    c = cookies[access.cookie_name(port)]
    assert c.value == TOKEN and c['httponly'] and c['samesite'] == 'Strict' and c['path'] == '/'
    for path in ('/', '/summary', '/static/app.js', '/?role=solver'):
      st, _, _ = await _status(http, base + path, headers={'Cookie': f'{c.key}={TOKEN}'})
      assert st == 200, path

  _serve(sess, tmp_path, body)


def test_websocket_needs_the_token_and_its_own_origin(sess, tmp_path):
  """The websocket: refused (403) without the token, with a wrong one, and from any origin but
  the server's own; a foreign page's connection never joins, so nothing it says is recorded."""

  async def body(http, base, port):
    ws = base.replace('http', 'ws') + '/ws?role=setter'
    own = f'http://127.0.0.1:{port}'
    assert await _ws_status(http, ws, origin=own) == 403
    assert await _ws_status(http, ws + '&token=wrong', origin=own) == 403
    assert await _ws_status(http, ws,
                            headers={'Cookie': f'{access.cookie_name(port)}=wrong'}) == 403
    for foreign in ('http://evil.example', f'http://evil.example:{port}', 'null',
                    f'http://127.0.0.1:{port + 1}', f'https://localhost:{port + 1}',
                    f'http://127.0.0.2:{port}', 'file://', ''):
      assert await _ws_status(http, f'{ws}&token={TOKEN}', origin=foreign) == 403, foreign
      # with the cookie the browser would send along: refused too, so what it says goes nowhere
      try:
        w = await http.ws_connect(ws,
                                  origin=foreign,
                                  headers={'Cookie': f'{access.cookie_name(port)}={TOKEN}'})
      except aiohttp.WSServerHandshakeError as e:
        got = e.status
      else:
        await w.send_str(json.dumps({'type': 'say', 'text': f'evil from {foreign}'}))
        await w.close()  # (returns once the server has read what came before the close)
        got = 101
      assert got == 403, foreign
    assert sess.clients['setter'] == 0 and sess.pending_setter == []
    # The page's own origins, and no Origin at all (a non-browser client), with the token:
    for origin in (own, f'http://localhost:{port}', f'http://[::1]:{port}', None):
      assert await _ws_status(http, f'{ws}&token={TOKEN}', origin=origin) == 101, origin
    w = await http.ws_connect(ws,
                              origin=own,
                              headers={'Cookie': f'{access.cookie_name(port)}={TOKEN}'})
    hello = json.loads((await w.receive(timeout=10)).data)
    assert hello['type'] == 'hello' and hello['role'] == 'setter'
    await w.send_str(json.dumps({'type': 'say', 'text': 'lift the red duck'}))
    await _until(lambda: sess.pending_setter)
    await w.close()
    assert sess.pending_setter == ['lift the red duck']

  _serve(sess, tmp_path, body)
  sess.tick()
  assert [x['text'] for x in sess.conversation if x['who'] == 'setter'] == ['lift the red duck']


def test_a_non_loopback_host_is_an_origin_too(sess, tmp_path):

  async def body(http, base, port):
    ws = f'{base.replace("http", "ws")}/ws?role=watch&token={TOKEN}'
    assert await _ws_status(http, ws, origin=f'http://192.0.2.7:{port}') == 101
    assert await _ws_status(http, ws, origin=f'http://192.0.2.8:{port}') == 403

  _serve(sess, tmp_path, body, host='192.0.2.7')


async def _until(cond, timeout=10.0):
  for _ in range(int(timeout / 0.02)):
    if cond():
      return
    await asyncio.sleep(0.02)
  raise AssertionError('timed out')


async def _refusal(w) -> str:
  """The next notice the server sends (it sends nothing else while its loop is not running)."""
  while True:
    m = json.loads((await w.receive(timeout=10)).data)
    if m['type'] == 'notice':
      return m['text']


BAD = [
    ('setter', {
        'type': 'say',
        'text': 123
    }, 'say.text must be a string'),
    ('setter', {
        'type': 'say',
        'text': ['lift', 'the', 'duck']
    }, 'say.text must be a string'),
    ('setter', {
        'type': 'say'
    }, 'say.text must be a string'),
    ('setter', {
        'type': 'say',
        'text': 'hi',
        'who': 'solver'
    }, 'unknown field'),
    ('watch', {
        'type': 'say',
        'text': 'hi'
    }, 'the watch may not send say'),
    ('setter', {
        'type': 'controls',
        'move': [1, 0]
    }, 'the setter may not send controls'),
    ('setter', {
        'type': 'shout',
        'text': 'hi'
    }, 'unknown message type'),
    ('setter', {
        'type': 7
    }, 'unknown message type'),
    ('setter', {
        'text': 'hi'
    }, 'unknown message type'),
    ('setter', {
        'type': 'judge',
        'verdict': 3
    }, 'judge.verdict'),
    ('setter', {
        'type': 'judge',
        'verdict': 'success',
        'id': '0'
    }, 'judge.id'),
    ('setter', {
        'type': 'judge',
        'verdict': 'success',
        'id': True
    }, 'judge.id'),
    ('setter', {
        'type': 'save',
        'now': 1
    }, 'unknown field'),
    ('solver', {
        'type': 'controls',
        'move': 'x'
    }, 'controls.move'),
    ('solver', {
        'type': 'controls',
        'move': [1]
    }, 'controls.move'),
    ('solver', {
        'type': 'controls',
        'move': [1, '0']
    }, 'controls.move'),
    ('solver', {
        'type': 'controls',
        'look': [0, 2]
    }, 'controls.look'),
    ('solver', {
        'type': 'controls',
        'rotate': [0, 0, True]
    }, 'controls.rotate'),
    ('solver', {
        'type': 'controls',
        'push_pull': [0]
    }, 'controls.push_pull'),
    ('solver', {
        'type': 'controls',
        'grab': 1
    }, 'controls.grab'),
    ('solver', {
        'type': 'controls',
        'grab': 'true'
    }, 'controls.grab'),
]


@pytest.mark.parametrize('role,msg,why', BAD)
def test_parse_refuses(role, msg, why):
  with pytest.raises(messages.Refused, match=why):
    messages.parse(json.dumps(msg), role)


@pytest.mark.parametrize('data', [
    'not json', '[1, 2]', 'null', '"say"', '{"type": "controls", '
    '"move": [NaN, 0]}', b'{"type": "save"}'
])
def test_parse_refuses_non_messages(data):
  with pytest.raises(messages.Refused):
    messages.parse(data, 'solver')


def test_parse_takes_what_the_page_sends():
  ctrl = {
      'type': 'controls',
      'move': [0, 1],
      'look': [-0.5, 1],
      'rotate': [1, 0, -1],
      'push_pull': -1,
      'grab': True
  }
  assert messages.parse(json.dumps(ctrl), 'solver') == ctrl
  assert messages.parse('{"type": "say", "text": "lift the duck"}', 'setter')['text']
  assert messages.parse('{"type": "judge", "verdict": "failure", "id": null}', 'setter')
  assert messages.parse('{"type": "judge", "verdict": "success", "id": 3}', 'setter')
  assert messages.parse('{"type": "save"}', 'solver') == {'type': 'save'}


def test_refused_messages_are_not_recorded(sess, tmp_path):
  """Over the websocket: each malformed message gets a refusal back and reaches nothing (no
  utterance, no controls, no judgement, no save); then well-formed ones are recorded."""

  async def body(http, base, port):
    del port
    ws = f'{base.replace("http", "ws")}/ws?token={TOKEN}&role='
    setter, solver = await http.ws_connect(ws + 'setter'), await http.ws_connect(ws + 'solver')
    for role, msg, why in BAD:
      if role == 'watch':
        continue
      w = setter if role == 'setter' else solver
      await w.send_str(json.dumps(msg))
      assert why in await _refusal(w), msg
    await setter.send_bytes(b'{"type": "say", "text": "lift the red duck"}')
    assert 'only text' in await _refusal(setter)
    assert sess.pending_setter == [] and sess.ctrl == {} and sess.pending_judgements == []
    assert not sess.save_requested
    await solver.send_str(json.dumps({'type': 'controls', 'move': [1, 0], 'grab': True}))
    await setter.send_str(json.dumps({'type': 'say', 'text': 'lift the red duck'}))
    await _until(lambda: sess.pending_setter and sess.ctrl)
    await setter.close()
    await solver.close()

  sess.join('setter')  # (both roles stay held when the clients go, for the tick below)
  sess.join('solver')
  _serve(sess, tmp_path, body)
  sess.tick()
  said = [x['text'] for x in sess.conversation if x['who'] == 'setter']
  assert said == ['lift the red duck'] and [x['text'] for x in sess.interactions] == said
  step = sess.rec.steps[-1]['action']
  assert step['move'][0] == 100 and step['grab'] == 1  # the human solver's controls
