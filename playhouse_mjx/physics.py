"""Playhouse physics in pure JAX: avatar movement, grab/hold/rotate/push-pull, falling and support.

This is deliberately *not* MJX contact dynamics: in the measurements of the project's design brief
(2-core CPU; summarised in docs/architecture.md, "Physics") MJX ran at 16-50 env-steps/s at batch 64
with free objects and at most ~357 at batch 256 even with all objects kinematic, far from the 500/s
target.
The model here is kinematic with exact support, which is what the language games need:

- Time: one env step is `cfg.dt` = 1/15 s (the contract's 15 Hz). The avatar integrates its
  velocity in `cfg.substeps` (default 2) sub-steps: at `max_speed` = 2 m/s a sub-step moves
  6.7 cm, less than the avatar radius (25 cm), so the avatar never reaches a wall's face between
  two collision resolutions and cannot tunnel through a 10 cm wall.
- Avatar: a vertical capsule of `avatar_radius` (a circle in xy) that slides against the solid
  static boxes (walls, furniture parts, container walls; floors are not solid). Each sub-step
  pushes the circle out of every overlapping box along the shortest way out (`PUSH_ITERS`
  iterations, which settles corners where two boxes push at once). Where that still overlaps (a
  gap narrower than the avatar, e.g. between two pieces of furniture, where the pushes from its
  two sides cancel) or leaves the rooms, the sub-step slides along x or y alone, or else the
  avatar stays put, so it only ever moves to free positions. The avatar walks through
  objects (they are kinematic) and through the setter (so the setter never blocks a door).
- Controls (all inputs are clipped to their bins first, see `specs.clip_action`):
  move[0] > 0 strafes right, move[1] > 0 walks forward; the pair is clipped to unit length and
  scaled by `max_speed`. look[0] > 0 turns right (yaw decreases) and look[1] > 0 looks up, at up
  to `max_turn` rad/s; pitch is clipped to +-`max_pitch`. `move_noop == 1` ignores every movement
  field for the step, including grab (the button keeps its previous state, so a held object stays
  held through a no-op step).
- Grab is a held button: on its rising edge the object whose geometry the view-centre ray hits
  first within `reach` (walls and furniture occlude) is picked up; while held it sits on the view
  ray at `hold_dist` (clamped so it stays in front of the first wall/furniture on the ray and above
  the floor), `rotate` turns it about the view frame's x (roll), y (pitch) and z (yaw) axes at up
  to `rot_speed` rad/s, and `push_pull` > 0 pushes it away (< 0 pulls it in) at up to
  `push_speed` m/s within `cfg.hold_dist`. Releasing the button drops it.
- Falling: a free object integrates z velocity under `gravity` once per step (semi-implicit
  Euler) and lands exactly on the highest support under its footprint: the tops of static boxes
  (floors, furniture tops, shelves, container floors and walls) and of other objects (stacking).
  Landing clamps the object onto the support (no bounce, no penetration, so no tunnelling however
  far it falls). Objects keep their orientation; support uses their world-axis bounding box.
  Every step each free object also checks that its support is still there (an object under it
  may have been picked up) and falls if not. Objects at rest are out of the dynamics.
- On release, and while falling, an object's xy is pushed out of any solid box its bounding box
  overlaps in 3D (`PUSH_ITERS` iterations); if that fails, or it would end outside every room, it
  is moved to the avatar's own xy, which is free space. So a dropped object never rests inside a
  wall or furniture.
- Tolerances: `REST_EPS` = 1 mm between an object's bottom and its support counts as resting.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import catalogue as cat
from playhouse_mjx import geometry as geo
from playhouse_mjx import specs
from playhouse_mjx import types

PUSH_ITERS = 3
REST_EPS = 1e-3
AVATAR_SLOP = 1e-3  # overlap (m) with a solid box that a moved avatar may keep (violations: 2 mm)
EPS = geo.EPS
BIG = geo.BIG


# --- view ------------------------------------------------------------------------------------
def view_quat(yaw, pitch):
  """Orientation of the view frame (x forward, y left, z up): yaw about z, then pitch up."""
  qy = jnp.stack([jnp.cos(yaw / 2), 0 * yaw, 0 * yaw, jnp.sin(yaw / 2)], -1)
  qp = jnp.stack([jnp.cos(-pitch / 2), 0 * pitch, jnp.sin(-pitch / 2), 0 * pitch], -1)
  return geo.quat_mul(qy, qp)


# --- avatar helpers --------------------------------------------------------------------------
def view_dir(yaw, pitch):
  cp = jnp.cos(pitch)
  return jnp.stack([cp * jnp.cos(yaw), cp * jnp.sin(yaw), jnp.sin(pitch)], -1)


def eye_pos(solver: types.Solver, cfg) -> jax.Array:
  """World position f32[3] of the solver's eye (camera)."""
  return jnp.concatenate([solver.pos, jnp.full(solver.pos.shape[:-1] + (1,), cfg.eye_height)], -1)


