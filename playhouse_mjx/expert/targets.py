"""Where things are for the expert: look points, stand points and drop points of referents.

A referent is (kind, index): an object slot, a furniture slot, a support surface, a room or the
setter. From privileged state we derive the 3-D point to look at, the 2-D point to stand on to
reach or see it (in front of the furniture it belongs to, on the room side), and, for placing, the
3-D point to release a held object above so that it comes to rest in the asked relation.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import catalogue as cat
from playhouse_mjx.expert import geometry
from playhouse_mjx.expert.geometry import BIG
from playhouse_mjx.types import House, State

NONE, OBJECT, FURNITURE, SURFACE, ROOM, SETTER = 0, 1, 2, 3, 4, 5
# Relations of a placement.
ON, IN, NEAR, UNDER, HOLD, NEAR_SETTER = 0, 1, 2, 3, 4, 5


def furniture_under(house: House, p: jax.Array, margin: float = 0.02) -> jax.Array:
  """Furniture slot whose footprint contains p (x, y) and whose bottom is below p's z; -1 if none.

  The smallest such footprint wins (a box on a table belongs to the box).
  """
  c, h = house.furn_center, house.furn_half
  inside = (jnp.all(jnp.abs(p[None, :2] - c[:, :2]) <= h[:, :2] + margin, axis=-1)
            & (p[2] >= c[:, 2] - h[:, 2] - 0.05) & house.furn_mask)
  area = jnp.where(inside, h[:, 0] * h[:, 1], geometry.BIG)
  f = jnp.argmin(area).astype(jnp.int32)
  return jnp.where(jnp.any(inside), f, -1)


def front_dir(house: House, f: jax.Array) -> jax.Array:
  """Axis unit vector out of furniture f's open side (away from the wall its back is against).

  A piece's depth (catalogue size[1]) runs along the wall normal, so the back wall is the nearer
  of the two walls across the footprint's depth axis; square pieces use the nearest wall.
  """
  room = jnp.maximum(house.furn_room[f], 0)
  r = house.room_rect[room]
  c, h = house.furn_center[f], house.furn_half[f]
  gaps = jnp.stack([c[0] - h[0] - r[0], r[2] - (c[0] + h[0]),
                    c[1] - h[1] - r[1], r[3] - (c[1] + h[1])])  # west, east, south, north
  depth = jnp.asarray(cat.FURN_SIZE)[jnp.clip(house.furn_kind[f], 0, len(cat.FURN_SIZE) - 1), 1] / 2
  dx, dy = jnp.abs(h[0] - depth), jnp.abs(h[1] - depth)
  square = jnp.abs(h[0] - h[1]) < 0.02
  allow = jnp.where(square, jnp.array([True] * 4),
                    jnp.where(dx < dy, jnp.array([True, True, False, False]),
                              jnp.array([False, False, True, True])))
  dirs = jnp.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
  return dirs[jnp.argmin(jnp.where(allow, gaps, BIG))]


def stand_and_front(house: House, p: jax.Array, f: jax.Array, radius: float, gap: float,
                    floor_dist: float) -> tuple[jax.Array, jax.Array]:
  """(2-D stand point, unit direction it lies in from p) to reach or see the point p.

  In front of furniture f (if f >= 0) at `gap` beyond its footprint plus the avatar radius;
  on the floor, `floor_dist` from p towards the room centre.
  """
  fs = jnp.maximum(f, 0)
  u_f = front_dir(house, fs)
  exit_d = geometry.exit_distance(p, u_f, house.furn_center[fs], house.furn_half[fs])
  on_furn = p[:2] + u_f * (exit_d + radius + gap)
  room = geometry.room_of(house, p)
  to_c = geometry.room_centres(house)[room] - p[:2]
  n = jnp.linalg.norm(to_c)
  u_c = jnp.where(n > 1e-3, to_c / (n + 1e-6), jnp.array([1.0, 0.0]))
  on_floor = p[:2] + u_c * jnp.minimum(floor_dist, jnp.maximum(n, 0.5))
  q = jnp.where(f >= 0, on_furn, on_floor)
  u = jnp.where(f >= 0, u_f, u_c)
  return geometry.clamp_to_room(house, room, q, radius + 0.05), u


def stand_near(house: House, p: jax.Array, f: jax.Array, radius: float, gap: float,
               floor_dist: float) -> jax.Array:
  """The stand point of `stand_and_front`."""
  return stand_and_front(house, p, f, radius, gap, floor_dist)[0]


def top_surface(house: House, f: jax.Array, container: jax.Array) -> jax.Array:
  """Highest valid support surface of furniture f that is (container=True) or is not a container
  inside; the highest surface of f of any kind when it has none of that kind."""
  own = (house.surf_furn == f) & house.surf_mask
  match = own & (house.surf_container == container)
  pick = jnp.where(jnp.any(match), match, own)
  return jnp.argmax(jnp.where(pick, house.surf_z, -geometry.BIG)).astype(jnp.int32)


def surface_point(house: House, s: jax.Array) -> jax.Array:
  """Centre of support surface s at its height."""
  r = house.surf_rect[s]
  return jnp.stack([(r[0] + r[2]) * 0.5, (r[1] + r[3]) * 0.5, house.surf_z[s]])


def look_point(state: State, kind: jax.Array, idx: jax.Array, eye_height: float) -> jax.Array:
  """3-D point to look at for a referent."""
  house, objs = state.house, state.objects
  i = jnp.maximum(idx, 0)
  fi = jnp.minimum(i, house.furn_center.shape[0] - 1)
  si = jnp.minimum(i, house.surf_z.shape[0] - 1)
  ri = jnp.minimum(i, house.room_rect.shape[0] - 1)
  oi = jnp.minimum(i, objs.pos.shape[0] - 1)
  fc = house.furn_center[fi]
  pts = jnp.stack([
      jnp.array([0.0, 0.0, eye_height]),
      objs.pos[oi],
      fc + jnp.array([0.0, 0.0, 1.0]) * house.furn_half[fi, 2] * 0.5,
      surface_point(house, si),
      jnp.concatenate([geometry.room_centres(house)[ri], jnp.array([0.6])]),
      jnp.concatenate([state.setter.pos, jnp.array([eye_height * 0.8])]),
  ])
  return pts[jnp.clip(kind, 0, 5)]


def referent_furniture(state: State, kind: jax.Array, idx: jax.Array) -> jax.Array:
  """Furniture slot a referent belongs to (-1 for the floor, rooms and the setter)."""
  house = state.house
  i = jnp.maximum(idx, 0)
  obj_f = furniture_under(house, state.objects.pos[jnp.minimum(i, state.objects.pos.shape[0] - 1)])
  surf_f = house.surf_furn[jnp.minimum(i, house.surf_z.shape[0] - 1)]
  minus = jnp.int32(-1)
  table = jnp.stack([minus, obj_f, i.astype(jnp.int32), surf_f.astype(jnp.int32), minus, minus])
  return table[jnp.clip(kind, 0, 5)]


def free_spot(house: House, objects, s: jax.Array, foot: jax.Array, skip: jax.Array) -> jax.Array:
  """The point (x, y) of surface s, among a 3x3 grid shrunk by the object's footprint `foot`,
  with the most room from the objects already there (so a drop lands on the surface, not on top
  of another object). `skip` = the slot being placed (ignored)."""
  r = house.surf_rect[s]
  m = foot + 0.02
  lo = jnp.stack([r[0] + m, r[1] + m])
  hi = jnp.maximum(jnp.stack([r[2] - m, r[3] - m]), lo)
  f = jnp.array([0.5, 0.0, 1.0])  # centre first, so ties keep the middle
  cand = lo[None, :] + (hi - lo)[None, :] * jnp.stack(
      jnp.meshgrid(f, f, indexing='ij'), -1).reshape(9, 2)
  o_foot = jnp.max(objects.half[:, :2], axis=-1)
  other = objects.mask & (jnp.arange(objects.pos.shape[0]) != skip)
  gap = (jnp.linalg.norm(cand[:, None, :] - objects.pos[None, :, :2], axis=-1)
         - o_foot[None, :] - foot)
  gap = jnp.where(other[None, :], gap, BIG)
  return cand[jnp.argmax(jnp.min(gap, axis=1))]
