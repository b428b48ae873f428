"""The 'mjx' physics backend (playhouse_mjx/physics_mjx.py) on the tiny house, CPU.

The env contract on both backends (shapes, dtypes, determinism, clipping, walls), the physics MJX
adds (pushing, falling and resting), and agreement of the template with native MuJoCo.
"""
import re

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import playhouse_mjx as phx
from playhouse_mjx import catalogue as cat
from playhouse_mjx import geometry as geo
from playhouse_mjx import physics
from playhouse_mjx import physics_mjx
from playhouse_mjx import specs

B = 2
BACKENDS = ['kinematic', pytest.param('mjx', marks=pytest.mark.slow)]  # MJX compiles: CI's slow run


def _cfg(backend):
  cfg = phx.tiny_config()
  cfg.physics = backend
  cfg.render_every_step = False  # the camera is backend-independent; keeps compiles short
  return cfg


@pytest.fixture(scope='module', params=BACKENDS)
def backend(request):
  env = phx.Playhouse(_cfg(request.param))
  return dict(name=request.param,
              env=env,
              reset=jax.jit(jax.vmap(env.reset)),
              step=jax.jit(jax.vmap(env.step)))


def test_config_switch_is_validated():
  cfg = phx.tiny_config()
  assert cfg.physics == 'kinematic'
  cfg.physics = 'bullet'
  with pytest.raises(ValueError, match=r"config.physics = 'bullet'.*'kinematic' or 'mjx'"):
    phx.Playhouse(cfg)
  cfg = phx.tiny_config()
  cfg.mjx_substeps = 0
  with pytest.raises(ValueError, match='mjx_substeps'):
    phx.Playhouse(cfg)


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_same_state_shapes_and_dtypes_on_both_backends(backend):
  """Reset and step under jit/vmap; the State pytree is the kinematic backend's, leaf for leaf."""
  keys = jax.random.split(jax.random.PRNGKey(0), B)
  s = backend['reset'](keys)
  s2 = backend['step'](s, specs.random_action(jax.random.PRNGKey(1), (B,)))
  ref = jax.eval_shape(jax.vmap(phx.Playhouse(_cfg('kinematic')).reset), keys)
  ref2 = jax.eval_shape(jax.vmap(phx.Playhouse(_cfg('kinematic')).step), ref,
                        specs.random_action(jax.random.PRNGKey(1), (B,)))
  for got in (s, s2):
    assert jax.tree.structure(got) == jax.tree.structure(ref2)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref2)):
      assert a.shape == b.shape and a.dtype == b.dtype
  assert np.all(np.asarray(s2.t) == 1)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_same_key_same_episode_bitwise(backend):
  keys = jax.random.split(jax.random.PRNGKey(7), B)
  acts = specs.random_action(jax.random.PRNGKey(8), (6, B))

  def run():
    s = backend['reset'](keys)
    for t in range(6):
      s = backend['step'](s, jax.tree.map(lambda x: x[t], acts))
    return s

  for a, b in zip(jax.tree.leaves(run()), jax.tree.leaves(run())):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_out_of_range_actions_clipped_no_nan(backend):
  s = backend['reset'](jax.random.split(jax.random.PRNGKey(5), B))
  for v in (-10**6, 10**6, 7):
    a = {k: jnp.full((B,) + shape, v, jnp.int32) for k, (shape, _) in specs.ACTION_SPEC.items()}
    for _ in range(2):
      s = backend['step'](s, a)
    for leaf in jax.tree.leaves((s.objects, s.solver)):
      assert np.all(np.isfinite(np.asarray(leaf, np.float64)))


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_random_play_keeps_the_invariants(backend):
  """30 random steps with the grab held for stretches: no NaN, nothing below the floor, outside
  the house or in a wall or furniture, no avatar in a wall (physics.violations, 2 mm tolerance)."""
  s = backend['reset'](jax.random.split(jax.random.PRNGKey(11), B))
  cfg = backend['env'].cfg
  viol = jax.jit(jax.vmap(lambda st: physics.violations(st, cfg)))
  total = {}
  for t in range(30):
    a = specs.random_action(jax.random.PRNGKey(100 + t), (B,))
    a['grab'] = jnp.full((B,), int(t % 10 < 7), jnp.int32)
    s = backend['step'](s, a)
    for k, x in viol(s).items():
      total[k] = total.get(k, 0) + int(np.sum(np.asarray(x)))
  assert all(v == 0 for v in total.values()), total


# --- scenes on the MJX step itself -------------------------------------------------------------
CFG = _cfg('mjx')


@pytest.fixture(scope='module')
def world():
  """A tiny house emptied of furniture and objects, and the jitted MJX physics step."""
  env = phx.Playhouse(CFG)
  st = jax.jit(env.reset)(jax.random.PRNGKey(0))
  h = st.house
  empty = h.replace(box_mask=h.box_mask & (h.box_furn < 0), furn_mask=h.furn_mask & False)
  step = jax.jit(lambda h, o, s, a: physics_mjx.step(h, o, s, st.setter, a, CFG))
  return dict(state=st, empty=empty, step=step)


