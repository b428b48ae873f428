"""Who may use the server: whoever has the token it printed, from a page of its own origin.

Loopback is no fence inside a browser: any web page open in it may send requests to
127.0.0.1, and a websocket is not held back by the same-origin policy. So every request (the
page, its static files, /summary, the websocket, anything else) must carry the random token made
at server start, as `?token=` (the printed URL) or in the cookie that the first request with it
sets (HttpOnly, SameSite=Strict; named by port, as cookies do not tell ports apart). A request
with an Origin header is refused unless that origin is this server's own address and port
(127.0.0.1, localhost, ::1 or the --host value), which stops other pages' websockets even with
the cookie. A request without an Origin (curl, a test client) still needs the token.
"""
from __future__ import annotations

import hmac
import logging
import secrets
import socket

from aiohttp import web
from yarl import URL

log = logging.getLogger('play')
LOOPBACK = ('127.0.0.1', 'localhost', '::1')
WILDCARD = ('0.0.0.0', '::', '')
TOKEN_HELP = 'open the URL the play server printed at start (it carries ?token=...)'


def new_token() -> str:
  return secrets.token_urlsafe(24)


def cookie_name(port: int | None) -> str:
  return f'play_token_{port}'


def is_loopback(host: str) -> bool:
  return host.strip('[]').lower() in LOOPBACK


def own_hosts(host: str) -> frozenset[str]:
  """The host names an origin of this server may carry: loopback, --host and, when --host is a
  wildcard (every address), the names and addresses this machine goes by."""
  hosts = set(LOOPBACK) | {host.strip('[]')}
  if host.strip('[]') in WILDCARD:
    try:
      name = socket.gethostname()
      hosts |= {name, socket.getfqdn(), *socket.gethostbyname_ex(name)[2]}
    except OSError:
      pass
  return frozenset(h.lower() for h in hosts if h)


def token_ok(given, token: str) -> bool:
  """`given` is the token (a constant-time comparison; anything not a string is not)."""
  if not isinstance(given, str):
    return False
  return hmac.compare_digest(given.encode('utf-8', 'replace'), token.encode('utf-8'))


def origin_ok(origin: str | None, hosts: frozenset[str], port: int | None) -> bool:
  """No Origin (not a browser) or this server's own scheme://host:port; 'null' and others no."""
  if origin is None:
    return True
  try:
    url = URL(origin)
  except ValueError:
    return False
  return (url.scheme in ('http', 'https') and (url.host or '').lower() in hosts and
          url.port == port and url.path in ('', '/') and not url.query_string)


def serving_port(request: web.Request) -> int | None:
  """The port this request came in on (the socket's, not the client's Host header)."""
  sock = request.transport.get_extra_info('sockname') if request.transport else None
  return sock[1] if sock else request.url.port


def forbidden(why: str) -> web.Response:
  return web.Response(status=403, text=f'403 forbidden: {why}; {TOKEN_HELP}\n')


def middleware(token: str, hosts: frozenset[str]):
  """aiohttp middleware checking the Origin and the token of every request (see module doc)."""

  @web.middleware
  async def guard(request: web.Request, handler):
    port = serving_port(request)
    origin = request.headers.get('Origin')
    if not origin_ok(origin, hosts, port):
      log.warning('refused %s %s from Origin %r (not this server)', request.method, request.path,
                  origin[:200])
      return forbidden(f'requests from other pages (Origin {origin[:200]}) are refused')
    from_query = token_ok(request.query.get('token'), token)
    if not from_query and not token_ok(request.cookies.get(cookie_name(port)), token):
      log.warning(
          'refused %s %s: %s token', request.method, request.path,
          'wrong' if 'token' in request.query or cookie_name(port) in request.cookies else 'no')
      return forbidden('missing or wrong token')
    resp = await handler(request)
    if from_query and isinstance(resp, web.StreamResponse) and not resp.prepared:
      resp.set_cookie(cookie_name(port), token, httponly=True, samesite='Strict', path='/')
    return resp

  return guard
