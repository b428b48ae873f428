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
from playhouse_mjx import geometry as geo
from playhouse_mjx.expert import geometry
from playhouse_mjx.expert.geometry import BIG
from playhouse_mjx.types import House, State

NONE, OBJECT, FURNITURE, SURFACE, ROOM, SETTER = 0, 1, 2, 3, 4, 5
# Relations of a placement.
ON, IN, NEAR, UNDER, HOLD, NEAR_SETTER = 0, 1, 2, 3, 4, 5


def front_dir(house: House, f: jax.Array) -> jax.Array:
  """Axis unit vector out of furniture f's open side (away from the wall its back is against).

  A piece's depth (catalogue size[1]) runs along the wall normal, so the back wall is the nearer
  of the two walls across the footprint's depth axis; square pieces use the nearest wall.
  """
  room = jnp.maximum(house.furn_room[f], 0)
  r = house.room_rect[room]
  c, h = house.furn_center[f], house.furn_half[f]
  gaps = jnp.stack(
      [c[0] - h[0] - r[0], r[2] - (c[0] + h[0]), c[1] - h[1] - r[1],
       r[3] - (c[1] + h[1])])  # west, east, south, north
  depth = jnp.asarray(cat.FURN_SIZE)[jnp.clip(house.furn_kind[f], 0, len(cat.FURN_SIZE) - 1), 1] / 2
  dx, dy = jnp.abs(h[0] - depth), jnp.abs(h[1] - depth)
  square = jnp.abs(h[0] - h[1]) < 0.02
  allow = jnp.where(
      square, jnp.array([True] * 4),
      jnp.where(dx < dy, jnp.array([True, True, False, False]),
                jnp.array([False, False, True, True])))
  dirs = jnp.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
  return dirs[jnp.argmin(jnp.where(allow, gaps, BIG))]


def stand_and_front(house: House, p: jax.Array, f: jax.Array, radius: float, gap: float,
                    floor_dist: float) -> tuple[jax.Array, jax.Array]:
  """(2-D stand point, unit direction it lies in from p) to reach or see the point p.

  In front of furniture f (if f >= 0) at `gap` beyond its footprint plus the avatar radius;
  on the floor, `floor_dist` from p towards the room centre, or turned from that direction by
  the least multiple of 45 degrees that puts the avatar clear of furniture (a stand point
  squeezed against a neighbouring piece is one the route planner cannot reach).
  """
  fs = jnp.maximum(f, 0)
  u_f = front_dir(house, fs)
  exit_d = geometry.exit_distance(p, u_f, house.furn_center[fs], house.furn_half[fs])
  on_furn = p[:2] + u_f * (exit_d + radius + gap)
  room = geometry.room_of(house, p)
  to_c = geometry.room_centres(house)[room] - p[:2]
  n = jnp.linalg.norm(to_c)
  u_c = jnp.where(n > 1e-3, to_c / (n + 1e-6), jnp.array([1.0, 0.0]))
  ang = jnp.array([0.0, 1.0, -1.0, 2.0, -2.0, 3.0, -3.0, 4.0]) * (jnp.pi / 4)
  ca, sa = jnp.cos(ang), jnp.sin(ang)
  dirs = jnp.stack([ca * u_c[0] - sa * u_c[1], sa * u_c[0] + ca * u_c[1]], -1)  # [8, 2]
  cands = p[None, :2] + dirs * jnp.minimum(floor_dist, jnp.maximum(n, 0.5))
  cands = jax.vmap(lambda q: geometry.clamp_to_room(house, room, q, radius + 0.06))(cands)
  ok = spots_free(house, room, cands, radius)
  k = jnp.where(jnp.any(ok), jnp.argmax(ok), 0)
  on_floor, u_c = cands[k], dirs[k]
  q = jnp.where(f >= 0, on_furn, on_floor)
  u = jnp.where(f >= 0, u_f, u_c)
  return geometry.clamp_to_room(house, room, q, radius + 0.05), u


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
      jnp.concatenate([geometry.room_centres(house)[ri],
                       jnp.array([0.6])]),
      jnp.concatenate([state.setter.pos, jnp.array([eye_height * 0.8])]),
  ])
  return pts[jnp.clip(kind, 0, 5)]


def referent_furniture(state: State, kind: jax.Array, idx: jax.Array) -> jax.Array:
  """Furniture slot a referent belongs to (-1 for the floor, rooms and the setter)."""
  house = state.house
  i = jnp.maximum(idx, 0)
  obj_f = geo.furniture_under(house, state.objects.pos[jnp.minimum(i,
                                                                   state.objects.pos.shape[0] - 1)])
  surf_f = house.surf_furn[jnp.minimum(i, house.surf_z.shape[0] - 1)]
  minus = jnp.int32(-1)
  table = jnp.stack([minus, obj_f, i.astype(jnp.int32), surf_f.astype(jnp.int32), minus, minus])
  return table[jnp.clip(kind, 0, 5)]


def heading(quat: jax.Array) -> jax.Array:
  """Heading (yaw) of an object's own x axis; from its y axis (less a quarter turn) when x is
  nearer vertical than y."""
  m = geo.quat_to_mat(quat)
  x, y = m[:, 0], m[:, 1]
  use_x = jnp.linalg.norm(x[:2]) >= jnp.linalg.norm(y[:2])
  return jnp.where(use_x, jnp.arctan2(x[1], x[0]), jnp.arctan2(y[1], y[0]) - jnp.pi / 2)


def snap_heading(yaw: jax.Array, turn: jax.Array) -> jax.Array:
  """The heading of the form turn * pi/2 + k * pi nearest to yaw (turn 0: the object's x axis
  along world x; 1: along world y), so the object turns at most a quarter turn."""
  base = turn.astype(jnp.float32) * (jnp.pi / 2)
  return base + jnp.round((yaw - base) / jnp.pi) * jnp.pi


