"""Physics soak: many houses, many random-action steps; counts everything physically wrong.

    python benchmarks/soak_physics.py --houses 256 --steps 1000 --out benchmarks/results/soak_gpu.json
    python benchmarks/soak_physics.py --houses 8 --steps 200 --out /tmp/soak_cpu.json   # CPU
    python benchmarks/soak_physics.py --physics mjx --config tiny --houses 8 --steps 200  # MJX

Counts (all must be 0): NaNs, objects below the floor, objects outside the house, objects inside
walls/furniture, avatar escapes (see physics.violations), summed over houses and steps; plus how
many grabs happened (random play must actually carry things around). Writes JSON to --out, with
`offenders`: for each violation, the houses that hit it and the first step (1-based, = state.t)
they did. A house is `jax.random.split(jax.random.PRNGKey(seed), houses)[i]` passed to reset;
`--dump_actions PATH` saves every offender's actions up to that step (npz) to replay it alone.
A progress bar counts steps; after every chunk --out holds the counts so far (`partial: true`), so
a run stopped early keeps what it found.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

import playhouse_mjx as phx
from playhouse_mjx import physics, specs

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from variants import preset_config  # noqa: E402  (benchmarks/ is not a package)


def main():
  t_start = time.perf_counter()
  p = argparse.ArgumentParser()
  p.add_argument('--houses', type=int, default=8)
  p.add_argument('--steps', type=int, default=200)
  p.add_argument('--chunk', type=int, default=100, help='steps per jitted scan')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--config', default='default', choices=list(phx.PRESETS))
  p.add_argument('--physics',
                 default='kinematic',
                 choices=['kinematic', 'mjx'],
                 help='cfg.physics backend')
  p.add_argument('--out', default='/tmp/soak_physics.json')
  p.add_argument('--dump_actions', default='', help='npz of the offending houses\' actions')
  p.add_argument('--machine', default='', help='free text recorded in the JSON (e.g. shared CPU)')
  p.add_argument('--set',
                 nargs='*',
                 default=[],
                 help='env config overrides key=value (e.g. mjx_static_slots=4), recorded')
  args = p.parse_args()
  cfg = preset_config(args.config, args.physics, args.set)
  env = phx.Playhouse(cfg)
  n = args.houses
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(args.seed), n))

  @jax.jit
  def run(state, keys):

    def body(s, k):
      a = play_actions(s, k, cfg)
      s = jax.vmap(env.step)(s, a)
      per_house = jax.vmap(lambda st: physics.violations(st, cfg))(s)
      v = {k: jnp.sum(x) for k, x in per_house.items()}
      v['grabs'] = jnp.sum(s.metrics['grabbed'])
      v['releases'] = jnp.sum(s.metrics['released'])
      return s, (v, per_house, a if args.dump_actions else None)

    return jax.lax.scan(body, state, keys)

  totals, first, actions = {}, {}, []
  t0 = time.perf_counter()
  done = 0
  bar = tqdm(total=args.steps, unit='step', desc=f'soak {args.physics} x{n}')
  for keys in chunk_keys(args.seed, args.steps, args.chunk):
    state, (v, per_house, a) = run(state, keys)
    for name, x in v.items():
      totals[name] = totals.get(name, 0) + int(np.sum(np.asarray(x)))
    for name, x in per_house.items():  # x: [chunk, n] counts
      for step, house in zip(*np.nonzero(np.asarray(x))):
        first.setdefault(name, {}).setdefault(int(house), done + int(step) + 1)
    if args.dump_actions:
      actions.append(jax.tree.map(np.asarray, a))
    done += args.chunk
    bar.update(args.chunk)
    bar.set_postfix(bad=sum(totals[k] for k in VIOLATIONS))
    if done < args.steps:
      _write(args.out, _result(args, n, done, t0, t_start, totals, first, partial=True))
  bar.close()
  res = _result(args, n, done, t0, t_start, totals, first, partial=False)
  if args.dump_actions and res['offenders']:
    acts = {k: np.concatenate([a[k] for a in actions]) for k in actions[0]}  # [steps, n, ...]
    out = {}
    for name, rows in res['offenders'].items():
      for r in rows:
        for k, x in acts.items():
          out[f'{name}/{r["house"]}/{k}'] = x[:r['step'], r['house']].astype(np.int16)
    np.savez_compressed(args.dump_actions, seed=args.seed, houses=n, **out)
  print(json.dumps(res))
  _write(args.out, res)


VIOLATIONS = ('nan', 'below_floor', 'outside_house', 'in_solid', 'avatar_escape')


def chunk_keys(seed: int, steps: int, chunk: int):
  """The soak's per-step keys, one [chunk, 2] array per jitted scan, in the order it uses them."""
  key = jax.random.PRNGKey(seed + 1)
  for _ in range(0, steps, chunk):
    key, k = jax.random.split(key)
    yield jax.random.split(k, chunk)


