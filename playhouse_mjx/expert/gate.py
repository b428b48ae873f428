"""The expert gate: success of the scripted expert per prompt type, scored by the game's judge.

Each game is a fresh house with one instruction of a chosen prompt type: the setter's own sampler
(`language.setter.sample_instruction`) restricted to that prompt's variants replaces the episode's
first instruction, `instr_per_episode = 1`, and the expert acts until the judge ends it (success,
a wrong answer, or `instr_timeout`). `Game.n_success > 0` is the verdict. Games run as
`jit(vmap(lax.scan))` in chunks until every game in the batch has ended, without rendering (the
expert reads privileged state only). Used by `benchmarks/bench_expert_gate.py` and the tests.

Gate types (`TYPES`) are every prompt plus the transfer experiments' games on the new noun,
`drum_color` and `drum_lift` (a color question / lift instruction whose object is the drum, one
object of the house made a drum where it has none, as in the drum probes).
`clear` games run with `cfg.enable_clear` on and the drum ones with `cfg.enable_drum` on, whatever
the base config says (`type_config`); `evaluate` compiles one `Runner` per switch set.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import expert as expert_lib
from playhouse_mjx import house as house_lib
from playhouse_mjx.language import prompts as P
from playhouse_mjx.language import setter as setter_lib

GATE = 0.98
# gate type -> (its prompt, the object must be the drum)
TYPES = {
    **{
        p: (p, False) for p in P.PROMPTS
    },
    'drum_color': ('color', True),
    'drum_lift': ('lift', True),
}
# a game's key folds in its type's id: the prompt's id (as before the drum types), then past them
TYPE_ID = {**P.PROMPT_ID, 'drum_color': len(P.PROMPTS), 'drum_lift': len(P.PROMPTS) + 1}


def gate_config(cfg):
  """A copy of cfg for gate games: one instruction per episode, no rendering."""
  cfg = cfg.copy_and_resolve_references()
  with cfg.unlocked():
    cfg.render_every_step = False
    cfg.instr_per_episode = 1
  return cfg


def check_type(name: str) -> None:
  if name not in TYPES:
    raise ValueError(f'unknown prompt {name!r}; valid prompts: {", ".join(TYPES)}')


def prompt_variants(name: str) -> np.ndarray:
  """bool[len(VARIANTS)]: the setter variants of one gate type (those of its prompt)."""
  check_type(name)
  prompt = TYPES[name][0]
  return np.array([P.VARIANTS[v][0] == prompt for v in P.VARIANT_NAMES])


def drum_only(name: str) -> bool:
  """Whether the games of gate type `name` are about the drum."""
  check_type(name)
  return TYPES[name][1]


def type_config(cfg, name: str):
  """A copy of cfg with the switches gate type `name` needs turned on (clear, the drum)."""
  check_type(name)
  prompt, drum = TYPES[name]
  cfg = cfg.copy_and_resolve_references()
  with cfg.unlocked():
    cfg.enable_clear = bool(cfg.enable_clear) or prompt == 'clear'
    cfg.enable_drum = bool(cfg.enable_drum) or drum
  return cfg


def default_prompts(cfg) -> list[str]:
  """The gate types a `Runner(cfg)` can pose with cfg's own switches."""
  return [n for n in TYPES if _switches(type_config(cfg, n)) == _switches(cfg)]


def _switches(cfg) -> tuple[bool, bool]:
  return bool(cfg.enable_clear), bool(cfg.enable_drum)


def force_instruction(state, key, cfg, mask, drum=False):
  """Replace the episode's instruction by one drawn from the variants in `mask` (bool[NV]), about
  the drum if `drum` (may be traced).

  Returns (state, ok): ok is False when no variant of the mask is feasible in this house.
  """
  s = setter_lib.sample_instruction(key,
                                    state,
                                    cfg,
                                    jnp.asarray(mask),
                                    probe_mode=False,
                                    drum_only=drum)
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


def game_keys(seed: int, name: str, ids) -> jax.Array:
  """Key of game i of one gate type: fold_in(fold_in(PRNGKey(seed), TYPE_ID[name]), i)."""
  check_type(name)
  base = jax.random.fold_in(jax.random.PRNGKey(seed), TYPE_ID[name])
  return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(ids))


class Runner:
  """Batched gate games, stepped in jitted chunks until every game has ended.

  `Runner(cfg)(keys, masks, drum)` -> numpy dict: ok, success, t_end (step the instruction ended,
  -1 if it had not), variant, args, ambiguous (named ambiguously: the expert has to ask "which
  ...?" first), steps (steps simulated). One compilation serves every gate type cfg's switches
  allow (the variant mask and `drum`, bool[B], default all False, are inputs).
  """

  def __init__(self, cfg, steps: int | None = None, chunk: int = 32):
    from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
    cfg = gate_config(cfg)
    self.env, self.ex = Playhouse(cfg), expert_lib.Expert(cfg)
    self.cfg, self.chunk = cfg, chunk
    self.steps = int(steps or cfg.instr_timeout)
    self._start = jax.jit(jax.vmap(self._start_one))
    self.run_chunk = jax.jit(jax.vmap(self._chunk_one))

  def start(self, keys, masks, drum=None):
    """The games' first carry (state, expert state, key, t_end) and ok (an instruction posed)."""
    drum = jnp.zeros((len(keys),), bool) if drum is None else jnp.asarray(drum, bool)
    return self._start(keys, jnp.asarray(masks), drum)

  def _start_one(self, key, mask, drum):
    k_reset, k_instr, k_act = jax.random.split(key, 3)
    state = self.env.reset(k_reset)
    if self.cfg.enable_drum:  # a drum game's house gets one (as a drum probe's does)
      fixed = house_lib.ensure_drum(state)
      state = jax.tree.map(lambda a, b: jnp.where(drum, a, b), fixed, state)
    state, ok = force_instruction(state, k_instr, self.cfg, mask, drum)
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

  def __call__(self, keys, masks, drum=None) -> dict:
    carry, ok = self.start(keys, masks, drum)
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
  """Gate rows (see `summarise`) for each gate type (default: all of `TYPES`); `log(row)` is called
  as each finishes. `runner`, if given, serves the types cfg's own switches allow; the others get
  a Runner of their `type_config`, compiled when first needed."""
  if games < 1 or batch < 1:
    raise ValueError(f'games ({games}) and batch ({batch}) must be >= 1')
  names = list(prompts) if prompts else list(TYPES)
  for n in names:
    check_type(n)
  runners = {_switches(cfg): runner} if runner else {}
  batch = min(batch, games)
  rows = []
  for name in names:
    type_cfg = type_config(cfg, name)
    if _switches(type_cfg) not in runners:
      runners[_switches(type_cfg)] = Runner(type_cfg, steps)
    run = runners[_switches(type_cfg)]
    mask, drum = prompt_variants(name), np.full((batch,), drum_only(name))
    t0 = time.time()
    parts = []
    for start in range(0, games, batch):
      ids = np.arange(start, start + batch)
      out = run(game_keys(seed, name, ids), np.broadcast_to(mask, (batch,) + mask.shape), drum)
      n = min(batch, games - start)
      parts.append({k: (v[:n] if k != 'steps' else v) for k, v in out.items()})
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != 'steps'}
    row = summarise(name, merged, np.arange(games), time.time() - t0)
    rows.append(row)
    if log:
      log(row)
  return rows
