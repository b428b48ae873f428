"""playhouse_mjx.geometry: the one room rule (edges, doors), rectangles, rotations, ray tests."""
import types as pytypes

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from playhouse_mjx import config
from playhouse_mjx import geometry as geo
from playhouse_mjx import house as house_lib
from playhouse_mjx.expert import geometry as expert_geo
from playhouse_mjx.language import relations

L = 5.0
# A 2x2 grid whose slots are not in cell order (slot 0 = the south-east cell), so a rule that
# broke ties by slot order would give other answers on the shared edges than the half-open rule.
CELLS = [(1, 0), (0, 0), (0, 1), (1, 1)]


def _grid_house(mask=(True, True, True, True)):
  rect = np.array([[x * L, y * L, (x + 1) * L, (y + 1) * L] for x, y in CELLS], np.float32)
  return pytypes.SimpleNamespace(room_rect=jnp.asarray(rect), room_mask=jnp.asarray(mask))


def _slot(x, y):
  return CELLS.index((x, y))


@pytest.mark.parametrize(
    'xy, cell',
    [
        ((2.0, 2.0), (0, 0)),
        ((5.0, 2.0), (1, 0)),  # shared west/east edge: the +x room
        ((2.0, 5.0), (0, 1)),  # shared south/north edge: the +y room
        ((5.0, 5.0), (1, 1)),  # the middle corner: the +x, +y room
        ((0.0, 0.0), (0, 0)),  # outer south-west corner: in the house
        ((4.999, 4.999), (0, 0)),
    ])
def test_room_of_edges_go_to_the_plus_side(xy, cell):
  h = _grid_house()
  assert int(geo.room_of(h, jnp.asarray(xy))) == _slot(*cell)


@pytest.mark.parametrize('xy', [(10.0, 2.0), (2.0, 10.0), (-0.01, 2.0), (11.0, 11.0)])
def test_room_of_outside_and_outer_north_east_edges_is_none(xy):
  assert int(geo.room_of(_grid_house(), jnp.asarray(xy))) == -1


def test_masked_room_holds_nothing_and_its_edge_goes_to_nobody():
  h = _grid_house(mask=(True, False, True, True))  # cell (0, 0) unused
  assert int(geo.room_of(h, jnp.asarray([2.0, 2.0]))) == -1
  assert int(geo.room_of(h, jnp.asarray([5.0, 2.0]))) == _slot(1, 0)
  assert not bool(geo.inside_rooms(h, jnp.asarray([2.0, 2.0])))


def test_every_point_has_at_most_one_room_and_the_modules_agree():
  h = _grid_house()
  g = np.linspace(-1.0, 11.0, 49, dtype=np.float32)  # steps of 0.25: hits every edge exactly
  xy = jnp.asarray(np.stack(np.meshgrid(g, g), -1).reshape(-1, 2))
  room = np.asarray(geo.room_of(h, xy))
  # the half-open cells, written out directly
  want = np.full(len(xy), -1)
  for s, (cx, cy) in enumerate(CELLS):
    x, y = np.asarray(xy).T
    ins = (x >= cx * L) & (x < (cx + 1) * L) & (y >= cy * L) & (y < (cy + 1) * L)
    assert not np.any(ins & (want >= 0))
    want[ins] = s
  np.testing.assert_array_equal(room, want)
  np.testing.assert_array_equal(np.asarray(geo.inside_rooms(h, xy)), want >= 0)
  np.testing.assert_array_equal(np.asarray(relations.room_of(h, xy)), want)
  # the expert plans with the same rule inside the house, the nearest room outside it
  exp = np.asarray(jax.vmap(lambda p: expert_geo.room_of(h, p))(xy))
  np.testing.assert_array_equal(exp[want >= 0], want[want >= 0])
  assert np.all(exp >= 0)
  assert int(expert_geo.room_of(h, jnp.asarray([-3.0, 1.0]))) == _slot(0, 0)
  assert int(expert_geo.room_of(h, jnp.asarray([12.0, 9.0]))) == _slot(1, 1)


