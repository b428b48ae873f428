"""The 'mjx' physics backend: MuJoCo MJX rigid bodies for the avatar and the objects that move.

Same entry point and return as `physics.step` (`step(house, objects, solver, setter, action, cfg)
-> (objects, solver, metrics)`); `env.physics_step(cfg)` picks one of the two from `cfg.physics`.
The backend keeps no state of its own: every env step rebuilds the MuJoCo scene from the State
(poses, `Objects.vel`/`angvel`, `resting`), runs `cfg.mjx_substeps` MJX steps and writes back.

What is simulated (one `mjx.Model` template per config, `template(cfg)`; per env the geometry is
set through model leaves such as `geom_pos`/`geom_size`/`geom_quat`, as MuJoCo Playground does for
domain randomisation):

- The solver avatar: a vertical capsule of `avatar_radius` reaching `avatar_height`, on slide
  joints x/y and a yaw hinge, 70 kg. Its lower sphere is centred on the floor (half of it below;
  the avatar does not collide with the floor), so everything it touches meets the straight side:
  contact normals are horizontal and walking into a ball pushes it along the floor instead of
  pressing it into the floor. Its contacts are frictionless (condim 1, priority over the other
  geom's): it slides along walls as the kinematic avatar does, costs one constraint row per
  contact instead of four, and does not spin or lift what it pushes. Its joint velocities are set
  every MuJoCo step to the `move`/`look` action's velocity after the kinematic wall sliding of
  `physics.move_avatar` (driven straight into a wall, soft contacts let a velocity-set body sink
  in by ~3 cm); contacts then stop it at sleeping objects and push awake ones, and a final
  `physics.push_circle` removes any residual overlap with walls, as the kinematic backend does.
- Awake objects: `mjx_box_slots + mjx_sphere_slots + mjx_capsule_slots` free bodies, each with
  one collision proxy of a fixed type (boxes: the catalogue bounding box; spheres: the ball's and
  apple's main sphere; capsules: the banana's, carrot's and pencil's capsule). An object is awake
  while held, while not `resting` (released, falling, rolling), while at rest with no support by
  the kinematic test (`physics.unsupported`: MuJoCo, not the kinematic fall, decides whether it
  stays) and while within `mjx_wake_dist` of the solver avatar when it moves or holds something
  (an avatar that stands still and holds nothing pushes nothing); awake objects of one proxy type
  compete for that type's slots (held first, then moving or unsupported, then nearest).
  Rendering and rays still use the catalogue primitives.
- Everything else sleeps: walls, furniture parts and objects at rest are static world boxes. Each
  body (avatar and every slot) collides only with its own `mjx_static_slots` nearest static boxes
  (a broad phase done in JAX before the MuJoCo step, one contype bit per body), with the floor
  (box proxies: a floor box, whose box-box contacts give the whole face manifold; MJX's plane-box
  contacts keep only the corners within 1 mm of the deepest one, so a box rocking faster than
  1 mm per MuJoCo step met the floor on one edge at a time, flipped edges every step and stayed
  ~9 mm in the floor; spheres and capsules: the plane), the setter's capsule (objects only: the
  solver walks through the setter, as in the kinematic backend, so the setter never blocks a
  door) and with the other awake bodies. Unused static boxes wait far below the house and unused
  slots far above it (`SLOT_PARK`), where they touch nothing. After the MuJoCo steps a proxy left
  below the floor (a landing one: contacts act only once it touches, so it ends a step up to
  speed x timestep deep) is lifted onto it, by the lower of the proxy and the drawn shape (a
  carrot's leaves are not in its capsule proxy), and one left in a wall or furniture box is
  moved out the shortest way (`_out_of_solids`, the exact separating-axis test
  `physics.violations` uses), its speed into it removed; one still inside (wedged between two
  boxes, pressed by the avatar into a gap narrower than itself) goes back to its pose at the start
  of the step, stopped.
- Sleep: an awake object that is not held goes back to rest when its speed was below `SLEEP_V` at
  the start and at the end of the step and its spin is below `SLEEP_W` (two readings one env step
  apart cannot both be near zero in free flight). Rest poses are exact contacts and MuJoCo's soft
  contacts rest ~0.5 mm deeper, so every wake drops a resting object into its support and bounces
  it a little: woken by the nearness of an avatar that stood still beside it, a plate on a table
  ended each step at 0.05 m/s, just over `SLEEP_V`, went to sleep, was woken again, and was never
  at rest for the judge (expert gate, together, seed 1, game 60); hence no nearness wake while the
  avatar stands still and holds nothing. The speed and spin an object hands on to the
  next env step are limited to `MAX_SPEED` and `MAX_SPIN` (Euler's explicit gyroscopic term diverges
  above a few hundred rad/s). A non-resting object left without a slot (more moving objects than
  slots of its type) falls under the kinematic rules of `physics.py`.

Timestep and solver: timestep = dt / `mjx_substeps` = 1/60 s by default. At 2 m/s the avatar moves
3.3 cm per MuJoCo step (far below its radius) and an object falling from eye height (~5 m/s) moves
~8 cm, about the size of the smallest proxies. Contacts use solref time constant 2 * timestep
(MuJoCo's own stability floor; at rest this sinks an object ~0.5 mm) and the Newton solver, at most
`mjx_iterations` = 10 iterations (6 line-search steps each); it stops as soon as it has converged.
Counted over the default-house soak (32 houses x 300 steps x 4 MuJoCo steps, seed 2, cap 20;
`benchmarks/mjx_newton_iterations.py`): 65 % of the 38,400 solves need no iteration, 25 % one or
two, 2.7 % more than four, 0.03 % (10) more than eight, none more than ten. An unconverged solve is
not just a little off: MJX's Newton takes one line-search step for the whole scene, so a hard new
contact (the avatar walking into a box) can throw bodies that touch nothing but the floor: with a
cap of 4, a bus the avatar walked into left at 10 m/s and two objects a metre away at 5-6 m/s;
converged, native MuJoCo and MJX push the bus at 1.9 m/s (default house, soak seed 2, house 8, step
208; the test `test_avatar_walking_into_a_box_throws_nothing`). The cap costs little where solves
converge early: the vmapped `while_loop` runs until the slowest env of the batch (a 30-env chunk on
CPU, the whole batch on a GPU) has converged, so large GPU batches run close to the cap. Objects
weigh `OBJ_MASS`; free joints carry linear and angular damping (`LIN_DAMP`, `ANG_DAMP`) standing in
for rolling resistance, which condim 3 lacks, so a pushed ball stops within a few metres instead of
rolling until it hits a wall.

The step's cost is bound by the constraint rows the Newton solver factorises every iteration,
and most rows are the contacts of each body with its static boxes: `mjx_static_slots` = 4 gives
302 rows (486 with 8) and 1.58x the env-steps/s (688 against 436 at batch 256, default house,
idle 2-core CPU, 2026-12-18, `benchmarks/bench_mjx_cost.py`); four cover a corner's two walls,
the furniture a body stands on and one more (the floor is not among them). A cap of 3 or 4
Newton iterations was cheaper on CPU (3: 1.72x, 4: 1.58x against 8 boxes) and unsafe: the soaks
of 2026-12-18 threw objects out of the house (tiny, seed 1, cap 3, house 24: a lamp at 10 m/s;
default house, seed 2, cap 4, house 8: the bus above).

Vmapped on CPU, the MuJoCo steps run in sequential chunks of `lapack_serial_chunk(nv)` envs (30
for the 27 degrees of freedom of 4 slots and the avatar): jaxlib spreads a large batched LAPACK
call (the Newton solver's Cholesky) over the intra-op thread pool and blocks its caller, and on a
2-core machine two such calls deadlock. Measured on the 2-core CPU: the default house at batch 64
hung before (CPU idle, 20 min); after, 296 env-steps/s at batch 64 and 268 at batch 256 (the
kinematic backend: 2,681 / 2,673 in the same run). How much the chunks cost against one whole
batch cannot be measured there, as the whole batch never finishes. GPUs vmap the whole batch.

Grab (what differs from the kinematic backend): the grab/release/rotate/push_pull logic is the
kinematic one (`physics.grab_and_hold`); during the MuJoCo steps the held object is a body pinned
to its hold pose for the view at the start of the step (it pushes objects it meets, it is not
stopped by them), and after the step it is placed as `physics.hold_pose` says for the new view, so the
State shows today's hold semantics, then moved out of any wall it overlaps (`held_out_of_walls`;
the kinematic hold keeps only the view ray clear, so there an object held at an angle to a wall
sticks into it). On release it is a free body with zero velocity.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from playhouse_mjx import catalogue as cat
from playhouse_mjx import geometry as geo
from playhouse_mjx import physics
from playhouse_mjx import specs
from playhouse_mjx import types

OBJ_MASS = cat.OBJECT_MASS  # kg, every object
AVATAR_MASS = 70.0  # kg
LIN_DAMP = 0.5 * OBJ_MASS  # N s/m on each free joint's linear dofs (time constant 2 s)
ANG_DAMP = 2e-3  # N m s/rad on the angular dofs: a ball pushed at 2 m/s rolls about 2 m
SLEEP_V = 0.05  # m/s
SLEEP_W = 0.5  # rad/s
# Speed limits of awake objects between env steps (`_substeps`). MuJoCo's Euler integrator takes
# the gyroscopic torque explicitly, so a body spinning at a few hundred rad/s (5 rad per 1/60 s
# step) spins up without bound in free flight: seen in the expert gate, an aeroplane knocked up by
# a held bowl spun 624 -> 3,270 -> 6.7e16 rad/s on successive env steps, then NaN. 50 rad/s is a
# ball (9 cm) rolling at 4.5 m/s; 10 m/s is a fall of 5 m. Applied only to what a step hands on, not
# inside it: limited before every MuJoCo step, a body thrown out of an overlap could not shed the
# impulse as spin, left faster (a duck woken inside the avatar: 9.7 m/s instead of 3.0) and the
# 'together' expert gate fell to 0.83 (seed 1, 121 games; 0.99 with the limit applied here).
MAX_SPIN = 50.0  # rad/s
# An awake object still this deep in a wall or furniture box after `_out_of_solids` is wedged (half
# `physics.violations`' tolerance, so a wedged object is never counted in a solid): seen in the
# full-size soak (default house, seed 2, house 198, step 257), an aeroplane the avatar walked into
# was pressed into a 0.42 m gap between two furniture boxes, 5 cm into one; pushed out of it, it
# was 3 cm in the other.
WEDGE_TOL = 1e-3  # m
MAX_SPEED = 10.0  # m/s
AVATAR_LOW = 0.02  # m: boxes whose top is lower than this do not block the avatar (as kinematic)
PARK = np.asarray([0.0, 0.0, -50.0], np.float32)  # where unused static boxes wait, far below
# Unused object slots wait far above the house: the floor plane is a half-space, so a sphere or
# capsule slot parked below it was 50 m deep in it, and the Newton solver, which solves every
# contact of the scene together, spent its few iterations on that contact (the parked body rose
# ~12 m per MuJoCo step) instead of the real ones: with 3 iterations and 4 static boxes, an
# aeroplane nudged by the avatar left at 8.2 m/s (1.0 m/s parked above; soak seed 1, house 28).
SLOT_PARK = np.asarray([0.0, 0.0, 50.0], np.float32)
PROXY_BOX, PROXY_SPHERE, PROXY_CAPSULE = 0, 1, 2
_SPHERES = physics.SPHERE_PROXY
_CAPSULES = physics.CAPSULE_PROXY
_AXIS_QUAT = np.asarray(
    [[0.70710678, 0, 0.70710678, 0], [0.70710678, -0.70710678, 0, 0], [1, 0, 0, 0]],
    np.float32)  # capsule local z -> object x, y, z


def _proxy_tables():
  """Per category: proxy type, geom pos/quat/size in the object frame, diagonal inertia."""
  n = len(cat.OBJECT_NAMES)
  typ = np.zeros(n, np.int32)
  pos = np.zeros((n, 3), np.float32)
  quat = np.tile(np.asarray([1, 0, 0, 0], np.float32), (n, 1))
  size = cat.OBJ_HALF.astype(np.float32).copy()
  for c, name in enumerate(cat.OBJECT_NAMES):
    if name in _SPHERES:
      typ[c], pos[c], size[c] = PROXY_SPHERE, cat.OBJ_PRIM_POS[c, 0], cat.OBJ_PRIM_SIZE[c, 0]
    elif name in _CAPSULES:
      typ[c], pos[c], size[c] = PROXY_CAPSULE, cat.OBJ_PRIM_POS[c, 0], cat.OBJ_PRIM_SIZE[c, 0]
      quat[c] = _AXIS_QUAT[cat.OBJ_PRIM_AXIS[c, 0]]
  h = cat.OBJ_HALF.astype(np.float32)
  inertia = OBJ_MASS / 3 * np.stack(
      [h[:, 1]**2 + h[:, 2]**2, h[:, 0]**2 + h[:, 2]**2, h[:, 0]**2 + h[:, 1]**2], -1)
  sph = typ == PROXY_SPHERE
  inertia[sph] = (0.4 * OBJ_MASS * size[sph, 0]**2)[:, None]
  return typ, pos, quat, size, inertia.astype(np.float32)


PROXY_TYPE, PROXY_POS, PROXY_QUAT, PROXY_SIZE, PROXY_INERTIA = _proxy_tables()


def slot_types(cfg) -> np.ndarray:
  """Proxy type of each awake-object slot i32[K] (boxes, then spheres, then capsules)."""
  return np.asarray([PROXY_BOX] * cfg.mjx_box_slots + [PROXY_SPHERE] * cfg.mjx_sphere_slots +
                    [PROXY_CAPSULE] * cfg.mjx_capsule_slots, np.int32)


def model_xml(cfg) -> str:
  """MJCF of the template: floor, setter, static box slots, the avatar and the object slots.

  Contact bits: bit 0 = floor and setter (collide with objects), bit 1 = the avatar's static
  boxes, bit 2 + k = slot k's static boxes, bit 30 = every moving body (moving bodies collide
  with each other). Static geoms have conaffinity 0 and world geoms never collide with each other,
  so the only pairs are moving body x (its own boxes, floor/setter, other moving bodies).
  """
  kinds = slot_types(cfg)
  K, N = len(kinds), cfg.mjx_static_slots
  ts = cfg.dt / cfg.mjx_substeps
  moving = 1 << 30
  floor_box = 1 << 29
  r = cfg.avatar_radius
  z0, z1 = 0.0, cfg.avatar_height - r  # lower sphere centred on the floor: see the docstring
  out = [
      '<mujoco model="playhouse_mjx">',
      f'<option timestep="{ts:.8g}" iterations="{cfg.mjx_iterations}" '
      f'ls_iterations="{cfg.mjx_ls_iterations}" solver="Newton" integrator="Euler" '
      f'gravity="0 0 {-cfg.gravity:.6g}" cone="pyramidal"/>',
      f'<default><geom solref="{2 * ts:.6g} 1" friction="0.8 0.005 0.0001" '
      'conaffinity="0"/></default>', '<worldbody>',
      '<geom name="floor" type="plane" size="100 100 1" contype="1"/>',
      f'<geom name="floor_box" type="box" size="100 100 .5" pos="0 0 -.5" contype="{floor_box}"/>',
      f'<geom name="setter" type="capsule" size="{r:.6g} {max((z1 - z0) / 2, 0.01):.6g}" '
      f'pos="{PARK[0]} {PARK[1] + 5} {PARK[2]}" contype="{1 | floor_box}"/>'
  ]
  groups = [('a', 1 << 1)] + [(f's{k}', 1 << (2 + k)) for k in range(K)]
  for g, bit in groups:
    for j in range(N):
      out.append(f'<geom name="static_{g}_{j}" type="box" size=".01 .01 .01" '
                 f'pos="{PARK[0]} {PARK[1]} {PARK[2]}" contype="{bit}"/>')
  out.append('<body name="avatar" pos="0 0 0">'
             f'<inertial pos="0 0 {(z0 + z1) / 2:.6g}" mass="{AVATAR_MASS}" '
             'diaginertia="10 10 10"/>'
             '<joint name="ax" type="slide" axis="1 0 0"/>'
             '<joint name="ay" type="slide" axis="0 1 0"/>'
             '<joint name="ayaw" type="hinge" axis="0 0 1"/>'
             f'<geom name="avatar" type="capsule" fromto="0 0 {z0:.6g} 0 0 {z1:.6g}" '
             f'size="{r:.6g}" contype="{moving}" conaffinity="2" priority="1" condim="1"/>'
             '</body>')
  gtype = {PROXY_BOX: 'box', PROXY_SPHERE: 'sphere', PROXY_CAPSULE: 'capsule'}
  gsize = {PROXY_BOX: '.05 .05 .05', PROXY_SPHERE: '.05', PROXY_CAPSULE: '.02 .05'}
  for k, t in enumerate(kinds):
    aff = (floor_box if t == PROXY_BOX else 1) | (1 << (2 + k)) | moving
    out.append(
        f'<body name="slot{k}" pos="{SLOT_PARK[0] + 3 * (k + 1)} {SLOT_PARK[1]} {SLOT_PARK[2]}">'
        f'<freejoint name="slot{k}"/><inertial pos="0 0 0" mass="{OBJ_MASS}" '
        'diaginertia="1e-3 1e-3 1e-3"/>'
        f'<geom name="slot{k}" type="{gtype[int(t)]}" size="{gsize[int(t)]}" '
        f'contype="{moving}" conaffinity="{aff}"/></body>')
  out += ['</worldbody>', '</mujoco>']
  return '\n'.join(out)


def _cfg_key(cfg):
  fields = ('dt', 'mjx_substeps', 'mjx_iterations', 'mjx_ls_iterations', 'mjx_box_slots',
            'mjx_sphere_slots', 'mjx_capsule_slots', 'mjx_static_slots', 'avatar_radius',
            'avatar_height', 'gravity')
  return tuple((f, cfg[f]) for f in fields)


def _native(key):
  cfg = dict(key)

  class _C:  # attribute access for model_xml

    def __getattr__(self, k):
      return cfg[k]

  m = mujoco.MjModel.from_xml_string(model_xml(_C()))
  K = m.nbody - 2
  dadr = 3 + 6 * np.arange(K)
  for k in range(K):
    m.dof_damping[dadr[k]:dadr[k] + 3] = LIN_DAMP
    m.dof_damping[dadr[k] + 3:dadr[k] + 6] = ANG_DAMP
  return m


def native_model(cfg) -> mujoco.MjModel:
  """A fresh copy of the template as a native `mujoco.MjModel` (agreement test, viewers)."""
  return _native(_cfg_key(cfg))


def template(cfg):
  """(mjx.Model, mjx.Data, index dict) of the config's template (cached per config)."""
  return _mjx_template(_cfg_key(cfg))


