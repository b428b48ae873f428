"""Expert planning and control on a tiny kinematic mock house (tests/mock_house.py).

The mock has no judge, so success is checked here with the language module's relations. One
vmapped, jitted rollout covers every task, so the file runs in well under a minute on CPU.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import playhouse_mjx as ph
from playhouse_mjx import expert, specs
from playhouse_mjx.expert import geometry
import mock_house as M
from playhouse_mjx.language import prompts as P
from playhouse_mjx.language import relations as R

CFG = ph.tiny_config()
CASES = [  # (prompt, args)
    ('go', [-1, -1, 0, -1]),  # go to the table (room 0)
    ('lift', [1, -1, -1, -1]),  # lift the object on the floor of room 1
    ('position', [0, -1, 1, 1]),  # put the object on the table into the box (other room)
    ('position', [2, 1, -1, 2]),  # put object 2 near object 1
    ('position', [1, -1, 0, 0]),  # put object 1 on the table (other room)
    ('color', [0, -1, -1, -1]),  # look at object 0 and answer
    ('bring', [2, -1, -1, -1]),  # bring object 2 to the setter (other room)
]
STEPS = 260


def _rollout(cases, key=0, cfg=CFG):
  """(final (state, estate), per-step (action, held slot, object positions)) for every case."""
  return _run([M.make_state(cfg, P.PROMPT_ID[p], a) for p, a in cases], key, cfg)


def _run(states, key=0, cfg=CFG, steps=STEPS):
  """`_rollout` from the given mock states."""
  st = jax.tree.map(lambda *x: jnp.stack(x), *states)

  def one(st, key):
    es = expert.init(st, cfg)

    def body(c, k):
      st, es = c
      a, es = expert.act(es, st, k, cfg)
      nxt = M.step(st, a, cfg)
      return (nxt, es), (a, nxt.solver.held, nxt.objects.pos)

    return jax.lax.scan(body, (st, es), jax.random.split(key, steps))

  keys = jax.random.split(jax.random.PRNGKey(key), len(states))
  return jax.jit(jax.vmap(one))(st, keys)


@pytest.fixture(scope='module')
def rollout():
  return _rollout(CASES)


def _first_release(held, i):
  """Index of the first step after which case i no longer holds anything (None if never)."""
  h = np.asarray(held[i])
  drops = np.nonzero((h[:-1] >= 0) & (h[1:] < 0))[0]
  return int(drops[0]) + 1 if len(drops) else None


def test_door_table_and_rooms():
  st = M.make_state(CFG, 0, [-1, -1, 0, -1])
  nd = np.asarray(geometry.next_door_table(st.house))
  assert nd.tolist() == [[-1, 0], [0, -1]]
  assert int(geometry.room_of(st.house, jnp.array([7.0, 1.0]))) == 1
  assert int(geometry.room_of(st.house, jnp.array([-3.0, 1.0]))) == 0  # outside: nearest room
  # The straight line from room 0's middle to behind the table crosses its footprint.
  fc, fh, fm = st.house.furn_center, st.house.furn_half, st.house.furn_mask
  assert bool(
      geometry.segment_hits_boxes(jnp.array([2.5, 2.5]), jnp.array([2.5, 5.2]), fc, fh, fm, 0.25))
  assert not bool(
      geometry.segment_hits_boxes(jnp.array([0.5, 2.5]), jnp.array([4.5, 2.5]), fc, fh, fm, 0.25))


def test_actions_follow_the_contract(rollout):
  _, (acts, _, _) = rollout
  for k, (shape, n) in specs.ACTION_SPEC.items():
    a = np.asarray(acts[k])
    assert a.shape == (len(CASES), STEPS) + shape, k
    assert a.dtype == np.int32 and a.min() >= 0 and a.max() < n, k


def test_go_lift_and_answer(rollout):
  (st, _), (acts, _, _) = rollout
  house0 = jax.tree.map(lambda x: x[0], st.house)
  # go: ends within 1 m of the table's footprint (the judge's "near"), facing it.
  assert float(R.dist_to_rect(st.solver.pos[0], R.footprint(house0, 0))) < 1.0
  to_table = np.asarray(house0.furn_center[0, :2] - st.solver.pos[0])
  assert abs(np.arctan2(to_table[1], to_table[0]) - float(st.solver.yaw[0])) < 0.3
  # lift: holds object 1 well above the floor.
  assert int(st.solver.held[1]) == 1 and float(st.objects.pos[1, 1, 2]) > 1.0
  # color: spoke exactly once, on a high-level step, after looking at the object.
  spoke = np.nonzero(np.asarray(acts['text_noop'][5]) == 0)[0]
  assert len(spoke) == 1 and spoke[0] % specs.MACRO == 0 and spoke[0] >= CFG.expert_look_steps


@pytest.mark.parametrize('i,obj,rel,obj2,furn', [(2, 0, R.REL_IN, -1, 1), (3, 2, R.REL_NEAR, 1, -1),
                                                 (4, 1, R.REL_ON, -1, 0)])
def test_placements_hold_after_release(rollout, i, obj, rel, obj2, furn):
  (st, _), (_, held, opos) = rollout
  t = _first_release(held, i)
  assert t is not None, CASES[i]
  objs = jax.tree.map(lambda x: x[i], st.objects).replace(pos=opos[i, t])
  house = jax.tree.map(lambda x: x[i], st.house)
  assert bool(R.relation_holds(house, objs, obj, rel, obj2, furn)), (CASES[i], opos[i, t, obj])


def test_bring_drops_near_setter(rollout):
  (st, _), (_, held, opos) = rollout
  t = _first_release(held, 6)
  assert t is not None
  assert np.linalg.norm(np.asarray(opos[6, t, 2, :2] - st.setter.pos[6])) < 1.0


def test_same_key_same_actions():
  a = _rollout(CASES[:2], key=3)[1][0]
  b = _rollout(CASES[:2], key=3)[1][0]
  for k in a:
    np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))


def test_bad_config_is_named():
  cfg = ph.tiny_config()
  cfg.expert_idle_prob = 1.5
  with pytest.raises(ValueError, match='expert_idle_prob'):
    expert.Expert(cfg)
  cfg = ph.tiny_config()
  cfg.expert_react_steps = (5, 2)
  with pytest.raises(ValueError, match='expert_react_steps'):
    expert.Expert(cfg)


def test_noise_and_pauses_still_solve():
  """Noise injection and random pauses change the actions but the expert still recovers."""
  cfg = ph.tiny_config()
  cfg.expert_noise_prob = 0.05
  cfg.expert_idle_prob = 0.3
  cases = [CASES[1], CASES[5]]  # lift, color
  (st, _), (acts, _, _) = _rollout(cases, cfg=cfg)
  (_, _), (acts0, _, _) = _rollout(cases)
  assert not np.array_equal(np.asarray(acts['move']), np.asarray(acts0['move']))
  noop, noop0 = np.asarray(acts['move_noop']).mean(), np.asarray(acts0['move_noop']).mean()
  assert noop > noop0  # more idling
  assert int(st.solver.held[0]) == 1 and float(st.objects.pos[0, 1, 2]) > 1.0
  assert (np.asarray(acts['text_noop'][1]) == 0).sum() == 1
  import os
  _golden(os.path.join(os.path.dirname(__file__), 'data', 'expert_actions_noisy.npz'), {
      k: np.asarray(v) for k, v in acts.items()
  })


def test_rotate_keeps_a_held_object_upright():
  """The held object keeps its pose in the view frame (physics.step), so looking down tilts it;
  the expert's rotate values (control.rotate_values) hold it upright through the real physics."""
  from playhouse_mjx import geometry as geo
  from playhouse_mjx import physics
  from playhouse_mjx.expert import control as C
  st = M.make_state(CFG, P.PROMPT_ID['lift'], [1, -1, -1, -1], solver_pos=(6.2, 1.0))
  vq = physics.view_quat(st.solver.yaw, st.solver.pitch)
  hold = geo.quat_mul(geo.quat_conj(vq), st.objects.quat[1])
  solver = st.solver.replace(held=jnp.int32(1), hold_quat=hold, grab_prev=jnp.array(True))
  upright = C.upright_quat(jnp.float32(0.0))

  def run(use_rotate):

    def body(c, ly):
      objs, sv = c
      lx = jnp.float32(0.3)
      yaw_n, pitch_n = C.next_view(sv.yaw, sv.pitch, lx, ly, CFG.max_turn, CFG.max_pitch, CFG.dt)
      rot = C.rotate_values(sv.hold_quat, yaw_n, pitch_n, upright, CFG.rot_speed, CFG.dt)
      a = C.encode(jnp.zeros(2), jnp.stack([lx, ly]), 0.0, 1, 0, jnp.zeros(25, jnp.int32), 1,
                   jnp.where(use_rotate, rot, 0.0))
      objs, sv, _ = physics.step(st.house, objs, sv, st.setter, a, CFG)
      tilt = 2 * jnp.arccos(jnp.clip(jnp.abs(jnp.dot(objs.quat[1], upright)), 0, 1))
      return (objs, sv), tilt

    looks = jnp.concatenate([jnp.full((20,), -0.3), jnp.zeros((10,)), jnp.full((10,), 0.2)])
    return jax.lax.scan(body, (st.objects, solver), looks)[1]

  tilt_free, tilt_ctl = jax.jit(lambda: (run(False), run(True)))()
  assert float(tilt_free.max()) > 0.5  # looking down ~0.8 rad tilts it
  assert float(tilt_ctl.max()) < 0.1 and float(tilt_ctl[-1]) < 0.03


