"""Houses at rest in native MuJoCo: how far generated objects move when nothing touches them.

    python benchmarks/bench_rest.py --presets default,tiny,playroom --houses 256 --seconds 2,10

Each house (`jax.random.split(jax.random.key(seed), houses)[i]`) is exported with
`playhouse_mjx.mjcf` (furniture welded to the world, objects free, masses where their volume is)
and stepped in plain MuJoCo (`mjcf.settle`). Per preset and duration it prints and writes (JSONL,
--out) the share of objects that moved more than 5 cm and more than 1 cm, the largest move, and
the categories that moved. The target (issue "Nothing strands a run"): at most 2 % of objects move
more than 5 cm in 2 s. The in-house MJX backend never sees this: it lets resting bodies sleep.
"""
from __future__ import annotations

import argparse
import collections
import json
import time

import numpy as np
from tqdm import tqdm

from playhouse_mjx import catalogue as cat
from playhouse_mjx import config as config_lib
from playhouse_mjx import mjcf


def measure(preset: str, houses: int, seconds: float, seed: int) -> dict:
  moves, names = [], []
  generated = mjcf.generated_houses(config_lib.preset(preset), houses, seed)
  for h, o in tqdm(generated, desc=f'{preset} {seconds:g} s', leave=False):
    d = mjcf.settle(h, o, seconds)
    for j in np.nonzero(o.mask)[0]:
      moves.append(float(d[j]))
      names.append(cat.OBJECT_NAMES[int(o.category[j])])
  moves = np.asarray(moves)
  moved = collections.Counter(n for n, m in zip(names, moves) if m > 0.05)
  return {
      'preset': preset,
      'houses': houses,
      'seed': seed,
      'seconds': seconds,
      'objects': int(moves.size),
      'share_over_5cm': float(np.mean(moves > 0.05)),
      'share_over_1cm': float(np.mean(moves > 0.01)),
      'max_m': float(moves.max()),
      'moved_over_5cm_by_category': dict(moved.most_common()),
  }


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
  p.add_argument('--presets', default='default,tiny,playroom')
  p.add_argument('--houses', type=int, default=64)
  p.add_argument('--seconds', default='2', help='comma-separated durations')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--out', default=None, help='append one JSON line per preset and duration')
  a = p.parse_args(argv)
  for preset in a.presets.split(','):
    for s in (float(x) for x in a.seconds.split(',')):
      t = time.perf_counter()
      r = measure(preset, a.houses, s, a.seed)
      r['wall_s'] = round(time.perf_counter() - t, 1)
      print(f"{preset:9s} {s:4g} s: {r['objects']} objects in {a.houses} houses, "
            f"> 5 cm {r['share_over_5cm']:.4f}, > 1 cm {r['share_over_1cm']:.4f}, "
            f"max {r['max_m']:.3f} m {r['moved_over_5cm_by_category'] or ''} ({r['wall_s']} s)")
      if a.out:
        with open(a.out, 'a') as f:
          f.write(json.dumps(r) + '\n')


if __name__ == '__main__':
  main()
