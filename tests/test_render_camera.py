"""The solver camera against the scene it draws: an object put in front of the eye shows its own
colour, shaded as the lighting model says, where geometry puts it; nearer things hide farther
ones (objects and walls); the same state gives the same image bit for bit."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import catalogue as cat
from playhouse_mjx import config
from playhouse_mjx import house as house_lib
from playhouse_mjx import physics
from playhouse_mjx import render
from playhouse_mjx import specs

BALL = cat.OBJECT_NAMES.index('ball')
CYAN, PURPLE = cat.COLOUR_NAMES.index('cyan'), cat.COLOUR_NAMES.index('purple')
CY, CX = specs.IMG_H // 2, specs.IMG_W // 2  # view centre: between rows CY-1, CY and cols CX-1, CX


@pytest.fixture(scope='module')
def scene():
  """A tiny house with the solver in the middle of room 0 looking along +x or -x (whichever way
  the outer wall is), the setter behind it, and every object hidden."""
  cfg = config.tiny_config()
  house, objects, solver, setter, _ = jax.jit(lambda k: house_lib.generate(k, cfg))(
      jax.random.PRNGKey(3))
  x0, y0, x1, y1 = np.asarray(house.room_rect[0])
  outer_east = x1 >= np.asarray(house.room_rect[:, 2])[np.asarray(house.room_mask)].max()
  yaw = 0.0 if outer_east else np.pi
  centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2], np.float32)
  fwd = np.array([np.cos(yaw), np.sin(yaw)], np.float32)
  solver = solver.replace(pos=jnp.asarray(centre),
                          yaw=jnp.asarray(yaw, jnp.float32),
                          pitch=jnp.zeros((), jnp.float32))
  setter = setter.replace(pos=jnp.asarray(centre - 1.5 * fwd))
  objects = objects.replace(mask=jnp.zeros_like(objects.mask))
  eye = np.asarray(physics.eye_pos(solver, cfg))
  fwd3 = np.array([fwd[0], fwd[1], 0.0], np.float32)
  wall_dist = (x1 - centre[0]) if outer_east else (centre[0] - x0)
  return dict(cfg=cfg,
              house=house,
              objects=objects,
              solver=solver,
              setter=setter,
              eye=eye,
              fwd=fwd3,
              wall_dist=float(wall_dist))


def _place(objects, slot, pos, colour):
  return objects.replace(category=objects.category.at[slot].set(BALL),
                         colour=objects.colour.at[slot].set(colour),
                         mask=objects.mask.at[slot].set(True),
                         pos=objects.pos.at[slot].set(jnp.asarray(pos)),
                         quat=objects.quat.at[slot].set(jnp.asarray([1.0, 0, 0, 0])),
                         half=objects.half.at[slot].set(jnp.asarray(cat.OBJ_HALF[BALL])))


def _image(s, objects, house=None):
  fn = jax.jit(lambda h, o: render.render_solver(h, o, s['solver'], s['setter'], s['cfg']))
  return np.asarray(fn(s['house'] if house is None else house, objects)).astype(int)


def _expected_centre(colour, dist, cfg):
  """The lighting model at a sphere's nearest point, seen head-on from dist along a level ray."""
  n = np.array([-1.0, 0.0, 0.0])  # towards the eye; the light has no component along the view
  lam = max(float(n @ render.LIGHT), 0.0)
  shade = 0.38 + 0.42 * lam + 0.25 * 1.0
  fog = 0.35 * min(dist / cfg.fog_dist, 1.0)
  rgb = cat.COLOUR_RGB[colour] * shade * (1 - fog) + render.FOG_RGB * fog
  return np.floor(np.clip(rgb, 0, 1) * 255 + 0.5)


def _centre(img):
  return img[CY - 1:CY + 1, CX - 1:CX + 1].reshape(-1, 3)


def test_object_in_front_shows_its_colour_where_geometry_puts_it(scene):
  s = scene
  d = 1.5
  img = _image(s, _place(s['objects'], 0, s['eye'] + d * s['fwd'], CYAN))
  r = cat.OBJ_HALF[BALL][0]
  want = _expected_centre(CYAN, d - r, s['cfg'])
  np.testing.assert_allclose(_centre(img), np.tile(want, (4, 1)), atol=3)
  # the ball's disc: radius r at distance d is atan(r / d) * (H / fov) pixels
  px = np.arctan(r / d) / np.tan(s['cfg'].fov_y / 2) * specs.IMG_H / 2
  assert 2 < px < 10
  cyanish = lambda p: np.all(np.abs(p - want) < 40, -1)
  inner, outer = int(px * 0.6), int(px * 1.5) + 1
  assert cyanish(img[CY, CX - inner]) and cyanish(img[CY, CX + inner - 1])
  assert cyanish(img[CY - inner, CX]) and cyanish(img[CY + inner - 1, CX])
  assert not cyanish(img[CY, CX - outer]) and not cyanish(img[CY, CX + outer - 1])
  assert not cyanish(img[CY - outer, CX]) and not cyanish(img[CY + outer - 1, CX])


def test_nearer_object_hides_farther_one(scene):
  s = scene
  near, far = s['eye'] + 1.2 * s['fwd'], s['eye'] + 1.8 * s['fwd']
  r = cat.OBJ_HALF[BALL][0]
  for c_near, c_far in ((CYAN, PURPLE), (PURPLE, CYAN)):
    objects = _place(_place(s['objects'], 0, near, c_near), 1, far, c_far)
    img = _image(s, objects)
    np.testing.assert_allclose(_centre(img),
                               np.tile(_expected_centre(c_near, 1.2 - r, s['cfg']), (4, 1)),
                               atol=3)


def test_wall_hides_object_behind_it(scene):
  s = scene
  d = s['wall_dist'] + 1.0  # outside the house, behind the outer wall
  objects = _place(s['objects'], 0, s['eye'] + d * s['fwd'], CYAN)
  want = _expected_centre(CYAN, d - cat.OBJ_HALF[BALL][0], s['cfg'])
  hidden = _image(s, objects)
  assert np.all(np.abs(_centre(hidden) - want).max(-1) > 40)
  # the same view without static boxes (walls, furniture): the ball is there (the centre pixels
  # see it half a pixel off its nearest point, a little darker at this distance)
  no_boxes = s['house'].replace(box_mask=jnp.zeros_like(s['house'].box_mask))
  np.testing.assert_allclose(_centre(_image(s, objects, no_boxes)), np.tile(want, (4, 1)), atol=8)


def test_same_state_same_image_bitwise(scene):
  s = scene
  objects = _place(s['objects'], 0, s['eye'] + 1.5 * s['fwd'], CYAN)
  a, b = _image(s, objects), _image(s, objects)
  np.testing.assert_array_equal(a, b)
  assert a.shape == (specs.IMG_H, specs.IMG_W, 3)
