"""Two short GIFs of the 'mjx' physics for docs/img/: a ball rolling on after the avatar walks into
it, and a block tumbling off a furniture top onto the floor (tiny house, the avatar's own 96x72
view shown 3x, 15 Hz).

    python benchmarks/make_mjx_gifs.py --out docs/img     # ~5 min on 2 CPU cores, mostly compile

It prints what each clip shows in numbers (how far the ball rolled, where the block came to rest),
so the pictures are checked, not only drawn.
"""
from __future__ import annotations

import argparse
import os

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np

import playhouse_mjx as phx
from playhouse_mjx import catalogue as cat
from playhouse_mjx import physics
from playhouse_mjx import physics_mjx
from playhouse_mjx import specs


def _one_object(objects, name, pos, vel=(0, 0, 0), angvel=(0, 0, 0), resting=True):
  """Only slot 0 present: a red `name` at `pos` (upright), with the given velocities."""
  c = cat.OBJECT_NAMES.index(name)
  red = [n for n, _ in cat.COLOURS].index('red')
  O = objects.mask.shape[0]
  f32 = lambda x: jnp.asarray(x, jnp.float32)
  return objects.replace(mask=jnp.arange(O) == 0,
                         category=objects.category.at[0].set(c),
                         colour=objects.colour.at[0].set(red),
                         half=objects.half.at[0].set(f32(cat.OBJ_HALF[c])),
                         pos=objects.pos.at[0].set(f32(pos)),
                         quat=objects.quat.at[0].set(f32([1, 0, 0, 0])),
                         vel=objects.vel.at[0].set(f32(vel)),
                         angvel=objects.angvel.at[0].set(f32(angvel)),
                         resting=objects.resting.at[0].set(resting))


def _action(move=(50, 50), noop=0):
  a = specs.noop_action()
  a.update(move=jnp.asarray(move, jnp.int32), move_noop=jnp.asarray(noop, jnp.int32))
  return a


def _clear_of_solids(h, xy, margin):
  """True where the point xy is inside a room and at least `margin` (m) from every solid box."""
  rooms = np.asarray(h.room_rect)[np.asarray(h.room_mask)]
  inside = np.any((rooms[:, 0] + margin < xy[0]) & (xy[0] < rooms[:, 2] - margin) &
                  (rooms[:, 1] + margin < xy[1]) & (xy[1] < rooms[:, 3] - margin))
  solid = np.asarray(h.box_mask & h.box_solid)
  c, half = np.asarray(h.box_center)[solid, :2], np.asarray(h.box_half)[solid, :2]
  gap = np.max(np.abs(xy - c) - half, axis=1)
  return bool(inside and np.all(gap > margin))


def _tumble_setup(st):
  """A furniture top with free floor beside it: (solver facing it, block on its side edge)."""
  h = st.house
  surfs = np.nonzero(np.asarray(h.surf_mask & (h.surf_furn >= 0) & ~h.surf_container))[0]
  hz = cat.OBJ_HALF[cat.OBJECT_NAMES.index('block'), 2]
  for k in surfs:
    rect, z = np.asarray(h.surf_rect[k]), float(h.surf_z[k])
    if z < 0.3:
      continue
    mid, size = 0.5 * (rect[:2] + rect[2:]), 0.5 * (rect[2:] - rect[:2])
    for view in range(4):  # the avatar looks at the top along +-x or +-y ...
      d = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]][view], np.float64)
      side = np.array([-d[1], d[0]])  # ... and the block goes off the edge across its view
      eye = mid - d * (np.abs(d) @ size + 1.6)
      land = mid + side * (np.abs(side) @ size + 0.25)
      if _clear_of_solids(h, eye, 0.35) and _clear_of_solids(h, land, 0.2):
        half = cat.OBJ_HALF[cat.OBJECT_NAMES.index('block'), 0]
        edge = mid + side * (np.abs(side) @ size + 0.6 * half)  # over the edge: it tips off
        yaw = float(np.arctan2(d[1], d[0]))
        solver = st.solver.replace(pos=jnp.asarray(eye, jnp.float32),
                                   yaw=jnp.float32(yaw),
                                   pitch=jnp.float32(-0.45))  # top and floor in view
        block = dict(pos=(edge[0], edge[1], z + hz + 0.002),
                     vel=(0.5 * side[0], 0.5 * side[1], 0),
                     angvel=(0.0, 0.0, 1.0))
        return solver, block, z
  raise RuntimeError('no furniture top with free floor beside it in this house: try --seed')


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--out', default='docs/img')
  p.add_argument('--seed', type=int, default=0, help='house seed (tiny config)')
  p.add_argument('--steps', type=int, default=30, help='env steps per clip (15 per second)')
  args = p.parse_args()
  os.makedirs(args.out, exist_ok=True)
  cfg = phx.tiny_config()
  cfg.physics = 'mjx'
  env = phx.Playhouse(cfg)
  st = jax.jit(env.reset)(jax.random.PRNGKey(args.seed))
  step = jax.jit(lambda h, o, s, a: physics_mjx.step(h, o, s, st.setter, a, cfg))
  render = jax.jit(env.render)
  draw = lambda s: np.kron(np.asarray(render(s)), np.ones((3, 3, 1), np.uint8))

  def clip(name, h, objs, solver, actions):
    frames = []
    for a in actions:
      frames.append(draw(st.replace(house=h, objects=objs, solver=solver)))
      objs, solver, _ = step(h, objs, solver, a)
    frames.append(draw(st.replace(house=h, objects=objs, solver=solver)))
    path = f'{args.out}/{name}.gif'
    imageio.mimsave(path, frames, duration=1 / 15, loop=0)
    print(f'wrote {path} ({len(frames)} frames)', flush=True)
    return objs, solver

  # 1. The avatar walks into a ball (walls only, so it rolls freely), then stands still.
  h = st.house
  empty = h.replace(box_mask=h.box_mask & (h.box_furn < 0), furn_mask=h.furn_mask & False)
  sv = st.solver.replace(pitch=jnp.float32(-0.6))  # looking down at the floor ahead
  fwd = np.asarray([np.cos(float(sv.yaw)), np.sin(float(sv.yaw))])
  start = np.concatenate(
      [np.asarray(sv.pos) + 1.5 * fwd, [cat.OBJ_HALF[cat.OBJECT_NAMES.index('ball'), 2]]])
  walk = [_action(move=(50, 100)) if t < 15 else _action(noop=1) for t in range(args.steps)]
  objs, solver_end = clip('mjx_ball_push', empty, _one_object(st.objects, 'ball', start), sv, walk)
  rolled = float(np.dot(np.asarray(objs.pos[0, :2]) - start[:2], fwd))
  print(
      f'ball: rolled {rolled:.2f} m ahead of where it stood; the avatar walked '
      f'{float(np.dot(np.asarray(solver_end.pos - sv.pos), fwd)):.2f} m',
      flush=True)

  # 2. A block slides off the side of a furniture top and tumbles to the floor.
  solver, block, top_z = _tumble_setup(st)
  objs = _one_object(st.objects, 'block', block['pos'], block['vel'], block['angvel'], False)
  still = [_action(noop=1)] * args.steps
  objs, _ = clip('mjx_tumble', h, objs, solver, still)
  bottom = float(objs.pos[0, 2] - physics.object_world_half(objs)[0, 2])
  print(
      f'block: left a top at z={top_z:.2f} m, ended with its bottom at z={bottom:.3f} m, '
      f'resting={bool(objs.resting[0])}',
      flush=True)


if __name__ == '__main__':
  main()
