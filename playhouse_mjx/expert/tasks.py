"""What the current instruction asks of the expert, decoded from `Game.prompt` / `Game.args`.

Argument layout: `playhouse_mjx.language.prompts` (module docstring). A `Task` says which object to
fetch (if any), where it must end up (a referent and a relation), and what to look at (go /
questions). Pure and fixed-shape, so it can be recomputed every step.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from playhouse_mjx.expert import targets as T
from playhouse_mjx.language import prompts as P
from playhouse_mjx.language import relations as R
from playhouse_mjx.types import State

# What the expert does for a prompt.
IDLE, GO, FETCH_PLACE, LIFT, SHOW, ANSWER, CLEAR = 0, 1, 2, 3, 4, 5, 6


@struct.dataclass
class Task:
  mode: jax.Array  # i32[]  one of IDLE .. CLEAR
  obj: jax.Array  # i32[]  object slot to fetch, -1 none
  ref_kind: jax.Array  # i32[]  referent to go to / look at / place relative to (targets.NONE ..)
  ref_idx: jax.Array  # i32[]
  rel: jax.Array  # i32[]  targets.ON .. NEAR_SETTER for placements
  scan: jax.Array  # bool[]  look around (a room or the whole house) instead of at one point


def _pid(name: str) -> int:
  return P.PROMPT_ID[name]


def first_match(state: State, cat: jax.Array, col: jax.Array, room: jax.Array) -> jax.Array:
  """First object slot of category cat (and colour col if >= 0, room if >= 0); -1 if none."""
  objs = state.objects
  ok = objs.mask & (objs.category == cat) & ((col < 0) | (objs.colour == col))
  ok = ok & ((room < 0) | R.in_room(state.house, objs, room))
  return jnp.where(jnp.any(ok), jnp.argmax(ok), -1).astype(jnp.int32)


def object_on(state: State, furn: jax.Array) -> jax.Array:
  """First object slot resting on/in furniture furn and not held, -1 if none (for clear)."""
  held = jnp.arange(state.objects.pos.shape[0]) == state.solver.held
  ok = R.furniture_objects(state.house, state.objects, furn) & ~held
  return jnp.where(jnp.any(ok), jnp.argmax(ok), -1).astype(jnp.int32)


def decode(state: State) -> Task:
  """The task for the instruction in `state.game` (mode IDLE when none is active)."""
  g = state.game
  a = g.args
  p = g.prompt
  i32 = lambda x: jnp.asarray(x, jnp.int32)
  m1 = i32(-1)

  # go: exactly one of obj / furn / room.
  go_kind = jnp.where(a[0] >= 0, T.OBJECT, jnp.where(a[2] >= 0, T.FURNITURE, T.ROOM))
  go_idx = jnp.where(a[0] >= 0, a[0], jnp.where(a[2] >= 0, a[2], a[3]))
  # position: near obj2 or furn; on/in/under furn.
  pos_kind = jnp.where(a[1] >= 0, T.OBJECT, T.FURNITURE)
  pos_idx = jnp.where(a[1] >= 0, a[1], a[2])
  rel = jnp.clip(a[3], 0, 3)  # RELATIONS order == targets ON, IN, NEAR, UNDER
  # count / exist: look at a matching object when there is one, else scan the place.
  cnt_room = a[3]
  match = first_match(state, a[0], a[1], jnp.where(p == _pid('count'), cnt_room, a[3]))
  on_furn = jnp.where(p == _pid('exist'), a[2], -1)
  on_it = R.furniture_objects(state.house, state.objects, on_furn)
  match_on = jnp.argmax(on_it & (state.objects.category == a[0]) &
                        ((a[1] < 0) | (state.objects.colour == a[1]))).astype(jnp.int32)
  match_on = jnp.where(
      jnp.any(on_it & (state.objects.category == a[0]) &
              ((a[1] < 0) | (state.objects.colour == a[1]))), match_on, -1)
  match = jnp.where(on_furn >= 0, match_on, match)
  q_kind = jnp.where(match >= 0, T.OBJECT,
                     jnp.where(on_furn >= 0, T.FURNITURE, jnp.where(a[3] >= 0, T.ROOM, T.NONE)))
  q_idx = jnp.where(match >= 0, match, jnp.where(on_furn >= 0, on_furn, a[3]))
  # count: several may match; scanning the room shows them all (house-wide: look at one).
  count_scan = (p == _pid('count')) & (a[3] >= 0)
  # clear: the object in hand while one is carried off (object_on leaves the held one out, so
  # without this the expert let go of every object it picked up: it dropped back on the furniture
  # whenever the hold point was over it, gate default seed 0 games 5, 17, 20), else the next one
  # still on the furniture.
  clear_obj = jnp.where(state.solver.held >= 0, state.solver.held, object_on(state, a[2]))

  table = {  # prompt -> (mode, obj, ref_kind, ref_idx, rel, scan)
      'go': (GO, m1, go_kind, go_idx, T.NEAR, go_kind == T.ROOM),
      'lift': (LIFT, a[0], T.OBJECT, a[0], T.HOLD, False),
      'position': (FETCH_PLACE, a[0], pos_kind, pos_idx, rel, False),
      'bring': (FETCH_PLACE, a[0], T.SETTER, m1, T.NEAR_SETTER, False),
      'together': (FETCH_PLACE, a[0], T.OBJECT, a[1], T.NEAR, False),
      'show': (SHOW, a[0], T.SETTER, m1, T.HOLD, False),
      'clear': (CLEAR, clear_obj, T.FURNITURE, a[2], T.NEAR, False),
      'color': (ANSWER, m1, T.OBJECT, a[0], T.NEAR, False),
      'count': (ANSWER, m1, jnp.where(count_scan, T.ROOM, q_kind),
                jnp.where(count_scan, a[3], q_idx), T.NEAR, count_scan),
      'exist': (ANSWER, m1, q_kind, q_idx, T.NEAR, q_kind == T.ROOM),
      'where': (ANSWER, m1, T.OBJECT, a[0], T.NEAR, False),
      'what_on': (ANSWER, m1, T.FURNITURE, a[2], T.NEAR, False),
  }
  rows = [table[name] for name in P.PROMPTS]
  cols = [jnp.stack([jnp.asarray(r[c]).astype(jnp.int32) for r in rows]) for c in range(6)]
  k = jnp.clip(p, 0, len(P.PROMPTS) - 1)
  active = p >= 0
  return Task(mode=jnp.where(active, cols[0][k], IDLE),
              obj=jnp.where(active, cols[1][k], -1),
              ref_kind=cols[2][k],
              ref_idx=cols[3][k],
              rel=cols[4][k],
              scan=cols[5][k].astype(bool))