def _one_object(objects, name, pos, resting=True):
  c = cat.OBJECT_NAMES.index(name)
  O = objects.mask.shape[0]
  return objects.replace(mask=jnp.arange(O) == 0,
                         category=objects.category.at[0].set(c),
                         half=objects.half.at[0].set(jnp.asarray(cat.OBJ_HALF[c])),
                         pos=objects.pos.at[0].set(jnp.asarray(pos, jnp.float32)),
                         quat=objects.quat.at[0].set(jnp.asarray([1.0, 0, 0, 0])),
                         resting=objects.resting.at[0].set(resting))


def _with_boxes(house, boxes):
  """`house` with solid furniture boxes (centre, half) in its first furniture box slots."""
  slots = np.nonzero(np.asarray(house.box_furn) >= 0)[0][:len(boxes)]
  centre = jnp.asarray(np.stack([c for c, _ in boxes]), jnp.float32)
  half = jnp.asarray(np.stack([h for _, h in boxes]), jnp.float32)
  return house.replace(box_mask=house.box_mask.at[slots].set(True),
                       box_solid=house.box_solid.at[slots].set(True),
                       box_center=house.box_center.at[slots].set(centre),
                       box_half=house.box_half.at[slots].set(half))


def _act(move=(50, 50), grab=0, noop=0):
  a = specs.noop_action()
  a.update(move=jnp.asarray(move, jnp.int32),
           grab=jnp.asarray(grab, jnp.int32),
           move_noop=jnp.asarray(noop, jnp.int32))
  return a


def test_walking_into_a_ball_pushes_it(world):
  st, h = world['state'], world['empty']
  sv = st.solver
  fwd = np.asarray([np.cos(float(sv.yaw)), np.sin(float(sv.yaw))])
  start = np.concatenate([np.asarray(sv.pos) + 0.8 * fwd, [cat.OBJ_HALF[1, 2]]])
  objs = _one_object(st.objects, 'ball', start)
  s = sv
  for t in range(30):
    objs, s, _ = world['step'](h, objs, s, _act(move=(50, 100)) if t < 10 else _act(noop=1))
  moved = np.asarray(objs.pos[0]) - start
  assert np.dot(moved[:2], fwd) > 0.5, moved  # pushed ahead of the avatar, then rolled on
  assert abs(float(objs.pos[0, 2]) - cat.OBJ_HALF[1, 2]) < 5e-3  # on the floor, not in it
  # the avatar stopped where it was walked to (10 steps at 2 m/s = 1.33 m), not blocked by the ball
  np.testing.assert_allclose(np.dot(np.asarray(s.pos - sv.pos), fwd), 10 * 2.0 / 15, atol=0.05)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
@pytest.mark.parametrize('name', ['block', 'ball', 'banana'])
def test_released_object_falls_and_rests_on_the_floor(world, name):
  st, h = world['state'], world['empty']
  objs = _one_object(st.objects, name, (0, 0, 1))
  s = st.solver.replace(held=jnp.int32(0),
                        hold_dist=jnp.float32(1.0),
                        hold_quat=jnp.asarray([1.0, 0, 0, 0]),
                        grab_prev=jnp.asarray(True))
  objs, s, met = world['step'](h, objs, s, _act(grab=1))  # held: placed on the view ray
  assert bool(met['holding']) and float(objs.pos[0, 2]) > 0.8
  objs, s, met = world['step'](h, objs, s, _act(grab=0))  # released
  assert bool(met['released']) and not bool(objs.resting[0])
  for _ in range(45):  # 3 s
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
  assert bool(objs.resting[0])
  bottom = float(objs.pos[0, 2] - physics.object_world_half(objs)[0, 2])
  assert abs(bottom) < 5e-3, bottom
  np.testing.assert_allclose(np.asarray(objs.vel[0]), 0.0)


def test_rocking_box_settles_on_the_floor_not_in_it(world):
  """A box set rocking on the floor comes to rest on it (soak seed 0, house 0, steps 9-38).

  The helicopter's box proxy, nudged by the avatar into a small tilt and spin (the pose and
  velocities of that soak step, rounded). MJX's plane-box collision keeps only the corners within
  1 mm of the deepest one, so a rocking box met the floor on one edge at a time, flipped edges
  every MuJoCo step and stayed ~9 mm in the floor, never slowing enough to sleep. On the floor
  box (box-box manifold) it settles: above the floor (2 mm, as `physics.violations`) at every
  step, and asleep within 2 s.
  """
  st, h = world['state'], world['empty']
  sv = st.solver
  fwd = np.asarray([np.cos(float(sv.yaw)), np.sin(float(sv.yaw))])
  xy = np.asarray(sv.pos) + 1.5 * fwd
  objs = _one_object(st.objects, 'helicopter', (xy[0], xy[1], 0.0853), resting=False)
  objs = objs.replace(quat=objs.quat.at[0].set(jnp.asarray([-0.0054, 0.0002, 0.0021, 1.0])),
                      vel=objs.vel.at[0].set(jnp.asarray([-0.02, 0.07, -0.06])),
                      angvel=objs.angvel.at[0].set(jnp.asarray([0.38, -0.25, 0.31])))
  objs = objs.replace(quat=geo.quat_normalize(objs.quat))
  s = sv
  bottoms = []
  for _ in range(30):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
    bottoms.append(float(physics.object_check_bounds(objs)[0][0, 2]))
  assert min(bottoms) > -2e-3, np.round(bottoms, 4)
  assert bool(objs.resting[0]), (np.asarray(objs.vel[0]), np.asarray(objs.angvel[0]))