@functools.lru_cache(maxsize=8)
def _mjx_template(key):
  m = _native(key)
  with jax.ensure_compile_time_eval():  # concrete arrays even when first asked for inside a trace
    mx = mjx.put_model(m, impl='jax')
    dx = mjx.make_data(m, impl='jax')
  K = m.nbody - 2
  N = dict(key)['mjx_static_slots']
  gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
  idx = dict(
      K=K,
      N=N,
      setter=gid('setter'),
      static=np.asarray(
          [[gid(f'static_{g}_{j}') for j in range(N)] for g in ['a'] + [f's{k}' for k in range(K)]],
          np.int32),
      slot_geom=np.asarray([gid(f'slot{k}') for k in range(K)], np.int32),
      slot_body=np.arange(2, 2 + K, dtype=np.int32))
  return mx, dx, idx


# --- per-step scene ----------------------------------------------------------------------------
def _aabb_dist(p, c, h):
  """Distance from points p [..., 3] to boxes (centre c, half h) [M, 3]: [..., M]."""
  q = jnp.abs(p[..., None, :] - c) - h
  return jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1)


def _assign_slots(objects, solver, cfg, lost, still):
  """Object index of every slot i32[K] (-1 = unused) and awake mask bool[O].

  `lost` bool[O]: objects at rest that the kinematic support test finds unsupported; they are
  woken like moving ones, so MuJoCo, not the kinematic fall, decides whether they stay (an object
  MuJoCo left at rest tilted across the top edges of a toy box's walls has no kinematic support
  under its lowest corner: dropped kinematically it fell 4 cm into the walls; default house, soak
  seed 0, house 1, step 100).
  `still` bool[]: the avatar stands still and holds nothing; then nearness wakes nothing, as the
  avatar can push nothing (see the module docstring, Sleep).
  """
  kinds = slot_types(cfg)
  O = objects.mask.shape[0]
  ptype = jnp.asarray(PROXY_TYPE)[objects.category]
  whalf = physics.object_world_half(objects)
  gap = jnp.linalg.norm(jnp.maximum(jnp.abs(objects.pos[:, :2] - solver.pos) - whalf[:, :2], 0.0),
                        axis=-1) - cfg.avatar_radius
  held = jnp.arange(O) == solver.held
  near = (gap < cfg.mjx_wake_dist) & ~still
  score = jnp.where(
      held, 3.0, jnp.where(~objects.resting | lost, 2.0, jnp.where(near, 1.0 - gap / 100.0, -1.0)))
  score = jnp.where(objects.mask, score, -1.0)
  slots = []
  for t in (PROXY_BOX, PROXY_SPHERE, PROXY_CAPSULE):
    n = int(np.sum(kinds == t))
    if n == 0:
      continue
    s = jnp.where(ptype == t, score, -1.0)
    v, i = jax.lax.top_k(s, min(n, O))
    i = jnp.where(v > -1.0, i, -1)
    if n > O:
      i = jnp.concatenate([i, jnp.full((n - O,), -1, i.dtype)])
    slots.append(i)
  slot_obj = jnp.concatenate(slots).astype(jnp.int32)
  awake = jnp.any(jnp.arange(O)[:, None] == slot_obj[None], -1)
  return slot_obj, awake


