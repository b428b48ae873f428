"""Where a probe episode fails: phase diagnostics from privileged state, for evaluation only.

A success rate says whether an episode of a probe succeeded, not how far it got. These phase
figures say how far: for `go`, how close the solver came to its target and whether it ended within
the judge's distance; for `lift` (and `drum_lift`) and `position`, how many episodes got the
instruction's object within reach, under the view centre, grabbed, lifted and (position) let go.
They are read from the true state inside the evaluation rollout; the agent never sees them.

    acc = phases.init(states, cfg)             # the batch just reset (the probe instruction set)
    acc = phases.update(acc, states, cfg)      # after every env step (or macro step)
    vals = phases.episode_values(acc)          # {name: f32[B]}, one value per episode
    phases.summary(vals, 'lift')               # {name: float}, the means over the episodes

All but `summary` are pure jnp over a batch of states (leading axis B), so they jit; the target
is the instruction's, as the judge reads it (`Game.args`, captured at `init`). A step counts
while the instruction is live: the step it ends on (success or time-out) is the last, so the steps
an evaluation runs past the probe's limit, or after a success, change nothing.

Per-episode phases, each "at some counted step" (0/1, the summary gives the share of episodes):
  min_dist          closest horizontal distance (m) from the solver to the target, as the go judge
                    measures it: to an object's centre, to a furniture footprint, to a room's
                    rectangle (0 inside). Also reported for lift / position (to the object).
  end_within_reach  (go) on the last counted step the solver is within the judge's go distance
                    (`judge.GO_DIST` of an object, `GO_FURN_DIST` of furniture, inside the room);
                    the judge also needs the solver to face the target (not tested here).
  reach             the object's geometry (its primitives' world bounds) within `cfg.reach` of the
                    eye, the distance the grab reaches.
  aimed             the grab's own pick (`physics.cast_ray` along `physics.view_ray`, first thing
                    hit an object within `cfg.reach`) is the object.
  grabbed           the solver holds the object (`Solver.held`).
  lifted            held with its centre at least `judge.LIFT_Z` high (the judge's lift test).
  released          not held after having been held (position: let go).
Three counts of counted steps (env steps in `evaluate`'s rollouts; the summary gives the mean):
  aim_steps         steps the grab's pick is the object while nothing is held: how long the aim
                    dwells on it, the window a press has (the expert stops on it; an agent that
                    sweeps the view past it gets one or two).
  aim_frames        the same, counting only the steps that end on a frame (t a multiple of
                    specs.MACRO): the states an agent sees and chooses its next 8 actions from, so
                    the aims it can press on (an aim that only falls between frames is one it
                    sweeps through blind).
  longest_hold      the longest run of consecutive steps holding the object: a lift needs it held
                    until it is up, so a press followed by a release on the next step (a grab
                    button sampled independently on each of a macro step's 8 steps) shows here.
Each flag implies the one before: a grab is made on a step whose grab test picked the object (the
solver's pose after that step's move, the objects before the grab, a state the rollout does not
see), so grabbed counts as aimed; an aim hits the object's geometry within reach, so it counts as
within reach. The shares are therefore ordered: released, lifted <= grabbed <= aimed <= reach.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from playhouse_mjx import physics
from playhouse_mjx import probes as probes_lib
from playhouse_mjx import specs
from playhouse_mjx.language import judge
from playhouse_mjx.language import prompts
from playhouse_mjx.language import relations as rel

GO = ('min_dist', 'end_within_reach')
STEP_COUNTS = ('aim_steps', 'aim_frames', 'longest_hold')
LIFT = ('min_dist', 'reach', 'aimed', 'grabbed', 'lifted') + STEP_COUNTS
POSITION = LIFT[:5] + ('released',) + STEP_COUNTS
ORDER = GO + POSITION[1:]  # every phase, as tables list them
_FLAGS = ('reach', 'aimed', 'grabbed', 'lifted', 'released')


def names(probe: str) -> tuple[str, ...]:
  """The phases reported for a probe, in funnel order; () for probes without phases."""
  variants = set(probes_lib.PROBES[probe]['variants'])
  if variants <= {'go_obj', 'go_furn', 'go_room'}:
    return GO
  if variants == {'lift'}:
    return LIFT
  if all(v.startswith('position_') for v in variants):
    return POSITION
  return ()


def _distance(state, args, prompt):
  """(horizontal distance to the target, within the judge's go distance) of one state."""
  h, so = state.house, state.solver
  o, f, r = jnp.maximum(args[0], 0), jnp.maximum(args[2], 0), jnp.maximum(args[3], 0)
  d_obj = jnp.linalg.norm(so.pos - state.objects.pos[o, :2])
  d_furn = rel.dist_to_rect(so.pos, rel.footprint(h, f))
  d_room = rel.dist_to_rect(so.pos, h.room_rect[r])
  go = prompt == prompts.PROMPT_ID['go']
  obj = ~go | (args[0] >= 0)  # every other prompt with phases targets object args[0]
  furn = ~obj & (args[2] >= 0)
  dist = jnp.where(obj, d_obj, jnp.where(furn, d_furn, d_room))
  within = jnp.where(obj, d_obj <= judge.GO_DIST,
                     jnp.where(furn, d_furn <= judge.GO_FURN_DIST,
                               rel.room_of(h, so.pos) == r))
  return dist, within


def step_flags(state, args, cfg) -> dict:
  """One state's per-step tests of the object `args[0]` (no batch axis): near (its geometry
  within `cfg.reach` of the eye), aimed (the grab's pick), held, lifted (judge's lift test)."""
  ob, so = state.objects, state.solver
  o = jnp.maximum(args[0], 0)
  has = args[0] >= 0
  origin, direction = physics.view_ray(so, cfg)
  lo, hi = physics.object_prim_bounds(ob)
  gap = jnp.maximum(jnp.maximum(lo[o] - origin, origin - hi[o]), 0.0)
  near = jnp.linalg.norm(gap) <= cfg.reach
  t, kind, idx = physics.cast_ray(state.house, ob, origin, direction, state.setter, cfg)
  aimed = (kind == 2) & (idx == o) & (t <= cfg.reach)
  held = so.held == o
  lifted = held & (ob.pos[o, 2] >= judge.LIFT_Z)
  return {'near': near & has, 'aimed': aimed & has, 'held': held & has, 'lifted': lifted & has}


def init(states, cfg) -> dict:
  """The accumulator of a batch of states just reset into their probe episodes."""
  args, prompt = states.game.args, states.game.prompt
  no = jnp.zeros(prompt.shape, bool)
  acc = {
      'args': args,
      'prompt': prompt,
      'live': prompt >= 0,
      'min_dist': jnp.full(prompt.shape, jnp.inf, jnp.float32),
      'end_within_reach': no,
      'aim_steps': jnp.zeros(prompt.shape, jnp.int32),
      'aim_frames': jnp.zeros(prompt.shape, jnp.int32),
      'hold_run': jnp.zeros(prompt.shape, jnp.int32),
      'longest_hold': jnp.zeros(prompt.shape, jnp.int32),
      **{
          k: no for k in _FLAGS
      }
  }
  return _count(acc, states, cfg, ~no)


def _count(acc, states, cfg, counted):
  """acc with the batch's states folded in where `counted` (bool[B])."""
  dist, within = jax.vmap(_distance)(states, acc['args'], acc['prompt'])
  f = jax.vmap(lambda s, a: step_flags(s, a, cfg))(states, acc['args'])
  grabbed = acc['grabbed'] | f['held']
  aimed = acc['aimed'] | f['aimed'] | grabbed
  hold_run = jnp.where(f['held'], acc['hold_run'] + 1, 0)
  free_aim = f['aimed'] & ~f['held']
  on_frame = states.t % specs.MACRO == 0
  new = {
      'min_dist': jnp.minimum(acc['min_dist'], dist),
      'end_within_reach': within,
      'reach': acc['reach'] | f['near'] | aimed,
      'aimed': aimed,
      'grabbed': grabbed,
      'lifted': acc['lifted'] | f['lifted'],
      'released': acc['released'] | (acc['grabbed'] & ~f['held']),
      'aim_steps': acc['aim_steps'] + free_aim.astype(jnp.int32),
      'aim_frames': acc['aim_frames'] + (free_aim & on_frame).astype(jnp.int32),
      'hold_run': hold_run,
      'longest_hold': jnp.maximum(acc['longest_hold'], hold_run)
  }
  return {**acc, **{k: jnp.where(counted, v, acc[k]) for k, v in new.items()}}


def update(acc: dict, states, cfg) -> dict:
  """acc after one more env step (or macro step) of the batch: the step counts if the
  instruction was live before it (so its last step, the one it ended on, counts too)."""
  acc = _count(acc, states, cfg, acc['live'])
  return {**acc, 'live': acc['live'] & (states.game.prompt >= 0)}


def episode_values(acc: dict) -> dict:
  """{phase: f32[B]}: each episode's value of every phase (flags as 0/1, counts in steps)."""
  return {k: jnp.asarray(acc[k], jnp.float32) for k in ORDER}


def summary(values: dict, probe: str) -> dict:
  """{phase: float} of a probe: each of `names(probe)` averaged over the episodes of `values`
  ({phase: array [n]}, e.g. gathered `episode_values`); {} for probes without phases."""
  mean = lambda v: float(np.mean(v)) if v.size else float('nan')  # no scored episode: NaN
  return {k: mean(np.asarray(values[k], np.float64)) for k in names(probe)}


def fmt(name: str, value: float) -> str:
  """A phase value for a table: metres to 2 decimals, step counts to 1, shares as percentages."""
  if name in STEP_COUNTS:
    return f'{value:.1f} steps'
  return f'{value:.2f} m' if name == 'min_dist' else f'{value:.0%}'