def test_fast_spin_in_free_flight_stays_bounded(world):
  """An aeroplane thrown up spinning at 125 rad/s about a tilted axis (expert gate, together seed 2,
  game 32, step 52: knocked up by a held bowl) stays finite and spins no faster than MAX_SPIN.
  MuJoCo's Euler step takes the gyroscopic torque explicitly: unbounded, this spin went 325 -> 923
  -> 1.8e7 rad/s and NaN in four env steps."""
  st, h = world['state'], world['empty']
  sv = st.solver
  fwd = np.asarray([np.cos(float(sv.yaw)), np.sin(float(sv.yaw))])
  xy = np.asarray(sv.pos) + 1.0 * fwd
  objs = _one_object(st.objects, 'aeroplane', (xy[0], xy[1], 1.5), resting=False)
  objs = objs.replace(vel=objs.vel.at[0].set(jnp.asarray([0.0, 0.0, 4.0])),
                      angvel=objs.angvel.at[0].set(jnp.asarray([80.0, -60.0, 70.0])))
  s = sv
  for _ in range(8):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
    assert np.all(np.isfinite(np.asarray(objs.pos))), np.asarray(objs.pos[0])
    assert float(jnp.linalg.norm(objs.angvel[0])) <= physics_mjx.MAX_SPIN + 1e-3
    assert float(jnp.linalg.norm(objs.vel[0])) <= physics_mjx.MAX_SPEED + 1e-3


def test_unused_slots_touch_nothing(world):
  """With one box-shaped object awake, the sphere and capsule slots are unused: parked, they have
  no contact and fall freely. Parked below the floor plane (a half-space) they were 50 m deep in
  it and rose ~12 m per MuJoCo step, and the Newton solver, which solves all contacts together,
  spent its iterations there (an aeroplane beside them left at 8.2 m/s instead of 1.0)."""
  st, h = world['state'], world['empty']
  sv = st.solver
  objs = _one_object(st.objects, 'block', (*(np.asarray(sv.pos) + 0.5), 1.0), resting=False)
  assign = physics_mjx._assign_slots  # pylint: disable=protected-access
  slot_obj, awake = assign(objs, sv, CFG, jnp.zeros_like(objs.mask),
                           jnp.asarray(False))  # nothing lost support, the avatar moves
  kinds = physics_mjx.slot_types(CFG)
  unused = np.asarray(slot_obj) < 0
  assert unused[kinds != physics_mjx.PROXY_BOX].all() and not unused.all(), slot_obj
  scene = physics_mjx._scene  # pylint: disable=protected-access
  m, d, qpos, qvel = scene(h, objs, sv, st.setter, slot_obj, awake, CFG)
  d = jax.jit(mjx.step)(m, d.replace(qpos=qpos, qvel=qvel))
  qv = np.asarray(d.qvel[3:]).reshape(-1, 6)[unused]
  free_fall = CFG.gravity * CFG.dt / CFG.mjx_substeps
  np.testing.assert_allclose(qv[:, 2], -free_fall, rtol=0.02)  # less the joint damping
  np.testing.assert_allclose(qv[:, [0, 1, 3, 4, 5]], 0.0, atol=1e-6)


