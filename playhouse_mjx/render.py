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
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import catalogue as cat
from playhouse_mjx import physics as ph
from playhouse_mjx import specs
from playhouse_mjx import types

BIG = ph.BIG
LIGHT = np.array([0.45, 0.30, 0.84], np.float32) / np.linalg.norm([0.45, 0.30, 0.84])
CEILING_RGB = np.array([0.93, 0.93, 0.90], np.float32)
FOG_RGB = np.array([0.75, 0.76, 0.80], np.float32)
SKY_RGB = np.array([0.55, 0.70, 0.90], np.float32)
DEFAULT_WALL_RGB = np.array([0.80, 0.80, 0.80], np.float32)


def camera_basis(yaw, pitch):
  """Forward, left and up unit vectors of a camera."""
  f = ph.view_dir(yaw, pitch)
  left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw), jnp.zeros_like(yaw)])
  up = jnp.cross(f, left)
  return f, left, up


def camera_rays(yaw, pitch, h, w, fov_y):
  """Unit ray directions [h*w, 3] of a pinhole camera (row-major, top row first)."""
  f, left, up = camera_basis(yaw, pitch)
  ty = np.tan(fov_y / 2)
  tx = ty * w / h
  u = (np.arange(w) + 0.5) / w * 2 - 1
  v = 1 - (np.arange(h) + 0.5) / h * 2
  uu, vv = np.meshgrid(u * tx, v * ty)
  d = f[None] - jnp.asarray(uu.reshape(-1, 1)) * left[None] + jnp.asarray(vv.reshape(-1, 1)) * up[None]
  return d / jnp.linalg.norm(d, axis=-1, keepdims=True)


def _frustum_planes(yaw, pitch, h, w, fov_y):
  """Outward unit normals [4, 3] of the side planes (all through the eye)."""
  f, left, up = camera_basis(yaw, pitch)
  ty = np.tan(fov_y / 2)
  tx = ty * w / h
  ns = jnp.stack([-tx * f - left, -tx * f + left, -ty * f + up, -ty * f - up])
  return ns / jnp.linalg.norm(ns, axis=-1, keepdims=True)


def _room_at(xy, house):
  """Room slot containing xy [..., 2], -1 if none."""
  r = house.room_rect
  ins = ((xy[..., None, 0] >= r[:, 0]) & (xy[..., None, 0] < r[:, 2]) &
         (xy[..., None, 1] >= r[:, 1]) & (xy[..., None, 1] < r[:, 3]) & house.room_mask)
  return jnp.where(jnp.any(ins, -1), jnp.argmax(ins, -1), -1)


def _room_colour(xy, house, table, default):
  room = _room_at(xy, house)
  rgb = jnp.asarray(table)[house.room_type[jnp.maximum(room, 0)]]
  return jnp.where((room >= 0)[..., None], rgb, jnp.asarray(default))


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


def _prim_normal_local(p, ptype, size):
  r, h = size[..., 0:1], size[..., 1:2]
  n_sph = p
  q = p / jnp.maximum(size, 1e-6)
  ax = jnp.argmax(jnp.abs(q), -1)
  n_box = jax.nn.one_hot(ax, 3) * jnp.sign(jnp.take_along_axis(q, ax[..., None], -1))
  cap = jnp.abs(p[..., 2:3]) >= h - 1e-4
  n_cyl = jnp.where(cap, jnp.concatenate([0 * p[..., :2], jnp.sign(p[..., 2:3])], -1),
                    jnp.concatenate([p[..., :2], 0 * p[..., 2:3]], -1))
  n_cap = p - jnp.concatenate([0 * p[..., :2], jnp.clip(p[..., 2:3], -h, h)], -1)
  t = ptype[..., None]
  n = jnp.where(t == cat.SPHERE, n_sph, jnp.where(t == cat.BOX, n_box,
                                                  jnp.where(t == cat.CYLINDER, n_cyl, n_cap)))
  return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-6)


