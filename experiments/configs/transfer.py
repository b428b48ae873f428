# python -m experiments.run --config experiments/configs/transfer.py:drum_4h --workdir runs/transfer/drum_4h
"""New-noun and new-verb transfer (the paper's Figure 5).

`get_config('drum_Hh')` / `get_config('clear_Hh')`: fine-tune a pre-trained baseline (set
`train.init_from` to its workdir) on the base data plus H hours (1, 2, 4, 8, 12 or 16) of
demonstrations with the new object (a drum) or the new verb (clear a surface), then evaluate the
transfer probes (drum: colour question and lift; clear: clear a surface).
"""
from __future__ import annotations

from experiments.configs import mia

HOURS = (1, 2, 4, 8, 12, 16)
KINDS = ('drum', 'clear')


def get_config(arg: str | None = None):
  arg = arg or 'drum_4h'
  try:
    kind, hours = arg.split('_')
    hours = int(hours.removesuffix('h'))
  except ValueError:
    raise ValueError(f'transfer config wants "drum_Hh" or "clear_Hh", got {arg!r}') from None
  if kind not in KINDS or hours not in HOURS:
    raise ValueError(f'unknown transfer {arg!r}; kinds {KINDS}, hours {HOURS}')
  c = mia.get_config('baseline')
  c.variant = arg
  c.data.transfer = kind
  c.data.transfer_hours = float(hours)
  c.env.enable_drum = kind == 'drum'
  c.env.enable_clear = kind == 'clear'
  c.train.init_from = ''  # workdir of the pre-trained baseline ('' = train from scratch)
  c.train.steps = 20_000
  c.eval.probes = ('drum_color', 'drum_lift') if kind == 'drum' else ('clear',)
  return c
