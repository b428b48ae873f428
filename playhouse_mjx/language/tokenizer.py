"""The shared subword tokenizer (SentencePiece BPE, 4000 pieces, pad id 0), shipped in the package.

`encode(text, length)` / `decode(ids)` work on the contract's padded int32 arrays. Inside `jit`
SentencePiece cannot run, so the setter assembles utterances from pieces pre-tokenised here
(`word_ids`); that works because pieces never cross a space (`split_by_whitespace`), so a
sentence's ids are the concatenation of its words' ids (tested). Ids of the reserved
`<extra_i>` control pieces (see train_tokenizer) are never produced by `encode`. "?" and "," are user-defined pieces that
glue to the previous word without a space. Retrain with `python -m playhouse_mjx.language.train_tokenizer`.
"""
from __future__ import annotations

import functools
import os

import numpy as np
import sentencepiece as spm

from playhouse_mjx import specs

MODEL_PATH = os.path.join(os.path.dirname(__file__), 'playhouse_tokenizer.model')
PAD_ID, UNK_ID, BOS_ID, EOS_ID = 0, 1, 2, 3
PUNCT = ('?', ',', ':')


@functools.lru_cache(maxsize=None)
def processor() -> spm.SentencePieceProcessor:
  if not os.path.exists(MODEL_PATH):
    raise FileNotFoundError(f'tokenizer model missing at {MODEL_PATH}; build it with '
                            '`python -m playhouse_mjx.language.train_tokenizer`')
  sp = spm.SentencePieceProcessor(model_file=MODEL_PATH)
  if sp.get_piece_size() != specs.VOCAB_SIZE or sp.pad_id() != PAD_ID:
    raise ValueError(f'tokenizer at {MODEL_PATH} has {sp.get_piece_size()} pieces, pad id '
                     f'{sp.pad_id()}; the contract needs {specs.VOCAB_SIZE} pieces and pad id 0')
  return sp


def join_words(words) -> str:
  """Words -> text: spaces between words, punctuation glued to the previous word."""
  out = ''
  for w in words:
    if not w:
      continue
    out = out + w if (w in PUNCT or not out) else out + ' ' + w
  return out


def encode_list(text: str) -> list[int]:
  return processor().encode(text.lower())


def encode(text: str, length: int = specs.SETTER_TEXT_LEN) -> np.ndarray:
  """Text -> int32[length] ids (lower-cased, truncated, padded with 0)."""
  ids = encode_list(text)[:length]
  out = np.zeros((length,), np.int32)
  out[:len(ids)] = ids
  return out


def decode(ids) -> str:
  """Ids (any int array; 0 = pad, ignored) -> text."""
  ids = [int(i) for i in np.asarray(ids).reshape(-1) if int(i) != PAD_ID]
  return processor().decode(ids)


def word_ids(word: str) -> list[int]:
  """Ids of one word or multi-word phrase as it appears after a space (or glued punctuation)."""
  if not word:
    return []
  if word in PUNCT:
    return [processor().piece_to_id(word)]
  return encode_list(word)


def is_word_start_table() -> np.ndarray:
  """bool[VOCAB]: the piece starts a new word (leading '▁', punctuation, pad or specials)."""
  sp = processor()
  out = np.zeros((specs.VOCAB_SIZE,), bool)
  for i in range(specs.VOCAB_SIZE):
    p = sp.id_to_piece(i)
    out[i] = p.startswith('\u2581') or p in PUNCT or i < 4
  return out
