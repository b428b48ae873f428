"""Throughput of the Playhouse: env-steps/s (physics + game, no rendering) and rendered frames/s.

Prints one JSON line per (measure, batch size) with the device name. Works on CPU and GPU:
    python benchmarks/bench_env.py --batch-sizes 64,256 --steps 20
    python benchmarks/bench_env.py --batch-sizes 1024,4096,16384 --steps 100   # on a GPU
--device-agnostic only uses jax.default_backend() and never asks for a specific platform.
--render-baseline REV also times `playhouse_mjx/render.py` as it was at git revision REV, in the
same run and on the same states (interleaved repeats, so load on a shared machine hits both alike),
and reports how many pixels the two renderers disagree on:
    python benchmarks/bench_env.py --batch-sizes 64,256 --render-baseline 8540301  # pre-rewrite
--physics mjx,kinematic times the physics backends side by side in one run (same batch sizes and
actions, one backend after the other at each batch size; `physics` names each line):
    python benchmarks/bench_env.py --physics mjx,kinematic --batch-sizes 64,256 --skip-render
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

import playhouse_mjx as phx
from playhouse_mjx import specs

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from variants import preset_config  # noqa: E402  (benchmarks/ is not a package)


def _actions(key, n):
  ks = jax.random.split(key, len(specs.ACTION_SPEC))
  a = {
      k: jax.random.randint(kk, (n,) + shape, 0, nv)
      for kk, (k, (shape, nv)) in zip(ks, specs.ACTION_SPEC.items())
  }
  a['move_noop'] = jnp.zeros((n,), jnp.int32)
  return a


def _render_at(rev):
  """`render` of playhouse_mjx/render.py at git revision rev, loaded as a separate module."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  src = subprocess.run(['git', 'show', f'{rev}:playhouse_mjx/render.py'],
                       cwd=root,
                       check=True,
                       capture_output=True,
                       text=True).stdout
  with tempfile.NamedTemporaryFile('w', suffix='.py', delete=False) as f:
    f.write(src)
  spec = importlib.util.spec_from_file_location(f'render_at_{rev}', f.name)
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  os.unlink(f.name)
  return module.render


def _time_renders(renders, state, n, frames, repeats):
  """frames/s of each jitted render (`repeats` rounds, interleaved), first-call s and images."""
  images, first = {}, {}
  for k, r in renders.items():
    t0 = time.perf_counter()
    images[k] = jax.block_until_ready(r(state))
    first[k] = time.perf_counter() - t0
  fps = {k: [] for k in renders}
  for _ in range(repeats):
    for k, r in renders.items():
      t0 = time.perf_counter()
      for _ in range(frames):
        rgb = r(state)
      jax.block_until_ready(rgb)
      fps[k].append(n * frames / (time.perf_counter() - t0))
  return fps, first, images


def time_steps(env, physics, n, args, info):
  """env-steps/s of `env` at batch n (physics + game, no render): (last state, JSON record)."""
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
  rates, secs = [], []
  for _ in range(args.repeats_steps):
    t0 = time.perf_counter()
    state = jax.block_until_ready(run(state, acts))
    secs.append(time.perf_counter() - t0)
    rates.append(n * args.steps / secs[-1])
  return state, dict(measure='env_steps_per_s',
                     physics=physics,
                     batch=n,
                     value=max(rates),
                     all=[round(x, 1) for x in rates],
                     steps=args.steps,
                     seconds=min(secs),
                     first_call_s=t_compile,
                     reset_first_call_s=t_reset,
                     **info)


def main():
  p = argparse.ArgumentParser()
  p.add_argument('--batch-sizes', default='64,256')
  p.add_argument('--steps', type=int, default=20, help='timed env steps per batch size')
  p.add_argument('--frames', type=int, default=3, help='timed render calls per batch size')
  p.add_argument('--config', default='default', choices=['default', 'tiny'])
  p.add_argument('--device-agnostic',
                 action='store_true',
                 help='run on whatever jax.default_backend() is (CPU or GPU)')
  p.add_argument('--physics',
                 default='kinematic',
                 help="comma list of cfg.physics backends to time ('kinematic', 'mjx')")
  p.add_argument('--repeats-steps',
                 type=int,
                 default=1,
                 help='timed env-step rounds per backend and batch size (best and all reported)')
  p.add_argument('--machine', default='', help='free-text machine description for the JSON')
  p.add_argument('--skip-render', action='store_true')
  p.add_argument('--repeats', type=int, default=3, help='timed render rounds (best and median)')
  p.add_argument('--render-baseline',
                 default='',
                 help='git revision whose render.py is timed alongside the current one')
  args = p.parse_args()
  backends = args.physics.split(',')
  envs = {}
  for b in backends:
    cfg = preset_config(args.config, b)
    envs[b] = phx.Playhouse(cfg)
  env = envs[backends[0]]
  dev = jax.devices()[0]
  info = dict(device=dev.device_kind,
              platform=dev.platform,
              backend=jax.default_backend(),
              config=args.config,
              jax=jax.__version__,
              machine=args.machine)
  base = _render_at(args.render_baseline) if args.render_baseline else None
  for n in [int(x) for x in args.batch_sizes.split(',')]:
    for b in backends:
      state, rec = time_steps(envs[b], b, n, args, info)
      print(json.dumps(rec), flush=True)
    if args.skip_render:
      continue
    renders = {'current': jax.jit(jax.vmap(env.render))}
    if base is not None:
      renders[args.render_baseline] = jax.jit(jax.vmap(lambda s: base(s, cfg)))
    fps, first, images = _time_renders(renders, state, n, args.frames, args.repeats)
    for k, v in fps.items():
      extra = {}
      if k != 'current':
        diff = jnp.max(jnp.abs(images[k].astype(jnp.int32) - images['current'].astype(jnp.int32)),
                       -1)
        extra = dict(pixels_differing=float(jnp.mean(diff > 0)),
                     pixels_differing_gt8=float(jnp.mean(diff > 8)))
      print(json.dumps(
          dict(measure='frames_per_s',
               batch=n,
               renderer=k,
               value=max(v),
               median=sorted(v)[len(v) // 2],
               all=[round(x, 1) for x in v],
               frames=args.frames,
               first_call_s=first[k],
               **extra,
               **info)),
            flush=True)


if __name__ == '__main__':
  main()
