"""Procedural house generation inside jit/vmap: key -> (House, Objects, Solver, Setter).

Layout (why it is this way: every house valid by construction, no rejection sampling, fixed shapes)
- Rooms are cells of a 2x2 grid of `room_size` squares. The cells are taken in the cyclic order
  SW, SE, NE, NW (consecutive cells share a wall), `n` of them starting at a random cell: that gives
  one room, two side by side, an L of three or the full 2x2. Room slot r is the r-th cell taken.
- Consecutive rooms are joined by a door (width `door_width`) in the middle third of their shared
  wall, so the rooms form a chain and are all connected; a full 2x2 house closes the loop with a
  fourth door half of the time.
- Every grid edge carries a wall (two boxes, split at the door gap or at the midpoint) if a room
  lies on either side of it.
- Each room has 8 furniture *sites*: 4 corners and the middles of its 4 walls. Each wall is split in
  thirds of length `site = (room_size - wall_thickness) / 3`; corner sites own the outer thirds
  and middle sites the centre third (depth at most `catalogue.MAX_FURN_D`), so sites never overlap.
  Middle sites of walls with a door are never used, so a door's approach is always free, and so
  is the plus-shaped middle of the room (the expert plans room centre -> door -> room centre).
- Objects are placed on *spots*: a 4x4 grid in the middle of each room's floor and the spots of
  each furniture surface (tops, shelves, container insides; see catalogue). Each object takes a
  free spot it fits (footprint and height), so nothing interpenetrates at reset. Objects are
  turned by quarter turns about z so that their axis-aligned boxes stay exact.
- The solver starts in room 0 on one arm of the free plus, the setter on the opposite arm.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import catalogue as cat
from playhouse_mjx import types

# Chain order of the 2x2 grid cells: consecutive cells (cyclically) share a wall.
CELLS = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.int32)
N_EDGES_INNER = 4
# Inner edge e lies between chain cells e and e+1: (line axis, line coord in cells, lo, hi).
# axis 0: the wall is the line x = const running along y; axis 1: y = const running along x.
_INNER = [(0, 1, 0, 1), (1, 1, 1, 2), (0, 1, 1, 2), (1, 1, 0, 1)]
# Outer edges: (cell, axis, coord, lo, hi).
_OUTER = [(0, 1, 0, 0, 1), (0, 0, 0, 0, 1), (1, 1, 0, 1, 2), (1, 0, 2, 0, 1), (2, 1, 2, 1, 2),
          (2, 0, 2, 1, 2), (3, 1, 2, 0, 1), (3, 0, 0, 1, 2)]
N_WALL_BOXES = 2 * (len(_INNER) + len(_OUTER))  # 24
# Walls of a room in order S, E, N, W: inward normal n and along-wall unit u = rot90(-n).
WALL_N = np.array([(0, 1), (-1, 0), (0, -1), (1, 0)], np.float32)
WALL_U = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)], np.float32)
# Which inner edge (door slot) each wall of each chain cell sits on, -1 for outer walls.
CELL_WALL_EDGE = np.array([[-1, 0, 3, -1], [-1, -1, 1, 0], [1, -1, -1, 2], [3, 2, -1, -1]],
                          np.int32)
# Sites: corners SW, SE, NE, NW (signs) with their two candidate walls, then middles S, E, N, W.
CORNER_SIGN = np.array([(-1, -1), (1, -1), (1, 1), (-1, 1)], np.float32)
CORNER_WALLS = np.array([(0, 3), (0, 1), (2, 1), (2, 3)], np.int32)
N_SITES = 8
# Along-wall sign of each site's corner for each wall (0 for middle sites): dot(corner, u).
SITE_WALL_SIGN = np.concatenate([CORNER_SIGN @ WALL_U.T,
                                 np.zeros((4, 4), np.float32)]).astype(np.float32)
FLOOR_GRID = np.array([-0.6, -0.2, 0.2, 0.6], np.float32)
FLOOR_SPOTS = len(FLOOR_GRID)**2
FLOOR_SPOT_R = 0.19  # footprint half extent that fits a floor spot
FURN_GAP = 0.03  # gap between furniture and walls


def _randint(key, shape, lo, hi):
  """Uniform integers in [lo, hi) (hi may be traced). Cheaper to compile than jax.random.randint."""
  u = jax.random.uniform(key, shape)
  return jnp.clip(lo + jnp.floor(u * (hi - lo)).astype(jnp.int32), lo, hi - 1).astype(jnp.int32)


def _categorical(key, weights, shape):
  """Draw indices by non-negative weights [..., K] (broadcast to shape + (K,)) by inverse CDF."""
  w = jnp.broadcast_to(weights, tuple(shape) + weights.shape[-1:])
  cdf = jnp.cumsum(w, -1)
  u = jax.random.uniform(key, tuple(shape))[..., None] * cdf[..., -1:]
  return jnp.clip(jnp.sum(u >= cdf, -1), 0, weights.shape[-1] - 1).astype(jnp.int32)


def sizes(cfg) -> dict:
  """Static slot counts of a house for this config."""
  R, F = cfg.max_rooms, cfg.max_furniture
  return dict(R=R,
              D=N_EDGES_INNER,
              F=F,
              B=R + N_WALL_BOXES + F * cat.MAX_PARTS,
              S=R + F * cat.MAX_SURFS,
              O=cfg.max_objects,
              P=R * FLOOR_SPOTS + F * cat.MAX_SPOTS)


def geometry(cfg) -> dict:
  """Derived lengths: interior half size `a`, site length, arm distance of the avatars' starts."""
  a = (cfg.room_size - cfg.wall_thickness) / 2
  site = 2 * a / 3
  inner = FLOOR_GRID.max() + FLOOR_SPOT_R + cfg.avatar_radius  # clear of floor objects
  outer = a - cat.MAX_FURN_D - FURN_GAP - cfg.avatar_radius  # clear of middle-site furniture
  return dict(a=a, site=site, arm=(inner + outer) / 2, arm_lo=inner, arm_hi=outer)


