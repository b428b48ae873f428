"""CLI: write an expert demonstration dataset (TFDS/RLDS, ArrayRecord + TFRecord) and its statistics.

  python -m playhouse_mjx.datasets.generate --out DIR --episodes N --env playroom|tiny|default \
      --seed S \
      [--shard-size M] [--drum] [--clear] [--batch B] [--episode-steps T] \
      [--file-formats array_record,tfrecord | array_record]

Rerunning the same command after a crash or Ctrl-C continues from the last finished shard.
`--env fake` uses the fake env/expert (tests, benchmarks of the writer alone).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ENVS = ('playroom', 'tiny', 'default', 'fake')  # the house presets (config.PRESETS) and the fake
FILE_FORMATS = ('array_record', 'tfrecord')  # writer.FILE_FORMATS (not imported: it loads TFDS)
JAX_CACHE = os.path.expanduser('~/.cache/playhouse_mjx/jax')


def make_config(env: str,
                drum: bool = False,
                clear: bool = False,
                episode_steps: int | None = None):
  import playhouse_mjx as ph
  if env not in ENVS:
    raise ValueError(f'--env must be one of {ENVS}, got {env!r}')
  cfg = ph.tiny_config() if env == 'fake' else ph.preset(env)
  cfg.enable_drum = bool(drum)
  cfg.enable_clear = bool(clear)
  if episode_steps is not None:
    if episode_steps < 8:
      raise ValueError(f'--episode-steps must be >= 8, got {episode_steps}')
    cfg.episode_steps = int(episode_steps)
  return cfg


def make_env_expert(env: str, cfg):
  """(env, expert) for a name: the real Playhouse + scripted expert, or the fakes."""
  if env == 'fake':
    from playhouse_mjx.datasets import fake
    return fake.FakeEnv(cfg), fake.FakeExpert
  from playhouse_mjx import env as env_lib
  from playhouse_mjx import expert
  return env_lib.Playhouse(cfg), expert.Expert(cfg)


def parse_args(argv=None):
  p = argparse.ArgumentParser(prog='python -m playhouse_mjx.datasets.generate',
                              description=__doc__.split('\n')[0])
  p.add_argument('--out', required=True, help='dataset directory (created; reused to resume)')
  p.add_argument('--episodes', type=int, required=True, help='episodes to keep (expert solved all)')
  p.add_argument('--env', default='tiny', choices=ENVS)
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--shard-size', type=int, default=16, help='episodes per shard')
  p.add_argument('--file-formats',
                 default=','.join(FILE_FORMATS),
                 help='comma-separated: array_record,tfrecord (tf.data reads the set too) or '
                 'array_record (less disk: the TFRecord copy is uncompressed)')
  p.add_argument('--drum', action='store_true', help='enable the drum (new-noun transfer data)')
  p.add_argument('--clear', action='store_true', help='enable the clear prompt (new-verb data)')
  p.add_argument('--batch', type=int, default=8, help='episodes rolled out in parallel')
  p.add_argument('--chunk', type=int, default=150, help='env steps per jitted scan chunk')
  p.add_argument('--episode-steps', type=int, default=None, help='override cfg.episode_steps')
  p.add_argument(
      '--jax-cache',
      default=JAX_CACHE,
      help="persistent XLA compilation cache (a resumed run skips the compile); '' = off")
  return p.parse_args(argv)


def main(argv=None) -> int:
  a = parse_args(argv)
  try:
    cfg = make_config(a.env, a.drum, a.clear, a.episode_steps)
  except ValueError as e:
    print(f'error: {e}', file=sys.stderr)
    return 2
  return generate(cfg,
                  a.out,
                  episodes=a.episodes,
                  seed=a.seed,
                  env_name=a.env,
                  batch=a.batch,
                  shard_size=a.shard_size,
                  chunk=a.chunk,
                  jax_cache=a.jax_cache,
                  file_formats=tuple(f.strip() for f in a.file_formats.split(',') if f.strip()))


def generate(cfg,
             out: str,
             *,
             episodes: int,
             seed: int,
             env_name: str,
             batch: int = 8,
             shard_size: int = 16,
             chunk: int = 150,
             jax_cache: str = JAX_CACHE,
             compiler_options: dict | None = None,
             file_formats: tuple[str, ...] = FILE_FORMATS) -> int:
  """Write (or continue) the data set of `episodes` expert episodes of env config `cfg` to `out`;
  0 on success, 2 (message on stderr) on a bad argument, 130 on Ctrl-C.

  `file_formats`: ('array_record', 'tfrecord') or ('array_record',) (see writer.FILE_FORMATS).
  A finished set of an older readable version at `out` is left as it is (a note says so).

  `compiler_options`: XLA options of the rollout's compiles (experiments.generate passes the
  config's `xla_cpu_opt_level`; the CLI leaves XLA's default).
  `env_name` is the label recorded with the data ('tiny', 'default', 'custom' or 'fake' for the
  fake env); a 'custom' house records its whole config, so a resume with another one is refused.
  """
  if jax_cache:
    import jax
    jax.config.update('jax_compilation_cache_dir', jax_cache)
    jax.config.update('jax_persistent_cache_min_compile_time_secs', 10.0)
  from tqdm import tqdm
  from playhouse_mjx.datasets import features, rollout, stats, writer
  if cfg.episode_steps < 8:
    print(f'error: episode_steps must be >= 8 for a data set, got {cfg.episode_steps}',
          file=sys.stderr)
    return 2
  for flag, v in (('--batch', batch), ('--chunk', chunk), ('--shard-size', shard_size)):
    if int(v) < 1:
      print(f'error: {flag} must be >= 1 (got {v})', file=sys.stderr)
      return 2
  # A shard keeps the episodes of one rollout batch, less a 10 % margin for those the expert fails
  # (dropped): with shards smaller than that, each shard rolled out a whole batch and threw the
  # rest away (5/6 of the work at batch 100 with shards of 16).
  shard_size = max(int(shard_size), int(batch) * 9 // 10)
  run_args = {
      'seed': seed,
      'env': env_name,
      'drum': bool(cfg.enable_drum),
      'clear': bool(cfg.enable_clear),
      'episode_steps': int(cfg.episode_steps),
      'batch': batch
  }
  if env_name == 'custom':
    run_args['env_config'] = json.loads(cfg.to_json())
  try:
    prog = writer.check_out_dir(out, writer.run_args(run_args, episodes, shard_size, file_formats))
  except writer.DatasetError as e:
    print(f'error: {e}', file=sys.stderr)
    return 2
  if prog is not None and prog['version'] != features.VERSION:
    print(
        f"note: {out} is a finished set of version {prog['version']} (this code writes "
        f'{features.VERSION}: RLDS reward, discount, language_instruction and a TFRecord copy); '
        'it is used as it is. For the new fields write it again in a new directory.',
        file=sys.stderr)
    return 0
  done = sum(s['episodes'] for s in prog['shards'].values()) if prog else 0
  env, expert = make_env_expert(env_name, cfg)
  ro = rollout.Rollout(env,
                       expert,
                       batch_size=batch,
                       chunk=min(chunk, cfg.episode_steps),
                       compiler_options=compiler_options)
  gen = lambda ids: rollout.rollout_episodes(ro, seed, ids, env_name=env_name)
  bar = tqdm(total=episodes, initial=done, unit='ep', desc='episodes')
  t0 = time.time()
  try:
    table = writer.write_dataset(out,
                                 gen,
                                 num_episodes=episodes,
                                 shard_size=shard_size,
                                 batch_size=batch,
                                 args=run_args,
                                 file_formats=file_formats,
                                 on_episodes=bar.update)
  except writer.DatasetError as e:
    bar.close()
    print(f'error: {e}', file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    bar.close()
    print('\ninterrupted: finished shards are kept; rerun the same command to continue',
          file=sys.stderr)
    return 130
  bar.close()
  wall = time.time() - t0
  print(stats.to_markdown(table))
  new_h = table['hours'] * (episodes - done) / max(episodes, 1)
  print(f'wrote {out}: {table["episodes"]} episodes, {table["hours"]:.3f} h of play, '
        f'{table["mb_per_hour"]:.1f} MB/h; this run {wall:.1f} s wall '
        f'({new_h / max(wall, 1e-9) * 3600:.2f} play-hours per wall-hour)')
  return 0


if __name__ == '__main__':
  sys.exit(main())
