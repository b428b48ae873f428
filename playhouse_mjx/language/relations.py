"""Geometric relations on privileged state (pure jnp over `types`), shared by setter, judge, expert.

Conventions: an object "rests on" the support surface whose rectangle contains its centre (x, y)
and whose height is within `SURF_TOL` of the object's bottom (the highest such); it is "in" a
furniture piece when that surface is a container inside (`House.surf_container`), "on" it
otherwise. "under" = centre inside the furniture's footprint and top below its lowest elevated
surface. "near" = horizontal centre distance <= `NEAR_DIST` (to a furniture piece: distance to its
footprint). "in room r" = `geometry.room_of` (half-open room cells: a point on a shared wall or door
line belongs to the room on its +x / +y side). All functions take one house (no batch axis); vmap
them for batches.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import geometry as geo
from playhouse_mjx import types
# The one definition of each (re-exported for the setter and judge): closed rectangles, half-open
# room cells (see geometry.py).
from playhouse_mjx.geometry import dist_to_rect, in_rect, room_of  # noqa: F401

SURF_TOL = 0.12  # m: bottom of an object may sit this far above/below its surface
NEAR_DIST = 1.0  # m
UNDER_MIN_HEIGHT = 0.3  # m: furniture needs a surface at least this high to have an "under"
REL_ON, REL_IN, REL_NEAR, REL_UNDER = 0, 1, 2, 3


def world_half(objects: types.Objects) -> jax.Array:
  """World-frame half extents [O, 3] of each object's rotated bounding box."""
  return geo.world_half(objects.quat, objects.half)


def support_surface(house: types.House, objects: types.Objects) -> jax.Array:
  """Surface slot each object rests on (i32[O], -1 if none / unused slot)."""
  bottom = objects.pos[:, 2] - world_half(objects)[:, 2]
  inside = in_rect(objects.pos[:, None, :2], house.surf_rect) & house.surf_mask
  ok = inside & (jnp.abs(house.surf_z[None, :] - bottom[:, None]) <= SURF_TOL)
  score = jnp.where(ok, house.surf_z[None, :], -jnp.inf)
  s = jnp.argmax(score, -1)
  return jnp.where(ok.any(-1) & objects.mask, s, -1).astype(jnp.int32)


def support_furniture(house: types.House, objects: types.Objects):
  """(furniture slot or -1 for floor/none, is-container) of each object's support surface."""
  s = support_surface(house, objects)
  furn = jnp.where(s >= 0, house.surf_furn[jnp.maximum(s, 0)], -1)
  cont = jnp.where(s >= 0, house.surf_container[jnp.maximum(s, 0)], False)
  return furn.astype(jnp.int32), cont


def on_furniture(house, objects, furn) -> jax.Array:
  """bool[O]: object rests on a non-container surface of furniture slot `furn`."""
  f, cont = support_furniture(house, objects)
  return (f == furn) & ~cont & (furn >= 0)


def in_furniture(house, objects, furn) -> jax.Array:
  """bool[O]: object rests inside a container surface of furniture slot `furn`."""
  f, cont = support_furniture(house, objects)
  return (f == furn) & cont & (furn >= 0)


def footprint(house: types.House, furn) -> jax.Array:
  """(x0, y0, x1, y1) of a furniture slot's bounding box."""
  c, h = house.furn_center[furn], house.furn_half[furn]
  return jnp.stack([c[0] - h[0], c[1] - h[1], c[0] + h[0], c[1] + h[1]])


def under_height(house: types.House, furn) -> jax.Array:
  """Height of the lowest elevated (>= UNDER_MIN_HEIGHT) surface of a furniture slot (inf if none)."""
  ok = house.surf_mask & (house.surf_furn == furn) & (house.surf_z >= UNDER_MIN_HEIGHT)
  return jnp.min(jnp.where(ok, house.surf_z, jnp.inf))


def under_furniture(house, objects, furn) -> jax.Array:
  """bool[O]: object's centre inside the footprint of `furn` and its top below the lowest surface."""
  top = objects.pos[:, 2] + world_half(objects)[:, 2]
  inside = in_rect(objects.pos[:, :2], footprint(house, furn)[None, :])
  return inside & (top <= under_height(house, furn) - 0.02) & objects.mask & (furn >= 0)


def near_point(objects, xy, dist: float = NEAR_DIST) -> jax.Array:
  """bool[O]: horizontal centre distance to xy [2] <= dist."""
  return jnp.linalg.norm(objects.pos[:, :2] - xy, axis=-1) <= dist


def near_furniture(house, objects, furn, dist: float = NEAR_DIST) -> jax.Array:
  """bool[O]: horizontal distance from the object's centre to the furniture footprint <= dist."""
  return dist_to_rect(objects.pos[:, :2], footprint(house, furn)) <= dist


def relation_holds(house, objects, obj, rel, obj2, furn) -> jax.Array:
  """bool[]: object slot `obj` stands in relation `rel` to `furn` (on/in/under) or `obj2`/`furn` (near)."""
  on = on_furniture(house, objects, furn)[obj]
  inn = in_furniture(house, objects, furn)[obj]
  near_o = near_point(objects, objects.pos[jnp.maximum(obj2, 0), :2])[obj] & (obj2 >= 0) & (obj2
                                                                                            != obj)
  near_f = near_furniture(house, objects, jnp.maximum(furn, 0))[obj] & (furn >= 0)
  under = under_furniture(house, objects, jnp.maximum(furn, 0))[obj]
  near = jnp.where(obj2 >= 0, near_o, near_f)
  return jnp.select([rel == REL_ON, rel == REL_IN, rel == REL_NEAR, rel == REL_UNDER],
                    [on, inn, near, under], False) & (obj >= 0)


def in_room(house, objects, room) -> jax.Array:
  """bool[O]: object centre inside room slot `room`."""
  return (room_of(house, objects.pos[:, :2]) == room) & objects.mask


def furniture_objects(house, objects, furn) -> jax.Array:
  """bool[O]: objects on or in furniture slot `furn`."""
  f, _ = support_furniture(house, objects)
  return (f == furn) & (furn >= 0) & objects.mask