def _rooms(key, cfg):
  """Number of rooms, start cell, room slots of cells, doors."""
  R = cfg.max_rooms
  k1, k2, k3, k4 = jax.random.split(key, 4)
  n = _randint(k1, (), cfg.min_rooms, cfg.max_rooms + 1)
  s = _randint(k2, (), 0, 4)
  cell_slot = (jnp.arange(4) - s) % 4  # room slot of each chain cell
  cell_valid = cell_slot < n
  cell_room = jnp.where(cell_valid, cell_slot, -1)
  loop = jax.random.bernoulli(k3)
  e = jnp.arange(4)
  both = cell_valid[e] & cell_valid[(e + 1) % 4]
  is_loop_link = e == (s + 3) % 4
  door = both & ((n < 4) | ~is_loop_link | loop)
  site = 2 * ((cfg.room_size - cfg.wall_thickness) / 2) / 3
  max_off = max(0.0, site / 2 - cfg.door_width / 2 - 0.05)
  door_off = jax.random.uniform(k4, (4,), minval=-max_off, maxval=max_off)
  # room slot r -> chain cell
  slot_cell = (jnp.arange(R) + s) % 4
  return n, s, cell_valid, cell_room, door, door_off, slot_cell


def _walls(cfg, cell_valid, door, door_off):
  L, wt, h = cfg.room_size, cfg.wall_thickness, cfg.wall_height
  centres, halves, masks = [], [], []
  edges = [(e, ax, c, lo, hi, e, (e + 1) % 4) for e, (ax, c, lo, hi) in enumerate(_INNER)]
  edges += [(-1, ax, c, lo, hi, cell, cell) for cell, ax, c, lo, hi in _OUTER]
  for e, ax, c, lo, hi, ca, cb in edges:
    exists = cell_valid[ca] | cell_valid[cb]
    lo_m, hi_m = lo * L - wt / 2, hi * L + wt / 2
    if e >= 0:
      has_door = door[e]
      mid = (lo + hi) * L / 2 + jnp.where(has_door, door_off[e], 0.0)
      gap = jnp.where(has_door, cfg.door_width / 2, 0.0)
    else:
      mid, gap = jnp.asarray((lo + hi) * L / 2), jnp.asarray(0.0)
    for a0, a1 in ((lo_m, mid - gap), (mid + gap, hi_m)):
      along_c, along_h = (a0 + a1) / 2, (a1 - a0) / 2
      fixed = jnp.asarray(c * L, jnp.float32)
      if ax == 0:  # line x = const, runs along y
        centres.append(jnp.stack([fixed, along_c, jnp.asarray(h / 2)]))
        halves.append(jnp.stack([jnp.asarray(wt / 2), along_h, jnp.asarray(h / 2)]))
      else:
        centres.append(jnp.stack([along_c, fixed, jnp.asarray(h / 2)]))
        halves.append(jnp.stack([along_h, jnp.asarray(wt / 2), jnp.asarray(h / 2)]))
      masks.append(exists)
  return (jnp.stack(centres).astype(jnp.float32), jnp.stack(halves).astype(jnp.float32),
          jnp.stack(masks))


