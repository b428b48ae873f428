"""Correct, paraphrased answer utterances for the expert: `answer_tokens(game, key) -> i32[25]`.

Picks one of `prompts.ANSWER_TEMPLATES` for the kind of `game.answer` and fills in the answer's
canonical word (colour, number word, object, furniture kind or room); all zeros when
`game.answer < 0` (no question active). `clarify_tokens(category, key)` is the expert's clarifying
question for an ambiguous instruction ("which ball?", prompts.ANSWER_TEMPLATES['clarify']).
jit/vmap-able.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx import types
from playhouse_mjx.language import lexicon as lx
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts


def _group(a: int) -> str:
  kind, v = prompts.ANSWERS[a]
  if kind == 'yesno':
    return 'yes' if v == 1 else 'no'
  if kind == 'place':
    return 'furniture' if v < len(names.FURNITURE_NAMES) else 'room'
  return kind


def _word(a: int) -> str:
  kind, v = prompts.ANSWERS[a]
  if kind == 'place' and v >= len(names.FURNITURE_NAMES):
    return names.ROOM_WORDS[v - len(names.FURNITURE_NAMES)]
  return prompts.answer_words(a)[0] if kind != 'yesno' else ''


_N = len(prompts.ANSWERS)
TPL_FIRST = np.array([lx.ANSWER_TPL_FIRST[_group(a)] for a in range(_N)], np.int32)
TPL_COUNT = np.array([lx.ANSWER_TPL_COUNT[_group(a)] for a in range(_N)], np.int32)
WORD = lx.table([_word(a) for a in range(_N)])
WORD_ART = lx.table([
    (prompts.article(_word(a)) + ' ' + _word(a)) if _word(a) else '' for a in range(_N)
])


def answer_tokens_for(answer: jax.Array, key: jax.Array) -> jax.Array:
  """Paraphrased utterance (i32[25]) saying answer id `answer` (zeros if answer < 0)."""
  a = jnp.maximum(answer, 0)
  tpl = jnp.asarray(TPL_FIRST)[a] + jax.random.randint(key,
                                                       (), 0, 1 << 20) % jnp.asarray(TPL_COUNT)[a]
  ids, _ = lx.assemble(tpl, {
      'a': lx.row(WORD, a),
      'a_art': lx.row(WORD_ART, a)
  }, specs.SOLVER_TEXT_LEN)
  return jnp.where(answer >= 0, ids, 0)


def answer_tokens(game: types.Game, key: jax.Array) -> jax.Array:
  """A correct, paraphrased answer to the active question of `game` (i32[25]; zeros if none)."""
  return answer_tokens_for(jnp.where(game.prompt >= 0, game.answer, -1), key)


def clarify_tokens(category: jax.Array, key: jax.Array) -> jax.Array:
  """A clarifying question (i32[25]) about object category `category`: "which ball?" and the like."""
  tpl = (lx.ANSWER_TPL_FIRST['clarify'] +
         jax.random.randint(key, (), 0, 1 << 20) % lx.ANSWER_TPL_COUNT['clarify'])
  ids, _ = lx.assemble(tpl, {'a': lx.row(lx.OBJ, jnp.maximum(category, 0))}, specs.SOLVER_TEXT_LEN)
  return ids
