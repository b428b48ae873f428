"""Test-wide settings: CPU only, and a persistent XLA compilation cache shared by the xdist
workers of one run (and later runs on the same machine), so each jitted env/agent function is
compiled once rather than once per worker."""
import os

os.environ.setdefault('JAX_PLATFORMS', 'cpu')

import jax  # noqa: E402

_CACHE = os.environ.get('MIA_TEST_JAX_CACHE',
                        os.path.join(os.path.dirname(__file__), '..', '.pytest_cache', 'jax'))
_SETTINGS = {
    'jax_compilation_cache_dir': os.path.abspath(_CACHE),
    'jax_persistent_cache_min_compile_time_secs': 1.0,
    'jax_persistent_cache_min_entry_size_bytes': 0,
}
for _name, _value in _SETTINGS.items():
  jax.config.update(_name, _value)
  # The same settings for the subprocesses tests start (the CLIs, the multi-process launches):
  # JAX reads each option from the environment variable of its upper-case name.
  os.environ.setdefault(_name.upper(), str(_value))
os.environ.setdefault('MIA_TEST_JAX_CACHE', os.path.abspath(_CACHE))


def pytest_collection_modifyitems(items):
  """Tests marked `slow` first (stable order otherwise): `pytest -n 2` hands tests out in this
  order, so the long ones start early on both workers instead of leaving one worker running a
  20-minute test alone at the end."""
  items.sort(key=lambda item: item.get_closest_marker('slow') is None)
