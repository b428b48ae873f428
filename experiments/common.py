"""Shared plumbing of the launchers: flags, workdirs, stage bookkeeping.

Every launcher takes `--config experiments/configs/mia.py:VARIANT` (ml_collections config_flags, so
`--config.train.steps=100` overrides work and a misspelt key fails before any work) and
`--workdir DIR`. A workdir remembers its config (`config.json`): rerunning with `--workdir` alone
resumes it; rerunning with a different config refuses unless `--overwrite` is given, so one run
never silently overwrites another's results.
"""
from __future__ import annotations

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
  config_flags.DEFINE_config_file('config', None, 'Experiment config, e.g. '
                                  f'{_DEFAULT_CONFIG}; optional when resuming a workdir.',
                                  lock_config=True)
  flags.DEFINE_string('workdir', None, 'Directory of this run (data, checkpoints, results).')
  flags.DEFINE_bool('overwrite', False, 'Allow a different config to take over an existing workdir.')
  flags.mark_flag_as_required('workdir')


def launch(run_fn, extra_flags=None):
  """`python -m experiments.X` entry: define the flags, resolve the config, call run_fn(cfg, workdir, **kw).

  `extra_flags` maps run_fn keyword names to flag names defined by the caller beforehand.
  """
  define_flags()

  def main(argv):
    del argv
    f = flags.FLAGS
    cfg = resolve_config(f.config, f.workdir, f.overwrite)
    kw = {k: f[v].value for k, v in (extra_flags or {}).items()}
    out = run_fn(cfg, f.workdir, **kw)
    if isinstance(out, dict):
      print({k: v for k, v in out.items() if k != 'metrics'})

  def parse(argv):
    try:
      return flags.FLAGS(argv)
    except Exception as e:  # noqa: BLE001  a bad --config key/value: say which, no traceback
      msg = str(e.args[0] if isinstance(e, KeyError) and e.args else e)
      msg = msg.replace('\\n', ' ').replace("\\'", "'").strip("'\" ")
      raise SystemExit(f'error: bad command-line flag: {msg}\n(config fields are those of the file '
                       'given to --config; other flags: --helpshort)') from None
  app.run(main, flags_parser=parse)


def _to_json(cfg: ml_collections.ConfigDict) -> str:
  return cfg.to_json_best_effort(indent=2, sort_keys=True)


def _from_json(text: str) -> ml_collections.ConfigDict:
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
  the same run in today's layout, so such a workdir still resumes."""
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
  out['data'] = {k: v for k, v in out['data'].items()
                 if k not in ('env', 'include_drum', 'include_clear', 'episode_steps')}
  out['env'] = _from_json(env.to_json()).to_dict()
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


def resolve_config(cfg: ml_collections.ConfigDict | None, workdir: str,
                   overwrite: bool = False) -> ml_collections.ConfigDict:
  """The run's config: the given one (recorded in the workdir) or the workdir's own (resume)."""
  logging.set_verbosity(logging.WARNING)  # keep Orbax/TFDS INFO lines off the progress bars
  path = os.path.join(workdir, CONFIG_FILE)
  saved = None
  if os.path.exists(path):
    with open(path) as f:
      saved = _migrate(_from_json(f.read()))
  if cfg is None:
    if saved is None:
      raise SystemExit(f'error: {workdir} holds no run ({CONFIG_FILE} missing); pass --config, e.g. '
                       f'--config {_DEFAULT_CONFIG}')
    return saved
  validate(cfg)
  if saved is not None:
    changes = _diff(json.loads(_to_json(saved)), json.loads(_to_json(cfg)))
    if changes and not overwrite:
      raise SystemExit(
          f'error: {workdir} already holds a run with another config; differences:\n  ' +
          '\n  '.join(changes[:20]) +
          '\nUse another --workdir, drop --config to resume that run, or pass --overwrite.')
    if changes:
      print(f'warning: --overwrite: {workdir} is taken over by a new config ({len(changes)} '
            'differences); earlier results there will be replaced.', file=sys.stderr)
  os.makedirs(workdir, exist_ok=True)
  with open(path, 'w') as f:
    f.write(_to_json(cfg))
  return cfg


def _check(cond: bool, field: str, value: Any, expect: str):
  if not cond:
    raise SystemExit(f'error: config field {field}={value!r} is invalid: expected {expect}.')


def validate(cfg: ml_collections.ConfigDict):
  """Range checks of the fields the launchers read and of the Playhouse config `cfg.env` (the
  model checks its own)."""
  t, d, e = cfg.train, cfg.data, cfg.eval
  _check(int(t.steps) >= 1, 'train.steps', t.steps, 'an integer >= 1')
  _check(int(t.batch_size) >= 1, 'train.batch_size', t.batch_size, 'an integer >= 1')
  _check(d.source in ('disk', 'stream'), 'data.source', d.source, "'disk' or 'stream'")
  _check(0.0 < float(d.fraction) <= 1.0, 'data.fraction', d.fraction, 'a number in (0, 1]')
  if d.source == 'disk':
    _check(int(d.episodes) >= 1, 'data.episodes', d.episodes, 'an integer >= 1')
  _check(int(e.episodes) >= 1, 'eval.episodes', e.episodes, 'an integer >= 1')
  from playhouse_mjx import config as env_config  # pylint: disable=g-import-not-at-top
  try:
    env_config.validate(cfg.env, 'config.env')
  except ValueError as err:
    raise SystemExit(f'error: {err}') from None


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
    tmp = self.path + '.tmp'
    with open(tmp, 'w') as f:
      json.dump(self.done, f, indent=2)
    os.replace(tmp, self.path)