def view_ray(solver: types.Solver, cfg):
  """(origin f32[3], unit direction f32[3]) of the ray through the centre of the solver's view."""
  return eye_pos(solver, cfg), view_dir(solver.yaw, solver.pitch)


# --- object geometry -------------------------------------------------------------------------
def object_world_half(objects: types.Objects) -> jax.Array:
  """World-axis half extents f32[O, 3] of each object's (rotated) bounding box."""
  return geo.world_half(objects.quat, objects.half)


# Objects that MJX simulates with a round proxy (physics_mjx: a sphere or a capsule), so they roll
# and turn freely: their bounding box turned with them reaches beyond the object.
SPHERE_PROXY = ('ball', 'apple')
CAPSULE_PROXY = ('banana', 'carrot', 'pencil')
ROUND = np.isin(np.asarray(cat.OBJECT_NAMES), SPHERE_PROXY + CAPSULE_PROXY)


def object_prim_bounds(objects: types.Objects):
  """World-axis bounds (lo, hi) f32[O, 3] of each object's primitives, each primitive exactly.

  Per primitive: a sphere reaches its radius on every axis whatever the rotation; a box its
  turned half extents; a capsule or cylinder with unit axis u (world) and half length h reaches
  |u_i| h + r along world axis i (capsule) or |u_i| h + r sqrt(1 - u_i^2) (cylinder: the rim's
  radius projected on i). So lo[:, 2] is the object's true lowest point, unlike the turned
  bounding box (`object_world_half`), whose corner dips below a ball rolled by 45 degrees.
  """
  return prim_bounds(objects.category, objects.pos, objects.quat)


def prim_bounds(c: jax.Array, pos: jax.Array, quat: jax.Array):
  """`object_prim_bounds` of objects of categories c i32[O] at poses pos [O, 3], quat [O, 4]."""
  typ = jnp.asarray(cat.OBJ_PRIM_TYPE)[c]  # [O, P]
  ppos = jnp.asarray(cat.OBJ_PRIM_POS)[c]  # [O, P, 3], object frame
  size = jnp.asarray(cat.OBJ_PRIM_SIZE)[c]
  axis = jnp.asarray(cat.OBJ_PRIM_AXIS)[c]
  pmask = jnp.asarray(cat.OBJ_PRIM_MASK)[c]
  rot = geo.quat_to_mat(quat)  # [O, 3, 3], columns = the object's axes in the world
  centre = pos[:, None, :] + jnp.einsum('oij,opj->opi', rot, ppos)
  u = jnp.take_along_axis(jnp.swapaxes(rot, 1, 2)[:, None], axis[..., None, None],
                          axis=2)[..., 0, :]  # [O, P, 3]: the primitive's axis in the world
  r, h = size[..., :1], size[..., 1:2]
  box = jnp.einsum('oij,opj->opi', jnp.abs(rot), size)
  ext = jnp.where((typ == cat.SPHERE)[..., None], r,
                  jnp.where((typ == cat.BOX)[..., None], box,
                            jnp.where((typ == cat.CAPSULE)[..., None],
                                      jnp.abs(u) * h + r,
                                      jnp.abs(u) * h + r * jnp.sqrt(jnp.maximum(1 - u * u, 0.0)))))
  lo = jnp.min(jnp.where(pmask[..., None], centre - ext, BIG), 1)
  hi = jnp.max(jnp.where(pmask[..., None], centre + ext, -BIG), 1)
  return lo, hi


