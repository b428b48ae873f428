"""Clarifying questions: the setter names an object ambiguously on purpose (cfg.clarify_prob), the
solver asks "which ...?", the setter answers with the unique expression; the expert does all that."""
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import config
from playhouse_mjx import probes
from playhouse_mjx import specs
from playhouse_mjx.expert import gate
import fake_state
from playhouse_mjx.language import game as game_lib
from playhouse_mjx.language import judge
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import tokenizer as tk
from test_language_setter import _descriptions  # the setter's possible unique references

N = 48


def _cfg(p=1.0, prompts_=('lift',)):
  cfg = config.tiny_config()
  cfg.clarify_prob = p
  if prompts_:
    cfg.prompts = prompts_
  return cfg


def _twins_state(seed=0):
  """A fake house where objects 0 and 1 share a category but not a colour."""
  st = fake_state.fake_state(seed, n_rooms=2, n_furn=6, n_obj=10)
  ob = st.objects
  cat = np.asarray(ob.category).copy()
  col = np.asarray(ob.colour).copy()
  cat[1] = cat[0]
  col[1] = (col[0] + 1) % len(names.COLOUR_NAMES)
  return st.replace(objects=ob.replace(category=jnp.asarray(cat), colour=jnp.asarray(col)))


def _init(cfg, st, n=N, seed=0, probe_id=None):
  f = jax.jit(jax.vmap(lambda k: game_lib.init_game(k, st, cfg, probe_id)))
  return jax.device_get(f(jax.random.split(jax.random.key(seed), n)))


@pytest.fixture(scope='module')
def twins():
  st = _twins_state()
  return st, _init(_cfg(), st)


def test_setter_names_bare_category_and_keeps_the_unique_reply(twins):
  st, g = twins
  ob = st.objects
  cat, mask = np.asarray(ob.category), np.asarray(ob.mask)
  n_amb = 0
  for i in range(N):
    assert g.prompt[i] == prompts.PROMPT_ID['lift']
    o = int(g.args[i, 0])
    shared = (mask & (cat == cat[o])).sum() >= 2
    amb = bool(g.extra['ambiguous'][i])
    assert amb == shared, (i, o, tk.decode(g.setter_text[i]))  # clarify_prob = 1
    clar = tk.decode(g.extra['clarify'][i])
    if not amb:
      assert not np.asarray(g.extra['clarify'][i]).any()
      continue
    n_amb += 1
    word = names.OBJECT_NAMES[cat[o]]
    text = tk.decode(g.setter_text[i])
    # The instruction names the bare category, nothing else about the object.
    assert re.search(r'\bthe ' + re.escape(word) + r'\b', text), text
    assert not any(d in text for d in _descriptions(st, o)[1:]), text
    # The reply is a unique referring expression of the intended object, beyond the category.
    cands = [d for d in _descriptions(st, o)[1:] if clar.endswith(d)]
    assert cands, (clar, _descriptions(st, o))
    d = max(cands, key=len)
    holders = [j for j in range(len(mask)) if mask[j] and d in _descriptions(st, j)]
    assert holders == [o], (clar, holders)
    assert (tk.encode(clar, specs.SETTER_TEXT_LEN) == g.extra['clarify'][i]).all()
  assert n_amb >= 4, n_amb


def test_clarify_prob_zero_and_questions_are_never_ambiguous():
  st = _twins_state()
  g0 = _init(_cfg(0.0), st)
  assert not np.asarray(g0.extra['ambiguous']).any()
  gq = _init(_cfg(1.0, ('color', 'count', 'where', 'exist', 'what_on')), st)
  assert not np.asarray(gq.extra['ambiguous']).any()


def test_probe_mode_is_never_ambiguous():
  st = _twins_state()
  cfg = probes.probe_config('lift', config.tiny_config())
  assert cfg.clarify_prob == 0.0
  cfg.clarify_prob = 1.0  # the setter forces 0 in probe mode whatever the config says
  g = _init(cfg, st)
  assert (np.asarray(g.prompt) == prompts.PROMPT_ID['lift']).all()
  assert not np.asarray(g.extra['ambiguous']).any()
  g2 = _init(_cfg(1.0, None), st, probe_id=probes.PROBE_NAMES.index('lift'))
  assert not np.asarray(g2.extra['ambiguous']).any()