def test_object_at_rest_without_kinematic_support_is_left_to_mujoco(world):
  """A bus MuJoCo left at rest tilted across the top edges of a toy box's walls (default house,
  soak seed 0, house 1, step 99; pose rounded, the toy box moved in front of the avatar). The
  kinematic support test finds nothing under its lowest corner; dropped kinematically, it fell
  4 cm into both walls in one step (in_solid). Woken instead, MuJoCo lets it slide into the box,
  it is never inside a wall, and it comes to rest (9 steps; with a Newton cap of 4 iterations it
  kept moving at 0.05-0.6 m/s for the whole 3 s, wedged against the thin walls)."""
  st, h = world['state'], world['empty']
  sv = st.solver
  fwd = np.asarray([np.cos(float(sv.yaw)), np.sin(float(sv.yaw))])
  base = np.concatenate([np.asarray(sv.pos) + 1.6 * fwd, [0.0]])  # centre of the toy box floor
  parts = [((0, 0, 0.015), (0.28, 0.28, 0.015)), ((0, 0.265, 0.11), (0.28, 0.015, 0.11)),
           ((0.265, 0, 0.11), (0.015, 0.25, 0.11))]  # floor, back wall, side wall
  house = _with_boxes(h, [(base + np.asarray(c), hh) for c, hh in parts])
  objs = _one_object(st.objects, 'bus', base + np.asarray([0.12, 0.187, 0.314]))
  objs = objs.replace(
      quat=objs.quat.at[0].set(geo.quat_normalize(jnp.asarray([-0.007, -0.081, -0.457, 0.886]))))
  assert bool(physics.unsupported(objs, sv, house, physics.object_check_bounds(objs))[0])
  solid = np.asarray(house.box_mask & house.box_solid)
  s = sv
  for t in range(45):  # 3 s
    objs, s, _ = world['step'](house, objs, s, _act(noop=1))
    depth = physics.solid_separation(objs.category, objs.pos, objs.quat, objs.half, house)[0][0]
    assert float(np.max(np.where(solid, depth, 0.0))) <= 2e-3, (t, np.asarray(objs.pos[0]))
  assert float(objs.pos[0, 2]) < 0.26 and np.all(
      np.abs(np.asarray(objs.pos[0, :2]) - base[:2]) < 0.3), np.asarray(objs.pos[0])  # in the box
  assert bool(objs.resting[0])


def test_avatar_walking_into_a_box_throws_nothing(world):
  """The avatar walks into a bus at rest while a train rolls and a pencil lies a metre away (default
  house, soak seed 2, house 8, step 208; poses rounded, moved to the empty tiny house). With 4
  Newton iterations the solve of the new avatar-bus contact had not converged, and MJX's iterate
  (one line search for the whole scene) threw all three at once: the bus at 10 m/s (the speed
  limit), the train and the pencil, touching nothing but the floor, at 5.4 and 5.8 m/s; one of the
  three left the house 19 steps later. Native MuJoCo, converged (6 iterations), pushes the bus at
  1.9 m/s and leaves the others as they were."""
  st = world['state']
  avatar = np.asarray([2.5, 2.5])
  sv = st.solver.replace(pos=jnp.asarray(avatar, jnp.float32),
                         yaw=jnp.float32(-1.05),
                         pitch=jnp.float32(-0.4),
                         vel=jnp.asarray([-0.86, 0.06], jnp.float32))
  O = st.objects.mask.shape[0]
  rows = [  # name, offset from the avatar, quat, velocity, spin, resting
      ('bus', (-0.104, -0.428, 0.08), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), True),
      ('pencil', (0.308, -0.646, 0.0151), (0.4908, 0.185, 0.3014, 0.7963), (0, 0, 0), (0, 0, 0),
       True),
      ('train', (0.937, -0.531, 0.1207), (0.1114, -0.0057, -0.0462, 0.9927), (0.024, 0.104, 0),
       (0.877, 0.008, 0.009), False),
  ]
  objs = st.objects
  for i, (name, off, q, v, w, rest) in enumerate(rows):
    c = cat.OBJECT_NAMES.index(name)
    objs = objs.replace(category=objs.category.at[i].set(c),
                        half=objs.half.at[i].set(jnp.asarray(cat.OBJ_HALF[c])),
                        pos=objs.pos.at[i].set(
                            jnp.asarray(np.concatenate([avatar, [0.0]]) + off, jnp.float32)),
                        quat=objs.quat.at[i].set(geo.quat_normalize(jnp.asarray(q, jnp.float32))),
                        vel=objs.vel.at[i].set(jnp.asarray(v, jnp.float32)),
                        angvel=objs.angvel.at[i].set(jnp.asarray(w, jnp.float32)),
                        resting=objs.resting.at[i].set(rest))
  objs = objs.replace(mask=jnp.arange(O) < len(rows))
  a = _act(move=(74, 100))
  a['look'] = jnp.asarray([48, 17], jnp.int32)
  objs, _, _ = world['step'](world['empty'], objs, sv, a)
  speed = np.linalg.norm(np.asarray(objs.vel[:3]), axis=-1)
  assert speed[0] < 3.0 and np.all(speed[1:] < 0.5), speed


