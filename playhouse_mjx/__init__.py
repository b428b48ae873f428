"""playhouse_mjx: a procedurally generated 3D Playhouse for language games, in pure JAX.

The package loads lazily: `from playhouse_mjx import specs` (the observation/action contract the
agent imports) loads neither the simulator nor the language tables; `playhouse_mjx.Playhouse`
and the config presets load their modules on first use.
"""
import importlib

_LAZY = {
    'specs': ('playhouse_mjx.specs', None),
    'catalogue': ('playhouse_mjx.catalogue', None),
    'Playhouse': ('playhouse_mjx.env', 'Playhouse'),
    **{
        name: ('playhouse_mjx.config', name) for name in ('PRESETS', 'preset', 'default_config', 'tiny_config', 'playroom_config', 'validate')
    },
}

__all__ = list(_LAZY)


def __getattr__(name: str):
  if name not in _LAZY:
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
  module, attr = _LAZY[name]
  value = importlib.import_module(module)
  if attr is not None:
    value = getattr(value, attr)
  globals()[name] = value  # later lookups skip __getattr__
  return value


def __dir__():
  return sorted(set(globals()) | set(__all__))
