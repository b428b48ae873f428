"""The house's geometry, written once: rotations, rectangles, rooms and ray tests (pure jnp).

Physics, the cameras, the judge's relations and the expert all use these functions, so "inside a
rectangle", "which room" and "where a ray first hits" mean one thing everywhere.

Edge rules (the choices that used to differ between modules):
- `in_rect` is closed: a point on a rectangle's edge is inside it (surfaces, footprints; an
  object centred on a table's edge is on the table).
- Rooms are half-open cells [x0, x1) x [y0, y1): rooms tile a 2x2 grid and share their edges, so
  under a closed rule a point on a shared edge (the middle of a wall or a door) would be in two
  rooms and the answer would depend on slot order. Half-open cells give every point at most one
  room, decided by geometry alone: a point on a shared edge belongs to the room on its +x / +y
  side. (The cameras already used this rule; the judge took the lower room slot and the expert
  the nearer centre, i.e. also the lower slot on an edge.) The outer north/east edges belong to no
  room; they lie inside the outer walls, where neither avatar nor object can be.

Ray tests take a point's coordinates as three separate values or arrays (`(x, y, z)`, each of
any broadcastable shape), the layout the camera needs on XLA CPU (see render.py); `ray_aabb`,
`ray_sphere_local` and `ray_cylinder_local` wrap them for [..., 3] arrays. Every test returns the
entry distance t > EPS, or BIG where the ray misses (or starts inside the shape).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import types

EPS = 1e-6
BIG = 1e9


# --- rotations -------------------------------------------------------------------------------
def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
  """Hamilton product of quaternions (w, x, y, z) [..., 4]."""
  aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
  bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
  return jnp.stack([
      aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
      aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw
  ], -1)


def quat_conj(q: jax.Array) -> jax.Array:
  """Conjugate (the inverse of a unit quaternion)."""
  return q * jnp.asarray([1, -1, -1, -1], q.dtype)


def quat_normalize(q: jax.Array) -> jax.Array:
  return q / jnp.maximum(jnp.linalg.norm(q, axis=-1, keepdims=True), EPS)


def quat_from_rotvec(v: jax.Array) -> jax.Array:
  """Rotation vector [..., 3] (axis * angle) -> quaternion (w, x, y, z)."""
  ang = jnp.linalg.norm(v, axis=-1, keepdims=True)
  k = jnp.where(ang > EPS, jnp.sin(ang / 2) / jnp.maximum(ang, EPS), 0.5)
  return jnp.concatenate([jnp.cos(ang / 2), v * k], -1)


def quat_to_mat(q: jax.Array) -> jax.Array:
  """Quaternion [..., 4] -> rotation matrix [..., 3, 3] (columns = rotated axes)."""
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  return jnp.stack([
      jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
  ], -2)


def world_half(quat: jax.Array, half: jax.Array) -> jax.Array:
  """World-axis half extents [..., 3] of boxes with half extents `half` turned by `quat`."""
  return jnp.einsum('...ij,...j->...i', jnp.abs(quat_to_mat(quat)), half)


def box_separation(centre: jax.Array, rot: jax.Array, half: jax.Array, box_centre: jax.Array,
                   box_half: jax.Array) -> tuple[jax.Array, jax.Array]:
  """How deep oriented boxes [O] and world-axis boxes [B] overlap, and the way out.

  The separating-axis test: the overlap of the two boxes' projections on each of the 15 candidate
  axes (the 3 turned axes, the 3 world axes, their 9 cross products). The smallest is the depth
  f32[O, B] (the shortest push that parts them; <= 0: apart) and its axis, turned to point from
  the box towards the turned box's centre, the normal f32[O, B, 3]. Unlike the turned box's world
  bounding box this is exact: a box tipped over a table's edge, its corner below the top but
  beside the table, does not overlap the table. `rot` [O, 3, 3] has the turned axes as columns
  (`quat_to_mat`).
  """
  eye = jnp.eye(3, dtype=rot.dtype)
  ax_o = jnp.swapaxes(rot, -1, -2)  # [O, 3, 3]: row i = turned axis i
  cross = jnp.cross(ax_o[:, :, None, :], eye[None, None]).reshape(-1, 9, 3)
  axes = jnp.concatenate([ax_o, jnp.broadcast_to(eye, ax_o.shape), cross], 1)  # [O, 15, 3]
  norm = jnp.linalg.norm(axes, axis=-1, keepdims=True)
  ok = norm[..., 0] > 1e-6  # a cross product of parallel axes separates nothing: skipped
  axes = axes / jnp.maximum(norm, 1e-6)
  r_o = jnp.einsum('oaj,oj->oa', jnp.abs(jnp.einsum('oai,oij->oaj', axes, rot)), half)  # [O, 15]
  r_b = jnp.einsum('oai,bi->oba', jnp.abs(axes), box_half)  # [O, B, 15]
  s = jnp.einsum('oai,obi->oba', axes, centre[:, None] - box_centre[None])  # box -> turned box
  overlap = jnp.where(ok[:, None], r_o[:, None] + r_b - jnp.abs(s), BIG)
  a = jnp.argmin(overlap, -1)  # [O, B]
  depth = jnp.take_along_axis(overlap, a[..., None], -1)[..., 0]
  sign = jnp.where(jnp.take_along_axis(s, a[..., None], -1) >= 0, 1.0, -1.0)
  normal = jnp.take_along_axis(axes[:, None], a[..., None, None], 2)[..., 0, :] * sign
  return depth, normal


def box_overlap_depth(centre: jax.Array, rot: jax.Array, half: jax.Array, box_centre: jax.Array,
                      box_half: jax.Array) -> jax.Array:
  """The depth of `box_separation` alone: f32[O, B], <= 0 = apart."""
  return box_separation(centre, rot, half, box_centre, box_half)[0]


# --- rectangles and rooms --------------------------------------------------------------------
def in_rect(xy: jax.Array, rect: jax.Array, margin: float = 0.0) -> jax.Array:
  """bool[...]: xy [..., >=2] inside rect [..., 4] = (x0, y0, x1, y1) shrunk by margin, edges
  included."""
  return ((xy[..., 0] >= rect[..., 0] + margin) & (xy[..., 0] <= rect[..., 2] - margin) &
          (xy[..., 1] >= rect[..., 1] + margin) & (xy[..., 1] <= rect[..., 3] - margin))


def dist_to_rect(xy: jax.Array, rect: jax.Array) -> jax.Array:
  """Horizontal distance from xy [..., >=2] to the rectangle rect [4] (0 inside)."""
  dx = jnp.maximum(jnp.maximum(rect[0] - xy[..., 0], xy[..., 0] - rect[2]), 0.0)
  dy = jnp.maximum(jnp.maximum(rect[1] - xy[..., 1], xy[..., 1] - rect[3]), 0.0)
  return jnp.sqrt(dx * dx + dy * dy)


def room_index(house: types.House, x: jax.Array, y: jax.Array, margin: float = 0.0) -> jax.Array:
  """Room slot i32[...] whose half-open cell (shrunk by margin) contains (x, y); -1 if none.

  x and y are separate arrays (the camera's layout: no [..., R] temporaries); the loop over the
  few room slots is unrolled.
  """
  r = house.room_rect
  room = jnp.full(jnp.shape(x), -1, jnp.int32)
  for i in reversed(range(r.shape[0])):
    ins = ((x >= r[i, 0] + margin) & (x < r[i, 2] - margin) & (y >= r[i, 1] + margin) &
           (y < r[i, 3] - margin) & house.room_mask[i])
    room = jnp.where(ins, i, room)
  return room


def room_of(house: types.House, xy: jax.Array) -> jax.Array:
  """Room slot i32[...] containing xy [..., >=2] (half-open cells, see above); -1 if none."""
  return room_index(house, xy[..., 0], xy[..., 1])


def inside_rooms(house: types.House, xy: jax.Array, margin: float = 0.0) -> jax.Array:
  """bool[...]: xy [..., >=2] lies in some room cell shrunk by margin (= room_of >= 0 at 0)."""
  return room_index(house, xy[..., 0], xy[..., 1], margin) >= 0


def furniture_under(house: types.House, p: jax.Array, margin: float = 0.02) -> jax.Array:
  """Furniture slot whose footprint contains p (x, y) and whose bottom is below p's z; -1 if none.

  The smallest such footprint wins (a box on a table belongs to the box).
  """
  c, h = house.furn_center, house.furn_half
  inside = (jnp.all(jnp.abs(p[None, :2] - c[:, :2]) <= h[:, :2] + margin, axis=-1) &
            (p[2] >= c[:, 2] - h[:, 2] - 0.05) & house.furn_mask)
  area = jnp.where(inside, h[:, 0] * h[:, 1], BIG)
  f = jnp.argmin(area).astype(jnp.int32)
  return jnp.where(jnp.any(inside), f, -1)


def room_centres(house: types.House) -> jax.Array:
  """f32[R, 2] centre of every room rectangle."""
  r = house.room_rect
  return jnp.stack([(r[:, 0] + r[:, 2]) * 0.5, (r[:, 1] + r[:, 3]) * 0.5], axis=-1)


# --- ray tests -------------------------------------------------------------------------------
def dot3(a, b):
  """Dot product of two 3-vectors given as sequences of (broadcasting) values."""
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def safe(d: jax.Array) -> jax.Array:
  """d with values nearer zero than 1e-9 moved to +-1e-9 (safe to divide by)."""
  return jnp.where(jnp.abs(d) < 1e-9, jnp.where(d < 0, -1e-9, 1e-9), d)


def ray_box(lo, hi, inv, ok=True):
  """Entry distance of rays into an axis-aligned box (slab test).

  lo, hi: the box's corners relative to the ray origin (3 values); inv: reciprocal ray direction
  (3 values, `1 / safe(d)`).
  """
  tn = tf = None
  for j in range(3):
    a, b = lo[j] * inv[j], hi[j] * inv[j]
    n_, f_ = jnp.minimum(a, b), jnp.maximum(a, b)
    tn = n_ if tn is None else jnp.maximum(tn, n_)
    tf = f_ if tf is None else jnp.minimum(tf, f_)
  return jnp.where((tn <= tf) & (tn > EPS) & ok, tn, BIG)


def ray_sphere(o, c, d, ok=True):
  """Entry distance of unit rays d (3 values) from o (3 values, relative to the sphere's centre)
  into a sphere; c = |o|^2 - r^2."""
  b = dot3(o, d)
  disc = b * b - c
  t = -b - jnp.sqrt(jnp.maximum(disc, 0.0))
  return jnp.where((disc >= 0) & (t > EPS) & ok, t, BIG)


def ray_cylinder(o, d, r, h, flat, ok=True):
  """Entry distance of unit rays into a z-axis cylinder (flat caps) or capsule (round caps) of
  radius r and half length h; o, d: 3 values each in the shape's frame. `flat` is a Python bool
  (one cap test is built) or a bool array (both are, then selected)."""
  a = d[0] * d[0] + d[1] * d[1]
  b = o[0] * d[0] + o[1] * d[1]
  c = o[0] * o[0] + o[1] * o[1] - r * r
  disc = b * b - a * c
  ts = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.maximum(a, 1e-12)
  zs = o[2] + ts * d[2]
  t = jnp.where((disc >= 0) & (a > 1e-12) & (ts > EPS) & (jnp.abs(zs) <= h), ts, BIG)

  def flat_caps():
    dz = safe(d[2])
    tc = (-jnp.sign(dz) * h - o[2]) / dz
    px, py = o[0] + tc * d[0], o[1] + tc * d[1]
    return jnp.where((tc > EPS) & (px * px + py * py <= r * r), tc, BIG)

  def round_caps():
    out = None
    for s in (1.0, -1.0):
      oc = (o[0], o[1], o[2] + s * h)
      t_s = ray_sphere(oc, dot3(oc, oc) - r * r, d)
      out = t_s if out is None else jnp.minimum(out, t_s)
    return out

  if isinstance(flat, bool):
    caps = flat_caps() if flat else round_caps()
  else:
    caps = jnp.where(flat, flat_caps(), round_caps())
  return jnp.where(ok, jnp.minimum(t, caps), BIG)


def _xyz(v):
  return v[..., 0], v[..., 1], v[..., 2]


def ray_aabb(o: jax.Array, d: jax.Array, centre: jax.Array, half: jax.Array) -> jax.Array:
  """`ray_box` for [..., 3] arrays: ray (o, d) vs boxes (centre, half), broadcasting."""
  inv = tuple(1.0 / safe(x) for x in _xyz(d))
  return ray_box(_xyz(centre - half - o), _xyz(centre + half - o), inv)


def ray_sphere_local(o: jax.Array, d: jax.Array, r: jax.Array) -> jax.Array:
  """`ray_sphere` for [..., 3] arrays: o relative to the centre, radius r."""
  o3 = _xyz(o)
  return ray_sphere(o3, dot3(o3, o3) - r * r, _xyz(d))


def ray_cylinder_local(o: jax.Array, d: jax.Array, r, h, flat) -> jax.Array:
  """`ray_cylinder` for [..., 3] arrays (in the shape's frame)."""
  return ray_cylinder(_xyz(o), _xyz(d), r, h, flat)
