"""playhouse_mjx: a procedurally generated 3D Playhouse for language games, in pure JAX."""
from playhouse_mjx import specs
from playhouse_mjx.config import default_config, tiny_config

__all__ = ['specs', 'default_config', 'tiny_config']
