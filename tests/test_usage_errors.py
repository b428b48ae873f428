"""Every front door answers bad input with one message that says what was wrong and how to fix it,
no traceback, and exit status 2 (a usage error). One subprocess per command, each failing before
any compile."""
from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = '--config=experiments/configs/mia.py:tiny'

CASES = {
    'train: bad config value': ('experiments.train', TINY, '--workdir={tmp}/r',
                                '--config.train.batch_size=-1', 'train.batch_size=-1'),
    'train: unknown config key': ('experiments.train', TINY, '--workdir={tmp}/r',
                                  '--config.env.num_rooms=2', 'Did you mean'),
    'generate: bad data source': ('experiments.generate', TINY, '--workdir={tmp}/r',
                                  '--config.data.source=tape', "'disk' or 'stream'"),
    'evaluate: no run there': ('experiments.evaluate', '--workdir={tmp}/none', 'pass --config'),
    'dagger: no rounds asked':
        ('experiments.dagger', TINY, '--workdir={tmp}/r', '--config.dagger.rounds=N'),
    'run: bad eval episodes': ('experiments.run', TINY, '--workdir={tmp}/r',
                               '--config.eval.episodes=0', 'eval.episodes=0'),
    'publish: no workdir':
        ('experiments.publish', '--workdir={tmp}/none', '--name=x', 'does not exist'),
    'report: no workdir': ('experiments.report', '--workdir={tmp}/none', 'does not exist'),
    'play: checkpoint is no run':
        ('experiments.play', '--checkpoint={tmp}/none', '--port=0', 'is not a directory'),
    'probe evaluation: unknown probe':
        ('playhouse_mjx.evaluate', '--probes=fly', '--out={tmp}/ev', 'valid probes'),
    'data generation: no batch': ('playhouse_mjx.datasets.generate', '--out={tmp}/d',
                                  '--episodes=4', '--batch=0', '--batch must be >= 1'),
    'generate: file formats without ArrayRecord':
        ('experiments.generate', TINY, '--workdir={tmp}/r',
         "--config.data.file_formats=('tfrecord',)", "data.file_formats=('tfrecord',) is invalid"),
    'data generation: file formats without ArrayRecord':
        ('playhouse_mjx.datasets.generate', '--out={tmp}/d', '--episodes=4', '--env=fake',
         '--file-formats=tfrecord', 'ArrayRecord alone or with TFRecord'),
}


@pytest.mark.parametrize('case', list(CASES))
def test_bad_input_exits_2_with_one_message(case, tmp_path):
  module, *args, want = CASES[case]
  argv = [sys.executable, '-m', module, *(a.format(tmp=tmp_path) for a in args)]
  r = subprocess.run(argv,
                     cwd=ROOT,
                     capture_output=True,
                     text=True,
                     timeout=300,
                     env={
                         'JAX_PLATFORMS': 'cpu',
                         'PATH': '/usr/bin:/bin',
                         'HOME': str(tmp_path)
                     })
  assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
  assert 'Traceback' not in r.stderr, r.stderr[-2000:]
  assert 'error:' in r.stderr and want in r.stderr, r.stderr[-2000:]