def test_inside_rooms_margin_shrinks_every_cell():
  h = _grid_house()
  m = 0.3
  pts = jnp.asarray([[5.2, 2.0], [4.8, 2.0], [5.4, 2.0], [2.0, 0.2], [2.0, 0.4]])
  np.testing.assert_array_equal(np.asarray(geo.inside_rooms(h, pts, m)),
                                [False, False, True, False, True])


def test_doors_join_the_two_rooms_they_name():
  """A door's centre lies on the shared wall line: it is in one of its two rooms, and a step to
  either side of the wall is in each of them."""
  cfg = config.default_config()
  cfg.min_rooms = cfg.max_rooms = 4

  def doors(key):
    house = house_lib.generate(key, cfg)[0]
    c = geo.room_centres(house)
    a, b = house.door_rooms[:, 0], house.door_rooms[:, 1]
    v = c[jnp.maximum(b, 0)] - c[jnp.maximum(a, 0)]
    n = jnp.where(
        jnp.abs(v[:, :1]) >= jnp.abs(v[:, 1:]), jnp.asarray([[1.0, 0.0]]), jnp.asarray(
            [[0.0, 1.0]])) * jnp.sign(jnp.sum(v, -1, keepdims=True))
    p = house.door_pos
    return (geo.room_of(house, p), geo.room_of(house, p - 0.2 * n), geo.room_of(house, p + 0.2 * n),
            a, b, house.door_mask)

  at, side_a, side_b, a, b, m = map(
      np.asarray,
      jax.jit(jax.vmap(doors))(jax.random.split(jax.random.PRNGKey(3), 16)))
  assert m.sum() >= 16
  np.testing.assert_array_equal(side_a[m], a[m])
  np.testing.assert_array_equal(side_b[m], b[m])
  assert np.all((at[m] == a[m]) | (at[m] == b[m]))


def test_in_rect_is_closed_and_dist_to_rect_is_zero_inside():
  rect = jnp.asarray([0.0, 0.0, 1.0, 2.0])
  pts = jnp.asarray([[0.0, 0.0], [1.0, 2.0], [0.5, 1.0], [1.01, 1.0], [0.5, -0.01]])
  np.testing.assert_array_equal(np.asarray(geo.in_rect(pts, rect)),
                                [True, True, True, False, False])
  np.testing.assert_allclose(np.asarray(geo.dist_to_rect(pts, rect)), [0, 0, 0, 0.01, 0.01],
                             atol=1e-6)
  np.testing.assert_allclose(float(geo.dist_to_rect(jnp.asarray([4.0, 6.0]), rect)), 5.0)


def test_quaternions_are_rotations():
  rng = np.random.default_rng(0)
  v = jnp.asarray(rng.normal(size=(8, 3)), jnp.float32)
  w = jnp.asarray(rng.normal(size=(8, 3)), jnp.float32)
  qa, qb = geo.quat_from_rotvec(v), geo.quat_from_rotvec(w)
  ra, rb = geo.quat_to_mat(qa), geo.quat_to_mat(qb)
  np.testing.assert_allclose(np.asarray(ra @ jnp.swapaxes(ra, -1, -2)),
                             np.broadcast_to(np.eye(3), (8, 3, 3)),
                             atol=1e-5)
  np.testing.assert_allclose(np.asarray(geo.quat_to_mat(geo.quat_mul(qa, qb))),
                             np.asarray(ra @ rb),
                             atol=1e-5)
  np.testing.assert_allclose(np.asarray(geo.quat_to_mat(geo.quat_mul(qa, geo.quat_conj(qa)))),
                             np.broadcast_to(np.eye(3), (8, 3, 3)),
                             atol=1e-5)
  # a quarter turn about z maps x to y
  q = geo.quat_from_rotvec(jnp.asarray([0.0, 0.0, np.pi / 2]))
  np.testing.assert_allclose(np.asarray(geo.quat_to_mat(q) @ jnp.asarray([1.0, 0, 0])), [0, 1, 0],
                             atol=1e-6)
  np.testing.assert_allclose(np.asarray(geo.world_half(q, jnp.asarray([1.0, 2.0, 3.0]))), [2, 1, 3],
                             atol=1e-6)