def _local_to_world(centre2, w, pxy):
  """Wall-frame (x along wall, y into room) offsets [..., 2] -> world xy, for wall index w."""
  u, n = jnp.asarray(WALL_U)[w], jnp.asarray(WALL_N)[w]
  return centre2[..., None, :] + pxy[..., 0:1] * u[..., None, :] + pxy[..., 1:2] * n[..., None, :]


def _swap_xy(v, w):
  """Swap x/y of half extents [..., P, k>=2] for pieces on E/W walls (odd w)."""
  odd = (w % 2 == 1)[..., None, None]
  sw = jnp.concatenate([v[..., 1:2], v[..., 0:1], v[..., 2:]], axis=-1)
  return jnp.where(odd, sw, v)


def _furniture(key, cfg, n, slot_cell, room_type, door):
  """Choose sites and kinds per room, pack them into F slots, return per-slot placement."""
  R, F = cfg.max_rooms, cfg.max_furniture
  g = geometry(cfg)
  a = g['a']
  k1, k2, k3, k4, k5 = jax.random.split(key, 5)
  lo, hi = cfg.furniture_per_room
  count = _randint(k1, (R,), lo, hi + 1)
  # Sites usable: middles of walls with a door are not.
  wall_edge = jnp.asarray(CELL_WALL_EDGE)[slot_cell]  # [R, 4]
  wall_door = jnp.where(wall_edge >= 0, door[jnp.maximum(wall_edge, 0)], False)
  usable = jnp.concatenate([jnp.ones((R, 4), bool), ~wall_door], axis=1)  # [R, 8]
  rnd = jax.random.uniform(k2, (R, N_SITES))
  v = jnp.where(usable, rnd, 2.0)
  rank = jnp.sum(v[:, None, :] < v[:, :, None], -1)  # rank of each site's draw within its room
  include = usable & (rank < count[:, None]) & (jnp.arange(R) < n)[:, None]
  kind = _categorical(k3, jnp.asarray(cat.ROOM_FURN_W)[room_type][:, None, :], (R, N_SITES))
  corner_pick = _randint(k4, (R, 4), 0, 2)
  corner_wall = jnp.take_along_axis(jnp.asarray(CORNER_WALLS)[None].repeat(R, 0),
                                    corner_pick[..., None],
                                    axis=2)[..., 0]
  wall = jnp.concatenate([corner_wall, jnp.broadcast_to(jnp.arange(4), (R, 4))], axis=1)
  colour = jnp.asarray(cat.FURNITURE_COLOURS)[_randint(k5, (R, N_SITES), 0,
                                                       len(cat.FURNITURE_COLOURS))]
  # Placement in world coordinates per (room, site).
  cells = jnp.asarray(CELLS)[slot_cell].astype(jnp.float32)  # [R, 2]
  centre_room = (cells + 0.5) * cfg.room_size  # [R, 2]
  size = jnp.asarray(cat.FURN_SIZE)[kind]  # [R, 8, 3]
  wlen, dep = size[..., 0], size[..., 1]
  u, nrm = jnp.asarray(WALL_U)[wall], jnp.asarray(WALL_N)[wall]  # [R, 8, 2]
  s_corner = jnp.asarray(SITE_WALL_SIGN)[jnp.arange(N_SITES)[None, :], wall]  # +-1 / 0
  along = s_corner * (a - FURN_GAP - wlen / 2)
  centre2 = centre_room[:,
                        None, :] + along[..., None] * u + (-a + FURN_GAP + dep / 2)[..., None] * nrm
  # Pack included (room, site) pairs into furniture slots, room-major.
  inc = include.reshape(-1)
  slot = jnp.cumsum(inc) - 1
  keep = inc & (slot < F)
  idx = jnp.where(keep, slot, F)

  def pack(x, fill):
    x = x.reshape((R * N_SITES,) + x.shape[2:])
    out = jnp.full((F,) + x.shape[1:], fill, x.dtype)
    return out.at[idx].set(x, mode='drop')

  room_of = jnp.broadcast_to(jnp.arange(R)[:, None], (R, N_SITES))
  return dict(mask=pack(inc, False),
              kind=pack(kind, 0),
              wall=pack(wall, 0),
              centre2=pack(centre2, 0.0),
              room=pack(room_of, -1),
              colour=pack(colour, 0))


