"""Shared plumbing of the launchers: flags, workdirs, stage bookkeeping.

Every launcher takes `--config experiments/configs/mia.py:VARIANT` (ml_collections config_flags, so
`--config.train.steps=100` overrides work and a misspelt key fails before any work) and
`--workdir DIR`. A workdir remembers its config (`config.json`): rerunning with `--workdir` alone
resumes it; rerunning with a different config refuses unless `--overwrite` is given, so one run
never silently overwrites another's results.

Multi-process runs (one process per host, or `python -m experiments.launch_local` on one machine):
give every process `--coordinator HOST:PORT --num_processes N --process_id I` (or
`--coordinator auto` where JAX detects the cluster); process 0 writes config.json, logs and
reports, all processes train/evaluate their share and write checkpoints (docs/multiprocess.md).
"""
from __future__ import annotations

import functools
import json
import os
import sys
import time
from typing import Any

import ml_collections
from absl import app, flags, logging
from ml_collections import config_flags

CONFIG_FILE = 'config.json'
_DEFAULT_CONFIG = 'experiments/configs/mia.py:tiny'


def define_flags():
  """Flags shared by all launchers (call at import time of a launcher's __main__)."""
  config_flags.DEFINE_config_file('config',
                                  None, 'Experiment config, e.g. '
                                  f'{_DEFAULT_CONFIG}; optional when resuming a workdir.',
                                  lock_config=True)
  flags.DEFINE_string('workdir', None, 'Directory of this run (data, checkpoints, results).')
  flags.DEFINE_bool('overwrite', False,
                    'Allow a different config to take over an existing workdir.')
  flags.DEFINE_string(
      'coordinator', None, 'Multi-process runs: HOST:PORT of process 0 (the same on '
      'every process), or "auto" to let JAX read the cluster (SLURM, MPI, TPU).')
  flags.DEFINE_integer('num_processes', None, 'Multi-process runs: how many processes in all.')
  flags.DEFINE_integer('process_id', None, 'Multi-process runs: this process, 0..num_processes-1.')
  flags.mark_flag_as_required('workdir')


# A process that sends no heartbeat for this long is taken for dead and the run stops. JAX's
# default, 100 s, was too short on a loaded 2-core CPU: the two processes of an evaluation stopped
# sending during their first compiles (tests/test_multiprocess.py failed so, 2026-12-17).
HEARTBEAT_S = 300


def initialize(coordinator: str | None = None,
               num_processes: int | None = None,
               process_id: int | None = None) -> int:
  """Join a multi-process run (`jax.distributed.initialize`); -> this process's index.

  Here, not in mia_jax: importing mia_jax or playhouse_mjx creates device arrays (module
  constants), which starts the JAX backend, after which joining is refused.

  Nothing given: a single process, nothing is called. `coordinator='auto'`: the cluster's own
  settings (SLURM, Open MPI, TPU pods: JAX detects them). Else all three, the same coordinator
  'HOST:PORT' on every process. Must run before any JAX computation; on CPU the cross-process
  collectives are gloo's (built into jaxlib; MPI would need an MPI install).
  """
  import jax
  if coordinator is None and num_processes is None and process_id is None:
    return 0
  jax.config.update('jax_cpu_collectives_implementation', 'gloo')
  if coordinator == 'auto':
    jax.distributed.initialize(heartbeat_timeout_seconds=HEARTBEAT_S)
    return jax.process_index()
  missing = [
      n for n, v in (('--coordinator', coordinator), ('--num_processes', num_processes),
                     ('--process_id', process_id)) if v is None
  ]
  if missing:
    raise ValueError(f'multi-process run: {", ".join(missing)} missing; give all three '
                     '(--coordinator HOST:PORT --num_processes N --process_id I, the same '
                     'coordinator and N on every process) or --coordinator auto on a cluster')
  host, _, port = coordinator.rpartition(':')
  if not host or not port.isdigit():
    raise ValueError(f'--coordinator={coordinator!r} must be HOST:PORT (e.g. 127.0.0.1:12345): '
                     'the address of process 0, reachable from every process')
  if int(num_processes) < 1 or not 0 <= int(process_id) < int(num_processes):
    raise ValueError(
        f'--process_id={process_id} must be in [0, --num_processes={num_processes}) '
        'and --num_processes >= 1: each process gets its own id, 0 runs the coordinator')
  jax.distributed.initialize(coordinator_address=coordinator,
                             num_processes=int(num_processes),
                             process_id=int(process_id),
                             heartbeat_timeout_seconds=HEARTBEAT_S)
  return jax.process_index()