def test_ray_box_hits_the_first_face_and_misses_cleanly():
  rng = np.random.default_rng(1)
  n = 400
  o = rng.uniform(-3, 3, (n, 3)).astype(np.float32)
  c = np.asarray([0.2, -0.1, 0.3], np.float32)
  h = np.asarray([0.7, 0.4, 1.0], np.float32)
  d = (c + rng.uniform(-1.5, 1.5, (n, 3)) - o).astype(np.float32)  # aimed near the box
  d /= np.linalg.norm(d, axis=-1, keepdims=True)
  t = np.asarray(geo.ray_aabb(jnp.asarray(o), jnp.asarray(d), jnp.asarray(c), jnp.asarray(h)))
  # reference: march along the ray
  s = np.linspace(0, 12, 6001, dtype=np.float32)
  p = o[:, None] + s[None, :, None] * d[:, None]
  inside = np.all(np.abs(p - c) <= h, -1)
  start_in = np.all(np.abs(o - c) <= h, -1)
  first = np.where(inside.any(-1), s[np.argmax(inside, -1)], np.inf)
  hit = t < geo.BIG
  assert 20 < hit.sum() < n - 20
  np.testing.assert_array_equal(hit, np.isfinite(first) & ~start_in)  # inside start: no hit
  np.testing.assert_allclose(t[hit], first[hit], atol=3e-3)
  # the component form (the camera's) is the same test
  inv = tuple(1.0 / geo.safe(jnp.asarray(d[:, j])) for j in range(3))
  t2 = geo.ray_box(tuple(jnp.asarray(c[j] - h[j] - o[:, j]) for j in range(3)),
                   tuple(jnp.asarray(c[j] + h[j] - o[:, j]) for j in range(3)), inv)
  np.testing.assert_allclose(np.asarray(t2), t, rtol=1e-6)


def test_ray_sphere_cylinder_and_capsule_distances():
  down = jnp.asarray([0.0, 0.0, -1.0])
  o = jnp.asarray([0.0, 0.0, 3.0])
  r, h = 0.5, 1.0
  np.testing.assert_allclose(float(geo.ray_sphere_local(o, down, r)), 2.5, atol=1e-5)
  np.testing.assert_allclose(float(geo.ray_cylinder_local(o, down, r, h, True)), 2.0, atol=1e-5)
  np.testing.assert_allclose(float(geo.ray_cylinder_local(o, down, r, h, False)), 1.5, atol=1e-5)
  # traced `flat` selects the same caps as the static one
  flat = jnp.asarray([True, False])
  np.testing.assert_allclose(np.asarray(geo.ray_cylinder_local(o, down, r, h, flat)), [2.0, 1.5],
                             atol=1e-5)
  side_o, east = jnp.asarray([-2.0, 0.0, 0.9]), jnp.asarray([1.0, 0.0, 0.0])
  np.testing.assert_allclose(float(geo.ray_cylinder_local(side_o, east, r, h, True)),
                             1.5,
                             atol=1e-5)
  # past the flat cap's rim the cylinder is missed, the capsule's round cap is not
  o2 = jnp.asarray([-2.0, 0.0, 1.2])
  assert float(geo.ray_cylinder_local(o2, east, r, h, True)) == geo.BIG
  assert float(geo.ray_cylinder_local(o2, east, r, h, False)) < 2.0
  # rays pointing away, or starting inside, miss
  assert float(geo.ray_sphere_local(o, -down, r)) == geo.BIG
  assert float(geo.ray_sphere_local(jnp.zeros(3), down, r)) == geo.BIG


