"""The jitted actor: (params, carry, obs, key) -> (actions, carry), for ONE environment.

vmap it over environments (carry from `init_carry(batch_size)` has a leading env axis). Per
observation it emits 8 movement action sets (fields with a leading axis 8, contract ranges) and
an utterance: `text_noop` i32[] and `text` i32[25], sampled one token at a time (or argmax when
`greedy`) and all-pad after the first pad or when text_noop = 1.
The flat agent also emits 8 sets per observation: its memory runs 8 steps on the same frame, as
in training.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import ml_collections

from mia_jax.heads import is_greedy, pick
from mia_jax.model import MIA, build_model, initial_carry
from playhouse_mjx import specs


def make_actor(config: ml_collections.ConfigDict) -> tuple[Callable, Callable]:
  """-> (init_carry(batch_size), act(params, carry, obs, key, greedy=False, temperature=1.0) ->
  (actions, carry)). `greedy=True` takes the argmax of every head, a tuple of head names
  (`heads.GREEDY_HEADS`) of those heads; the others are sampled from softmax(logits /
  temperature)."""
  model = build_model(config)
  length = specs.SOLVER_TEXT_LEN

  def init_carry(batch_size: int):
    return initial_carry(config, batch_size)

  def act(params, carry, obs, key, greedy: bool = False, temperature: float = 1.0):
    specs.check_fields(obs, specs.OBS_SPEC, (), 'obs',
                       'one env\'s observation (vmap act over envs, carry from init_carry(n))')
    v = {'params': params}
    carry1 = jax.tree.map(lambda x: x[None], carry)
    k_move, k_noop, k_text = jax.random.split(key, 3)
    carry1, mem, moves, noop_logits = model.apply(v,
                                                  carry1,
                                                  obs['rgb'][None],
                                                  obs['text'][None].astype(jnp.int32),
                                                  k_move,
                                                  greedy,
                                                  temperature,
                                                  method=MIA.observe)
    text_noop = pick(noop_logits[0], k_noop, is_greedy(greedy, 'text_noop'), temperature)

    def token(tokens, xs):
      i, k = xs
      logits = model.apply(v, mem, tokens[None], method=MIA.speak_logits)[0, i]
      tok = pick(logits, k, is_greedy(greedy, 'text'), temperature)
      stopped = (i > 0) & (tokens[jnp.maximum(i - 1, 0)] == 0)
      tok = jnp.where(stopped, 0, tok)
      return tokens.at[i].set(tok), None

    def decode(_):
      toks, _ = jax.lax.scan(token, jnp.zeros((length,), jnp.int32),
                             (jnp.arange(length), jax.random.split(k_text, length)))
      return toks

    # Silent steps (most of them) skip the 25 decoder passes when unbatched; under vmap the cond
    # becomes a select and both sides run, as before.
    tokens = jax.lax.cond(text_noop == 1, lambda _: jnp.zeros((length,), jnp.int32), decode, None)
    actions = {k: moves[k][0] for k in specs.MOVEMENT_KEYS}
    actions['text'] = tokens
    actions['text_noop'] = text_noop
    return actions, jax.tree.map(lambda x: x[0], carry1)

  return init_carry, act
