"""A small synthetic `types.State` (numpy-generated) to test language games without the env.

Rooms in a row, furniture boxes with a top surface (containers: an inside surface), objects on
floors, tops and insides, solver and setter standing on the floor. Not physically simulated.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx import types
from playhouse_mjx.language import names


def fake_state(seed: int,
               n_rooms: int = 2,
               n_furn: int = 5,
               n_obj: int = 8,
               max_rooms: int = 4,
               max_furn: int = 8,
               max_obj: int = 12,
               game=None) -> types.State:
  rng = np.random.default_rng(seed)
  R, F, O, S = max_rooms, max_furn, max_obj, max_rooms + max_furn
  room_rect = np.zeros((R, 4), np.float32)
  for r in range(n_rooms):
    room_rect[r] = (5.0 * r, 0.0, 5.0 * r + 5.0, 5.0)
  room_type = np.zeros((R,), np.int32)
  room_type[:n_rooms] = rng.permutation(len(names.ROOM_NAMES))[:n_rooms]
  furn_kind = np.zeros((F,), np.int32)
  furn_center = np.zeros((F, 3), np.float32)
  furn_half = np.full((F, 3), 0.3, np.float32)
  furn_room = np.full((F,), -1, np.int32)
  surf_rect = np.zeros((S, 4), np.float32)
  surf_z = np.zeros((S,), np.float32)
  surf_furn = np.full((S,), -1, np.int32)
  surf_room = np.zeros((S,), np.int32)
  surf_container = np.zeros((S,), bool)
  surf_mask = np.zeros((S,), bool)
  for r in range(n_rooms):
    surf_rect[r], surf_room[r], surf_mask[r] = room_rect[r], r, True
  containers = [i for i, n in enumerate(names.FURNITURE_NAMES) if n in names.CONTAINER_WORDS]
  for f in range(n_furn):
    r = f % n_rooms
    kind = int(rng.integers(len(names.FURNITURE_NAMES)))
    cont = kind in containers
    height = 0.3 if cont else float(rng.choice([0.45, 0.75, 0.9]))
    cx, cy = 5.0 * r + 0.8 + 1.1 * (f // n_rooms), 4.3
    furn_kind[f], furn_room[f] = kind, r
    furn_center[f] = (cx, cy, height / 2)
    furn_half[f] = (0.4, 0.4, height / 2)
    s = max_rooms + f
    surf_rect[s] = (cx - 0.35, cy - 0.35, cx + 0.35, cy + 0.35)
    surf_z[s] = 0.05 if cont else height
    surf_furn[s], surf_room[s], surf_container[s], surf_mask[s] = f, r, cont, True
  furn_mask = np.arange(F) < n_furn
  furn_colour = rng.integers(len(names.COLOUR_NAMES), size=F).astype(np.int32)
  cat = rng.integers(len(names.OBJECT_NAMES) - (1 if names.DRUM >= 0 else 0),
                     size=O).astype(np.int32)
  cat[cat >= names.DRUM] += 1 if names.DRUM >= 0 else 0
  colour = rng.integers(len(names.COLOUR_NAMES), size=O).astype(np.int32)
  half = np.full((O, 3), 0.08, np.float32)
  pos = np.zeros((O, 3), np.float32)
  live = [s for s in range(S) if surf_mask[s]]
  for o in range(n_obj):
    s = int(rng.choice(live))
    x0, y0, x1, y1 = surf_rect[s]
    m = 0.5 if s < max_rooms else 0.1
    pos[o] = (rng.uniform(x0 + m, x1 - m),
              rng.uniform(y0 + m,
                          min(y1 - m, 3.5) if s < max_rooms else y1 - m), surf_z[s] + half[o, 2])
  mask = np.arange(O) < n_obj
  quat = np.tile(np.array([1, 0, 0, 0], np.float32), (O, 1))
  B = 1
  house = types.House(room_rect=room_rect,
                      room_type=room_type,
                      room_mask=np.arange(R) < n_rooms,
                      door_pos=np.zeros((2, 2), np.float32),
                      door_rooms=np.zeros((2, 2), np.int32),
                      door_mask=np.zeros((2,), bool),
                      box_center=np.zeros((B, 3), np.float32),
                      box_half=np.zeros((B, 3), np.float32),
                      box_rgb=np.zeros((B, 3), np.float32),
                      box_solid=np.zeros((B,), bool),
                      box_furn=np.zeros((B,), np.int32),
                      box_mask=np.zeros((B,), bool),
                      furn_kind=furn_kind,
                      furn_room=furn_room,
                      furn_center=furn_center,
                      furn_half=furn_half,
                      furn_colour=furn_colour,
                      furn_mask=furn_mask,
                      surf_rect=surf_rect,
                      surf_z=surf_z,
                      surf_furn=surf_furn,
                      surf_room=surf_room,
                      surf_container=surf_container,
                      surf_mask=surf_mask)
  objects = types.Objects(category=cat,
                          colour=colour,
                          mask=mask,
                          pos=pos,
                          quat=quat,
                          vel=np.zeros((O, 3), np.float32),
                          half=half,
                          resting=np.ones((O,), bool),
                          angvel=np.zeros((O, 3), np.float32))
  solver = types.Solver(pos=np.array([1.0, 1.0], np.float32),
                        yaw=np.float32(0.0),
                        pitch=np.float32(0.0),
                        vel=np.zeros(2, np.float32),
                        held=np.int32(-1),
                        hold_dist=np.float32(1.0),
                        hold_quat=np.array([1, 0, 0, 0], np.float32),
                        grab_prev=np.bool_(False))
  setter = types.Setter(pos=np.array([2.5, 2.5], np.float32), yaw=np.float32(np.pi))
  from playhouse_mjx.language import game as game_lib  # pylint: disable=g-import-not-at-top
  st = types.State(house=house,
                   objects=objects,
                   solver=solver,
                   setter=setter,
                   game=game if game is not None else game_lib.empty_game(),
                   obs={
                       'rgb': np.zeros((specs.IMG_H, specs.IMG_W, 3), np.uint8),
                       'text': np.zeros((specs.SETTER_TEXT_LEN,), np.int32)
                   },
                   reward=np.float32(0),
                   done=np.bool_(False),
                   t=np.int32(0),
                   key=np.zeros((2,), np.uint32))
  import jax  # pylint: disable=g-import-not-at-top
  return jax.tree.map(jnp.asarray, st)
