"""playhouse_mjx: a procedurally generated 3D Playhouse for language games, in pure JAX."""
from playhouse_mjx import specs
from playhouse_mjx.config import PRESETS, default_config, playroom_config, preset, tiny_config, validate
from playhouse_mjx import catalogue
from playhouse_mjx.env import Playhouse

__all__ = [
    'specs', 'catalogue', 'PRESETS', 'preset', 'default_config', 'tiny_config', 'playroom_config',
    'validate', 'Playhouse'
]
