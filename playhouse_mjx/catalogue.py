"""The Playhouse catalogue: colours, objects, furniture and room types, as data in one place.

Everything the generator, physics, camera and language games need to know about *kinds* of things
lives here as plain Python tables, converted once at import time into padded numpy arrays (the
`*_ARR` names below) that the jitted code indexes with traced category ids.

Conventions
- Metres, z up. Colours are RGB in [0, 1].
- Object primitives are given in the object's own frame; the object's bounding box (`OBJ_HALF`) is
  computed from its primitives and the primitives are re-centred so that the bounding-box centre is
  the object origin (that is what `Objects.pos` holds).
- Primitive types: `SPHERE` (size = (r, -, -)), `BOX` (size = half extents), `CAPSULE` (size =
  (r, half length of the straight part, -)) and `CYLINDER` (size = (r, half height, -)). Capsules
  and cylinders run along the primitive's `axis` (0 = x, 1 = y, 2 = z) of the object frame.
- Colour mode per primitive: `OWN` = the object's (random) colour, otherwise a fixed colour name
  (black wheels, white pages, ...).
- Furniture is described in a wall frame: x runs along the wall it stands against, y points from
  the wall into the room (y = -depth/2 touches the wall), z up from the floor. Parts are
  axis-aligned boxes; surfaces are horizontal rectangles things rest on; `clear` is the free height
  above a surface (the gap to the next shelf). Containers' insides are surfaces with `inside=True`.
- Names are lowercase single words (the language module reads `OBJECT_NAMES`, `COLOUR_NAMES`,
  `FURNITURE_NAMES`, `ROOM_NAMES` for its vocabulary). `drum` is the last object and only appears
  when `cfg.enable_drum` is set (the new-noun transfer experiment).
"""
from __future__ import annotations

import numpy as np

SPHERE, BOX, CAPSULE, CYLINDER = 0, 1, 2, 3
OWN = 'own'

# ---------------------------------------------------------------------------------------------
# Colours
COLOURS = [
    ('red', (0.85, 0.12, 0.10)),
    ('green', (0.15, 0.65, 0.20)),
    ('blue', (0.15, 0.30, 0.85)),
    ('yellow', (0.95, 0.85, 0.10)),
    ('purple', (0.55, 0.20, 0.70)),
    ('orange', (0.98, 0.50, 0.08)),
    ('pink', (0.98, 0.55, 0.75)),
    ('white', (0.95, 0.95, 0.93)),
    ('black', (0.08, 0.08, 0.09)),
    ('brown', (0.50, 0.30, 0.13)),
    ('grey', (0.55, 0.55, 0.57)),
    ('cyan', (0.10, 0.80, 0.85)),
]
COLOUR_NAMES = [n for n, _ in COLOURS]
COLOUR_RGB = np.array([c for _, c in COLOURS], np.float32)
_C = {n: i for i, n in enumerate(COLOUR_NAMES)}

# Colours an object may be drawn in (all of them) and colours furniture is painted in.
OBJECT_COLOURS = np.arange(len(COLOURS), dtype=np.int32)
FURNITURE_COLOURS = np.array(
    [_C[n] for n in ('brown', 'white', 'grey', 'red', 'blue', 'green', 'yellow', 'pink')], np.int32)