def test_placement_finds_room_beside_what_is_there():
  """setter.placement: a cube fits beside another in a corner of the box, not beside one in the
  middle, and the spot it picks keeps the footprints apart and inside the box."""
  from playhouse_mjx.language import setter as S
  st = M.make_state(CFG, P.PROMPT_ID['position'], [1, -1, 1, 1])
  box = 3  # the mock box's inside: x 9.35..9.85, y 2.25..2.75; objects are 0.2 m cubes
  skip = jnp.arange(3) == 1
  mid = st.objects.replace(pos=st.objects.pos.at[2].set(jnp.array([9.6, 2.5, 0.12])))
  corner = st.objects.replace(pos=st.objects.pos.at[2].set(jnp.array([9.46, 2.36, 0.12])))
  _, _, c_mid = S.placement(st.house, mid, box, 1, skip)
  xy, _, c_corner = S.placement(st.house, corner, box, 1, skip)
  assert float(c_mid) < 0 < S.FIT_CLEARANCE <= float(c_corner)
  gap = np.abs(np.asarray(xy) - np.array([9.46, 2.36])) - 0.2
  assert gap.max() >= S.FIT_CLEARANCE - 1e-6
  assert 9.35 + 0.1 <= float(xy[0]) <= 9.85 - 0.1 and 2.25 + 0.1 <= float(xy[1]) <= 2.75 - 0.1