def test_furniture_under_picks_the_smallest_footprint_above_its_bottom():
  """A box standing on a table: a point over the box belongs to the box, a point over the rest of
  the table to the table; nothing outside both, nothing below the table's bottom, masked slots
  never."""
  h = pytypes.SimpleNamespace(furn_center=jnp.array([[2.0, 2.0, 0.4], [2.3, 2.0, 0.95],
                                                     [2.0, 2.0, 0.4]]),
                              furn_half=jnp.array([[1.0, 0.5, 0.4], [0.2, 0.2, 0.15],
                                                   [0.1, 0.1, 0.4]]),
                              furn_mask=jnp.array([True, True, False]))
  at = lambda *p: int(geo.furniture_under(h, jnp.array(p)))
  assert at(2.3, 2.0, 1.2) == 1  # over the box: the smaller footprint
  assert at(1.5, 2.0, 0.9) == 0  # over the table only
  assert at(2.0, 2.0, 0.9) == 0  # the masked slot 2 (smaller still) is not furniture
  assert at(4.0, 2.0, 0.9) == -1  # outside every footprint
  assert at(1.5, 2.0, -0.2) == -1  # below the table's bottom


def test_box_overlap_depth_is_exact_where_world_bounds_are_not():
  """Axis-aligned boxes: the depth is the smallest overlap. A cube tipped 45 degrees beside a box,
  its corner below the box's top: the world bounds overlap, the cube does not (depth < 0). Random
  pairs: a sampled point of the turned box lies inside the other wherever the depth is clearly
  positive, and none does where it is clearly negative."""
  eye = jnp.eye(3)[None]
  d = geo.box_overlap_depth(jnp.asarray([[0.25, 0.0, 0.0]]), eye, jnp.asarray([[0.2, 0.2, 0.2]]),
                            jnp.zeros((1, 3)), jnp.asarray([[0.1, 0.5, 0.5]]))
  np.testing.assert_allclose(np.asarray(d), [[0.05]], atol=1e-6)
  tip = geo.quat_to_mat(geo.quat_from_rotvec(jnp.asarray([[0.0, np.pi / 4, 0.0]])))
  h = 0.1 * np.sqrt(2.0)  # the tipped cube's corner reaches h below its centre and h to its side
  centre = jnp.asarray([[0.5 + h + 0.01, 0.0, 1.0 + h - 0.05]])  # corner 5 cm below the top
  table = (jnp.asarray([[0.0, 0.0, 0.5]]), jnp.asarray([[0.5, 0.5, 0.5]]))
  wlo = np.asarray(centre - geo.world_half(
      geo.quat_from_rotvec(jnp.asarray([[0.0, np.pi / 4, 0.0]])), jnp.full((1, 3), 0.1)))
  assert wlo[0, 0] < 1.0 and wlo[0, 2] < 1.0  # the world bounds do overlap the table
  assert float(geo.box_overlap_depth(centre, tip, jnp.full((1, 3), 0.1), *table)[0, 0]) < 0
  rng = np.random.default_rng(0)
  n = 200
  c1 = rng.uniform(-0.6, 0.6, (n, 3)).astype(np.float32)
  q = rng.normal(size=(n, 4)).astype(np.float32)
  rot = np.asarray(geo.quat_to_mat(geo.quat_normalize(jnp.asarray(q))))
  h1 = rng.uniform(0.05, 0.3, (n, 3)).astype(np.float32)
  bc = np.zeros((1, 3), np.float32)
  bh = np.asarray([[0.3, 0.2, 0.25]], np.float32)
  depth = np.asarray(
      geo.box_overlap_depth(jnp.asarray(c1), jnp.asarray(rot), jnp.asarray(h1), jnp.asarray(bc),
                            jnp.asarray(bh)))[:, 0]
  u = rng.uniform(-1, 1, (4000, 3)).astype(np.float32)
  pts = c1[:, None] + np.einsum('nij,nkj->nki', rot, u[None] * h1[:, None])  # inside the turned box
  hit = np.any(np.all(np.abs(pts - bc) < bh, -1), -1)
  assert np.all(hit[depth > 0.03]) and not np.any(hit[depth < -1e-4])
  assert np.sum(depth > 0.03) > 20 and np.sum(depth < -1e-4) > 20  # both cases were drawn