# ---------------------------------------------------------------------------------------------
# Objects: name -> list of (type, local pos, size, axis, colour mode). At most 4 primitives each.
S, B, CA, CY = SPHERE, BOX, CAPSULE, CYLINDER
X, Y, Z = 0, 1, 2
_OBJECTS = [
    ('duck', [(S, (0, 0, .08), (.08, 0, 0), Z, OWN), (S, (.06, 0, .17), (.05, 0, 0), Z, OWN),
              (B, (.12, 0, .165), (.03, .02, .01), Z, 'orange'),
              (CY, (0, 0, .01), (.045, .01, 0), Z, OWN)]),  # a flat bottom: the head tips a ball
    ('ball', [(S, (0, 0, .09), (.09, 0, 0), Z, OWN)]),
    ('book', [(B, (0, 0, .025), (.09, .13, .025), Z, OWN),
              (B, (.008, 0, .025), (.085, .125, .02), Z, 'white')]),
    ('cup', [(CY, (0, 0, .06), (.05, .06, 0), Z, OWN),
             (B, (.06, 0, .065), (.015, .01, .03), Z, OWN)]),
    ('plate', [(CY, (0, 0, .01), (.12, .01, 0), Z, OWN),
               (CY, (0, 0, .016), (.08, .005, 0), Z, 'white')]),
    ('teddy', [(S, (0, 0, .08), (.08, 0, 0), Z, OWN), (S, (0, 0, .2), (.06, 0, 0), Z, OWN),
               (S, (0, .045, .255), (.022, 0, 0), Z, OWN),
               (S, (0, -.045, .255), (.022, 0, 0), Z, OWN)]),
    ('helicopter', [(CA, (0, 0, .09), (.06, .05, 0), X, OWN),
                    (CA, (-.13, 0, .1), (.02, .05, 0), X, OWN),
                    (B, (0, 0, .165), (.17, .02, .006), Z, 'black'),
                    (B, (0, 0, .01), (.09, .05, .01), Z, 'black')]),
    ('aeroplane', [(CA, (0, 0, .05), (.035, .13, 0), X, OWN),
                   (B, (.02, 0, .023), (.045, .18, .008), Z, OWN),
                   (B, (-.14, 0, .06), (.025, .07, .006), Z, OWN),
                   (B, (-.15, 0, .1), (.025, .005, .04), Z, 'white')]),  # low wings to rest on
    ('car', [(B, (0, 0, .07), (.15, .075, .035), Z, OWN),
             (B, (-.02, 0, .135), (.075, .065, .03), Z, OWN),
             (CY, (.09, 0, .04), (.04, .085, 0), Y, 'black'),
             (CY, (-.09, 0, .04), (.04, .085, 0), Y, 'black')]),
    ('train', [(B, (.02, 0, .08), (.13, .065, .05), Z, OWN),
               (B, (-.08, 0, .18), (.05, .065, .05), Z, OWN),
               (CY, (.1, 0, .17), (.025, .04, 0), Z, 'black'),
               (B, (0, 0, .03), (.15, .05, .03), Z, 'black')]),  # flat wheels: on a line it tips
    ('robot', [(B, (0, 0, .12), (.07, .05, .08), Z, OWN),
               (B, (0, 0, .25), (.05, .045, .045), Z, 'grey'),
               (CA, (0, 0, .14), (.02, .09, 0), Y, 'grey'),
               (B, (.047, 0, .26), (.005, .03, .01), Z, 'cyan')]),
    ('banana', [(CA, (0, 0, .035), (.035, .1, 0), X, OWN),
                (S, (.135, 0, .035), (.012, 0, 0), Z, 'brown')]),
    ('apple', [(S, (0, 0, .07), (.07, 0, 0), Z, OWN), (CY, (0, 0, .15), (.008, .02, 0), Z, 'brown'),
               (B, (.025, 0, .155), (.02, .01, .004), Z, 'green'),
               (CY, (0, 0, .006), (.03, .006, 0), Z, OWN)]),  # a flat bottom to rest on
    ('carrot', [(CA, (0, 0, .035), (.035, .09, 0), X, OWN),
                (B, (-.14, 0, .035), (.03, .02, .02), Z, 'green')]),
    ('clock', [(CY, (0, 0, .1), (.1, .025, 0), Y, OWN),
               (CY, (0, -.026, .1), (.085, .003, 0), Y, 'white'),
               (B, (0, -.03, .13), (.006, .003, .03), Z, 'black'),
               (B, (0, 0, .006), (.05, .02, .006), Z, 'black')]),  # twelve o'clock, on a foot
    ('lamp', [(CY, (0, 0, .015), (.07, .015, 0), Z, 'grey'),
              (CY, (0, 0, .14), (.012, .12, 0), Z, 'grey'),
              (CY, (0, 0, .28), (.09, .06, 0), Z, OWN)]),
    ('bottle', [(CY, (0, 0, .09), (.045, .09, 0), Z, OWN),
                (CY, (0, 0, .21), (.018, .04, 0), Z, OWN),
                (CY, (0, 0, .26), (.022, .012, 0), Z, 'white')]),
    ('block', [(B, (0, 0, .07), (.07, .07, .07), Z, OWN)]),
    ('hat', [(CY, (0, 0, .008), (.13, .008, 0), Z, OWN), (CY, (0, 0, .07), (.08, .06, 0), Z, OWN),
             (CY, (0, 0, .03), (.082, .015, 0), Z, 'black')]),
    ('boat', [(B, (0, 0, .04), (.16, .07, .04), Z, OWN),
              (B, (-.04, 0, .11), (.05, .05, .03), Z, 'white'),
              (CY, (.05, 0, .16), (.008, .08, 0), Z, 'brown'),
              (B, (.08, 0, .16), (.03, .004, .06), Z, 'white')]),
    ('rocket', [(CY, (0, 0, .14), (.05, .12, 0), Z, OWN), (S, (0, 0, .26), (.05, 0, 0), Z, 'white'),
                (B, (0, 0, .04), (.1, .01, .04), Z, 'red'),
                (B, (0, 0, .04), (.01, .1, .04), Z, 'red')]),
    ('bus', [(B, (0, 0, .1), (.18, .075, .065), Z, OWN),
             (B, (0, 0, .13), (.175, .077, .02), Z, 'white'),
             (CY, (.11, 0, .04), (.035, .08, 0), Y, 'black'),
             (CY, (-.11, 0, .04), (.035, .08, 0), Y, 'black')]),
    ('truck', [(B, (.11, 0, .1), (.05, .07, .06), Z, OWN),
               (B, (-.05, 0, .1), (.11, .075, .06), Z, 'grey'),
               (CY, (.1, 0, .035), (.035, .08, 0), Y, 'black'),
               (CY, (-.09, 0, .035), (.035, .08, 0), Y, 'black')]),
    ('bowl', [(CY, (0, 0, .035), (.1, .035, 0), Z, OWN),
              (CY, (0, 0, .066), (.085, .005, 0), Z, 'white')]),
    ('pencil', [(CA, (0, 0, .015), (.015, .1, 0), X, OWN),
                (S, (.115, 0, .015), (.008, 0, 0), Z, 'black')]),
    ('mushroom', [(CY, (0, 0, .06), (.03, .06, 0), Z, 'white'),
                  (CY, (0, 0, .13), (.09, .03, 0), Z, OWN),
                  (S, (0, 0, .155), (.06, 0, 0), Z, OWN)]),
    ('drum', [(CY, (0, 0, .08), (.11, .08, 0), Z, OWN),
              (CY, (0, 0, .163), (.112, .004, 0), Z, 'white'),
              (CA, (.04, 0, .2), (.008, .07, 0), Y, 'brown')]),
]
OBJECT_NAMES = [n for n, _ in _OBJECTS]
OBJECT_MASS = 0.25  # kg, every object (the MJX backend's bodies and the MJCF export)
DRUM = OBJECT_NAMES.index('drum')
assert DRUM == len(OBJECT_NAMES) - 1, 'drum must be the last object category'
MAX_PRIMS = 4


