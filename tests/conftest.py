"""Test-wide settings: CPU only, and a persistent XLA compilation cache shared by the xdist
workers of one run (and later runs on the same machine), so each jitted env/agent function is
compiled once rather than once per worker."""
import os

os.environ.setdefault('JAX_PLATFORMS', 'cpu')

import jax  # noqa: E402

_CACHE = os.environ.get('MIA_TEST_JAX_CACHE',
                        os.path.join(os.path.dirname(__file__), '..', '.pytest_cache', 'jax'))
jax.config.update('jax_compilation_cache_dir', os.path.abspath(_CACHE))
jax.config.update('jax_persistent_cache_min_compile_time_secs', 1.0)
jax.config.update('jax_persistent_cache_min_entry_size_bytes', 0)
