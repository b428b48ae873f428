# python -m experiments.run --config experiments/configs/scaling.py:size_16m,frac_0.25 --workdir runs/scaling/size_16m_frac_0.25
"""Model scaling x data scaling (the paper's Figure 4).

`get_config('SIZE,frac_F')`: SIZE one of size_5m, size_16m, size_56m, size_121m; F one of
0.0625, 0.125, 0.25, 0.5, 1 (the nested data fractions of the demonstration set). Compare the runs
with `python -m experiments.report --compare runs/scaling/* --out runs/scaling/report`.
"""
from __future__ import annotations

from experiments.configs import mia

SIZES = ('size_5m', 'size_16m', 'size_56m', 'size_121m')
FRACTIONS = (0.0625, 0.125, 0.25, 0.5, 1.0)


def get_config(arg: str | None = None):
  arg = arg or 'size_16m,frac_1'
  try:
    size, frac = arg.split(',')
    fraction = float(frac.removeprefix('frac_'))
  except ValueError:
    raise ValueError(
        f'scaling config wants "SIZE,frac_F", got {arg!r}; e.g. size_16m,frac_0.25') from None
  if size not in SIZES:
    raise ValueError(f'unknown size {size!r}; valid: {", ".join(SIZES)}')
  if fraction not in FRACTIONS:
    raise ValueError(f'unknown data fraction {fraction}; valid: {", ".join(map(str, FRACTIONS))}')
  c = mia.get_config(size)
  c.variant = f'{size},frac_{fraction:g}'
  c.data.fraction = fraction
  return c
