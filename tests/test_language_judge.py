"""The judge's criteria on hand-made situations, and the game's chaining of instructions."""
import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import config
from playhouse_mjx import specs
import fake_state
from playhouse_mjx.language import game as game_lib
from playhouse_mjx.language import judge
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import relations as rel
from playhouse_mjx.language import tokenizer as tk

CFG = config.tiny_config()
CFG.instr_per_episode = 2  # the chaining test below spends this budget
P = prompts.PROMPT_ID
_cond = jax.jit(judge.condition)
ST = fake_state.fake_state(0, n_rooms=2, n_furn=6, n_obj=8)
NOOP = specs.noop_action()


def _game(prompt, args, accept=(-1, -1, -1, -1)):
  g = game_lib.empty_game()
  return g.replace(prompt=jnp.int32(P[prompt]),
                   args=jnp.asarray(args, jnp.int32),
                   extra={
                       **g.extra, 'accept': jnp.asarray(accept, jnp.int32),
                       'timeout': jnp.int32(CFG.instr_timeout)
                   })


def _with(st, o=None, pos=None, held=None, solver=None, yaw=None):
  ob, so = st.objects, st.solver
  if pos is not None:
    ob = ob.replace(pos=ob.pos.at[o].set(jnp.asarray(pos, jnp.float32)))
  if held is not None:
    so = so.replace(held=jnp.int32(held))
  if solver is not None:
    so = so.replace(pos=jnp.asarray(solver, jnp.float32))
  if yaw is not None:
    so = so.replace(yaw=jnp.float32(yaw))
  return st.replace(objects=ob, solver=so)


def _holds(g, st, action=NOOP):
  h, f = _cond(g, st, action)
  return bool(h), bool(f)


def _say(text):
  a = dict(NOOP)
  a['text'] = jnp.asarray(tk.encode(text, specs.SOLVER_TEXT_LEN))
  a['text_noop'] = jnp.int32(0)
  return a


def test_go_object_needs_distance_and_facing():
  g = _game('go', [0, -1, -1, -1])
  p = np.asarray(ST.objects.pos[0])
  near = _with(ST, solver=p[:2] - np.array([1.0, 0.0]), yaw=0.0)
  assert _holds(g, near) == (True, False)
  assert not _holds(g, _with(near, yaw=np.pi))[0]  # facing away
  assert not _holds(g, _with(ST, solver=p[:2] - np.array([2.5, 0.0]), yaw=0.0))[0]  # too far


def test_go_room():
  g = _game('go', [-1, -1, -1, 1])
  assert not _holds(g, _with(ST, solver=[1.0, 1.0]))[0]
  assert _holds(g, _with(ST, solver=[7.0, 1.0]))[0]


def test_lift_height_and_held():
  g = _game('lift', [2, -1, -1, -1])
  up = _with(ST, o=2, pos=[1.0, 1.0, 1.2], held=2)
  assert _holds(g, up)[0]
  assert not _holds(g, _with(up, held=-1))[0]
  assert not _holds(g, _with(ST, o=2, pos=[1.0, 1.0, 0.4], held=2))[0]


def _top_of(f):
  s = int(np.argmax((np.asarray(ST.house.surf_furn) == f) & np.asarray(ST.house.surf_mask)))
  r = np.asarray(ST.house.surf_rect[s])
  return np.array([(r[0] + r[2]) / 2, (r[1] + r[3]) / 2,
                   float(ST.house.surf_z[s])]), bool(ST.house.surf_container[s])


def test_position_on_in_near_and_not_while_held():
  o = 1
  hz = float(ST.objects.half[o, 2])
  for f in range(6):
    c, cont = _top_of(f)
    r = rel.REL_IN if cont else rel.REL_ON
    g = _game('position', [o, -1, f, r])
    placed = _with(ST, o=o, pos=[c[0], c[1], c[2] + hz])
    assert _holds(g, placed)[0], (f, names.FURNITURE_NAMES[int(ST.house.furn_kind[f])])
    assert not _holds(g, _with(placed, held=o))[0]
    other = _game('position', [o, -1, f, rel.REL_ON if cont else rel.REL_IN])
    assert not _holds(other, placed)[0]
  g = _game('position', [o, 3, -1, rel.REL_NEAR])
  p3 = np.asarray(ST.objects.pos[3])
  assert _holds(g, _with(ST, o=o, pos=[p3[0] + 0.5, p3[1], hz]))[0]
  assert not _holds(g, _with(ST, o=o, pos=[p3[0] + 2.0, p3[1], hz]))[0]