def solid_separation(c: jax.Array, pos: jax.Array, quat: jax.Array, half: jax.Array,
                     house: types.House):
  """Depth f32[O, B] and way out f32[O, B, 3] of objects (categories c, poses, half extents)
  against every house box (`geometry.box_separation`), measured as both backends simulate them:
  the turned box exactly, round objects (`ROUND`) by their primitives' world bounds. Used by
  `violations` and by the MJX backend's landing correction, so both mean the same "in a solid"."""
  rnd = jnp.asarray(ROUND)[c]
  lo, hi = prim_bounds(c, pos, quat)
  centre = jnp.where(rnd[:, None], (lo + hi) / 2, pos)
  rot = jnp.where(rnd[:, None, None], jnp.eye(3), geo.quat_to_mat(quat))
  h = jnp.where(rnd[:, None], (hi - lo) / 2, half)
  return geo.box_separation(centre, rot, h, house.box_center, house.box_half)


def object_check_bounds(objects: types.Objects):
  """World-axis bounds (lo, hi) f32[O, 3] that `violations` checks: the turned bounding box, which
  is what both backends simulate for every object but the round ones (`ROUND`), and for those the
  exact bounds of their primitives (`object_prim_bounds`)."""
  whalf = object_world_half(objects)
  plo, phi = object_prim_bounds(objects)
  rnd = jnp.asarray(ROUND)[objects.category][:, None]
  return (jnp.where(rnd, plo, objects.pos - whalf), jnp.where(rnd, phi, objects.pos + whalf))


def object_top(objects: types.Objects, i) -> jax.Array:
  """Height of the top of object i's world bounding box."""
  return objects.pos[i, 2] + object_world_half(objects)[i, 2]


def object_bottom(objects: types.Objects, i) -> jax.Array:
  """Height of the bottom of object i's world bounding box."""
  return objects.pos[i, 2] - object_world_half(objects)[i, 2]


# Per long axis of a shape (x, y, z: the index), the permutation that takes it to the primitive's
# local z; shared with the renderer, which draws the same primitives.
AXIS_TO_Z = np.asarray(
    [
        [[0, 0, 1], [1, 0, 0], [0, 1, 0]],  # long axis x -> prim-local z
        [[0, 1, 0], [0, 0, 1], [1, 0, 0]],  # long axis y
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    ],
    np.float32)  # long axis z


def object_prims(objects: types.Objects):
  """World primitives of all objects: dict of [O, 4, ...] arrays.

  `rot` maps prim-local coordinates (long axis of capsules/cylinders = local z) to world;
  `rgb` resolves the colour mode; `mask` is False for padding and for masked objects.
  """
  c = objects.category
  r_obj = geo.quat_to_mat(objects.quat)  # [O, 3, 3]
  lp = jnp.asarray(cat.OBJ_PRIM_POS)[c]
  axis = jnp.asarray(cat.OBJ_PRIM_AXIS)[c]
  rot = jnp.einsum('oij,okjl->okil', r_obj, jnp.asarray(AXIS_TO_Z)[axis])
  centre = objects.pos[:, None, :] + jnp.einsum('oij,okj->oki', r_obj, lp)
  pc = jnp.asarray(cat.OBJ_PRIM_COLOUR)[c]
  rgb_tab = jnp.asarray(cat.COLOUR_RGB)
  rgb = jnp.where((pc >= 0)[..., None], rgb_tab[jnp.maximum(pc, 0)],
                  rgb_tab[objects.colour][:, None, :])
  return dict(type=jnp.asarray(cat.OBJ_PRIM_TYPE)[c],
              centre=centre,
              rot=rot,
              size=jnp.asarray(cat.OBJ_PRIM_SIZE)[c],
              rgb=rgb,
              mask=jnp.asarray(cat.OBJ_PRIM_MASK)[c] & objects.mask[:, None])


# --- rays ------------------------------------------------------------------------------------
def ray_prim_local(o, d, ptype, size):
  """Ray (in the primitive's frame) vs a primitive of any type; BIG where missed."""
  r, h = size[..., 0], size[..., 1]
  t_sph = geo.ray_sphere_local(o, d, r)
  t_box = geo.ray_aabb(o, d, 0.0, size)
  t_cyl = geo.ray_cylinder_local(o, d, r, h, ptype == cat.CYLINDER)
  return jnp.where(ptype == cat.SPHERE, t_sph, jnp.where(ptype == cat.BOX, t_box, t_cyl))


