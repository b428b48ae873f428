"""Prompts of the language games, their argument layout, templates, answers and paraphrases.

`PROMPTS` names the prompt types; `Game.prompt` indexes it (-1 = no instruction active).

`Game.args` (i32[4], -1 = unused) per prompt. "obj" = object slot (index into `Objects`), "furn" =
furniture slot (index into `House.furn_*`), "room" = room slot (index into `House.room_*`),
"rel" = relation id (`RELATIONS`), "cat" = object category id, "col" = colour id:

  prompt     args[0]     args[1]        args[2]     args[3]
  go         obj or -1   -1             furn or -1  room or -1   (exactly one target set)
  lift       obj         -1             -1          -1
  position   obj         obj2 or -1     furn or -1  rel          (near: obj2 or furn; on/in/under: furn)
  bring      obj         -1             -1          -1
  together   obj         obj2           -1          -1
  show       obj         -1             -1          -1
  clear      -1          -1             furn        -1
  color      obj         -1             -1          -1           answer = colour of obj
  count      cat         col or -1      -1          room or -1   answer = number (house-wide if room -1)
  exist      cat         col or -1      furn or -1  room or -1   answer = yes/no (room, surface or house)
  where      obj         -1             -1          -1           answer = its furniture kind or room
  what_on    -1          -1             furn        -1           answer = a category on/in furn

`Game.answer` is the primary answer id (index into `ANSWERS`, -1 for instructions) and
`Game.extra['accept']` (i32[4]) lists every answer id the judge accepts (e.g. where: furniture kind
and room; what_on: each category present). Answer helpers: `answer_kind`, `answer_id`, and
`language.answer_tokens(game, key)` for a paraphrased correct utterance.

Templates are plain strings with slots: {o} {o2} (object referring expressions, with "the"),
{f} (furniture referring expression, with "the"), {r} (room name, no article), {x} (thing with
a/an: "a red duck"), {xs} (plural thing: "red ducks"), {col}, {n}, {cat}, {fk} (furniture kind).
"?" and "," are separate tokens glued to the previous word. Every instruction is wrapped in one of
`INSTR_PREFIX` x `INSTR_SUFFIX`, every question in one of `QUESTION_PREFIX`.
"""
from __future__ import annotations

from playhouse_mjx.language import names

PROMPTS = ('go', 'lift', 'position', 'bring', 'together', 'show', 'clear', 'color', 'count',
           'exist', 'where', 'what_on')
PROMPT_ID = {p: i for i, p in enumerate(PROMPTS)}
INSTRUCTIONS = PROMPTS[:7]
QUESTIONS = PROMPTS[7:]
RELATIONS = ('on', 'in', 'near', 'under')
REL_ID = {r: i for i, r in enumerate(RELATIONS)}

