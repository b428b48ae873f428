"""The envs a play session can run (--env) and the people's third-person view of them.

Shared by the backend and the view's child process (viewer.py), which builds the same env on its
own; neither imports the other for it.
"""
from __future__ import annotations

import copy

import jax
import numpy as np

from playhouse_mjx import specs

ENVS = ('tiny', 'default', 'fake')


class PlayError(ValueError):
  """A bad command-line choice (names the option, its allowed values and how to fix it)."""


def make_env(env_name: str, episode_steps: int | None = None):
  """(env, cfg, is_fake) for --env (and --episode-steps, default: the config's)."""
  import playhouse_mjx as ph  # pylint: disable=g-import-not-at-top
  if env_name not in ENVS:
    raise PlayError(f'--env {env_name!r}: choose one of {", ".join(ENVS)}')
  if env_name == 'fake':
    from playhouse_mjx.datasets import fake  # pylint: disable=g-import-not-at-top
    cfg = fake.fake_config(episode_steps=episode_steps or 600)
    return fake.FakeEnv(cfg, fail_prob=0.0, instr_every=150), cfg, True
  from playhouse_mjx.env import Playhouse  # pylint: disable=g-import-not-at-top
  cfg = ph.tiny_config() if env_name == 'tiny' else ph.default_config()
  if episode_steps is not None:
    if episode_steps < 1:
      raise PlayError(f'--episode-steps {episode_steps}: must be >= 1 (15 steps = 1 s)')
    cfg.episode_steps = int(episode_steps)
  return Playhouse(cfg), cfg, False


def third_person_fn(env, cfg, is_fake: bool, size):
  """state -> u8[H, W, 3] people's view at `size` (the fake env: its frame scaled up)."""
  if is_fake or not hasattr(env, 'render_human'):
    f = max(1, round(size[0] / specs.IMG_H))
    return lambda s: np.kron(np.asarray(s.obs['rgb']), np.ones((f, f, 1), np.uint8))
  from playhouse_mjx import render as render_lib  # pylint: disable=g-import-not-at-top
  view_cfg = copy.deepcopy(cfg)
  view_cfg.human_view = tuple(size)
  return jax.jit(lambda s: render_lib.render_human(s, view_cfg))
