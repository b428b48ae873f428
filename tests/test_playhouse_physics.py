"""Physics: walls block the avatar; grab -> hold -> rotate/push_pull -> release -> rest; a soak."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import catalogue as cat
from playhouse_mjx import config
from playhouse_mjx import geometry as geo
from playhouse_mjx import house as house_lib
from playhouse_mjx import physics as ph
from playhouse_mjx import specs
from playhouse_mjx import types

CFG = config.tiny_config()


@pytest.fixture(scope='module')
def gen():
  return jax.jit(lambda k: house_lib.generate(k, CFG))


@pytest.fixture(scope='module')
def world(gen):
  return [gen(jax.random.PRNGKey(i)) for i in range(6)]


@pytest.fixture(scope='module')
def step():
  return jax.jit(lambda h, o, s, st, a: ph.step(h, o, s, st, a, CFG))


def _act(move=(50, 50), look=(25, 25), rotate=(13, 13, 13), push_pull=13, grab=0, noop=0):
  a = specs.noop_action()
  a.update(move=jnp.asarray(move, jnp.int32),
           look=jnp.asarray(look, jnp.int32),
           rotate=jnp.asarray(rotate, jnp.int32),
           push_pull=jnp.asarray(push_pull, jnp.int32),
           grab=jnp.asarray(grab, jnp.int32),
           move_noop=jnp.asarray(noop, jnp.int32))
  return a


def _circle_clear(house, p):
  solid = np.asarray(house.box_mask & house.box_solid)
  c, h = np.asarray(house.box_center[:, :2]), np.asarray(house.box_half[:, :2])
  q = np.clip(np.asarray(p), c - h, c + h)
  return np.linalg.norm(np.asarray(p) - q, axis=-1)[solid].min()


def test_avatar_blocked_by_walls_and_furniture(world, step):
  for house, objs, solver, setter, _ in world[:3]:
    for yaw in (0.0, 0.9, 2.0, -2.5):
      s = solver.replace(yaw=jnp.asarray(yaw))
      start = np.asarray(s.pos)
      for _ in range(60):  # 4 s at full forward speed: 8 m, far more than a room
        objs, s, _ = step(house, objs, s, setter, _act(move=(50, 100)))
        assert _circle_clear(house, s.pos) >= CFG.avatar_radius - 2e-3
        assert bool(geo.inside_rooms(house, s.pos))
      assert np.linalg.norm(np.asarray(s.pos) - start) > 0.5  # it did move


def _walk_action(house_seed, t):
  """Step t of a random walk of house `house_seed`: random look and move, the move full speed
  forward 70% of the time (the avatar-only fuzz of issue 17 that found the escape below)."""
  k = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(7), house_seed), t)
  k1, k2, k3 = jax.random.split(k, 3)
  mv = jax.random.randint(k1, (2,), 0, specs.MOVE_BINS)
  mv = mv.at[1].set(jnp.where(jax.random.uniform(k3) < 0.7, specs.MOVE_BINS - 1, mv[1]))
  a = specs.noop_action()
  a.update(move=mv, look=jax.random.randint(k2, (2,), 0, specs.LOOK_BINS), move_noop=jnp.asarray(0))
  return a


def test_avatar_does_not_squeeze_into_a_gap_narrower_than_itself(gen, step):
  """Issue 17: tiny house 485 has a bed and a cabinet 37 cm apart on one wall, less than the
  avatar's 50 cm. At step 17 this walk pushed into that gap; the pushes of its two sides summed to
  too little and left the avatar 4 mm inside the cabinet (an `avatar_escape`, > 2 mm). Now the
  avatar slides or stops there."""
  house, objs, solver, setter, _ = gen(jax.random.PRNGKey(485))
  start = np.asarray(solver.pos)
  for t in range(24):
    objs, solver, _ = step(house, objs, solver, setter, _walk_action(485, t))
    assert _circle_clear(house, solver.pos) >= CFG.avatar_radius - 2e-3, t + 1
    assert bool(geo.inside_rooms(house, solver.pos)), t + 1
  assert np.linalg.norm(np.asarray(solver.pos) - start) > 0.5  # it did walk


def test_move_look_conventions(world, step):
  house, objs, solver, setter, _ = world[0]
  s = solver.replace(yaw=jnp.asarray(0.0))
  _, s1, _ = step(house, objs, s, setter, _act(move=(50, 75)))  # forward
  assert float(s1.pos[0]) > float(s.pos[0]) + 0.01
  _, s2, _ = step(house, objs, s, setter, _act(move=(75, 50)))  # strafe right = -y at yaw 0
  assert float(s2.pos[1]) < float(s.pos[1]) - 0.01
  _, s3, _ = step(house, objs, s, setter, _act(look=(40, 40)))  # turn right, look up
  assert float(s3.yaw) < 0 and float(s3.pitch) > 0
  for _ in range(30):
    _, s, _ = step(house, objs, s, setter, _act(look=(25, 50)))
  assert abs(float(s.pitch) - CFG.max_pitch) < 1e-5
  _, s4, _ = step(house, objs, s, setter, _act(move=(50, 100), noop=1))  # no-op ignores move
  np.testing.assert_array_equal(np.asarray(s4.pos), np.asarray(s.pos))


def _aim(solver, target):
  eye = np.array([*np.asarray(solver.pos), CFG.eye_height])
  d = np.asarray(target) - eye
  return solver.replace(yaw=jnp.asarray(np.arctan2(d[1], d[0]), jnp.float32),
                        pitch=jnp.asarray(np.arctan2(d[2], np.linalg.norm(d[:2])), jnp.float32))


def _floor_object(house, objs):
  """A floor object and a free avatar spot 1 m from it (the middle of a room is free)."""
  surf = np.asarray(objs.pos[:, 2] - objs.half[:, 2])
  i = int(np.nonzero(np.asarray(objs.mask) & (surf < 1e-3))[0][0])
  return i


def test_grab_hold_rotate_push_release_rest(world, step):
  house, objs, solver, setter, _ = world[1]
  i = _floor_object(house, objs)
  p = np.asarray(objs.pos[i])
  # stand 1 m away from the object, on the side of the room centre's free arm
  s = solver.replace(pos=jnp.asarray(p[:2] + np.array([0.0, 0.0]), jnp.float32))
  room_c = np.asarray(house.room_rect[0]).reshape(2, 2).mean(0)
  away = p[:2] - room_c
  dirn = -away / max(np.linalg.norm(away), 1e-6) if np.linalg.norm(away) > 0.05 else np.array(
      [1.0, 0])
  s = s.replace(pos=jnp.asarray(p[:2] + 1.0 * np.array([1.0, 0.0]), jnp.float32))
  if _circle_clear(house, s.pos) < CFG.avatar_radius:
    s = s.replace(pos=jnp.asarray(p[:2] + 1.0 * dirn, jnp.float32))
  s = _aim(s, p)
  t, kind, idx = ph.cast_ray(house, objs, *ph.view_ray(s, CFG))
  assert int(kind) == 2 and int(idx) == i, (kind, idx, i)
  objs, s, m = step(house, objs, s, setter, _act(grab=1))
  assert bool(m['grabbed']) and int(s.held) == i
  q0, d0 = np.asarray(objs.quat[i]), float(s.hold_dist)
  # held: follows the view (look up a bit), turns with rotate, moves out with push
  for _ in range(8):
    objs, s, m = step(house, objs, s, setter,
                      _act(grab=1, rotate=(26, 13, 0), push_pull=26, look=(25, 35)))
  assert int(s.held) == i and bool(m['holding'])
  assert float(s.hold_dist) > d0 and float(s.hold_dist) <= CFG.hold_dist[1] + 1e-6
  assert np.abs(np.asarray(objs.quat[i]) - q0).max() > 0.1
  o, d = ph.view_ray(s, CFG)
  off = np.asarray(objs.pos[i]) - np.asarray(o)
  assert np.linalg.norm(np.cross(off, np.asarray(d))) < 0.05  # on the view ray
  assert float(objs.pos[i, 2]) > p[2] + 0.05  # lifted
  # pull back in: never nearer than the near limit
  for _ in range(40):
    objs, s, _ = step(house, objs, s, setter, _act(grab=1, push_pull=0))
  assert abs(float(s.hold_dist) - CFG.hold_dist[0]) < 1e-5
  # a no-op step keeps holding
  objs, s, _ = step(house, objs, s, setter, _act(noop=1))
  assert int(s.held) == i
  # release: falls and comes to rest on the floor
  objs, s, m = step(house, objs, s, setter, _act(grab=0))
  assert int(s.held) == -1 and bool(m['released'])
  for _ in range(30):
    objs, s, _ = step(house, objs, s, setter, _act())
  assert bool(objs.resting[i])
  bottom = float(ph.object_bottom(objs, i))
  assert abs(bottom - 0.0) < 2e-3 or bottom > 0.0  # on the floor or on something on the floor


def _drop(house, objs, i, xy, z_above, solver, setter, step):
  """Put object i (upright) above xy and let it fall."""
  pos = objs.pos.at[i].set(jnp.asarray([xy[0], xy[1], z_above], jnp.float32))
  objs = objs.replace(pos=pos,
                      quat=objs.quat.at[i].set(jnp.asarray([1.0, 0, 0, 0])),
                      resting=objs.resting.at[i].set(False))
  for _ in range(40):
    objs, solver, _ = step(house, objs, solver, setter, _act())
  return objs


def _find_furniture(world, kind_name):
  k = cat.FURNITURE_NAMES.index(kind_name)
  for w in world:
    f = np.nonzero(np.asarray(w[0].furn_mask) & (np.asarray(w[0].furn_kind) == k))[0]
    if len(f):
      return w, int(f[0])
  return None, None


@pytest.mark.parametrize('kind_name', ['table', 'box', 'basket', 'bed', 'counter', 'cabinet'])
def test_released_object_rests_on_furniture_or_in_container(world, step, kind_name):
  w, f = _find_furniture(world, kind_name)
  if w is None:
    gen = jax.jit(lambda k: house_lib.generate(k, CFG))
    more = [gen(jax.random.PRNGKey(100 + j)) for j in range(20)]
    w, f = _find_furniture(more, kind_name)
  assert w is not None, f'no {kind_name} in 26 houses'
  house, objs, solver, setter, _ = w
  surf = np.nonzero((np.asarray(house.surf_furn) == f) & np.asarray(house.surf_mask))[0][0]
  rect, z = np.asarray(house.surf_rect[surf]), float(house.surf_z[surf])
  i = int(np.nonzero(np.asarray(objs.category) == cat.OBJECT_NAMES.index('block'))[0][0]) \
      if np.any(np.asarray(objs.category) == cat.OBJECT_NAMES.index('block')) else 0
  objs = objs.replace(category=objs.category.at[i].set(cat.OBJECT_NAMES.index('block')),
                      half=objs.half.at[i].set(
                          jnp.asarray(cat.OBJ_HALF[cat.OBJECT_NAMES.index('block')])),
                      mask=objs.mask.at[i].set(True))
  xy = rect.reshape(2, 2).mean(0)
  # clear the spot of other objects so the block lands on the surface itself
  others = np.asarray(objs.mask).copy()
  others[i] = False
  objs = objs.replace(mask=jnp.asarray(~others & np.asarray(objs.mask)))
  objs = _drop(house, objs, i, xy, z + 0.8, solver, setter, step)
  assert bool(objs.resting[i])
  assert abs(float(ph.object_bottom(objs, i)) - z) < 2e-3, (kind_name,
                                                            float(ph.object_bottom(objs, i)), z)
  np.testing.assert_allclose(np.asarray(objs.pos[i, :2]), xy, atol=1e-5)


def test_stacking_and_support_removed(world, step):
  house, objs, solver, setter, _ = world[2]
  i = _floor_object(house, objs)
  j = (i + 1) % int(np.sum(np.asarray(objs.mask)))
  blk = cat.OBJECT_NAMES.index('block')
  for k in (i, j):
    objs = objs.replace(category=objs.category.at[k].set(blk),
                        half=objs.half.at[k].set(jnp.asarray(cat.OBJ_HALF[blk])))
  objs = objs.replace(pos=objs.pos.at[i, 2].set(float(cat.OBJ_HALF[blk, 2])))
  xy = np.asarray(objs.pos[i, :2])
  objs = _drop(house, objs, j, xy + 0.03, 1.2, solver, setter, step)
  top_i = float(ph.object_top(objs, i))
  assert bool(objs.resting[j]) and abs(float(ph.object_bottom(objs, j)) - top_i) < 2e-3
  # pick the lower one away (mask it as held): the upper one falls to the floor
  s = solver.replace(held=jnp.asarray(i, jnp.int32), grab_prev=jnp.asarray(True))
  objs = objs.replace(pos=objs.pos.at[i].set(objs.pos[i] + jnp.asarray([0.0, 0.0, 1.0])))
  for _ in range(20):
    objs = ph.settle_objects(objs, s, house, CFG, jnp.zeros_like(objs.mask))
  assert abs(float(ph.object_bottom(objs, j))) < 2e-3 and bool(objs.resting[j])


def test_dropped_object_never_inside_wall(world, step):
  house, objs, solver, setter, _ = world[0]
  # a wall box: put an object right inside it and release it
  R = CFG.max_rooms
  wall = int(np.nonzero(np.asarray(house.box_mask[R:R + 24]))[0][0]) + R
  c = np.asarray(house.box_center[wall])
  objs = _drop(house, objs, 0, c[:2], 1.0, solver, setter, step)
  v = ph.violations(
      types.State(house=house,
                  objects=objs,
                  solver=solver,
                  setter=setter,
                  game=None,
                  obs={},
                  reward=0.0,
                  done=False,
                  t=0,
                  key=None), CFG)
  assert int(v['in_solid']) == 0 and int(v['outside_house']) == 0 and bool(objs.resting[0])


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_small_soak_random_actions():
  """Few houses, a few hundred random steps: every violation counter stays 0."""
  from playhouse_mjx import env as env_lib
  cfg = config.tiny_config()
  cfg.render_every_step = False
  env = env_lib.Playhouse(cfg)
  n, steps = 4, 240
  keys = jax.random.split(jax.random.PRNGKey(11), n)

  def run(keys):
    s = jax.vmap(env.reset)(keys)

    def body(s, k):
      ks = jax.random.split(k, 8)
      a = {
          name: jax.random.randint(ks[i], (n,) + shape, 0, nv)
          for i, (name, (shape, nv)) in enumerate(specs.ACTION_SPEC.items())
      }
      # grab held for stretches (so objects get carried), forward-biased movement
      a['grab'] = (jax.random.uniform(ks[6], (n,)) < 0.7).astype(jnp.int32)
      a['move_noop'] = (jax.random.uniform(ks[7], (n,)) < 0.1).astype(jnp.int32)
      s = jax.vmap(env.step)(s, a)
      v = jax.vmap(lambda st: ph.violations(st, cfg))(s)
      return s, (v, s.metrics['grabbed'])

    return jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(3), steps))

  s, (v, grabbed) = jax.jit(run)(keys)
  for k, x in v.items():
    assert int(np.sum(np.asarray(x))) == 0, (k, np.nonzero(np.asarray(x)))
  assert int(np.sum(np.asarray(grabbed))) >= 1  # random play did pick things up
