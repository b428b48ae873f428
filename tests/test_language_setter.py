"""The scripted setter on synthetic houses: grounded, unique, paraphrased, answers right."""
import collections
import re

import jax
import numpy as np
import pytest

from playhouse_mjx import config
from playhouse_mjx import probes
from playhouse_mjx.language import answers
import fake_state
from playhouse_mjx.language import game as game_lib
from playhouse_mjx.language import judge
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import relations as rel
from playhouse_mjx.language import tokenizer as tk

CFG = config.tiny_config()
N = 96
_init = jax.jit(jax.vmap(lambda k, s: game_lib.init_game(k, s, CFG), in_axes=(0, None)))


@pytest.fixture(scope='module')
def samples():
  out = []
  for seed in range(3):
    st = fake_state.fake_state(seed, n_rooms=2, n_furn=6, n_obj=10)
    g = _init(jax.random.split(jax.random.key(seed), N), st)
    out.append((st, jax.device_get(g)))
  return out


def _facts(st):
  ob = st.objects
  room = np.asarray(rel.room_of(st.house, ob.pos[:, :2]))
  rtype = np.where(room >= 0, np.asarray(st.house.room_type)[np.maximum(room, 0)], -1)
  furn, cont = map(np.asarray, rel.support_furniture(st.house, ob))
  fkind = np.where(furn >= 0, np.asarray(st.house.furn_kind)[np.maximum(furn, 0)], -1)
  return np.asarray(ob.category), np.asarray(ob.colour), np.asarray(
      ob.mask), rtype, furn, cont, fkind


def _descriptions(st, o):
  cat, col, mask, rtype, furn, cont, fkind = _facts(st)
  base = [names.OBJECT_NAMES[cat[o]], names.COLOUR_NAMES[col[o]] + ' ' + names.OBJECT_NAMES[cat[o]]]
  out = ['the ' + b for b in base]
  if rtype[o] >= 0:
    out += [f'the {b} in the {names.ROOM_WORDS[rtype[o]]}' for b in base]
  if furn[o] >= 0:
    out += [
        f'the {b} {"in" if cont[o] else "on"} the {names.FURNITURE_NAMES[fkind[o]]}' for b in base
    ]
  return out


def _game(g, i):
  return jax.tree.map(lambda x: x[i], g)


def test_empty_and_init_have_same_structure(samples):
  st, g = samples[0]
  e = game_lib.empty_game()
  gi = _game(g, 0)
  assert jax.tree.structure(e) == jax.tree.structure(gi)
  for a, b in zip(jax.tree.leaves(e), jax.tree.leaves(gi)):
    assert a.shape == b.shape and a.dtype == b.dtype
  assert e.setter_text.shape == (32,) and e.solver_text.shape == (25,)


def test_text_is_canonical_and_varied(samples):
  texts = set()
  for st, g in samples:
    for i in range(N):
      t = np.asarray(g.setter_text[i])
      assert g.prompt[i] >= 0
      s = tk.decode(t)
      assert (tk.encode(s, 32) == t).all(), s
      texts.add(s)
  assert len(texts) > 0.8 * 3 * N


def test_object_references_are_unique(samples):
  checked = 0
  for st, g in samples:
    n_obj = int(np.asarray(st.objects.mask).sum())
    for i in range(N):
      p = prompts.PROMPTS[g.prompt[i]]
      if p not in ('lift', 'bring', 'show', 'color', 'where', 'position',
                   'together') and not (p == 'go' and g.args[i, 0] >= 0):
        continue
      o = int(g.args[i, 0])
      s = tk.decode(g.setter_text[i])
      if g.extra['ambiguous'][i]:  # named by the bare category on purpose (cfg.clarify_prob)
        assert p != 'color' and re.search(
            r'\bthe ' + names.OBJECT_NAMES[st.objects.category[o]] + r'\b', s), s
        s = tk.decode(g.extra['clarify'][i])  # the unique expression comes with the reply
      cands = [d for d in _descriptions(st, o) if re.search(re.escape(d) + r'\b', s)]
      assert cands, (s, _descriptions(st, o))
      d = max(cands, key=len)
      holders = [j for j in range(n_obj) if d in _descriptions(st, j)]
      assert holders == [o], (s, d, holders)
      if p == 'color':
        assert names.COLOUR_NAMES[st.objects.colour[o]] not in s.split()
        assert g.answer[i] == prompts.answer_id('colour', int(st.objects.colour[o]))
      checked += 1
  assert checked > 50


