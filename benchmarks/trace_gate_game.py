"""Step-by-step trace of expert gate games, to see why one failed (bench_expert_gate.py prints ids).

    python benchmarks/trace_gate_game.py --physics mjx --config tiny --prompt together --seed 2 \
        --ids 32,33 --from-step 46 --steps 70

A game is `gate.game_keys(seed, prompt, [id])`, as in the gate; the games run batched together
(as the gate runs them; numerics may differ from a batch of another size, so a failure seen in the
gate may not repeat here). From --from-step on, one line per game and step: the solver's position,
the held object, the instruction's first two objects (position, velocity, spin, at rest), the
objects on or in its furniture (clear, what_on) and the objects not at rest (height, speed,
spin, how far they moved and turned in the step); a game whose
state turns non-finite is reported at that step and then left out. The last line is JSON: for
each game, success, the step the instruction ended (-1: never), and the first non-finite step
(-1: none).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

import playhouse_mjx as ph
from playhouse_mjx import catalogue as cat
from playhouse_mjx.expert import gate
from playhouse_mjx.language import relations as rel

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from variants import preset_config  # noqa: E402  (benchmarks/ is not a package)


def rounded(x, digits: int) -> list:
  """A rounded list for printing (float64 first, so 7.45 does not print as 7.449999809)."""
  return np.round(np.asarray(x, np.float64), digits).tolist()


def _turn(q, q0) -> float:
  """Degrees between two unit quaternions (w, x, y, z)."""
  c = abs(float(np.dot(np.asarray(q, np.float64), np.asarray(q0, np.float64))))
  return float(np.degrees(2 * np.arccos(min(c, 1.0))))


def _finite(tree, j) -> bool:
  return all(bool(np.all(np.isfinite(np.asarray(x[j])))) for x in jax.tree.leaves(tree))


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--prompt',
                 required=True,
                 help='gate type (gate.TYPES), e.g. together, clear, drum_lift')
  p.add_argument('--ids', required=True, help='comma list of game ids')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--config', default='tiny', choices=sorted(ph.PRESETS))
  p.add_argument('--physics', default='kinematic', choices=['kinematic', 'mjx'])
  p.add_argument('--from-step', type=int, default=0, help='first step to print')
  p.add_argument('--steps', type=int, default=0, help='steps to run (default instr_timeout)')
  args = p.parse_args()
  cfg = preset_config(args.config, args.physics)
  ids = [int(x) for x in args.ids.split(',')]
  runner = gate.Runner(gate.type_config(cfg, args.prompt), chunk=1)
  mask = gate.prompt_variants(args.prompt)
  carry, ok = runner.start(gate.game_keys(args.seed, args.prompt, ids),
                           jnp.asarray(np.broadcast_to(mask, (len(ids),) + mask.shape)),
                           np.full((len(ids),), gate.drum_only(args.prompt)))
  first_bad = {i: -1 for i in ids}
  for t in range(1, (args.steps or runner.steps) + 1):
    prev_pos, prev_quat = np.asarray(carry[0].objects.pos), np.asarray(carry[0].objects.quat)
    carry = runner.run_chunk(carry)
    st = carry[0]
    o = st.objects
    on_furn = jax.vmap(rel.furniture_objects)(st.house, o, st.game.args[:, 2])
    for j, gid in enumerate(ids):
      if first_bad[gid] >= 0:
        continue
      if not _finite((o.pos, o.vel, o.angvel, st.solver.pos), j):
        first_bad[gid] = t
        print(f'step {t} game {gid}: the state is not finite from here on', flush=True)
        continue
      if t < args.from_step:
        continue
      a = np.asarray(st.game.args[j])
      parts = [
          f'step {t} game {gid}', f'solver {rounded(st.solver.pos[j], 3)}',
          f'held {int(st.solver.held[j])}'
      ]
      for k in (int(a[0]), int(a[1])):
        if k >= 0:
          parts.append(f'{k}:{cat.OBJECT_NAMES[int(o.category[j, k])]} '
                       f'pos {rounded(o.pos[j, k], 3)} '
                       f'vel {rounded(o.vel[j, k], 2)} '
                       f'spin {rounded(o.angvel[j, k], 1)} '
                       f'rest {bool(o.resting[j, k])}')
      if int(a[2]) >= 0:  # clear, what_on, ...: what rests on / in the instruction's furniture
        on = np.nonzero(np.asarray(on_furn[j]))[0].tolist()
        parts.append(f'on furniture {int(a[2])}: {on}')
      moving = np.nonzero(np.asarray(o.mask[j]) & ~np.asarray(o.resting[j]))[0].tolist()
      parts.append('not at rest ' + ', '.join(
          f'{k}:{cat.OBJECT_NAMES[int(o.category[j, k])]} z {float(o.pos[j, k, 2]):.3f} '
          f'|v| {np.linalg.norm(np.asarray(o.vel[j, k])):.2f} '
          f'|w| {np.linalg.norm(np.asarray(o.angvel[j, k])):.1f} '
          f'moved {np.linalg.norm(np.asarray(o.pos[j, k]) - prev_pos[j, k]):.3f} m '
          f'turned {_turn(o.quat[j, k], prev_quat[j, k]):.0f} deg' for k in moving))
      print(' | '.join(parts), flush=True)
    if bool(jnp.all((carry[3] >= 0) | ~ok)):
      break
  st = carry[0]
  print(
      json.dumps({
          str(gid):
              dict(feasible=bool(ok[j]),
                   success=bool(st.game.n_success[j] > 0),
                   t_end=int(carry[3][j]),
                   first_non_finite=first_bad[gid]) for j, gid in enumerate(ids)
      }))


if __name__ == '__main__':
  main()
