"""The cameras: a pure-JAX ray caster (CPU and GPU, jit/vmap) for the solver's 96x72 view and a
larger view for people.

Scene: floor and ceiling are the planes z = 0 and z = wall_height (one test each; the floor takes
the colour of the room the hit lies in, with a faint 0.5 m checker for motion cues); walls and
furniture parts are axis-aligned boxes (slab test); objects are spheres, boxes, capsules and
cylinders, tested in each primitive's own frame; the setter is a capsule body and a sphere head.
Walls take the wall colour of the room on the side they are seen from.

Speed: every ray is tested against a fixed, small set chosen once per frame: the
`render_max_boxes` static boxes and `render_max_objects` objects nearest the eye among those whose
bounding volumes intersect the view frustum (4 side planes). Shading is computed once per pixel
for the nearest hit only: lambert from a fixed light + a head-light term + ambient, then a mild
distance fog.

How it runs fast on XLA CPU (the layout matters more than the arithmetic):
- Ray quantities are separate [N] arrays (x, y, z), never [N, 3] or [K, 3, N] temporaries.
- Every thing a ray can hit in a frame has an id (floor, ceiling, boxes, primitives, avatars).
  The nearest hit and its id travel as one int32 key (`_key`), so "nearest so far" is one
  integer min per test.
- The tests run in a `lax.scan` over groups of primitives with each group's tests unrolled: each
  group is one fused, vectorized loop over rays. (A reduction over a primitive axis does not
  vectorize, and without the loop XLA would fuse the tests into, and repeat them in, every
  consumer of the result.)
- Shading gathers one row of a per-frame hit table (`_rows`) per pixel and finds the normal and
  colour with one formula for all kinds; per-pixel work is arranged so that XLA does it once per
  pixel, not once per colour channel (see `_shade`).
Measured with benchmarks/bench_env.py (--render-baseline compares against an older version).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import catalogue as cat
from playhouse_mjx import geometry as geo
from playhouse_mjx import physics as ph
from playhouse_mjx import specs
from playhouse_mjx import types

BIG = geo.BIG
LIGHT = np.array([0.45, 0.30, 0.84], np.float32) / np.linalg.norm([0.45, 0.30, 0.84])
CEILING_RGB = np.array([0.93, 0.93, 0.90], np.float32)
FOG_RGB = np.array([0.75, 0.76, 0.80], np.float32)
SKY_RGB = np.array([0.55, 0.70, 0.90], np.float32)
DEFAULT_WALL_RGB = np.array([0.80, 0.80, 0.80], np.float32)
# Shapes of hit-table rows (how the normal is found) and colour modes (where the colour comes from).
K_SPHERE, K_BOX, K_CYLINDER, K_CAPSULE, K_PLANE = range(5)
M_FIXED, M_WALL, M_FLOOR = range(3)
# Hit-table columns, in order: centre (3), shape-to-world rotation (9, row-major), 1/half extents
# (3, boxes), half length (1, capsules and cylinders), shape (1), colour mode (1), rgb (3).
_COLS = ('centre', 'rot', 'inv_size', 'h', 'kind', 'mode', 'rgb')


def camera_basis(yaw, pitch):
  """Forward, left and up unit vectors of a camera."""
  f = ph.view_dir(yaw, pitch)
  left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw), jnp.zeros_like(yaw)])
  up = jnp.cross(f, left)
  return f, left, up


def camera_rays(yaw, pitch, h, w, fov_y):
  """Unit ray directions [3, h*w] of a pinhole camera (pixels row-major, top row first)."""
  f, left, up = camera_basis(yaw, pitch)
  ty = np.tan(fov_y / 2)
  tx = ty * w / h
  u = ((np.arange(w) + 0.5) / w * 2 - 1) * tx
  v = (1 - (np.arange(h) + 0.5) / h * 2) * ty
  uu, vv = (jnp.asarray(a.reshape(1, -1), jnp.float32) for a in np.meshgrid(u, v))
  d = f[:, None] - uu * left[:, None] + vv * up[:, None]
  return d / jnp.sqrt(geo.dot3(d, d))


def _frustum_planes(yaw, pitch, h, w, fov_y):
  """Outward unit normals [4, 3] of the side planes (all through the eye)."""
  f, left, up = camera_basis(yaw, pitch)
  ty = np.tan(fov_y / 2)
  tx = ty * w / h
  ns = jnp.stack([-tx * f - left, -tx * f + left, -ty * f + up, -ty * f - up])
  return ns / jnp.linalg.norm(ns, axis=-1, keepdims=True)


def _select_boxes(house, eye, planes, k):
  """Indices [k] of the nearest static boxes (no floors) inside the frustum, and their validity."""
  R = house.room_rect.shape[0]
  c, h = house.box_center[R:], house.box_half[R:]
  m = house.box_mask[R:]
  if planes is not None:
    dist_pl = jnp.einsum('pj,bj->bp', planes, c - eye) - jnp.einsum('pj,bj->bp', jnp.abs(planes), h)
    m = m & jnp.all(dist_pl <= 0, -1)
  q = jnp.clip(eye, c - h, c + h)
  dist = jnp.linalg.norm(q - eye, axis=-1)
  k = min(k, c.shape[0])
  score, idx = jax.lax.top_k(jnp.where(m, -dist, -BIG), k)
  return idx + R, score > -BIG / 2


def _select_objects(objects, eye, planes, k):
  rad = jnp.linalg.norm(objects.half, axis=-1)
  m = objects.mask
  if planes is not None:
    m = m & jnp.all(jnp.einsum('pj,oj->op', planes, objects.pos - eye) <= rad[:, None], -1)
  dist = jnp.linalg.norm(objects.pos - eye, axis=-1)
  k = min(k, objects.mask.shape[0])
  score, idx = jax.lax.top_k(jnp.where(m, -dist, -BIG), k)
  return idx, score > -BIG / 2


def _key_bits(n):
  return max(1, int(np.ceil(np.log2(max(n, 2)))))


def _key(t, idx, bits):
  """A hit distance t >= 0 and its id as one int32 whose integer order is that of t.

  Non-negative floats order like their bit patterns, so the id replaces the low `bits` mantissa
  bits: an integer min then keeps the nearest hit and its id (distances lose < 2**(bits-23) of
  their value; ties go to the lowest id). Unpack with `_unpack_key`.
  """
  mask = (1 << bits) - 1
  return (jax.lax.bitcast_convert_type(t, jnp.int32) & ~mask) | idx


def _unpack_key(key, bits):
  mask = (1 << bits) - 1
  return jax.lax.bitcast_convert_type(key & ~mask, jnp.float32), key & mask


# --- the per-frame scene ---------------------------------------------------------------------
def _rows(m,
          centre=0.0,
          rot=np.eye(3, dtype=np.float32),
          inv_size=0.0,
          h=0.0,
          kind=K_SPHERE,
          mode=M_FIXED,
          rgb=0.0):
  """m hit-table rows [m, 21]; each field is given per row ([m, ...]) or once for all rows."""
  fields = dict(centre=centre, rot=rot, inv_size=inv_size, h=h, kind=kind, mode=mode, rgb=rgb)
  shapes = dict(centre=(3,), rot=(3, 3), inv_size=(3,), h=(), kind=(), mode=(), rgb=(3,))
  return jnp.concatenate([
      jnp.broadcast_to(jnp.asarray(fields[f], jnp.float32), (m,) + shapes[f]).reshape(m, -1)
      for f in _COLS
  ], -1)


def _pad(x, m):
  """Pads axis 0 to length m (padding is never hit: its `ok` is False)."""
  return jnp.pad(x, [(0, m - x.shape[0])] + [(0, 0)] * (x.ndim - 1))


def _object_pools(objects, obj_idx, obj_ok, eye, caps, multiple):
  """Pools of the chosen objects' spheres, boxes and cylinders (nearest objects first).

  caps = (Ms, Mb, Mc) primitives per type; each pool is padded to a multiple of `multiple`.
  Returns per-type test constants as [F, M] arrays (the eye moved into each primitive's frame:
  'o' [3, M]; world-to-primitive rotation 'rt' [3, 3, M]) and the pools' hit-table rows.
  """
  k = obj_idx.shape[0]
  c = objects.category[obj_idx]
  pos = objects.pos[obj_idx]
  rot = geo.quat_to_mat(objects.quat[obj_idx])  # [K, 3, 3]
  rgb_tab = jnp.asarray(cat.COLOUR_RGB)
  own = rgb_tab[objects.colour[obj_idx]]

  def take(tab, n_per, m):
    loc = jnp.asarray(tab['pos'])[c]  # [K, n, 3]
    centre = (pos[:, None] + jnp.einsum('kij,knj->kni', rot, loc)).reshape(k * n_per, 3)
    col = jnp.asarray(tab['col'])[c]
    rgb = jnp.where((col >= 0)[..., None], rgb_tab[jnp.maximum(col, 0)], own[:, None])
    rgb = rgb.reshape(-1, 3)
    ok = (jnp.asarray(tab['mask'])[c] & obj_ok[:, None]).reshape(-1)
    m = min(m, k * n_per)
    _, sel = jax.lax.top_k(jnp.where(ok, -jnp.arange(k * n_per), -(10**6)), m)
    extra = {
        kk: jnp.asarray(tab[kk])[c].reshape((k * n_per,) + tab[kk].shape[2:])[sel]
        for kk in tab
        if kk not in ('pos', 'col', 'mask')
    }
    out = dict(centre=centre[sel],
               rgb=rgb[sel],
               ok=ok[sel],
               rot=jnp.repeat(rot, n_per, 0)[sel],
               **extra)
    return {kk: _pad(v, -(-m // multiple) * multiple) for kk, v in out.items()}

  sp = take(cat.RENDER_SPH, cat.MAX_SPH, caps[0])
  bx = take(cat.RENDER_BOX, cat.MAX_BOXP, caps[1])
  cy = take(cat.RENDER_CYL, cat.MAX_CYL, caps[2])
  cy['rot'] = jnp.einsum('mij,mjl->mil', cy['rot'], jnp.asarray(ph.AXIS_TO_Z)[cy['axis']])
  sp['o'] = (eye[None] - sp['centre']).T  # spheres: world frame
  sp['c'] = jnp.sum(sp['o']**2, 0) - sp['r']**2
  for p in (bx, cy):
    p['o'] = jnp.einsum('mji,mj->im', p['rot'], eye[None] - p['centre'])
    p['rt'] = jnp.transpose(p['rot'], (2, 1, 0))  # rt[i, j] = rot[j, i]
  bx['lo'], bx['hi'] = -bx['half'].T - bx['o'], bx['half'].T - bx['o']
  inv = lambda x: 1.0 / jnp.maximum(x, 1e-6)
  rows = jnp.concatenate([
      _rows(sp['ok'].shape[0], sp['centre'], sp['rot'], kind=K_SPHERE, rgb=sp['rgb']),
      _rows(bx['ok'].shape[0], bx['centre'], bx['rot'], inv(bx['half']), kind=K_BOX, rgb=bx['rgb']),
      _rows(cy['ok'].shape[0], cy['centre'], cy['rot'], h=cy['h'], kind=K_CYLINDER, rgb=cy['rgb'])
  ], 0)
  return sp, bx, cy, rows


def _groups(n):
  """Groups the tests of a frame run in: at least 2 (a one-trip loop would be inlined)."""
  return max(2, -(-n // 24))


def _split(x, g):
  """[..., M] -> [g, ..., M / g] (M padded up to a multiple of g with zeros / False)."""
  m = -(-x.shape[-1] // g) * g
  x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, m - x.shape[-1])])
  return jnp.moveaxis(x.reshape(x.shape[:-1] + (g, m // g)), -2, 0)


def _nearest(init, d, g, boxes, prims, bits):
  """Key [N] (see `_key`) of the nearest hit along rays d, starting from the keys `init`.

  boxes = (first id, lo [3, Kb], hi [3, Kb], ok [Kb]): world axis-aligned boxes, corners relative
  to the eye. prims = (first id, spheres, boxes, cylinders) pools of `_object_pools` (sizes
  multiples of g). The tests run in g groups (see the module docstring).
  """
  inv = tuple(1.0 / geo.safe(x) for x in d)
  b0, lo, hi, bok = boxes
  p0, sp, bx, cy = prims
  counts = (lo.shape[1], sp['ok'].shape[0], bx['ok'].shape[0], cy['ok'].shape[0])
  assert all(c % g == 0 for c in counts[1:]), counts
  per = [-(-c // g) for c in counts]
  first = (b0, p0, p0 + counts[1], p0 + counts[1] + counts[2])
  xs = (jnp.arange(g), _split(lo, g), _split(hi, g), _split(bok, g), _split(sp['o'], g),
        _split(sp['c'], g), _split(sp['ok'], g), _split(bx['rt'], g), _split(bx['lo'], g),
        _split(bx['hi'], g), _split(bx['ok'], g), _split(cy['rt'], g), _split(cy['o'], g),
        _split(cy['r'], g), _split(cy['h'], g), _split(cy['ok'], g))

  def local(rt, m):  # ray directions in primitive m's frame
    return tuple(rt[i, 0, m] * d[0] + rt[i, 1, m] * d[1] + rt[i, 2, m] * d[2] for i in range(3))

  def body(key, x):
    gi, blo, bhi, bok, so, sc, sok, brt, bblo, bbhi, bbok, crt, co, cr, ch, cok = x
    ids = [first[i] + gi * per[i] for i in range(4)]
    for j in range(per[0]):
      key = jnp.minimum(key, _key(geo.ray_box(blo[:, j], bhi[:, j], inv, bok[j]), ids[0] + j, bits))
    for j in range(per[1]):
      key = jnp.minimum(key, _key(geo.ray_sphere(so[:, j], sc[j], d, sok[j]), ids[1] + j, bits))
    for j in range(per[2]):
      il = tuple(1.0 / geo.safe(v) for v in local(brt, j))
      t = geo.ray_box(bblo[:, j], bbhi[:, j], il, bbok[j])
      key = jnp.minimum(key, _key(t, ids[2] + j, bits))
    for j in range(per[3]):
      t = geo.ray_cylinder(co[:, j], local(crt, j), cr[j], ch[j], True, cok[j])
      key = jnp.minimum(key, _key(t, ids[3] + j, bits))
    return key, None

  return jax.lax.scan(body, init, xs)[0]


def _shade(row, p, d, tt, hit, house, cfg):
  """Colours rgb f32[N, 3] in [0, 1] of hits at points p (3 arrays [N]); row [N, 21] = hit-table
  rows of the hits."""
  col = lambda j: row[:, j]
  rot = [[col(3 + 3 * i + j) for j in range(3)] for i in range(3)]
  inv_size, h, kind, mode = [col(12 + j) for j in range(3)], col(15), col(16), col(17)
  rel = [p[j] - col(j) for j in range(3)]
  pl = [rot[0][i] * rel[0] + rot[1][i] * rel[1] + rot[2][i] * rel[2] for i in range(3)]
  q = [jnp.abs(pl[j]) * inv_size[j] for j in range(3)]
  ax = jnp.where((q[0] >= q[1]) & (q[0] >= q[2]), 0, jnp.where(q[1] >= q[2], 1, 2))
  cap = jnp.abs(pl[2]) >= h - 1e-4
  n_box = [jnp.where(ax == i, jnp.sign(pl[i]), 0.0) for i in range(3)]
  n_cyl = [
      jnp.where(cap, 0.0, pl[0]),
      jnp.where(cap, 0.0, pl[1]),
      jnp.where(cap, jnp.sign(pl[2]), 0.0)
  ]
  n_capsule = pl[:2] + [pl[2] - jnp.clip(pl[2], -h, h)]
  n_plane = [0.0, 0.0, 1.0]
  nl = [
      jnp.select([kind == K_SPHERE, kind == K_BOX, kind == K_CYLINDER, kind == K_CAPSULE],
                 [pl[i], n_box[i], n_cyl[i], n_capsule[i]], n_plane[i]) for i in range(3)
  ]
  n = [rot[i][0] * nl[0] + rot[i][1] * nl[1] + rot[i][2] * nl[2] for i in range(3)]
  # light: ambient + lambert + head light, dimmed by fog. One expression ending in a division:
  # XLA then computes it once per pixel, not once per colour channel.
  length = jnp.maximum(jnp.sqrt(geo.dot3(n, n)), 1e-6)
  fog = 0.35 * jnp.clip(tt / cfg.fog_dist, 0.0, 1.0)
  light = ((0.38 * length + 0.42 * jnp.maximum(geo.dot3(n, LIGHT), 0.0) +
            0.25 * jnp.maximum(-geo.dot3(n, d), 0.0)) * (1 - fog)) / length
  # colour: the row's, or the room's (walls: the room on the side seen from, one step along the
  # face normal, n_box: walls are world axis-aligned boxes; floor: checkered). Channels are the
  # last axis from here on.
  wall = mode == M_WALL
  room = geo.room_index(house, p[0] + jnp.where(wall, 0.06 * n_box[0], 0.0),
                        p[1] + jnp.where(wall, 0.06 * n_box[1], 0.0))[:, None]
  c_wall = c_floor = jnp.asarray(DEFAULT_WALL_RGB)
  for i in range(house.room_rect.shape[0]):
    t = house.room_type[i]
    c_wall = jnp.where(room == i, jnp.asarray(cat.ROOM_WALL_RGB)[t], c_wall)
    c_floor = jnp.where(room == i, jnp.asarray(cat.ROOM_FLOOR_RGB)[t], c_floor)
  checker = (jnp.floor(p[0] * 2) + jnp.floor(p[1] * 2)) % 2
  c_floor = c_floor * (0.94 + 0.06 * checker)[:, None]
  c = jnp.where((mode == M_FIXED)[:, None], row[:, 18:21], jnp.where(wall[:, None], c_wall,
                                                                     c_floor))
  rgb = jnp.where(hit[:, None], c * light[:, None] + FOG_RGB * fog[:, None], SKY_RGB)
  return jnp.clip(rgb, 0.0, 1.0)


def trace(house: types.House,
          objects: types.Objects,
          setter: types.Setter,
          eye,
          dirs,
          cfg,
          box_idx,
          box_ok,
          obj_idx,
          obj_ok,
          ceiling=True,
          solver=None,
          pools=None):
  """Shade rays (eye [3], dirs [3, N]) against the chosen boxes and objects: rgb f32[N, 3]."""
  d = (dirs[0], dirs[1], dirs[2])
  # hit ids: floor 0, ceiling 1, static boxes, object primitives, avatars (also the tie order)
  k_o = obj_idx.shape[0]
  caps = [
      k_o * n if pools is None else min(p, k_o * n)
      for p, n in zip(pools or (0, 0, 0), (cat.MAX_SPH, cat.MAX_BOXP, cat.MAX_CYL))
  ]
  g = _groups(max(box_idx.shape[0], *caps))
  kb = -(-box_idx.shape[0] // g) * g
  sp, bx, cy, prim_rows = _object_pools(objects, obj_idx, obj_ok, eye, caps, g)
  bc, bh = house.box_center[box_idx], house.box_half[box_idx]
  avatars = [(setter, cat.SETTER_BODY_RGB)]
  if solver is not None:
    avatars.append((types.Setter(pos=solver.pos, yaw=solver.yaw), cat.SOLVER_BODY_RGB))
  p0 = 2 + kb
  a0 = p0 + prim_rows.shape[0]
  bits = _key_bits(a0 + 2 * len(avatars))
  # floor, ceiling and avatars: the starting keys
  dz = geo.safe(d[2])
  t_floor = jnp.where(d[2] < -1e-6, -eye[2] / dz, BIG)
  t_ceil = jnp.where((d[2] > 1e-6) & ceiling & (eye[2] < cfg.wall_height),
                     (cfg.wall_height - eye[2]) / dz, BIG)
  init = jnp.minimum(_key(t_floor, 0, bits), _key(t_ceil, 1, bits))
  rows = [
      _rows(1, kind=K_PLANE, mode=M_FLOOR),
      _rows(1, rot=np.diag([1.0, -1.0, -1.0]), kind=K_PLANE, rgb=CEILING_RGB),
      _rows(kb,
            _pad(bc, kb),
            inv_size=1.0 / jnp.maximum(_pad(bh, kb), 1e-6),
            kind=K_BOX,
            mode=jnp.where(_pad(house.box_furn[box_idx], kb) < 0, M_WALL, M_FIXED),
            rgb=_pad(house.box_rgb[box_idx], kb)), prim_rows
  ]
  for i, (av, body_rgb) in enumerate(avatars):
    c_b, r_b, h_b, c_h, r_h = ph.avatar_capsules(av, cfg)
    ob, oh = eye - c_b, eye - c_h
    t_b = geo.ray_cylinder(ob, d, r_b, h_b, False)
    t_h = geo.ray_sphere(oh, jnp.sum(oh * oh) - r_h * r_h, d)
    init = jnp.minimum(init, _key(t_b, a0 + 2 * i, bits))
    init = jnp.minimum(init, _key(t_h, a0 + 2 * i + 1, bits))
    rows += [
        _rows(1, c_b, h=h_b, kind=K_CAPSULE, rgb=body_rgb),
        _rows(1, c_h, kind=K_SPHERE, rgb=cat.SETTER_HEAD_RGB)
    ]
  key = _nearest(init, d, g, (2, (bc - bh - eye).T, (bc + bh - eye).T, box_ok), (p0, sp, bx, cy),
                 bits)
  t, hit_id = _unpack_key(key, bits)
  hit = t < BIG / 2
  tt = jnp.where(hit, t, 0.0)
  p = [eye[j] + tt * d[j] for j in range(3)]
  return _shade(jnp.concatenate(rows, 0)[hit_id], p, d, tt, hit, house, cfg)


def _to_u8(rgb, h, w):
  """rgb f32[h*w, 3] in [0, 1] -> u8[h, w, 3]."""
  return (rgb.reshape(h, w, 3) * 255.0 + 0.5).astype(jnp.uint8)


def render_solver(house, objects, solver, setter, cfg) -> jax.Array:
  """The solver's first-person view: u8[72, 96, 3]."""
  h, w = specs.IMG_H, specs.IMG_W
  eye = ph.eye_pos(solver, cfg)
  dirs = camera_rays(solver.yaw, solver.pitch, h, w, cfg.fov_y)
  planes = _frustum_planes(solver.yaw, solver.pitch, h, w, cfg.fov_y)
  bi, bok = _select_boxes(house, eye, planes, cfg.render_max_boxes)
  oi, ook = _select_objects(objects, eye, planes, cfg.render_max_objects)
  pools = (cfg.render_max_spheres, cfg.render_max_obj_boxes, cfg.render_max_cylinders)
  return _to_u8(trace(house, objects, setter, eye, dirs, cfg, bi, bok, oi, ook, pools=pools), h, w)