def _furniture_geometry(fu):
  """Per-slot parts (boxes), surfaces and spots in world coordinates."""
  kind, w, c2, m = fu['kind'], fu['wall'], fu['centre2'], fu['mask']
  pc = jnp.asarray(cat.FURN_PART_C)[kind]  # [F, P, 3]
  ph = jnp.asarray(cat.FURN_PART_H)[kind]
  pxy = _local_to_world(c2, w, pc[..., :2])
  part_c = jnp.concatenate([pxy, pc[..., 2:]], -1)
  part_h = _swap_xy(ph, w)
  pcol = jnp.asarray(cat.FURN_PART_COLOUR)[kind]
  part_rgb = jnp.where((pcol >= 0)[..., None],
                       jnp.asarray(cat.COLOUR_RGB)[jnp.maximum(pcol, 0)],
                       jnp.asarray(cat.COLOUR_RGB)[fu['colour']][:, None, :])
  part_m = jnp.asarray(cat.FURN_PART_MASK)[kind] & m[:, None]
  sr = jnp.asarray(cat.FURN_SURF_RECT)[kind]  # [F, S, 4]
  p0 = _local_to_world(c2, w, sr[..., 0:2])
  p1 = _local_to_world(c2, w, sr[..., 2:4])
  surf_rect = jnp.concatenate([jnp.minimum(p0, p1), jnp.maximum(p0, p1)], -1)
  surf_z = jnp.asarray(cat.FURN_SURF_Z)[kind]
  surf_in = jnp.asarray(cat.FURN_SURF_INSIDE)[kind]
  surf_m = jnp.asarray(cat.FURN_SURF_MASK)[kind] & m[:, None]
  qp = jnp.asarray(cat.FURN_SPOT_POS)[kind]
  spot_xy = _local_to_world(c2, w, qp[..., :2])
  spot = dict(pos=jnp.concatenate([spot_xy, qp[..., 2:]], -1),
              r=jnp.asarray(cat.FURN_SPOT_R)[kind],
              h=jnp.asarray(cat.FURN_SPOT_H)[kind],
              surf=jnp.asarray(cat.FURN_SPOT_SURF)[kind],
              mask=jnp.asarray(cat.FURN_SPOT_MASK)[kind] & m[:, None])
  size = jnp.asarray(cat.FURN_SIZE)[kind]
  fhalf = _swap_xy(size[:, None, :] / 2, w)[:, 0]
  fcentre = jnp.concatenate([c2, size[:, 2:3] / 2], -1)
  return part_c, part_h, part_rgb, part_m, surf_rect, surf_z, surf_in, surf_m, spot, fcentre, fhalf


