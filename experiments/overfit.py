"""Overfit and replay: the action path from the expert's demonstrations to the agent's actions.

  python -m experiments.overfit --config experiments/configs/mia.py:overfit --workdir runs/overfit

Trains the agent on a handful of whole expert episodes (each one window from its first step,
macro steps aligned with the episode, as the evaluation acts), with the training step the real
runs use, until every head's teacher-forced accuracy on them reaches `overfit.target_acc`. Then
replays the agent closed loop with greedy decoding in the same houses (same reset keys, so the
same house, setter and instruction draws), through `evaluate.AgentPolicy` (the actor, macro
steps), and compares: instructions solved against the expert's, and the first
`overfit.compare_macro` macro steps' actions against the expert's, field by field. With
`eval.decoding='sample'` it also replays sampling at `eval.temperature`, for comparison.

A faithful pipeline memorises and replays; a shortfall points at the stage that breaks (labels
out of step with frames, the actor decoding other than the training forward, the evaluation's
macro-step timing). Writes WORKDIR/overfit.json and prints it.
"""
from __future__ import annotations

import json
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import tqdm

from experiments import common

FRAME_TOL = 2  # two compiled programs may render a pixel 1-2 / 255 apart: not a difference
HEADS = ('move_noop', 'move', 'look', 'rotate', 'push_pull', 'grab', 'text_noop', 'text')


def demo_batch(env, expert, key, episodes: int):
  """Whole expert episodes as one training batch [E, K] (K = episode_steps / 8), plus
  (reset keys [E], the expert's final game state). Uses the training stream's own code (no
  start offset), so labels are built exactly as in training."""
  from playhouse_mjx import specs
  from playhouse_mjx.datasets import stream as stream_lib
  k = int(env.cfg.episode_steps) // specs.MACRO
  st = stream_lib.Stream(env, expert, episodes, k, offsets=False, stagger=False)
  ss = st.init(key)
  reset_keys = jax.vmap(lambda kk: jax.random.split(kk, 3)[1])(ss.key)  # Stream._new_episode's
  batch, ss = st.next(ss)
  return batch, reset_keys, ss.env.game


def base_rates(batch) -> dict:
  """Share of the most common label on each head's mask (the majority-class accuracy)."""
  from mia_jax import losses
  from playhouse_mjx import specs
  act = {k: np.asarray(v) for k, v in batch['action'].items()}
  m = np.asarray(batch['mask'])
  sub = np.broadcast_to(m[:, :, None], act['move_noop'].shape)
  moving = sub & (act['move_noop'] == 0)
  labels = {
      'move_noop': (act['move_noop'], sub),
      'grab': (act['grab'], moving),
      'move': (act['move'], moving[..., None]),
      'look': (act['look'], moving[..., None]),
      'rotate': (np.asarray(specs.ternary_digits(act['rotate'])), moving[..., None, None]),
      'push_pull': (np.asarray(specs.ternary_digits(act['push_pull'])), moving[..., None]),
      'text_noop': (act['text_noop'], m)
  }
  speaking = m & (act['text_noop'] == 0)
  tmask = np.asarray(losses.text_token_mask(jnp.asarray(act['text']))) & speaking[..., None]
  labels['text'] = (act['text'], tmask)
  out = {}
  for h, (y, w) in labels.items():
    w = np.broadcast_to(w, y.shape)
    # Per position of a multi-field head (x/y, digit), as the accuracy metric averages them.
    vals = y[w]
    out[h] = float(np.bincount(vals.ravel()).max() /
                   max(vals.size, 1)) if vals.size else float('nan')
  return out