def _seek(s, target, cfg):
  """Look/move bins that steer towards object `target` (so random play does grab things)."""
  o, _ = physics.view_ray(s.solver, cfg)
  d = s.objects.pos[target] - o
  yaw_err = jnp.mod(jnp.arctan2(d[1], d[0]) - s.solver.yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
  pitch_err = jnp.arctan2(d[2], jnp.linalg.norm(d[:2])) - s.solver.pitch
  look = jnp.stack([
      specs.unit_to_bin(-yaw_err * 3, specs.LOOK_BINS),
      specs.unit_to_bin(pitch_err * 3, specs.LOOK_BINS)
  ])
  fwd = jnp.where(jnp.linalg.norm(d[:2]) > 1.0, 0.6, 0.0)
  move = jnp.stack([specs.MOVE_STILL, specs.unit_to_bin(fwd, specs.MOVE_BINS)])
  return look.astype(jnp.int32), move.astype(jnp.int32)


def play_actions(s, k, cfg) -> dict:
  """The soak's actions for a batch of states at one step (key k): in phases of 40 steps, seek an
  object and grab it (hold the button) / carry it around randomly / release it; 10% no-op steps."""
  n = s.t.shape[0]
  ks = jax.random.split(k, 11)
  a = {
      name: jax.random.randint(ks[i], (n,) + shape, 0, nv)
      for i, (name, (shape, nv)) in enumerate(specs.ACTION_SPEC.items())
  }
  phase = (s.t[0] // 40) % 3
  target = (s.t[0] // 120 + jnp.arange(n)) % cfg.num_objects
  look_s, move_s = jax.vmap(lambda st, tg: _seek(st, tg, cfg))(s, target)
  seeking = (phase == 0) & ~(s.solver.held >= 0)
  a['look'] = jnp.where(seeking[:, None], look_s, a['look'])
  a['move'] = jnp.where(seeking[:, None], move_s, a['move'])
  a['grab'] = jnp.where(phase == 2, 0,
                        jnp.where(seeking, (jax.random.uniform(ks[10], (n,)) < 0.5),
                                  1)).astype(jnp.int32)
  a['move_noop'] = (jax.random.uniform(ks[9], (n,)) < 0.1).astype(jnp.int32)
  return a


def _result(args, n, done, t0, t_start, totals, first, partial):
  """The soak's JSON record after `done` steps."""
  offenders = {
      name: [dict(house=h, step=t) for h, t in sorted(d.items())] for name, d in first.items()
  }
  return dict(houses=n,
              steps=done,
              config=args.config,
              physics=args.physics,
              seed=args.seed,
              seconds=time.perf_counter() - t0,
              wall_seconds=time.perf_counter() - t_start,
              device=jax.devices()[0].device_kind,
              machine=args.machine,
              overrides=args.set,
              date=time.strftime('%Y-%m-%d'),
              partial=partial,
              **totals,
              all_zero=all(totals[k] == 0 for k in VIOLATIONS),
              offenders=offenders)


def _write(path, res):
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  with open(path + '.tmp', 'w') as f:
    json.dump(res, f, indent=1)
  os.replace(path + '.tmp', path)


if __name__ == '__main__':
  main()
