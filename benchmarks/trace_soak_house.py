"""Replay a soak to the step where a house first broke a rule, then step that house alone.

    python benchmarks/trace_soak_house.py --physics mjx --houses 256 --chunk 250 --seed 2 \
        --house 198 --step 257 --save /tmp/house198.pkl

Use the soak's own --houses, --chunk, --seed, --config and --set (the offender's house and step come
from its JSON, `offenders`). Faults of the MJX backend seen so far happen only inside the batch the
soak ran (numerics depend on the batch: the house replayed alone from reset with its actions does not
repeat them), so this runs the whole batch in the soak's key order to step - 1, then steps house
--house from that State twice, in the batch and alone, and prints for both the violations and, for
every object inside a wall or furniture box, by how much and which boxes. --save keeps the house's
State before the step and its action (pickle of numpy trees) to dig further:
`env.step(state, action)` on them is the step alone.
"""
from __future__ import annotations

import argparse
import os
import pickle
import sys

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

import playhouse_mjx as phx
from playhouse_mjx import catalogue as cat
from playhouse_mjx import physics

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from soak_physics import chunk_keys, play_actions  # noqa: E402  (benchmarks/ is not a package)
from trace_gate_game import rounded  # noqa: E402
from variants import preset_config  # noqa: E402


def report(name: str, state, cfg, tol: float = 2e-3) -> None:
  """Violations of one house's State and every object inside a solid box (depth, box)."""
  print(name, {k: int(v) for k, v in physics.violations(state, cfg).items()})
  objs, house = state.objects, state.house
  depth = np.asarray(
      physics.solid_separation(objs.category, objs.pos, objs.quat, objs.half, house)[0])
  solid = np.asarray(house.box_mask & house.box_solid)
  for i in np.nonzero(np.asarray(objs.mask))[0]:
    boxes = np.nonzero((depth[i] > tol) & solid)[0]
    if len(boxes):
      c, h = house.box_center, house.box_half
      rows = [(int(j), rounded(depth[i, j], 4), rounded(c[j], 3), rounded(h[j], 3)) for j in boxes]
      print(f'  object {i} ({cat.OBJECT_NAMES[int(objs.category[i])]}) at '
            f'{rounded(objs.pos[i], 3)}, resting {bool(objs.resting[i])}, '
            f'held {int(state.solver.held) == i}: in boxes (index, depth, centre, half) {rows}')


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--houses', type=int, default=8)
  p.add_argument('--chunk', type=int, default=100, help='the soak\'s steps per jitted scan')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--config', default='default', choices=['default', 'tiny'])
  p.add_argument('--physics', default='kinematic', choices=['kinematic', 'mjx'])
  p.add_argument('--set', nargs='*', default=[], help='env config overrides key=value')
  p.add_argument('--house', type=int, required=True, help='house index in the batch')
  p.add_argument('--step', type=int, required=True, help='the offending step (1-based, = state.t)')
  p.add_argument('--save', default='', help='pickle of (State before the step, action) of --house')
  args = p.parse_args()
  if not 0 <= args.house < args.houses or args.step < 1:
    p.error(f'--house must be in [0, {args.houses}) and --step >= 1 (got {args.house}, '
            f'{args.step})')
  cfg = preset_config(args.config, args.physics, args.set)
  env = phx.Playhouse(cfg)
  n, h = args.houses, args.house
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(args.seed), n))
  keys = jnp.concatenate(list(chunk_keys(args.seed, args.step, args.chunk)))[:args.step]

  def body(s, k):
    a = play_actions(s, k, cfg)
    return jax.vmap(env.step)(s, a), a

  scan = jax.jit(lambda s, ks: jax.lax.scan(body, s, ks)[0])
  bar = tqdm(total=args.step - 1, unit='step', desc=f'replay x{n}')
  for t in range(0, args.step - 1, args.chunk):  # the soak's scans, the last one cut short
    ks = keys[t:min(t + args.chunk, args.step - 1)]
    state = scan(state, ks)
    bar.update(ks.shape[0])
  bar.close()
  batch_next, action = jax.jit(body)(state, keys[args.step - 1])
  one = jax.tree.map(lambda x: x[h], state)
  act = jax.tree.map(lambda x: x[h], action)
  print(
      f'house {h} at t = {int(one.t)}, action {jax.tree.map(lambda x: np.asarray(x).tolist(), act)}'
  )
  report('before the step:', one, cfg)
  report('the step in the batch:', jax.tree.map(lambda x: x[h], batch_next), cfg)
  report('the step alone:', jax.jit(env.step)(one, act), cfg)
  if args.save:
    with open(args.save, 'wb') as f:
      pickle.dump((jax.tree.map(np.asarray, one), jax.tree.map(np.asarray, act)), f)
    print('saved', args.save)


if __name__ == '__main__':
  main()