def _static_candidates(house, objects, awake, solver):
  """Static boxes for the broad phase: house boxes (not floors) then sleeping objects.

  Returns centre [C, 3], half [C, 3] (world axis-aligned bounds, for distances), geom half and
  quat (the real oriented box) and a validity mask [C].
  """
  R = house.room_mask.shape[0]
  bc, bh = house.box_center[R:], house.box_half[R:]
  bvalid = house.box_mask[R:] & house.box_solid[R:]
  whalf = physics.object_world_half(objects)
  held = jnp.arange(objects.mask.shape[0]) == solver.held
  ovalid = objects.mask & ~awake & ~held
  centre = jnp.concatenate([bc, objects.pos])
  half = jnp.concatenate([bh, whalf])
  ghalf = jnp.concatenate([bh, objects.half])
  gquat = jnp.concatenate([jnp.tile(jnp.asarray([1.0, 0, 0, 0]), (bc.shape[0], 1)), objects.quat])
  return centre, half, ghalf, gquat, jnp.concatenate([bvalid, ovalid])


def _nearest(points, centre, half, valid, n, extra):
  """Indices [P, n] of the n valid boxes nearest each point (distance minus `extra` [P])."""
  d = _aabb_dist(points, centre, half) - extra[:, None]
  d = jnp.where(valid[None], d, geo.BIG)
  k = min(n, centre.shape[0])
  v, i = jax.lax.top_k(-d, k)
  ok = v > -geo.BIG / 2
  if k < n:
    i = jnp.concatenate([i, jnp.zeros(i.shape[:-1] + (n - k,), i.dtype)], -1)
    ok = jnp.concatenate([ok, jnp.zeros(ok.shape[:-1] + (n - k,), bool)], -1)
  return i, ok


