"""GIFs of single probe episodes (agent or expert) with the instruction and answers shown.

The episodes are those the probe evaluation scored (`evaluate(..., record=...)` keeps the first
episode's states), drawn afterwards with one compiled renderer per probe group: no policy is
rolled out or compiled again for a GIF.

Each frame, one per macro step (8 env steps, 3.75 Hz of play; the GIF plays it at 2x), puts the
solver's 96x72 view (scaled x3) beside the human view and writes the setter's utterance and the
solver's last utterance underneath.
"""
from __future__ import annotations

import os
from typing import Any

import imageio.v2 as imageio
import jax
import ml_collections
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


def _views(env, compiler_options=None):
  """One jitted function from a trajectory (states with a leading time axis, as
  `evaluate(record=...)` returns them) to everything its frames show: both camera images and the
  caption's fields, all frames in one call. Rendering op by op (eagerly) took minutes per GIF."""

  def one(s):
    g = s.game
    return dict(solver=env.render(s),
                human=env.render_human(s),
                setter_text=g.setter_text,
                solver_text=g.solver_text,
                t=s.t,
                success=g.n_success > 0)

  return jax.jit(jax.vmap(one), compiler_options=compiler_options)


def _frame(v: dict, decode) -> np.ndarray:
  """A GIF frame from one time step of `_views`' output (numpy arrays)."""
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


def write_gif(trajectory: Any,
              probe: str,
              env_config: ml_collections.ConfigDict,
              path: str,
              cache: dict | None = None,
              compiler_options: dict | None = None) -> dict:
  """A GIF of one recorded probe episode (`evaluate(..., record=(probe,))`), stopped a few frames
  after its success. `cache` (a dict the caller keeps) holds the env and compiled views per probe
  group, so the GIFs of several policies and probes of one group compile once."""
  from playhouse_mjx import probes as probes_lib
  from playhouse_mjx.env import Playhouse
  from playhouse_mjx.language import tokenizer
  cache = {} if cache is None else cache
  spec = probes_lib.PROBES[probe]  # the house switches decide the renderer; the probe does not
  ck = (env_config.to_json(), bool(spec.get('drum')), bool(spec.get('clear')))
  if ck not in cache:
    cache[ck] = _views(Playhouse(probes_lib.group_config((probe,), env_config)), compiler_options)
  v = jax.device_get(cache[ck](trajectory))
  won = np.flatnonzero(np.asarray(v['success']))
  n = len(v['t']) if not len(won) else min(len(v['t']), int(won[0]) + 4)
  frames = [_frame(jax.tree.map(lambda x: x[i], v), tokenizer.decode) for i in range(n)]
  os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
  imageio.mimsave(path, frames, duration=1 / 7.5, loop=0)
  return {'path': path, 'frames': len(frames), 'success': bool(len(won))}