def test_object_walked_into_a_narrow_gap_never_ends_inside_furniture(world):
  """An aeroplane at rest in a 0.42 m gap between a sofa and a bookshelf's side panel, by a wall
  (default house, soak seed 2, house 198, step 257; poses rounded, moved beside the avatar in the
  empty tiny house). The avatar walks into it: MuJoCo pressed it 5 cm into the panel, and pushed
  out of that it was 3 cm in the sofa (in_solid). Jammed, it must stay where it was."""
  st = world['state']
  avatar = np.asarray([2.5, 2.5])
  off = np.concatenate([avatar - np.asarray([5.9005, 8.0028]), [0.0]])
  boxes = [((5.58, 8.5, 0.3), (0.3, 0.08, 0.3)), ((5.26, 7.98, 0.75), (0.18, 0.02, 0.75)),
           ((5.0, 8.775, 1.25), (0.05, 1.275, 1.25))]  # sofa part, panel, wall
  house = _with_boxes(world['empty'], [(np.asarray(c) + off, hh) for c, hh in boxes])
  sv = st.solver.replace(pos=jnp.asarray(avatar, jnp.float32),
                         yaw=jnp.float32(-2.276),
                         pitch=jnp.float32(-0.632),
                         vel=jnp.zeros(2, jnp.float32))
  objs = _one_object(st.objects, 'aeroplane', np.asarray([5.4653, 8.1882, 0.0627]) + off)
  q = geo.quat_normalize(jnp.asarray([0.17897, 0.000307, 0.00025, 0.98386]))
  objs = objs.replace(quat=objs.quat.at[0].set(q))
  solid = np.asarray(house.box_mask & house.box_solid)
  s, worst = sv, 0.0
  for _ in range(8):
    objs, s, _ = world['step'](house, objs, s, _act(move=(94, 66)))
    d = physics.solid_separation(objs.category[:1], objs.pos[:1], objs.quat[:1], objs.half[:1],
                                 house)[0]
    worst = max(worst, float(np.max(np.where(solid[None], np.asarray(d), -1.0))))
  assert worst < 2e-3, worst
  assert float(np.linalg.norm(np.asarray(s.pos) - avatar)) > 0.1  # the avatar did walk


def test_object_at_rest_beside_a_standing_avatar_stays_at_rest(world):
  """A plate at rest on a table, slightly tilted, 0.6 m from the avatar, which stands still (expert
  gate, together, seed 1, game 60; pose rounded). It is within `mjx_wake_dist`, so MuJoCo
  simulates it every step: from its rest pose (an exact contact) it dropped into the soft contact,
  bounced, and ended each step at 0.05 m/s, went to sleep, woke again, and was never at rest for
  the judge. Not pushed, it must stay at rest where it is (an avatar that stands still and holds
  nothing wakes nothing by nearness)."""
  st, h = world['state'], world['empty']
  sv = st.solver
  side = np.asarray([np.cos(float(sv.yaw) + 1.0), np.sin(float(sv.yaw) + 1.0)])
  top = np.concatenate([np.asarray(sv.pos) + 0.6 * side, [0.75]])
  house = _with_boxes(h, [(top - np.asarray([0.0, 0.0, 0.025]), (0.2, 0.2, 0.025))])
  objs = _one_object(st.objects, 'plate', top + np.asarray([0.0, 0.0, 0.01205]))
  q = geo.quat_normalize(jnp.asarray([0.70706, 0.00452, -0.004564, 0.70712]))
  objs = objs.replace(quat=objs.quat.at[0].set(q))
  p0 = np.asarray(objs.pos[0])
  s = sv
  for t in range(15):
    objs, s, _ = world['step'](house, objs, s, _act(noop=1))
    assert bool(objs.resting[0]), (t, np.linalg.norm(np.asarray(objs.vel[0])))
  np.testing.assert_allclose(np.asarray(objs.pos[0]), p0, atol=1e-4)


def test_dropped_object_rests_on_furniture(world):
  """A block let go 40 cm above a furniture top lands on it (box proxy vs static boxes)."""
  st = world['state']
  h = st.house
  surf = np.nonzero(np.asarray(h.surf_mask & (h.surf_furn >= 0) & ~h.surf_container))[0]
  assert len(surf) > 0
  k = int(surf[0])
  rect, z = np.asarray(h.surf_rect[k]), float(h.surf_z[k])
  xy = 0.5 * (rect[:2] + rect[2:])
  hz = cat.OBJ_HALF[cat.OBJECT_NAMES.index('block'), 2]
  objs = _one_object(st.objects, 'block', (xy[0], xy[1], z + 0.4 + hz), resting=False)
  s = st.solver
  for _ in range(45):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
  hz = float(physics.object_world_half(objs)[0, 2])
  assert bool(objs.resting[0])
  assert abs(float(objs.pos[0, 2]) - hz - z) < 5e-3, (float(objs.pos[0, 2]), hz, z)


def test_fast_landing_on_furniture_never_sinks_into_it(world):
  """A block dropped 1 m onto a furniture top lands at ~4.4 m/s: soft contacts alone leave it up
  to speed x timestep (7 cm) deep for a step (soak seed 0: 5 mm on a shelf). At every env step it
  overlaps no wall or furniture box by more than 2 mm (`physics.violations`' tolerance, exact
  turned-box test), and it comes to rest on the top."""
  st = world['state']
  h = st.house
  surf = np.nonzero(np.asarray(h.surf_mask & (h.surf_furn >= 0) & ~h.surf_container))[0]
  k = int(surf[0])
  rect, z = np.asarray(h.surf_rect[k]), float(h.surf_z[k])
  xy = 0.5 * (rect[:2] + rect[2:])
  hz = cat.OBJ_HALF[cat.OBJECT_NAMES.index('block'), 2]
  objs = _one_object(st.objects, 'block', (xy[0], xy[1], z + 1.0 + hz), resting=False)
  tilt = geo.quat_from_rotvec(jnp.asarray([0.3, 0.2, 0.0]))
  objs = objs.replace(quat=objs.quat.at[0].set(tilt))
  solid = np.asarray(h.box_mask & h.box_solid)
  s, worst = st.solver, -1.0
  for _ in range(45):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
    d = geo.box_overlap_depth(objs.pos[:1], geo.quat_to_mat(objs.quat[:1]), objs.half[:1],
                              h.box_center, h.box_half)
    worst = max(worst, float(np.max(np.asarray(d)[0][solid])))
  assert worst < 2e-3, worst
  assert bool(objs.resting[0]) and float(objs.pos[0, 2]) > z, (np.asarray(objs.pos[0]), z)


