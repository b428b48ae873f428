"""Zero to a trained, evaluated agent: generate -> train -> evaluate -> report, for one config.

  python -m experiments.run --config experiments/configs/mia.py:tiny --workdir runs/tiny
  python -m experiments.run --workdir runs/tiny     # resume: finished stages are skipped

Stage bookkeeping is in WORKDIR/stages.json; the report is WORKDIR/report/report.md. With
`dagger.rounds` R > 0 the schedule's last R * `dagger.steps` steps are DAgger's: train stops
there and a `dagger` stage (experiments.dagger) runs the rounds before the evaluation.
"""
from __future__ import annotations

import time

from experiments import common, dagger, evaluate, generate, report, train


def _stages(cfg):
  """(name, fn(cfg, workdir)) in order: BC training up to DAgger's share of the schedule, then
  the DAgger rounds, when `dagger.rounds` > 0."""
  rounds = int(cfg.dagger.rounds)
  if not rounds:
    return (('generate', generate.run), ('train', train.run), ('evaluate', evaluate.run))
  bc_steps = int(cfg.train.steps) - rounds * int(cfg.dagger.steps)
  if bc_steps < 1:
    raise common.UsageError(
        f'error: dagger.rounds={rounds} x dagger.steps={cfg.dagger.steps} leave no behavioural '
        f'cloning steps of train.steps={cfg.train.steps}; raise train.steps or lower them')
  return (('generate', generate.run), ('train', lambda c, w: train.run(c, w, stop_at=bc_steps)),
          ('dagger', dagger.run), ('evaluate', evaluate.run))


def run(cfg, workdir: str) -> str:
  """The stages in order. Several processes: all run every stage (generate: process 0 writes,
  the others wait); process 0 writes stages.json and the report."""
  stages = common.Stages(workdir)
  for name, fn in _stages(cfg):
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
