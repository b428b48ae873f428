"""Expert planning and control on a tiny kinematic mock house (playhouse_mjx/expert/mock.py).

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
from playhouse_mjx.expert import mock as M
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
  states = [M.make_state(cfg, P.PROMPT_ID[p], a) for p, a in cases]
  st = jax.tree.map(lambda *x: jnp.stack(x), *states)

  def one(st, key):
    es = expert.init(st, cfg)

    def body(c, k):
      st, es = c
      a, es = expert.act(es, st, k, cfg)
      nxt = M.step(st, a, cfg)
      return (nxt, es), (a, nxt.solver.held, nxt.objects.pos)

    return jax.lax.scan(body, (st, es), jax.random.split(key, STEPS))

  keys = jax.random.split(jax.random.PRNGKey(key), len(cases))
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
  assert bool(geometry.segment_hits_boxes(jnp.array([2.5, 2.5]), jnp.array([2.5, 5.2]), fc, fh, fm,
                                          0.25))
  assert not bool(geometry.segment_hits_boxes(jnp.array([0.5, 2.5]), jnp.array([4.5, 2.5]), fc, fh,
                                              fm, 0.25))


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


@pytest.mark.parametrize('i,obj,rel,obj2,furn', [
    (2, 0, R.REL_IN, -1, 1), (3, 2, R.REL_NEAR, 1, -1), (4, 1, R.REL_ON, -1, 0)])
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
