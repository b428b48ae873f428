"""What the MJX backend's speed is bound by: env-steps/s of config variants, side by side in one run.

    python benchmarks/bench_mjx_cost.py --batch 256 --steps 10
    python benchmarks/bench_mjx_cost.py --variants base 'mjx_static_slots=8' 'mjx_substeps=2'

Each variant changes a few MJX keys of the default house config (`key=value,key=value`; 'base' is
the config as it is, 'kinematic' the other backend, the floor the game itself costs). For every
variant it prints one JSON line: env-steps/s (best of --repeats, same actions and batch), the
ratio to 'base', and the size of the MuJoCo problem the template compiles to: contacts (`ncon`)
and constraint rows (`nefc`, each row a line of the Newton solver's dense Jacobian of `nv`
columns). A variant is a measurement, not a recommendation: a cheaper one must still pass
tests/test_physics_mjx.py and the soak before it can become the default.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import jax

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_env import time_steps  # noqa: E402  (benchmarks/ is not a package)
from variants import preset_config  # noqa: E402

import playhouse_mjx as phx  # noqa: E402
from playhouse_mjx import physics_mjx  # noqa: E402

DEFAULT_VARIANTS = ('base', 'kinematic', 'mjx_static_slots=8', 'mjx_static_slots=2',
                    'mjx_iterations=3', 'mjx_iterations=2,mjx_ls_iterations=3', 'mjx_substeps=2',
                    'mjx_box_slots=1')


def _config(variant: str, config: str):
  """The config of one variant ('base', 'kinematic' or key=value,...)."""
  if variant in ('base', 'kinematic'):
    return preset_config(config, 'kinematic' if variant == 'kinematic' else 'mjx')
  return preset_config(config, 'mjx', variant.split(','), f'variant {variant!r}')


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--batch', type=int, default=256)
  p.add_argument('--steps', type=int, default=10, help='timed env steps per round')
  p.add_argument('--repeats-steps', type=int, default=2, help='timed rounds per variant (best)')
  p.add_argument('--config', default='default', choices=['default', 'tiny'])
  p.add_argument('--variants', nargs='+', default=list(DEFAULT_VARIANTS))
  p.add_argument('--machine', default='', help='free-text machine description for the JSON')
  p.add_argument('--out', default='', help='also append the JSON lines to this file')
  args = p.parse_args()
  dev = jax.devices()[0]
  info = dict(device=dev.device_kind, config=args.config, jax=jax.__version__, machine=args.machine)
  cfgs = {v: _config(v, args.config) for v in args.variants}  # all validated before any compile
  base_rate = None
  for v, cfg in cfgs.items():
    size = {}
    if cfg.physics == 'mjx':
      _, dx, _ = physics_mjx.template(cfg)
      impl = dx._impl  # pylint: disable=protected-access  (MJX's JAX-implementation fields)
      size = dict(ncon=int(impl.contact.dist.shape[0]),
                  nefc=int(impl.efc_J.shape[0]),
                  nv=int(impl.efc_J.shape[1]))
    _, rec = time_steps(phx.Playhouse(cfg), cfg.physics, args.batch, args, info)
    if v == 'base':
      base_rate = rec['value']
    out = dict(measure='mjx_variant',
               variant=v,
               batch=args.batch,
               env_steps_per_s=round(rec['value'], 1),
               ratio_to_base=round(rec['value'] / base_rate, 3) if base_rate else None,
               all=rec['all'],
               first_call_s=round(rec['first_call_s'], 1),
               **size,
               **info)
    print(json.dumps(out), flush=True)
    if args.out:
      with open(args.out, 'a') as f:
        f.write(json.dumps(out) + '\n')


if __name__ == '__main__':
  main()