def replay(env, reset_keys, n_macro: int, macro_actions, carry, key):
  """Closed-loop rollout from the reset keys: `macro_actions(states, carry, key) -> (actions with
  a leading axis of 8 per field, carry)` (e.g. `evaluate.AgentPolicy.macro_actions`) drives
  `env.macro_step`, as the evaluation does -> (actions [E, n, 8, ...], observed frames
  u8[E, n, 72, 96, 3], final game)."""

  @jax.jit
  def run(carry, key):

    def body(sc, k):
      s, c = sc
      full, c = macro_actions(s, c, k)
      return (jax.vmap(env.macro_step)(s, full), c), (full, s.obs['rgb'])

    states = jax.vmap(env.reset)(reset_keys)
    (states, _), (acts, rgb) = jax.lax.scan(body, (states, carry), jax.random.split(key, n_macro))
    swap = lambda x: jnp.swapaxes(x, 0, 1)
    return states.game, jax.tree.map(swap, acts), swap(rgb)

  game, acts, rgb = run(carry, key)
  return acts, rgb, game


def recorded_actions(batch):
  """`macro_actions` that plays back a batch's recorded actions (carry = macro step index): the
  demonstrations replayed open loop through the evaluation's path."""
  from playhouse_mjx import specs
  act = jax.tree.map(jnp.asarray, batch['action'])

  def macro_actions(states, k, key):
    del states, key
    full = {n: act[n][:, k] for n in specs.MOVEMENT_KEYS}
    first = (jnp.arange(specs.MACRO) == 0)[None]
    full['text'] = jnp.where(first[..., None], act['text'][:, k][:, None, :], 0)
    full['text_noop'] = jnp.where(first, act['text_noop'][:, k][:, None], 1)
    return full, k + 1

  return macro_actions, jnp.int32(0)


def compare(agent_acts, agent_rgb, batch, n: int) -> dict:
  """Agent (closed loop) against expert over the first n macro steps: per field the share of
  equal values where the field acts (movement fields other than move_noop only on env steps
  where the expert moved: a no-op step ignores them), and per episode the first macro step whose
  frame differs by more than FRAME_TOL and the first whose actions differ (frames first = the
  env diverged; actions first = the policy did, on the frame the expert saw)."""
  from playhouse_mjx import specs
  a = {k: np.asarray(v)[:, :n] for k, v in agent_acts.items()}
  e = {k: np.asarray(v)[:, :n] for k, v in batch['action'].items()}
  moving = e['move_noop'] == 0  # [E, n, 8]
  out, differs = {}, np.zeros(moving.shape[:2], bool)
  for name in specs.MOVEMENT_KEYS:
    eq = a[name] == e[name]
    eq = eq.reshape(eq.shape[:3] + (-1,)).all(-1)
    w = np.ones_like(moving) if name == 'move_noop' else moving
    out[name] = float(eq[w].mean()) if w.any() else None
    differs |= (~eq & w).any(-1)
  for name, eq in (('text_noop', a['text_noop'][:, :, 0] == e['text_noop']),
                   ('text', (a['text'][:, :, 0] == e['text']).all(-1))):
    out[name] = float(eq.mean())
    differs |= ~eq
  frame_diff = np.abs(
      np.asarray(agent_rgb[:, :n], np.int32) -
      np.asarray(batch['obs']['rgb'][:, :n], np.int32)).reshape(differs.shape + (-1,)).max(-1)
  first = lambda m: [int(np.argmax(r)) if r.any() else None for r in m]
  out['first_action_diff'] = first(differs)
  out['first_frame_diff'] = first(frame_diff > FRAME_TOL)
  out['frame_max_diff'] = [int(v) for v in frame_diff.max(-1)]
  return out


