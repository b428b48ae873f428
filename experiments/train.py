"""Stage 2: train the agent on the run's demonstrations (disk) or on the expert stream.

  python -m experiments.train --config experiments/configs/mia.py:tiny --workdir runs/tiny
  python -m experiments.train --workdir runs/tiny          # resume a killed run

Checkpoints go to WORKDIR/ckpt, metrics to WORKDIR/metrics.jsonl and TensorBoard WORKDIR/tb.
`--stop_at N` trains up to step N only and checkpoints there; `--time_limit S` stops and
checkpoints after S seconds of wall time (chained device calls of fixed length: rerun to go on).
`--config.train.probe_every=N` scores the agent closed loop on `train.probes` every N steps
(`probe/<name>` in metrics.jsonl; experiments.publish plots it as the learning curve).
"""
from __future__ import annotations

import os
import sys

import jax
import numpy as np
from absl import flags

from experiments import common


def _disk_batches(cfg, path: str, seed: int, fraction: float = 1.0, extra: tuple[str, ...] = ()):
  """`make(start_step)` of the disk loader over `path` (its base episodes, `data.fraction` of
  them) plus every episode of the sets in `extra` (DAgger rounds)."""
  from playhouse_mjx.datasets import loader, splits, writer
  table = writer.episode_table(path)
  idx = splits.fraction(splits.base(table)
                        if not (cfg.env.enable_drum or cfg.env.enable_clear) else range(len(table)),
                        fraction,
                        seed=cfg.data.seed)
  if len(idx) == 0:
    raise common.UsageError(f'error: no episodes selected from {path} (data.fraction={fraction})')
  n_extra = sum(len(writer.episode_table(p)) for p in extra)
  idx = np.concatenate([idx, len(table) + np.arange(n_extra)]).astype(np.int64)
  source = [path, *extra] if extra else path

  def make(start_step: int):
    return loader.Loader(source,
                         batch_size=cfg.train.batch_size,
                         seq_len=cfg.train.unroll,
                         seed=seed,
                         episodes=idx,
                         start_step=start_step,
                         cache_mb=float(cfg.data.cache_mb),
                         offsets=cfg.data.window_offsets)

  return make


def _stream_batches(cfg, seed: int):
  from playhouse_mjx import env as env_lib
  from playhouse_mjx import expert as expert_lib
  from playhouse_mjx.datasets import stream as stream_lib
  ecfg = common.playhouse_config(cfg)
  ecfg.render_every_step = False
  env = env_lib.Playhouse(ecfg)
  n_proc = jax.process_count()  # each process streams its own rows of the global batch
  if cfg.train.batch_size % n_proc:
    raise common.UsageError(
        f'error: train.batch_size={cfg.train.batch_size} must be a multiple of the '
        f'{n_proc} processes (each streams batch_size / processes rows)')
  st = stream_lib.Stream(env,
                         expert_lib.Expert(ecfg),
                         cfg.train.batch_size // n_proc,
                         cfg.train.unroll,
                         offsets=cfg.data.window_offsets)

  def make(start_step: int):
    # The stream is unlimited i.i.d. play: a resumed run continues with fresh envs seeded by the
    # step (not the exact envs of the killed run, which were never saved). Processes > 0 fold in
    # their index: distinct envs per process (one process keeps its old keys).
    key = jax.random.fold_in(jax.random.key(seed), start_step)
    if jax.process_index():
      key = jax.random.fold_in(key, jax.process_index())
    ss = st.init(key)
    while True:
      batch, ss = st.next(ss)
      yield batch

  return make


