"""The scripted judge (reward model) of every prompt type, on privileged state. Evaluation only.

`condition(game, state, action)` gives, for the active instruction, whether its success
condition holds on this step and whether the instruction has failed outright (a wrong answer);
`game.step_game` counts consecutive steps the condition holds (`Game.dwell`) and declares success
when `DWELL[prompt]` is reached. Criteria and tolerances (JUDGE_VERSION below; bump it on change):

  go        solver within GO_DIST (1.5 m) of the target object's centre, or GO_FURN_DIST (1.0 m)
            of the furniture's footprint, and facing it (|yaw - bearing| <= GO_FACING 0.6 rad);
            a room target: the solver stands inside the room. Dwell 8 steps (stop there, ~0.5 s).
  lift      the object is held and its centre is >= LIFT_Z (0.8 m) above the floor. Dwell 8.
  position  relation (relations.py: on / in / near 1.0 m / under) holds, object not held and at
            rest (`Objects.resting`). Dwell 4.
  bring     object centre within BRING_DIST (1.5 m, horizontal) of the setter, held or not. Dwell 4.
  together  the two centres within TOGETHER_DIST (0.6 m, horizontal), neither held, both at rest.
            Dwell 4.
  show      held, centre >= LIFT_Z, within SHOW_DIST (3.5 m) of the setter, in the setter's room
            and inside its view cone (|setter yaw - bearing| <= SHOW_FACING 0.7 rad). Dwell 8.
  clear     no object rests on/in the furniture and the solver holds nothing. Dwell 4.
  questions the solver's FIRST utterance after the question is the answer (one try): success iff it
            mentions an accepted answer (`Game.extra['accept']`) and no other answer of the same
            kind (colour, number, yes/no, object, place). Mentions are whole-word token matches
            against the normalisation table (prompts.answer_words: colour synonyms, numbers as
            digits or words, yes/no variants, singular/plural objects, room short names).
An instruction not judged a success within `cfg.instr_timeout` steps fails. Speech never fails an
instruction, so a clarifying question ("which ball?", `asks_which`) costs nothing but time.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import types
from playhouse_mjx.language import prompts
from playhouse_mjx.language import relations as rel
from playhouse_mjx.language import tokenizer

JUDGE_VERSION = 'judge-1.0'
GO_DIST, GO_FURN_DIST, GO_FACING = 1.5, 1.0, 0.6
LIFT_Z = 0.8
BRING_DIST = 1.5
TOGETHER_DIST = 0.6
SHOW_DIST, SHOW_FACING = 3.5, 0.7
DWELL = np.array([{
    'go': 8,
    'lift': 8,
    'position': 4,
    'bring': 4,
    'together': 4,
    'show': 8,
    'clear': 4
}.get(p, 1) for p in prompts.PROMPTS], np.int32)
P = prompts.PROMPT_ID
N_ANS = len(prompts.ANSWERS)
LF = 6  # max tokens of one answer form


def _forms():
  ids, lens, ans = [], [], []
  for a in range(N_ANS):
    for w in prompts.answer_words(a):
      t = [j for part in w.split(' ') for j in tokenizer.word_ids(part)]
      assert 0 < len(t) <= LF, (w, t)
      ids.append(t + [0] * (LF - len(t)))
      lens.append(len(t))
      ans.append(a)
  return np.asarray(ids, np.int32), np.asarray(lens, np.int32), np.asarray(ans, np.int32)


FORM_IDS, FORM_LEN, FORM_ANS = _forms()
WORD_START = tokenizer.is_word_start_table()
ANS_KIND = np.array([prompts.ANSWER_KINDS.index(k) for k, _ in prompts.ANSWERS], np.int32)


def mentioned(text: jax.Array) -> jax.Array:
  """bool[N_ANS]: which answers an utterance (ids [T]) mentions as whole words."""
  T = text.shape[0]
  pad = jnp.concatenate([text, jnp.zeros((LF + 1,), jnp.int32)])
  win = jnp.stack([pad[j:j + T] for j in range(LF + 1)], -1)  # [T, LF+1]
  ar = jnp.arange(LF)
  fid, flen = jnp.asarray(FORM_IDS), jnp.asarray(FORM_LEN)
  eq = (win[None, :, :LF] == fid[:, None, :]) | (ar[None, None, :] >= flen[:, None, None])
  nxt = jnp.take_along_axis(win[None, :, :],
                            jnp.broadcast_to(flen[:, None, None], (fid.shape[0], T, 1)), -1)[..., 0]
  ws = jnp.asarray(WORD_START)
  hit = eq.all(-1) & ws[nxt] & ws[win[None, :, 0]] & (win[None, :, 0] != 0)
  return jnp.zeros((N_ANS,), bool).at[jnp.asarray(FORM_ANS)].max(hit.any(-1))


_which = tokenizer.word_ids('which')
if len(_which) != 1:  # the tokenizer model changed: asks_which matches one whole-word token
  raise RuntimeError(f'"which" must be a single token of the tokenizer, got ids {_which}; '
                     'retrain it with the word in the corpus (language/train_tokenizer.py)')
WHICH_ID = _which[0]


def asks_which(text: jax.Array) -> jax.Array:
  """bool[]: the utterance (ids [T]) contains the whole word "which" (a clarifying question)."""
  text = jnp.asarray(text, jnp.int32)
  nxt = jnp.concatenate([text[1:], jnp.zeros((1,), jnp.int32)])
  return ((text == WHICH_ID) & jnp.asarray(WORD_START)[nxt]).any()


def answer_correct(text: jax.Array, accept: jax.Array) -> jax.Array:
  """bool[]: text mentions one of `accept` (i32[k], -1 unused) and no other answer of that kind."""
  m = mentioned(text)
  acc = jnp.zeros((N_ANS,), bool).at[jnp.maximum(accept, 0)].max(accept >= 0)
  first = accept[jnp.argmax(accept >= 0)]
  kind = jnp.asarray(ANS_KIND)[jnp.maximum(first, 0)]
  wrong = m & ~acc & (jnp.asarray(ANS_KIND) == kind)
  return (m & acc).any() & ~wrong.any() & (accept >= 0).any()


def _bearing_ok(from_xy, yaw, to_xy, tol):
  d = to_xy - from_xy
  ang = jnp.arctan2(d[1], d[0]) - yaw
  ang = (ang + jnp.pi) % (2 * jnp.pi) - jnp.pi
  return jnp.abs(ang) <= tol


def condition(game: types.Game, state: types.State, action: dict):
  """(holds bool[], failed bool[]) of the active instruction on this step (see module doc)."""
  h, ob, so, se = state.house, state.objects, state.solver, state.setter
  a = game.args
  o, o2, f, r = jnp.maximum(a[0], 0), jnp.maximum(a[1], 0), jnp.maximum(a[2],
                                                                        0), jnp.maximum(a[3], 0)
  held = so.held
  opos = ob.pos[o]
  # go
  go_obj = (jnp.linalg.norm(so.pos - opos[:2]) <= GO_DIST) & _bearing_ok(
      so.pos, so.yaw, opos[:2], GO_FACING)
  fp = rel.footprint(h, f)
  go_furn = (rel.dist_to_rect(so.pos, fp) <= GO_FURN_DIST) & _bearing_ok(
      so.pos, so.yaw, h.furn_center[f, :2], GO_FACING)
  go_room = rel.room_of(h, so.pos) == r
  go = jnp.where(a[0] >= 0, go_obj, jnp.where(a[2] >= 0, go_furn, go_room))
  # lift / show
  lifted = (held == a[0]) & (a[0] >= 0) & (opos[2] >= LIFT_Z)
  in_view = ((jnp.linalg.norm(opos[:2] - se.pos) <= SHOW_DIST) &
             _bearing_ok(se.pos, se.yaw, opos[:2], SHOW_FACING) &
             (rel.room_of(h, opos[:2]) == rel.room_of(h, se.pos)))
  show = lifted & in_view
  # position / together / bring / clear
  free = (held != a[0]) & ob.resting[o]
  position = rel.relation_holds(h, ob, a[0], a[3], a[1], a[2]) & free
  bring = jnp.linalg.norm(opos[:2] - se.pos) <= BRING_DIST
  together = ((jnp.linalg.norm(opos[:2] - ob.pos[o2, :2]) <= TOGETHER_DIST) & free &
              (held != a[1]) & ob.resting[o2] & (a[1] >= 0))
  clear = ~rel.furniture_objects(h, ob, a[2]).any() & (held < 0) & (a[2] >= 0)
  # questions: judged on the first utterance
  spoke = (jnp.asarray(action['text_noop']) == 0) & (jnp.asarray(action['text']) != 0).any()
  correct = answer_correct(jnp.asarray(action['text'], jnp.int32), game.extra['accept'])
  is_q = game.prompt >= len(prompts.INSTRUCTIONS)
  holds = jnp.select([game.prompt == P[k] for k in prompts.INSTRUCTIONS],
                     [go, lifted, position, bring, together, show, clear], spoke & correct)
  holds = jnp.where(is_q, spoke & correct, holds) & (game.prompt >= 0)
  failed = is_q & spoke & ~correct & (game.prompt >= 0)
  return holds, failed
