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


def test_mujoco_and_mjx_are_one_release():
  """mujoco 4.1.0 with mujoco-mjx 3.17.0 installs, then `mjx.put_model` fails on a missing field:
  the pins keep them on one release, and MJX loads a model here."""
  import importlib.metadata as md

  import mujoco
  from mujoco import mjx
  assert md.version('mujoco-mjx') == mujoco.__version__
  m = mujoco.MjModel.from_xml_string(
      '<mujoco><asset><material name="m"/></asset><worldbody>'
      '<geom type="plane" size="2 2 .1" material="m"/>'
      '<body pos="0 0 .2"><freejoint/><geom type="box" size=".05 .05 .05"/></body>'
      '</worldbody></mujoco>')
  d = jax.jit(mjx.step)(mjx.put_model(m), mjx.make_data(m))
  assert np.isfinite(np.asarray(d.qpos)).all()