def run(cfg, workdir: str) -> dict:
  import mia_jax
  from playhouse_mjx import env as env_lib
  from playhouse_mjx import expert as expert_lib
  o = cfg.overfit
  os.makedirs(workdir, exist_ok=True)
  ecfg = common.playhouse_config(cfg)
  ecfg.render_every_step = False
  env = env_lib.Playhouse(ecfg)
  expert = expert_lib.Expert(ecfg)
  key = jax.random.key(cfg.data.seed)
  t0 = time.time()
  say = lambda text: print(f'[overfit] {text}', flush=True) if o.progress else None
  say(f'recording {int(o.episodes)} expert episodes (compiles the env and the expert first: '
      'minutes on a CPU) ...')
  batch, reset_keys, expert_game = demo_batch(env, expert, key, int(o.episodes))
  batch = jax.device_get(batch)
  say(f'recorded in {time.time() - t0:.0f} s; compiling the train step ...')
  res = {
      'episodes': int(o.episodes),
      'macro_steps': int(batch['mask'].sum()),
      'base_rate': base_rates(batch),
      'generate_s': round(time.time() - t0, 1)
  }

  # Heads with no label in these episodes (e.g. no question asked: no text) are not scored.
  heads = [h for h in HEADS if not math.isnan(res['base_rate'][h])]
  # Train on the fixed batch: every step sees every macro step of every episode.
  cfg.train.batch_size = int(o.episodes)
  cfg.train.unroll = int(batch['mask'].shape[1])
  state = mia_jax.create_train_state(cfg, jax.random.key(cfg.train.seed))
  step = jax.jit(mia_jax.make_train_step(cfg, None), donate_argnums=0)
  evals = jax.jit(mia_jax.make_eval_step(cfg, None))
  dbatch = jax.device_put(batch)
  history, acc = [], {}
  t0 = time.time()
  bar = tqdm.trange(int(cfg.train.steps), desc='overfit', disable=not o.progress)
  for i in bar:
    state, m = step(state, dbatch)
    if (i + 1) % int(o.check_every) == 0 or i + 1 == cfg.train.steps:
      m = jax.device_get(evals(state.params, dbatch))
      acc = {h: float(m[f'acc/{h}']) for h in heads}
      history.append({'step': i + 1, 'loss': float(m['loss/total']), **acc})
      bar.set_postfix(loss=f"{float(m['loss/total']):.3f}", worst=f'{min(acc.values()):.3f}')
      if o.progress:
        print(f'step {i + 1}: loss {float(m["loss/total"]):.3f} ' +
              ' '.join(f'{h} {v:.3f}' for h, v in acc.items()),
              flush=True)
      if min(acc.values()) >= o.target_acc:
        break
  res.update({
      'train_steps': int(state.step),
      'train_s': round(time.time() - t0, 1),
      'acc': acc,
      'history': history,
      'memorised': bool(acc) and min(acc.values()) >= o.target_acc
  })

  # Closed loop in the same houses with the same setter draws: greedy (the check), then with
  # the decoding the evaluation is configured with, if that differs (for comparison).
  from experiments.evaluate import agent_policy
  k = int(batch['mask'].shape[1])
  ex_succ = np.asarray(expert_game.n_success)
  res['replay'] = {}
  for decoding in dict.fromkeys(('greedy', cfg.eval.decoding)):
    c = cfg.copy_and_resolve_references()
    c.eval.decoding = decoding
    policy = agent_policy(c, state.params)
    carry = policy.init(jax.random.key(1), reset_keys.shape[0])
    acts, agent_rgb, agent_game = replay(env, reset_keys, k, policy.macro_actions, carry,
                                         jax.random.key(1))
    ag_succ = np.asarray(agent_game.n_success)
    res['replay'][decoding] = {
        'temperature': float(c.eval.temperature) if decoding == 'sample' else None,
        'expert_n_instr': np.asarray(expert_game.n_instr).tolist(),
        'expert_n_success': ex_succ.tolist(),
        'agent_n_instr': np.asarray(agent_game.n_instr).tolist(),
        'agent_n_success': ag_succ.tolist(),
        'success_ratio': float(ag_succ.sum() / max(ex_succ.sum(), 1)),
        'first_macro_equal': compare(acts, agent_rgb, batch, int(o.compare_macro)),
        'all_macro_equal': compare(acts, agent_rgb, batch, k)
    }
  res['base_rate'] = {h: (None if math.isnan(v) else v) for h, v in res['base_rate'].items()}
  with open(os.path.join(workdir, 'overfit.json'), 'w') as f:
    json.dump(res, f, indent=1)
  return res


if __name__ == '__main__':
  common.launch(run)