def init_processes(f) -> int:
  """`initialize` from the --coordinator/--num_processes/--process_id flags (nothing given: one
  process); -> this process's index. Bad flags exit with the reason."""
  try:
    return initialize(f.coordinator, f.num_processes, f.process_id)
  except ValueError as e:
    raise UsageError(f'error: {e}') from None


def is_main() -> bool:
  """Process 0 (or the only process): the one that writes config, logs and reports."""
  import jax
  return jax.process_index() == 0


class UsageError(SystemExit):
  """Bad input: a flag, a config value, a path, or stages run out of order. The front doors
  (`launch`, `usage_errors`) print its message, which says what was wrong and how to fix it, with
  no traceback, and exit with status 2, the usual code for a usage error."""


USAGE_EXIT = 2


def usage_errors(main_fn):
  """`main_fn` as a command's entry point: a UsageError it raises prints its message on stderr and
  exits with status 2 (any other error keeps its traceback)."""

  @functools.wraps(main_fn)
  def wrapped(*args, **kwargs):
    try:
      return main_fn(*args, **kwargs)
    except UsageError as e:
      print(e.code, file=sys.stderr)
      raise SystemExit(USAGE_EXIT) from None

  return wrapped


def launch(run_fn, extra_flags=None):
  """`python -m experiments.X` entry: define the flags, resolve the config, call run_fn(cfg, workdir, **kw).

  `extra_flags` maps run_fn keyword names to flag names defined by the caller beforehand.
  """
  define_flags()

  @usage_errors
  def main(argv):
    del argv
    f = flags.FLAGS
    init_processes(f)  # before any JAX computation
    cfg = resolve_config(f.config, f.workdir, f.overwrite)
    kw = {k: f[v].value for k, v in (extra_flags or {}).items()}
    out = run_fn(cfg, f.workdir, **kw)
    if isinstance(out, dict) and is_main():
      print({k: v for k, v in out.items() if k != 'metrics'})

  def parse(argv):
    try:
      return flags.FLAGS(argv)
    except Exception as e:  # noqa: BLE001  a bad --config key/value: say which, no traceback
      msg = str(e.args[0] if isinstance(e, KeyError) and e.args else e)
      msg = msg.replace('\\n', ' ').replace("\\'", "'").strip("'\" ")
      print(
          f'error: bad command-line flag: {msg}\n(config fields are those of the file given to '
          '--config; other flags: --helpshort)',
          file=sys.stderr)
      raise SystemExit(USAGE_EXIT) from None

  app.run(main, flags_parser=parse)


def wait_for_all(name: str, timeout_s: float = 24 * 3600):
  """Barrier of every process (no-op alone): the others wait while process 0 does one-process
  work, e.g. writing the data set (mia_jax.parallel.barrier)."""
  from mia_jax import parallel
  parallel.barrier(name, timeout_s)


def playhouse_config(cfg) -> ml_collections.ConfigDict:
  """A copy of the run's Playhouse config (`cfg.env`), free to adjust (e.g. no rendering) without
  touching the run's own."""
  return cfg.env.copy_and_resolve_references()


def data_dirs(cfg, workdir: str) -> tuple[str, str]:
  """(train, val) data set folders of the run: under `data.dir`, or WORKDIR/data when it is ''."""
  root = cfg.data.dir or os.path.join(workdir, 'data')
  return os.path.join(root, 'train'), os.path.join(root, 'val')


def _to_json(cfg: ml_collections.ConfigDict) -> str:
  return cfg.to_json_best_effort(indent=2, sort_keys=True)