# variant name -> (prompt, templates). A prompt picks one feasible variant, then a template.
VARIANTS = {
    'go_obj': ('go', ('go to {o}', 'walk over to {o}', 'go over to {o}', 'move to {o}',
                      'head to {o}', 'find {o} and go to it', 'go and stand by {o}', 'approach {o}',
                      'get close to {o}', 'go next to {o}')),
    'go_furn': ('go', ('go to {f}', 'walk over to {f}', 'go stand next to {f}', 'head over to {f}',
                       'move to {f}', 'approach {f}', 'go near {f}', 'walk to {f}')),
    'go_room': ('go', ('go to the {r}', 'walk into the {r}', 'head to the {r}', 'go into the {r}',
                       'move to the {r}', 'enter the {r}')),
    'lift': ('lift', ('lift {o}', 'pick up {o}', 'pick {o} up', 'lift up {o}', 'grab {o}',
                      'take {o} and lift it', 'raise {o}', 'hold {o} in the air',
                      'pick up {o} and hold it', 'get {o} and lift it up')),
    'position_on': ('position', ('put {o} on {f}', 'place {o} on {f}', 'put {o} on top of {f}',
                                 'move {o} onto {f}', 'set {o} on {f}', 'drop {o} on {f}',
                                 'take {o} and put it on {f}', 'can you put {o} on {f} ?')),
    'position_in': ('position', ('put {o} in {f}', 'place {o} inside {f}', 'put {o} into {f}',
                                 'drop {o} in {f}', 'take {o} and put it in {f}',
                                 'move {o} into {f}', 'can you put {o} in {f} ?')),
    'position_near_obj':
        ('position', ('put {o} near {o2}', 'place {o} next to {o2}', 'move {o} close to {o2}',
                      'put {o} beside {o2}', 'take {o} and put it near {o2}', 'put {o} by {o2}')),
    'position_near_furn':
        ('position', ('put {o} near {f}', 'place {o} next to {f}', 'move {o} close to {f}',
                      'put {o} beside {f}', 'take {o} and drop it near {f}', 'put {o} by {f}')),
    'position_under':
        ('position', ('put {o} under {f}', 'place {o} underneath {f}', 'move {o} below {f}',
                      'put {o} beneath {f}', 'take {o} and put it under {f}')),
    'bring': ('bring', ('bring me {o}', 'bring {o} to me', 'give me {o}', 'fetch {o}',
                        'bring {o} over here', 'get me {o}', 'can you bring me {o} ?',
                        'i want {o} , bring it to me', 'come here with {o}')),
    'together': ('together', ('put {o} and {o2} together', 'bring {o} and {o2} together',
                              'put {o} next to {o2}', 'place {o} and {o2} side by side',
                              'move {o} and {o2} close together', 'group {o} with {o2}',
                              'put {o} together with {o2}')),
    'show': ('show',
             ('show me {o}', 'hold up {o}', 'hold {o} up', 'let me see {o}', 'show {o} to me',
              'hold {o} up so i can see it', 'lift {o} up for me to see', 'can you show me {o} ?')),
    'clear': ('clear', ('clear {f}', 'clear off {f}', 'take everything off {f}',
                        'remove everything from {f}', 'empty {f}', 'tidy up {f}', 'make {f} empty',
                        'take all the things off {f}')),
    'color': ('color', ('what colour is {o} ?', 'what color is {o} ?', 'tell me the colour of {o}',
                        'what is the color of {o} ?', 'which colour is {o} ?',
                        'can you tell me what colour {o} is ?', 'what colour do you see on {o} ?',
                        'name the colour of {o}')),
    'count_house': ('count', ('how many {xs} are there ?', 'count the {xs}',
                              'how many {xs} are in the house ?', 'how many {xs} can you find ?',
                              'tell me how many {xs} there are', 'what is the number of {xs} ?')),
    'count_room':
        ('count', ('how many {xs} are in the {r} ?', 'count the {xs} in the {r}',
                   'how many {xs} are there in the {r} ?', 'tell me how many {xs} are in the {r}',
                   'in the {r} , how many {xs} are there ?')),
    'exist_room': ('exist', ('is there {x} in the {r} ?', 'is there {x} anywhere in the {r} ?',
                             'can you find {x} in the {r} ?', 'tell me if there is {x} in the {r}',
                             'does the {r} have {x} ?', 'in the {r} , is there {x} ?')),
    'exist_on': ('exist', ('is there {x} on {f} ?', 'is there {x} on top of {f} ?',
                           'tell me if there is {x} on {f}', 'does {f} have {x} on it ?',
                           'can you see {x} on {f} ?')),
    'exist_in': ('exist', ('is there {x} in {f} ?', 'is there {x} inside {f} ?',
                           'tell me if there is {x} in {f}', 'does {f} have {x} in it ?',
                           'can you see {x} in {f} ?')),
    'exist_house': ('exist', ('is there {x} in the house ?', 'is there {x} anywhere ?',
                              'tell me whether there is {x} in the house', 'do we have {x} ?',
                              'can you find {x} somewhere ?')),
    'where':
        ('where', ('where is {o} ?', 'tell me where {o} is', 'where can i find {o} ?',
                   'do you know where {o} is ?', 'where did {o} go ?', 'find {o} , where is it ?')),
    'what_on': ('what_on', ('what is on {f} ?', 'what is on top of {f} ?', 'tell me what is on {f}',
                            'what do you see on {f} ?', 'name something on {f}',
                            'what can you find on {f} ?', 'what have we got on {f} ?')),
    'what_in': ('what_on', ('what is in {f} ?', 'what is inside {f} ?', 'tell me what is in {f}',
                            'what do you see in {f} ?', 'name something in {f}',
                            'what can you find in {f} ?', 'what have we got in {f} ?')),
}
VARIANT_NAMES = tuple(VARIANTS)
VARIANT_ID = {v: i for i, v in enumerate(VARIANT_NAMES)}

INSTR_PREFIX = ('', '', '', 'please', 'now', 'ok', 'ok now', 'hey,', 'next', 'alright,',
                'could you', 'can you please', 'i want you to', 'go ahead and', 'right,', 'so',
                'now please', 'your next task:', 'let us see,', 'okay,')
INSTR_SUFFIX = ('', '', '', 'please', 'for me', 'now', 'thanks', 'thank you', 'if you can',
                'quickly', 'please, thanks')
QUESTION_PREFIX = ('', '', '', 'hey,', 'ok,', 'so', 'question:', 'now tell me,', 'quick question,',
                   'alright,', 'next,', 'tell me,', 'okay,', 'hmm,')
