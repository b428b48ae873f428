"""Playhouse configuration (ml_collections) and its validation.

`default_config()` is the house of the paper-scale experiments; `tiny_config()` is a small house
for CPU tests and the README's first command. Slot maxima (`max_*`) fix array shapes; the
`num_*` fields say how many slots a generated house fills.
"""
from __future__ import annotations

import ml_collections


def default_config() -> ml_collections.ConfigDict:
  c = ml_collections.ConfigDict()
  # --- house layout -------------------------------------------------------------------------
  c.min_rooms = 1  # rooms are cells of a 2x2 grid joined by doors
  c.max_rooms = 4
  c.room_size = 5.0  # metres, side of a square room cell
  c.wall_height = 2.5
  c.wall_thickness = 0.1
  c.door_width = 1.2
  c.max_furniture = 16  # slots
  c.furniture_per_room = (2, 4)  # inclusive range per room
  c.max_objects = 20  # slots
  c.num_objects = 16  # objects placed per house (default about 16)
  c.enable_drum = False  # the new-noun object, off except for the transfer experiment
  # --- avatars and physics ------------------------------------------------------------------
  c.dt = 1.0 / 15.0  # one env step
  c.substeps = 2
  c.avatar_radius = 0.25
  c.eye_height = 1.3
  c.max_speed = 2.0  # m/s at full move
  c.max_turn = 3.0  # rad/s at full look
  c.max_pitch = 1.2  # |pitch| limit, radians
  c.reach = 2.0  # grab reach from the eye, metres
  c.hold_dist = (0.6, 1.6)  # push/pull range of the held object
  c.gravity = 9.81
  # --- camera -------------------------------------------------------------------------------
  c.fov_y = 1.0  # radians (about 57 degrees)
  c.human_view = (240, 320)  # (H, W) of the third-person / top-down view for people
  # --- episodes and language games ----------------------------------------------------------
  c.episode_steps = 4500  # 5 minutes at 15 Hz
  c.instr_timeout = 1200  # steps an instruction may take before the setter moves on
  c.instr_per_episode = 4
  c.enable_clear = False  # the new-verb prompt, off except for the transfer experiment
  c.render_every_step = True  # env.step renders; macro_step renders once per 8 steps
  return c


def tiny_config() -> ml_collections.ConfigDict:
  """A small house for CPU tests and quick runs."""
  c = default_config()
  c.max_rooms = 2
  c.max_furniture = 6
  c.furniture_per_room = (1, 3)
  c.max_objects = 8
  c.num_objects = 6
  c.episode_steps = 600
  c.instr_timeout = 300
  c.instr_per_episode = 2
  return c
