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
  c.avatar_height = 1.6  # capsule height of both avatars (the setter is drawn this tall)
  c.rot_speed = 2.0  # rad/s of the held object at full rotate
  c.push_speed = 1.0  # m/s of the held object at full push_pull
  # --- camera -------------------------------------------------------------------------------
  c.fov_y = 1.0  # radians (about 57 degrees)
  c.human_view = (240, 320)  # (H, W) of the third-person / top-down view for people
  c.human_camera = 'chase'  # 'chase' (behind and above the solver) or 'top' (whole house)
  c.fog_dist = 12.0  # metres at which the distance fog reaches its full (mild) strength
  c.render_max_boxes = 40  # static boxes (walls, furniture parts) the solver camera draws: the
  #                          nearest ones inside the view frustum
  c.render_max_objects = 8  # objects the solver camera draws: the nearest ones in the frustum
  c.render_max_spheres = 10  # primitives of those objects tested per type (nearest objects first;
  c.render_max_obj_boxes = 10  # a capsule counts as a cylinder plus two spheres)
  c.render_max_cylinders = 10
  # --- episodes and language games ----------------------------------------------------------
  c.episode_steps = 4500  # 5 minutes at 15 Hz
  c.instr_timeout = 1200  # steps an instruction may take before the setter moves on
  c.instr_per_episode = 4
  c.enable_clear = False  # the new-verb prompt, off except for the transfer experiment
  c.render_every_step = True  # env.step renders; macro_step renders once per 8 steps
  c.instr_gap = 8  # steps with no active prompt between one instruction's end and the next
  c.probe = ''  # '' = normal language games; a name from playhouse_mjx.probes.PROBES = probe episodes
  # Probability that an instruction whose object shares its category with another one names it by
  # the bare category ("lift the ball"); the setter answers a "which ...?" with the unique
  # expression (language/game.py). Always 0 in probe episodes.
  c.clarify_prob = 0.1
  # --- scripted expert (playhouse_mjx.expert) ----------------------------------------------
  # Idling (move_noop steps): a reaction delay after each new instruction, no-ops once it is done
  # and between instructions, and optional random pauses while acting (`expert_idle_prob`).
  # Default 0 keeps episodes efficient; raise it to approach the paper's idling proportion (0.69,
  # Table 1) -- measure the result with the dataset statistics, it depends on the episode length.
  c.expert_react_steps = (3, 10)  # inclusive range of steps before acting on a new instruction
  c.expert_idle_prob = 0.0  # per-step probability of a pause (no-op) while acting
  # Noise injection for BC robustness: short random move/look bursts, then the policy corrects.
  c.expert_noise_prob = 0.0  # per-step probability of starting a mistake (default off)
  c.expert_noise_steps = (3, 8)  # inclusive range of a mistake's length in steps
  c.expert_look_steps = 10  # steps a question's referent is in view before answering
  c.expert_scan_steps = 40  # steps spent turning round in a room before answering about it
  c.expert_settle_steps = 45  # steps to wait after a release before retrying a failed placement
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
  c.instr_per_episode = 6  # instructions take seconds here; fewer would leave episodes mostly idle
  return c


def _fail(field, value, limits, fix):
  raise ValueError(f'config.{field} = {value!r} is invalid: {limits}. {fix}')