def _say(text):
  if text is None:
    return {'text': jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32), 'text_noop': jnp.int32(1)}
  return {'text': jnp.asarray(tk.encode(text, specs.SOLVER_TEXT_LEN)), 'text_noop': jnp.int32(0)}


def test_asks_which_is_a_whole_word_match():
  assert bool(judge.asks_which(_say('which ball ?')['text']))
  assert bool(judge.asks_which(_say('sorry, which one do you mean ?')['text']))
  assert not bool(judge.asks_which(_say('the red ball')['text']))
  assert not bool(judge.asks_which(jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32)))


def test_game_answers_which_question_only(twins):
  st, g = twins
  cfg = _cfg()
  i = int(np.argmax(np.asarray(g.extra['ambiguous'])))
  gi = jax.tree.map(lambda x: jnp.asarray(x[i]), g)
  step = jax.jit(lambda gm, a: game_lib.step_game(gm, st, a, jax.random.key(1), cfg))
  for utter in (None, 'ok, i will do it'):  # silence, or speech that is no question: no reply
    g2, r = step(gi, _say(utter))
    assert bool(g2.extra['ambiguous']) and (np.asarray(g2.setter_text) == np.asarray(
        gi.setter_text)).all()
    assert int(g2.prompt) == int(gi.prompt) and float(r) == 0.0
  g2, r = step(gi, _say('which ball ?'))
  assert not bool(g2.extra['ambiguous'])
  assert (np.asarray(g2.setter_text) == np.asarray(gi.extra['clarify'])).all()
  assert int(g2.prompt) == int(gi.prompt), 'a clarifying question must not end the instruction'
  assert (np.asarray(g2.args) == np.asarray(gi.args)).all()
  holds, failed = judge.condition(gi, st, _say('which ball ?'))
  assert not bool(failed)
  # Once answered, another question changes nothing.
  g3, _ = step(g2, _say('which one ?'))
  assert (np.asarray(g3.setter_text) == np.asarray(g2.setter_text)).all()


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_expert_asks_gets_the_reply_and_lifts():
  cfg = _cfg(1.0, None)
  cfg.max_objects = 8
  cfg.num_objects = 8
  runner = gate.Runner(cfg)
  keys = gate.game_keys(0, 'lift', np.arange(24))
  masks = np.broadcast_to(gate.prompt_variants('lift'), (24, len(prompts.VARIANT_NAMES)))
  carry, ok = runner.start(keys, jnp.asarray(masks))
  amb = np.asarray(carry[0].game.extra['ambiguous']) & np.asarray(ok)
  idx = np.nonzero(amb)[0][:4]
  assert len(idx) >= 3, amb
  carry = jax.tree.map(lambda x: x[idx], carry)
  st0 = carry[0]

  def one(c):

    def body(c, _):
      st, es, key = c
      key, k = jax.random.split(key)
      a, es = runner.ex.act(es, st, k)
      nxt = runner.env.step(st, a)
      return (nxt, es, key), (a['text_noop'], a['text'], a['move_noop'],
                              nxt.game.extra['ambiguous'], nxt.game.setter_text, nxt.game.n_success)

    st, es, key, _ = c
    return jax.lax.scan(body, (st, es, key), None, length=cfg.instr_timeout)[1]

  noop, said, move_noop, amb_t, setter_t, n_succ = jax.device_get(jax.jit(jax.vmap(one))(carry))
  for b in range(len(idx)):
    spoke = np.nonzero(noop[b] == 0)[0]
    assert len(spoke), 'the expert never asked'
    t_ask = spoke[0]
    assert 'which' in tk.decode(said[b, t_ask]).split(), tk.decode(said[b, t_ask])
    assert amb_t[
        b, :t_ask].all() and not amb_t[b, t_ask:].any(), 'the reply comes on the question step'
    assert move_noop[b, :t_ask + 1].all(), 'the expert waits for the reply before acting'
    assert (setter_t[b, t_ask] == np.asarray(st0.game.extra['clarify'][b])).all()
    assert tk.decode(setter_t[b, t_ask]) != tk.decode(st0.game.setter_text[b])
    assert n_succ[b, -1] >= 1, f'game {b}: the lift was not judged a success'
    assert n_succ[b, t_ask] == 0
