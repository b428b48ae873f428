"""What a client may send over the websocket, checked in the one place messages come in.

A message is a JSON object with a `type` and that type's fields, each of a fixed type, sent by a
role that may send it:
  controls  (solver)          move [2], look [2], rotate [3]: numbers in [-1, 1];
                              push_pull: a number in [-1, 1]; grab: true/false (all optional)
  say       (setter, solver)  text: a string
  judge     (setter)          verdict: 'success' | 'failure'; id: an interaction id or null
  save      (setter, solver)  no fields
Anything else (not JSON, an unknown type or field, a wrong-typed value, a role that may not send
it) is refused with the reason, so it never reaches the session and nothing of it is recorded.
"""
from __future__ import annotations

import json
import math

AXES = {'move': 2, 'look': 2, 'rotate': 3}
FIELDS = {
    'controls': frozenset({'move', 'look', 'rotate', 'push_pull', 'grab'}),
    'say': frozenset({'text'}),
    'judge': frozenset({'verdict', 'id'}),
    'save': frozenset(),
}
SENDERS = {
    'controls': ('solver',),
    'say': ('setter', 'solver'),
    'judge': ('setter',),
    'save': ('setter', 'solver')
}
VERDICTS = ('success', 'failure')


class Refused(ValueError):
  """A message that is not one of the above; the text says why (sent back to its client)."""


def _show(x) -> str:
  s = json.dumps(x) if not isinstance(x, str) else repr(x)
  return s if len(s) <= 40 else s[:37] + '...'


def _unit(x) -> bool:
  return (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and
          -1.0 <= x <= 1.0)


def _check_controls(msg: dict) -> None:
  for name, n in AXES.items():
    if name in msg:
      v = msg[name]
      if not (isinstance(v, list) and len(v) == n and all(_unit(x) for x in v)):
        raise Refused(f'controls.{name} must be {n} numbers in [-1, 1], not {_show(v)}')
  if 'push_pull' in msg and not _unit(msg['push_pull']):
    raise Refused(f'controls.push_pull must be a number in [-1, 1], not {_show(msg["push_pull"])}')
  if 'grab' in msg and not isinstance(msg['grab'], bool):
    raise Refused(f'controls.grab must be true or false, not {_show(msg["grab"])}')


def _check_judge(msg: dict) -> None:
  if msg.get('verdict') not in VERDICTS:
    raise Refused(f'judge.verdict must be one of {", ".join(VERDICTS)}, '
                  f'not {_show(msg.get("verdict"))}')
  ident = msg.get('id')
  if ident is not None and (not isinstance(ident, int) or isinstance(ident, bool) or ident < 0):
    raise Refused(f'judge.id must be an interaction id (an integer >= 0) or null, '
                  f'not {_show(ident)}')


def parse(data, role: str) -> dict:
  """The checked message from the text of one websocket message; raises Refused saying why."""
  if not isinstance(data, str):
    raise Refused('only text (JSON) messages are accepted')
  try:
    msg = json.loads(data)
  except ValueError as e:
    raise Refused('not JSON') from e
  if not isinstance(msg, dict):
    raise Refused(f'a message must be a JSON object, not {_show(msg)}')
  kind = msg.get('type')
  if not isinstance(kind, str) or kind not in FIELDS:
    raise Refused(f'unknown message type {_show(kind)}')
  extra = sorted(set(msg) - FIELDS[kind] - {'type'})
  if extra:
    raise Refused(f'{kind}: unknown field(s) {", ".join(_show(k) for k in extra[:5])}')
  if role not in SENDERS[kind]:
    raise Refused(f'the {role} may not send {kind}')
  if kind == 'controls':
    _check_controls(msg)
  elif kind == 'say' and not isinstance(msg.get('text'), str):
    raise Refused(f'say.text must be a string, not {_show(msg.get("text"))}')
  elif kind == 'judge':
    _check_judge(msg)
  return msg
