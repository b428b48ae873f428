"""Export one generated house to native MuJoCo (MJCF XML / MjModel).

Used (1) by a test as an *independent* interpenetration check at reset — MuJoCo's own collision
detection must find no contact deeper than a small tolerance —, (2) to check that a generated house
is at rest (`settle`: nothing touched, no object may move; `benchmarks/bench_rest.py`) and (3) by
people who want to look at a house in MuJoCo's viewer (`python -m mujoco.viewer --mjcf house.xml`).
An object's mass (`catalogue.OBJECT_MASS`) is spread over its primitives by volume.

Floors and walls are static geoms of the world body; every furniture piece and every object is its
own body with a free joint (so MuJoCo checks all pairs between them and against the walls). The
export is plain numpy on one (unbatched) state: not for jit.
"""
from __future__ import annotations

import numpy as np

from playhouse_mjx import catalogue as cat

_AXIS_QUAT = {
    0: (0.70710678, 0, 0.70710678, 0),  # local z -> x
    1: (0.70710678, -0.70710678, 0, 0),  # local z -> y
    2: (1, 0, 0, 0)
}


def _prim_volume(t, s) -> float:
  r = float(s[0])
  if t == cat.SPHERE:
    return 4 / 3 * np.pi * r**3
  if t == cat.BOX:
    return 8 * float(np.prod(s))
  if t == cat.CAPSULE:
    return np.pi * r**2 * 2 * float(s[1]) + 4 / 3 * np.pi * r**3
  return np.pi * r**2 * 2 * float(s[1])  # cylinder


def _densities(mass: float) -> np.ndarray:
  """Per object category, the density (kg/m^3) that gives it `mass` in all: its mass sits where
  its volume is, so a leaf on an apple weighs what a leaf weighs."""
  out = np.zeros(len(cat.OBJECT_NAMES))
  for c in range(len(cat.OBJECT_NAMES)):
    ks = np.nonzero(cat.OBJ_PRIM_MASK[c])[0]
    out[c] = mass / sum(_prim_volume(cat.OBJ_PRIM_TYPE[c, k], cat.OBJ_PRIM_SIZE[c, k]) for k in ks)
  return out


_DENSITY = _densities(cat.OBJECT_MASS)


def _f(v):
  return ' '.join(f'{float(x):.6g}' for x in np.ravel(v))


def _rgba(rgb):
  return _f(list(np.asarray(rgb)[:3]) + [1.0])