def _scene(house, objects, solver, setter, slot_obj, awake, cfg):
  """Per-env model leaves and initial qpos/qvel for this step."""
  mx, dx, idx = template(cfg)
  K, N = idx['K'], idx['N']
  used = slot_obj >= 0
  so = jnp.maximum(slot_obj, 0)
  cat_k = objects.category[so]
  park_k = jnp.asarray(SLOT_PARK) + jnp.asarray([3.0, 0.0, 0.0]) * (jnp.arange(K)[:, None] + 1)
  slot_pos = jnp.where(used[:, None], objects.pos[so], park_k)
  slot_quat = jnp.where(used[:, None], objects.quat[so], jnp.asarray([1.0, 0, 0, 0]))
  # Static boxes nearest each moving body.
  centre, half, ghalf, gquat, valid = _static_candidates(house, objects, awake, solver)
  a_mid = 0.5 * cfg.avatar_height
  a_pt = jnp.concatenate([solver.pos, jnp.asarray([a_mid])])
  # The avatar is a vertical segment: measure in xy only, and only boxes it can touch.
  bot, top = centre[:, 2] - half[:, 2], centre[:, 2] + half[:, 2]
  a_valid = valid & (bot < cfg.avatar_height) & (top > AVATAR_LOW)
  flat = jnp.concatenate([half[:, :2], jnp.full((half.shape[0], 1), geo.BIG)], -1)
  ia, oka = _nearest(a_pt[None], centre, flat, a_valid, N, jnp.zeros(1))
  io, oko = _nearest(slot_pos, centre, half, valid, N, jnp.zeros(K))
  sel = jnp.concatenate([ia, io])  # [1 + K, N]
  ok = jnp.concatenate([oka, oko & used[:, None]])
  park_s = (jnp.asarray(PARK)[None, None] + jnp.asarray([0.0, 3.0, 0.0]) * (1 + jnp.arange(
      (1 + K) * N, dtype=jnp.float32).reshape(1 + K, N, 1)))
  s_pos = jnp.where(ok[..., None], centre[sel], park_s)
  s_size = jnp.where(ok[..., None], ghalf[sel], 0.01)
  s_quat = jnp.where(ok[..., None], gquat[sel], jnp.asarray([1.0, 0, 0, 0]))
  sg = idx['static'].reshape(-1)
  geom_pos = jnp.asarray(mx.geom_pos).at[sg].set(s_pos.reshape(-1, 3))
  geom_size = jnp.asarray(mx.geom_size).at[sg].set(s_size.reshape(-1, 3))
  geom_quat = jnp.asarray(mx.geom_quat).at[sg].set(s_quat.reshape(-1, 4))
  # Setter capsule.
  geom_pos = geom_pos.at[idx['setter']].set(
      jnp.concatenate([setter.pos,
                       jnp.asarray([0.5 * (cfg.avatar_height - cfg.avatar_radius)])]))
  # Slot proxies.
  g = idx['slot_geom']
  geom_pos = geom_pos.at[g].set(jnp.asarray(PROXY_POS)[cat_k])
  geom_size = geom_size.at[g].set(jnp.asarray(PROXY_SIZE)[cat_k])
  geom_quat = geom_quat.at[g].set(jnp.asarray(PROXY_QUAT)[cat_k])
  body_inertia = jnp.asarray(mx.body_inertia).at[idx['slot_body']].set(
      jnp.asarray(PROXY_INERTIA)[cat_k])
  plane = np.asarray(mx.geom_type) == mujoco.mjtGeom.mjGEOM_PLANE
  rbound = jnp.where(plane, jnp.asarray(mx.geom_rbound), jnp.linalg.norm(geom_size, axis=-1))
  m = mx.tree_replace({
      'geom_pos': geom_pos,
      'geom_size': geom_size,
      'geom_quat': geom_quat,
      'geom_rbound': rbound,
      'body_inertia': body_inertia,
  })
  vel_k = jnp.where(used[:, None], objects.vel[so], 0.0)
  ang_k = jnp.where(used[:, None], objects.angvel[so], 0.0)
  qpos = jnp.concatenate(
      [solver.pos, solver.yaw[None],
       jnp.concatenate([slot_pos, slot_quat], -1).reshape(-1)])
  qvel = jnp.concatenate([jnp.zeros(3), jnp.concatenate([vel_k, ang_k], -1).reshape(-1)])
  return m, dx, qpos, qvel


