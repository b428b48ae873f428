"""Stage 2b: DAgger rounds after training: the agent drives, the scripted expert labels, train on both.

  python -m experiments.train --config experiments/configs/mia.py:playroom --workdir runs/pr \
      --config.dagger.rounds=3 --stop_at 5000
  python -m experiments.dagger --workdir runs/pr          # rounds 0..2, then evaluate as usual
  # or all in one: BC to train.steps - 3 * dagger.steps, the rounds, the evaluation
  python -m experiments.run --config experiments/configs/mia.py:playroom --workdir runs/pr \
      --config.dagger.rounds=3

Each round r (`cfg.dagger`): roll the latest checkpoint's agent out for `dagger.episodes` episodes of
the run's house (decoded as `eval.decoding`; `dagger.beta` of the macro steps driven by the expert
instead), the expert labelling every state visited (`playhouse_mjx.datasets.dagger`), written to
WORKDIR/dagger/round_r as a data set of the usual format; then train `dagger.steps` more steps on
the run's training set plus rounds 0..r. Round r's episodes use ids from r * 1,000,000 (seed
`data.seed`), so no round repeats another's houses. A killed run resumes where it stopped (a
finished round's set is kept; training resumes from its checkpoint). The cosine schedule runs
over `train.steps`: set it to cover the rounds' steps.
"""
from __future__ import annotations

import json
import os

import jax

from experiments import common

ROUND_IDS = 1_000_000  # episode ids of round r: r * ROUND_IDS + i


class AgentDriver:
  """The run's agent as a `DaggerRollout` driver: one observation -> 8 action sets + utterance."""

  def __init__(self, cfg):
    import mia_jax
    from experiments.evaluate import decoding
    init_carry, act = mia_jax.make_actor(cfg)
    greedy, temperature = decoding(cfg.eval)
    self._carry = lambda: jax.tree.map(lambda x: x[0], init_carry(1))
    self._act = lambda p, c, o, k: act(p, c, o, k, greedy, temperature)

  def init(self, key):
    del key
    return self._carry()

  def act(self, params, carry, obs, key):
    return self._act(params, carry, obs, key)


def round_dirs(cfg, workdir: str) -> list[str]:
  return [os.path.join(workdir, 'dagger', f'round_{r}') for r in range(int(cfg.dagger.rounds))]


def _finished(path: str) -> bool:
  return os.path.exists(os.path.join(path, 'dataset_info.json'))


def write_round(cfg, workdir: str, r: int, env_factory=None, expert_factory=None) -> dict:
  """Round r's data set (resumable, as experiments.generate): the latest checkpoint drives."""
  from experiments.evaluate import load_params
  from playhouse_mjx import config as config_lib
  from playhouse_mjx import evaluate as ev
  from playhouse_mjx.datasets import dagger, writer
  g = cfg.dagger
  ecfg = common.playhouse_config(cfg)
  if env_factory is None:
    from playhouse_mjx.env import Playhouse as env_factory  # pylint: disable=g-import-not-at-top
  if expert_factory is None:
    from playhouse_mjx.expert import Expert as expert_factory  # pylint: disable=g-import-not-at-top
  env, expert = env_factory(ecfg), expert_factory(ecfg)
  params, step = load_params(cfg, workdir)
  ro = dagger.DaggerRollout(env,
                            expert,
                            AgentDriver(cfg),
                            int(g.batch),
                            chunk=min(128, -(-ecfg.episode_steps // 8) * 8),
                            beta=float(g.beta),
                            compiler_options=ev.cpu_compiler_options(cfg.xla_cpu_opt_level))
  seed, name = int(cfg.data.seed), config_lib.house_name(ecfg)
  gen = lambda ids: dagger.dagger_episodes(
      ro, params, seed, [r * ROUND_IDS + i for i in ids], env_name=name)
  out = round_dirs(cfg, workdir)[r]
  os.makedirs(os.path.dirname(out), exist_ok=True)
  try:
    table = writer.write_dataset(out,
                                 gen,
                                 num_episodes=int(g.episodes),
                                 shard_size=int(g.batch),
                                 batch_size=int(g.batch),
                                 args={
                                     'seed': seed,
                                     'env': name,
                                     'dagger_round': r,
                                     'driver_step': step,
                                     'beta': float(g.beta)
                                 },
                                 file_formats=tuple(cfg.data.file_formats))
  except writer.DatasetError as e:  # e.g. an unfinished round written by an older version
    raise common.UsageError(f'error: DAgger round {r}: {e}') from None
  return {'round': r, 'driver_step': step, 'episodes': table['episodes'], 'hours': table['hours']}


def run(cfg, workdir: str, env_factory=None, expert_factory=None) -> dict:
  from experiments import train as train_lib
  from experiments.evaluate import checkpoint_steps
  g = cfg.dagger
  if int(g.rounds) < 1:
    raise common.UsageError(
        'error: dagger.rounds is 0; pass --config.dagger.rounds=N (and train first)')
  if cfg.data.source != 'disk':
    raise common.UsageError("error: DAgger trains on disk data sets: data.source must be 'disk'")
  if jax.process_count() > 1:
    raise common.UsageError(
        'error: experiments.dagger runs in one process (its rounds write data sets)')
  log_path = os.path.join(workdir, 'dagger', 'rounds.json')
  log = {'first_step': None, 'rounds': []}
  if os.path.exists(log_path):
    with open(log_path) as f:
      log = json.load(f)
  if log['first_step'] is None:
    log['first_step'] = checkpoint_steps(cfg, workdir)[-1]  # no checkpoint: a clear error there
  dirs = round_dirs(cfg, workdir)
  for r in range(int(g.rounds)):
    target = log['first_step'] + (r + 1) * int(g.steps)
    if target > int(cfg.train.steps):
      raise common.UsageError(
          f'error: DAgger round {r} would train to step {target}, past train.steps '
          f'= {cfg.train.steps}; raise train.steps (the schedule\'s length)')
    if not _finished(dirs[r]):
      info = write_round(cfg, workdir, r, env_factory, expert_factory)
      log['rounds'].append(info)
      with open(log_path + '.tmp', 'w') as f:
        json.dump(log, f, indent=1)
      os.replace(log_path + '.tmp', log_path)
      print(f"DAgger round {r}: {info['episodes']} episodes ({info['hours']:.2f} h) driven by "
            f"step {info['driver_step']}")
    summary = train_lib.run(cfg, workdir, stop_at=target, extra_train_dirs=tuple(dirs[:r + 1]))
    if summary.get('stopped', 'done') != 'done':
      return summary
  return {'rounds': int(g.rounds), 'end_step': log['first_step'] + int(g.rounds) * int(g.steps)}


if __name__ == '__main__':
  common.launch(run)
