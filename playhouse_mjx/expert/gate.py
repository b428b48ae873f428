"""The expert gate: success of the scripted expert per prompt type, scored by the game's judge.

Each game is a fresh house with one instruction of a chosen prompt type: the setter's own sampler
(`language.setter.sample_instruction`) restricted to that prompt's variants replaces the episode's
first instruction, `instr_per_episode = 1`, and the expert acts until the judge ends it (success,
a wrong answer, or `instr_timeout`). `Game.n_success > 0` is the verdict. Games run as
`jit(vmap(lax.scan))` in chunks until every game in the batch has ended, without rendering (the
expert reads privileged state only). Used by `benchmarks/bench_expert_gate.py` and the tests.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import expert as expert_lib
from playhouse_mjx.language import prompts as P
from playhouse_mjx.language import setter as setter_lib

GATE = 0.98


def gate_config(cfg):
  """A copy of cfg for gate games: one instruction per episode, no rendering."""
  cfg = cfg.copy_and_resolve_references()
  with cfg.unlocked():
    cfg.render_every_step = False
    cfg.instr_per_episode = 1
  return cfg


def prompt_variants(prompt: str) -> np.ndarray:
  """bool[len(VARIANTS)]: the setter variants of one prompt type."""
  if prompt not in P.PROMPTS:
    raise ValueError(f'unknown prompt {prompt!r}; valid prompts: {", ".join(P.PROMPTS)}')
  return np.array([P.VARIANTS[v][0] == prompt for v in P.VARIANT_NAMES])


def default_prompts(cfg) -> list[str]:
  """Every prompt type the config enables (clear only with enable_clear)."""
  return [p for p in P.PROMPTS if p != 'clear' or cfg.enable_clear]


def force_instruction(state, key, cfg, mask):
  """Replace the episode's instruction by one drawn from the variants in `mask` (bool[NV]).

  Returns (state, ok): ok is False when no variant of the mask is feasible in this house.
  """
  s = setter_lib.sample_instruction(key, state, cfg, jnp.asarray(mask), probe_mode=False)
  g = state.game
  ok = s['ok']
  pick = lambda new, old: jnp.where(ok, new, old)
  game = g.replace(prompt=pick(s['prompt'], -1),
                   args=pick(s['args'], g.args),
                   answer=pick(s['answer'], g.answer),
                   setter_text=pick(s['text'], g.setter_text),
                   t_instr=jnp.zeros((), jnp.int32),
                   dwell=jnp.zeros((), jnp.int32),
                   n_instr=ok.astype(jnp.int32),
                   success=jnp.zeros((), bool),
                   extra={
                       **g.extra, 'accept': pick(s['accept'], g.extra['accept']),
                       'variant': pick(s['variant'], g.extra['variant']),
                       'tpl': pick(s['tpl'], g.extra['tpl']),
                       'ambiguous': s['ambiguous'] & ok,
                       'clarify': pick(s['clarify'], g.extra['clarify'])
                   })
  return state.replace(game=game, obs={**state.obs, 'text': game.setter_text}), ok


def game_keys(seed: int, prompt: str, ids) -> jax.Array:
  """Key of game i of one prompt type: fold_in(fold_in(PRNGKey(seed), prompt id), i)."""
  base = jax.random.fold_in(jax.random.PRNGKey(seed), P.PROMPT_ID[prompt])
  return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(ids))


class Runner:
  """Batched gate games, stepped in jitted chunks until every game has ended.

  `Runner(cfg)(keys, masks)` -> numpy dict: ok, success, t_end (step the instruction ended, -1
  if it had not), variant, args, ambiguous (named ambiguously: the expert has to ask "which ...?"
  first), steps (steps simulated). One compilation serves every prompt type (the variant mask is
  an input).
  """

  def __init__(self, cfg, steps: int | None = None, chunk: int = 32):
    from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
    cfg = gate_config(cfg)
    self.env, self.ex = Playhouse(cfg), expert_lib.Expert(cfg)
    self.cfg, self.chunk = cfg, chunk
    self.steps = int(steps or cfg.instr_timeout)
    self.start = jax.jit(jax.vmap(self._start_one))
    self.run_chunk = jax.jit(jax.vmap(self._chunk_one))

  def _start_one(self, key, mask):
    k_reset, k_instr, k_act = jax.random.split(key, 3)
    state = self.env.reset(k_reset)
    state, ok = force_instruction(state, k_instr, self.cfg, mask)
    return (state, self.ex.init(state), k_act, jnp.full((), -1, jnp.int32)), ok

  def _chunk_one(self, carry):

    def body(c, _):
      st, es, key, t_end = c
      key, k = jax.random.split(key)
      a, es = self.ex.act(es, st, k)
      nxt = self.env.step(st, a)
      ended = (st.game.prompt >= 0) & (nxt.game.prompt < 0)
      t_end = jnp.where(ended & (t_end < 0), st.t + 1, t_end)
      return (nxt, es, key, t_end), None

    return jax.lax.scan(body, carry, None, length=self.chunk)[0]

  def __call__(self, keys, masks) -> dict:
    carry, ok = self.start(keys, jnp.asarray(masks))
    ambiguous = carry[0].game.extra['ambiguous']  # named ambiguously: the expert must ask first
    done = 0
    while done < self.steps:
      carry = self.run_chunk(carry)
      done += self.chunk
      if bool(jnp.all((carry[3] >= 0) | ~ok)):
        break
    st, t_end = carry[0], carry[3]
    out = jax.device_get({
        'ok': ok,
        'success': st.game.n_success > 0,
        't_end': t_end,
        'variant': st.game.extra['variant'],
        'args': st.game.args,
        'ambiguous': ambiguous
    })
    out['steps'] = done
    return out


def summarise(name: str, out: dict, ids: np.ndarray, seconds: float) -> dict:
  """One JSON-able row per prompt type: success over feasible games, failures by game id."""
  valid = out['ok'].astype(bool)
  sc = out['success'].astype(bool)
  te, va = out['t_end'], out['variant']
  n_valid = int(valid.sum())
  fails = ids[valid & ~sc]
  per_var = {}
  for v in np.unique(va[valid]):
    m = valid & (va == v)
    per_var[P.VARIANT_NAMES[int(v)]] = {
        'games': int(m.sum()),
        'success': round(float(sc[m].mean()), 4)
    }
  ended = valid & (te >= 0) & sc
  amb = valid & out.get('ambiguous', np.zeros_like(valid)).astype(bool)
  return {
      'prompt': name,
      'games': n_valid,
      'infeasible': int((~valid).sum()),
      'success': round(float(sc[valid].mean()), 4) if n_valid else None,
      'n_failures': int(len(fails)),
      'failures': fails[:20].tolist(),
      'by_variant': per_var,
      'mean_steps_to_success': round(float(te[ended].mean()), 1) if ended.any() else None,
      'ambiguous': int(amb.sum()),
      'ambiguous_success': round(float(sc[amb].mean()), 4) if amb.any() else None,
      'seconds': round(seconds, 1)
  }


def evaluate(cfg,
             prompts=None,
             games: int = 16,
             batch: int = 256,
             seed: int = 0,
             steps=None,
             runner: Runner | None = None,
             log=None) -> list[dict]:
  """Gate rows (see `summarise`) for each prompt type; `log(row)` is called as each finishes."""
  if games < 1 or batch < 1:
    raise ValueError(f'games ({games}) and batch ({batch}) must be >= 1')
  runner = runner or Runner(cfg, steps)
  names = list(prompts) if prompts else default_prompts(cfg)
  for n in names:
    prompt_variants(n)  # validates the name
  batch = min(batch, games)
  rows = []
  for name in names:
    mask = prompt_variants(name)
    t0 = time.time()
    parts = []
    for start in range(0, games, batch):
      ids = np.arange(start, start + batch)
      out = runner(game_keys(seed, name, ids), np.broadcast_to(mask, (batch,) + mask.shape))
      n = min(batch, games - start)
      parts.append({k: (v[:n] if k != 'steps' else v) for k, v in out.items()})
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != 'steps'}
    row = summarise(name, merged, np.arange(games), time.time() - t0)
    rows.append(row)
    if log:
      log(row)
  return rows
