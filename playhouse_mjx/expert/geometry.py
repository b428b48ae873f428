"""Planar geometry of a house for the expert: the room/door graph and way-points through doors,
and a cheap line-of-sight test against furniture footprints. Which room a point is in is
`playhouse_mjx.geometry.room_of` (the rule physics, cameras and judge use), with a fallback.

Everything works on the `House` pytree with fixed shapes (no Python control flow on traced values)
so it can run per env-step inside `jit`/`vmap`. Rooms are cells of a 2x2 grid joined by doors in
shared walls; furniture stands against walls and never in front of a door, so every room's middle
and every door approach are free (the Playhouse's layout promise).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import geometry as geo
from playhouse_mjx.types import House

BIG = 1e6

room_centres = geo.room_centres


def room_of(house: House, p: jax.Array) -> jax.Array:
  """Room slot i32[] of the point p (x, y[, z]) by `geometry.room_of` (half-open cells); the room
  with the nearest centre if p is in none (the expert always plans from some room)."""
  d = jnp.sum((room_centres(house) - p[:2])**2, axis=-1)
  nearest = jnp.argmin(jnp.where(house.room_mask, d, BIG)).astype(jnp.int32)
  r = geo.room_of(house, p)
  return jnp.where(r >= 0, r, nearest)


def room_hops(house: House) -> jax.Array:
  """i32[R, R] number of doors on the shortest path between rooms (BIG-ish when unreachable)."""
  n_room = house.room_rect.shape[0]
  a, b = house.door_rooms[:, 0], house.door_rooms[:, 1]
  ok = house.door_mask & (a >= 0) & (b >= 0)
  adj = jnp.zeros((n_room, n_room), jnp.int32)
  adj = adj.at[jnp.where(ok, a, 0), jnp.where(ok, b, 0)].max(ok.astype(jnp.int32))
  adj = adj.at[jnp.where(ok, b, 0), jnp.where(ok, a, 0)].max(ok.astype(jnp.int32))
  inf = 1000
  dist = jnp.where(adj > 0, 1, inf)
  dist = jnp.where(jnp.eye(n_room, dtype=bool), 0, dist)
  for k in range(n_room):  # Floyd-Warshall over a static, tiny room count
    dist = jnp.minimum(dist, dist[:, k:k + 1] + dist[k:k + 1, :])
  return dist


def next_door_table(house: House) -> jax.Array:
  """i32[R, R]: the door to take from room a to get one room closer to room b (-1 if a == b).

  Precomputed once per episode by the expert's `init`.
  """
  dist = room_hops(house)
  a, b = house.door_rooms[:, 0], house.door_rooms[:, 1]
  ok = house.door_mask & (a >= 0) & (b >= 0)
  a_, b_ = jnp.maximum(a, 0), jnp.maximum(b, 0)
  # Taking door d from room a_[d] lands in b_[d] (and the reverse); good if it shortens the path.
  fwd = ok[:, None] & (dist[b_, :] == dist[a_, :] - 1)  # [D, R_goal], from a_ side
  bwd = ok[:, None] & (dist[a_, :] == dist[b_, :] - 1)  # [D, R_goal], from b_ side
  n_room = house.room_rect.shape[0]
  rooms = jnp.arange(n_room)
  from_room = ((a_[:, None] == rooms[None, :])[:, :, None] & fwd[:, None, :]) | (
      (b_[:, None] == rooms[None, :])[:, :, None] & bwd[:, None, :])  # [D, R_from, R_goal]
  has = jnp.any(from_room, axis=0)
  best = jnp.argmax(from_room, axis=0).astype(jnp.int32)
  return jnp.where(has, best, -1)


def door_normal(house: House, door: jax.Array, room: jax.Array) -> jax.Array:
  """Unit axis vector through door `door`, pointing out of `room` into the other room."""
  other = jnp.where(house.door_rooms[door, 0] == room, house.door_rooms[door, 1],
                    house.door_rooms[door, 0])
  c = room_centres(house)
  v = c[other] - c[room]
  along_x = jnp.abs(v[0]) >= jnp.abs(v[1])
  return jnp.where(along_x,
                   jnp.array([1.0, 0.0]) * jnp.sign(v[0]),
                   jnp.array([0.0, 1.0]) * jnp.sign(v[1]))


def route_waypoint(house: House,
                   next_door: jax.Array,
                   p: jax.Array,
                   goal: jax.Array,
                   approach: float = 0.8,
                   lane: float = 0.22) -> tuple[jax.Array, jax.Array]:
  """Next 2-D way-point from p towards goal: the goal itself in the same room, else the near-side
  approach of the next door, then straight through it once lined up with the doorway.

  Returns (waypoint f32[2], same_room bool[]).
  """
  ra, rb = room_of(house, p), room_of(house, goal)
  same = ra == rb
  d = jnp.maximum(next_door[ra, rb], 0)
  n = door_normal(house, d, ra)
  t = jnp.array([-n[1], n[0]])
  rel = p[:2] - house.door_pos[d]
  lateral, along = jnp.dot(rel, t), jnp.dot(rel, n)
  lined_up = (jnp.abs(lateral) < lane) & (along > -approach - 0.4)
  through = house.door_pos[d] + n * approach
  before = house.door_pos[d] - n * approach
  wp = jnp.where(lined_up, through, before)
  return jnp.where(same | (next_door[ra, rb] < 0), goal[:2], wp), same


def _point_rect_dist(p: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
  """Distance [N] from 2-D point(s) p [..., 2] to rectangles [lo, hi] [N, 2] (0 inside)."""
  return jnp.linalg.norm(p - jnp.clip(p, lo, hi), axis=-1)


def _point_segment_dist(c: jax.Array, p: jax.Array, q: jax.Array) -> jax.Array:
  """Distance [...] from 2-D points c [..., 2] to the segment p->q."""
  d = q - p
  t = jnp.clip(jnp.sum((c - p) * d, -1) / jnp.maximum(jnp.dot(d, d), 1e-12), 0.0, 1.0)
  return jnp.linalg.norm(c - (p + t[..., None] * d), axis=-1)


def segment_hits_boxes(p: jax.Array, q: jax.Array, centre: jax.Array, half: jax.Array,
                       valid: jax.Array, inflate: float) -> jax.Array:
  """bool[]: does the 2-D segment p->q pass within `inflate` of any valid axis-aligned footprint?

  Exact for a round avatar (the footprint grown by a disc, rounded corners): the segment meets
  the footprint (slab test) or one of its ends or one of the footprint's corners is nearer than
  `inflate` to the other shape. Growing the boxes square instead flagged lines past a corner that
  the avatar clears, and the route planner then circled its approach point forever.
  Vectorised over boxes: centre/half f32[N, >=2], valid bool[N].
  """
  p, q = p[:2], q[:2]
  lo, hi = centre[:, :2] - half[:, :2], centre[:, :2] + half[:, :2]
  d = q - p
  safe = jnp.where(jnp.abs(d) < 1e-6, 1e-6, d)
  t1, t2 = (lo - p) / safe, (hi - p) / safe
  tmin = jnp.max(jnp.minimum(t1, t2), axis=-1)
  tmax = jnp.min(jnp.maximum(t1, t2), axis=-1)
  par = jnp.abs(d) < 1e-6
  in_slab = (p[None, :] >= lo) & (p[None, :] <= hi)
  par_out = jnp.any(par[None, :] & ~in_slab, axis=-1)
  crosses = (tmax >= tmin) & (tmin <= 1.0) & (tmax >= 0.0) & ~par_out
  corners = jnp.stack(
      [lo, hi, jnp.stack([lo[:, 0], hi[:, 1]], -1),
       jnp.stack([hi[:, 0], lo[:, 1]], -1)], 1)  # [N, 4, 2]
  near = jnp.minimum(jnp.min(_point_segment_dist(corners, p, q), -1), _point_rect_dist(q, lo, hi))
  # Only footprints entered from outside count: one p already stands within is ignored, so the
  # expert can always walk out of one it brushed against.
  start_in = _point_rect_dist(p, lo, hi) < inflate
  hit = (crosses | (near < inflate)) & ~start_in & valid
  return jnp.any(hit)


def exit_distance(p: jax.Array, u: jax.Array, centre: jax.Array, half: jax.Array) -> jax.Array:
  """Distance along the unit 2-D direction u from p (inside a footprint) to its boundary."""
  lo, hi = centre[:2] - half[:2], centre[:2] + half[:2]
  safe = jnp.where(jnp.abs(u) < 1e-6, 1e-6, u)
  t = jnp.maximum((lo - p[:2]) / safe, (hi - p[:2]) / safe)
  return jnp.maximum(jnp.min(t), 0.0)


def clamp_to_room(house: House, room: jax.Array, p: jax.Array, margin: float) -> jax.Array:
  """Clamp p into room `room`'s rectangle shrunk by margin."""
  r = house.room_rect[room]
  return jnp.stack(
      [jnp.clip(p[0], r[0] + margin, r[2] - margin),
       jnp.clip(p[1], r[1] + margin, r[3] - margin)])