def test_no_furniture_part_stands_inside_a_surface():
  """setter.placement relies on this: every part rising above a surface things are dropped on
  (the highest plain / container one, setter.drop_surface) lies outside its rectangle (container
  walls, backrests, pillows), so keeping the footprint inside clears it."""
  from playhouse_mjx import catalogue as cat
  for k, name in enumerate(cat.FURNITURE_NAMES):
    surfs = np.nonzero(cat.FURN_SURF_MASK[k])[0]
    for inside in (False, True):
      kind = [j for j in surfs if cat.FURN_SURF_INSIDE[k, j] == inside]
      if not kind:
        continue
      j = max(kind, key=lambda j: cat.FURN_SURF_Z[k, j])
      r, z = cat.FURN_SURF_RECT[k, j], cat.FURN_SURF_Z[k, j]
      for q in np.nonzero(cat.FURN_PART_MASK[k])[0]:
        c, h = cat.FURN_PART_C[k, q], cat.FURN_PART_H[k, q]
        if c[2] + h[2] <= z + 0.02 or c[2] - h[2] >= z + 1.0:
          continue
        ox = min(c[0] + h[0], r[2]) - max(c[0] - h[0], r[0])
        oy = min(c[1] + h[1], r[3]) - max(c[1] - h[1], r[1])
        assert min(ox, oy) <= 1e-6, (name, int(j), int(q))


def test_setter_fit_promises_an_expert_spot():
  """Whenever setter.fits says yes, setter.placement finds a spot with FIT_CLEARANCE, whose
  footprint is inside the box and clear of the other object (random boxes-with-a-toy)."""
  from playhouse_mjx.language import setter as S
  st = M.make_state(CFG, P.PROMPT_ID['position'], [1, -1, 1, 1])
  k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
  n = 256
  other_xy = jax.random.uniform(k1, (n, 2),
                                minval=jnp.array([9.35, 2.25]),
                                maxval=jnp.array([9.85, 2.75]))
  other_half = jax.random.uniform(k2, (n, 3), minval=0.03, maxval=0.15)
  mine_half = jax.random.uniform(k3, (n, 3), minval=0.03, maxval=0.2)

  def one(xy, oh, mh):
    objs = st.objects.replace(pos=st.objects.pos.at[2].set(jnp.concatenate([xy, oh[2:] + 0.02])),
                              half=st.objects.half.at[2].set(oh).at[1].set(mh))
    skip = jnp.arange(3) == 1
    ok = S.fits(st.house, objs, 1, 1, True, skip)
    spot, turn, clear = S.placement(st.house, objs, 3, 1, skip)
    fh = jnp.where(turn == 0, mh[:2], mh[1::-1])
    gap = jnp.max(jnp.abs(spot - xy) - fh - oh[:2])
    return ok, clear, gap, spot, fh

  ok, clear, gap, spot, fh = jax.jit(jax.vmap(one))(other_xy, other_half, mine_half)
  ok, clear, gap, spot, fh = (np.asarray(v) for v in (ok, clear, gap, spot, fh))
  assert 0.1 < ok.mean() < 0.9  # the sample has both
  assert (clear[ok] >= S.FIT_CLEARANCE - 1e-6).all()
  assert (gap[ok] >= S.FIT_CLEARANCE - 1e-6).all()
  lo, hi = np.array([9.35, 2.25]), np.array([9.85, 2.75])
  assert ((spot - fh >= lo - 1e-6) & (spot + fh <= hi + 1e-6))[ok].all()