def _place_objects(key, cfg, spot_pos, spot_r, spot_h, spot_surf, spot_mask):
  """Categories, colours and a distinct fitting spot per object (sequential scan over objects)."""
  O = cfg.max_objects
  n_cat = len(cat.OBJECT_NAMES) if cfg.enable_drum else len(cat.OBJECT_NAMES) - 1
  k1, k2, k3, k4, k5 = jax.random.split(key, 5)
  category = _randint(k1, (O,), 0, n_cat)
  colour = jnp.asarray(cat.OBJECT_COLOURS)[_randint(k2, (O,), 0, len(cat.OBJECT_COLOURS))]
  turn = _randint(k3, (O,), 0, 4)
  half = jnp.asarray(cat.OBJ_HALF)[category]
  foot = jnp.asarray(cat.OBJ_FOOT)[category]
  pick_rnd = jax.random.uniform(k4, (O, spot_pos.shape[0]))
  jitter = jax.random.uniform(k5, (O, 2), minval=-1.0, maxval=1.0)

  def body(taken, i):
    fits = spot_mask & ~taken & (spot_r >= foot[i]) & (spot_h >= 2 * half[i, 2])
    fits = fits & (i < cfg.num_objects)
    score = jnp.where(fits, pick_rnd[i], -1.0)
    j = jnp.argmax(score)
    ok = fits[j]
    taken = taken.at[j].set(taken[j] | ok)
    return taken, (j, ok)

  _, (spot, ok) = jax.lax.scan(body, jnp.zeros(spot_pos.shape[0], bool), jnp.arange(O))
  slack = jnp.maximum(spot_r[spot] - foot, 0.0)
  xy = spot_pos[spot, :2] + jitter * slack[:, None]
  z = spot_pos[spot, 2] + half[:, 2]
  pos = jnp.where(ok[:, None], jnp.concatenate([xy, z[:, None]], -1), 0.0)
  ang = turn.astype(jnp.float32) * (jnp.pi / 2)
  quat = jnp.stack([jnp.cos(ang / 2), jnp.zeros(O), jnp.zeros(O), jnp.sin(ang / 2)], -1)
  return types.Objects(category=category,
                       colour=colour,
                       mask=ok,
                       pos=pos.astype(jnp.float32),
                       quat=quat.astype(jnp.float32),
                       vel=jnp.zeros((O, 3), jnp.float32),
                       half=half.astype(jnp.float32),
                       resting=jnp.ones((O,), bool),
                       angvel=jnp.zeros((O, 3), jnp.float32)), spot_surf[spot]