def config_from_json(text: str) -> ml_collections.ConfigDict:

  def tuplify(x):
    if isinstance(x, dict):
      return {k: tuplify(v) for k, v in x.items()}
    if isinstance(x, list):
      return tuple(tuplify(v) for v in x)
    return x

  return ml_collections.ConfigDict(tuplify(json.loads(text)))


def _migrate(cfg: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
  """A config.json written before the Playhouse config became the `env` sub-tree (the house was
  named by `data.env`, with `data.include_drum`, `data.include_clear`, `data.episode_steps`):
  the same run in today's layout, so such a workdir still resumes. Keys added later get the value
  that reproduces what those runs did (`loss.bin_sigma` 0: hard labels; `loss.grab_edge` 1;
  `model.substep_feedback` False), or, where no batch depends on it, today's default (so the
  same --config resumes them: `data.file_formats`)."""
  if 'loss' in cfg and 'bin_sigma' not in cfg.loss:
    cfg.loss.bin_sigma = 0.0
  if 'loss' in cfg and 'grab_edge' not in cfg.loss:  # every grab label weighed alike
    cfg.loss.grab_edge = 1.0
  if 'model' in cfg and 'substep_feedback' not in cfg.model:  # the paper's independent steps
    cfg.model.substep_feedback = False
  if 'model' in cfg and 'feedback_keys' not in cfg.model:  # every field, as it was at first
    cfg.model.feedback_keys = ('move_noop', 'grab', 'move', 'look')
  if 'train' in cfg and 'probe_every' not in cfg.train:
    cfg.train.update(probe_every=0, probe_episodes=32, probes=('go', 'lift'))
  if 'train' in cfg and 'flat_optimizer' not in cfg.train:  # their per-array optimizer state
    cfg.train.flat_optimizer = False
  if 'train' in cfg and 'prefetch' not in cfg.train:  # reading ahead changes no batch
    cfg.train.prefetch = 2
  if 'data' in cfg and 'cache_mb' not in cfg.data:  # a bigger cache changes no batch
    cfg.data.cache_mb = 4096
  if 'data' in cfg and 'window_offsets' not in cfg.data:  # runs before the switch: random
    cfg.data.window_offsets = True
  if 'data' in cfg and 'file_formats' not in cfg.data:  # a set's file formats change no batch;
    cfg.data.file_formats = ('array_record', 'tfrecord')  # finished sets are kept as they are
  if 'eval' in cfg and 'greedy_heads' not in cfg.eval:
    cfg.eval.greedy_heads = ()
  if 'train' in cfg and 'dagger' not in cfg:  # runs before DAgger existed: none
    from experiments.configs import mia  # pylint: disable=g-import-not-at-top
    cfg.dagger = ml_collections.ConfigDict(mia.DAGGER)
  if 'eval' in cfg and 'xla_cpu_opt_level' in cfg.eval:  # where it sat for part of 2026-12-17
    cfg.xla_cpu_opt_level = cfg.eval.xla_cpu_opt_level
    del cfg.eval['xla_cpu_opt_level']
  if 'xla_cpu_opt_level' not in cfg:
    cfg.xla_cpu_opt_level = 3  # XLA's default: what those runs compiled with
  if 'env' in cfg:
    # Playhouse fields added later (`physics`, the `mjx_*` knobs, `expert_walk_ahead`,
    # `expert_press_on_frame`, `expert_aim_per_frame`): their defaults are what those runs did
    # (kinematic physics, the strafing expert turning at full speed and pressing grab as soon as
    # it is on target).
    from playhouse_mjx import config as env_config  # pylint: disable=g-import-not-at-top
    new = config_from_json(env_config.default_config().to_json())
    for k in ('physics', 'expert_walk_ahead', 'expert_press_on_frame', 'expert_aim_per_frame',
              *(k for k in new if k.startswith('mjx_'))):
      if k not in cfg.env:
        setattr(cfg.env, k, new[k])
  if 'env' in cfg or 'data' not in cfg or 'env' not in cfg.data:
    return cfg
  from playhouse_mjx import config as env_config  # pylint: disable=g-import-not-at-top
  d = cfg.data.to_dict()  # an old file: the later fields may be missing
  env = env_config.default_config() if d['env'] == 'default' else env_config.tiny_config()
  env.enable_drum = bool(d.get('include_drum'))
  env.enable_clear = bool(d.get('include_clear'))
  if d.get('episode_steps'):
    env.episode_steps = int(d['episode_steps'])
  out = cfg.to_dict()
  out['data'] = {
      k: v
      for k, v in out['data'].items()
      if k not in ('env', 'include_drum', 'include_clear', 'episode_steps')
  }
  out['env'] = config_from_json(env.to_json()).to_dict()
  return ml_collections.ConfigDict(out)


def _diff(a: dict, b: dict, prefix: str = '') -> list[str]:
  out = []
  for k in sorted(set(a) | set(b)):
    va, vb = a.get(k, '<missing>'), b.get(k, '<missing>')
    if isinstance(va, dict) and isinstance(vb, dict):
      out += _diff(va, vb, f'{prefix}{k}.')
    elif va != vb:
      out.append(f'{prefix}{k}: {va!r} -> {vb!r}')
  return out


def resolve_config(cfg: ml_collections.ConfigDict | None,
                   workdir: str,
                   overwrite: bool = False) -> ml_collections.ConfigDict:
  """The run's config: the given one (recorded in the workdir) or the workdir's own (resume)."""
  logging.set_verbosity(logging.WARNING)  # keep Orbax/TFDS INFO lines off the progress bars
  path = os.path.join(workdir, CONFIG_FILE)
  saved = None
  if os.path.exists(path):
    with open(path) as f:
      saved = _migrate(config_from_json(f.read()))
  if cfg is None:
    if saved is None:
      raise UsageError(
          f'error: {workdir} holds no run ({CONFIG_FILE} missing); pass --config, e.g. '
          f'--config {_DEFAULT_CONFIG}')
    return saved
  validate(cfg)
  if saved is not None:
    changes = _diff(json.loads(_to_json(saved)), json.loads(_to_json(cfg)))
    if changes and not overwrite:
      raise UsageError(
          f'error: {workdir} already holds a run with another config; differences:\n  ' +
          '\n  '.join(changes[:20]) +
          '\nUse another --workdir, drop --config to resume that run, or pass --overwrite.')
    if changes:
      print(
          f'warning: --overwrite: {workdir} is taken over by a new config ({len(changes)} '
          'differences); earlier results there will be replaced.',
          file=sys.stderr)
  os.makedirs(workdir, exist_ok=True)
  if is_main():  # atomic: other processes may be reading it
    with open(path + '.tmp', 'w') as f:
      f.write(_to_json(cfg))
    os.replace(path + '.tmp', path)
  return cfg


def _check(cond: bool, field: str, value: Any, expect: str):
  if not cond:
    raise UsageError(f'error: config field {field}={value!r} is invalid: expected {expect}.')


def validate(cfg: ml_collections.ConfigDict):
  """Range checks of the fields the launchers read and of the Playhouse config `cfg.env` (the
  model checks its own)."""
  t, d, e = cfg.train, cfg.data, cfg.eval
  _check(int(t.steps) >= 1, 'train.steps', t.steps, 'an integer >= 1')
  _check(int(t.batch_size) >= 1, 'train.batch_size', t.batch_size, 'an integer >= 1')
  _check(d.source in ('disk', 'stream'), 'data.source', d.source, "'disk' or 'stream'")
  _check(0.0 < float(d.fraction) <= 1.0, 'data.fraction', d.fraction, 'a number in (0, 1]')
  _check(
      int(t.prefetch) >= 0, 'train.prefetch', t.prefetch,
      'an integer >= 0 (batches read ahead in a background thread; 0 = none)')
  _check(
      float(d.cache_mb) > 0, 'data.cache_mb', d.cache_mb,
      'a number > 0 (MB of decoded episodes the disk loader keeps in memory)')
  if d.source == 'disk':
    _check(int(d.episodes) >= 1, 'data.episodes', d.episodes, 'an integer >= 1')
  from playhouse_mjx.datasets import generate as gen_lib  # pylint: disable=g-import-not-at-top
  formats = (d.file_formats,) if isinstance(d.file_formats, str) else tuple(d.file_formats)
  _check(
      formats in (gen_lib.FILE_FORMATS, ('array_record',)), 'data.file_formats', d.file_formats,
      f"{gen_lib.FILE_FORMATS!r} (tf.data can read the sets too) or ('array_record',) (less "
      'disk: the loader reads ArrayRecord only)')
  _check(isinstance(d.window_offsets, bool), 'data.window_offsets', d.window_offsets,
         'True or False')
  _check(int(e.episodes) >= 1, 'eval.episodes', e.episodes, 'an integer >= 1')
  g = cfg.dagger
  _check(int(g.rounds) >= 0, 'dagger.rounds', g.rounds, 'an integer >= 0 (0 = no DAgger)')
  for name in ('episodes', 'batch', 'steps'):
    _check(int(g[name]) >= 1, f'dagger.{name}', g[name], 'an integer >= 1')
  _check(0.0 <= float(g.beta) <= 1.0, 'dagger.beta', g.beta,
         'a number in [0, 1] (share of macro steps the expert drives)')
  _check(cfg.xla_cpu_opt_level in (0, 1, 2, 3), 'xla_cpu_opt_level', cfg.xla_cpu_opt_level,
         "0, 1, 2 or 3 (XLA's CPU backend optimisation level; 3 is XLA's default)")
  _check(
      float(cfg.loss.bin_sigma) >= 0.0, 'loss.bin_sigma', cfg.loss.bin_sigma,
      'a number >= 0 (0: hard labels; 1-2: smoothing over neighbouring bins)')
  _check(
      float(cfg.loss.grab_edge) > 0.0, 'loss.grab_edge', cfg.loss.grab_edge,
      'a number > 0 (the grab loss weight at presses and releases; 1 = like every other step)')
  _check(
      int(t.probe_every) >= 0, 'train.probe_every', t.probe_every,
      'an integer >= 0 (steps between in-training probe evaluations; 0 = none)')
  if int(t.probe_every):
    from playhouse_mjx import probes as probes_lib  # pylint: disable=g-import-not-at-top
    _check(
        bool(t.probes) and all(p in probes_lib.PROBES for p in t.probes), 'train.probes', t.probes,
        f'a non-empty tuple of probe names from {", ".join(probes_lib.PROBE_NAMES)}')
    _check(int(t.probe_episodes) >= 1, 'train.probe_episodes', t.probe_episodes, 'an integer >= 1')
  from playhouse_mjx import config as env_config  # pylint: disable=g-import-not-at-top
  try:
    env_config.validate(cfg.env, 'config.env')
  except ValueError as err:
    raise UsageError(f'error: {err}') from None


def read_jsonl(path: str) -> list[dict]:
  """Rows of a JSON-lines log; a last line cut by a crash is skipped, the rest kept."""
  rows = []
  if os.path.exists(path):
    with open(path) as f:
      for line in f:
        line = line.strip()
        if line:
          try:
            rows.append(json.loads(line))
          except json.JSONDecodeError:
            continue
  return rows


class Stages:
  """Which stages of a run are done (`stages.json`), so `run` resumes where it stopped."""

  def __init__(self, workdir: str):
    self.path = os.path.join(workdir, 'stages.json')
    self.done = {}
    if os.path.exists(self.path):
      with open(self.path) as f:
        self.done = json.load(f)

  def is_done(self, name: str) -> bool:
    return name in self.done

  def mark(self, name: str, **info):
    self.done[name] = dict(info, finished=time.strftime('%Y-%m-%dT%H:%M:%S'))
    if not is_main():
      return
    tmp = self.path + '.tmp'
    with open(tmp, 'w') as f:
      json.dump(self.done, f, indent=2)
    os.replace(tmp, self.path)