def _object_pools(objects, obj_idx, obj_ok, eye, pools=None):
  """Per-frame pools of the chosen objects' spheres, boxes and cylinders (nearest objects first).

  pools = (Ms, Mb, Mc) caps the primitives tested per type (default: all of the chosen objects').
  Each pool carries its frame constants (ray origin in the primitive's frame) so the per-ray
  work is one small matrix-vector product and the test itself.
  """
  k = obj_idx.shape[0]
  c = objects.category[obj_idx]
  pos = objects.pos[obj_idx]
  rot = ph.quat_to_mat(objects.quat[obj_idx])  # [K, 3, 3]
  rgb_tab = jnp.asarray(cat.COLOUR_RGB)
  own = rgb_tab[objects.colour[obj_idx]]
  ms, mb, mc = pools or (k * cat.MAX_SPH, k * cat.MAX_BOXP, k * cat.MAX_CYL)

  def take(tab, n_per, m):
    loc = jnp.asarray(tab['pos'])[c]  # [K, n, 3]
    centre = (pos[:, None] + jnp.einsum('kij,knj->kni', rot, loc)).reshape(k * n_per, 3)
    col = jnp.asarray(tab['col'])[c]
    rgb = jnp.where((col >= 0)[..., None], rgb_tab[jnp.maximum(col, 0)], own[:, None]).reshape(-1, 3)
    ok = (jnp.asarray(tab['mask'])[c] & obj_ok[:, None]).reshape(-1)
    m = min(m, k * n_per)
    _, sel = jax.lax.top_k(jnp.where(ok, -jnp.arange(k * n_per), -(10 ** 6)), m)
    extra = {kk: jnp.asarray(tab[kk])[c].reshape((k * n_per,) + tab[kk].shape[2:])[sel]
             for kk in tab if kk not in ('pos', 'col', 'mask')}
    objr = jnp.repeat(rot, n_per, 0)[sel]
    return dict(centre=centre[sel], rgb=rgb[sel], ok=ok[sel], objrot=objr, **extra)

  sp = take(cat.RENDER_SPH, cat.MAX_SPH, ms)
  sp['oc'] = eye[None] - sp['centre']
  sp['c'] = jnp.sum(sp['oc'] ** 2, -1) - sp['r'] ** 2
  bx = take(cat.RENDER_BOX, cat.MAX_BOXP, mb)
  bx['rot'] = bx['objrot']
  bx['ol'] = jnp.einsum('mji,mj->mi', bx['rot'], eye[None] - bx['centre'])
  cy = take(cat.RENDER_CYL, cat.MAX_CYL, mc)
  cy['rot'] = jnp.einsum('mij,mjl->mil', cy['objrot'], ph._PERM[cy['axis']])
  cy['ol'] = jnp.einsum('mji,mj->mi', cy['rot'], eye[None] - cy['centre'])
  return sp, bx, cy


def _pool_normal_colour(sp, bx, cy, ip, p):
  """World normal and colour [N, 3] at hit points p of pool primitive ip (concatenated index)."""
  ns, nb = sp['ok'].shape[0], bx['ok'].shape[0]
  i_s = jnp.clip(ip, 0, ns - 1)
  i_b = jnp.clip(ip - ns, 0, nb - 1)
  i_c = jnp.clip(ip - ns - nb, 0, cy['ok'].shape[0] - 1)
  n_s = (p - sp['centre'][i_s]) / jnp.maximum(sp['r'][i_s], 1e-6)[:, None]
  rb = bx['rot'][i_b]
  pl = jnp.einsum('nji,nj->ni', rb, p - bx['centre'][i_b])
  q = pl / jnp.maximum(bx['half'][i_b], 1e-6)
  ax = jnp.argmax(jnp.abs(q), -1)
  n_bl = jax.nn.one_hot(ax, 3) * jnp.sign(jnp.take_along_axis(q, ax[:, None], -1))
  n_b = jnp.einsum('nij,nj->ni', rb, n_bl)
  rc = cy['rot'][i_c]
  pc = jnp.einsum('nji,nj->ni', rc, p - cy['centre'][i_c])
  cap = jnp.abs(pc[:, 2]) >= cy['h'][i_c] - 1e-4
  n_cl = jnp.where(cap[:, None], jnp.stack([0 * pc[:, 0], 0 * pc[:, 0], jnp.sign(pc[:, 2])], -1),
                   pc.at[:, 2].set(0.0))
  n_c = jnp.einsum('nij,nj->ni', rc, n_cl)
  kind = jnp.where(ip < ns, 0, jnp.where(ip < ns + nb, 1, 2))[:, None]
  n = jnp.where(kind == 0, n_s, jnp.where(kind == 1, n_b, n_c))
  n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-6)
  rgb = jnp.where(kind == 0, sp['rgb'][i_s], jnp.where(kind == 1, bx['rgb'][i_b], cy['rgb'][i_c]))
  return n, rgb