def generate(key: jax.Array, cfg):
  """Key -> (House, Objects, Solver, Setter, object_surface i32[O]). Pure, fixed shapes."""
  R, F = cfg.max_rooms, cfg.max_furniture
  L = cfg.room_size
  g = geometry(cfg)
  k_room, k_type, k_furn, k_obj, k_av, k_yaw = jax.random.split(key, 6)
  n, s, cell_valid, cell_room, door, door_off, slot_cell = _rooms(k_room, cfg)
  room_mask = jnp.arange(R) < n
  room_type = _randint(k_type, (R,), 0, len(cat.ROOM_NAMES))
  cells = jnp.asarray(CELLS)[slot_cell].astype(jnp.float32)
  room_rect = jnp.concatenate([cells * L, (cells + 1) * L], -1)
  centre_room = (cells + 0.5) * L
  # Doors (slot = inner edge index).
  door_c = []
  for e, (ax, c, lo, hi) in enumerate(_INNER):
    mid = (lo + hi) * L / 2 + door_off[e]
    door_c.append(
        jnp.stack([jnp.asarray(c * L, jnp.float32), mid]) if ax ==
        0 else jnp.stack([mid, jnp.asarray(c * L, jnp.float32)]))
  door_pos = jnp.stack(door_c).astype(jnp.float32)
  e = jnp.arange(4)
  door_rooms = jnp.stack([cell_room[e], cell_room[(e + 1) % 4]], -1).astype(jnp.int32)
  # Walls and floors.
  wall_c, wall_h, wall_m = _walls(cfg, cell_valid, door, door_off)
  floor_c = jnp.concatenate([centre_room, jnp.full((R, 1), -0.05)], -1)
  floor_h = jnp.broadcast_to(jnp.asarray([L / 2, L / 2, 0.05], jnp.float32), (R, 3))
  floor_rgb = jnp.asarray(cat.ROOM_FLOOR_RGB)[room_type]
  wall_rgb = jnp.full((N_WALL_BOXES, 3), 0.85, jnp.float32)
  # Furniture.
  fu = _furniture(k_furn, cfg, n, slot_cell, room_type, door)
  (part_c, part_h, part_rgb, part_m, fs_rect, fs_z, fs_in, fs_m, fspot, fcentre,
   fhalf) = _furniture_geometry(fu)
  P = cat.MAX_PARTS
  box_center = jnp.concatenate([floor_c, wall_c, part_c.reshape(F * P, 3)]).astype(jnp.float32)
  box_half = jnp.concatenate([floor_h, wall_h, part_h.reshape(F * P, 3)]).astype(jnp.float32)
  box_rgb = jnp.concatenate([floor_rgb, wall_rgb, part_rgb.reshape(F * P, 3)]).astype(jnp.float32)
  box_solid = jnp.concatenate(
      [jnp.zeros(R, bool), jnp.ones(N_WALL_BOXES, bool),
       jnp.ones(F * P, bool)])
  box_furn = jnp.concatenate(
      [jnp.full(R + N_WALL_BOXES, -1, jnp.int32),
       jnp.repeat(jnp.arange(F, dtype=jnp.int32), P)])
  box_mask = jnp.concatenate([room_mask, wall_m, part_m.reshape(-1)])
  # Surfaces: room floors (interior rectangles) then furniture surfaces.
  Sm = cat.MAX_SURFS
  wt2 = cfg.wall_thickness / 2
  floor_rect = room_rect + jnp.asarray([wt2, wt2, -wt2, -wt2], jnp.float32)
  surf_rect = jnp.concatenate([floor_rect, fs_rect.reshape(F * Sm, 4)]).astype(jnp.float32)
  surf_z = jnp.concatenate([jnp.zeros(R), fs_z.reshape(-1)]).astype(jnp.float32)
  surf_furn = jnp.concatenate(
      [jnp.full(R, -1, jnp.int32),
       jnp.repeat(jnp.arange(F, dtype=jnp.int32), Sm)])
  surf_room = jnp.concatenate([jnp.arange(R, dtype=jnp.int32),
                               jnp.repeat(fu['room'], Sm)]).astype(jnp.int32)
  surf_container = jnp.concatenate([jnp.zeros(R, bool), fs_in.reshape(-1)])
  surf_mask = jnp.concatenate([room_mask, fs_m.reshape(-1)])
  house = types.House(room_rect=room_rect.astype(jnp.float32),
                      room_type=room_type.astype(jnp.int32),
                      room_mask=room_mask,
                      door_pos=door_pos,
                      door_rooms=door_rooms,
                      door_mask=door,
                      box_center=box_center,
                      box_half=box_half,
                      box_rgb=box_rgb,
                      box_solid=box_solid,
                      box_furn=box_furn,
                      box_mask=box_mask,
                      furn_kind=fu['kind'].astype(jnp.int32),
                      furn_room=fu['room'].astype(jnp.int32),
                      furn_center=fcentre.astype(jnp.float32),
                      furn_half=fhalf.astype(jnp.float32),
                      furn_colour=fu['colour'].astype(jnp.int32),
                      furn_mask=fu['mask'],
                      surf_rect=surf_rect,
                      surf_z=surf_z,
                      surf_furn=surf_furn,
                      surf_room=surf_room,
                      surf_container=surf_container,
                      surf_mask=surf_mask)
  objects, obj_surf = _place_objects(k_obj, cfg, *_object_spots(centre_room, room_mask, fspot))
  solver, setter = _avatars(k_av, k_yaw, cfg, g, centre_room)
  return house, objects, solver, setter, obj_surf.astype(jnp.int32)


