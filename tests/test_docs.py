"""The docs name only files that are in the repo, and every record in benchmarks/results/ is named
by a doc or the code that quotes it (a record nobody names is a figure nobody can tell is
current)."""
import glob
import itertools
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = 'benchmarks/results'
DOCS = ('README.md', 'docs/architecture.md', 'docs/results.md', 'docs/multiprocess.md',
        'mia_jax/README.md')
# `a.jsonl`, `dir/b.json`, `c_seed{0,1,2}.json` in backticks; not commands (no spaces)
_RECORD = re.compile(r'`([\w./{},-]+\.jsonl?)`')
# the folders whose code and docs may name a record
CODE_DIRS = ('benchmarks', 'docs', 'experiments', 'mia_jax', 'playhouse_mjx', 'scripts', 'tests',
             '.ci')
# what a run writes in its own directory, named by the docs that explain it
RUN_OUTPUTS = ('progress.json', 'stages.json', 'dataset_info.json', 'stats.json')


def _expand(name: str) -> list[str]:
  """`x{0,1}.json` -> [`x0.json`, `x1.json`] (each brace group one choice)."""
  parts = re.split(r'\{([^}]*)\}', name)
  choices = [p.split(',') if i % 2 else [p] for i, p in enumerate(parts)]
  return [''.join(c) for c in itertools.product(*choices)]


def _tracked_text() -> str:
  # the code, the docs and the records' own notes (benchmarks/results/*.md); a walk of the
  # project's folders rather than `git ls-files`, so it runs in a checkout without .git too
  files = ['README.md']
  for top in CODE_DIRS:
    for d, _, names in os.walk(os.path.join(ROOT, top)):
      files += [os.path.relpath(os.path.join(d, n), ROOT) for n in names]
  text = '\n'.join(
      open(os.path.join(ROOT, f), encoding='utf-8').read()
      for f in files
      if f.endswith(('.py', '.md', '.sh')))
  braced = re.findall(r'[\w./-]*\{[^}]*\}[\w./{},-]*', text)
  return text + '\n' + '\n'.join(n for b in braced for n in _expand(b))


def test_every_record_a_doc_names_exists():
  missing = []
  for doc in DOCS:
    text = open(os.path.join(ROOT, doc), encoding='utf-8').read()
    for token in _RECORD.findall(text):
      for name in _expand(token):
        if name.startswith(('runs/', 'WORKDIR')) or name in RUN_OUTPUTS:
          continue  # a run's own output, not a committed record
        where = [name, os.path.join(RESULTS, name)]
        where += glob.glob(os.path.join(ROOT, 'experiments/results/*', name))
        if not any(os.path.exists(os.path.join(ROOT, w)) for w in where):
          missing.append((doc, name))
  assert not missing, f'docs name records that are not in the repo: {missing}'


def test_every_record_in_benchmarks_results_is_named():
  text = _tracked_text()
  entries = [e for e in os.listdir(os.path.join(ROOT, RESULTS)) if e != 'faults']
  entries += [f'faults/{e}' for e in os.listdir(os.path.join(ROOT, RESULTS, 'faults'))]
  unnamed = [e for e in entries if not any(n in text for n in (e, os.path.basename(e)))]
  assert not unnamed, f'records no doc or code names (name them or delete them): {unnamed}'
