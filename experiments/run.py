"""Zero to a trained, evaluated agent: generate -> train -> evaluate -> report, for one config.

  python -m experiments.run --config experiments/configs/mia.py:tiny --workdir runs/tiny
  python -m experiments.run --workdir runs/tiny     # resume: finished stages are skipped

Stage bookkeeping is in WORKDIR/stages.json; the report is WORKDIR/report/report.md.
"""
from __future__ import annotations

import time

from experiments import common, evaluate, generate, report, train


def run(cfg, workdir: str) -> str:
  """The stages in order. Several processes: all run every stage (generate: process 0 writes,
  the others wait); process 0 writes stages.json and the report."""
  stages = common.Stages(workdir)
  for name, fn in (('generate', generate.run), ('train', train.run), ('evaluate', evaluate.run)):
    if stages.is_done(name):
      print(f'[{name}] done earlier, skipped')
      continue
    print(f'[{name}] ...', flush=True)
    t0 = time.time()
    info = fn(cfg, workdir)
    if str((info or {}).get('stopped', 'done')).startswith('SIGTERM'):
      raise SystemExit(f'[{name}] stopped by SIGTERM ({info["stopped"]}), checkpoint kept; rerun '
                       f'`python -m experiments.run --workdir {workdir}` to resume')
    stages.mark(name,
                seconds=round(time.time() - t0, 1),
                **{
                    k: v for k, v in (info or {}).items() if isinstance(v, (int, float, str))
                })
  if not common.is_main():
    return ''
  path = report.report_run(workdir)
  print(f'report: {path}')
  return path


if __name__ == '__main__':
  common.launch(run)
