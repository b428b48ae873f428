"""Native MuJoCo as an independent judge of generated houses: no deep contact at reset, and
nothing moves when nothing touches it (`mjcf.settle`)."""
import jax
import numpy as np
import pytest

from playhouse_mjx import catalogue as cat
from playhouse_mjx import config
from playhouse_mjx import house as house_lib
from playhouse_mjx import mjcf

TOL = 2e-3


@pytest.fixture(scope='module')
def default_houses():
  return mjcf.generated_houses(config.default_config(), 6, seed=42)


def test_no_penetration_at_reset_in_mujoco(default_houses):
  for i, (h, o) in enumerate(default_houses):
    depth, pair = mjcf.max_penetration(h, o)
    assert depth <= TOL, (i, depth, pair)


def test_generated_houses_rest_in_mujoco(default_houses):
  """Nothing touched, no object moves 5 cm in 2 s of native MuJoCo (furniture welded): no ball
  on a flat top with its weight off-centre, no clock on its rim, no train on a line. Many more
  seeds: benchmarks/bench_rest.py."""
  playroom = mjcf.generated_houses(config.playroom_config(), 4, seed=42)
  for i, (h, o) in enumerate(default_houses + playroom):
    d = mjcf.settle(h, o, 2.0)
    moved = [cat.OBJECT_NAMES[int(o.category[j])] for j in np.nonzero(d > 0.05)[0]]
    assert not moved, (i, moved, d.max())


def test_settle_sees_an_object_fall(default_houses):
  h, o = default_houses[0]
  j = int(np.nonzero(o.mask)[0][0])
  pos = o.pos.copy()
  pos[j, 2] += 0.3  # 30 cm above where it rested: it falls
  d = mjcf.settle(h, o.replace(pos=pos), 2.0)
  assert d[j] > 0.2, d[j]
  assert np.all(d[~o.mask.astype(bool)] == 0)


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