def _object_spots(centre_room, room_mask, fspot):
  """Where objects may stand: the floor grid of every room, then the furniture's spots ->
  (pos [S, 3], radius [S], clearance height [S], surface id [S], mask [S])."""
  R, F, Q, Sm = room_mask.shape[0], fspot['pos'].shape[0], cat.MAX_SPOTS, cat.MAX_SURFS
  gx, gy = np.meshgrid(FLOOR_GRID, FLOOR_GRID, indexing='ij')
  grid = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], -1))  # [16, 2]
  fl_xy = centre_room[:, None, :] + grid[None]
  fl_pos = jnp.concatenate([fl_xy, jnp.zeros((R, FLOOR_SPOTS, 1))], -1).reshape(-1, 3)
  spot_pos = jnp.concatenate([fl_pos, fspot['pos'].reshape(F * Q, 3)])
  spot_r = jnp.concatenate([jnp.full(R * FLOOR_SPOTS, FLOOR_SPOT_R), fspot['r'].reshape(-1)])
  spot_h = jnp.concatenate([jnp.full(R * FLOOR_SPOTS, 2.0), fspot['h'].reshape(-1)])
  spot_surf = jnp.concatenate([
      jnp.repeat(jnp.arange(R), FLOOR_SPOTS),
      (R + jnp.arange(F)[:, None] * Sm + fspot['surf']).reshape(-1)
  ])
  spot_mask = jnp.concatenate([jnp.repeat(room_mask, FLOOR_SPOTS), fspot['mask'].reshape(-1)])
  return spot_pos, spot_r, spot_h, spot_surf, spot_mask


def _avatars(k_av, k_yaw, cfg, g, centre_room):
  """Solver and setter on opposite arms of the free plus in room 0, the setter facing the
  solver, the solver facing a random way -> (Solver, Setter)."""
  arm = _randint(k_av, (), 0, 4)
  dirs = jnp.asarray([(1, 0), (0, 1), (-1, 0), (0, -1)], jnp.float32)
  solver_xy = centre_room[0] + g['arm'] * dirs[arm]
  setter_xy = centre_room[0] - g['arm'] * dirs[arm]
  d = solver_xy - setter_xy
  solver = types.Solver(pos=solver_xy.astype(jnp.float32),
                        yaw=jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi),
                        pitch=jnp.zeros((), jnp.float32),
                        vel=jnp.zeros((2,), jnp.float32),
                        held=jnp.full((), -1, jnp.int32),
                        hold_dist=jnp.asarray(sum(cfg.hold_dist) / 2, jnp.float32),
                        hold_quat=jnp.asarray([1, 0, 0, 0], jnp.float32),
                        grab_prev=jnp.zeros((), bool))
  setter = types.Setter(pos=setter_xy.astype(jnp.float32),
                        yaw=jnp.arctan2(d[1], d[0]).astype(jnp.float32))
  return solver, setter


def ensure_drum(state):
  """Turn one object into a drum when the house has none (drum probes and gate games need one).

  Picks the active object with the largest footprint (it stood on a spot at least that big),
  swaps its category to the drum's and re-seats it on the same support height.
  """
  drum = cat.OBJECT_NAMES.index('drum')
  ob = state.objects
  has = (ob.mask & (ob.category == drum)).any()
  foot = jnp.asarray(cat.OBJ_FOOT)[ob.category]
  o = jnp.argmax(jnp.where(ob.mask, foot, -1.0))
  dh = jnp.asarray(cat.OBJ_HALF, jnp.float32)[drum]
  bottom = ob.pos[o, 2] - ob.half[o, 2]
  new = ob.replace(category=ob.category.at[o].set(drum),
                   half=ob.half.at[o].set(dh),
                   pos=ob.pos.at[o, 2].set(bottom + dh[2]))
  objects = jax.tree.map(lambda a, b: jnp.where(has | ~ob.mask.any(), a, b), ob, new)
  return state.replace(objects=objects)