def validate(cfg) -> None:
  """Raise ValueError (naming the field, its limits and a fix) for configs that cannot work."""
  from playhouse_mjx import catalogue as cat  # local import: config stays light to import
  from playhouse_mjx import house as house_lib

  def num(field, lo=None, hi=None, integer=False):
    v = cfg[field]
    if integer and (not isinstance(v, int) or isinstance(v, bool)):
      _fail(field, v, 'must be an integer', f'set cfg.{field} to an int')
    if not integer and not isinstance(v, (int, float)):
      _fail(field, v, 'must be a number', f'set cfg.{field} to a float')
    if (lo is not None and v < lo) or (hi is not None and v > hi):
      _fail(field, v, f'must lie in [{lo}, {hi}]', f'choose cfg.{field} within that range')
    return v

  num('min_rooms', 1, 4, True)
  num('max_rooms', 1, 4, True)
  if cfg.min_rooms > cfg.max_rooms:
    _fail('min_rooms', cfg.min_rooms, f'must be <= max_rooms = {cfg.max_rooms}',
          'lower min_rooms or raise max_rooms (rooms are cells of a 2x2 grid: 1..4)')
  num('wall_thickness', 0.02, 0.5)
  num('wall_height', 1.0, 10.0)
  num('avatar_radius', 0.05, 1.0)
  num('door_width', 2 * cfg.avatar_radius + 0.1, None)
  a = (cfg.room_size - cfg.wall_thickness) / 2
  site = 2 * a / 3
  need_site = max(cat.MAX_FURN_W + house_lib.FURN_GAP, cat.MAX_FURN_D + house_lib.FURN_GAP,
                  cfg.door_width + 0.1)
  need_room = 3 * need_site + cfg.wall_thickness
  geo = None
  if cfg.room_size < need_room:
    _fail('room_size', cfg.room_size, f'must be >= {need_room:.2f} m so that the largest furniture '
          f'(w {cat.MAX_FURN_W} m, depth {cat.MAX_FURN_D} m) and a door of door_width = '
          f'{cfg.door_width} fit a third of a wall', 'raise room_size or lower door_width')
  geo = house_lib.geometry(cfg)
  if geo['arm_hi'] < geo['arm_lo']:
    _fail('room_size', cfg.room_size, 'leaves no free floor for the avatars between the middle '
          'objects and the wall furniture', 'raise room_size or lower avatar_radius')
  del site, geo
  num('max_furniture', 1, 64, True)
  fp = cfg.furniture_per_room
  if not (isinstance(fp, (tuple, list)) and len(fp) == 2 and all(isinstance(x, int) for x in fp)):
    _fail('furniture_per_room', fp, 'must be a pair of ints (lo, hi)', 'e.g. (2, 4)')
  if not 0 <= fp[0] <= fp[1] <= 6:
    _fail('furniture_per_room', tuple(fp), 'needs 0 <= lo <= hi <= 6 (8 sites per room, up to '
          '2 blocked by door approaches)', 'choose a range within 0..6')
  if fp[1] * cfg.max_rooms > cfg.max_furniture and fp[0] * cfg.max_rooms > cfg.max_furniture:
    _fail('max_furniture', cfg.max_furniture, f'is below furniture_per_room lo * max_rooms = '
          f'{fp[0] * cfg.max_rooms} slots', 'raise max_furniture or lower furniture_per_room')
  num('max_objects', 1, 256, True)
  num('num_objects', 0, None, True)
  if cfg.num_objects > cfg.max_objects:
    _fail('num_objects', cfg.num_objects, f'must be <= max_objects = {cfg.max_objects} (slots)',
          'raise max_objects or lower num_objects')
  floor_spots = house_lib.FLOOR_SPOTS * cfg.min_rooms
  if cfg.num_objects > floor_spots:
    _fail('num_objects', cfg.num_objects, f'must be <= {floor_spots} (16 floor spots per room '
          f'times min_rooms = {cfg.min_rooms}) so that every object always finds a place',
          'lower num_objects or raise min_rooms')
  num('dt', 1e-3, 1.0)
  num('substeps', 1, 64, True)
  if cfg.max_speed * cfg.dt / cfg.substeps >= cfg.avatar_radius:
    _fail('substeps', cfg.substeps, f'must make max_speed * dt / substeps < avatar_radius '
          f'({cfg.avatar_radius}) or the avatar could tunnel through walls',
          'raise substeps or lower max_speed')
  num('max_speed', 0.0, 20.0)
  num('max_turn', 0.0, 50.0)
  num('max_pitch', 0.0, 1.55)
  num('eye_height', 0.2, cfg.wall_height - 0.05)
  num('avatar_height', cfg.eye_height, cfg.wall_height)
  num('reach', 0.1, 20.0)
  hd = cfg.hold_dist
  if not (isinstance(hd, (tuple, list)) and len(hd) == 2 and 0.1 <= hd[0] <= hd[1]):
    _fail('hold_dist', hd, 'must be a pair (near, far) with 0.1 <= near <= far',
          'e.g. (0.6, 1.6)')
  num('gravity', 0.0, 100.0)
  num('rot_speed', 0.0, 50.0)
  num('push_speed', 0.0, 50.0)
  num('fov_y', 0.1, 3.0)
  num('fog_dist', 0.1, None)
  num('render_max_boxes', 1, None, True)
  num('render_max_objects', 1, None, True)
  for f in ('render_max_spheres', 'render_max_obj_boxes', 'render_max_cylinders'):
    num(f, 1, None, True)
  hv = cfg.human_view
  if not (isinstance(hv, (tuple, list)) and len(hv) == 2 and all(isinstance(x, int) and x >= 8
                                                                  for x in hv)):
    _fail('human_view', hv, 'must be a pair of ints (H, W), each >= 8', 'e.g. (240, 320)')
  if cfg.human_camera not in ('chase', 'top'):
    _fail('human_camera', cfg.human_camera, "must be 'chase' or 'top'", "pick one of them")
  num('episode_steps', 1, None, True)
  if 'clarify_prob' in cfg:
    num('clarify_prob', 0.0, 1.0)
