"""Write example pictures: the solver's 96x72 view (upscaled 3x) and the human views for a few
seeds as PNG, plus a short GIF of the solver view while turning, into docs/img/.

    python benchmarks/make_pictures.py --seeds 0,1,2 --out docs/img
"""
from __future__ import annotations

import argparse
import os

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np

import playhouse_mjx as phx


def _up(img, k=3):
  return np.kron(np.asarray(img), np.ones((k, k, 1), np.uint8))


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--seeds', default='0,1,2')
  p.add_argument('--out', default='docs/img')
  p.add_argument('--gif-steps', type=int, default=24)
  args = p.parse_args()
  os.makedirs(args.out, exist_ok=True)
  env = phx.Playhouse(phx.default_config())
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  chase = jax.jit(lambda s: env.render_human(s, 'chase'))
  top = jax.jit(lambda s: env.render_human(s, 'top'))
  seeds = [int(s) for s in args.seeds.split(',')]
  for seed in seeds:
    s = reset(jax.random.PRNGKey(seed))
    imageio.imwrite(f'{args.out}/solver_seed{seed}.png', _up(s.obs['rgb']))
    imageio.imwrite(f'{args.out}/chase_seed{seed}.png', np.asarray(chase(s)))
    imageio.imwrite(f'{args.out}/top_seed{seed}.png', np.asarray(top(s)))
  # GIF: turn slowly on the spot, then walk forward a little
  s = reset(jax.random.PRNGKey(seeds[0]))
  a = env.noop_action()
  a['move_noop'] = jnp.asarray(0)
  frames = []
  for t in range(args.gif_steps):
    a['look'] = jnp.asarray([35, 25], jnp.int32)
    a['move'] = jnp.asarray([50, 70 if t > args.gif_steps // 2 else 50], jnp.int32)
    s = step(s, a)
    frames.append(_up(s.obs['rgb'], 2))
  imageio.mimsave(f'{args.out}/solver_walk.gif', frames, duration=0.1, loop=0)
  print('wrote', sorted(os.listdir(args.out)))


if __name__ == '__main__':
  main()