def _prim_aabb(t, pos, size, axis):
  pos, size = np.asarray(pos, np.float64), np.asarray(size, np.float64)
  if t == SPHERE:
    h = np.full(3, size[0])
  elif t == BOX:
    h = size.copy()
  else:  # capsule or cylinder along `axis`
    h = np.full(3, size[0])
    h[axis] = size[1] + (size[0] if t == CAPSULE else 0.0)
  return pos - h, pos + h


def _build_objects():
  n = len(_OBJECTS)
  typ = np.zeros((n, MAX_PRIMS), np.int32)
  pos = np.zeros((n, MAX_PRIMS, 3), np.float32)
  size = np.zeros((n, MAX_PRIMS, 3), np.float32)
  axis = np.full((n, MAX_PRIMS), 2, np.int32)
  col = np.full((n, MAX_PRIMS), -1, np.int32)  # -1 = the object's own colour
  mask = np.zeros((n, MAX_PRIMS), bool)
  half = np.zeros((n, 3), np.float32)
  for i, (name, prims) in enumerate(_OBJECTS):
    assert 1 <= len(prims) <= MAX_PRIMS, name
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for t, p, s, a, c in prims:
      plo, phi = _prim_aabb(t, p, s, a)
      lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
    centre = (lo + hi) / 2
    half[i] = (hi - lo) / 2
    for j, (t, p, s, a, c) in enumerate(prims):
      typ[i, j], axis[i, j], mask[i, j] = t, a, True
      pos[i, j] = np.asarray(p) - centre
      size[i, j] = s
      col[i, j] = -1 if c == OWN else _C[c]
  return typ, pos, size, axis, col, mask, half


(OBJ_PRIM_TYPE, OBJ_PRIM_POS, OBJ_PRIM_SIZE, OBJ_PRIM_AXIS, OBJ_PRIM_COLOUR, OBJ_PRIM_MASK,
 OBJ_HALF) = _build_objects()