def test_tipped_apple_asleep_on_furniture_stays_on_it(world):
  """An apple that MuJoCo tipped over and put to sleep on a furniture top, away from the avatar
  (so with no MJX slot), stays where it lies (soak seed 0, house 27, steps 123-124: the pose is
  that soak step's, rounded). Its turned bounding box reaches 4 cm below the top its sphere lies
  on; the kinematic support test on that box found no support there, and the apple fell 4.4 cm
  into the furniture in one step before MJX pushed it back out."""
  st = world['state']
  h = st.house
  # (a top well above the floor: the floor always holds up what reaches below it)
  surf = np.nonzero(
      np.asarray(h.surf_mask & (h.surf_furn >= 0) & ~h.surf_container & (h.surf_z > 0.2)))[0]
  rects = np.asarray(h.surf_rect)[surf]
  centres = 0.5 * (rects[:, :2] + rects[:, 2:])
  far = np.linalg.norm(centres - np.asarray(st.solver.pos), axis=-1)
  k = int(surf[np.argmax(far)])
  assert far.max() > CFG.mjx_wake_dist + 0.5, far  # asleep: no slot for it
  xy, z = centres[np.argmax(far)], float(h.surf_z[k])
  objs = _one_object(st.objects, 'apple', (xy[0], xy[1], 0.0))
  q = geo.quat_normalize(jnp.asarray([-0.3568, 0.3118, -0.8454, 0.2466]))
  objs = objs.replace(quat=objs.quat.at[0].set(q))
  lift = z - float(physics.object_check_bounds(objs)[0][0, 2])
  objs = objs.replace(pos=objs.pos.at[0, 2].add(lift))
  start = np.asarray(objs.pos[0])
  box_bottom = float(objs.pos[0, 2] - physics.object_world_half(objs)[0, 2])
  assert box_bottom < z - 0.02, (box_bottom, z)  # the case: its turned box is below the top
  s = st.solver
  for _ in range(10):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
    state = st.replace(objects=objs, solver=s)
    assert int(physics.violations(state, CFG)['in_solid']) == 0, np.asarray(objs.pos[0])
  assert bool(objs.resting[0])
  np.testing.assert_allclose(np.asarray(objs.pos[0]), start, atol=1e-6)


@pytest.mark.parametrize('tilt', [-0.5, 0.5])
def test_carrot_leaves_stay_above_the_floor(world, tilt):
  """A carrot let go tilted, leaves end down (-0.5 rad about y) or up: its capsule proxy lands on
  the floor, and its leaves box, which MuJoCo does not simulate, must not dip under it (soak
  seed 0, house 7: 1 cm under). The lift uses the lower of the proxy and the drawn shape."""
  st, h = world['state'], world['empty']
  yaw = float(st.solver.yaw)
  xy = np.asarray(st.solver.pos) + 1.5 * np.asarray([np.cos(yaw), np.sin(yaw)])
  objs = _one_object(st.objects, 'carrot', (xy[0], xy[1], 0.3), resting=False)
  objs = objs.replace(quat=objs.quat.at[0].set(geo.quat_from_rotvec(jnp.asarray([0.0, tilt, 0.0]))))
  s, bottoms = st.solver, []
  for _ in range(30):
    objs, s, _ = world['step'](h, objs, s, _act(noop=1))
    bottoms.append(float(physics.object_check_bounds(objs)[0][0, 2]))
  assert min(bottoms) > -2e-3, np.round(bottoms, 4)


def test_avatar_stays_out_of_walls(world):
  """Walking into walls for 3 s in four directions: never deeper than 2 mm (kinematic tolerance)."""
  st, h = world['state'], world['empty']
  solid = np.asarray(h.box_mask & h.box_solid)
  c, hh = np.asarray(h.box_center[:, :2]), np.asarray(h.box_half[:, :2])
  worst = 1.0
  for yaw in (0.0, 1.3, 2.6, -2.0):
    s = st.solver.replace(yaw=jnp.float32(yaw))
    objs = st.objects.replace(mask=st.objects.mask & False)
    for _ in range(45):
      objs, s, _ = world['step'](h, objs, s, _act(move=(50, 100)))
      p = np.asarray(s.pos)
      d = np.linalg.norm(p - np.clip(p, c - hh, c + hh), axis=-1)[solid].min()
      worst = min(worst, d - CFG.avatar_radius)
      assert bool(geo.inside_rooms(h, s.pos))
  assert worst > -2e-3, worst


