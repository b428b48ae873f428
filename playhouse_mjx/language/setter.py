"""The scripted setter: picks a feasible prompt variant, grounds it in the house, words it.

`sample_instruction(key, state, cfg, variant_mask, probe_mode, drum_only)` returns a dict with
ok, prompt, variant, args, answer, accept, tpl,
the utterance ids (i32[32]) and the clarification fields (`ambiguous` bool, `clarify` i32[32]); all
variants are evaluated with fixed shapes and one is selected, so it runs under jit/vmap. Referring
expressions are unique among the objects not held (category, then + colour, + room type,
+ supporting furniture kind), furniture likewise; colour questions never name the colour,
where-questions never name the place. Existence questions ask about an absent thing half the time. Placements (on / in) only name furniture the object fits on or in,
upright, beside what is already there (`placement`, shared with the expert's drop planner).

Ambiguity on purpose: with probability `cfg.clarify_prob` (0 in probe mode), an instruction whose
main object (args[0]) shares its category with another object not held (and not with args[1])
names it by the bare category ("lift the ball"); `ambiguous` is then set and `clarify` holds the
reply the game gives when the solver asks "which ...": a `prompts.CLARIFY_PREFIX` and the unique
expression ("i mean the red ball"). Args (and so the judge) still name the intended object.
Probes force the variant set (`variant_mask`, from probes.variant_mask) and, with `probe_mode`,
use the first template and no politeness wrapper.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import specs
from playhouse_mjx import types
from playhouse_mjx.language import lexicon as lx
from playhouse_mjx.language import names
from playhouse_mjx.language import prompts
from playhouse_mjx.language import relations as rel

NV = len(prompts.VARIANT_NAMES)
NO_CAT = len(names.OBJECT_NAMES)
NO_COL = len(names.COLOUR_NAMES)
GO_MIN_DIST = 4.0  # m: go/bring targets start this far, or 0.7 x the farthest candidate
UNDER_KINDS = tuple(i for i, n in enumerate(names.FURNITURE_NAMES)
                    if n in ('table', 'desk', 'stool', 'chair', 'coffee table', 'dining table'))
V = prompts.VARIANT_ID
_PROMPT_OF_VARIANT = np.array(
    [prompts.PROMPT_ID[prompts.VARIANTS[v][0]] for v in prompts.VARIANT_NAMES])
_VARIANTS_PER_PROMPT = np.bincount(_PROMPT_OF_VARIANT, minlength=len(prompts.PROMPTS))
A_COL = prompts.ANSWER_OFFSET['colour']
A_NUM = prompts.ANSWER_OFFSET['number']
A_YES, A_NO = prompts.answer_id('yes', 1), prompts.answer_id('no', 0)
A_OBJ = prompts.ANSWER_OFFSET['object']
A_FURN = prompts.ANSWER_OFFSET['place']
A_ROOM = prompts.ANSWER_OFFSET['place'] + len(names.FURNITURE_NAMES)

FIT_CLEARANCE = 0.02  # m: room all round a placement needs (the expert's release precision)


def drop_surface(house: types.House, f, container) -> jax.Array:
  """The surface of furniture f things are put on (container False) or in (True): its highest one
  of that kind (of any kind when it has none). The expert drops there too."""
  own = (house.surf_furn == f) & house.surf_mask
  match = own & (house.surf_container == container)
  pick = jnp.where(jnp.any(match), match, own)
  return jnp.argmax(jnp.where(pick, house.surf_z, -jnp.inf)).astype(jnp.int32)


def _standing_on(house: types.House, objects: types.Objects, s, skip):
  """(world half extents [O, 3], bool[O] objects standing on surface s (overlapping it in x, y,
  reaching above it, not skipped), (lo, hi) of the box round them, clipped to the surface)."""
  r, z = house.surf_rect[s], house.surf_z[s]
  wh = rel.world_half(objects)
  top, bot = objects.pos[:, 2] + wh[:, 2], objects.pos[:, 2] - wh[:, 2]
  over = jnp.all((objects.pos[:, :2] + wh[:, :2] > r[None, :2]) &
                 (objects.pos[:, :2] - wh[:, :2] < r[None, 2:]), -1)
  on = objects.mask & ~skip & (top > z + 0.02) & (bot < z + 1.0) & over
  lo = jnp.min(jnp.where(on[:, None], objects.pos[:, :2] - wh[:, :2], 1e3), 0)
  hi = jnp.max(jnp.where(on[:, None], objects.pos[:, :2] + wh[:, :2], -1e3), 0)
  lo, hi = jnp.clip(lo, r[:2], r[2:]), jnp.clip(hi, r[:2], r[2:])
  return wh, on, lo, hi


def placement(house: types.House, objects: types.Objects, s, obj, skip, prefer=-1):
  """Best spot to set object `obj` down upright on surface `s`: (xy f32[2], turn i32, clear f32).

  Why: a toy dropped where its bounding box overlaps a container wall, a backrest or another
  object lands on top of it and is not "in"/"on" the surface; the expert releases at this spot.
  turn 0 keeps the object's own x axis along world x (footprint half extents (hx, hy)), turn 1
  is a quarter turn (hy, hx). clear = the smallest gap between the footprint and the surface's
  edges or the objects standing on it (`skip` bool[O] = objects to ignore). Furniture parts
  above a surface (container walls, backrests, pillows) and other furniture and walls all lie
  outside its rectangle (tests/test_expert_policy.py checks the catalogue), so the edge term
  covers them. Candidates, for both turns (few, as this runs every step): the centre, the four
  corners and the middles of the four strips between the edges and the box round the objects
  there. The best has clear >= FIT_CLEARANCE if any does, then the most clear up to 5 cm, then
  is nearest the centre, then has the turn `prefer` (the expert's current one, so a square object
  turns no more than it must). clear < 0: no fit found.
  """
  r = house.surf_rect[s]
  h0 = objects.half[obj]
  halves = jnp.stack([h0[:2], h0[1::-1]])  # [2 turns, 2]
  mid = jnp.stack([(r[0] + r[2]) / 2, (r[1] + r[3]) / 2])
  wh, on, u_lo, u_hi = _standing_on(house, objects, s, skip)
  lo = jnp.minimum(r[None, :2] + halves + 0.01, mid)  # [2, 2] centres keeping the footprint in
  hi = jnp.maximum(r[None, 2:] - halves - 0.01, mid)
  sx = jnp.stack([(r[0] + u_lo[0]) / 2, (u_hi[0] + r[2]) / 2])
  sy = jnp.stack([(r[1] + u_lo[1]) / 2, (u_hi[1] + r[3]) / 2])

  def cands(k):
    """[9, 2] candidate centres for turn k."""
    l, h = lo[k], hi[k]
    return jnp.stack([
        mid, l, h,
        jnp.stack([l[0], h[1]]),
        jnp.stack([h[0], l[1]]),
        jnp.stack([sx[0], mid[1]]),
        jnp.stack([sx[1], mid[1]]),
        jnp.stack([mid[0], sy[0]]),
        jnp.stack([mid[0], sy[1]])
    ])

  cand = jnp.stack([cands(0), cands(1)])  # [2, C, 2]
  hc = halves[:, None, :]
  edge = jnp.minimum(jnp.min(cand - hc - r[None, None, :2], -1),
                     jnp.min(r[None, None, 2:] - cand - hc, -1))  # [2, C]
  sep = (jnp.abs(cand[:, :, None, :] - objects.pos[None, None, :, :2]) - hc[:, :, None, :] -
         wh[None, None, :, :2])
  clear = jnp.minimum(edge, jnp.min(jnp.where(on[None, None], jnp.max(sep, -1), 1e3), -1))
  dist = jnp.linalg.norm(cand - mid, axis=-1)
  score = (jnp.minimum(clear, 0.05) + 0.1 * (clear >= FIT_CLEARANCE) - 0.01 * dist + 1e-4 *
           (jnp.arange(2) == prefer)[:, None])
  k = jnp.argmax(score.reshape(-1))
  turn, j = k // cand.shape[1], k % cand.shape[1]
  return cand[turn, j], turn.astype(jnp.int32), clear[turn, j]


def fits(house: types.House, objects: types.Objects, obj, furn, container, skip) -> jax.Array:
  """bool[]: object `obj` fits upright on/in furniture `furn` (its `drop_surface`) with
  FIT_CLEARANCE all round, at the surface's centre or in a strip beside the objects already there.

  A cheap test (it runs every step for every piece) of two of `placement`'s candidates, so
  whenever it holds the expert's `placement` finds a spot at least that clear.
  """
  s = drop_surface(house, furn, container)
  r = house.surf_rect[s]
  wh, on, u_lo, u_hi = _standing_on(house, objects, s, skip)
  size = r[2:] - r[:2]
  mid = (r[:2] + r[2:]) / 2
  half = jnp.stack([objects.half[obj, :2], objects.half[obj, 1::-1]])  # [2 turns, 2]
  need = 2 * half + 2 * FIT_CLEARANCE
  whole = jnp.all(size[None] >= need, -1)  # [2]: the footprint fits the surface at all
  side_x = jnp.maximum(u_lo[0] - r[0], r[2] - u_hi[0])
  side_y = jnp.maximum(u_lo[1] - r[1], r[3] - u_hi[1])
  strip = whole & ((side_x >= need[:, 0]) | (side_y >= need[:, 1]))
  sep = jnp.abs(mid[None, None] - objects.pos[None, :, :2]) - half[:, None] - wh[None, :, :2]
  centre = whole & jnp.all(jnp.where(on[None], jnp.max(sep, -1), 1e3) >= FIT_CLEARANCE, -1)
  return jnp.any(strip | centre)


def choice(u, mask):
  """Uniform random index among True entries of mask (0 if none); u: uniforms, len(u) >= len(mask).

  Randomness comes from one block of uniforms drawn per call of `sample_instruction` (one
  threefry call instead of dozens keeps the compiled graph small).
  """
  return jnp.argmax(jnp.where(mask, u[:mask.shape[0]], -1.0)).astype(jnp.int32)


def categorical(u, logits):
  """Sample from softmax(logits) with the Gumbel trick on uniforms u."""
  return jnp.argmax(logits - jnp.log(-jnp.log(u[:logits.shape[0]]))).astype(jnp.int32)


class _Draws:
  """Rows of one uniform block, handed out in a fixed (static) order."""

  def __init__(self, key, rows, width):
    self.u = jax.random.uniform(key, (rows, width), minval=1e-6, maxval=1 - 1e-6)
    self.i = 0

  def __call__(self):
    self.i += 1
    if self.i > self.u.shape[0]:
      raise RuntimeError('setter drew more random rows than it reserved')
    return self.u[self.i - 1]


def _cat(pieces, n=lx.L):
  return lx.concat(pieces, n)


def _opt(piece, on):
  return piece[0], jnp.where(on, piece[1], 0)


def scene(state: types.State) -> dict:
  """Per-object and per-furniture facts the setter grounds language in."""
  h, ob = state.house, state.objects
  held = jnp.arange(ob.mask.shape[0]) == state.solver.held
  active = ob.mask & ~held
  room = rel.room_of(h, ob.pos[:, :2])
  rtype = jnp.where(room >= 0, h.room_type[jnp.maximum(room, 0)], -1)
  furn, cont = rel.support_furniture(h, ob)
  fkind = jnp.where(furn >= 0, h.furn_kind[jnp.maximum(furn, 0)], -1)
  fr = h.furn_room
  f_rtype = jnp.where(fr >= 0, h.room_type[jnp.maximum(fr, 0)], -1)
  has_top = jax.vmap(lambda f: (h.surf_mask & (h.surf_furn == f) & ~h.surf_container).any())(
      jnp.arange(h.furn_mask.shape[0])) & h.furn_mask
  has_in = jax.vmap(lambda f: (h.surf_mask & (h.surf_furn == f) & h.surf_container).any())(
      jnp.arange(h.furn_mask.shape[0])) & h.furn_mask
  n_on = jax.vmap(lambda f: (active & (furn == f)).sum())(jnp.arange(h.furn_mask.shape[0]))
  return dict(active=active,
              room=room,
              rtype=rtype,
              furn=furn,
              cont=cont,
              fkind=fkind,
              f_rtype=f_rtype,
              has_top=has_top,
              has_in=has_in,
              n_on=n_on)


def object_np(u, state, sc, o, allow_colour, allow_place):
  """Unique referring expression for object slot o: ((ids[L], len), valid)."""
  ob = state.objects
  cat, col = ob.category[o], ob.colour[o]
  same = sc['active'] & (ob.category == cat)
  same_c = same & (ob.colour == col)
  in_r = sc['rtype'] == sc['rtype'][o]
  on_f = (sc['fkind'] == sc['fkind'][o]) & (sc['cont'] == sc['cont'][o])
  has_r, has_f = sc['room'][o] >= 0, sc['furn'][o] >= 0
  counts = jnp.stack([
      same.sum(),
      same_c.sum(), (same & in_r).sum(), (same_c & in_r).sum(), (same & on_f).sum(),
      (same_c & on_f).sum()
  ])
  allowed = jnp.stack([
      True, allow_colour, allow_place & has_r, allow_colour & allow_place & has_r,
      allow_place & has_f, allow_colour & allow_place & has_f
  ])
  ok = (counts == 1) & allowed & sc['active'][o]
  logits = jnp.log(jnp.array([8., 4., 2., 1., 2., 1.])) + jnp.where(ok, 0.0, -1e9)
  v = categorical(u, logits)
  with_col = (v == 1) | (v == 3) | (v == 5)
  with_room = (v == 2) | (v == 3)
  with_furn = (v == 4) | (v == 5)
  prep = jax.tree.map(lambda a, b: jnp.where(sc['cont'][o], a, b), lx.word('in the'),
                      lx.word('on the'))
  ids = _cat([
      lx.word('the'),
      _opt(lx.row(lx.COL, col), with_col),
      lx.row(lx.OBJ, cat),
      _opt(lx.word('in the'), with_room),
      _opt(lx.row(lx.ROOM, jnp.maximum(sc['rtype'][o], 0)), with_room),
      _opt(prep, with_furn),
      _opt(lx.row(lx.FURN, jnp.maximum(sc['fkind'][o], 0)), with_furn)
  ])
  return ids, ok.any()


def furn_np(u, state, sc, f):
  """Unique referring expression for furniture slot f: ((ids[L], len), valid)."""
  h = state.house
  kind, col = h.furn_kind[f], h.furn_colour[f]
  same = h.furn_mask & (h.furn_kind == kind)
  same_c = same & (h.furn_colour == col)
  in_r = sc['f_rtype'] == sc['f_rtype'][f]
  counts = jnp.stack([same.sum(), same_c.sum(), (same & in_r).sum(), (same_c & in_r).sum()])
  ok = (counts == 1) & h.furn_mask[f] & jnp.stack(
      [True, True, sc['f_rtype'][f] >= 0, sc['f_rtype'][f] >= 0])
  v = categorical(u, jnp.log(jnp.array([8., 3., 3., 1.])) + jnp.where(ok, 0.0, -1e9))
  with_col, with_room = (v == 1) | (v == 3), v >= 2
  ids = _cat([
      lx.word('the'),
      _opt(lx.row(lx.COL, col), with_col),
      lx.row(lx.FURN, kind),
      _opt(lx.word('in the'), with_room),
      _opt(lx.row(lx.ROOM, jnp.maximum(sc['f_rtype'][f], 0)), with_room)
  ])
  return ids, ok.any()


def _thing(cat, col, with_col, plural):
  """'a red duck' / 'an apple' (plural: 'red ducks')."""
  art = jax.tree.map(lambda a, b: jnp.where(with_col, a, b), lx.row(lx.COL_ART, col),
                     lx.row(lx.OBJ_ART, cat))
  noun = lx.row(lx.OBJ_PL if plural else lx.OBJ, cat)
  return _cat([_opt(art, not plural), _opt(lx.row(lx.COL, col), with_col), noun])


def _empty():
  return lx.EMPTY


def sample_instruction(key,
                       state: types.State,
                       cfg,
                       variant_mask=None,
                       probe_mode=False,
                       drum_only=False) -> dict:
  """Sample one grounded instruction/question.

  variant_mask: bool[NV] of allowed variants; probe_mode: first template, no wrapper (static);
  drum_only: (may be traced) only drum objects may be the target object.
  Passes, in order (each takes its random draws from `ctx.D` in turn, so the order is part of
  the episode a key gives): the scene and referring expressions, every variant's candidate, the
  choice of a variant, its wording, the ambiguity on purpose.
  """
  ctx = _context(key, state, cfg, drum_only)
  res = {}
  for add in (_go, _lift_bring_show, _position, _together, _clear, _color, _count, _exist, _where,
              _what_on):
    res = {**res, **add(ctx)}
  ins = _choose(res, ctx, variant_mask)
  ins = _word(ins, ctx, probe_mode)
  ins = _ambiguity(ins, ctx, probe_mode)
  return _result(ins)


class _Ctx:
  """What every variant pass reads: the state, the scene facts, the candidate masks and
  referring expressions, and the draws (`D()`, one fresh uniform vector per call)."""

  def __init__(self, **kw):
    self.__dict__.update(kw)


def _context(key, state: types.State, cfg, drum_only) -> _Ctx:
  """Scene facts, referring expressions of every object and furniture piece, the main objects."""
  h, ob, so = state.house, state.objects, state.solver
  sc = scene(state)
  n_obj, n_furn, n_room = ob.mask.shape[0], h.furn_mask.shape[0], h.room_mask.shape[0]
  k_draw, k_np = jax.random.split(key)
  D = _Draws(k_draw, 48, max(n_obj, n_furn, n_room, NV, NO_CAT * NO_COL))
  u_np = jax.random.uniform(k_np, (4, max(n_obj, n_furn), 6), minval=1e-6, maxval=1 - 1e-6)
  oi, fi = jnp.arange(n_obj), jnp.arange(n_furn)
  cat_ok = jnp.ones((NO_CAT,), bool)
  if names.DRUM >= 0 and not cfg.enable_drum:
    cat_ok = cat_ok.at[names.DRUM].set(False)
  obj_ok = sc['active'] & jnp.where(drum_only, ob.category == names.DRUM, cat_ok[ob.category])

  np_full = jax.vmap(lambda u, o: object_np(u, state, sc, o, True, True))(u_np[0, :n_obj], oi)
  np_nocol = jax.vmap(lambda u, o: object_np(u, state, sc, o, False, True))(u_np[1, :n_obj], oi)
  np_noplace = jax.vmap(lambda u, o: object_np(u, state, sc, o, True, False))(u_np[2, :n_obj], oi)
  fnp = jax.vmap(lambda u, f: furn_np(u, state, sc, f))(u_np[3, :n_furn], fi)
  ref = np_full[1] & obj_ok
  fref = fnp[1]
  d_solver = jnp.linalg.norm(ob.pos[:, :2] - so.pos, axis=-1)
  d_setter = jnp.linalg.norm(ob.pos[:, :2] - state.setter.pos, axis=-1)
  f_d_solver = jax.vmap(lambda f: rel.dist_to_rect(so.pos, rel.footprint(h, f)))(fi)
  rtypes = h.room_type
  room_unique = h.room_mask & (jax.vmap(lambda r: (h.room_mask & (rtypes == r)).sum())(rtypes) == 1)
  o_main = choice(D(), ref)
  o_far = choice(D(), _far(ref, d_solver, GO_MIN_DIST))
  o_bring = choice(D(), _far(ref, d_setter, GO_MIN_DIST))
  return _Ctx(state=state,
              cfg=cfg,
              h=h,
              ob=ob,
              so=so,
              sc=sc,
              n_obj=n_obj,
              n_room=n_room,
              D=D,
              oi=oi,
              fi=fi,
              cat_ok=cat_ok,
              obj_ok=obj_ok,
              np_full=np_full,
              np_nocol=np_nocol,
              np_noplace=np_noplace,
              fnp=fnp,
              ref=ref,
              fref=fref,
              f_d_solver=f_d_solver,
              rtypes=rtypes,
              room_unique=room_unique,
              o_main=o_main,
              o_far=o_far,
              o_bring=o_bring)


def _far(mask, d, dmin):
  """Candidates at least min(dmin, 0.7 * farthest candidate) away (go/bring start far)."""
  dmax = jnp.max(jnp.where(mask, d, 0.0))
  return mask & (d >= jnp.minimum(dmin, 0.7 * dmax))


def _npick(t, o):
  """The (ids, length) of referring expression table t for object o."""
  return (t[0][0][o], t[0][1][o])


def _fpick(ctx, f):
  return (ctx.fnp[0][0][f], ctx.fnp[0][1][f])


def _room_words(ctx, r):
  return lx.row(lx.ROOM, jnp.maximum(ctx.rtypes[r], 0))


def _variant(feasible, args, answer=-1, accept=(-1, -1, -1, -1), **fill) -> dict:
  """One variant's candidate: feasible, args, answer, accepted answers, the template's fillers."""
  empty = _empty()
  return dict(feasible=jnp.asarray(feasible, bool),
              args=jnp.asarray(args, jnp.int32),
              answer=jnp.asarray(answer, jnp.int32),
              accept=jnp.stack([jnp.asarray(a, jnp.int32) for a in accept]),
              fill={s: fill.get(s, empty) for s in ('o', 'o2', 'f', 'r', 'x', 'xs')})


def _go(ctx) -> dict:
  """go to an object (far from the solver), a furniture piece, another room of a unique type."""
  f_go = choice(ctx.D(), _far(ctx.fref, ctx.f_d_solver, GO_MIN_DIST))
  solver_room = rel.room_of(ctx.h, ctx.so.pos)
  r_ok = ctx.room_unique & (jnp.arange(ctx.n_room) != solver_room)
  r_go = choice(ctx.D(), r_ok)
  return {
      'go_obj': _variant(ctx.ref.any(), [ctx.o_far, -1, -1, -1], o=_npick(ctx.np_full, ctx.o_far)),
      'go_furn': _variant(ctx.fref.any(), [-1, -1, f_go, -1], f=_fpick(ctx, f_go)),
      'go_room': _variant(r_ok.any(), [-1, -1, -1, r_go], r=_room_words(ctx, r_go))
  }


def _lift_bring_show(ctx) -> dict:
  o, any_ref = ctx.o_main, ctx.ref.any()
  return {
      'lift': _variant(any_ref, [o, -1, -1, -1], o=_npick(ctx.np_full, o)),
      'bring': _variant(any_ref, [ctx.o_bring, -1, -1, -1], o=_npick(ctx.np_full, ctx.o_bring)),
      'show': _variant(any_ref, [o, -1, -1, -1], o=_npick(ctx.np_full, o))
  }


def _position(ctx) -> dict:
  """on / in (only where the object fits upright beside what is there), near an object or a
  furniture piece (not near already), under a table-like piece."""
  h, ob, sc, fi, oi, fref, o_main = ctx.h, ctx.ob, ctx.sc, ctx.fi, ctx.oi, ctx.fref, ctx.o_main
  o_np = _npick(ctx.np_full, o_main)
  any_ref = ctx.ref.any()
  on_now = sc['furn'][o_main]
  skip_main = ~sc['active'] | (oi == o_main)
  fit_on = jax.vmap(lambda f: fits(h, ob, o_main, f, False, skip_main))(fi)
  fit_in = jax.vmap(lambda f: fits(h, ob, o_main, f, True, skip_main))(fi)
  f_on_ok = fref & sc['has_top'] & (fi != on_now) & fit_on
  f_on = choice(ctx.D(), f_on_ok)
  f_in_ok = fref & sc['has_in'] & (fi != on_now) & fit_in
  f_in = choice(ctx.D(), f_in_ok)
  d_oo = jnp.linalg.norm(ob.pos[:, :2] - ob.pos[o_main, :2], axis=-1)
  o2_ok = ctx.ref & (oi != o_main) & (d_oo > rel.NEAR_DIST + 0.5)
  o2 = choice(ctx.D(), o2_ok)
  f_near_d = jax.vmap(lambda f: rel.dist_to_rect(ob.pos[o_main, :2], rel.footprint(h, f)))(fi)
  f_near_ok = fref & (f_near_d > rel.NEAR_DIST + 0.5)
  f_near = choice(ctx.D(), f_near_ok)
  under_ok = fref & jnp.isin(h.furn_kind, jnp.asarray(UNDER_KINDS or (-2,))) & jnp.isfinite(
      jax.vmap(lambda f: rel.under_height(h, f))(fi))
  f_under = choice(ctx.D(), under_ok)
  return {
      'position_on':
          _variant(any_ref & f_on_ok.any(), [o_main, -1, f_on, rel.REL_ON],
                   o=o_np,
                   f=_fpick(ctx, f_on)),
      'position_in':
          _variant(any_ref & f_in_ok.any(), [o_main, -1, f_in, rel.REL_IN],
                   o=o_np,
                   f=_fpick(ctx, f_in)),
      'position_near_obj':
          _variant(any_ref & o2_ok.any(), [o_main, o2, -1, rel.REL_NEAR],
                   o=o_np,
                   o2=_npick(ctx.np_full, o2)),
      'position_near_furn':
          _variant(any_ref & f_near_ok.any(), [o_main, -1, f_near, rel.REL_NEAR],
                   o=o_np,
                   f=_fpick(ctx, f_near)),
      'position_under':
          _variant(any_ref & under_ok.any(), [o_main, -1, f_under, rel.REL_UNDER],
                   o=o_np,
                   f=_fpick(ctx, f_under))
  }


def _together(ctx) -> dict:
  ob, o_main = ctx.ob, ctx.o_main
  d_oo = jnp.linalg.norm(ob.pos[:, :2] - ob.pos[o_main, :2], axis=-1)
  o2t_ok = ctx.ref & (ctx.oi != o_main) & (d_oo > 1.0)
  o2t = choice(ctx.D(), o2t_ok)
  return {
      'together':
          _variant(ctx.ref.any() & o2t_ok.any(), [o_main, o2t, -1, -1],
                   o=_npick(ctx.np_full, o_main),
                   o2=_npick(ctx.np_full, o2t))
  }


def _clear(ctx) -> dict:
  """clear a furniture piece with 1 to 3 things on it (only with cfg.enable_clear)."""
  clear_ok = ctx.fref & (ctx.sc['n_on'] >= 1) & (ctx.sc['n_on'] <= 3)
  f_clear = choice(ctx.D(), clear_ok)
  return {
      'clear':
          _variant(clear_ok.any() & ctx.cfg.enable_clear, [-1, -1, f_clear, -1],
                   f=_fpick(ctx, f_clear))
  }


def _color(ctx) -> dict:
  """What colour is ... (no colour in the expression)."""
  ob = ctx.ob
  col_ok = ctx.np_nocol[1] & ctx.obj_ok
  o_col = choice(ctx.D(), col_ok)
  return {
      'color':
          _variant(col_ok.any(), [o_col, -1, -1, -1],
                   A_COL + ob.colour[o_col], (A_COL + ob.colour[o_col], -1, -1, -1),
                   o=_npick(ctx.np_nocol, o_col))
  }


def _count(ctx) -> dict:
  """How many (colour) things of a category in the house / a room of a unique type."""
  D, ob, sc, cat_ok = ctx.D, ctx.ob, ctx.sc, ctx.cat_ok
  present = (jax.vmap(lambda c: (sc['active'] & (ob.category == c)).any())(jnp.arange(NO_CAT)) &
             cat_ok)
  c_cnt = jnp.where(D()[0] < 0.8, choice(D(), present), choice(D(), cat_ok))
  o_of_c = choice(D(), sc['active'] & (ob.category == c_cnt))
  use_col = (D()[0] < 0.3) & (sc['active'] & (ob.category == c_cnt)).any()
  col_cnt = jnp.where(use_col, ob.colour[o_of_c], -1)
  match = sc['active'] & (ob.category == c_cnt) & ((col_cnt < 0) | (ob.colour == col_cnt))
  xs = _thing(c_cnt, jnp.maximum(col_cnt, 0), col_cnt >= 0, True)
  n_house = jnp.minimum(match.sum(), names.MAX_COUNT)
  r_cnt = choice(D(), ctx.room_unique)
  n_room_c = jnp.minimum((match & (sc['room'] == r_cnt)).sum(), names.MAX_COUNT)
  return {
      'count_house':
          _variant(present.any(), [c_cnt, col_cnt, -1, -1],
                   A_NUM + n_house, (A_NUM + n_house, -1, -1, -1),
                   xs=xs),
      'count_room':
          _variant(present.any() & ctx.room_unique.any(), [c_cnt, col_cnt, -1, r_cnt],
                   A_NUM + n_room_c, (A_NUM + n_room_c, -1, -1, -1),
                   xs=xs,
                   r=_room_words(ctx, r_cnt))
  }


def _exist_variant(ctx, where_mask, args_fn, feasible, **fill) -> dict:
  """Is there a (colour) thing in the place: half the time a present one, else an absent one."""
  D, ob, sc, cat_ok, obj_ok = ctx.D, ctx.ob, ctx.sc, ctx.cat_ok, ctx.obj_ok
  o_in = choice(D(), where_mask & obj_ok)
  has_any = (where_mask & obj_ok).any()
  want_yes = (D()[0] < 0.5) & has_any
  with_col = D()[0] < 0.4
  pc = jnp.zeros((NO_CAT, NO_COL), bool).at[ob.category, ob.colour].max(where_mask & sc['active'])
  pcat = pc.any(-1)
  absent = (jnp.where(with_col, ~pc, ~pcat[:, None] & (jnp.arange(NO_COL) == 0)[None, :]) &
            cat_ok[:, None])
  flat = choice(D(), absent.reshape(-1))
  c = jnp.where(want_yes, ob.category[o_in], flat // NO_COL)
  col = jnp.where(want_yes, ob.colour[o_in], flat % NO_COL)
  col = jnp.where(with_col, col, -1)
  ans = jnp.where(want_yes, A_YES, A_NO)
  return _variant(feasible & (want_yes | absent.any()),
                  args_fn(c, col),
                  ans, (ans, -1, -1, -1),
                  x=_thing(c, jnp.maximum(col, 0), col >= 0, False),
                  **fill)


def _exist(ctx) -> dict:
  """Is there ... in a room / on / in a furniture piece / in the house."""
  sc = ctx.sc
  out = {}
  r_ex = choice(ctx.D(), ctx.room_unique)
  out['exist_room'] = _exist_variant(ctx,
                                     sc['room'] == r_ex,
                                     lambda c, col: [c, col, -1, r_ex],
                                     ctx.room_unique.any(),
                                     r=_room_words(ctx, r_ex))
  for v, has in (('exist_on', sc['has_top'] & ~sc['has_in']), ('exist_in', sc['has_in'])):
    f_ex_ok = ctx.fref & has
    f_ex = choice(ctx.D(), f_ex_ok)
    out[v] = _exist_variant(ctx,
                            sc['furn'] == f_ex,
                            lambda c, col, f_ex=f_ex: [c, col, f_ex, -1],
                            f_ex_ok.any(),
                            f=_fpick(ctx, f_ex))
  out['exist_house'] = _exist_variant(ctx, jnp.ones((ctx.n_obj,), bool),
                                      lambda c, col: [c, col, -1, -1], True)
  return out


def _where(ctx) -> dict:
  """Where is ... (no place in the expression): the furniture kind, else the room type."""
  sc = ctx.sc
  wh_ok = ctx.np_noplace[1] & ctx.obj_ok & (sc['room'] >= 0)
  o_wh = choice(ctx.D(), wh_ok)
  a_f = jnp.where(sc['furn'][o_wh] >= 0, A_FURN + jnp.maximum(sc['fkind'][o_wh], 0), -1)
  a_r = A_ROOM + jnp.maximum(sc['rtype'][o_wh], 0)
  return {
      'where':
          _variant(wh_ok.any(), [o_wh, -1, -1, -1],
                   jnp.where(a_f >= 0, a_f, a_r),
                   (jnp.where(a_f >= 0, a_f, a_r), jnp.where(a_f >= 0, a_r, -1), -1, -1),
                   o=_npick(ctx.np_noplace, o_wh))
  }


def _what_on(ctx) -> dict:
  """What is on / in ...: any category present there is accepted (first four slots)."""
  sc, ob = ctx.sc, ctx.ob
  out = {}
  for v, has in (('what_on', sc['has_top'] & ~sc['has_in']), ('what_in', sc['has_in'])):
    wo_ok = ctx.fref & (sc['n_on'] >= 1) & has
    f_wo = choice(ctx.D(), wo_ok)
    on_f = sc['active'] & (sc['furn'] == f_wo)
    # the first four objects on it (slot order); cumsum ranks avoid a sort
    rank = jnp.cumsum(on_f) - 1
    acc = jnp.full((4,), -1, jnp.int32).at[jnp.where(on_f & (rank < 4), rank,
                                                     4)].set(A_OBJ + ob.category, mode='drop')
    out[v] = _variant(wo_ok.any(), [-1, -1, f_wo, -1],
                      acc[0],
                      tuple(acc[i] for i in range(4)),
                      f=_fpick(ctx, f_wo))
  return out


def _choose(res: dict, ctx, variant_mask) -> dict:
  """Pick a variant: uniform over the feasible prompts, then over their feasible variants
  (masked by `variant_mask`, cfg.enable_clear and cfg.prompts); its args, answers and fillers."""
  cfg = ctx.cfg
  feas = jnp.stack([res[v]['feasible'] for v in prompts.VARIANT_NAMES])
  if variant_mask is not None:
    feas = feas & variant_mask
  if not cfg.enable_clear:
    feas = feas & (jnp.asarray(_PROMPT_OF_VARIANT) != prompts.PROMPT_ID['clear'])
  if cfg.prompts:  # names checked by config.validate
    allowed = [prompts.PROMPT_ID[p] for p in cfg.prompts]
    feas = feas & jnp.asarray(np.isin(_PROMPT_OF_VARIANT, allowed))
  n_feas_prompt = jnp.zeros((len(prompts.PROMPTS),), jnp.int32).at[_PROMPT_OF_VARIANT].add(feas)
  w = feas / jnp.maximum(n_feas_prompt[_PROMPT_OF_VARIANT], 1)
  v = categorical(ctx.D(), jnp.where(feas, jnp.log(jnp.maximum(w, 1e-9)), -1e9))
  pick = lambda f: jnp.stack([f(res[n]) for n in prompts.VARIANT_NAMES])[v]
  fill = {
      s: (pick(lambda r: r['fill'][s][0]), pick(lambda r: r['fill'][s][1]))
      for s in ('o', 'o2', 'f', 'r', 'x', 'xs')
  }
  prompt = jnp.asarray(_PROMPT_OF_VARIANT)[v]
  return dict(v=v,
              ok=feas.any(),
              prompt=prompt,
              is_q=prompt >= len(prompts.INSTRUCTIONS),
              args=pick(lambda r: r['args']),
              answer=pick(lambda r: r['answer']),
              accept=pick(lambda r: r['accept']),
              fill=fill)


def _pick_int(u, n):
  return jnp.minimum((u * n).astype(jnp.int32), n - 1)


def _word(ins: dict, ctx, probe_mode) -> dict:
  """The template (the first in probe mode, else a random one) and the politeness wrapper
  (none in probe mode)."""
  D, v, fill = ctx.D, ins['v'], dict(ins['fill'])
  u_t, u_p, u_s = D()[0], D()[0], D()[0]
  first = jnp.asarray(lx.VARIANT_TPL_FIRST)[v]
  count = jnp.asarray(lx.VARIANT_TPL_COUNT)[v]
  tpl = first if probe_mode else first + _pick_int(u_t, count)
  if probe_mode:
    fill['pre'], fill['suf'] = _empty(), _empty()
  else:
    ip = lx.row(lx.INSTR_PRE, _pick_int(u_p, lx.INSTR_PRE[0].shape[0]))
    qp = lx.row(lx.Q_PRE, _pick_int(u_p, lx.Q_PRE[0].shape[0]))
    fill['pre'] = jax.tree.map(lambda a, b: jnp.where(ins['is_q'], a, b), qp, ip)
    fill['suf'] = lx.row(lx.INSTR_SUF, _pick_int(u_s, lx.INSTR_SUF[0].shape[0]))
  return {**ins, 'tpl': tpl, 'fill': fill}


def _ambiguity(ins: dict, ctx, probe_mode) -> dict:
  """With cfg.clarify_prob (0 in probe mode) an instruction whose object shares its category
  names it by the bare category; the unique expression becomes the clarification reply."""
  D, ob, sc, args, fill = ctx.D, ctx.ob, ctx.sc, ins['args'], dict(ins['fill'])
  clarify_prob = 0.0 if probe_mode else float(ctx.cfg.clarify_prob)
  u_c, u_cp = D()[0], D()[0]
  cat_t = ob.category[jnp.maximum(args[0], 0)]
  n_same = (sc['active'] & (ob.category == cat_t)).sum()
  o2_same = (args[1] >= 0) & (ob.category[jnp.maximum(args[1], 0)] == cat_t)
  ambiguous = (ins['ok'] & ~ins['is_q'] & (args[0] >= 0) & (n_same >= 2) & ~o2_same &
               (u_c < clarify_prob))
  clarify, _ = lx.concat(
      [lx.row(lx.CLARIFY_PRE, _pick_int(u_cp, lx.CLARIFY_PRE[0].shape[0])), fill['o']],
      specs.SETTER_TEXT_LEN)
  bare = _cat([lx.word('the'), lx.row(lx.OBJ, cat_t)])
  fill['o'] = jax.tree.map(lambda a, b: jnp.where(ambiguous, a, b), bare, fill['o'])
  return {**ins, 'fill': fill, 'ambiguous': ambiguous, 'clarify': clarify}


def _result(ins: dict) -> dict:
  """The utterance, and every field -1 / 0 when no variant was feasible."""
  ok, is_q, v, ambiguous = ins['ok'], ins['is_q'], ins['v'], ins['ambiguous']
  text, _ = lx.assemble(ins['tpl'], ins['fill'], specs.SETTER_TEXT_LEN)
  return dict(ok=ok,
              prompt=jnp.where(ok, ins['prompt'], -1),
              variant=jnp.where(ok, v, -1),
              args=jnp.where(ok, ins['args'], -1),
              answer=jnp.where(ok & is_q, ins['answer'], -1),
              accept=jnp.where(ok & is_q, ins['accept'], -1),
              tpl=ins['tpl'],
              text=jnp.where(ok, text, 0),
              ambiguous=ambiguous,
              clarify=jnp.where(ambiguous, ins['clarify'], 0))
