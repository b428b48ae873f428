"""Every `python -m experiments.<module> ...` command of README.md's bash blocks parses: its flags
exist, its `--config file:arg` loads, and each `--config.a.b=value` override names a real field
with a value of the field's type, resolved as the launcher would (nothing runs: no data, no
training). Shell `for v in ...; do ... done` loops are expanded and `\\` continuations joined.

absl launchers (`experiments.common.launch`): the flags of `common.define_flags` and of the
module's `__main__` block are defined on a fresh FlagValues, argv is parsed by absl and
ml_collections' config_flags (which load the config and type-check each override), then
`common.validate` range-checks the config as `common.resolve_config` does. argparse launchers
(report, publish, play): their `main` runs with `ArgumentParser.parse_args` stopping right after
parsing.
"""
from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import os
import re
import shlex
import textwrap

import pytest
from absl import flags
from ml_collections import config_flags

from experiments import common

pytestmark = pytest.mark.filterwarnings('ignore:the load_module:DeprecationWarning')  # config_flags
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_FOR = re.compile(r'^for\s+(\w+)\s+in\s+(.*?)\s*;\s*do\b\s*(.*)$')


def bash_blocks(markdown: str) -> list[str]:
  return re.findall(r'^```(?:bash|sh|shell)[ \t]*\n(.*?)^```', markdown, re.M | re.S)


def _expand(lines: list[str]) -> list[str]:
  """Shell lines with `for VAR in WORDS; do BODY; done` loops (one- or multi-line) unrolled."""
  out, i = [], 0
  while i < len(lines):
    line = lines[i].strip()
    i += 1
    m = _FOR.match(line)
    if not m:
      out.append(line)
      continue
    var, words, rest = m.group(1), shlex.split(m.group(2)), m.group(3).strip()
    if re.search(r'(^|;)\s*done\s*$', rest):  # one line: for v in a b; do cmd $v; done
      body = [re.sub(r'(^|;)\s*done\s*$', '', rest)]
    else:
      body = [rest] if rest else []
      depth = 0
      while i < len(lines):
        s = lines[i].strip()
        i += 1
        if _FOR.match(s):
          depth += 1
        elif s == 'done' or s.startswith('done ') or s.startswith('done;'):
          if depth == 0:
            break
          depth -= 1
        body.append(s)
      else:
        raise ValueError(f'`for {var} in ...` loop without `done` in README.md')
    sub = re.compile(r'\$(?:\{%s\}|%s\b)' % (var, var))
    for w in words:
      out += _expand([sub.sub(w, b) for b in body])
  return out


def readme_commands(markdown: str) -> list[tuple[str, list[str], str]]:
  """(module, args, command text) of each `python -m experiments.X` in the bash blocks."""
  found = []
  for block in bash_blocks(markdown):
    block = re.sub(r'\\\n', ' ', block)  # line continuations
    for line in _expand(block.splitlines()):
      lex = shlex.shlex(line, posix=True, punctuation_chars=True)
      lex.whitespace_split, lex.commenters = True, '#'
      seg = []
      for tok in list(lex) + [';']:
        if tok and set(tok) <= set(';&|()'):  # &&, ||, ;, | end a simple command
          if len(seg) >= 3 and re.fullmatch(r'python3?', seg[0]) and seg[1] == '-m' \
              and seg[2].startswith('experiments.'):
            found.append((seg[2], seg[3:], shlex.join(seg)))
          seg = []
        else:
          seg.append(tok)
  return found


with open(os.path.join(ROOT, 'README.md')) as _f:
  COMMANDS = readme_commands(_f.read())


def _flag_calls(fn_or_src, namespace: dict, fv: flags.FlagValues, argv: list[str]):
  """Run the `flags.*` / `config_flags.*` statements of a function body or source on `fv`."""
  src = fn_or_src if isinstance(fn_or_src, str) else textwrap.dedent(inspect.getsource(fn_or_src))
  namespace = dict(namespace)
  tree = ast.parse(src)
  for node in ast.walk(tree):  # e.g. `from absl import flags` inside the __main__ block
    if isinstance(node, (ast.Import, ast.ImportFrom)):
      exec(compile(ast.Module([node], []), '<imports>', 'exec'), namespace)  # noqa: S102
  for node in ast.walk(tree):
    if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)):
      continue
    call = node.value
    f = call.func
    if not (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and
            f.value.id in ('flags', 'config_flags')):
      continue
    call.keywords.append(ast.keyword('flag_values', ast.Name('_fv', ast.Load())))
    if f.value.id == 'config_flags':  # overrides come from this argv, not sys.argv
      call.keywords.append(ast.keyword('sys_argv', ast.Name('_argv', ast.Load())))
    expr = ast.fix_missing_locations(ast.Expression(call))
    eval(compile(expr, '<flags>', 'eval'), dict(namespace, _fv=fv, _argv=argv))  # noqa: S307


def _main_block(module) -> str:
  """Source of the module's `if __name__ == '__main__':` block ('' if none)."""
  with open(module.__file__) as f:
    tree = ast.parse(f.read())
  for node in tree.body:
    if isinstance(node, ast.If) and "__name__ == '__main__'" in ast.unparse(node.test):
      return '\n'.join(ast.unparse(s) for s in node.body)
  return ''


def _short(e: BaseException) -> str:
  lines = [
      l.strip()
      for l in str(e.args[0] if isinstance(e, KeyError) and e.args else e).splitlines()
      if l.strip()
  ]
  msg = lines[0] if lines else type(e).__name__
  if len(lines) > 1 and lines[-1] != lines[0]:
    msg += ' ... ' + lines[-1]  # e.g. the get_config error at the end of a traceback
  return f'{type(e).__name__}: {msg}'