def test_held_object_stays_out_of_walls(world):
  """Walking into walls for 3 s with an aeroplane held at the far hold distance, head-on, at 0.6 rad and
  along a wall: the held object's world box never overlaps a wall by 2 mm or more and its centre
  stays in a room (it cannot be pushed through a wall)."""
  st, h = world['state'], world['empty']
  solid = np.asarray(h.box_mask & h.box_solid)
  c, hh = np.asarray(h.box_center), np.asarray(h.box_half)
  worst = 1.0
  for yaw, move in ((0.0, (50, 100)), (1.3, (50, 100)), (2.6, (50, 100)), (-2.0, (50, 100)),
                    (0.6, (50, 100)), (0.0, (100, 100)), (1.57, (0, 50))):
    objs = _one_object(st.objects, 'aeroplane', (0, 0, 1))
    s = st.solver.replace(yaw=jnp.float32(yaw),
                          held=jnp.int32(0),
                          hold_dist=jnp.float32(CFG.hold_dist[1]),
                          hold_quat=jnp.asarray([1.0, 0, 0, 0]),
                          grab_prev=jnp.asarray(True))
    for _ in range(45):
      objs, s, met = world['step'](h, objs, s, _act(move=move, grab=1))
      assert bool(met['holding'])
      p = np.asarray(objs.pos[0])
      wh = np.asarray(physics.object_world_half(objs)[0])
      ov = np.min(wh + hh - np.abs(p - c), axis=-1)[solid].max()
      worst = min(worst, -ov)
      assert bool(geo.inside_rooms(h, objs.pos[:1, :2])[0]), (yaw, move, p)
  assert worst > -2e-3, worst


# --- agreement with native MuJoCo --------------------------------------------------------------
def _set_geom(xml, name, **attrs):
  """The template's MJCF with attributes of one named geom replaced."""

  def rep(mo):
    g = mo.group(0)
    for k, v in attrs.items():
      g = re.sub(rf'{k}="[^"]*"', f'{k}="{v}"', g)
    return g

  return re.sub(rf'<geom name="{name}"[^>]*/>', rep, xml)


def test_chunked_vmap_equals_vmap_with_shared_arguments():
  """`physics_mjx.chunked_vmap` is vmap, batch sizes above, at and below the chunk alike, with
  some arguments batched and some shared."""
  f = lambda x, w: (jnp.tanh(x @ w), jnp.sum(x))
  g = physics_mjx.chunked_vmap(f, 4)
  w = jnp.arange(12.0).reshape(3, 4) / 10
  for n in (3, 4, 11):
    x = jnp.linspace(-1, 1, n * 3).reshape(n, 3)
    want, got = jax.vmap(f, (0, None))(x, w), jax.jit(jax.vmap(g, (0, None)))(x, w)
    chex.assert_trees_all_close(got, want, rtol=1e-6)
  chex.assert_trees_all_close(g(x[0], w), f(x[0], w))  # unbatched: fn itself


