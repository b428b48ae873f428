"""Playhouse configuration (ml_collections) and its validation.

A ladder of house presets (`PRESETS`, `preset(name)`): `playroom_config()` is one room with a few
toys and one instruction per episode, the single-room world of the 2020 Playroom that the MIA paper
compares with (the first rung an agent should learn); `tiny_config()` is a small two-room house for
CPU tests and the README's first command; `default_config()` is the house of the paper-scale
experiments. Slot maxima (`max_*`) fix array shapes; the
`num_*` fields say how many slots a generated house fills.
"""
from __future__ import annotations

import ml_collections

# The scripted probes (playhouse_mjx.probes): the setter variants each may pose and its time
# limit; `drum` / `clear`: the env switch the probe needs.
PROBES = {
    'go':
        dict(variants=('go_obj', 'go_furn'), seconds=30),
    'lift':
        dict(variants=('lift',), seconds=30),
    'position':
        dict(variants=('position_on', 'position_in', 'position_near_obj', 'position_near_furn'),
             seconds=60),
    'color':
        dict(variants=('color',), seconds=20),
    'count':
        dict(variants=('count_house',), seconds=40),
    'exist':
        dict(variants=('exist_room', 'exist_on', 'exist_in', 'exist_house'), seconds=30),
    'drum_color':
        dict(variants=('color',), seconds=20, drum=True),
    'drum_lift':
        dict(variants=('lift',), seconds=30, drum=True),
    'clear':
        dict(variants=('clear',), seconds=60, clear=True),
}
PROBE_NAMES = tuple(PROBES)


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
  # Physics backend: 'kinematic' (physics.py, pure JAX, exact support) or 'mjx' (physics_mjx.py,
  # MuJoCo MJX rigid bodies for the avatar and a few awake objects; see that module's docstring).
  c.physics = 'kinematic'
  c.mjx_substeps = 4  # MuJoCo steps per env step (timestep = dt / mjx_substeps)
  c.mjx_iterations = 10  # most Newton solver iterations per MuJoCo step (it stops when converged)
  c.mjx_ls_iterations = 6  # line-search iterations per solver iteration
  c.mjx_box_slots = 2  # awake-object slots whose collision proxy is a box
  c.mjx_sphere_slots = 1  # ... a sphere (ball, apple)
  c.mjx_capsule_slots = 1  # ... a capsule (banana, carrot, pencil)
  # Nearest static boxes (walls, furniture, sleeping objects) per body; 4 rather than 8 halves
  # the Newton solver's work (see physics_mjx.py, "Timestep and solver").
  c.mjx_static_slots = 4
  c.mjx_wake_dist = 0.5  # an object this close (m, footprint gap) to the solver avatar wakes up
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
  c.probe = ''  # '' = normal language games; a name from playhouse_mjx.PROBES = probe episodes
  c.prompts = ()  # names from language.prompts.PROMPTS the setter may give; () = all of them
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
  # Walking style. 0: the expert looks at its aim whenever it is within 2.5 m of the goal in the
  # same room and walks in any body direction (strafing while it turns). > 0: farther than this
  # many metres from the goal it faces its way and walks forward only (slowing while it turns),
  # as a person with a keyboard and mouse does, so the view shows where it goes; it aims and
  # steps sideways only within this distance of the goal.
  c.expert_walk_ahead = 0.0
  # Grab timing. False: the expert presses grab on the first step its view ray is on the object.
  # True: it holds still there and presses on the next first step of a macro step (every
  # specs.MACRO steps, when a hierarchical agent gets a new frame), so the frame the agent sees
  # shows the object under the view centre when the press comes.
  c.expert_press_on_frame = False
  # Aim timing. False: close to the goal the expert turns to its aim as fast as it can and then
  # holds still. True: it spreads that turn evenly over the steps left before the next frame (one
  # look value for a whole macro step while the target keeps still), so it comes on target as a
  # frame begins: a hierarchical agent that picks 8 steps from one frame sees the error it has to
  # close and one value that closes it, instead of a count of full-speed steps to hit exactly.
  c.expert_aim_per_frame = False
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


