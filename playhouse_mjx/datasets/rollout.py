"""Roll the scripted expert through the Playhouse and cut the result into RLDS episodes.

Device side: `jit(vmap(lax.scan))` of (expert.act, env.step) over a batch of episode keys, in
chunks of `chunk` env steps so memory stays bounded and each chunk goes to the host as numpy.
Host side: trim each episode at `done`, derive the metadata (prompts, utterances, judged success per
instruction) and drop episodes where the expert failed any instruction.

Episode `i` of generator seed `s` always uses key `fold_in(PRNGKey(s), i)`: the same (seed, id, batch
size) gives the same episode bit for bit.
"""
from __future__ import annotations

import functools
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.datasets import text as text_lib


def episode_key(seed: int, episode_id: int) -> jax.Array:
  return jax.random.fold_in(jax.random.PRNGKey(seed), episode_id)


def _privileged(state) -> dict:
  s, g = state.solver, state.game
  return {
      'solver_pos': s.pos.astype(jnp.float32),
      'solver_yaw': s.yaw.astype(jnp.float32),
      'solver_pitch': s.pitch.astype(jnp.float32),
      'held': s.held.astype(jnp.int32),
      'prompt': g.prompt.astype(jnp.int32),
      'n_instr': g.n_instr.astype(jnp.int32),
      'n_success': g.n_success.astype(jnp.int32),
      'success': g.success.astype(bool),
      'reward': state.reward.astype(jnp.float32)
  }


def step_record(state, action: dict, nxt) -> dict:
  """What a rollout keeps of one env step: the observation of `state`, the action recorded for
  it, privileged fields for analysis and, after the step (`nxt`), the game counters and the
  judge's reward (RLDS's `reward`: for the action taken, the executed one in a DAgger rollout)."""
  return {
      'observation': {
          'rgb': state.obs['rgb'],
          'text': state.obs['text']
      },
      'action': action,
      'privileged': _privileged(state),
      'post': {
          'done': nxt.done,
          'n_instr': nxt.game.n_instr,
          'n_success': nxt.game.n_success,
          'prompt': nxt.game.prompt,
          'reward': nxt.reward.astype(jnp.float32)
      }
  }


def _has_drum(state) -> jax.Array:
  drum = text_lib.drum_category()
  objs = state.objects
  if objs is None or drum < 0:
    return jnp.bool_(False)
  return jnp.any((objs.category == drum) & objs.mask)