def test_vmapped_mjx_step_keeps_cpu_lapack_batches_serial():
  """Regression (2026-12-17): `bench_env.py --physics mjx` at batch 64 hung on a 2-core CPU, CPU
  idle: jaxlib split the 64-batched Cholesky of MJX's Newton solver over the 2-thread pool, two
  such calls waited on each other's pieces. Vmapped on CPU, the MJX step now hands LAPACK batches
  small enough to stay serial (`lapack_serial_chunk`); checked on the lowered step at batch 64."""
  cfg = _cfg('mjx')
  env = phx.Playhouse(cfg)
  B = 64
  states = jax.eval_shape(jax.vmap(env.reset), jax.random.split(jax.random.PRNGKey(0), B))
  actions = jax.eval_shape(lambda k: specs.random_action(k, (B,)), jax.random.PRNGKey(1))
  text = jax.jit(jax.vmap(env.step)).lower(states, actions).as_text()
  calls = re.findall(r'custom_call @(lapack_\w+)\(.*?\) \{.*\} : \(tensor<(\d+)x', text)
  nv = physics_mjx.template(cfg)[0].nv
  chunk = physics_mjx.lapack_serial_chunk(nv)
  assert {c for c, _ in calls} >= {'lapack_spotrf_ffi', 'lapack_strsm_ffi'}, calls
  assert chunk < B and max(int(b) for _, b in calls) <= chunk, (chunk, calls)
  assert chunk * (nv**3 // 3) < physics_mjx.LAPACK_MIN_WORK


def test_template_agrees_with_native_mujoco():
  """One scene, two engines: the config's template with a table top (a static box slot at
  0.38-0.40 m), a block dropped from 1 m onto it tilted by 0.05 rad and a ball dropped from 1 m
  onto the floor. C MuJoCo (mj_step, float64) and MJX (float32) give the same trajectories for
  1.5 s within 2 mm, and the same rest poses within 1 mm (block on the table, ball on the floor).

  The tolerance holds for near-flat landings. A block landing on an edge tumbles, and there the
  two engines part (measured: tilt 0.2 rad, 3.6 cm apart after 1.5 s; 0.4 rad, 15 cm, resting on
  different faces), as box-box contact points differ; that case is not an agreement test.
  """
  kinds = physics_mjx.slot_types(CFG)
  box_k = int(np.nonzero(kinds == physics_mjx.PROXY_BOX)[0][0])
  sph_k = int(np.nonzero(kinds == physics_mjx.PROXY_SPHERE)[0][0])
  block, ball = cat.OBJECT_NAMES.index('block'), cat.OBJECT_NAMES.index('ball')
  f = lambda v: ' '.join(f'{x:.6g}' for x in v)
  xml = physics_mjx.model_xml(CFG)
  xml = _set_geom(xml, f'static_s{box_k}_0', pos='0 0 0.38', size='0.4 0.4 0.02')
  xml = _set_geom(xml, f'slot{box_k}', size=f(physics_mjx.PROXY_SIZE[block]))
  xml = _set_geom(xml, f'slot{sph_k}', size=f(physics_mjx.PROXY_SIZE[ball][:1]))
  m = mujoco.MjModel.from_xml_string(xml)
  m.dof_damping[:] = physics_mjx.native_model(CFG).dof_damping
  d = mujoco.MjData(m)
  qpos = np.array(d.qpos)
  qpos[:2] = (-3.0, -3.0)  # the avatar out of the way
  tilt = 0.05 / 2
  qpos[3 + 7 * box_k:3 + 7 * box_k + 7] = [0.05, 0.0, 1.0, np.cos(tilt), np.sin(tilt), 0, 0]
  qpos[3 + 7 * sph_k:3 + 7 * sph_k + 7] = [1.5, 1.0, 1.0, 1, 0, 0, 0]
  d.qpos[:] = qpos
  mx = mjx.put_model(m, impl='jax')
  dx = mjx.make_data(m, impl='jax').replace(qpos=jnp.asarray(qpos, jnp.float32))
  n = int(round(1.5 / m.opt.timestep))

  @jax.jit
  def roll(dx):

    def body(dx, _):
      dx = mjx.step(mx, dx)
      return dx, dx.qpos

    return jax.lax.scan(body, dx, None, length=n)[1]

  traj_mjx = np.asarray(roll(dx))
  traj_c = []
  for _ in range(n):
    mujoco.mj_step(m, d)
    traj_c.append(np.array(d.qpos))
  traj_c = np.asarray(traj_c)
  for k in (box_k, sph_k):
    a = traj_c[:, 3 + 7 * k:3 + 7 * k + 3]
    b = traj_mjx[:, 3 + 7 * k:3 + 7 * k + 3]
    assert np.abs(a - b).max() < 2e-3, (k, np.abs(a - b).max())
    np.testing.assert_allclose(a[-1], b[-1], atol=1e-3)
  assert abs(traj_c[-1, 3 + 7 * box_k + 2] - (0.40 + cat.OBJ_HALF[block, 2])) < 2e-3
  assert abs(traj_c[-1, 3 + 7 * sph_k + 2] - physics_mjx.PROXY_SIZE[ball, 0]) < 2e-3
  assert np.abs(traj_c[-1, 3 + 7 * box_k + 4]) < 1e-2  # it settled flat


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
# --- rest poses at reset -----------------------------------------------------------------------
def test_reset_houses_are_at_rest_under_mjx():
  """Generated houses are physically at rest: in 4 tiny houses every object is kept awake (a slot
  of its own, `resting` cleared before every step, so none can fall asleep early) and 2 s of no-op
  steps (30) move no object by 1 cm or more, nor tip it by 0.1 rad or more."""
  cfg = _cfg('mjx')
  cfg.mjx_box_slots = cfg.mjx_sphere_slots = cfg.mjx_capsule_slots = cfg.max_objects
  env = phx.Playhouse(cfg)
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 4))
  step = jax.jit(
      jax.vmap(lambda h, o, sv, st: physics_mjx.step(h, o, sv, st, _act(noop=1), cfg)[:2]))
  objs, sv = s.objects, s.solver
  for _ in range(30):
    objs, sv = step(s.house, objs.replace(resting=jnp.zeros_like(objs.resting)), sv, s.setter)
  mask = np.asarray(s.objects.mask)
  moved = np.linalg.norm(np.asarray(objs.pos - s.objects.pos), axis=-1)[mask]
  dot = np.abs(np.sum(np.asarray(objs.quat) * np.asarray(s.objects.quat), -1))[mask]
  tilt = 2 * np.arccos(np.clip(dot, 0.0, 1.0))
  cats = np.asarray(s.objects.category)[mask]
  bad = [(cat.OBJECT_NAMES[c], round(float(m), 4), round(float(t), 3))
         for c, m, t in zip(cats, moved, tilt)
         if m >= 1e-2 or t >= 0.1]
  assert mask.sum() >= 16 and not bad, bad