def playroom_config() -> ml_collections.ConfigDict:
  """One room, at most one piece of furniture, 4 objects (on the floor grid in the middle of the
  room or on that piece), one instruction per episode and episodes as long as the go / lift probes'
  limit (30 s). No door and no other room: turning on the spot brings every object into view."""
  c = default_config()
  c.min_rooms = c.max_rooms = 1
  c.max_furniture = 1
  c.furniture_per_room = (0, 1)
  c.max_objects = c.num_objects = 4
  c.episode_steps = 450  # 30 s
  c.instr_timeout = 450
  c.instr_per_episode = 1
  # 8 wall boxes and one piece of furniture (<= 6 parts): every box and object in view is drawn.
  c.render_max_boxes = 16
  c.render_max_objects = 4
  return c


PRESETS = {'playroom': playroom_config, 'tiny': tiny_config, 'default': default_config}


def preset(name: str) -> ml_collections.ConfigDict:
  """The house preset called `name` (one of PRESETS)."""
  if name not in PRESETS:
    raise ValueError(f'unknown house preset {name!r}; presets: {", ".join(PRESETS)}')
  return PRESETS[name]()


# Run-time switches (not the house): `house_name` compares every field but these.
_SWITCHES = ('enable_drum', 'enable_clear', 'episode_steps', 'instr_per_episode')


def house_name(cfg) -> str:
  """The name of the preset (PRESETS) cfg is, up to the drum / clear switches, the episode
  length and the scripted expert's `expert_*` knobs (the demonstrator, not the house), else
  'custom': the label a data set records. `cfg` may be a plain dict (a run's config.json)."""
  import json  # pylint: disable=g-import-not-at-top

  def plain(c):
    d = json.loads(c.to_json()) if isinstance(c, ml_collections.ConfigDict) else json.loads(
        json.dumps(c))
    return {k: v for k, v in d.items() if k not in _SWITCHES and not k.startswith('expert_')}

  mine = plain(cfg)
  for name, make in PRESETS.items():
    if mine == plain(make()):
      return name
  return 'custom'


class _Checks:
  """Range checks of one config; every failure names `where.field`, its limits and a fix."""

  def __init__(self, cfg, where):
    self.cfg, self.where = cfg, where

  def fail(self, field, value, limits, fix):
    raise ValueError(f'{self.where}.{field} = {value!r} is invalid: {limits}. {fix}')

  def num(self, field, lo=None, hi=None, integer=False):
    v = self.cfg[field]
    if integer and (not isinstance(v, int) or isinstance(v, bool)):
      self.fail(field, v, 'must be an integer', f'set {self.where}.{field} to an int')
    if not integer and not isinstance(v, (int, float)):
      self.fail(field, v, 'must be a number', f'set {self.where}.{field} to a float')
    if (lo is not None and v < lo) or (hi is not None and v > hi):
      self.fail(field, v, f'must lie in [{lo}, {hi}]',
                f'choose {self.where}.{field} within that range')
    return v

  def steps_range(self, field, lo_min):
    v = self.cfg[field]
    if (not isinstance(v, (tuple, list)) or len(v) != 2 or int(v[0]) < lo_min or
        int(v[1]) < int(v[0])):
      self.fail(field, v, f'needs an inclusive range (lo, hi) with {lo_min} <= lo <= hi',
                'e.g. (3, 10)')

  def prob(self, field):
    v = float(self.cfg[field])
    if not 0.0 <= v < 1.0:
      self.fail(field, v, 'must be a probability in [0, 1) (1 would never act)', 'use 0 to disable')


def validate(cfg, where: str = 'config') -> None:
  """Raise ValueError (naming `where.field`, its limits and a fix) for configs that cannot work:
  the house, physics and camera, the language game and the expert's knobs. `where` is the
  config's path in the caller's tree (the experiments pass 'config.env')."""
  _check_house(_Checks(cfg, where))
  _check_game(_Checks(cfg, where))
  _check_expert(_Checks(cfg, where))