def render(state: types.State, cfg) -> jax.Array:
  """The solver's view of a state: u8[72, 96, 3]."""
  return render_solver(state.house, state.objects, state.solver, state.setter, cfg)


def render_human(state: types.State, cfg, mode=None) -> jax.Array:
  """A larger view for people (videos, debugging): u8[H, W, 3] with H, W = cfg.human_view.

  mode 'chase' (default from cfg.human_camera): behind and above the solver, looking at it;
  'top': from high above the middle of the house. No ceiling; both avatars are drawn. All boxes
  and objects are tested (no culling): slow, for people only.
  """
  mode = mode or cfg.human_camera
  h, w = cfg.human_view
  house, objects, solver = state.house, state.objects, state.solver
  if mode == 'top':
    n_side = 2 * cfg.room_size
    eye = jnp.asarray([n_side / 2, n_side / 2 - 0.01, n_side * 1.7], jnp.float32)
    yaw, pitch = jnp.asarray(np.pi / 2), jnp.asarray(-np.pi / 2 + 1e-3)
    fov = 0.75
  elif mode == 'chase':
    f = jnp.stack([jnp.cos(solver.yaw), jnp.sin(solver.yaw)])
    eye = jnp.concatenate([solver.pos - 2.6 * f, jnp.asarray([3.4])])
    yaw, pitch = solver.yaw, jnp.asarray(-0.72)
    fov = 1.1
  else:
    raise ValueError(f"render_human mode must be 'chase' or 'top', got {mode!r}")
  dirs = camera_rays(yaw, pitch, h, w, fov)
  nb = house.box_center.shape[0] - house.room_rect.shape[0]
  bi, bok = _select_boxes(house, eye, None, nb)
  oi, ook = _select_objects(objects, eye, None, objects.mask.shape[0])
  rgb = trace(house,
              objects,
              state.setter,
              eye,
              dirs,
              cfg,
              bi,
              bok,
              oi,
              ook,
              ceiling=False,
              solver=solver)
  return _to_u8(rgb, h, w)