def test_approach_point_has_a_clear_last_leg():
  """policy._approach: when the approach point straight out in front of the goal has a last leg
  that clips a neighbour's corner (the solver then stood at it forever: default-house position
  games, seed 1, ids 499 and 538), a turned one whose two legs are both clear is taken."""
  from playhouse_mjx.expert import geometry as G
  from playhouse_mjx.expert import policy as PO
  st = M.make_state(CFG, P.PROMPT_ID['position'], [1, -1, 1, 1])
  h = st.house  # room 1: x 5..10, y 0..5; the box's footprint x 9.3..9.9, y 2.2..2.8
  goal, front = jnp.array([9.0, 2.5]), jnp.array([0.28, -0.96])
  radius = float(CFG.avatar_radius)
  inflate = radius + 0.03
  hits = lambda a, b: bool(
      G.segment_hits_boxes(a, b, h.furn_center, h.furn_half, h.furn_mask, inflate))
  plain = goal + front * 0.7
  assert hits(plain, goal)  # the old approach point: its last leg clips the box's corner
  pt, ok = jax.jit(PO._approach)(h, jnp.int32(1), plain, goal, front, radius, inflate)
  assert bool(ok) and not hits(plain, pt) and not hits(pt, goal)
  assert float(jnp.linalg.norm(pt - goal)) > 0.5


def _golden(path, arrays):
  """Compare `arrays` (name -> array) with the recorded file; MIA_RECORD_GOLDEN=1 rewrites it."""
  import os
  if os.environ.get('MIA_RECORD_GOLDEN'):
    np.savez_compressed(path, **arrays)
  want = np.load(path)
  assert sorted(want.files) == sorted(arrays)
  for k, v in arrays.items():
    np.testing.assert_array_equal(np.asarray(v), want[k], err_msg=k)