def _check_house(c: _Checks) -> None:
  """Layout, avatars, physics and cameras."""
  from playhouse_mjx import catalogue as cat  # local import: config stays light to import
  from playhouse_mjx import house as house_lib
  cfg, num, fail = c.cfg, c.num, c.fail
  num('min_rooms', 1, 4, True)
  num('max_rooms', 1, 4, True)
  if cfg.min_rooms > cfg.max_rooms:
    fail('min_rooms', cfg.min_rooms, f'must be <= max_rooms = {cfg.max_rooms}',
         'lower min_rooms or raise max_rooms (rooms are cells of a 2x2 grid: 1..4)')
  num('wall_thickness', 0.02, 0.5)
  num('wall_height', 1.0, 10.0)
  num('avatar_radius', 0.05, 1.0)
  num('door_width', 2 * cfg.avatar_radius + 0.1, None)
  need_site = max(cat.MAX_FURN_W + house_lib.FURN_GAP, cat.MAX_FURN_D + house_lib.FURN_GAP,
                  cfg.door_width + 0.1)
  need_room = 3 * need_site + cfg.wall_thickness
  if cfg.room_size < need_room:
    fail(
        'room_size', cfg.room_size, f'must be >= {need_room:.2f} m so that the largest furniture '
        f'(w {cat.MAX_FURN_W} m, depth {cat.MAX_FURN_D} m) and a door of door_width = '
        f'{cfg.door_width} fit a third of a wall', 'raise room_size or lower door_width')
  geo = house_lib.geometry(cfg)
  if geo['arm_hi'] < geo['arm_lo']:
    fail(
        'room_size', cfg.room_size, 'leaves no free floor for the avatars between the middle '
        'objects and the wall furniture', 'raise room_size or lower avatar_radius')
  num('max_furniture', 1, 64, True)
  fp = cfg.furniture_per_room
  if not (isinstance(fp, (tuple, list)) and len(fp) == 2 and all(isinstance(x, int) for x in fp)):
    fail('furniture_per_room', fp, 'must be a pair of ints (lo, hi)', 'e.g. (2, 4)')
  if not 0 <= fp[0] <= fp[1] <= 6:
    fail('furniture_per_room', tuple(fp), 'needs 0 <= lo <= hi <= 6 (8 sites per room, up to '
         '2 blocked by door approaches)', 'choose a range within 0..6')
  if fp[1] * cfg.max_rooms > cfg.max_furniture and fp[0] * cfg.max_rooms > cfg.max_furniture:
    fail('max_furniture', cfg.max_furniture, f'is below furniture_per_room lo * max_rooms = '
         f'{fp[0] * cfg.max_rooms} slots', 'raise max_furniture or lower furniture_per_room')
  num('max_objects', 1, 256, True)
  num('num_objects', 0, None, True)
  if cfg.num_objects > cfg.max_objects:
    fail('num_objects', cfg.num_objects, f'must be <= max_objects = {cfg.max_objects} (slots)',
         'raise max_objects or lower num_objects')
  floor_spots = house_lib.FLOOR_SPOTS * cfg.min_rooms
  if cfg.num_objects > floor_spots:
    fail(
        'num_objects', cfg.num_objects, f'must be <= {floor_spots} (16 floor spots per room '
        f'times min_rooms = {cfg.min_rooms}) so that every object always finds a place',
        'lower num_objects or raise min_rooms')
  num('dt', 1e-3, 1.0)
  num('substeps', 1, 64, True)
  if cfg.max_speed * cfg.dt / cfg.substeps >= cfg.avatar_radius:
    fail(
        'substeps', cfg.substeps, f'must make max_speed * dt / substeps < avatar_radius '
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
    fail('hold_dist', hd, 'must be a pair (near, far) with 0.1 <= near <= far', 'e.g. (0.6, 1.6)')
  num('gravity', 0.0, 100.0)
  num('rot_speed', 0.0, 50.0)
  num('push_speed', 0.0, 50.0)
  if cfg.physics not in ('kinematic', 'mjx'):
    fail('physics', cfg.physics, "must be 'kinematic' or 'mjx'", 'pick one of them')
  num('mjx_substeps', 1, 64, True)
  if cfg.max_speed * cfg.dt / cfg.mjx_substeps >= cfg.avatar_radius:
    fail(
        'mjx_substeps', cfg.mjx_substeps, f'must make max_speed * dt / mjx_substeps < '
        f'avatar_radius ({cfg.avatar_radius}) or the avatar could tunnel through walls',
        'raise mjx_substeps or lower max_speed')
  num('mjx_iterations', 1, 100, True)
  num('mjx_ls_iterations', 1, 50, True)
  for f in ('mjx_box_slots', 'mjx_sphere_slots', 'mjx_capsule_slots'):
    num(f, 0, 16, True)
  n_slots = cfg.mjx_box_slots + cfg.mjx_sphere_slots + cfg.mjx_capsule_slots
  if n_slots > 24:
    fail(
        'mjx_box_slots', cfg.mjx_box_slots, f'with the sphere and capsule slots gives {n_slots} '
        'awake-object slots, more than 24 (one contact bit each in a 32-bit contype)',
        'lower mjx_box_slots, mjx_sphere_slots or mjx_capsule_slots')
  num('mjx_static_slots', 1, 64, True)
  num('mjx_wake_dist', 0.0, 5.0)
  num('fov_y', 0.1, 3.0)
  num('fog_dist', 0.1, None)
  for f in ('render_max_boxes', 'render_max_objects', 'render_max_spheres', 'render_max_obj_boxes',
            'render_max_cylinders'):
    num(f, 1, None, True)
  hv = cfg.human_view
  if not (isinstance(hv, (tuple, list)) and len(hv) == 2 and
          all(isinstance(x, int) and x >= 8 for x in hv)):
    fail('human_view', hv, 'must be a pair of ints (H, W), each >= 8', 'e.g. (240, 320)')
  if cfg.human_camera not in ('chase', 'top'):
    fail('human_camera', cfg.human_camera, "must be 'chase' or 'top'", 'pick one of them')


def _check_game(c: _Checks) -> None:
  """Episodes and the language game (formerly checked in language.game.init_game)."""
  from playhouse_mjx.language import prompts
  cfg, num, fail = c.cfg, c.num, c.fail
  num('episode_steps', 1, None, True)
  num('instr_timeout', 1, None, True)
  num('instr_per_episode', 0, None, True)
  num('instr_gap', 0, None, True)
  num('clarify_prob', 0.0, 1.0)
  if cfg.probe and cfg.probe not in PROBES:
    fail('probe', cfg.probe, f'must be \'\' or a probe name ({", ".join(PROBE_NAMES)})',
         "use '' for normal language games")
  bad = [p for p in cfg.prompts if p not in prompts.PROMPTS]
  if not isinstance(cfg.prompts, (tuple, list)) or bad:
    fail('prompts', cfg.prompts, f'has unknown prompts {bad}; valid: {prompts.PROMPTS}',
         'give a tuple of those names, or () for all')


def _check_expert(c: _Checks) -> None:
  """The scripted expert's `expert_*` knobs (formerly expert.policy.validate)."""
  c.steps_range('expert_react_steps', 0)
  c.steps_range('expert_noise_steps', 1)
  c.prob('expert_idle_prob')
  c.prob('expert_noise_prob')
  for f in ('expert_look_steps', 'expert_scan_steps', 'expert_settle_steps'):
    c.num(f, 1, None, True)
  c.num('expert_walk_ahead', 0.0, 10.0)
  for f in ('expert_press_on_frame', 'expert_aim_per_frame'):
    if not isinstance(c.cfg[f], bool):
      c.fail(f, c.cfg[f], 'must be True or False', 'set it to a bool')