class Rollout:
  """Batched expert rollouts: `run(keys)` -> list of per-episode numpy step dicts (untrimmed)."""

  def __init__(self,
               env,
               expert,
               batch_size: int,
               chunk: int = 128,
               max_steps: int | None = None,
               compiler_options: dict | None = None):
    if batch_size < 1 or chunk < 1:
      raise ValueError(f'batch_size ({batch_size}) and chunk ({chunk}) must be >= 1')
    self.env, self.expert = env, expert
    self.batch_size, self.chunk = batch_size, chunk
    self.max_steps = int(max_steps or env.cfg.episode_steps)
    self._init = jax.jit(jax.vmap(self._init_one), compiler_options=compiler_options)
    self._chunk = jax.jit(jax.vmap(self._chunk_one), compiler_options=compiler_options)

  def _init_one(self, key):
    k_reset, k_act = jax.random.split(key)
    state = self.env.reset(k_reset)
    return (state, self.expert.init(state), k_act), _has_drum(state)

  def _step_one(self, carry, _):
    state, estate, key = carry
    key, k_act = jax.random.split(key)
    action, estate = self.expert.act(estate, state, k_act)
    action = specs.clip_action(action)
    nxt = self.env.step(state, action)
    return (nxt, estate, key), step_record(state, action, nxt)

  def _chunk_one(self, carry):
    return jax.lax.scan(self._step_one, carry, None, length=self.chunk)

  def run(self, keys: jax.Array, *chunk_args) -> tuple[list[dict], np.ndarray]:
    """keys [batch_size] -> (per-episode step dicts of numpy [T, ...], has_drum bool[B]).
    `chunk_args` go to every chunk's program after the carry (a driver's parameters)."""
    if keys.shape[0] != self.batch_size:
      raise ValueError(f'expected {self.batch_size} keys, got {keys.shape[0]}')
    carry, has_drum = self._init(keys)
    chunks, seen = [], np.zeros((self.batch_size,), bool)
    for _ in range(-(-self.max_steps // self.chunk)):
      carry, out = self._chunk(carry, *chunk_args)
      out = jax.device_get(out)
      chunks.append(out)
      seen |= out['post']['done'].any(axis=1)
      if seen.all():
        break
    steps = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *chunks)
    steps = jax.tree.map(lambda x: x[:, :self.max_steps], steps)
    per_ep = [jax.tree.map(lambda x, b=b: x[b], steps) for b in range(self.batch_size)]
    return per_ep, np.asarray(has_drum)


def _episode_length(done: np.ndarray) -> int:
  idx = np.flatnonzero(done)
  return int(idx[0]) + 1 if idx.size else int(done.shape[0])


def _is_idle(action: dict) -> np.ndarray:
  still = ((action['move'] == specs.MOVE_STILL).all(-1) &
           (action['look'] == specs.LOOK_STILL).all(-1) &
           (action['rotate'] == specs.TERNARY_STILL).all(-1) &
           (action['push_pull'] == specs.TERNARY_STILL))
  return ((action['move_noop'] == 1) | still) & (action['text_noop'] == 1)


def language_instructions(priv: dict, setter_text: np.ndarray, decode) -> np.ndarray:
  """Per step, the setter's instruction in force as a string ('' while none is live): the
  utterance at the instruction's first live step (`priv`: the privileged steps, before acting)."""
  live = priv['prompt'] >= 0
  out = np.full(live.shape, '', dtype=object)
  for k in np.unique(priv['n_instr'][live]):  # one live run of steps per instruction number
    steps = np.flatnonzero(live & (priv['n_instr'] == k))
    out[steps] = decode(setter_text[steps[0]])
  return out


def to_episode(raw: dict,
               *,
               seed: int,
               episode_id: int,
               env_name: str,
               has_drum: bool,
               decode: Callable[[np.ndarray], str] | None = None,
               instr_timeout: int | None = None) -> tuple[dict, bool]:
  """Trim one raw rollout at done and build the RLDS episode dict; returns (episode, expert_ok).

  expert_ok: every instruction was judged a success, except that the last one may be cut off by
  the episode's end before `instr_timeout` steps (unfinished, not failed; `instr_cut` says so).
  """
  decode = decode or text_lib.decode
  L = _episode_length(raw['post']['done'])
  st = jax.tree.map(lambda x: x[:L], {k: raw[k] for k in ('observation', 'action', 'privileged')})
  post = jax.tree.map(lambda x: x[:L], raw['post'])
  # Instructions: instruction i is given by the env step where n_instr first reaches i + 1.
  n_instr, n_succ = post['n_instr'], post['n_success']
  total = int(n_instr[-1]) if L else 0
  starts = np.array([int(np.argmax(n_instr >= i + 1)) for i in range(total)], np.int64)
  ends = np.append(starts[1:], L)
  inc = np.diff(np.concatenate([[st['privileged']['n_success'][0]], n_succ])) > 0
  # A success on step u belongs to the instruction current before that step.
  pre_instr = st['privileged']['n_instr']
  succ, took = [], []
  for i, (s, e) in enumerate(zip(starts, ends)):
    hits = np.flatnonzero(inc & (pre_instr == i + 1))
    succ.append(hits.size > 0)
    took.append(int(hits[0] - s) if hits.size else int(e - s))
  prompt_ids = post['prompt'][starts].astype(np.int32) if total else np.zeros((0,), np.int32)
  # Utterances: the setter's text changes (it is sticky); the solver speaks when text_noop == 0.
  txt = st['observation']['text']
  changed = np.any(txt != np.concatenate([np.zeros_like(txt[:1]), txt[:-1]]),
                   axis=-1) & (txt != 0).any(-1)
  setter_t = np.flatnonzero(changed)
  solver_t = np.flatnonzero(st['action']['text_noop'] == 0)
  cut = np.zeros((total,), bool)
  if total and not succ[-1] and instr_timeout is not None and L - starts[-1] < instr_timeout:
    cut[-1] = True
  ok = bool(L) and all(sc or c for sc, c in zip(succ, cut))
  flags = np.zeros((L,), bool)
  meta = {
      'seed':
          np.int64(seed),
      'episode_id':
          np.int64(episode_id),
      'env':
          env_name,
      'num_steps':
          np.int32(L),
      'prompt_ids':
          prompt_ids,
      'prompts':
          np.array([text_lib.prompt_name(int(p)) for p in prompt_ids], dtype=object),
      'instr_success':
          np.array(succ, bool),
      'instr_cut':
          cut,
      'instr_steps':
          np.array(took, np.int32),
      'setter_utterances':
          np.array([decode(txt[t]) for t in setter_t], dtype=object),
      'setter_utterance_steps':
          setter_t.astype(np.int32),
      'solver_utterances':
          np.array([decode(st['action']['text'][t]) for t in solver_t], dtype=object),
      'solver_utterance_steps':
          solver_t.astype(np.int32),
      'idle_steps':
          np.int32(_is_idle(st['action']).sum()),
      'has_drum':
          np.bool_(has_drum),
  }
  st['is_first'] = flags.copy()
  st['is_last'] = flags.copy()
  st['is_terminal'] = flags.copy()  # time-limit ends: never terminal
  if L:
    st['is_first'][0] = True
    st['is_last'][-1] = True
  st['reward'] = np.asarray(post['reward'], np.float32)
  st['discount'] = (1 - st['is_terminal']).astype(np.float32)
  st['language_instruction'] = language_instructions(st['privileged'], txt, decode)
  return {'steps': st, 'episode_metadata': meta}, ok


def rollout_episodes(rollout: Rollout,
                     seed: int,
                     episode_ids: Sequence[int],
                     *,
                     env_name: str,
                     decode=None,
                     run: Callable | None = None) -> list[tuple[dict, bool]]:
  """Run the ids in batches of rollout.batch_size (the last batch padded with extra ids).

  `run(keys) -> (raw episodes, has_drum)` rolls out one batch (default `rollout.run`)."""
  run = rollout.run if run is None else run
  out = []
  ids = list(episode_ids)
  B = rollout.batch_size
  for i in range(0, len(ids), B):
    part = ids[i:i + B]
    pad = part + [part[-1] + 1 + j for j in range(B - len(part))]
    keys = jax.vmap(functools.partial(episode_key, seed))(jnp.asarray(pad, jnp.uint32))
    raws, drum = run(keys)
    for j, eid in enumerate(part):
      out.append(
          to_episode(raws[j],
                     seed=seed,
                     episode_id=eid,
                     env_name=env_name,
                     has_drum=bool(drum[j]),
                     decode=decode,
                     instr_timeout=rollout.env.cfg.instr_timeout))
  return out