# Largest footprint half extent of an object (xy), used for placement spots.
OBJ_FOOT = OBJ_HALF[:, :2].max(axis=1)

# ---------------------------------------------------------------------------------------------
# Furniture: name -> dict(size=(w, d, h), parts=[(centre, half, colour)], surfaces=[(rect, z,
# clear, inside)]). Parts' colour None = the piece's (random) colour. Wall frame (see top).
_FURNITURE = [
    ('table',
     dict(size=(1.2, .7, .75),
          parts=[((0, 0, .725), (.6, .35, .025), None)] +
          [((sx * .55, sy * .3, .35), (.03, .03, .35), None) for sx in (-1, 1) for sy in (-1, 1)],
          surfaces=[((-.6, -.35, .6, .35), .75, 1.0, False)])),
    ('bookshelf',
     dict(size=(1.0, .36, 1.5),
          parts=[((-.48, 0, .75), (.02, .18, .75), None), ((.48, 0, .75), (.02, .18, .75), None)] +
          [((0, 0, z), (.46, .18, .02), None) for z in (.02, .52, 1.02, 1.48)],
          surfaces=[((-.46, -.18, .46, .18), z + .02, c, False)
                    for z, c in ((.02, .46), (.52, .46), (1.02, .44), (1.48, .6))])),
    ('bed',
     dict(size=(1.6, 1.0, .8),
          parts=[((.03, 0, .25), (.77, .5, .25), None), ((-.77, 0, .4), (.03, .5, .4), None),
                 ((-.56, 0, .53), (.14, .32, .03), 'white')],
          surfaces=[((-.38, -.5, .8, .5), .5, 1.0, False)])),
    ('sofa',
     dict(size=(1.5, .8, .8),
          parts=[((0, -.3, .4), (.75, .1, .4), None), ((-.67, .1, .3), (.08, .3, .3), None),
                 ((.67, .1, .3), (.08, .3, .3), None), ((0, .1, .2), (.59, .3, .2), None)],
          surfaces=[((-.59, -.2, .59, .4), .4, 1.0, False)])),
    ('chair',
     dict(
         size=(.5, .5, 1.0),
         parts=[((0, 0, .45), (.25, .25, .03), None), ((0, -.23, .73), (.25, .02, .25), None)] +
         [((sx * .22, sy * .22, .21), (.025, .025, .21), None) for sx in (-1, 1) for sy in (-1, 1)],
         surfaces=[((-.25, -.21, .25, .25), .48, .6, False)])),
    ('cabinet',
     dict(size=(.9, .52, .9),
          parts=[((0, -.01, .45), (.45, .25, .45), None), ((0, .25, .62), (.12, .01, .02), 'grey')],
          surfaces=[((-.45, -.26, .45, .24), .9, 1.0, False)])),
    ('counter',
     dict(size=(1.52, .62, .9),
          parts=[((0, 0, .43), (.75, .3, .43), None), ((0, 0, .88), (.76, .31, .02), 'grey')],
          surfaces=[((-.76, -.31, .76, .31), .9, 1.0, False)])),
    ('bathtub',
     dict(size=(1.5, .8, .5),
          parts=[((0, 0, .05), (.75, .4, .05), 'white'), ((0, -.37, .25), (.75, .03, .25), None),
                 ((0, .37, .25), (.75, .03, .25), None), ((-.72, 0, .25), (.03, .34, .25), None),
                 ((.72, 0, .25), (.03, .34, .25), None)],
          surfaces=[((-.69, -.34, .69, .34), .1, .8, True)])),
    ('box',
     dict(size=(.6, .6, .35),
          parts=[((0, 0, .02), (.3, .3, .02), None), ((0, -.28, .175), (.3, .02, .175), None),
                 ((0, .28, .175), (.3, .02, .175), None), ((-.28, 0, .175), (.02, .26, .175), None),
                 ((.28, 0, .175), (.02, .26, .175), None)],
          surfaces=[((-.26, -.26, .26, .26), .04, .8, True)])),
    ('basket',
     dict(size=(.56, .56, .22),
          parts=[((0, 0, .015), (.28, .28, .015), None), ((0, -.265, .11), (.28, .015, .11), None),
                 ((0, .265, .11), (.28, .015, .11), None),
                 ((-.265, 0, .11), (.015, .25, .11), None),
                 ((.265, 0, .11), (.015, .25, .11), None)],
          surfaces=[((-.25, -.25, .25, .25), .03, .8, True)])),
]
FURNITURE_NAMES = [n for n, _ in _FURNITURE]
CONTAINER_NAMES = [n for n, f in _FURNITURE if any(s[3] for s in f['surfaces'])]
MAX_PARTS = 6
MAX_SURFS = 4
MAX_SPOTS = 6  # object placement spots per furniture piece
SPOT_PITCH = 0.45  # spots are cells of about this size on a surface
MAX_FURN_W = max(f['size'][0] for _, f in _FURNITURE)
MAX_FURN_D = max(f['size'][1] for _, f in _FURNITURE)


