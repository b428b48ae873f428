"""Independent interpenetration check: native MuJoCo finds no deep contact in reset houses."""
import jax
import numpy as np

from playhouse_mjx import config
from playhouse_mjx import house as house_lib
from playhouse_mjx import mjcf

TOL = 2e-3


def test_no_penetration_at_reset_in_mujoco():
  cfg = config.default_config()
  gen = jax.jit(jax.vmap(lambda k: house_lib.generate(k, cfg)[:2]))
  houses, objs = gen(jax.random.split(jax.random.PRNGKey(42), 6))
  for i in range(6):
    h = jax.tree.map(lambda x: np.asarray(x[i]), houses)
    o = jax.tree.map(lambda x: np.asarray(x[i]), objs)
    depth, pair = mjcf.max_penetration(h, o)
    assert depth <= TOL, (i, depth, pair)


def test_check_catches_a_planted_penetration():
  cfg = config.default_config()
  h, o = jax.jit(lambda k: house_lib.generate(k, cfg)[:2])(jax.random.PRNGKey(0))
  h = jax.tree.map(np.asarray, h)
  o = jax.tree.map(np.asarray, o)
  pos = o.pos.copy()
  pos[1] = pos[0] + np.array([0.02, 0.0, 0.0])  # two objects in one place
  depth, pair = mjcf.max_penetration(h, o.replace(pos=pos))
  assert depth > 0.01 and pair is not None
