"""Train the shipped SentencePiece model: `python -m playhouse_mjx.language.train_tokenizer`.

BPE (whole words become single pieces, unlike unigram on so small a vocabulary), exactly `specs.VOCAB_SIZE` pieces, pad=0 unk=1 bos=2 eos=3, "?" "," ":" user-defined,
digits split, trained on `corpus.corpus(n)` plus every name/answer word (so each has a piece path).
"""
from __future__ import annotations

import argparse
import io
import os
import re

import sentencepiece as spm

from playhouse_mjx import specs
from playhouse_mjx.language import corpus
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import tokenizer

MODEL_TYPE = 'bpe'


def sentences(n: int, seed: int) -> list[str]:
  words = (list(names.OBJECT_NAMES) + list(names.COLOUR_NAMES) + list(names.FURNITURE_NAMES) +
           list(names.ROOM_WORDS) + list(names.NUMBER_WORDS) + [str(i) for i in range(100)])
  for a in range(len(prompts.ANSWERS)):
    words += list(prompts.answer_words(a))
  return corpus.corpus(n, seed) + words * 20


def _train(lines, reserved, model):
  spm.SentencePieceTrainer.train(sentence_iterator=iter(lines),
                                 model_writer=model,
                                 vocab_size=specs.VOCAB_SIZE,
                                 model_type=MODEL_TYPE,
                                 character_coverage=1.0,
                                 pad_id=tokenizer.PAD_ID,
                                 unk_id=tokenizer.UNK_ID,
                                 bos_id=tokenizer.BOS_ID,
                                 eos_id=tokenizer.EOS_ID,
                                 user_defined_symbols=list(tokenizer.PUNCT),
                                 control_symbols=[f'<extra_{i}>' for i in range(reserved)],
                                 split_by_whitespace=True,
                                 split_digits=True,
                                 hard_vocab_limit=True,
                                 max_sentencepiece_length=16,
                                 num_threads=2,
                                 input_sentence_size=0,
                                 seed_sentencepiece_size=1_000_000,
                                 shrinking_factor=0.75,
                                 minloglevel=2)


def train(out: str = tokenizer.MODEL_PATH, n: int = 200_000, seed: int = 0) -> str:
  """Train and write the model; returns its path.

  Our generators use a few hundred words, which support far fewer than 4000 learned pieces (about 1,500), so
  the vocabulary is filled up with reserved control pieces `<extra_i>` (never produced by
  `encode`, like BERT's "[unused]" ids): the learned pieces are as many as the corpus supports.
  """
  lines = [s.lower() for s in sentences(n, seed)]
  reserved = 0
  for _ in range(4):
    model = io.BytesIO()
    try:
      _train(lines, reserved, model)
      break
    except RuntimeError as e:  # "Vocabulary size too high (4000). Please set it to a value <= N."
      m = re.search(r'<= (\d+)', str(e))
      if not m:
        raise
      reserved += specs.VOCAB_SIZE - int(m.group(1))
  else:
    raise RuntimeError('could not fit the tokenizer vocabulary')
  with open(out, 'wb') as f:
    f.write(model.getvalue())
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument('--out', default=tokenizer.MODEL_PATH)
  p.add_argument('--sentences', type=int, default=200_000)
  p.add_argument('--seed', type=int, default=0)
  a = p.parse_args(argv)
  path = train(a.out, a.sentences, a.seed)
  sp = spm.SentencePieceProcessor(model_file=path)
  print(f'wrote {path}: {sp.get_piece_size()} pieces, pad={sp.pad_id()} unk={sp.unk_id()}, '
        f'{os.path.getsize(path)} bytes')


if __name__ == '__main__':
  main()
