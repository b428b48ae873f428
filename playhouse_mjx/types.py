"""The Playhouse state: fixed-size slots plus masks, one pytree per episode.

Everything here is a `flax.struct.dataclass` so that `reset`/`step` stay pure and the whole state
can be `jit`-ed, `vmap`-ed and scanned. Slot counts come from the config (`max_*` fields); unused
slots have `mask == False` and neither collide, render nor get referred to by the setter.

Frame: metres, z up, x east, y north. Yaw 0 looks along +x, positive yaw turns left (towards +y).
Pitch 0 is level, positive pitch looks up. Quaternions are (w, x, y, z).

Ownership: `House`, `Objects`, `Solver`, `Setter` are filled by `house.py` / `physics.py`;
`Game` is owned by `language/` (setter, judge); the expert only reads.
"""
from __future__ import annotations

from typing import Any

import jax
from flax import struct

Array = jax.Array


@struct.dataclass
class House:
  """Static geometry of one procedurally generated house (never changes within an episode)."""
  # Rooms [R]: axis-aligned rectangles (x0, y0, x1, y1) on a grid.
  room_rect: Array  # f32[R, 4]
  room_type: Array  # i32[R]   index into catalogue.ROOM_TYPES
  room_mask: Array  # bool[R]
  # Doors [D]: gaps in shared walls; centre (x, y), the two rooms joined, width.
  door_pos: Array  # f32[D, 2]
  door_rooms: Array  # i32[D, 2]
  door_mask: Array  # bool[D]
  # Static boxes [B] (axis aligned): floors, walls, furniture parts, container walls.
  box_center: Array  # f32[B, 3]
  box_half: Array  # f32[B, 3]  half extents
  box_rgb: Array  # f32[B, 3]  in [0, 1]
  box_solid: Array  # bool[B]  blocks the solver avatar (floors do not)
  box_furn: Array  # i32[B]  furniture slot this box belongs to, -1 for walls/floors
  box_mask: Array  # bool[B]
  # Furniture [F]: one slot per piece (incl. containers), with its overall bounding box.
  furn_kind: Array  # i32[F]  index into catalogue.FURNITURE
  furn_room: Array  # i32[F]
  furn_center: Array  # f32[F, 3]
  furn_half: Array  # f32[F, 3]
  furn_colour: Array  # i32[F]  index into catalogue.COLOURS
  furn_mask: Array  # bool[F]
  # Support surfaces [S]: horizontal rectangles things rest on (floors, tops, shelves, insides).
  surf_rect: Array  # f32[S, 4] (x0, y0, x1, y1)
  surf_z: Array  # f32[S]   height of the surface
  surf_furn: Array  # i32[S]  furniture slot, -1 for a room floor
  surf_room: Array  # i32[S]
  surf_container: Array  # bool[S]  inside of a container (objects are "in" it)
  surf_mask: Array  # bool[S]


@struct.dataclass
class Objects:
  """Movable things [O] (toys, food, ...), built from catalogue primitives per category."""
  category: Array  # i32[O]  index into catalogue.OBJECTS
  colour: Array  # i32[O]  index into catalogue.COLOURS
  mask: Array  # bool[O]
  pos: Array  # f32[O, 3]  centre of the bounding box
  quat: Array  # f32[O, 4]
  vel: Array  # f32[O, 3]  only non-zero while falling
  half: Array  # f32[O, 3]  bounding-box half extents in the object frame (from the catalogue)
  resting: Array  # bool[O]  at rest (kinematic, out of the dynamics)
  # f32[O, 3] angular velocity in the object's own frame (MuJoCo's free-joint convention); carried
  # between steps by the 'mjx' backend, always zero under 'kinematic'.
  angvel: Array


@struct.dataclass
class Solver:
  """The learning agent's avatar: a capsule with a first-person camera."""
  pos: Array  # f32[2]
  yaw: Array  # f32[]
  pitch: Array  # f32[]
  vel: Array  # f32[2]
  held: Array  # i32[]  object slot held, -1 for none
  hold_dist: Array  # f32[]  distance of the held object in front of the eye
  hold_quat: Array  # f32[4] orientation of the held object relative to the view
  grab_prev: Array  # bool[]  grab button state last step (grab acts on the rising edge)


@struct.dataclass
class Setter:
  """The scripted setter's avatar (visible to the solver)."""
  pos: Array  # f32[2]
  yaw: Array  # f32[]


@struct.dataclass
class Game:
  """Language-game state (owned by playhouse_mjx.language).

  `prompt` is an index into language.PROMPTS (-1 = no instruction active, e.g. before the first
  one or after the episode's last). `args` are slot indices whose meaning depends on the prompt
  (documented in language/prompts.py); -1 = unused. `answer` is an answer id for questions
  (language.ANSWERS), -1 for instructions.
  """
  prompt: Array  # i32[]
  args: Array  # i32[4]
  answer: Array  # i32[]
  setter_text: Array  # i32[32]  the setter's latest utterance, sticky (0 = pad)
  solver_text: Array  # i32[25]  the solver's latest utterance (0 = pad)
  t_instr: Array  # i32[]  steps since the current instruction was given
  dwell: Array  # i32[]  steps the success condition has held
  n_instr: Array  # i32[]  instructions given so far this episode
  n_success: Array  # i32[]  instructions judged successful
  success: Array  # bool[]  the current/last instruction has been judged a success
  # dict: accept i32[4] (accepted answer ids), variant i32, tpl i32, gap i32, timeout i32,
  # ambiguous bool, clarify i32[32] (see language/game.py); empty_game() gives every key at its
  # final shape.
  extra: Any = None


@struct.dataclass
class State:
  """Full environment state, MuJoCo-Playground style (obs/reward/done/metrics/info)."""
  house: House
  objects: Objects
  solver: Solver
  setter: Setter
  game: Game
  obs: dict  # {'rgb': u8[72, 96, 3], 'text': i32[32]}
  reward: Array  # f32[]  1 on the step an instruction is judged a success
  done: Array  # bool[]  episode over (time limit)
  t: Array  # i32[]  env steps since reset
  key: Array  # PRNG key for anything stochastic in later steps
  metrics: dict = struct.field(default_factory=dict)
  info: dict = struct.field(default_factory=dict)
