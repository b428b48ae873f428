"""Bridges to the language module (tokenizer, prompt names, drum id), with fallbacks.

The dataset code must keep working while `playhouse_mjx.language` is still being written and with
the fake env, so each lookup falls back to something readable (token ids as text, the prompt id).
"""
from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=None)
def _tokenizer_decode():
  try:
    from playhouse_mjx.language import tokenizer
    tokenizer.processor()
    return tokenizer.decode
  except Exception:  # no model yet / module missing: fall back to ids
    return None


def decode(ids: np.ndarray) -> str:
  """Padded token ids -> text (the package tokenizer when available, else space-joined ids)."""
  ids = np.asarray(ids).astype(np.int64)
  ids = ids[ids != 0]
  fn = _tokenizer_decode()
  if fn is not None:
    try:
      return str(fn(ids))
    except Exception:
      pass
  return ' '.join(str(i) for i in ids.tolist())


@functools.lru_cache(maxsize=None)
def _prompts() -> tuple:
  try:
    from playhouse_mjx.language import prompts
    return tuple(prompts.PROMPTS)
  except Exception:
    return ()


def prompt_name(pid: int) -> str:
  names = _prompts()
  return names[pid] if 0 <= pid < len(names) else str(pid)


@functools.lru_cache(maxsize=None)
def drum_category() -> int:
  try:
    from playhouse_mjx.language import names
    return int(names.DRUM)
  except Exception:
    return -1


def num_words(s: str) -> int:
  return len(s.split())
