"""Typed text -> contract token ids, never failing: unknown words and overlong text get a notice.

SentencePiece splits any word it does not know into smaller pieces (down to single letters), so
unknown words are tokenised as well as the vocabulary allows; characters outside it become the
unknown id and are reported. Text longer than the field is cut at a piece boundary and the page
is told what was kept.
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np

MAX_CHARS = 400  # characters kept from one message before tokenising (a paste of a book is cut)


@dataclasses.dataclass(frozen=True)
class Encoded:
  ids: np.ndarray  # int32[length], 0 = pad
  kept: str  # the text the ids decode to (what the other side will read)
  notice: str  # '' when nothing was cut or unknown


def _clean(text: str) -> str:
  text = ''.join(ch if ch.isprintable() else ' ' for ch in str(text))
  return re.sub(r'\s+', ' ', text).strip()


def encode(text: str, length: int) -> Encoded:
  """Tokenise `text` into int32[length] ids (lower-cased), cutting and reporting what is lost."""
  from playhouse_mjx.language import tokenizer  # pylint: disable=g-import-not-at-top
  notices = []
  text = _clean(text)
  if len(text) > MAX_CHARS:
    text = text[:MAX_CHARS]
    notices.append(f'message cut to its first {MAX_CHARS} characters')
  ids = tokenizer.encode_list(text)
  unk = sum(1 for i in ids if i == tokenizer.UNK_ID)
  if len(ids) > length:
    notices.append(f'message has {len(ids)} tokens; only the first {length} were kept')
    ids = ids[:length]
  out = np.zeros((length,), np.int32)
  out[:len(ids)] = ids
  kept = tokenizer.decode(out) if ids else ''
  if unk:
    notices.append(f'{unk} character(s) are not in the vocabulary and were replaced')
  if kept and len(ids) < len(tokenizer.encode_list(text)):
    notices.append(f'kept: "{kept}"')
  return Encoded(out, kept, '; '.join(notices))
