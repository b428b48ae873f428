"""The package boundaries docs/architecture.md promises, checked: the world never imports the agent
or the experiments, the contract (`playhouse_mjx.specs`) imports without the simulator, and no two
project modules import each other (at module level or inside a function)."""
from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ('playhouse_mjx', 'mia_jax', 'experiments')


def _modules() -> dict[str, pathlib.Path]:
  out = {}
  for pkg in PACKAGES:
    for path in (ROOT / pkg).rglob('*.py'):
      parts = path.relative_to(ROOT).with_suffix('').parts
      out['.'.join(parts[:-1] if parts[-1] == '__init__' else parts)] = path
  return out


def _imports(path: pathlib.Path, name: str, known) -> set[str]:
  """Project modules `path` imports anywhere in its code (function-level imports included)."""
  is_pkg = path.name == '__init__.py'
  here = name if is_pkg else name.rpartition('.')[0]
  found = set()
  for node in ast.walk(ast.parse(path.read_text(), str(path))):
    if isinstance(node, ast.Import):
      found.update(a.name for a in node.names)
    elif isinstance(node, ast.ImportFrom):
      base = node.module or ''
      if node.level:
        up = here.split('.')[:len(here.split('.')) - node.level + 1]
        base = '.'.join(up + ([base] if base else []))
      for a in node.names:  # `from pkg import submodule` names the submodule, else pkg itself
        found.add(f'{base}.{a.name}' if f'{base}.{a.name}' in known else base)
  return {m for m in found if m in known and m != name}


def _graph():
  mods = _modules()
  return {m: _imports(p, m, mods) for m, p in mods.items()}


def test_the_world_imports_neither_the_agent_nor_the_experiments():
  bad = {
      m: sorted(d for d in deps if not d.startswith('playhouse_mjx'))
      for m, deps in _graph().items()
      if m.startswith('playhouse_mjx')
  }
  assert not {m: d for m, d in bad.items() if d}, bad


def test_no_import_cycles():
  graph = _graph()
  cycles, state = [], {}

  def visit(m, stack):
    state[m] = 'open'
    for d in sorted(graph[m]):
      if d in PACKAGES:  # a package's __init__ (lazy or a few names) is not a module of work
        continue
      if state.get(d) == 'open':
        cycles.append(stack[stack.index(d):] + [d])
      elif d not in state:
        visit(d, stack + [d])
    state[m] = 'done'

  for m in sorted(graph):
    if m not in state:
      visit(m, [m])
  assert not cycles, '\n'.join(' -> '.join(c) for c in cycles)


def test_the_contract_imports_without_the_simulator():
  code = ('import sys, playhouse_mjx.specs; '
          'print(",".join(sorted(m for m in sys.modules if m.split(".")[0] in '
          '("playhouse_mjx", "mujoco", "mia_jax", "experiments"))))')
  out = subprocess.run([sys.executable, '-c', code],
                       cwd=ROOT,
                       capture_output=True,
                       text=True,
                       check=True).stdout.strip()
  assert out.split(',') == ['playhouse_mjx', 'playhouse_mjx.specs'], out