def _proxy_bottom(cat_k, pos, quat):
  """Height f32[K] of the lowest point of each slot's collision proxy (category, body pose)."""
  rot = geo.quat_to_mat(quat)  # [K, 3, 3]
  grot = jnp.einsum('kij,kjl->kil', rot, geo.quat_to_mat(jnp.asarray(PROXY_QUAT)[cat_k]))
  centre_z = pos[:, 2] + jnp.einsum('kj,kj->k', rot[:, 2], jnp.asarray(PROXY_POS)[cat_k])
  size = jnp.asarray(PROXY_SIZE)[cat_k]
  typ = jnp.asarray(PROXY_TYPE)[cat_k]
  box = jnp.einsum('kj,kj->k', jnp.abs(grot[:, 2]), size)
  cap = jnp.abs(grot[:, 2, 2]) * size[:, 1] + size[:, 0]  # capsule: its axis is the geom's z
  ext = jnp.where(typ == PROXY_BOX, box, jnp.where(typ == PROXY_SPHERE, size[:, 0], cap))
  return centre_z - ext


def _out_of_solids(house: types.House, cat_k, half_k, pos, quat, vel, used):
  """Awake proxies left inside a wall or furniture box after the MuJoCo steps, moved out the
  shortest way (`physics.solid_separation`, what `physics.violations` checks) with their speed
  into it removed: (pos, vel) [K, 3], and bool[K]: still inside one by more than `WEDGE_TOL`.

  MJX's soft contacts let a landing object sink about speed x timestep into what it lands on (5 mm
  seen on a shelf at 0.3 m/s) and climb out over the next steps; as the floor lift does, the State
  shows it on the surface. An object pressed into a gap narrower than itself (by the avatar, whose
  velocity is set) has no way out of one box that is not into the other: it stays inside (`step`
  puts it back where it was).
  """
  solid = house.box_mask & house.box_solid

  def once(carry, _):
    p, v = carry
    depth, normal = physics.solid_separation(cat_k, p, quat, half_k, house)
    hit = (solid[None] & (depth > 0) & used[:, None])[..., None]
    p = p + jnp.sum(jnp.where(hit, depth[..., None] * normal, 0.0), 1)
    into = jnp.minimum(jnp.einsum('ki,kbi->kb', v, normal), 0.0)[..., None] * normal
    return (p, v - jnp.sum(jnp.where(hit, into, 0.0), 1)), None

  (pos, vel), _ = jax.lax.scan(once, (pos, vel), None, length=physics.PUSH_ITERS)
  depth = physics.solid_separation(cat_k, pos, quat, half_k, house)[0]
  return pos, vel, used & jnp.any(solid[None] & (depth > WEDGE_TOL), -1)