def house_xml(house, objects, cfg=None, fixed_furniture: bool = False) -> str:
  """MJCF text for one house (House and Objects of a single key, numpy or jax arrays).
  `fixed_furniture`: furniture bodies are welded to the world (no free joint)."""
  h = {k: np.asarray(v) for k, v in vars(house).items()}
  o = {k: np.asarray(v) for k, v in vars(objects).items() if v is not None}
  R = h['room_rect'].shape[0]
  out = [
      '<mujoco model="playhouse">', '<option gravity="0 0 -9.81"/>',
      '<asset><material name="m" rgba="1 1 1 1"/></asset>', '<worldbody>',
      '<light pos="5 5 8" dir="0 0 -1"/>'
  ]
  furn_geoms = {}
  for b in np.nonzero(h['box_mask'])[0]:
    c, hf, rgb, f = h['box_center'][b], h['box_half'][b], h['box_rgb'][b], int(h['box_furn'][b])
    if f >= 0:
      furn_geoms.setdefault(f, []).append((c, hf, rgb))
      continue
    kind = 'floor' if b < R else 'wall'
    out.append(f'<geom name="{kind}{b}" type="box" pos="{_f(c)}" size="{_f(hf)}" '
               f'rgba="{_rgba(rgb)}" material="m"/>')
  for f, geoms in sorted(furn_geoms.items()):
    fc = h['furn_center'][f]
    name = cat.FURNITURE_NAMES[int(h['furn_kind'][f])]
    joint = '' if fixed_furniture else '<freejoint/>'
    out.append(f'<body name="furn{f}_{name}" pos="{_f(fc)}">{joint}')
    for j, (c, hf, rgb) in enumerate(geoms):
      out.append(f'<geom name="furn{f}_part{j}" type="box" pos="{_f(c - fc)}" size="{_f(hf)}" '
                 f'rgba="{_rgba(rgb)}"/>')
    out.append('</body>')
  for i in np.nonzero(o['mask'])[0]:
    c = int(o['category'][i])
    out.append(f'<body name="obj{i}_{cat.OBJECT_NAMES[c]}" pos="{_f(o["pos"][i])}" '
               f'quat="{_f(o["quat"][i])}"><freejoint/>')
    for k in np.nonzero(cat.OBJ_PRIM_MASK[c])[0]:
      t, p, s = cat.OBJ_PRIM_TYPE[c, k], cat.OBJ_PRIM_POS[c, k], cat.OBJ_PRIM_SIZE[c, k]
      q = _AXIS_QUAT[int(cat.OBJ_PRIM_AXIS[c, k])]
      pc = cat.OBJ_PRIM_COLOUR[c, k]
      rgb = cat.COLOUR_RGB[pc if pc >= 0 else int(o['colour'][i])]
      if t == cat.SPHERE:
        geom = f'type="sphere" size="{_f(s[:1])}"'
      elif t == cat.BOX:
        geom = f'type="box" size="{_f(s)}"'
      elif t == cat.CAPSULE:
        geom = f'type="capsule" size="{_f(s[:2])}" quat="{_f(q)}"'
      else:
        geom = f'type="cylinder" size="{_f(s[:2])}" quat="{_f(q)}"'
      out.append(f'<geom name="obj{i}_p{k}" {geom} pos="{_f(p)}" rgba="{_rgba(rgb)}" '
                 f'density="{_DENSITY[c]:.6g}"/>')
    out.append('</body>')
  out += ['</worldbody>', '</mujoco>']
  return '\n'.join(out)


def house_model(house, objects, cfg=None, fixed_furniture: bool = False):
  """A `mujoco.MjModel` of one house."""
  import mujoco
  return mujoco.MjModel.from_xml_string(house_xml(house, objects, cfg, fixed_furniture))


def generated_houses(cfg, n: int, seed: int = 0) -> list:
  """Houses i < n of `seed` (`jax.random.split(jax.random.key(seed), n)[i]`, generated in one
  jitted batch) as [(House, Objects)] of numpy arrays, the form the export takes."""
  import jax
  from playhouse_mjx import house as house_lib
  gen = jax.jit(jax.vmap(lambda k: house_lib.generate(k, cfg)[:2]))
  houses, objs = jax.device_get(gen(jax.random.split(jax.random.key(seed), n)))
  return [(jax.tree.map(lambda x, i=i: np.asarray(x[i]),
                        houses), jax.tree.map(lambda x, i=i: np.asarray(x[i]), objs))
          for i in range(n)]


def settle(house, objects, seconds: float = 2.0) -> np.ndarray:
  """How far each object moves (m, f32[O]; 0 where masked) in `seconds` of native MuJoCo with
  the furniture fixed, from its generated pose at rest: whether the house is at rest without MJX's
  sleeping bodies."""
  import mujoco
  m = house_model(house, objects, fixed_furniture=True)
  d = mujoco.MjData(m)
  mask = np.asarray(objects.mask).astype(bool)
  ids = [b for b in range(m.nbody) if m.body(b).name.startswith('obj')]  # in slot order
  mujoco.mj_forward(m, d)
  start = d.xpos[ids].copy()
  for _ in range(int(round(seconds / m.opt.timestep))):
    mujoco.mj_step(m, d)
  out = np.zeros(mask.shape, np.float32)
  out[np.nonzero(mask)[0]] = np.linalg.norm(d.xpos[ids] - start, axis=-1)
  return out


def max_penetration(house, objects, cfg=None):
  """Run mj_forward on the exported house; return (deepest penetration >= 0, name pair or None)."""
  import mujoco
  m = house_model(house, objects, cfg)
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  worst, pair = 0.0, None
  for c in d.contact[:d.ncon]:
    if -c.dist > worst:
      worst = -float(c.dist)
      pair = (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM,
                                c.geom1), mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom2))
  return worst, pair
