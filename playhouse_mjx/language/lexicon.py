"""Pre-tokenised words and templates, and fixed-shape utterance assembly for use inside jit.

Built once at import from `tokenizer` (SentencePiece runs here, never under jit):
  * name tables `OBJ`, `OBJ_PL`, `COL`, `FURN`, `ROOM`, `NUM`: ids [N, L] + lengths [N];
  * `SEG`: the literal word runs of every template ([NLIT, L] + lengths);
  * `TPL`: every template as `N_SEG` segment codes (literal id, `slot_code(name)`, or -1);
  * `concat(pieces, out_len)` / `assemble(tpl, fillers)`: jnp concatenation of padded pieces.
Because pieces never cross spaces, assembled ids equal `tokenizer.encode` of the joined text.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import tokenizer

L = 16  # max ids per piece (word run or filler)
N_SEG = 12  # max segments per template, incl. prefix and suffix
SLOTS = ('pre', 'suf', 'o', 'o2', 'f', 'r', 'x', 'xs', 'col', 'n', 'cat', 'fk', 'a', 'a_art')


def table(phrases):
  ids = np.zeros((len(phrases), L), np.int32)
  lens = np.zeros((len(phrases),), np.int32)
  for i, p in enumerate(phrases):
    t = [j for w in p.split(' ') for j in tokenizer.word_ids(w)] if p else []
    if len(t) > L:
      raise ValueError(f'phrase {p!r} has {len(t)} tokens > {L}; shorten it')
    ids[i, :len(t)] = t
    lens[i] = len(t)
  return ids, lens


OBJ = table(names.OBJECT_NAMES)
OBJ_PL = table([prompts.plural(w) for w in names.OBJECT_NAMES])
OBJ_ART = table([prompts.article(w) for w in names.OBJECT_NAMES])
COL = table(names.COLOUR_NAMES)
COL_ART = table([prompts.article(w) for w in names.COLOUR_NAMES])
FURN = table(names.FURNITURE_NAMES)
ROOM = table(names.ROOM_WORDS)
NUM = table(names.NUMBER_WORDS)
WORDS = ('the', 'in', 'on', 'in the', 'on the', 'a', 'an')
WORD = {w: i for i, w in enumerate(WORDS)}
WORD_T = table(WORDS)
INSTR_PRE = table(prompts.INSTR_PREFIX)
INSTR_SUF = table(prompts.INSTR_SUFFIX)
Q_PRE = table(prompts.QUESTION_PREFIX)
CLARIFY_PRE = table(prompts.CLARIFY_PREFIX)
EMPTY = (np.zeros((L,), np.int32), np.zeros((), np.int32))


def row(table, i):
  """(ids[L], len) of row i of a name table (i may be traced)."""
  return jnp.asarray(table[0])[i], jnp.asarray(table[1])[i]


def word(w: str):
  return row(WORD_T, WORD[w])


def _compile(template: str, wrap: str, lit: dict) -> list[int]:
  """Template -> segment codes: literal runs interned in `lit`, slots as codes >= 10_000."""
  words = template.split(' ')
  segs, run = [], []
  parts = ['{pre}'] + words + (['{suf}'] if wrap == 'instr' else [])
  for w in parts:
    if w.startswith('{') and w.endswith('}') and w[1:-1] in SLOTS:
      if run:
        segs.append(lit.setdefault(' '.join(run), len(lit)))
        run = []
      segs.append(10_000 + SLOTS.index(w[1:-1]))
    else:
      run.append(w)
  if run:
    segs.append(lit.setdefault(' '.join(run), len(lit)))
  if len(segs) > N_SEG:
    raise ValueError(f'template {template!r} has {len(segs)} segments > N_SEG={N_SEG}')
  return segs + [-1] * (N_SEG - len(segs))


def _build_templates():
  lit = {}
  codes, variant_of, texts = [], [], []
  for v, (prompt, templates) in prompts.VARIANTS.items():
    wrap = 'question' if prompt in prompts.QUESTIONS else 'instr'
    for t in templates:
      codes.append(_compile(t, wrap, lit))
      variant_of.append(prompts.VARIANT_ID[v])
      texts.append(t)
  answer_first = {}
  for kind, templates in prompts.ANSWER_TEMPLATES.items():
    answer_first[kind] = len(codes)
    for t in templates:
      codes.append(_compile(t, 'answer', lit)[1:] + [-1])  # answers: no prefix slot
      variant_of.append(-1)
      texts.append(t)
  lits = sorted(lit, key=lit.get)
  return np.asarray(codes, np.int32), np.asarray(variant_of, np.int32), texts, lits, answer_first


_codes, TPL_VARIANT, TPL_TEXT, LIT_TEXT, ANSWER_TPL_FIRST = _build_templates()
SEG = table(LIT_TEXT)
N_LIT = len(LIT_TEXT)
# Slot codes map to rows N_LIT + slot in the per-utterance piece table.
TPL = np.where(_codes >= 10_000, _codes - 10_000 + N_LIT, _codes).astype(np.int32)
VARIANT_TPL_FIRST = np.array(
    [int(np.argmax(TPL_VARIANT == v)) for v in range(len(prompts.VARIANTS))])
VARIANT_TPL_COUNT = np.array([int((TPL_VARIANT == v).sum()) for v in range(len(prompts.VARIANTS))])
ANSWER_TPL_COUNT = {k: len(t) for k, t in prompts.ANSWER_TEMPLATES.items()}


def slot_code(name: str) -> int:
  return N_LIT + SLOTS.index(name)


def concat(pieces, out_len: int) -> tuple[jax.Array, jax.Array]:
  """Concatenate padded pieces [(ids[L_i], len_i), ...] into (ids[out_len], len); truncates.

  One gather: output position j takes piece p(j) = #pieces ending at or before j, at offset
  j - start(p(j)).
  """
  width = max(ids.shape[0] for ids, _ in pieces)
  stacked = jnp.stack([jnp.pad(ids, (0, width - ids.shape[0])) for ids, _ in pieces])
  lens = jnp.stack([jnp.asarray(n, jnp.int32) for _, n in pieces])
  ends = jnp.cumsum(lens)
  starts = ends - lens
  j = jnp.arange(out_len)
  p = jnp.minimum((j[:, None] >= ends[None, :]).sum(-1), len(pieces) - 1)
  local = jnp.clip(j - starts[p], 0, width - 1)
  out = jnp.where(j < ends[-1], stacked[p, local], 0)
  return out.astype(jnp.int32), jnp.minimum(ends[-1], out_len)


def assemble(tpl: jax.Array, fillers: dict, out_len: int = specs.SETTER_TEXT_LEN):
  """Template id + {slot: (ids[L'], len)} -> (ids[out_len], len). Missing slots are empty."""
  fill_ids = [jnp.zeros((L,), jnp.int32)] * len(SLOTS)
  fill_len = [jnp.zeros((), jnp.int32)] * len(SLOTS)
  for k, (ids, n) in fillers.items():
    ids = ids[:L] if ids.shape[0] >= L else jnp.pad(ids, (0, L - ids.shape[0]))
    fill_ids[SLOTS.index(k)] = ids
    fill_len[SLOTS.index(k)] = jnp.minimum(n, L)
  table = jnp.concatenate([SEG[0], jnp.stack(fill_ids)], 0)
  lens = jnp.concatenate([SEG[1], jnp.stack(fill_len)], 0)
  codes = jnp.asarray(TPL)[tpl]
  pieces = [(table[jnp.maximum(c, 0)], jnp.where(c >= 0, lens[jnp.maximum(c, 0)], 0))
            for c in [codes[i] for i in range(N_SEG)]]
  return concat(pieces, out_len)


def render_text(tpl: int, fillers: dict) -> str:
  """Pure-Python twin of `assemble` on strings (tests compare encode(render_text) to assemble)."""
  t = TPL_TEXT[tpl]
  variant = int(TPL_VARIANT[tpl])
  if variant >= 0:
    prompt = prompts.VARIANTS[prompts.VARIANT_NAMES[variant]][0]
    t = '{pre} ' + t + ('' if prompt in prompts.QUESTIONS else ' {suf}')
  words = [
      fillers.get(w[1:-1], '') if w.startswith('{') and w[1:-1] in SLOTS else w
      for w in t.split(' ')
  ]
  return tokenizer.join_words(' '.join(words).split(' '))
