"""A human setter's sentence -> (prompt, args, answer, accept) that the scripted expert can act on.

The expert reads privileged `Game.prompt` / `Game.args` (layout: language/prompts.py), not words,
so a person's free text is grounded here, on the host, against the house's facts: the prompt type
from keywords ("what colour", "how many", "put ... on", "bring", ...), referents from category,
colour, furniture-kind and room names (longest match first, "the red duck in the kitchen" narrows
by room, "... on the table" by support). Several matches -> the one nearest the solver, with a
note. Nothing groundable -> prompt -1 (the expert waits) and a note saying why; an agent solver
reads only the tokens, so it is unaffected. Answers for questions come from the same facts, as the
scripted setter computes them, so the scripted judge can score the expert's (or agent's) reply.
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np

from playhouse_mjx.language import names
from playhouse_mjx.language import prompts as P

REL_WORDS = (('on top of', 0), ('onto', 0), ('on', 0), ('into', 1), ('inside', 1), ('in', 1),
             ('next to', 2), ('close to', 2), ('beside', 2), ('near', 2), ('by', 2),
             ('underneath', 3), ('under', 3), ('below', 3), ('beneath', 3))
# Ordered rules: first match wins. Each is (prompt, regex on the normalised text).
RULES = (
    ('color', r'\bcolou?r\b'),
    ('count', r'\bhow many\b|\bcount\b|\bnumber of\b'),
    ('what_on', r'\bwhat\b.*\b(on|in)\b|\bname something\b'),
    ('where', r'\bwhere\b'),
    ('exist',
     r'\bis there\b|\bare there\b|\bdo we have\b|\bdoes\b.*\bhave\b|\bcan you (find|see) an?\b'),
    ('together', r'\btogether\b|\bside by side\b|\bgroup\b'),
    ('clear', r'\bclear\b|\bempty\b|\btidy\b|\beverything off\b|\ball the things off\b'),
    ('bring', r'\bbring\b|\bgive me\b|\bfetch\b|\bget me\b|\bcome here with\b'),
    ('show', r'\bshow\b|\blet me see\b|\bhold\b.*\bup\b'),
    ('position', r'\b(put|place|set|drop|move)\b.*\b(on|onto|in|into|inside|near|next to|beside|by|'
     r'close to|under|underneath|below|beneath)\b'),
    ('lift', r'\blift\b|\bpick\b|\bgrab\b|\braise\b|\bhold\b'),
    ('go', r'\bgo\b|\bwalk\b|\bhead\b|\bmove\b|\bapproach\b|\benter\b|\bget close\b|\bfind\b'),
)


@dataclasses.dataclass
class Grounded:
  prompt: int  # index into prompts.PROMPTS, -1 = not understood
  args: list  # 4 ints (-1 unused)
  answer: int  # answer id for questions, -1 otherwise
  accept: list  # 4 accepted answer ids (-1 unused)
  kind: str  # prompt name, or 'other'
  note: str  # '' or why/how it was grounded


def _norm(text: str) -> list[str]:
  text = text.lower().replace('colour', 'colour').replace("what's",
                                                          'what is').replace("where's", 'where is')
  return re.sub(r"[^a-z0-9' ]+", ' ', text).split()


def _vocab():
  """(phrase tokens, type, value), longest phrases first, for every name the house can hold."""
  out = []
  for i, w in enumerate(names.OBJECT_NAMES):
    out += [(tuple(w.split()), 'cat', i), (tuple(P.plural(w).split()), 'cat', i)]
  for i, w in enumerate(names.COLOUR_NAMES):
    out += [((w,), 'col', i)] + [
        ((s,), 'col', i) for s in names.COLOUR_SYNONYMS.get(w, ()) if s not in names.COLOUR_NAMES
    ]
  for i, w in enumerate(names.FURNITURE_NAMES):
    out += [(tuple(w.split()), 'furn', i), (tuple(P.plural(w).split()), 'furn', i)]
  for i, (w, short) in enumerate(zip(names.ROOM_WORDS, names.ROOM_NAMES)):
    out += [(tuple(w.split()), 'room', i)] + ([((short,), 'room', i)] if short != w else [])
  return sorted(out, key=lambda x: -len(x[0]))


VOCAB = _vocab()


def mentions(words: list[str]) -> list[tuple[int, int, str, int]]:
  """Non-overlapping (start, end, type, value) name mentions, left to right, longest first."""
  taken = [False] * len(words)
  found = []
  for phrase, typ, val in VOCAB:
    n = len(phrase)
    for s in range(len(words) - n + 1):
      if tuple(words[s:s + n]) == phrase and not any(taken[s:s + n]):
        found.append((s, s + n, typ, val))
        for j in range(s, s + n):
          taken[j] = True
  return sorted(found)


def scene_facts(state) -> dict | None:
  """Numpy facts of one (unbatched) env state the grounder needs; None for a house-less fake env."""
  if getattr(state, 'house', None) is None or getattr(state, 'objects', None) is None:
    return None
  import jax  # pylint: disable=g-import-not-at-top
  from playhouse_mjx.language import setter  # pylint: disable=g-import-not-at-top
  sc = _scene_fn()(state)
  h, ob = state.house, state.objects
  f = jax.device_get({
      'cat': ob.category,
      'col': ob.colour,
      'pos': ob.pos,
      'active': sc['active'],
      'room': sc['room'],
      'rtype': sc['rtype'],
      'furn': sc['furn'],
      'cont': sc['cont'],
      'fkind': sc['fkind'],
      'furn_kind': h.furn_kind,
      'furn_col': h.furn_colour,
      'furn_mask': h.furn_mask,
      'furn_rtype': sc['f_rtype'],
      'furn_center': h.furn_center,
      'room_type': h.room_type,
      'room_mask': h.room_mask,
      'solver_pos': state.solver.pos
  })
  del setter
  return {k: np.asarray(v) for k, v in f.items()}


_SCENE = []


def _scene_fn():
  if not _SCENE:
    import jax  # pylint: disable=g-import-not-at-top
    from playhouse_mjx.language import setter  # pylint: disable=g-import-not-at-top
    _SCENE.append(jax.jit(setter.scene))
  return _SCENE[0]


def _answer_offsets():
  off = P.ANSWER_OFFSET
  return off['colour'], off['number'], P.answer_id('yes', 1), P.answer_id('no', 0), off['object'], \
      off['place'], off['place'] + len(names.FURNITURE_NAMES)


class _Phrase:
  """The referent named in a span of mentions: an object, a piece of furniture or a room."""

  def __init__(self, ms):
    self.ms = ms

  def first(self, typ):
    return next((m for m in self.ms if m[2] == typ), None)

  def colour_before(self, m):
    prev = [x for x in self.ms if x[1] == m[0] or x[1] == m[0] - 1]
    return next((x[3] for x in prev if x[2] == 'col'), -1)

  def after(self, m, typ):
    return next((x for x in self.ms if x[0] > m[0] and x[2] == typ), None)


def _pick(mask, pos, solver_pos, what):
  idx = np.flatnonzero(mask)
  if idx.size == 0:
    return -1, f'I see no {what} here'
  if idx.size == 1:
    return int(idx[0]), ''
  d = np.linalg.norm(pos[idx, :2] - solver_pos[None], axis=-1)
  return int(
      idx[np.argmin(d)]), f'{idx.size} things match "{what}"; taking the nearest to the solver'


def _object(ph: _Phrase, f, exclude=-1):
  m = ph.first('cat')
  if m is None:
    return -1, 'no object named'
  cat, col = m[3], ph.colour_before(m)
  mask = f['active'] & (f['cat'] == cat) & (np.arange(f['cat'].shape[0]) != exclude)
  if col >= 0:
    mask &= f['col'] == col
  room, furn = ph.after(m, 'room'), ph.after(m, 'furn')
  if room is not None:
    mask &= f['rtype'] == room[3]
  if furn is not None:
    mask &= f['fkind'] == furn[3]
  what = ' '.join(
      x for x in [names.COLOUR_NAMES[col] if col >= 0 else '', names.OBJECT_NAMES[cat]] if x)
  return _pick(mask, f['pos'], f['solver_pos'], what)


def _furniture(ph: _Phrase, f):
  m = ph.first('furn')
  if m is None:
    return -1, 'no furniture named'
  mask = f['furn_mask'] & (f['furn_kind'] == m[3])
  col = ph.colour_before(m)
  if col >= 0:
    mask &= f['furn_col'] == col
  room = ph.after(m, 'room')
  if room is not None:
    mask &= f['furn_rtype'] == room[3]
  return _pick(mask, f['furn_center'], f['solver_pos'], names.FURNITURE_NAMES[m[3]])


def _room(ph: _Phrase, f):
  m = ph.first('room')
  if m is None:
    return -1, 'no room named'
  idx = np.flatnonzero(f['room_mask'] & (f['room_type'] == m[3]))
  if idx.size == 0:
    return -1, f'this house has no {names.ROOM_WORDS[m[3]]}'
  return int(idx[0]), ''


def _rel_split(words, ms, start):
  """First relation word after token `start` -> (relation id, its token index) or (None, None)."""
  for i in range(start, len(words)):
    for phrase, rid in REL_WORDS:
      p = phrase.split()
      if words[i:i + len(p)] == p and not any(m[0] <= i < m[1] for m in ms):
        return rid, i + len(p)
  return None, None


def prompt_kind(words: list[str]) -> str:
  text = ' '.join(words)
  for name, pat in RULES:
    if re.search(pat, text):
      return name
  return 'other'


def ground(text: str, facts: dict | None) -> Grounded:
  """Ground `text` in the house described by `facts` (see `scene_facts`); never raises."""
  words = _norm(text)
  kind = prompt_kind(words)
  none = lambda note, k=kind: Grounded(-1, [-1] * 4, -1, [-1] * 4, k, note)
  if kind == 'other':
    return none('could not tell what kind of instruction or question this is')
  if facts is None:
    return none('this environment has no house facts to ground words in')
  try:
    g = _ground(kind, words, facts) or none('could not ground it')
  except Exception as e:  # pylint: disable=broad-except  (bad input must never break a session)
    g = none(f'could not ground it ({type(e).__name__})')
  if g.prompt < 0:
    g.note = f'{g.note}; in this house: {describe(facts)}'
  return g


def describe(facts: dict, limit: int = 8) -> str:
  """A short list of what the house holds ('red duck, blue cup, ...; table, sofa; kitchen')."""
  objs = []
  for i in np.flatnonzero(facts['active']):
    w = f"{names.COLOUR_NAMES[facts['col'][i]]} {names.OBJECT_NAMES[facts['cat'][i]]}"
    if w not in objs:
      objs.append(w)
  furn = sorted({names.FURNITURE_NAMES[k] for k in facts['furn_kind'][facts['furn_mask']]})
  rooms = sorted({names.ROOM_WORDS[k] for k in facts['room_type'][facts['room_mask']]})
  more = ' ...' if len(objs) > limit else ''
  return f"{', '.join(objs[:limit])}{more}; {', '.join(furn)}; {', '.join(rooms)}"


def _ground(kind: str, words: list[str], f: dict) -> Grounded | None:
  a_col, a_num, a_yes, a_no, a_obj, a_furn, a_room = _answer_offsets()
  ms = mentions(words)
  ph = _Phrase(ms)
  pid = P.PROMPT_ID[kind]
  out = lambda args, ans=-1, acc=(-1, -1, -1, -1), note='': Grounded(
      pid, [int(x) for x in args], int(ans), [int(x) for x in acc], kind, note)
  fail = lambda note: Grounded(-1, [-1] * 4, -1, [-1] * 4, kind, note)
  if kind in ('lift', 'bring', 'show', 'color', 'where'):
    o, note = _object(ph, f)
    if o < 0:
      return fail(note)
    if kind == 'color':
      ans = a_col + int(f['col'][o])
      return out([o, -1, -1, -1], ans, (ans, -1, -1, -1), note)
    if kind == 'where':
      a_f = a_furn + int(f['fkind'][o]) if f['furn'][o] >= 0 else -1
      a_r = a_room + int(f['rtype'][o]) if f['rtype'][o] >= 0 else -1
      acc = [x for x in (a_f, a_r) if x >= 0] + [-1, -1]
      return out([o, -1, -1, -1], acc[0], acc[:2] + [-1, -1], note)
    return out([o, -1, -1, -1], note=note)
  if kind == 'go':
    cands = [m for m in ms if m[2] in ('cat', 'furn', 'room')]
    if not cands:
      return fail('say where to go: an object, a piece of furniture or a room')
    typ = cands[0][2]
    if typ == 'cat':
      o, note = _object(ph, f)
      return out([o, -1, -1, -1], note=note) if o >= 0 else fail(note)
    if typ == 'furn':
      fu, note = _furniture(ph, f)
      return out([-1, -1, fu, -1], note=note) if fu >= 0 else fail(note)
    r, note = _room(ph, f)
    return out([-1, -1, -1, r], note=note) if r >= 0 else fail(note)
  if kind in ('position', 'together'):
    first = ph.first('cat')
    if first is None:
      return fail('name the object to move')
    if kind == 'together':
      rid, cut = None, first[1]
    else:
      rid, cut = _rel_split(words, ms, first[1])
      if rid is None:
        return fail('say where to put it (on / in / near / under something)')
    left = _Phrase([m for m in ms if m[0] < cut])
    right = _Phrase([m for m in ms if m[0] >= cut])
    o, note = _object(left, f)
    if o < 0:
      return fail(note)
    if kind == 'together' or (rid == 2 and right.first('cat') is not None):
      o2, note2 = _object(right, f, exclude=o)
      if o2 < 0:
        return fail(note2)
      args = [o, o2, -1, -1] if kind == 'together' else [o, o2, -1, rid]
      return out(args, note='; '.join(x for x in (note, note2) if x))
    fu, note2 = _furniture(right, f)
    if fu < 0:
      return fail(note2)
    return out([o, -1, fu, rid], note='; '.join(x for x in (note, note2) if x))
  if kind in ('clear', 'what_on'):
    fu, note = _furniture(ph, f)
    if fu < 0:
      return fail(note)
    if kind == 'clear':
      return out([-1, -1, fu, -1], note=note)
    on = np.flatnonzero(f['active'] & (f['furn'] == fu))[:4]
    acc = [a_obj + int(f['cat'][i]) for i in on] + [-1] * (4 - len(on))
    return out([-1, -1, fu, -1], acc[0], acc, note)
  if kind in ('count', 'exist'):
    m = ph.first('cat')
    if m is None:
      return fail('name the kind of thing to look for')
    cat, col = m[3], ph.colour_before(m)
    match = f['active'] & (f['cat'] == cat) & ((col < 0) | (f['col'] == col))
    room_slot, fu = -1, -1
    if ph.after(m, 'room') is not None:
      room_slot, note = _room(_Phrase([x for x in ms if x[0] > m[0]]), f)
      if room_slot < 0:
        return fail(note)
      match &= f['room'] == room_slot
    if kind == 'exist' and ph.after(m, 'furn') is not None:
      fu, note = _furniture(_Phrase([x for x in ms if x[0] > m[0]]), f)
      if fu < 0:
        return fail(note)
      match &= f['furn'] == fu
    if kind == 'count':
      ans = a_num + min(int(match.sum()), names.MAX_COUNT)
      return out([cat, col, -1, room_slot], ans, (ans, -1, -1, -1))
    ans = a_yes if match.any() else a_no
    return out([cat, col, fu, room_slot], ans, (ans, -1, -1, -1))
  return None
