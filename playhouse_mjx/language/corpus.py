"""Text generator over every setter template and solver answer (the tokenizer's training corpus).

Pure Python and random: fills templates with random names in the same grammar the jitted setter
uses (referring expressions "the [colour] thing [in the room | on the furniture]").
"""
from __future__ import annotations

import random

from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import tokenizer


def _np(rng, words, allow_colour=True, allow_place=True):
  out = ['the']
  if allow_colour and rng.random() < 0.5:
    out.append(rng.choice(names.COLOUR_NAMES))
  out.append(rng.choice(words))
  if allow_place and rng.random() < 0.3:
    if rng.random() < 0.5:
      out += ['in', 'the', rng.choice(names.ROOM_WORDS)]
    else:
      out += [rng.choice(('on', 'in')), 'the', rng.choice(names.FURNITURE_NAMES)]
  return ' '.join(out)


def fill(template: str, rng: random.Random) -> str:
  """One random instance of a template (slots as documented in prompts.py)."""
  cat = rng.choice(names.OBJECT_NAMES)
  col = rng.choice(names.COLOUR_NAMES)
  thing = (col + ' ' + cat) if rng.random() < 0.5 else cat
  slots = {
      'o':
          _np(rng, names.OBJECT_NAMES),
      'o2':
          _np(rng, names.OBJECT_NAMES),
      'f':
          _np(rng, names.FURNITURE_NAMES, allow_place=False),
      'r':
          rng.choice(names.ROOM_WORDS),
      'x':
          prompts.article(thing) + ' ' + thing,
      'xs':
          ' '.join(thing.split()[:-1] +
                   [prompts.plural(cat)]) if ' ' in thing and thing.split()[0] == col else
          prompts.plural(cat) if thing == cat else col + ' ' + prompts.plural(cat),
      'col':
          col,
      'n':
          rng.choice(names.NUMBER_WORDS),
      'cat':
          cat,
      'fk':
          rng.choice(names.FURNITURE_NAMES),
  }
  return template.format(**slots)


def setter_sentence(rng: random.Random) -> str:
  variant = rng.choice(prompts.VARIANT_NAMES)
  prompt, templates = prompts.VARIANTS[variant]
  body = fill(rng.choice(templates), rng)
  if prompt in prompts.QUESTIONS:
    return tokenizer.join_words([rng.choice(prompts.QUESTION_PREFIX), body])
  return tokenizer.join_words(
      [rng.choice(prompts.INSTR_PREFIX), body,
       rng.choice(prompts.INSTR_SUFFIX)])


def answer_sentence(rng: random.Random) -> str:
  kind = rng.choice(tuple(prompts.ANSWER_TEMPLATES))
  t = rng.choice(prompts.ANSWER_TEMPLATES[kind])
  word = {
      'colour': lambda: rng.choice(names.COLOUR_NAMES + sum(names.COLOUR_SYNONYMS.values(), ())),
      'number': lambda: rng.choice(names.NUMBER_WORDS + tuple(str(i) for i in range(21))),
      'object': lambda: rng.choice(names.OBJECT_NAMES),
      'clarify': lambda: rng.choice(names.OBJECT_NAMES),
      'furniture': lambda: rng.choice(names.FURNITURE_NAMES),
      'room': lambda: rng.choice(names.ROOM_WORDS)
  }.get(kind, lambda: '')()
  return t.format(a=word, a_art=prompts.article(word) + ' ' + word if word else '')


def corpus(n: int, seed: int = 0) -> list[str]:
  """n sentences: half setter utterances, a quarter answers, a quarter chat."""
  rng = random.Random(seed)
  gen = (setter_sentence, setter_sentence, answer_sentence, chat_sentence)
  return [_glue(gen[i % 4](rng)) for i in range(n)]


def _glue(text: str) -> str:
  """Templates write punctuation as separate words; utterances glue it to the previous word."""
  return tokenizer.join_words(text.split(' '))


