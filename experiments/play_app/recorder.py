"""Sessions on disk: RLDS/TFDS episodes, a judgements file, and Wilson-interval summaries.

Layout of one session, `OUT/<session id>/`:
  session.json        mode, env, solver, checkpoint, start time
  episodes/           a `mia_playhouse` TFDS dataset (RLDS layout, ArrayRecord, one shard per
                      episode), readable by `datasets.writer.open_dataset` and the training
                      `Loader`, so human sessions mix into training like generated data
  judgements.jsonl    one JSON line per interaction the human setter marked (appended and fsynced
                      at once, so a dropped connection loses nothing already marked)
`summarize(OUT)` reads every session's judgements: success rate per prompt kind with Wilson 95%
intervals (the page `/summary` shows it).
"""
from __future__ import annotations

import glob
import json
import os
import time

import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.evaluate import wilson  # the probe evaluator's 95% interval, one copy

JUDGEMENTS = 'judgements.jsonl'
EPISODES = 'episodes'


def privileged(state, xp=np) -> dict:
  """The per-step privileged dict of the dataset format (datasets/features.PRIVILEGED_SPEC).

  `xp` is numpy (host) or jax.numpy (inside the play server's jitted tick).
  """
  s, g = state.solver, state.game
  return {
      'solver_pos': xp.asarray(s.pos, xp.float32),
      'solver_yaw': xp.asarray(s.yaw, xp.float32),
      'solver_pitch': xp.asarray(s.pitch, xp.float32),
      'held': xp.asarray(s.held, xp.int32),
      'prompt': xp.asarray(g.prompt, xp.int32),
      'n_instr': xp.asarray(g.n_instr, xp.int32),
      'n_success': xp.asarray(g.n_success, xp.int32),
      'success': xp.asarray(g.success, bool),
      'reward': xp.asarray(state.reward, xp.float32)
  }


def step_record(state, action: dict, nxt, xp=np) -> dict:
  """One RLDS step: the observation before acting, the action, the privileged state, what followed.

  Same `xp` rule as `privileged`: the live server builds it inside its jitted tick, so one
  device-to-host copy per step brings back everything the recorder needs.
  """
  return {
      'observation': {
          'rgb': xp.asarray(state.obs['rgb'], xp.uint8),
          'text': xp.asarray(state.obs['text'], xp.int32)
      },
      'action': {
          k: xp.asarray(action[k], xp.int32) for k in specs.ACTION_SPEC
      },
      'privileged': privileged(state, xp),
      'post': {
          'done': xp.asarray(nxt.done, bool),
          'n_instr': xp.asarray(nxt.game.n_instr, xp.int32),
          'n_success': xp.asarray(nxt.game.n_success, xp.int32),
          'prompt': xp.asarray(nxt.game.prompt, xp.int32),
          'reward': xp.asarray(nxt.reward, xp.float32)
      }
  }


RECORD_KEYS = ('observation', 'action', 'privileged', 'post')


def _fsync_write(path: str, text: str, mode: str = 'w') -> None:
  with open(path, mode) as f:
    f.write(text)
    f.flush()
    os.fsync(f.fileno())