def held_out_of_walls(house: types.House, objects: types.Objects, solver: types.Solver):
  """The held object (if any) moved in xy out of every wall it overlaps, to the eye's side.

  `physics.hold_pose` keeps only the view ray clear of walls, so a held object seen at an angle to
  a wall, or carried along one, sticks into it, and the MuJoCo body pinned there would push what
  lies behind the wall. Each of `physics.PUSH_ITERS` passes moves it along the axis needing the
  shortest move to the eye's side of each wall it overlaps (never through the wall). Furniture is
  left alone: a held object lowered onto a table is not pushed off it.
  """
  held = solver.held
  i = jnp.maximum(held, 0)
  whalf = geo.world_half(objects.quat[i], objects.half[i])
  wall = house.box_mask & house.box_solid & (house.box_furn < 0)
  c, h = house.box_center, house.box_half
  side = jnp.where(solver.pos - c[:, :2] >= 0, 1.0, -1.0)  # the eye's side of each wall, per axis

  def once(p, _):
    hit = wall & jnp.all(whalf + h - jnp.abs(p - c) > physics.REST_EPS, -1)
    move = c[:, :2] + side * (h[:, :2] + whalf[:2] + physics.REST_EPS) - p[:2]  # [B, 2]
    ax = jnp.argmin(jnp.abs(move), -1)
    step = jnp.where(jax.nn.one_hot(ax, 2) > 0, move, 0.0)
    p2 = p.at[:2].add(jnp.sum(jnp.where(hit[:, None], step, 0.0), 0))
    return p2, None

  p, _ = jax.lax.scan(once, objects.pos[i], None, length=physics.PUSH_ITERS)
  p = jnp.where(geo.inside_rooms(house, p[:2]), p, objects.pos[i])
  is_held = (jnp.arange(objects.mask.shape[0]) == held) & (held >= 0)
  return objects.replace(pos=jnp.where(is_held[:, None], p, objects.pos))