def _build_furniture():
  n = len(_FURNITURE)
  size = np.zeros((n, 3), np.float32)
  p_c = np.zeros((n, MAX_PARTS, 3), np.float32)
  p_h = np.zeros((n, MAX_PARTS, 3), np.float32)
  p_col = np.full((n, MAX_PARTS), -1, np.int32)
  p_m = np.zeros((n, MAX_PARTS), bool)
  s_r = np.zeros((n, MAX_SURFS, 4), np.float32)
  s_z = np.zeros((n, MAX_SURFS), np.float32)
  s_in = np.zeros((n, MAX_SURFS), bool)
  s_m = np.zeros((n, MAX_SURFS), bool)
  q_p = np.zeros((n, MAX_SPOTS, 3), np.float32)  # spot centre (x, y, surface z)
  q_r = np.zeros((n, MAX_SPOTS), np.float32)  # largest footprint half extent that fits
  q_h = np.zeros((n, MAX_SPOTS), np.float32)  # largest height that fits
  q_s = np.zeros((n, MAX_SPOTS), np.int32)  # surface index within the piece
  q_m = np.zeros((n, MAX_SPOTS), bool)
  for i, (name, f) in enumerate(_FURNITURE):
    assert len(f['parts']) <= MAX_PARTS and len(f['surfaces']) <= MAX_SURFS, name
    size[i] = f['size']
    for j, (c, h, col) in enumerate(f['parts']):
      p_c[i, j], p_h[i, j], p_m[i, j] = c, h, True
      p_col[i, j] = -1 if col is None else _C[col]
    k = 0
    for j, (rect, z, clear, inside) in enumerate(f['surfaces']):
      s_r[i, j], s_z[i, j], s_in[i, j], s_m[i, j] = rect, z, inside, True
      w, d = rect[2] - rect[0], rect[3] - rect[1]
      nx, ny = max(1, int(w // SPOT_PITCH)), max(1, int(d // SPOT_PITCH))
      for a in range(nx):
        for b in range(ny):
          if k >= MAX_SPOTS:
            continue
          q_p[i, k] = (rect[0] + (a + .5) * w / nx, rect[1] + (b + .5) * d / ny, z)
          q_r[i, k] = min(w / nx, d / ny) / 2 - 0.01
          q_h[i, k], q_s[i, k], q_m[i, k] = clear - 0.02, j, True
          k += 1
  return size, p_c, p_h, p_col, p_m, s_r, s_z, s_in, s_m, q_p, q_r, q_h, q_s, q_m


(FURN_SIZE, FURN_PART_C, FURN_PART_H, FURN_PART_COLOUR, FURN_PART_MASK, FURN_SURF_RECT, FURN_SURF_Z,
 FURN_SURF_INSIDE, FURN_SURF_MASK, FURN_SPOT_POS, FURN_SPOT_R, FURN_SPOT_H, FURN_SPOT_SURF,
 FURN_SPOT_MASK) = _build_furniture()

# ---------------------------------------------------------------------------------------------
# Room types: furniture mix (relative weights by furniture name), floor and wall colours.
_ROOMS = [
    ('living',
     dict(mix=dict(sofa=3, table=2, chair=2, bookshelf=2, cabinet=1, box=2, basket=1),
          floor=(0.55, 0.40, 0.25),
          wall=(0.90, 0.86, 0.74))),
    ('bedroom',
     dict(mix=dict(bed=4, bookshelf=2, chair=1, cabinet=2, box=2, basket=1),
          floor=(0.45, 0.55, 0.70),
          wall=(0.80, 0.86, 0.92))),
    ('kitchen',
     dict(mix=dict(counter=4, table=2, chair=2, cabinet=2, basket=2),
          floor=(0.75, 0.75, 0.70),
          wall=(0.95, 0.93, 0.80))),
    ('bathroom',
     dict(mix=dict(bathtub=4, cabinet=2, basket=2, box=1),
          floor=(0.60, 0.78, 0.80),
          wall=(0.85, 0.95, 0.95))),
    ('playroom',
     dict(mix=dict(table=2, chair=2, bookshelf=2, box=3, basket=3),
          floor=(0.70, 0.55, 0.65),
          wall=(0.95, 0.88, 0.90))),
]
ROOM_NAMES = [n for n, _ in _ROOMS]
ROOM_FURN_W = np.zeros((len(_ROOMS), len(_FURNITURE)), np.float32)
for _i, (_n, _r) in enumerate(_ROOMS):
  for _k, _w in _r['mix'].items():
    ROOM_FURN_W[_i, FURNITURE_NAMES.index(_k)] = _w
ROOM_FLOOR_RGB = np.array([r['floor'] for _, r in _ROOMS], np.float32)
ROOM_WALL_RGB = np.array([r['wall'] for _, r in _ROOMS], np.float32)

# Avatars (drawn by the camera): body capsule and head sphere colours.
SETTER_BODY_RGB = np.array((0.20, 0.45, 0.95), np.float32)
SETTER_HEAD_RGB = np.array((0.92, 0.92, 0.95), np.float32)
SOLVER_BODY_RGB = np.array((0.98, 0.55, 0.10), np.float32)

# ---------------------------------------------------------------------------------------------
# The camera's view of objects: primitives regrouped by type so each ray test is one kind only.
# A capsule becomes a flat-capped cylinder plus two end spheres (the same solid).
MAX_SPH, MAX_BOXP, MAX_CYL = 4, 3, 3


def _build_render_prims():
  n = len(_OBJECTS)
  sph = dict(pos=np.zeros((n, MAX_SPH, 3), np.float32),
             r=np.zeros((n, MAX_SPH), np.float32),
             col=np.full((n, MAX_SPH), -1, np.int32),
             mask=np.zeros((n, MAX_SPH), bool))
  box = dict(pos=np.zeros((n, MAX_BOXP, 3), np.float32),
             half=np.zeros((n, MAX_BOXP, 3), np.float32),
             col=np.full((n, MAX_BOXP), -1, np.int32),
             mask=np.zeros((n, MAX_BOXP), bool))
  cyl = dict(pos=np.zeros((n, MAX_CYL, 3), np.float32),
             axis=np.full((n, MAX_CYL), 2, np.int32),
             r=np.zeros((n, MAX_CYL), np.float32),
             h=np.zeros((n, MAX_CYL), np.float32),
             col=np.full((n, MAX_CYL), -1, np.int32),
             mask=np.zeros((n, MAX_CYL), bool))
  for i in range(n):
    ns = nb = nc = 0
    for k in np.nonzero(OBJ_PRIM_MASK[i])[0]:
      t, p, s, a, c = (OBJ_PRIM_TYPE[i, k], OBJ_PRIM_POS[i, k], OBJ_PRIM_SIZE[i, k],
                       OBJ_PRIM_AXIS[i, k], OBJ_PRIM_COLOUR[i, k])
      if t == SPHERE:
        sph['pos'][i, ns], sph['r'][i, ns], sph['col'][i, ns], sph['mask'][i, ns] = p, s[0], c, True
        ns += 1
      elif t == BOX:
        box['pos'][i, nb], box['half'][i, nb], box['col'][i, nb], box['mask'][i, nb] = p, s, c, True
        nb += 1
      else:
        cyl['pos'][i, nc], cyl['axis'][i, nc], cyl['r'][i, nc] = p, a, s[0]
        cyl['h'][i, nc], cyl['col'][i, nc], cyl['mask'][i, nc] = s[1], c, True
        nc += 1
        if t == CAPSULE:
          for sgn in (-1, 1):
            e = np.zeros(3, np.float32)
            e[a] = sgn * s[1]
            sph['pos'][i, ns], sph['r'][i,
                                        ns], sph['col'][i,
                                                        ns], sph['mask'][i,
                                                                         ns] = p + e, s[0], c, True
            ns += 1
    assert ns <= MAX_SPH and nb <= MAX_BOXP and nc <= MAX_CYL, OBJECT_NAMES[i]
  return sph, box, cyl


RENDER_SPH, RENDER_BOX, RENDER_CYL = _build_render_prims()
