"""Phase diagnostics of probe episodes (`playhouse_mjx.phases`): the per-step tests on hand-made
states, the accumulator's counting, and the expert against the random policy on the real env."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import config
from playhouse_mjx import evaluate as ev
from playhouse_mjx import phases
from playhouse_mjx import physics
from playhouse_mjx import probes
import fake_state
from playhouse_mjx.language import game as game_lib
from playhouse_mjx.language import names

CFG = config.tiny_config()
LIFT = probes.PROBE_NAMES.index('lift')


def _lift_state(seed=3):
  """A fake state with a lift instruction; its object a ball, every other object masked out."""
  st = fake_state.fake_state(seed, n_obj=6)
  st = st.replace(game=game_lib.init_game(jax.random.key(seed), st, CFG, probe_id=LIFT))
  o = int(st.game.args[0])
  assert int(st.game.prompt) >= 0 and o >= 0
  ob = st.objects
  ob = ob.replace(category=ob.category.at[o].set(names.OBJECT_NAMES.index('ball')),
                  mask=jnp.arange(ob.mask.shape[0]) == o,
                  pos=ob.pos.at[o].set(jnp.asarray([3.0, 2.0, 0.2])))
  return st.replace(objects=ob, setter=st.setter.replace(pos=jnp.asarray([9.0, 4.5]))), o


def _stand(st, o, back, turn=0.0):
  """The solver `back` metres from the object along -x, looking at its centre (+ `turn` yaw)."""
  lo, hi = physics.object_prim_bounds(st.objects)
  c = (lo[o] + hi[o]) / 2
  pos = c[:2] - jnp.asarray([back, 0.0])
  pitch = jnp.arctan2(c[2] - CFG.eye_height, back)
  return st.replace(solver=st.solver.replace(pos=pos, yaw=jnp.float32(turn), pitch=pitch))


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_step_flags_reach_aim_hold_and_lift_on_hand_made_states():
  st, o = _lift_state()
  flags = jax.jit(lambda s: phases.step_flags(s, s.game.args, CFG))
  got = lambda s: {k: bool(v) for k, v in flags(s).items()}
  assert got(_stand(st, o, 1.2)) == dict(near=True, aimed=True, held=False, lifted=False)
  # within reach, looking away: near only
  assert got(_stand(st, o, 1.2, turn=np.pi)) == dict(near=True,
                                                     aimed=False,
                                                     held=False,
                                                     lifted=False)
  # looking at it from beyond reach: neither (the ray hits it, past cfg.reach)
  assert got(_stand(st, o, CFG.reach + 1.0)) == dict(near=False,
                                                     aimed=False,
                                                     held=False,
                                                     lifted=False)
  held = _stand(st, o, 1.2)
  held = held.replace(solver=held.solver.replace(held=jnp.int32(o)))
  assert got(held)['held'] and not got(held)['lifted']  # held at 0.2 m: not lifted
  up = held.replace(objects=held.objects.replace(pos=held.objects.pos.at[o, 2].set(1.0)))
  assert got(up)['held'] and got(up)['lifted']


def test_accumulator_counts_live_steps_only_and_sees_a_release():
  """Near -> held and lifted -> let go -> the instruction ends (that step counts) -> far away
  after the end (does not count)."""
  st, o = _lift_state()
  batch = lambda s: jax.tree.map(lambda x: x[None], s)
  with_held = lambda s, h: s.replace(solver=s.solver.replace(held=jnp.int32(h)))
  near = _stand(st, o, 1.2, turn=np.pi)
  lifted = with_held(_stand(st, o, 1.2), o)
  lifted = lifted.replace(objects=lifted.objects.replace(pos=lifted.objects.pos.at[o, 2].set(1.0)))
  dropped = _stand(st, o, 0.5)
  ended = dropped.replace(game=dropped.game.replace(prompt=jnp.int32(-1)))
  after = _stand(ended, o, 6.0)
  acc = phases.init(batch(_stand(st, o, 4.0, turn=np.pi)), CFG)
  seen = [{k: float(v[0]) for k, v in phases.episode_values(acc).items()}]
  for s in (near, lifted, dropped, ended, after):
    acc = phases.update(acc, batch(s), CFG)
    seen.append({k: float(v[0]) for k, v in phases.episode_values(acc).items()})
  assert [v['reach'] for v in seen] == [0, 1, 1, 1, 1, 1]
  assert [v['aimed'] for v in seen] == [0, 0, 1, 1, 1, 1]
  assert [v['grabbed'] for v in seen] == [0, 0, 1, 1, 1, 1]
  assert [v['lifted'] for v in seen] == [0, 0, 1, 1, 1, 1]
  assert [v['released'] for v in seen] == [0, 0, 0, 1, 1, 1]
  assert [v['longest_hold'] for v in seen] == [0, 0, 1, 1, 1, 1]  # one step held
  # aimed with nothing held: `dropped` and `ended` (its last counted step), not `after`
  assert [v['aim_steps'] for v in seen] == [0, 0, 0, 1, 2, 2]
  assert [v['aim_frames'] for v in seen] == [0, 0, 0, 1, 2, 2]  # every state here has t = 0
  between = phases.update(phases.init(batch(near), CFG), batch(dropped.replace(t=jnp.int32(3))),
                          CFG)  # aimed on a step that ends between two frames
  assert float(between['aim_steps'][0]) == 1 and float(between['aim_frames'][0]) == 0
  np.testing.assert_allclose([v['min_dist'] for v in seen], [4.0, 1.2, 1.2, 0.5, 0.5, 0.5],
                             atol=1e-5)
  # within GO_DIST (1.5 m) on the last counted step (`ended`), though the solver left after it
  assert [v['end_within_reach'] for v in seen] == [0, 1, 1, 1, 1, 1]
  assert not bool(acc['live'][0])
  assert phases.summary(phases.episode_values(acc), 'lift') == dict(min_dist=pytest.approx(0.5),
                                                                    reach=1.0,
                                                                    aimed=1.0,
                                                                    grabbed=1.0,
                                                                    lifted=1.0,
                                                                    aim_steps=2.0,
                                                                    aim_frames=2.0,
                                                                    longest_hold=1.0)
  assert phases.names('color') == () and phases.summary({}, 'color') == {}
  assert phases.names('go') == ('min_dist', 'end_within_reach')
  assert phases.names('position')[5] == 'released' and phases.names('drum_lift') == phases.LIFT


def test_reports_show_the_phases_side_by_side_and_curves_leave_them_out():
  from experiments import publish, report
  assert report.PHASE_ORDER == phases.ORDER
  res = {
      pol: {
          'go': {
              'success': s,
              'phases': {
                  'min_dist': d,
                  'end_within_reach': s
              }
          },
          'color': {
              'success': s,
              'phases': {}
          }
      } for pol, s, d in (('agent', 0.25, 2.5), ('expert', 1.0, 0.75))
  }
  lines = report.phase_table(res)
  assert '| probe | phase | agent | expert |' in lines
  assert '| go | min_dist | 2.50 m | 0.75 m |' in lines
  assert '| go | end_within_reach | 25% | 100% |' in lines
  assert not any(l.startswith('| color |') for l in lines)
  assert report.phase_table({'agent': {'go': {'success': 0.5}}}) == []  # results without phases
  rows = [{'step': 10, 'probe/go': 0.5, 'probe/mean': 0.5, 'probe/go/min_dist': 3.0}]
  cfg = {'train': {'batch_size': 2, 'unroll': 2, 'probe_episodes': 4}}
  assert publish.train_curve(rows, cfg)[0]['probes'] == {'go': 0.5}


@pytest.mark.slow  # the real env's reset and step compile (a minute or more on a 2-core CPU)
def test_expert_gets_through_every_lift_phase_and_random_does_not():
  cache, key = {}, jax.random.key(0)
  run = lambda pol: ev.evaluate(pol, ('go', 'lift'),
                                episodes=3,
                                batch_size=3,
                                env_config=CFG,
                                progress=False,
                                key=key,
                                cache=cache,
                                compiler_options=ev.cpu_compiler_options(1))
  expert, rand = run(ev.expert_policy()), run(ev.random_policy())
  print({
      'expert': {
          p: r['phases'] for p, r in expert.items()
      },
      'random': {
          p: r['phases'] for p, r in rand.items()
      }
  })
  e, r = expert['lift']['phases'], rand['lift']['phases']
  assert expert['lift']['success'] == 1.0
  assert {
      k: v for k, v in e.items() if k not in ('min_dist',) + phases.STEP_COUNTS
  } == dict(reach=1.0, aimed=1.0, grabbed=1.0, lifted=1.0)
  # it stops on the object before it presses and holds it until it is up (several steps)
  assert e['aim_steps'] >= 1.0 and e['longest_hold'] >= 5.0, e
  assert r['longest_hold'] <= e['longest_hold'], r
  assert r['lifted'] == 0.0 and rand['lift']['success'] == 0.0
  assert r['min_dist'] > e['min_dist']
  for res in (expert, rand):
    ph = res['lift']['phases']
    assert ph['lifted'] <= ph['grabbed'] <= ph['aimed'] <= ph['reach'], ph
  g = expert['go']['phases']
  assert set(g) == {'min_dist', 'end_within_reach'}
  assert g['end_within_reach'] == expert['go']['success'] == 1.0
  assert rand['go']['phases']['min_dist'] > g['min_dist']