def _missing_fields(args: list[str]) -> list[str]:
  """The `--config.a.b` overrides in `args` that name no field of the --config file's config."""
  path = next((a.split('=', 1)[1] if '=' in a else args[i + 1]
               for i, a in enumerate(args)
               if re.match(r'--?config(=|$)', a)), None)
  if path is None:
    return []
  argv = ['x', f'--config={path}']  # the config alone, no overrides
  fv = flags.FlagValues()
  config_flags.DEFINE_config_file('config', None, '', flag_values=fv, sys_argv=argv)
  fv(argv)
  cfg = fv.config
  out = []
  for a in args:
    m = re.match(r'--?(?:no)?config\.([\w.]+)', a)
    node = cfg
    for key in (m.group(1).split('.') if m else []):
      if not hasattr(node, 'keys') or key not in node:
        out.append(f'config.{m.group(1)}')
        break
      node = node[key]
  return out


class _Parsed(Exception):
  pass


def resolve(module_name: str, args: list[str]):
  """Parse `args` as `python -m module_name` would; returns the config (absl) or the Namespace
  (argparse). Raises ValueError naming what is wrong."""
  module = importlib.import_module(module_name)
  main_src = _main_block(module)
  if 'common.launch(' in main_src:
    argv = [module_name] + args
    fv = flags.FlagValues()
    _flag_calls(common.define_flags, vars(common), fv, argv)
    _flag_calls(main_src, vars(module), fv, argv)
    try:
      rest = fv(argv)
      cfg = fv['config'].value
      if cfg is not None:
        cfg.keys()  # a config file that failed to load raises here
        common.validate(cfg)
    except (Exception, SystemExit) as e:  # noqa: BLE001
      missing = _missing_fields(args) if isinstance(e, (AttributeError, KeyError)) else []
      raise ValueError(
          f'no config field {", ".join(missing)} ({_short(e)})' if missing else _short(e)) from None
    if rest[1:]:
      raise ValueError(f'stray arguments {rest[1:]} (the launcher ignores them)')
    return cfg
  if hasattr(module, 'main'):  # argparse launchers
    real = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, a=None, namespace=None):
      raise _Parsed(real(self, a, namespace))

    argparse.ArgumentParser.parse_args = parse_then_stop
    try:
      module.main(args)
    except _Parsed as p:
      return p.args[0]
    except SystemExit as e:
      raise ValueError(
          f'argparse refused the arguments (exit {e.code}; its message is above)') from None
    finally:
      argparse.ArgumentParser.parse_args = real
    raise ValueError('main() returned without parsing arguments')
  raise ValueError(f'{module_name} is neither a common.launch nor an argparse launcher')


def test_readme_commands_found():
  mods = [m for m, _, _ in COMMANDS]
  assert len(COMMANDS) >= 10, COMMANDS
  assert {
      'experiments.run', 'experiments.train', 'experiments.evaluate', 'experiments.report',
      'experiments.publish', 'experiments.play', 'experiments.generate'
  } <= set(mods)
  cmds = [c for _, _, c in COMMANDS]
  assert any('mia.py:no_cr' in c for c in cmds)  # the for loop was expanded
  assert any('scaling.py:size_16m,frac_0.25' in c and '--config.data.dir=' in c for c in cmds)
  assert not any('$' in c for c in cmds), [c for c in cmds if '$' in c]


@pytest.mark.parametrize('module,args,command', COMMANDS, ids=[c[2][10:70] for c in COMMANDS])
def test_readme_command_parses(module, args, command, monkeypatch):
  monkeypatch.chdir(ROOT)  # config paths in the README are relative to the repository root
  try:
    resolve(module, args)
    error = None
  except ValueError as e:
    error = str(e)
  if error:
    pytest.fail(f'README.md command\n  {command}\nwould fail: {error}', pytrace=False)


def test_extractor_and_checker_catch_mistakes(monkeypatch):
  monkeypatch.chdir(ROOT)
  md = textwrap.dedent('''\
      ```bash
      for v in tiny cpu; do python -m experiments.run --config experiments/configs/mia.py:$v \\
        --workdir runs/$v; done
      pip install x && python -m experiments.train --config experiments/configs/mia.py:tiny --workdir w  # c
      ```
      ''')
  got = readme_commands(md)
  assert [(m, a) for m, a, _ in got] == [
      ('experiments.run', ['--config', 'experiments/configs/mia.py:tiny', '--workdir',
                           'runs/tiny']),
      ('experiments.run', ['--config', 'experiments/configs/mia.py:cpu', '--workdir', 'runs/cpu']),
      ('experiments.train', ['--config', 'experiments/configs/mia.py:tiny', '--workdir', 'w'])
  ]
  base = ['--config', 'experiments/configs/mia.py:tiny', '--workdir', 'w']
  assert resolve('experiments.train',
                 base + ['--config.train.steps=7', '--time_limit=5']).train.steps == 7
  for bad, why in (([], 'workdir'), (['--config.train.stepz=3'],
                                     'no config field config.train.stepz'),
                   (['--config.train.steps=abc'], 'abc'), (['--config.data.fraction=2'],
                                                           'data.fraction'),
                   (['--time_limitt=5'], 'time_limitt'), (['--curve'], 'curve')):
    with pytest.raises(ValueError, match=why):
      resolve('experiments.train', (base if bad else base[:2]) + bad)
  with pytest.raises(ValueError, match='valid variants'):
    resolve('experiments.run', ['--config', 'experiments/configs/mia.py:tinyy', '--workdir', 'w'])
  with pytest.raises(ValueError, match='argparse'):
    resolve('experiments.publish', ['--workdir', 'w'])  # --name is required