# jaxlib's CPU LAPACK kernels split a batch over the intra-op thread pool once it holds this much
# work (FLOP; `kMinWorkPerTask` in jaxlib/cpu/lapack_kernels.cc) and wait for the pieces.
LAPACK_MIN_WORK = 200_000


def lapack_serial_chunk(nv: int) -> int:
  """Envs per vmapped chunk for which every batched LAPACK call in the MJX step stays serial.

  MJX's Newton solver factorises an nv x nv matrix (Cholesky, n^3/3 FLOP by jaxlib's count) and
  solves with it (n^2 per right-hand side). Vmapped over B envs these are B-batched LAPACK calls;
  on CPU, a call over LAPACK_MIN_WORK is split across the intra-op pool and its caller thread
  blocks until the pieces finish. With two such calls in flight on a 2-thread pool (a 2-core
  machine) both threads wait and nothing runs the pieces: the step never returns, with the CPU
  idle (seen on the default house at batch 64, 2026-12-17, jax 0.10.2).
  """
  return max(1, (LAPACK_MIN_WORK - 1) // max(nv**3 // 3, nv * nv, 1))


def _simulate(m, d, held_slot, pin_q, v_cmd, cfg):
  """`cfg.mjx_substeps` MJX steps, the avatar driven at v_cmd and held slots pinned; -> qpos, qvel.

  Vmapped on CPU it runs in sequential chunks of `lapack_serial_chunk(nv)` envs (`chunked_vmap`),
  elsewhere as one batch.
  """
  fn = functools.partial(_substeps, n=cfg.mjx_substeps)
  return chunked_vmap(fn, lapack_serial_chunk(m.nv))(m, d, held_slot, pin_q, v_cmd)


def _limit(v, vmax):
  """Vectors v [K, 3] scaled down to length <= vmax (direction kept)."""
  n = jnp.linalg.norm(v, axis=-1, keepdims=True)
  return v * jnp.minimum(1.0, vmax / jnp.maximum(n, 1e-9))


def _substeps(m, d, held_slot, pin_q, v_cmd, n):
  K = held_slot.shape[0]

  def sub(d, _):
    qv = d.qvel.at[:3].set(v_cmd)
    q = d.qpos.reshape(-1)
    qk = jnp.where(held_slot[:, None], pin_q, q[3:].reshape(K, 7))
    qvk = jnp.where(held_slot[:, None], 0.0, qv[3:].reshape(K, 6))
    d = d.replace(qpos=jnp.concatenate([q[:3], qk.reshape(-1)]),
                  qvel=jnp.concatenate([qv[:3], qvk.reshape(-1)]))
    return mjx.step(m, d), None

  d, _ = jax.lax.scan(sub, d, None, length=n)
  qvk = d.qvel[3:].reshape(K, 6)
  qvk = jnp.concatenate([_limit(qvk[:, :3], MAX_SPEED), _limit(qvk[:, 3:], MAX_SPIN)], -1)
  return d.qpos, jnp.concatenate([d.qvel[:3], qvk.reshape(-1)])


def chunked_vmap(fn, chunk: int):
  """`fn` (array arguments only) whose vmap runs, on CPU, as a sequential map over chunks of
  `chunk` vmapped calls; other platforms (GPU, TPU) vmap the whole batch at once.

  Keeps jaxlib's batched LAPACK calls under the size at which they wait on the thread pool (see
  `lapack_serial_chunk`). Not differentiable (`custom_vmap`); nothing here needs gradients.
  """
  wrapped = jax.custom_batching.custom_vmap(fn)

  @wrapped.def_vmap
  def _rule(axis_size, in_batched, *args):
    leaves, tree = jax.tree.flatten(args)
    batched = [i for i, b in enumerate(jax.tree.leaves(in_batched)) if b]

    def one(xs):  # fn on one env: the batched leaves are sliced, the others shared
      full = list(leaves)
      for i, x in zip(batched, xs):
        full[i] = x
      return fn(*jax.tree.unflatten(tree, full))

    xs = [leaves[i] for i in batched]
    whole = lambda *xs: jax.vmap(one)(list(xs))
    if axis_size <= chunk:
      out = whole(*xs)
    else:
      chunked = lambda *xs: jax.lax.map(one, list(xs), batch_size=chunk)
      out = jax.lax.platform_dependent(*xs, cpu=chunked, default=whole)
    return out, jax.tree.map(lambda _: True, out)

  return wrapped


def step(house: types.House, objects: types.Objects, solver: types.Solver, setter: types.Setter,
         action: dict, cfg):
  """One physics step with MJX. Returns (objects, solver, metrics) like `physics.step`."""
  a = specs.clip_action(action)
  enabled = a['move_noop'] == 0
  # The wanted velocity, already slid along walls and furniture by the kinematic avatar model, so
  # the MJX avatar is never driven into a wall (soft contacts would let it sink in by centimetres).
  kin = physics.move_avatar(solver, a['move'], a['look'], enabled, house, cfg)
  v_want = kin.vel
  yaw, pitch = kin.yaw, kin.pitch
  yaw_rate = jnp.mod(yaw - solver.yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
  yaw_rate = yaw_rate / cfg.dt
  solver = solver.replace(yaw=yaw, pitch=pitch)
  objects, solver, got, released, holding, is_held = physics.grab_and_hold(
      house, objects, solver, setter, a, enabled, cfg)
  objects = held_out_of_walls(house, objects, solver)
  moved = is_held | released
  objects = objects.replace(angvel=jnp.where(moved[:, None], 0.0, objects.angvel))
  vel_in = objects.vel
  lost = objects.resting & physics.unsupported(objects, solver, house,
                                               physics.object_check_bounds(objects))
  still = (jnp.linalg.norm(v_want) < 1e-3) & (solver.held < 0)
  slot_obj, awake = _assign_slots(objects, solver, cfg, lost, still)
  m, d, qpos, qvel = _scene(house, objects, solver, setter, slot_obj, awake, cfg)
  K = slot_obj.shape[0]
  held_slot = (slot_obj == solver.held) & (solver.held >= 0)
  pin_q = qpos[3:].reshape(K, 7)
  v_cmd = jnp.concatenate([v_want, yaw_rate[None]])

  q, qv = _simulate(m, d.replace(qpos=qpos, qvel=qvel), held_slot, pin_q, v_cmd, cfg)
  # Residual overlap with walls/furniture (from a contact with an object) is pushed out as the
  # kinematic backend does, so the avatar invariant holds exactly.
  new_pos = physics.push_circle(q[:2], cfg.avatar_radius, house,
                                physics.solid_for_avatar(house, cfg))
  solver = solver.replace(pos=new_pos, vel=(new_pos - solver.pos) / cfg.dt)
  # Scatter the awake slots back into the objects.
  qk, qvk = q[3:].reshape(K, 7), qv[3:].reshape(K, 6)
  used = (slot_obj >= 0) & ~held_slot
  # Soft contacts act only once a proxy touches the floor, so a landing one ends a MuJoCo step up
  # to its speed x timestep deep (5 cm at 3 m/s) and climbs out over the next steps. The State
  # (and an object put to sleep now, frozen where it is) gets the proxy lifted onto the floor and
  # its downward speed removed: the floor invariant holds exactly at every env step.
  # Lifted by the lower of the proxy and the drawn shape: a carrot's leaves box (not in its capsule
  # proxy) pointing down would otherwise sink into the floor while the capsule rests on it.
  cat_k = objects.category[jnp.maximum(slot_obj, 0)]
  quat_k = geo.quat_normalize(qk[:, 3:])
  bottom = jnp.minimum(_proxy_bottom(cat_k, qk[:, :3], quat_k),
                       physics.prim_bounds(cat_k, qk[:, :3], quat_k)[0][:, 2])
  sink = jnp.where(used, jnp.maximum(-bottom, 0.0), 0.0)
  qk = qk.at[:, 2].add(sink)
  qvk = qvk.at[:, 2].set(jnp.where(sink > 0, jnp.maximum(qvk[:, 2], 0.0), qvk[:, 2]))
  pos_k, vel_k, wedged = _out_of_solids(house, cat_k, objects.half[jnp.maximum(slot_obj, 0)],
                                        qk[:, :3], quat_k, qvk[:, :3], used)
  # Wedged between two boxes (pushed into a gap narrower than itself): back to its pose at the
  # start of the step, which was clear, and stopped, as a real object jammed there would be.
  sk = jnp.maximum(slot_obj, 0)
  pos_k = jnp.where(wedged[:, None], objects.pos[sk], pos_k)
  quat_k = jnp.where(wedged[:, None], objects.quat[sk], quat_k)
  qk, qvk = qk.at[:, :3].set(pos_k), jnp.where(wedged[:, None], 0.0, qvk.at[:, :3].set(vel_k))
  v_end, w_end = qvk[:, :3], qvk[:, 3:]
  speed, spin = jnp.linalg.norm(v_end, axis=-1), jnp.linalg.norm(w_end, axis=-1)
  calm = (speed < SLEEP_V) & (spin < SLEEP_W) & (jnp.linalg.norm(vel_in[sk], axis=-1) < SLEEP_V)
  so = jnp.where(used, slot_obj, objects.mask.shape[0])  # out of range = dropped by the scatter
  pos = objects.pos.at[so].set(qk[:, :3], mode='drop')
  quat = objects.quat.at[so].set(quat_k, mode='drop')
  vel = objects.vel.at[so].set(jnp.where(calm[:, None], 0.0, v_end), mode='drop')
  angvel = objects.angvel.at[so].set(jnp.where(calm[:, None], 0.0, w_end), mode='drop')
  resting = objects.resting.at[so].set(calm, mode='drop')
  sim = objects.replace(pos=pos, quat=quat, vel=vel, angvel=angvel, resting=resting)
  sim = held_out_of_walls(house, physics.hold_pose(house, sim, solver, cfg), solver)
  # Objects that got no slot follow the kinematic rules (fall if moving or unsupported), with the
  # simulated ones (at their new poses) as supports.
  left = objects.mask & ~awake
  # They stand on what `violations` checks (a tipped round object on its primitives, not on its
  # turned bounding box, which reaches below the shelf it lies on).
  kin = physics.settle_objects(sim,
                               solver,
                               house,
                               cfg,
                               released & left,
                               rest_bounds=physics.object_check_bounds(sim))
  pick = lambda x, y: jnp.where(left.reshape(left.shape + (1,) * (x.ndim - 1)), x, y)
  objects = sim.replace(pos=pick(kin.pos, sim.pos),
                        vel=pick(kin.vel, sim.vel),
                        resting=pick(kin.resting, sim.resting))
  return objects, solver, physics.step_metrics(objects, solver, got, released, holding, is_held)