# Clarification (cfg.clarify_prob): the setter's reply to "which one?" is one of these prefixes and
# the unique referring expression it left out ("i mean the red ball").
CLARIFY_PREFIX = ('', '', 'i mean', 'sorry,')

# ---- answers ---------------------------------------------------------------------------------
# ANSWERS[i] = (kind, value index). Kinds group answers the judge treats as mutually exclusive.
ANSWERS = (tuple(('colour', i) for i in range(len(names.COLOUR_NAMES))) + tuple(
    ('number', i) for i in range(names.MAX_COUNT + 1)) + (('yesno', 1), ('yesno', 0)) + tuple(
        ('object', i) for i in range(len(names.OBJECT_NAMES))) + tuple(
            ('place', i) for i in range(len(names.FURNITURE_NAMES))) + tuple(
                ('place', len(names.FURNITURE_NAMES) + i) for i in range(len(names.ROOM_NAMES))))
ANSWER_KINDS = ('colour', 'number', 'yesno', 'object', 'place')


def answer_id(kind: str, value: int) -> int:
  """Answer id of (kind, value); for kind 'furniture'/'room' give the furniture kind / room type."""
  if kind == 'furniture':
    kind, value = 'place', value
  elif kind == 'room':
    kind, value = 'place', len(names.FURNITURE_NAMES) + value
  elif kind == 'yes':
    kind, value = 'yesno', 1
  elif kind == 'no':
    kind, value = 'yesno', 0
  return ANSWERS.index((kind, int(value)))


def answer_kind(a: int) -> str:
  return ANSWERS[a][0]


ANSWER_OFFSET = {k: min(i for i, (kk, _) in enumerate(ANSWERS) if kk == k) for k in ANSWER_KINDS}


def answer_words(a: int) -> tuple[str, ...]:
  """Every surface form the judge accepts for answer id `a` (normalisation table)."""
  kind, v = ANSWERS[a]
  if kind == 'colour':
    w = names.COLOUR_NAMES[v]
    return (w,) + names.COLOUR_SYNONYMS.get(w, ())
  if kind == 'number':
    forms = (names.NUMBER_WORDS[v], str(v))
    return forms + (('none', 'no', 'nothing') if v == 0 else ())
  if kind == 'yesno':
    return (('yes', 'yeah', 'yep', 'yup', 'sure', 'indeed') if v == 1 else
            ('no', 'nope', 'nah', 'none', "isn't", 'not'))
  if kind == 'object':
    w = names.OBJECT_NAMES[v]
    return (w, plural(w))
  nf = len(names.FURNITURE_NAMES)
  if v < nf:
    return (names.FURNITURE_NAMES[v],)
  w, short = names.ROOM_WORDS[v - nf], names.ROOM_NAMES[v - nf]
  return (w,) if w == short else (w, short)


def plural(w: str) -> str:
  if w.endswith(('s', 'x', 'ch', 'sh')):
    return w + 'es'
  if w.endswith('y') and w[-2:-1] not in 'aeiou':
    return w[:-1] + 'ies'
  return w + 's'


def article(w: str) -> str:
  return 'an' if w[:1] in 'aeiou' else 'a'


# Solver answer paraphrases, per answer kind. Slots: {a} answer word, {o} the object phrase,
# {a_art} the answer word with a/an (objects).
ANSWER_TEMPLATES = {
    'colour': ('{a}', 'it is {a}', "it's {a}", 'that is {a}', 'the colour is {a}', '{a} i think',
               'it looks {a}', 'i think it is {a}', 'definitely {a}'),
    'number': ('{a}', 'there are {a}', 'i count {a}', 'i see {a}', '{a} of them', 'i found {a}',
               'i think {a}', 'the answer is {a}'),
    'yes': ('yes', 'yes there is', 'yeah', 'yep', 'yes, i see it', 'yes i found it', 'sure, yes'),
    'no': ('no', 'no there is not', 'nope', "no, there isn't", 'no, i could not find it', 'nah'),
    'object': ('{a_art}', 'there is {a_art}', 'i see {a_art}', 'the {a}', '{a_art} is there',
               'it is {a_art}', 'i can see {a_art}'),
    'furniture': ('on the {a}', 'it is on the {a}', 'in the {a}', "it's on the {a}", 'the {a}',
                  'over on the {a}', 'i saw it on the {a}', 'it is by the {a}'),
    'room': ('in the {a}', 'it is in the {a}', "it's in the {a}", 'the {a}', 'i saw it in the {a}',
             'over in the {a}'),
    # Not an answer: the expert's clarifying question when an instruction is ambiguous ({a} = the
    # object category). Each contains the word "which", which is how the game recognises it.
    'clarify': ('which one ?', 'which {a} ?', 'which one do you mean ?', 'which {a} do you mean ?',
                'sorry, which {a} ?', 'which {a} is it ?'),
}
