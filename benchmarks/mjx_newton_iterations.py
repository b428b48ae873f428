"""How many Newton iterations MJX's solver needs per MuJoCo step in the physics soak (a histogram).

    python benchmarks/mjx_newton_iterations.py --physics mjx --houses 32 --steps 300 --seed 2 \
        --set mjx_iterations=20 --out /tmp/soak_niter.json

Runs `soak_physics.py` with the same arguments and counts, for every MuJoCo step of every house,
the iterations MJX's Newton solver took before it converged or hit the cap (`mjx_iterations`).
MJX does not return that count (`solver_niter` is not written back to the Data), so this wraps
`jax.lax.while_loop` for the run and reads the solver context's `solver_niter` through a
`jax.debug.callback`: a diagnostic only (slower than the soak), used to choose the cap. Prints
the soak's JSON line, then one JSON line `{"newton_iterations": {n: count}, ...}`.
"""
from __future__ import annotations

import collections
import json
import os
import sys

import jax
import numpy as np

_HIST = collections.Counter()
_WHILE_LOOP = jax.lax.while_loop


def _record(n):
  for v, c in zip(*np.unique(np.asarray(n), return_counts=True)):
    _HIST[int(v)] += int(c)


def _counting_while_loop(cond, body, init):
  out = _WHILE_LOOP(cond, body, init)
  if hasattr(out, 'solver_niter'):  # MJX's solver context (mujoco/mjx/_src/solver.py)
    jax.debug.callback(_record, out.solver_niter)
  return out


def main():
  jax.lax.while_loop = _counting_while_loop
  sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
  import soak_physics  # pylint: disable=import-outside-toplevel
  soak_physics.main()
  total = sum(_HIST.values())
  if total == 0:
    sys.exit('no Newton solve was counted: run with --physics mjx')
  over = lambda k: sum(c for n, c in _HIST.items() if n > k) / total
  print(
      json.dumps(
          dict(newton_iterations={n: _HIST[n] for n in sorted(_HIST)},
               solves=total,
               share_over_4=round(over(4), 5),
               share_over_8=round(over(8), 5),
               most=max(_HIST),
               args=sys.argv[1:])))


if __name__ == '__main__':
  main()
