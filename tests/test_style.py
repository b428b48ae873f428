"""Format and lint are part of the test command (and so of `.ci/run`): yapf (Google style, 2-space
indent, 100 columns; pyproject.toml [tool.yapf]) and ruff (pyflakes: unused imports/variables,
undefined names; [tool.ruff]). Fix with `yapf -i -r -p mia_jax playhouse_mjx experiments tests
benchmarks` and `ruff check --fix .`."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ('mia_jax', 'playhouse_mjx', 'experiments', 'tests', 'benchmarks')


def _tool(name):
  path = shutil.which(name, path=os.path.dirname(sys.executable) + os.pathsep + os.environ['PATH'])
  if path is None:
    pytest.fail(f'{name} is not installed; `pip install -e .[test]` installs it')
  return path


def test_yapf_leaves_the_code_unchanged():
  out = subprocess.run([_tool('yapf'), '--diff', '-r', *PACKAGES],
                       cwd=ROOT,
                       capture_output=True,
                       text=True,
                       timeout=600)
  assert out.returncode == 0 and not out.stdout, f'yapf would reformat:\n{out.stdout[:4000]}'


def test_ruff_finds_nothing():
  out = subprocess.run([_tool('ruff'), 'check', '.'],
                       cwd=ROOT,
                       capture_output=True,
                       text=True,
                       timeout=300)
  assert out.returncode == 0, f'ruff:\n{out.stdout[:4000]}{out.stderr[:1000]}'
