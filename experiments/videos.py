"""GIFs of single probe episodes (agent or expert) with the instruction and answers shown.

Each frame, one per macro step (8 env steps, 3.75 Hz of play; the GIF plays it at 2x), puts the
solver's 96x72 view (scaled x3) beside the human view and writes the setter's utterance and the
solver's last utterance underneath.
"""
from __future__ import annotations

import os

import imageio.v2 as imageio
import jax
import numpy as np
from PIL import Image, ImageDraw


def _caption(img: np.ndarray, lines: list[str]) -> np.ndarray:
  h, w = img.shape[:2]
  canvas = Image.new('RGB', (w, h + 14 * len(lines) + 6), (20, 20, 20))
  canvas.paste(Image.fromarray(img), (0, 0))
  d = ImageDraw.Draw(canvas)
  for i, line in enumerate(lines):
    d.text((4, h + 3 + 14 * i), line[:100], fill=(235, 235, 235))
  return np.asarray(canvas)


def _views(env):
  """One jitted function (compiled once per episode) from a batch-of-1 state to everything a frame
  shows: both camera images and the fields of the caption. Rendering op by op (eagerly) took
  minutes per GIF."""

  def views(states):
    s = jax.tree.map(lambda x: x[0], states)
    g = s.game
    return dict(solver=env.render(s),
                human=env.render_human(s),
                setter_text=g.setter_text,
                solver_text=g.solver_text,
                t=s.t,
                success=g.n_success > 0)

  return jax.jit(views)


def _frame(v: dict, decode) -> np.ndarray:
  """A GIF frame from `_views`' output (numpy arrays)."""
  solver, human = np.asarray(v['solver']), np.asarray(v['human'])
  big = np.kron(solver, np.ones((3, 3, 1), np.uint8))
  hh = max(big.shape[0], human.shape[0])
  pad = lambda a: np.pad(a, ((0, hh - a.shape[0]), (0, 0), (0, 0)))
  img = np.concatenate([pad(big), np.zeros((hh, 6, 3), np.uint8), pad(human)], axis=1)
  lines = [
      f'setter: {decode(np.asarray(v["setter_text"]))}',
      f'solver: {decode(np.asarray(v["solver_text"]))}',
      f't={int(v["t"])}  success={bool(v["success"])}'
  ]
  return _caption(img, lines)


def record_probe(policy, probe: str, env_config, path: str, seed: int = 0) -> dict:
  """Roll out one episode of `probe` with `policy` (the evaluate.py protocol) and write a GIF."""
  from playhouse_mjx import evaluate as ev, probes as probes_lib, specs
  from playhouse_mjx.env import Playhouse
  from playhouse_mjx.language import tokenizer
  cfg = probes_lib.probe_config(probe, env_config)
  env = Playhouse(cfg)
  pid = probes_lib.PROBE_NAMES.index(probe)
  key = jax.random.key(seed)
  states = jax.jit(jax.vmap(lambda k: ev.reset_probe(env, k, pid)))(key[None])
  carry = policy.init(jax.random.fold_in(key, 1), 1, states)
  advance = jax.jit(lambda s, c, k: policy.advance(env, s, c, k))
  views = _views(env)
  frames = [_frame(jax.device_get(views(states)), tokenizer.decode)]
  n = probes_lib.probe_steps(probe) // specs.MACRO
  for i in range(n):
    states, carry = advance(states, carry, jax.random.fold_in(key, 100 + i))
    v = jax.device_get(views(states))
    frames.append(_frame(v, tokenizer.decode))
    if v['success'] and i + 4 < n:  # show a few frames after success
      n = i + 4
  os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
  imageio.mimsave(path, frames, duration=1 / 7.5, loop=0)
  return {'path': path, 'frames': len(frames), 'success': bool(states.game.n_success[0] > 0)}
