"""playhouse_mjx: a procedurally generated 3D Playhouse for language games, in pure JAX."""
from playhouse_mjx import specs
from playhouse_mjx.config import default_config, tiny_config, validate
from playhouse_mjx import catalogue
from playhouse_mjx.env import Playhouse

__all__ = ['specs', 'catalogue', 'default_config', 'tiny_config', 'validate', 'Playhouse']