def trace(house: types.House, objects: types.Objects, setter: types.Setter, eye, dirs, cfg,
          box_idx, box_ok, obj_idx, obj_ok, ceiling=True, solver=None, pools=None):
  """Shade rays (eye [3], dirs [N, 3]) against the chosen boxes and objects: rgb f32[N, 3]."""
  n = dirs.shape[0]
  # floor / ceiling planes
  dz = ph._safe(dirs[:, 2])
  t_floor = jnp.where(dirs[:, 2] < -1e-6, -eye[2] / dz, BIG)
  t_ceil = jnp.where((dirs[:, 2] > 1e-6) & ceiling & (eye[2] < cfg.wall_height),
                     (cfg.wall_height - eye[2]) / dz, BIG)
  # boxes
  bc, bh = house.box_center[box_idx], house.box_half[box_idx]
  inv = (1.0 / ph._safe(dirs)).T  # [3, N]
  lo_o, hi_o = (bc - bh - eye)[:, :, None], (bc + bh - eye)[:, :, None]  # per frame [K, 3, 1]
  t1, t2 = lo_o * inv[None], hi_o * inv[None]  # [K, 3, N]
  tn = jnp.max(jnp.minimum(t1, t2), 1)
  tf = jnp.min(jnp.maximum(t1, t2), 1)
  tb = jnp.where((tn <= tf) & (tn > ph.EPS) & box_ok[:, None], tn, BIG)  # [K, N]
  ib = jnp.argmin(tb, 0)
  tb_min = jnp.min(tb, 0)
  # object primitives, one pool per type (see _object_pools)
  sp, bx, cy = _object_pools(objects, obj_idx, obj_ok, eye, pools)
  dT = dirs.T  # [3, N]
  # spheres (world frame): |oc + t d|^2 = r^2
  b_s = jnp.einsum('mj,jn->mn', sp['oc'], dT)
  disc_s = b_s * b_s - sp['c'][:, None]
  t_s = -b_s - jnp.sqrt(jnp.maximum(disc_s, 0.0))
  t_s = jnp.where((disc_s >= 0) & (t_s > ph.EPS) & sp['ok'][:, None], t_s, BIG)
  # boxes (object frame)
  dl_b = jnp.einsum('mji,jn->min', bx['rot'], dT)  # [M, 3, N]
  inv_b = 1.0 / ph._safe(dl_b)
  t1 = (-bx['half'][:, :, None] - bx['ol'][:, :, None]) * inv_b
  t2 = (bx['half'][:, :, None] - bx['ol'][:, :, None]) * inv_b
  tn = jnp.max(jnp.minimum(t1, t2), 1)
  tf = jnp.min(jnp.maximum(t1, t2), 1)
  t_b = jnp.where((tn <= tf) & (tn > ph.EPS) & bx['ok'][:, None], tn, BIG)
  # cylinders (prim frame, axis = local z)
  dl_c = jnp.einsum('mji,jn->min', cy['rot'], dT)
  ol_c = cy['ol'][:, :, None]
  t_c = ph.ray_cylinder_local(jnp.moveaxis(jnp.broadcast_to(ol_c, dl_c.shape), 1, 2),
                              jnp.moveaxis(dl_c, 1, 2), cy['r'][:, None], cy['h'][:, None], True)
  t_c = jnp.where(cy['ok'][:, None], t_c, BIG)
  t_all = jnp.concatenate([t_s, t_b, t_c], 0)  # [Ms + Mb + Mc, N]
  ip = jnp.argmin(t_all, 0)
  tp_min = jnp.min(t_all, 0)
  # avatars: setter always, the solver only in views from outside it
  avatars = [(setter, cat.SETTER_BODY_RGB)]
  if solver is not None:
    avatars.append((types.Setter(pos=solver.pos, yaw=solver.yaw), cat.SOLVER_BODY_RGB))
  t_av, av_rgb, av_n = jnp.full((n,), BIG), jnp.zeros((n, 3)), jnp.zeros((n, 3))
  for av, body_rgb in avatars:
    c_b, r_b, h_b, c_h, r_h = ph.avatar_capsules(av, cfg)
    t_body = ph.ray_cylinder_local((eye - c_b)[None], dirs, r_b, h_b, False)
    t_head = ph.ray_sphere_local((eye - c_h)[None], dirs, r_h)
    t_this = jnp.minimum(t_body, t_head)
    p = eye[None] + t_this[:, None] * dirs
    rel_b = p - c_b
    n_body = rel_b - jnp.stack([0 * p[:, 0], 0 * p[:, 0], jnp.clip(rel_b[:, 2], -h_b, h_b)], -1)
    n_this = jnp.where((t_head < t_body)[:, None], p - c_h, n_body)
    rgb_this = jnp.where((t_head < t_body)[:, None], jnp.asarray(cat.SETTER_HEAD_RGB),
                         jnp.asarray(body_rgb))
    closer = t_this < t_av
    t_av = jnp.where(closer, t_this, t_av)
    av_rgb = jnp.where(closer[:, None], rgb_this, av_rgb)
    av_n = jnp.where(closer[:, None], n_this, av_n)
  # nearest of everything
  ts = jnp.stack([t_floor, t_ceil, tb_min, tp_min, t_av], -1)
  which = jnp.argmin(ts, -1)
  t = jnp.min(ts, -1)
  hit = t < BIG / 2
  tt = jnp.where(hit, t, 0.0)
  p = eye[None] + tt[:, None] * dirs
  # normals and colours per kind
  bci, bhi = bc[ib], bh[ib]
  qb = (p - bci) / jnp.maximum(bhi, 1e-6)
  axb = jnp.argmax(jnp.abs(qb), -1)
  n_box = jax.nn.one_hot(axb, 3) * jnp.sign(jnp.take_along_axis(qb, axb[:, None], -1))
  gbox = box_idx[ib]
  is_wall = house.box_furn[gbox] < 0
  wall_rgb = _room_colour((p + 0.06 * n_box)[:, :2], house, cat.ROOM_WALL_RGB, DEFAULT_WALL_RGB)
  box_rgb = jnp.where(is_wall[:, None], wall_rgb, house.box_rgb[gbox])
  n_prim, prim_rgb = _pool_normal_colour(sp, bx, cy, ip, p)
  floor_rgb = _room_colour(p[:, :2], house, cat.ROOM_FLOOR_RGB, DEFAULT_WALL_RGB)
  checker = ((jnp.floor(p[:, 0] * 2) + jnp.floor(p[:, 1] * 2)) % 2)[:, None]
  floor_rgb = floor_rgb * (0.94 + 0.06 * checker)
  av_n = av_n / jnp.maximum(jnp.linalg.norm(av_n, axis=-1, keepdims=True), 1e-6)
  up = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 1.0]), (n, 3))
  normals = jnp.stack([up, -up, n_box, n_prim, av_n], 1)
  colours = jnp.stack([floor_rgb, jnp.broadcast_to(jnp.asarray(CEILING_RGB), (n, 3)), box_rgb,
                       prim_rgb, av_rgb], 1)
  nrm = jnp.take_along_axis(normals, which[:, None, None], 1)[:, 0]
  col = jnp.take_along_axis(colours, which[:, None, None], 1)[:, 0]
  lam = jnp.maximum(jnp.sum(nrm * jnp.asarray(LIGHT), -1), 0.0)
  head = jnp.maximum(-jnp.sum(nrm * dirs, -1), 0.0)
  shade = 0.38 + 0.42 * lam + 0.25 * head
  rgb = col * shade[:, None]
  fog = 0.35 * jnp.clip(tt / cfg.fog_dist, 0.0, 1.0)[:, None]
  rgb = rgb * (1 - fog) + jnp.asarray(FOG_RGB) * fog
  rgb = jnp.where(hit[:, None], rgb, jnp.asarray(SKY_RGB))
  return jnp.clip(rgb, 0.0, 1.0)


def _to_u8(rgb, h, w):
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
  rgb = trace(house, objects, state.setter, eye, dirs, cfg, bi, bok, oi, ook, ceiling=False,
              solver=solver)
  return _to_u8(rgb, h, w)