# Free conversation around the games (feedback, clarifications, small talk): more words for the
# shared vocabulary, and what a solver agent may say besides answers.
CHAT = (
    'well done',
    'great job',
    'thank you',
    'thanks',
    'perfect',
    'nice',
    'good',
    'that is right',
    'no, the other one',
    'not that one',
    'try again',
    'almost there',
    'a bit higher',
    'a bit lower',
    'to the left',
    'to the right',
    'closer',
    'further away',
    'turn around',
    'look up',
    'look down',
    'which one do you mean ?',
    'do you mean the {col} one ?',
    'the {col} one or the {col2} one ?',
    'which {cat} ?',
    'where should i put it ?',
    'ok, i will do it',
    'sure',
    'done',
    'i did it',
    'i cannot find it',
    'i can not see any',
    'there are none',
    'i am not sure',
    'let me check',
    'hold on',
    'wait a second',
    'give me a moment',
    'here you go',
    'here it is',
    'is this right ?',
    'is this the one ?',
    'what should i do next ?',
    'i am looking',
    'found it',
    'got it',
    'this one ?',
    'over here',
    'over there',
    'behind you',
    'in front of you',
    'next to the door',
    'by the window',
    'on the floor',
    'on the wall',
    'in the corner',
    'in the middle of the room',
    'the small one',
    'the big one',
    'the tall one',
    'the round one',
    'the square one',
    'light {col}',
    'dark {col}',
    'bright {col}',
    'pale {col}',
    'a sort of {col} colour',
    'it is kind of {col}',
    'mostly {col}',
    '{col} and {col2}',
    'between the {fk} and the {fk2}',
    'on top of the {fk}',
    'underneath the {fk}',
    'inside the {fk}',
    'behind the {fk}',
    'in front of the {fk}',
    'to the left of the {fk}',
    'to the right of the {fk}',
    'the {cat} is on the {fk}',
    'the {cat} is in the {r}',
    'i moved the {cat}',
    'i dropped it',
    'oops',
    'sorry',
    'my mistake',
    'let me try that again',
    'is that ok ?',
    'how about this ?',
    'can you see me ?',
    'come over here',
    'follow me',
    'look at this',
    'what about the {cat} ?',
    'first pick up the {cat}, then put it on the {fk}',
    'stack the {cat} on the {cat2}',
    'knock the {cat} off the {fk}',
    'roll the ball to me',
    'throw the {cat}',
    'push the {cat}',
    'pull the {cat} towards you',
    'turn the {cat} upside down',
    'rotate the {cat}',
    'put it back where it was',
    'leave it there',
    'drop it',
    'keep holding it',
    'put it down',
    'walk around the {fk}',
    'go back to the {r}',
    'leave the {r}',
    'stay in the {r}',
    'touch the {cat}',
    'point at the {cat}',
    'look at the {cat}',
    'watch me',
    'your turn',
    'ready ?',
    'let us start',
    'that was fun',
    'good morning',
    'hello',
    'hi',
    'bye',
    'goodbye',
    'one more thing',
    'last one',
    'we are done',
    'the end',
    'nothing',
    'everything',
    'anything',
    'something {col}',
    'somewhere in the {r}',
    'all of them',
    'both of them',
    'neither',
    'there is one on the {fk} and one in the {r}',
    'i counted {n} of them',
    'maybe {n}',
    'at least {n}',
    'more than {n}',
    'fewer than {n}',
    'exactly {n}',
    'about {n}',
)


def chat_sentence(rng: random.Random) -> str:
  t = rng.choice(CHAT)
  return t.format(col=rng.choice(names.COLOUR_NAMES),
                  col2=rng.choice(names.COLOUR_NAMES),
                  cat=rng.choice(names.OBJECT_NAMES),
                  cat2=rng.choice(names.OBJECT_NAMES),
                  fk=rng.choice(names.FURNITURE_NAMES),
                  fk2=rng.choice(names.FURNITURE_NAMES),
                  r=rng.choice(names.ROOM_WORDS),
                  n=rng.choice(names.NUMBER_WORDS))
