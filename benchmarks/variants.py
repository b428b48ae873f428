"""The env config a benchmark runs: house by name, physics backend, `key=value` overrides."""
from __future__ import annotations

import playhouse_mjx as phx


def env_overrides(cfg, items, where: str = '--set'):
  """`cfg` with each `key=value` of `items` set (typed like the default) and validated.

  A key that is not in the env config, or a value out of range, stops with a message that names
  it and lists the MJX keys, instead of silently benchmarking the default.
  """
  for item in items:
    key, sep, value = item.partition('=')
    if not sep or key not in cfg:
      raise SystemExit(f'{where}: {item!r} is not key=value with a key of the env config '
                       '(e.g. mjx_static_slots=4); MJX keys: ' +
                       ', '.join(k for k in cfg if k.startswith('mjx_')))
    cfg[key] = type(cfg[key])(value)
  try:
    phx.validate(cfg)
  except ValueError as e:
    raise SystemExit(f'{where}: {e}') from None
  return cfg


def preset_config(name: str, physics: str, overrides=(), where: str = '--set'):
  """The house preset `name` (playhouse_mjx.PRESETS) with `physics`, no per-step rendering (the
  benchmarks time or check physics and game, not frames) and `overrides` applied and validated."""
  cfg = phx.preset(name)
  cfg.render_every_step = False
  cfg.physics = physics
  return env_overrides(cfg, overrides, where)