def ray_prims(o, d, prims):
  """One ray vs every object primitive: t f32[O, 4]."""
  rel = o - prims['centre']
  ol = jnp.einsum('okji,okj->oki', prims['rot'], rel)
  dl = jnp.einsum('okji,j->oki', prims['rot'], d)
  t = ray_prim_local(ol, dl, prims['type'], prims['size'])
  return jnp.where(prims['mask'], t, BIG)


def avatar_capsules(setter: types.Setter, cfg):
  """Setter avatar shapes: (body centre [3], body radius, body half length, head centre [3], r)."""
  body_r, head_r = cfg.avatar_radius, 0.16
  body_h = (cfg.avatar_height - head_r * 2 - 2 * body_r) / 2
  body_c = jnp.concatenate([setter.pos, jnp.asarray([body_r + body_h])])
  head_c = jnp.concatenate([setter.pos, jnp.asarray([cfg.avatar_height - head_r])])
  return body_c, body_r, jnp.maximum(body_h, 0.0), head_c, head_r


def cast_ray(house: types.House,
             objects: types.Objects,
             origin,
             direction,
             setter=None,
             cfg=None,
             skip_object=-1):
  """First thing along a ray: (t f32, kind i32, index i32).

  kind 0 = nothing (t = BIG), 1 = static box (index into house.box_*), 2 = object (slot),
  3 = the setter avatar (needs `setter` and `cfg`). `skip_object` ignores one object slot.
  """
  tb = jnp.where(house.box_mask, geo.ray_aabb(origin, direction, house.box_center, house.box_half),
                 BIG)
  to = jnp.min(ray_prims(origin, direction, object_prims(objects)), -1)
  to = jnp.where(jnp.arange(to.shape[0]) == skip_object, BIG, to)
  ib, io = jnp.argmin(tb), jnp.argmin(to)
  t_set = jnp.asarray(BIG)
  if setter is not None:
    bc, br, bh, hc, hr = avatar_capsules(setter, cfg)
    t_set = jnp.minimum(geo.ray_cylinder_local(origin - bc, direction, br, bh, False),
                        geo.ray_sphere_local(origin - hc, direction, hr))
  ts = jnp.stack([tb[ib], to[io], t_set])
  k = jnp.argmin(ts)
  t = ts[k]
  kind = jnp.where(t >= BIG, 0, k + 1).astype(jnp.int32)
  index = jnp.where(kind == 1, ib, jnp.where(kind == 2, io, 0)).astype(jnp.int32)
  return t, kind, index


# --- avatar movement -------------------------------------------------------------------------
def solid_for_avatar(house, cfg):
  bot = house.box_center[:, 2] - house.box_half[:, 2]
  top = house.box_center[:, 2] + house.box_half[:, 2]
  return house.box_mask & house.box_solid & (bot < cfg.avatar_height) & (top > 0.02)


def push_circle(p, r, house, solid):
  """Push a circle (centre p [2], radius r) out of the solid boxes, PUSH_ITERS times."""
  c, h = house.box_center[:, :2], house.box_half[:, :2]

  def once(p, _):
    q = jnp.clip(p, c - h, c + h)  # closest point on each rectangle
    v = p - q
    dist = jnp.linalg.norm(v, axis=-1)
    outside = dist > EPS
    push_out = jnp.where(outside[:, None],
                         v / jnp.maximum(dist, EPS)[:, None] * (r - dist)[:, None], 0.0)
    # centre inside a rectangle: leave along the axis of least penetration
    pen = h + r - jnp.abs(p - c)
    ax = jnp.argmin(pen, -1)
    sgn = jnp.where(p - c >= 0, 1.0, -1.0)
    push_in = jax.nn.one_hot(ax, 2) * (jnp.take_along_axis(pen, ax[:, None], 1) * sgn)
    push = jnp.where(outside[:, None], push_out, push_in)
    active = solid & (dist < r)
    return p + jnp.sum(jnp.where(active[:, None], push, 0.0), 0), None

  p, _ = jax.lax.scan(once, p, None, length=PUSH_ITERS)
  return p