def probe_fn(cfg):
  """params -> {'probe/<name>': success, 'probe/mean', 'probe/<name>/<phase>': value}:
  `train.probe_episodes` closed-loop episodes of each of `train.probes` (decoded as `eval.decoding`,
  the same episodes every time: one key), for the learning curve during training; the phases
  (`playhouse_mjx.phases`: how far the episodes got, e.g. `probe/lift/grabbed`) say where the agent
  fails. `probe/mean` averages the successes only. Envs and rollouts compile on the first call
  only."""
  import numpy as np
  from experiments.evaluate import agent_policy
  from playhouse_mjx import evaluate as ev
  t, n = cfg.train, int(cfg.train.probe_episodes)
  policy, cache = agent_policy(cfg, None), {}
  key, ecfg = jax.random.key(int(cfg.eval.seed)), common.playhouse_config(cfg)

  def fn(params):
    # The trainer's parameters are replicated over its mesh: one local copy drives the rollouts.
    local = jax.tree.map(lambda x: np.asarray(x.addressable_data(0)), params)
    res = ev.evaluate(policy.bind(local),
                      tuple(t.probes),
                      n,
                      key,
                      min(int(cfg.eval.batch_size), n),
                      ecfg,
                      progress=False,
                      cache=cache,
                      compiler_options=ev.cpu_compiler_options(cfg.xla_cpu_opt_level))
    out = {f'probe/{p}': r['success'] for p, r in res.items()}
    out['probe/mean'] = sum(out.values()) / len(out)
    out.update({f'probe/{p}/{k}': v for p, r in res.items() for k, v in r['phases'].items()})
    return out

  return fn


def _check_set(path: str, workdir: str) -> None:
  """A damaged data set stops the run before training, naming each damaged shard and the mend.
  Sets up to verify.FULL_READ_MB are read in full (checksums); bigger ones are checked for
  missing and cut shards only (`experiments.generate --verify` reads those in full)."""
  from playhouse_mjx.datasets import verify, writer
  try:
    full = verify.set_bytes(path) <= verify.FULL_READ_MB * 2**20
    damaged = verify.check(path, read=full)
  except writer.DatasetError as e:
    raise common.UsageError(f'error: {e}') from None
  if damaged:
    raise common.UsageError(
        f'error: the data set {path} is damaged:\n{verify.describe(damaged)}\nmend it '
        f'(only these shards are written again, the same episodes): `python -m '
        f'experiments.generate --workdir {workdir} --verify`')


def run(cfg,
        workdir: str,
        stop_at: int | None = None,
        time_limit: float | None = None,
        extra_train_dirs: tuple[str, ...] = ()) -> dict:
  """Train (or resume) the run; `extra_train_dirs`: more data sets to train on beside the run's
  own (experiments.dagger's rounds)."""
  from mia_jax import trainer
  timed = [k for k in ('expert_press_on_frame', 'expert_aim_per_frame') if cfg.env[k]]
  if timed and cfg.data.window_offsets:
    print(
        f'warning: env.{timed[0]} times the expert to frames on steps t % 8 == 0, but '
        'data.window_offsets=True starts each window at a random step, so the agent sees those '
        'frames only 1 window in 8; pass --config.data.window_offsets=False',
        file=sys.stderr)
  if cfg.data.source == 'disk':
    train_dir, val_dir = common.data_dirs(cfg, workdir)
    for p in (train_dir, val_dir):
      if not os.path.isdir(p):
        raise common.UsageError(f'error: no dataset at {p}; run `python -m experiments.generate '
                                f'--workdir {workdir}` first (or experiments.run, which chains it)')
      _check_set(p, workdir)
    make = _disk_batches(cfg, train_dir, cfg.data.seed, cfg.data.fraction, tuple(extra_train_dirs))
    make_val = _disk_batches(cfg, val_dir, cfg.data.seed + 1)
  else:
    make = _stream_batches(cfg, cfg.data.seed)
    # Validation: a second stream with its own seed, restarted at the same key every time, so each
    # validation scores the same held-out episodes (never seen in training: the train seeds differ).
    make_val = _stream_batches(cfg, cfg.data.seed + 1_000_003)
  from mia_jax.checkpoint import NoIntactCheckpoint
  try:
    _, summary = trainer.train(cfg,
                               workdir,
                               make,
                               make_val,
                               stop_at=stop_at,
                               time_limit_s=time_limit,
                               probe_fn=probe_fn(cfg) if cfg.train.probe_every else None)
  except NoIntactCheckpoint as e:
    raise SystemExit(f'error: {e}') from None
  return summary


if __name__ == '__main__':
  flags.DEFINE_integer('stop_at', None, 'Stop (and checkpoint) at this step.')
  flags.DEFINE_float('time_limit', None, 'Stop (and checkpoint) after this many seconds.')
  common.launch(run, {'stop_at': 'stop_at', 'time_limit': 'time_limit'})