def test_actions_match_the_recorded_episode(rollout):
  """The expert's actions on the fixed-seed rollout are bit-identical to the recorded ones (a
  refactor of `act` must not change an episode; tests/data/expert_actions.npz)."""
  import os
  acts = rollout[1][0]
  _golden(os.path.join(os.path.dirname(__file__), 'data', 'expert_actions.npz'), {
      k: np.asarray(v) for k, v in acts.items()
  })


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_walk_ahead_faces_its_way_and_still_solves():
  """expert_walk_ahead > 0: far from the goal the expert walks forward only (no strafing) and
  looks where it goes; it still solves go, lift and color. 0 (the default) strafes."""
  cfg = ph.tiny_config()
  cfg.expert_walk_ahead = 0.6
  cases = [CASES[0], CASES[1], CASES[5]]  # go, lift, color
  (st, _), (acts, _, _) = _rollout(cases, cfg=cfg)
  (_, _), (acts0, _, _) = _rollout(cases)
  house0 = jax.tree.map(lambda x: x[0], st.house)
  assert float(R.dist_to_rect(st.solver.pos[0], R.footprint(house0, 0))) < 1.0
  assert int(st.solver.held[1]) == 1 and float(st.objects.pos[1, 1, 2]) > 1.0
  assert (np.asarray(acts['text_noop'][2]) == 0).sum() == 1

  def strafe_share(a):
    """Share of acting steps that step sideways by more than a fifth of full speed."""
    acting = np.asarray(a['move_noop']) == 0
    mx = np.asarray(specs.bin_to_unit(a['move'][..., 0], specs.MOVE_BINS))
    return float((np.abs(mx) > 0.2)[acting].mean())

  assert strafe_share(acts) < 0.5 * strafe_share(acts0), (strafe_share(acts), strafe_share(acts0))


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_press_on_frame_grabs_only_when_a_macro_step_begins():
  """expert_press_on_frame: every grab happens on a step t with t % 8 == 0 (a hierarchical
  agent's frame), the expert standing still while it waits on target; lift and position are
  still solved. The default presses on other steps too (the switch changes something)."""
  cfg = ph.tiny_config()
  cfg.expert_press_on_frame = True
  cases = [CASES[1], CASES[2]]  # lift, position
  (st, _), (acts, held, pos) = _rollout(cases, cfg=cfg)
  (_, _), (_, held0, _) = _rollout(cases + [CASES[4]])
  assert int(st.solver.held[0]) == 1 and float(st.objects.pos[0, 1, 2]) > 1.0  # lifted
  grabs = lambda h: [
      int(i)
      for c in range(h.shape[0])
      for i in np.nonzero((h[c, 1:] >= 0) & (h[c, :-1] < 0))[0] + 1
  ]
  on = grabs(np.asarray(held))
  assert on and all(i % specs.MACRO == 0 for i in on), on  # action i acts on the state at t = i
  assert any(i % specs.MACRO for i in grabs(np.asarray(held0))), grabs(np.asarray(held0))
  assert _first_release(held, 1) is not None  # position: carried and let go


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_aim_per_frame_arrives_on_target_as_a_frame_begins():
  """expert_aim_per_frame (with press_on_frame): the turn to the aim is spread over the macro
  step, so the expert reaches the target as the next frame begins instead of turning at full
  speed and then standing still on it until the frame; every grab is still on a frame, lift and
  position are still solved, and no grab comes later than the default expert's."""
  cases = [CASES[1], CASES[2]]  # lift, position
  runs = {}
  for aim in (False, True):
    cfg = ph.tiny_config()
    cfg.expert_press_on_frame, cfg.expert_aim_per_frame = True, aim
    runs[aim] = _rollout(cases, cfg=cfg)
  (st, _), (acts, held, _) = runs[True]
  assert int(st.solver.held[0]) == 1 and float(st.objects.pos[0, 1, 2]) > 1.0  # lifted
  assert _first_release(held, 1) is not None  # position: carried and let go

  def first_grabs(h):
    h = np.asarray(h)
    return [int(np.nonzero((h[c, 1:] >= 0) & (h[c, :-1] < 0))[0][0]) + 1 for c in range(len(h))]

  def still_before(a, t, c=0):  # acting steps with the view still in the macro step before t
    look, noop = np.asarray(a['look'])[c], np.asarray(a['move_noop'])[c]
    span = range(t - specs.MACRO, t)
    return sum(bool((look[i] == specs.LOOK_STILL).all() and noop[i] == 0) for i in span)

  on, on0 = first_grabs(held), first_grabs(runs[False][1][1])
  assert all(i % specs.MACRO == 0 for i in on), on
  assert all(i <= j for i, j in zip(on, on0)), (on, on0)
  waited, waited0 = still_before(acts, on[0]), still_before(runs[False][1][0], on0[0])
  assert waited0 >= 3 and waited < waited0, (waited, waited0)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_clear_carries_each_object_off_the_furniture():
  """clear: each object is carried to the floor in front of the furniture and put down once. The
  failure this guards (expert gate, default house, seed 0, games 5 / 17 / 20: 110 of 505 clear
  games failed): the task's object left out the held one, so the expert let go of everything
  it picked up, right after the grab, and where the hold point was over the furniture the object
  fell back on it, grab after grab, until the time ran out."""
  one = M.make_state(CFG, P.PROMPT_ID['clear'], [-1, -1, 0, -1])  # object 0 on the table
  objs = one.objects
  two = one.replace(objects=objs.replace(pos=objs.pos.at[2].set(jnp.array([2.2, 4.5, 0.85]))))
  (final, _), (_, held, _) = _run([one, two], steps=400)
  held = np.asarray(held)
  for c, objects in enumerate(([0], [0, 2])):
    on = np.asarray(
        R.furniture_objects(jax.tree.map(lambda x: x[c], final.house),
                            jax.tree.map(lambda x: x[c], final.objects), 0))
    assert not on.any() and int(final.solver.held[c]) == -1, (c, np.nonzero(on)[0])
    grabs = np.nonzero((held[c, 1:] >= 0) & (held[c, :-1] < 0))[0] + 1
    assert sorted(set(held[c][held[c] >= 0].tolist())) == objects, held[c]
    assert len(grabs) == len(objects), grabs  # one grab per object, no drop and re-grab