def nearest_turn(yaw: jax.Array) -> jax.Array:
  """i32[]: the turn (0 or 1) of the axis-aligned heading nearest to yaw."""
  return (jnp.round(yaw / (jnp.pi / 2)).astype(jnp.int32) % 2).astype(jnp.int32)


def ceiling(house: House, p: jax.Array, above: jax.Array) -> tuple[jax.Array, jax.Array]:
  """(height, box) of the lowest static box whose footprint covers p (x, y) and whose bottom is at
  or above `above`: the shelf board over an object on a lower shelf. (BIG, 0) when none."""
  c, h = house.box_center, house.box_half
  over = jnp.all(jnp.abs(p[None, :2] - c[:, :2]) <= h[:, :2], -1) & house.box_mask
  bot = c[:, 2] - h[:, 2]
  z = jnp.where(over & (bot >= above - 0.01), bot, BIG)
  b = jnp.argmin(z)
  return z[b], b.astype(jnp.int32)


def clear_view_distance(house: House, p: jax.Array, top: jax.Array, u: jax.Array, eye_h: float,
                        reach: float) -> jax.Array:
  """Horizontal distance from p along u the eye must stand back so that the ray from the eye to p
  passes below the board over p (0 when nothing is overhead below eye height), capped so p stays
  within reach. Why: on a low bookshelf shelf the board above hides what lies deep in it."""
  ceil_z, b = ceiling(house, p, top)
  e = geometry.exit_distance(p, u, house.box_center[b], house.box_half[b])
  drop = eye_h - p[2]
  need = drop * (e + 0.03) / jnp.maximum(ceil_z - 0.04 - p[2], 0.02) + 0.1
  far = jnp.sqrt(jnp.maximum((reach - 0.15)**2 - drop**2, 0.0))
  return jnp.where(ceil_z < eye_h, jnp.minimum(need, far), 0.0)


def spots_free(house: House, room: jax.Array, spots: jax.Array, radius: float) -> jax.Array:
  """bool[N]: 2-D points where the avatar fits, inside room `room` and off every furniture
  footprint (both with the avatar radius and 5 cm to spare)."""
  r = house.room_rect[jnp.maximum(room, 0)]
  m = radius + 0.05
  in_room = ((spots[:, 0] > r[0] + m) & (spots[:, 0] < r[2] - m) & (spots[:, 1] > r[1] + m) &
             (spots[:, 1] < r[3] - m))
  lo = house.furn_center[None, :, :2] - house.furn_half[None, :, :2] - m
  hi = house.furn_center[None, :, :2] + house.furn_half[None, :, :2] + m
  inside = jnp.all((spots[:, None, :] > lo) & (spots[:, None, :] < hi), -1) & house.furn_mask[None]
  return in_room & ~jnp.any(inside, -1)


def rim_view(house: House, p: jax.Array, f: jax.Array, radius: float, eye_h: float, reach: float,
             gap: float) -> tuple[jax.Array, jax.Array]:
  """(stand point f32[2], direction f32[2] it lies in from p) to see p inside container f over
  its rim. Why: low in a bathtub near the wall the solver faces, a toy is hidden by that wall.

  For each side (front first, then left, right, back) the eye must be near enough that the ray
  from it to p clears the rim's inner edge (d <= (eye_h - z) * e_in / (rim + 3 cm - z)) and p is
  within reach, and far enough that the avatar stands outside (d >= e_out + radius + 7 cm); the
  side with the most slack among those whose stand spot is free (after moving it at most 15 cm
  off a wall) wins (the front on near ties), at the usual distance (e_out + radius + gap)
  clipped into that range.
  """
  u0 = front_dir(house, f)
  dirs = jnp.stack([u0, jnp.array([-u0[1], u0[0]]), jnp.array([u0[1], -u0[0]]), -u0])
  c, h = house.furn_center[f], house.furn_half[f]
  own = (house.surf_furn == f) & house.surf_mask & house.surf_container
  s = jnp.argmax(jnp.where(own, house.surf_z, -BIG))
  r = house.surf_rect[s]
  rc, rh = jnp.stack([r[0] + r[2], r[1] + r[3]]) / 2, jnp.stack([r[2] - r[0], r[3] - r[1]]) / 2
  exit_d = jax.vmap(geometry.exit_distance, in_axes=(None, 0, None, None))
  e_in, e_out = exit_d(p, dirs, rc, rh), exit_d(p, dirs, c, h)
  rim = c[2] + h[2]
  d_max = (eye_h - p[2]) * e_in / jnp.maximum(rim + 0.03 - p[2], 0.02)
  d_min = e_out + radius + 0.07
  d_reach = jnp.sqrt(jnp.maximum((reach - 0.15)**2 - (eye_h - p[2])**2, 0.0))
  d_hi = jnp.minimum(d_max - 0.03, d_reach)
  d = jnp.clip(e_out + radius + gap, d_min, jnp.maximum(d_hi, d_min))
  spots = p[None, :2] + dirs * d[:, None]
  # Off a wall by a little is fine (the ray comes in slightly askew); into it is not.
  room = house.furn_room[f]
  kept = jax.vmap(lambda q: geometry.clamp_to_room(house, room, q, radius + 0.06))(spots)
  ok = spots_free(house, room, kept, radius) & (jnp.linalg.norm(kept - spots, axis=-1) < 0.15)
  spots = kept
  score = jnp.where(ok, d_hi - d_min + 0.1 * (jnp.arange(4) == 0), -BIG)
  k = jnp.argmax(score)
  return spots[k], dirs[k]