def test_bring_together_show_clear():
  se = np.asarray(ST.setter.pos)
  g = _game('bring', [4, -1, -1, -1])
  assert _holds(g, _with(ST, o=4, pos=[se[0] + 1.0, se[1], 0.08]))[0]
  assert not _holds(g, _with(ST, o=4, pos=[se[0] + 2.5, se[1], 0.08]))[0]
  g = _game('together', [4, 5, -1, -1])
  p5 = np.asarray(ST.objects.pos[5])
  assert _holds(g, _with(ST, o=4, pos=[p5[0] + 0.3, p5[1], p5[2]]))[0]
  assert not _holds(g, _with(ST, o=4, pos=[p5[0] + 1.0, p5[1], p5[2]]))[0]
  # setter at (2.5, 2.5) looks along -x (yaw pi)
  g = _game('show', [4, -1, -1, -1])
  shown = _with(ST, o=4, pos=[1.5, 2.5, 1.2], held=4)
  assert _holds(g, shown)[0]
  assert not _holds(g, _with(ST, o=4, pos=[3.5, 2.5, 1.2], held=4))[0]  # behind the setter
  assert not _holds(g, _with(shown, held=-1))[0]
  furn, _ = rel.support_furniture(ST.house, ST.objects)
  f = int(np.asarray(furn)[np.asarray(furn) >= 0][0])
  g = _game('clear', [-1, -1, f, -1])
  assert not _holds(g, ST)[0]
  st = ST
  for o in np.nonzero(np.asarray(furn) == f)[0]:
    st = _with(st, o=int(o), pos=[1.0 + 0.3 * int(o), 0.5, 0.08])
  assert _holds(g, st)[0]


def test_question_answers_normalised():
  grey = prompts.answer_id('colour', names.COLOUR_NAMES.index('grey'))
  g = _game('color', [0, -1, -1, -1], (grey, -1, -1, -1))
  assert _holds(g, ST, _say('it is gray')) == (True, False)
  assert _holds(g, ST, _say('grey')) == (True, False)
  assert _holds(g, ST, _say('it is red')) == (False, True)
  assert _holds(g, ST, _say('grey or red')) == (False, True)  # hedging on another colour fails
  assert _holds(g, ST, NOOP) == (False, False)  # silence: not answered yet
  three = prompts.answer_id('number', 3)
  g = _game('count', [0, -1, -1, -1], (three, -1, -1, -1))
  for s in ('three', '3', 'there are 3', 'i count three'):
    assert _holds(g, ST, _say(s))[0], s
  for s in ('13', 'thirty', 'two', '2 or 3'):
    assert not _holds(g, ST, _say(s))[0], s
  no = prompts.answer_id('no', 0)
  g = _game('exist', [0, -1, -1, -1], (no, -1, -1, -1))
  for s in ('no', 'nope', "no, there isn't", 'there is not'):
    assert _holds(g, ST, _say(s))[0], s
  assert not _holds(g, ST, _say('yes'))[0]
  assert not _holds(g, ST, _say('nothing here, not sure, yes'))[0]


def test_game_chains_success_gap_and_next_instruction():
  step = jax.jit(lambda g, s, a, k: game_lib.step_game(g, s, a, k, CFG))
  g = _game('lift', [2, -1, -1, -1])
  g = g.replace(n_instr=jnp.int32(1))
  up = _with(ST, o=2, pos=[1.0, 1.0, 1.2], held=2)
  rewards = []
  for t in range(int(judge.DWELL[P['lift']])):
    g, r = step(g, up, NOOP, jax.random.key(t))
    rewards.append(float(r))
  assert rewards[-1] == 1.0 and sum(rewards) == 1.0
  assert int(g.prompt) == -1 and bool(g.success) and int(g.n_success) == 1
  text = np.asarray(g.setter_text)
  for t in range(CFG.instr_gap - 1):
    g, r = step(g, ST, NOOP, jax.random.key(100 + t))
    assert int(g.prompt) == -1 and (np.asarray(g.setter_text) == text).all()  # sticky
  g, _ = step(g, ST, NOOP, jax.random.key(7))
  assert int(g.prompt) >= 0 and int(g.n_instr) == 2 and not bool(g.success)
  # episode budget spent (CFG: 2 instructions): a time-out ends it, nothing new comes
  g = g.replace(t_instr=jnp.int32(CFG.instr_timeout - 1),
                extra={
                    **g.extra, 'timeout': jnp.int32(CFG.instr_timeout)
                })
  g, r = step(g, ST, NOOP, jax.random.key(8))
  assert int(g.prompt) == -1 and not bool(g.success) and float(r) == 0.0
  for t in range(CFG.instr_gap + 2):
    g, _ = step(g, ST, NOOP, jax.random.key(200 + t))
  assert int(g.prompt) == -1 and int(g.n_instr) == 2


def test_wrong_answer_ends_question():
  step = jax.jit(lambda g, s, a, k: game_lib.step_game(g, s, a, k, CFG))
  yes = prompts.answer_id('yes', 1)
  g = _game('exist', [0, -1, -1, -1], (yes, -1, -1, -1)).replace(n_instr=jnp.int32(2))
  g, r = step(g, ST, _say('no'), jax.random.key(0))
  assert int(g.prompt) == -1 and float(r) == 0.0 and not bool(g.success)
  assert (np.asarray(g.solver_text) == tk.encode('no', 25)).all()