def test_count_and_exist_answers(samples):
  yes_no = collections.Counter()
  for st, g in samples:
    cat, col, mask, rtype, furn, cont, fkind = _facts(st)
    room = np.asarray(rel.room_of(st.house, st.objects.pos[:, :2]))
    for i in range(N):
      p = prompts.PROMPTS[g.prompt[i]]
      if p not in ('count', 'exist'):
        continue
      c, cl, f, r = g.args[i]
      m = mask & (cat == c) & ((cl < 0) | (col == cl))
      if r >= 0:
        m &= room == r
      if p == 'exist' and f >= 0:
        m &= furn == f
      if p == 'count':
        assert g.answer[i] == prompts.answer_id('number', int(m.sum()))
      else:
        want = 'yes' if m.any() else 'no'
        assert g.answer[i] == prompts.answer_id(want, 0), tk.decode(g.setter_text[i])
        yes_no[want] += 1
  assert yes_no['yes'] > 0 and yes_no['no'] > 0


def test_all_prompts_reachable_except_clear(samples):
  seen = {prompts.PROMPTS[p] for _, g in samples for p in g.prompt}
  assert 'clear' not in seen
  assert len(seen) >= 10, seen


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_probe_mode_is_templated():
  st = fake_state.fake_state(1, n_obj=10)
  cfg = probes.probe_config('lift', CFG)
  g = jax.vmap(lambda k: game_lib.init_game(k, st, cfg))(jax.random.split(jax.random.key(0), 8))
  assert (np.asarray(g.prompt) == prompts.PROMPT_ID['lift']).all()
  assert all(tk.decode(t).startswith('lift the ') for t in np.asarray(g.setter_text))
  assert (np.asarray(g.extra['timeout']) == probes.probe_steps('lift')).all()


def test_answer_tokens_are_judged_correct(samples):
  st, g = samples[1]
  keys = jax.random.split(jax.random.key(3), N)
  toks = jax.vmap(answers.answer_tokens)(g, keys)
  n = 0
  for i in range(N):
    if g.answer[i] < 0:
      assert not np.asarray(toks[i]).any()
      continue
    assert bool(judge.answer_correct(toks[i], g.extra['accept'][i])), tk.decode(toks[i])
    n += 1
  assert n > 10


def _golden_games(games):
  """name -> array of every leaf of each game (a pytree of batched Game fields)."""
  return {
      f'{i}{jax.tree_util.keystr(path)}': np.asarray(x) for i, g in enumerate(games)
      for path, x in jax.tree_util.tree_flatten_with_path(g)[0]
  }


def test_instructions_match_the_recorded_ones(samples):
  """Fixed keys give the recorded instructions (normal play, drum/clear/clarify on, a drum probe):
  a refactor of `sample_instruction` must not change an episode (tests/data/setter_games.npz;
  MIA_RECORD_GOLDEN=1 rewrites it)."""
  import os
  games = [g for _, g in samples]
  cfg = config.tiny_config()
  cfg.enable_drum, cfg.enable_clear, cfg.clarify_prob = True, True, 0.5
  st = fake_state.fake_state(4, n_rooms=2, n_furn=6, n_obj=10)
  keys = jax.random.split(jax.random.key(7), 32)
  games.append(jax.device_get(jax.jit(jax.vmap(lambda k: game_lib.init_game(k, st, cfg)))(keys)))
  pcfg = probes.probe_config('drum_lift', config.tiny_config())
  games.append(jax.device_get(jax.jit(jax.vmap(lambda k: game_lib.init_game(k, st, pcfg)))(keys)))
  got = _golden_games(games)
  path = os.path.join(os.path.dirname(__file__), 'data', 'setter_games.npz')
  if os.environ.get('MIA_RECORD_GOLDEN'):
    np.savez_compressed(path, **got)
  want = np.load(path)
  assert sorted(want.files) == sorted(got)
  for k, v in got.items():
    np.testing.assert_array_equal(v, want[k], err_msg=k)