def avatar_clear(p, r, house, solid):
  """Whether the circle (p [2], r) is in a room and overlaps no `solid` box by more than
  AVATAR_SLOP (a centre inside a box overlaps it)."""
  c, h = house.box_center[:, :2], house.box_half[:, :2]
  dist = jnp.linalg.norm(p - jnp.clip(p, c - h, c + h), axis=-1)
  return ~jnp.any(solid & (dist < r - AVATAR_SLOP)) & geo.inside_rooms(house, p)


def look_and_velocity(solver, move, look, enabled, cfg):
  """(yaw, pitch, wanted planar velocity f32[2]) of one step's look and move fields."""
  mv = specs.bin_to_unit(move, specs.MOVE_BINS)
  lk = specs.bin_to_unit(look, specs.LOOK_BINS)
  mv = mv / jnp.maximum(jnp.linalg.norm(mv), 1.0)
  mv, lk = jnp.where(enabled, mv, 0.0), jnp.where(enabled, lk, 0.0)
  yaw = solver.yaw - lk[0] * cfg.max_turn * cfg.dt
  yaw = jnp.mod(yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
  pitch = jnp.clip(solver.pitch + lk[1] * cfg.max_turn * cfg.dt, -cfg.max_pitch, cfg.max_pitch)
  fwd = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
  right = jnp.stack([jnp.sin(yaw), -jnp.cos(yaw)])
  vel = cfg.max_speed * (mv[1] * fwd + mv[0] * right)
  return yaw, pitch, vel


def move_avatar(solver, move, look, enabled, house, cfg):
  """Apply look and move for one step (with collision sub-steps)."""
  yaw, pitch, vel = look_and_velocity(solver, move, look, enabled, cfg)
  solid = solid_for_avatar(house, cfg)
  r, d = cfg.avatar_radius, vel * (cfg.dt / cfg.substeps)
  slides = jnp.stack([d * jnp.asarray([1.0, 0.0]), d * jnp.asarray([0.0, 1.0])])

  def sub(p, _):
    """Move and push out. Pushes from opposite faces cancel in a gap narrower than the avatar, so
    a pushed position that still overlaps is refused: slide along x or y instead, else stay."""
    full = push_circle(p + d, r, house, solid)
    slid = jax.vmap(lambda dd: push_circle(p + dd, r, house, solid))(slides)
    cand = jnp.concatenate([full[None], slid])
    ok = jax.vmap(lambda q: avatar_clear(q, r, house, solid))(cand)
    # an avatar put into a solid from outside (not by this code) is pushed as before, to get out
    stay = jnp.where(avatar_clear(p, r, house, solid), p, full)
    return jnp.where(jnp.any(ok), cand[jnp.argmax(ok)], stay), None

  pos, _ = jax.lax.scan(sub, solver.pos, None, length=cfg.substeps)
  real_vel = (pos - solver.pos) / cfg.dt
  return solver.replace(pos=pos, yaw=yaw, pitch=pitch, vel=real_vel)


# --- objects ---------------------------------------------------------------------------------
def _boxes_overlap_3d(pos, whalf, house, solid):
  """Overlap amounts [O, B, 3] of object world boxes with static boxes, and overlap flags [O, B]."""
  d = jnp.abs(pos[:, None, :] - house.box_center[None])
  ov = whalf[:, None, :] + house.box_half[None] - d
  hit = jnp.all(ov > REST_EPS, -1) & solid[None]
  return ov, hit


def push_objects_out(pos, whalf, house, solid, active):
  """Push the xy of `active` objects out of solid boxes they overlap in 3D."""

  def once(pos, _):
    ov, hit = _boxes_overlap_3d(pos, whalf, house, solid)
    hit = hit & active[:, None]
    ax = jnp.where(ov[..., 0] < ov[..., 1], 0, 1)  # shortest way out in xy
    sgn = jnp.where(pos[:, None, :2] - house.box_center[None, :, :2] >= 0, 1.0, -1.0)
    amt = jnp.where(ax == 0, ov[..., 0], ov[..., 1]) + 2 * REST_EPS
    push = jax.nn.one_hot(ax, 2) * (amt[..., None] * jnp.take_along_axis(sgn, ax[..., None], -1))
    dxy = jnp.sum(jnp.where(hit[..., None], push, 0.0), 1)
    return pos.at[:, :2].add(dxy), None

  pos, _ = jax.lax.scan(once, pos, None, length=PUSH_ITERS)
  return pos


def support_height(pos, whalf, house, objects_free, all_pos, all_whalf):
  """Highest support top [O] under each object's footprint among boxes and other objects."""
  lo, hi = pos[:, :2] - whalf[:, :2], pos[:, :2] + whalf[:, :2]
  bottom = pos[:, 2] - whalf[:, 2]
  # static boxes (floors included)
  blo = house.box_center[:, :2] - house.box_half[:, :2]
  bhi = house.box_center[:, :2] + house.box_half[:, :2]
  btop = house.box_center[:, 2] + house.box_half[:, 2]
  xy_b = jnp.all((lo[:, None] < bhi[None]) & (hi[:, None] > blo[None]), -1) & house.box_mask[None]
  ok_b = xy_b & (btop[None] <= bottom[:, None] + REST_EPS)
  sup_b = jnp.max(jnp.where(ok_b, btop[None], -BIG), -1)
  # other objects
  olo, ohi = all_pos[:, :2] - all_whalf[:, :2], all_pos[:, :2] + all_whalf[:, :2]
  otop = all_pos[:, 2] + all_whalf[:, 2]
  n = pos.shape[0]
  xy_o = jnp.all((lo[:, None] < ohi[None]) & (hi[:, None] > olo[None]), -1)
  ok_o = xy_o & objects_free[None] & ~jnp.eye(n, dtype=bool) & (otop[None]
                                                                <= bottom[:, None] + REST_EPS)
  sup_o = jnp.max(jnp.where(ok_o, otop[None], -BIG), -1)
  return jnp.maximum(jnp.maximum(sup_b, sup_o), 0.0)


def _rest_box(objects, whalf, rest_bounds):
  """Centre offset from pos and half extents [O, 3] of the box each object stands on."""
  if rest_bounds is None:
    return jnp.zeros_like(whalf), whalf
  return 0.5 * (rest_bounds[0] + rest_bounds[1]) - objects.pos, 0.5 * (rest_bounds[1] -
                                                                       rest_bounds[0])


def _support(pos, off, rhalf, house, free):
  """Highest support under each object's rest box and the box's bottom, f32[O] each."""
  sup = support_height(pos + off, rhalf, house, free, pos + off, rhalf)
  return sup, pos[:, 2] + off[:, 2] - rhalf[:, 2]


def unsupported(objects, solver, house, rest_bounds=None):
  """bool[O]: objects not in the hand whose rest box is above every support under it (by more
  than REST_EPS); `settle_objects` lets such objects fall. `rest_bounds` as there."""
  free = objects.mask & (jnp.arange(objects.mask.shape[0]) != solver.held)
  off, rhalf = _rest_box(objects, object_world_half(objects), rest_bounds)
  sup, bottom = _support(objects.pos, off, rhalf, house, free)
  return free & (bottom > sup + REST_EPS)


def settle_objects(objects, solver, house, cfg, released, rest_bounds=None):
  """Falling, landing and support checks for every object not in the hand.

  An object stands on (and lands with) its world box `rest_bounds` = (lo, hi) f32[O, 3]; by default
  the turned bounding box, the shape the kinematic backend simulates. The MJX backend passes
  `object_check_bounds`: a round object that MuJoCo tipped over lies on its primitives, and its
  turned bounding box reaches below the shelf it lies on, so that shelf would not count as a
  support and the object would drop through it.
  """
  held_mask = jnp.arange(objects.mask.shape[0]) == solver.held
  free = objects.mask & ~held_mask
  whalf = object_world_half(objects)
  off, rhalf = _rest_box(objects, whalf, rest_bounds)
  solid = house.box_mask & house.box_solid
  moving = free & (~objects.resting | released)
  pos = push_objects_out(objects.pos, whalf, house, solid, moving)
  _, hit = _boxes_overlap_3d(pos, whalf, house, solid)
  bad = moving & (jnp.any(hit, -1) | ~geo.inside_rooms(house, pos[:, :2]))
  pos = jnp.where(
      bad[:, None],
      jnp.concatenate([jnp.broadcast_to(solver.pos, (pos.shape[0], 2)), pos[:, 2:]], -1), pos)
  sup, bottom = _support(pos, off, rhalf, house, free)
  below = rhalf[:, 2] - off[:, 2]  # from pos down to the bottom of the rest box
  airborne = free & (bottom > sup + REST_EPS)
  vz = jnp.where(airborne, objects.vel[:, 2] - cfg.gravity * cfg.dt, 0.0)
  z_new = pos[:, 2] + vz * cfg.dt
  landed = airborne & (z_new - below <= sup)
  z_new = jnp.where(landed | ~airborne, jnp.maximum(z_new, sup + below), z_new)
  z_new = jnp.where(free & ~airborne, pos[:, 2], z_new)
  vz = jnp.where(landed, 0.0, vz)
  pos = jnp.where(free[:, None], pos.at[:, 2].set(z_new), objects.pos)
  resting = jnp.where(free, ~airborne | landed, objects.resting)
  vel = jnp.where(free[:, None],
                  jnp.stack([jnp.zeros_like(vz), jnp.zeros_like(vz), vz], -1), objects.vel)
  return objects.replace(pos=pos, vel=vel, resting=resting)


def static_ray_dist(o, d, house):
  """Distance along a ray to the first solid static box (walls, furniture) or floor."""
  t = jnp.where(house.box_mask, geo.ray_aabb(o, d, house.box_center, house.box_half), BIG)
  return jnp.min(t)


def grab_and_hold(house, objects, solver, setter, a, enabled, cfg):
  """Grab (rising edge), release, rotate and push/pull for the solver's current view.

  Returns (objects, solver, got, released [O], holding, is_held [O]); the held object is placed on
  the view ray (`hold_pose`) and every object just grabbed or released has zero velocity.
  """
  grab = jnp.where(enabled, a['grab'] == 1, solver.grab_prev)
  o, d = view_ray(solver, cfg)
  vq = view_quat(solver.yaw, solver.pitch)
  # Grab on the rising edge.
  t, kind, idx = cast_ray(house, objects, o, d, setter, cfg)
  rising = grab & ~solver.grab_prev & (solver.held < 0)
  got = rising & (kind == 2) & (t <= cfg.reach)
  lo, hi = cfg.hold_dist
  new_dist = jnp.clip(jnp.dot(objects.pos[idx] - o, d), lo, hi)
  new_hq = geo.quat_mul(geo.quat_conj(vq), objects.quat[idx])
  held = jnp.where(got, idx, solver.held)
  hold_dist = jnp.where(got, new_dist, solver.hold_dist)
  hold_quat = jnp.where(got, new_hq, solver.hold_quat)
  # Release.
  release = (held >= 0) & ~grab
  released = (jnp.arange(objects.mask.shape[0]) == held) & release
  held = jnp.where(release, -1, held)
  holding = held >= 0
  # Rotate / push-pull the held object (view frame).
  rot = specs.ternary_to_unit(a['rotate']) * cfg.rot_speed * cfg.dt
  pp = specs.ternary_to_unit(a['push_pull']) * cfg.push_speed * cfg.dt
  rot, pp = jnp.where(enabled & holding, rot, 0.0), jnp.where(enabled & holding, pp, 0.0)
  hold_quat = geo.quat_normalize(geo.quat_mul(geo.quat_from_rotvec(rot), hold_quat))
  hold_dist = jnp.clip(hold_dist + pp, lo, hi)
  solver = solver.replace(held=held.astype(jnp.int32),
                          hold_dist=hold_dist,
                          hold_quat=hold_quat,
                          grab_prev=grab)
  is_held = (jnp.arange(objects.mask.shape[0]) == held) & holding
  objects = hold_pose(house, objects, solver, cfg)
  objects = objects.replace(vel=jnp.where((is_held | released)[:, None], 0.0, objects.vel),
                            resting=jnp.where(is_held | released, False, objects.resting))
  return objects, solver, got, released, holding, is_held


def hold_pose(house, objects, solver, cfg):
  """Put the held object (if any) on the view ray at its hold distance, in front of walls."""
  o, d = view_ray(solver, cfg)
  vq = view_quat(solver.yaw, solver.pitch)
  held = solver.held
  hi_idx = jnp.maximum(held, 0)
  wq = geo.quat_normalize(geo.quat_mul(vq, solver.hold_quat))
  whalf = geo.world_half(wq, objects.half[hi_idx])
  foot = jnp.max(whalf[:2])
  t_wall = static_ray_dist(o, d, house)
  dist = jnp.maximum(jnp.minimum(solver.hold_dist, t_wall - foot - 0.02), 0.05)
  hpos = o + dist * d
  hpos = hpos.at[2].set(jnp.maximum(hpos[2], whalf[2] + REST_EPS))
  is_held = (jnp.arange(objects.mask.shape[0]) == held) & (held >= 0)
  return objects.replace(pos=jnp.where(is_held[:, None], hpos, objects.pos),
                         quat=jnp.where(is_held[:, None], wq, objects.quat))


def step(house: types.House, objects: types.Objects, solver: types.Solver, setter: types.Setter,
         action: dict, cfg):
  """One physics step. Returns (objects, solver, metrics)."""
  a = specs.clip_action(action)
  enabled = a['move_noop'] == 0
  solver = move_avatar(solver, a['move'], a['look'], enabled, house, cfg)
  objects, solver, got, released, holding, is_held = grab_and_hold(house, objects, solver, setter,
                                                                   a, enabled, cfg)
  objects = settle_objects(objects, solver, house, cfg, released)
  return objects, solver, step_metrics(objects, solver, got, released, holding, is_held)


def step_metrics(objects, solver, got, released, holding, is_held):
  """The per-step physics metrics both backends report (same keys, dtypes and meaning)."""
  return {
      'grabbed': got,
      'released': jnp.any(released),
      'holding': holding,
      'n_falling': jnp.sum(objects.mask & ~objects.resting & ~is_held).astype(jnp.int32),
      'speed': jnp.linalg.norm(solver.vel)
  }


def violations(state: types.State, cfg, tol: float = 2e-3) -> dict:
  """Counts of physically wrong things in one state (all should be 0): i32 scalars.

  nan: non-finite positions/orientations; below_floor: free objects whose bottom is below z = 0;
  outside_house: objects whose centre is outside every room; in_solid: free objects that overlap a
  wall or furniture box by more than `tol` (bottom: `object_check_bounds`; overlap:
  `solid_separation`, the turned box exactly, round objects by their primitives' world bounds);
  avatar_escape: the solver outside every room or overlapping a solid box by more than `tol`.
  """
  objs, house, solver = state.objects, state.house, state.solver
  finite = (jnp.all(jnp.isfinite(objs.pos), -1) & jnp.all(jnp.isfinite(objs.quat), -1))
  nan = jnp.sum(objs.mask &
                ~finite) + jnp.sum(~jnp.isfinite(solver.pos)) + (~jnp.isfinite(solver.yaw))
  free = objs.mask & (jnp.arange(objs.mask.shape[0]) != solver.held)
  lo, hi = object_check_bounds(objs)
  below = jnp.sum(free & (lo[:, 2] < -tol))
  outside = jnp.sum(objs.mask & ~geo.inside_rooms(house, objs.pos[:, :2]))
  solid = house.box_mask & house.box_solid
  ov = solid_separation(objs.category, objs.pos, objs.quat, objs.half, house)[0]
  in_solid = jnp.sum(free & jnp.any((ov > tol) & solid[None], -1))
  c, h = house.box_center[:, :2], house.box_half[:, :2]
  q = jnp.clip(solver.pos, c - h, c + h)
  dist = jnp.linalg.norm(solver.pos - q, axis=-1)
  sa = solid_for_avatar(house, cfg)
  esc = jnp.any(sa & (dist < cfg.avatar_radius - tol)) | ~geo.inside_rooms(house, solver.pos)
  return {
      'nan': nan.astype(jnp.int32),
      'below_floor': below.astype(jnp.int32),
      'outside_house': outside.astype(jnp.int32),
      'in_solid': in_solid.astype(jnp.int32),
      'avatar_escape': esc.astype(jnp.int32)
  }
