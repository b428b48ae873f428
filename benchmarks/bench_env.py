"""Throughput of the Playhouse: env-steps/s (physics + game, no rendering) and rendered frames/s.

Prints one JSON line per (measure, batch size) with the device name. Works on CPU and GPU:
    python benchmarks/bench_env.py --batch-sizes 64,256 --steps 20
    python benchmarks/bench_env.py --batch-sizes 1024,4096,16384 --steps 100   # on a GPU
--device-agnostic only uses jax.default_backend() and never asks for a specific platform.
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp

import playhouse_mjx as phx
from playhouse_mjx import specs


def _actions(key, n):
  ks = jax.random.split(key, len(specs.ACTION_SPEC))
  a = {k: jax.random.randint(kk, (n,) + shape, 0, nv)
       for kk, (k, (shape, nv)) in zip(ks, specs.ACTION_SPEC.items())}
  a['move_noop'] = jnp.zeros((n,), jnp.int32)
  return a


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--batch-sizes', default='64,256')
  p.add_argument('--steps', type=int, default=20, help='timed env steps per batch size')
  p.add_argument('--frames', type=int, default=3, help='timed render calls per batch size')
  p.add_argument('--config', default='default', choices=['default', 'tiny'])
  p.add_argument('--device-agnostic', action='store_true',
                 help='run on whatever jax.default_backend() is (CPU or GPU)')
  p.add_argument('--skip-render', action='store_true')
  args = p.parse_args()
  cfg = phx.default_config() if args.config == 'default' else phx.tiny_config()
  cfg.render_every_step = False
  env = phx.Playhouse(cfg)
  dev = jax.devices()[0]
  info = dict(device=dev.device_kind, platform=dev.platform, backend=jax.default_backend(),
              config=args.config, jax=jax.__version__)
  for n in [int(x) for x in args.batch_sizes.split(',')]:
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    t0 = time.perf_counter()
    state = jax.block_until_ready(jax.jit(jax.vmap(env.reset))(keys))
    t_reset = time.perf_counter() - t0
    acts = _actions(jax.random.PRNGKey(1), n)

    @jax.jit
    def run(s, a):  # `steps` physics steps in one scan (no Python dispatch in the timing)
      def body(s, _):
        return jax.vmap(env.step)(s, a), None
      return jax.lax.scan(body, s, None, length=args.steps)[0]

    t0 = time.perf_counter()
    state = jax.block_until_ready(run(state, acts))
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    state = jax.block_until_ready(run(state, acts))
    dt = time.perf_counter() - t0
    print(json.dumps(dict(measure='env_steps_per_s', batch=n, value=n * args.steps / dt,
                          steps=args.steps, seconds=dt, first_call_s=t_compile,
                          reset_first_call_s=t_reset, **info)), flush=True)
    if args.skip_render:
      continue
    render = jax.jit(jax.vmap(env.render))
    jax.block_until_ready(render(state))
    t0 = time.perf_counter()
    for _ in range(args.frames):
      rgb = render(state)
    jax.block_until_ready(rgb)
    dt = time.perf_counter() - t0
    print(json.dumps(dict(measure='frames_per_s', batch=n, value=n * args.frames / dt,
                          frames=args.frames, seconds=dt, **info)), flush=True)


if __name__ == '__main__':
  main()
