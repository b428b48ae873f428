"""The language game: the scripted setter's state machine, run inside `env.reset` / `env.step`.

`init_game` (end of `env.reset`) gives the first instruction at once; `step_game` (after physics,
every step) records the solver's utterance, asks the judge, and after a success or a time-out
(`cfg.instr_timeout` steps) waits `cfg.instr_gap` steps with no active prompt, then gives the next
instruction until `cfg.instr_per_episode` have been given. `Game.setter_text` is sticky: it keeps
the latest utterance through the gap. Reward is 1 on the step an instruction is judged a success.
Clarifying questions: when the setter named the instruction's object ambiguously on purpose
(`cfg.clarify_prob`, see setter.py), `extra['ambiguous']` is set; the first solver utterance that
contains the whole word "which" (`judge.asks_which`, a token-id match) is answered: `setter_text`
becomes `extra['clarify']` ("i mean the red ball") and the flag clears. Other utterances change
nothing, and speech never fails an instruction (judge.condition fails only wrong answers to questions).
`Game.extra`: accept i32[4] (accepted answer ids), variant i32 (prompts.VARIANT_NAMES), tpl i32
(template id), gap i32 (steps left before the next instruction), timeout i32 (steps an instruction
may take: cfg.instr_timeout, or the forced probe's time limit), ambiguous bool (a clarification is
pending), clarify i32[32] (the setter's reply to it; zeros if none). All pure, fixed-shape,
jit/vmap-able.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import probes
from playhouse_mjx import specs
from playhouse_mjx import types
from playhouse_mjx.language import judge
from playhouse_mjx.language import setter


def _extra() -> dict:
  return {
      'accept': jnp.full((4,), -1, jnp.int32),
      'variant': jnp.full((), -1, jnp.int32),
      'tpl': jnp.full((), -1, jnp.int32),
      'gap': jnp.zeros((), jnp.int32),
      'timeout': jnp.zeros((), jnp.int32),
      'ambiguous': jnp.zeros((), jnp.bool_),
      'clarify': jnp.zeros((specs.SETTER_TEXT_LEN,), jnp.int32)
  }


def empty_game() -> types.Game:
  """A game with no instruction active; every field at its final shape and dtype."""
  return types.Game(
      prompt=jnp.full((), -1, jnp.int32),
      args=jnp.full((4,), -1, jnp.int32),
      answer=jnp.full((), -1, jnp.int32),
      setter_text=jnp.zeros((specs.SETTER_TEXT_LEN,), jnp.int32),
      solver_text=jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32),
      t_instr=jnp.zeros((), jnp.int32),
      dwell=jnp.zeros((), jnp.int32),
      n_instr=jnp.zeros((), jnp.int32),
      n_success=jnp.zeros((), jnp.int32),
      success=jnp.zeros((), jnp.bool_),
      extra=_extra(),
  )


def _probe(cfg) -> str:
  p = cfg.probe
  if p:
    probes.check_probe(p)
  return p


def _new_instruction(game: types.Game, key, state: types.State, cfg, probe_id=None) -> types.Game:
  if probe_id is None:
    p = _probe(cfg)
    mask, probe_mode, drum_only = jnp.asarray(
        probes.variant_mask(p)), bool(p), p in probes.DRUM_PROBES
  else:
    mask = jnp.asarray(probes.VARIANT_MASKS)[probe_id]
    probe_mode = True
    drum_only = jnp.isin(probe_id,
                         jnp.asarray([probes.PROBE_NAMES.index(d) for d in probes.DRUM_PROBES]))
  s = setter.sample_instruction(key, state, cfg, mask, probe_mode=probe_mode, drum_only=drum_only)
  ok = s['ok']
  pick = lambda new, old: jnp.where(ok, new, old)
  return game.replace(prompt=pick(s['prompt'], game.prompt),
                      args=pick(s['args'], game.args),
                      answer=pick(s['answer'], game.answer),
                      setter_text=pick(s['text'], game.setter_text),
                      t_instr=pick(0, game.t_instr),
                      dwell=pick(0, game.dwell),
                      n_instr=game.n_instr + ok.astype(jnp.int32),
                      success=pick(False, game.success),
                      extra={
                          **game.extra, 'accept': pick(s['accept'], game.extra['accept']),
                          'variant': pick(s['variant'], game.extra['variant']),
                          'tpl': pick(s['tpl'], game.extra['tpl']),
                          'ambiguous': pick(s['ambiguous'], game.extra['ambiguous']),
                          'clarify': pick(s['clarify'], game.extra['clarify'])
                      })


def init_game(key: jax.Array, state: types.State, cfg, probe_id=None) -> types.Game:
  """The game at the start of an episode: the first instruction is given immediately.

  `probe_id` (optional, may be traced: index into probes.PROBE_NAMES) forces that probe's
  instruction and time limit whatever `cfg.probe` says; evaluate uses it so one compiled env
  serves several probes.
  """
  game = empty_game()
  if probe_id is None:
    timeout = jnp.asarray(cfg.instr_timeout, jnp.int32)
  else:
    timeout = jnp.asarray(probes.PROBE_STEPS, jnp.int32)[probe_id]
  game = game.replace(extra={**game.extra, 'timeout': timeout})
  if cfg.instr_per_episode == 0:
    return game
  game = _new_instruction(game, key, state, cfg, probe_id)
  if probe_id is not None:
    # A forced probe instruction is posed at reset or never: a later retry (step_game) would draw
    # from `cfg.probe`'s variants, not the forced probe's, and score another task.
    game = game.replace(n_instr=jnp.asarray(cfg.instr_per_episode, jnp.int32))
  return game


def step_game(game: types.Game, state: types.State, action: dict, key: jax.Array,
              cfg) -> tuple[types.Game, jax.Array]:
  """Advance the game by one env step: record the solver's utterance, judge, answer a
  clarifying question, maybe re-prompt."""
  text = jnp.asarray(action['text'], jnp.int32)
  spoke = (jnp.asarray(action['text_noop']) == 0) & (text != 0).any()
  solver_text = jnp.where(spoke, text, game.solver_text)
  active = game.prompt >= 0
  asked = active & game.extra['ambiguous'] & spoke & judge.asks_which(text)
  holds, failed = judge.condition(game, state, action)
  dwell = jnp.where(active & holds, game.dwell + 1, 0)
  need = jnp.asarray(judge.DWELL)[jnp.maximum(game.prompt, 0)]
  t_instr = game.t_instr + 1
  won = active & (dwell >= need)
  lost = active & ~won & (failed | (t_instr >= game.extra['timeout']))
  ended = won | lost
  gap = jnp.where(ended, cfg.instr_gap, jnp.maximum(game.extra['gap'] - 1, 0))
  game = game.replace(solver_text=solver_text,
                      dwell=jnp.where(ended, 0, dwell),
                      t_instr=t_instr,
                      prompt=jnp.where(ended, -1, game.prompt),
                      n_success=game.n_success + won.astype(jnp.int32),
                      success=jnp.where(ended, won, game.success),
                      setter_text=jnp.where(asked & ~ended, game.extra['clarify'],
                                            game.setter_text),
                      extra={
                          **game.extra, 'gap': gap,
                          'ambiguous': game.extra['ambiguous'] & ~asked & ~ended
                      })
  want = (game.prompt < 0) & ~ended & (gap <= 0) & (game.n_instr < cfg.instr_per_episode)
  fresh = _new_instruction(game, key, state, cfg)
  game = jax.tree.map(lambda a, b: jnp.where(want, a, b), fresh, game)
  return game, won.astype(jnp.float32)