class SessionRecorder:
  """Everything one session writes. Steps are buffered per episode and written on `end_episode`."""

  def __init__(self, out_dir: str, session_id: str, info: dict):
    self.dir = os.path.join(out_dir, session_id)
    self.session_id = session_id
    os.makedirs(os.path.join(self.dir, EPISODES), exist_ok=True)
    _fsync_write(os.path.join(self.dir, 'session.json'),
                 json.dumps(dict(info, session=session_id, started=time.time()), indent=1))
    self.steps: list[dict] = []
    self.shards: list[dict] = []  # per saved episode: episodes, bytes, summary
    self.episode_index = 0

  # --- steps ----------------------------------------------------------------------------------
  def add_step(self, state, action: dict, nxt) -> None:
    """Record one RLDS step from (state, action, next state) (host side, `step_record`)."""
    self.steps.append(step_record(state, action, nxt))

  def add_record(self, record: dict) -> None:
    """Record one step already built by `step_record` and copied to the host (numpy leaves)."""
    self.steps.append({k: record[k] for k in RECORD_KEYS})

  @property
  def num_steps(self) -> int:
    return len(self.steps)

  def end_episode(self, *, seed: int, env_name: str, has_drum: bool = False) -> str | None:
    """Write the buffered steps as one episode shard and refresh the dataset's metadata."""
    taken = self.take_episode()
    if taken is None:
      return None
    return self.write_episode(*taken, seed=seed, env_name=env_name, has_drum=has_drum)

  def take_episode(self) -> tuple[list, int] | None:
    """Hand over the buffered steps with their episode index; the next episode records at once.

    The live server writes them with `write_episode` in a writer thread (serialising an episode
    takes 0.5 s at 600 steps, ~3 s at 4,500: too long for the 15 Hz loop). None if no steps.
    """
    if not self.steps:
      return None
    steps, self.steps = self.steps, []
    index, self.episode_index = self.episode_index, self.episode_index + 1
    return steps, index

  def write_episode(self,
                    steps: list,
                    index: int,
                    *,
                    seed: int,
                    env_name: str,
                    has_drum: bool = False) -> str:
    """One taken episode as a shard (call in `take_episode` order, from one thread at a time)."""
    from playhouse_mjx.datasets import features as feat  # pylint: disable=g-import-not-at-top
    from playhouse_mjx.datasets import rollout, stats, writer  # pylint: disable=g-import-not-at-top
    raw = {k: _stack([s[k] for s in steps]) for k in ('observation', 'action', 'privileged', 'post')}
    raw['post']['done'][-1] = True  # the episode ends here (time limit, or the session stopped)
    ep, _ = rollout.to_episode(raw,
                               seed=seed,
                               episode_id=index,
                               env_name=env_name,
                               has_drum=has_drum)
    record = feat.episode_features().serialize_example(ep)
    ddir = os.path.join(self.dir, EPISODES)
    n = len(self.shards) + 1
    for j in range(n - 1):  # shard names carry the shard count: rename the earlier ones
      old = os.path.join(ddir, writer.shard_name(j, n - 1))
      if os.path.exists(old):
        os.replace(old, os.path.join(ddir, writer.shard_name(j, n)))
    path = os.path.join(ddir, writer.shard_name(n - 1, n))
    writer.write_records(path, [record])
    self.shards.append({
        'episodes': 1,
        'dropped': 0,
        'bytes': os.path.getsize(path),
        'episode_ids': [index],
        'summaries': [stats.episode_summary(ep['episode_metadata'])]
    })
    prog = {
        'version': feat.VERSION,
        'args': {
            'session': self.session_id,
            'env': env_name,
            'seed': seed
        },
        'shards': {
            str(j): s for j, s in enumerate(self.shards)
        }
    }
    writer.write_json(os.path.join(ddir, writer.PROGRESS), prog)
    writer.write_info(ddir, [1] * n,
                      sum(s['bytes'] for s in self.shards),
                      description=f'MIA Playhouse human session {self.session_id}')
    return path

  # --- judgements -----------------------------------------------------------------------------
  def add_judgement(self, row: dict) -> None:
    _fsync_write(os.path.join(self.dir, JUDGEMENTS), json.dumps(row, sort_keys=True) + '\n', 'a')


def _stack(rows):
  if isinstance(rows[0], dict):
    return {k: _stack([r[k] for r in rows]) for k in rows[0]}
  return np.stack(rows)


def read_judgements(out_dir: str) -> list[dict]:
  from experiments.common import read_jsonl  # pylint: disable=g-import-not-at-top
  rows = []
  for path in sorted(glob.glob(os.path.join(out_dir, '*', JUDGEMENTS))):
    rows += read_jsonl(path)
  return rows


def summarize(out_dir: str) -> dict:
  """{'rows': [{kind, n, success, rate, lo, hi}], 'total': {...}} over every judged interaction."""
  rows = [r for r in read_judgements(out_dir) if r.get('human') in ('success', 'failure')]
  kinds = sorted({r.get('kind', 'other') for r in rows})
  out = []
  for k in kinds + ['all']:
    sel = [r for r in rows if k == 'all' or r.get('kind', 'other') == k]
    n, s = len(sel), sum(r['human'] == 'success' for r in sel)
    lo, hi = wilson(s, n)
    out.append({
        'kind':
            k,
        'n':
            n,
        'success':
            s,
        'rate':
            s / n if n else 0.0,
        'lo':
            lo,
        'hi':
            hi,
        'scripted_agree':
            sum(bool(r.get('scripted_success')) == (r['human'] == 'success') for r in sel)
    })
  return {'rows': out, 'sessions': len(glob.glob(os.path.join(out_dir, '*', 'session.json')))}
