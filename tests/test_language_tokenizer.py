"""Tokenizer contract (4000 pieces, pad 0), round trips, and jit assembly == encode."""
import random

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.language import corpus
from playhouse_mjx.language import lexicon as lx
from playhouse_mjx.language import tokenizer as tk


def test_vocab_and_specials():
  sp = tk.processor()
  assert sp.get_piece_size() == specs.VOCAB_SIZE == 4000
  assert sp.pad_id() == 0 and sp.unk_id() == 1 and sp.bos_id() == 2 and sp.eos_id() == 3
  learned = sum(1 for i in range(4000) if not (sp.is_control(i) or sp.is_unknown(i)))
  assert learned > 1000  # whole-word pieces for every generator word, plus sub-pieces


def test_encode_pads_truncates_and_round_trips():
  ids = tk.encode('put the red duck on the table', 32)
  assert ids.dtype == np.int32 and ids.shape == (32,)
  n = int((ids != 0).sum())
  assert 0 < n < 32 and (ids[n:] == 0).all()
  assert tk.decode(ids) == 'put the red duck on the table'
  short = tk.encode('put the red duck on the table', 3)
  assert (short == ids[:3]).all()
  for s in corpus.corpus(300, seed=5):
    t = tk.encode(s, 64)
    assert tk.decode(t) == s.lower(), s


def test_generator_words_are_single_pieces_or_known():
  sp = tk.processor()
  for w in ('duck', 'table', 'kitchen', 'red', 'how', 'many', 'put'):
    assert len(tk.word_ids(w)) == 1, (w, [sp.id_to_piece(i) for i in tk.word_ids(w)])
  assert all(i != tk.UNK_ID for s in corpus.corpus(200, 3) for i in tk.encode_list(s))
  from playhouse_mjx.language import names
  words = names.OBJECT_NAMES + names.COLOUR_NAMES + names.FURNITURE_NAMES + names.ROOM_WORDS
  multi = [w for w in words if any(len(tk.word_ids(x)) > 1 for x in w.split())]
  assert not multi, f'catalogue words {multi} are not single pieces: retrain the tokenizer'


def test_assemble_equals_encode_for_many_templates():
  rng = random.Random(0)
  assemble = jax.jit(lx.assemble)
  phrases = [
      'the red duck', 'the teddy in the kitchen', 'the blue table', 'an apple', 'red balls',
      'living room', 'hey,', 'please', 'the grey clock on the bookshelf', ''
  ]
  for _ in range(60):
    tpl = rng.randrange(lx.TPL.shape[0])
    fill = {s: rng.choice(phrases) for s in lx.SLOTS}
    ids_fill = {
        s: (jnp.asarray(tk.encode(v, lx.L)), jnp.int32(len(tk.encode_list(v))))
        for s, v in fill.items()
    }
    got, n = assemble(jnp.int32(tpl), ids_fill)
    text = lx.render_text(tpl, fill)
    want = tk.encode(text, specs.SETTER_TEXT_LEN)
    assert (np.asarray(got) == want).all(), (text, tk.decode(got))
    assert int(n) == min(len(tk.encode_list(text)), specs.SETTER_TEXT_LEN)


def test_concat_truncates_without_overflow():
  a = (jnp.arange(1, 17, dtype=jnp.int32), jnp.int32(16))
  out, n = lx.concat([a, a, a], 20)
  assert int(n) == 20
  assert (np.asarray(out[:16]) == np.arange(1, 17)).all() and (np.asarray(out[16:]) == [1, 2, 3, 4
                                                                                       ]).all()
