"""House invariants on 1,000 keys (one vmapped jit): connectivity, furniture placement, objects."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import catalogue as cat
from playhouse_mjx import config
from playhouse_mjx import geometry as geo
from playhouse_mjx import house as house_lib
from playhouse_mjx import physics as ph

N_KEYS = 1000
TOL = 2e-3


def _checks(key, cfg):
  house, objs, solver, setter, _ = house_lib.generate(key, cfg)
  R = cfg.max_rooms
  out = {}
  # rooms connected through doors (room 0 reaches every valid room)
  dm = house.door_mask
  a, b = house.door_rooms[:, 0], house.door_rooms[:, 1]
  adj = jnp.zeros((R, R), bool)
  adj = adj.at[jnp.where(dm, a, R), jnp.where(dm, b, R)].set(True, mode='drop')
  adj = adj | adj.T | jnp.eye(R, dtype=bool)
  reach = adj
  for _ in range(R):
    reach = (reach.astype(jnp.int32) @ adj.astype(jnp.int32)) > 0
  out['disconnected'] = jnp.sum(house.room_mask & ~reach[0])
  out['n_rooms'] = jnp.sum(house.room_mask)
  out['door_bad_rooms'] = jnp.sum(
      dm & ~(house.room_mask[jnp.maximum(a, 0)] & house.room_mask[jnp.maximum(b, 0)]))
  # the avatar fits through every door: a circle at the door centre touches no solid box
  solid = house.box_mask & house.box_solid
  c2, h2 = house.box_center[:, :2], house.box_half[:, :2]

  def circle_hits(p, r):
    q = jnp.clip(p, c2 - h2, c2 + h2)
    return jnp.any(solid & (jnp.linalg.norm(p - q, axis=-1) < r - TOL))

  out['door_blocked'] = jnp.sum(dm & jax.vmap(lambda p: circle_hits(p, cfg.avatar_radius))
                                (house.door_pos))
  # furniture: inside its room, no overlap with other furniture, not in front of doors
  fm = house.furn_mask
  fr = house.room_rect[jnp.maximum(house.furn_room, 0)]
  lo = house.furn_center[:, :2] - house.furn_half[:, :2]
  hi = house.furn_center[:, :2] + house.furn_half[:, :2]
  wt2 = cfg.wall_thickness / 2
  inside = (lo >= fr[:, :2] + wt2 - TOL) & (hi <= fr[:, 2:] - wt2 + TOL)
  out['furn_outside_room'] = jnp.sum(fm & ~jnp.all(inside, -1))
  ov = jnp.all((lo[:, None] < hi[None] - TOL) & (hi[:, None] > lo[None] + TOL), -1)
  ov = ov & fm[:, None] & fm[None] & ~jnp.eye(fm.shape[0], dtype=bool)
  out['furn_overlap'] = jnp.sum(ov)
  # door approach: door_width x 1.2 m on both sides of each door
  dp = house.door_pos
  ap_h = jnp.full((4, 2), 1.2)
  ap_h = jnp.where(
      jnp.asarray([True, False, True, False])[:, None],  # x = const walls
      jnp.asarray([1.2, cfg.door_width / 2]),
      jnp.asarray([cfg.door_width / 2, 1.2]))
  alo, ahi = dp - ap_h, dp + ap_h
  fov = jnp.all((lo[:, None] < ahi[None] - TOL) & (hi[:, None] > alo[None] + TOL), -1)
  out['furn_in_door_approach'] = jnp.sum(fov & fm[:, None] & dm[None])
  out['n_furn'] = jnp.sum(fm)
  # objects: inside the house, above the floor, not in walls/furniture, not in each other
  om = objs.mask
  whalf = ph.object_world_half(objs)
  out['n_objects'] = jnp.sum(om)
  out['obj_outside'] = jnp.sum(om & ~geo.inside_rooms(house, objs.pos[:, :2], wt2))
  out['obj_below_floor'] = jnp.sum(om & (objs.pos[:, 2] - whalf[:, 2] < -TOL))
  d = jnp.abs(objs.pos[:, None, :] - house.box_center[None])
  ovb = jnp.all(whalf[:, None] + house.box_half[None] - d > TOL, -1) & solid[None]
  out['obj_in_solid'] = jnp.sum(om[:, None] & ovb)
  d = jnp.abs(objs.pos[:, None, :] - objs.pos[None])
  ovo = jnp.all(whalf[:, None] + whalf[None] - d > TOL, -1) & om[:, None] & om[None]
  out['obj_overlap'] = jnp.sum(ovo & ~jnp.eye(om.shape[0], dtype=bool))
  # supported at reset: every object rests exactly on something
  sup = ph.support_height(objs.pos, whalf, house, om, objs.pos, whalf)
  out['obj_floating'] = jnp.sum(om & (objs.pos[:, 2] - whalf[:, 2] > sup + 1e-3))
  # reachable: some free avatar position within reach with a clear line of sight to the centre
  ang = jnp.linspace(0, 2 * jnp.pi, 16, endpoint=False)
  rad = jnp.linspace(0.4, 1.6, 7)
  cand = (jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)[None] * rad[:, None, None]).reshape(-1, 2)

  def reachable(p_obj, h_obj, valid):
    xy = p_obj[None, :2] + cand
    eye = jnp.concatenate([xy, jnp.full((xy.shape[0], 1), cfg.eye_height)], -1)
    free = ~jax.vmap(lambda p: circle_hits(p, cfg.avatar_radius))(xy) & geo.inside_rooms(
        house, xy, wt2 + cfg.avatar_radius)
    dvec = p_obj[None] - eye
    dist = jnp.linalg.norm(dvec, axis=-1)
    u = dvec / dist[:, None]
    t_obj = geo.ray_aabb(eye, u, p_obj[None], h_obj[None])
    t_obj = jnp.where(t_obj >= ph.BIG, 0.0, t_obj)
    t_wall = jax.vmap(lambda e, v: ph.static_ray_dist(e, v, house.replace(box_mask=solid)))(eye, u)
    ok = free & (t_obj <= cfg.reach) & (t_wall >= t_obj)
    return ~valid | jnp.any(ok)

  out['obj_unreachable'] = jnp.sum(~jax.vmap(reachable)(objs.pos, whalf, om))
  # avatars start free and inside room 0
  out['solver_blocked'] = circle_hits(solver.pos, cfg.avatar_radius).astype(jnp.int32)
  out['setter_blocked'] = circle_hits(setter.pos, cfg.avatar_radius).astype(jnp.int32)
  # masks respected: unused slots have mask False
  out['extra_objects'] = jnp.sum(om[cfg.num_objects:])
  return out


def _stats(cfg, n):
  keys = jax.random.split(jax.random.PRNGKey(123), n)
  res = jax.jit(jax.vmap(lambda k: _checks(k, cfg)))(keys)
  return {k: np.asarray(v) for k, v in res.items()}


@pytest.fixture(scope='module')
def stats():
  return _stats(config.default_config(), N_KEYS)


INVARIANTS = ('disconnected', 'door_bad_rooms', 'door_blocked', 'furn_outside_room', 'furn_overlap',
              'furn_in_door_approach', 'obj_outside', 'obj_below_floor', 'obj_in_solid',
              'obj_overlap', 'obj_floating', 'obj_unreachable', 'solver_blocked', 'setter_blocked',
              'extra_objects')


@pytest.mark.parametrize('name', INVARIANTS)
def test_invariant_holds_on_1000_keys(stats, name):
  bad = np.nonzero(stats[name])[0]
  assert len(bad) == 0, f'{name} violated for {len(bad)} of {N_KEYS} keys, e.g. key #{bad[:5]}'


def test_houses_vary(stats):
  assert set(np.unique(stats['n_rooms'])) == {1, 2, 3, 4}
  assert stats['n_furn'].min() >= 2 and stats['n_furn'].max() > stats['n_furn'].min()
  # default: 16 objects almost always placed (a 1-room house with few surfaces may hold fewer)
  assert np.mean(stats['n_objects'] == 16) > 0.95, np.bincount(stats['n_objects'])


def test_playroom_is_one_room_with_four_objects_and_at_most_one_piece_of_furniture():
  """The first rung of the house ladder: every house invariant holds, and each house is one room
  with 0 or 1 piece of furniture (both occur) and all 4 objects placed."""
  cfg = config.preset('playroom')
  s = _stats(cfg, 256)
  for name in INVARIANTS:
    assert not np.any(s[name]), (name, np.nonzero(s[name])[0][:5])
  assert set(np.unique(s['n_rooms'])) == {1}
  assert set(np.unique(s['n_furn'])) == {0, 1}
  assert np.all(s['n_objects'] == 4), np.bincount(s['n_objects'])
  assert config.house_name(cfg) == 'playroom' and cfg.instr_per_episode == 1
  with pytest.raises(ValueError, match='presets: playroom, tiny, default'):
    config.preset('attic')


def test_house_name_is_the_house_not_the_run_or_the_expert():
  cfg = config.preset('playroom')
  cfg.instr_per_episode, cfg.expert_walk_ahead, cfg.expert_idle_prob = 40, 0.6, 0.1
  assert config.house_name(cfg) == 'playroom'
  cfg.max_objects = cfg.num_objects = 3
  assert config.house_name(cfg) == 'custom'


def test_drum_only_when_enabled():
  cfg = config.default_config()
  keys = jax.random.split(jax.random.PRNGKey(0), 64)
  gen = jax.jit(jax.vmap(lambda k: house_lib.generate(k, cfg)[1]))
  objs = gen(keys)
  assert not np.any(np.asarray(objs.category)[np.asarray(objs.mask)] == cat.DRUM)
  cfg.enable_drum = True
  objs = jax.jit(jax.vmap(lambda k: house_lib.generate(k, cfg)[1]))(keys)
  assert np.any(np.asarray(objs.category)[np.asarray(objs.mask)] == cat.DRUM)


def test_catalogue_sizes():
  assert len(cat.ROOM_NAMES) >= 4 and len(cat.FURNITURE_NAMES) >= 8
  assert len(cat.OBJECT_NAMES) >= 25 and cat.OBJECT_NAMES[-1] == 'drum'
  assert len(cat.COLOUR_NAMES) >= 10 and len(cat.CONTAINER_NAMES) >= 2
  assert (cat.OBJ_PRIM_MASK.sum(1) <= 4).all() and (cat.OBJ_FOOT <= house_lib.FLOOR_SPOT_R).all()
  for names in (cat.OBJECT_NAMES, cat.COLOUR_NAMES, cat.FURNITURE_NAMES, cat.ROOM_NAMES):
    assert all(n == n.lower() and ' ' not in n for n in names) and len(set(names)) == len(names)
