"""A tiny kinematic stand-in for the Playhouse, used only by the expert's unit tests
(tests/test_expert_policy.py).

Two rooms (x 0..5 and 5..10, y 0..5) joined by a door at (5, 2.5); a table against room 0's north
wall, a box (container) against room 1's east wall, three objects. Motion follows the conventions
of `playhouse_mjx.types` and the contract (yaw -= look_x * max_turn * dt; move y forward, x right);
grab picks the object nearest along the view ray within reach; a released object drops onto the
highest surface under it. It exists so the expert's planning and control can be tested without
the real physics; the gate runs on the real `Playhouse`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import specs, types

DOOR_Y, DOOR_HALF = 2.5, 0.6


def make_state(cfg, prompt: int, args, solver_pos=(2.5, 1.5), solver_yaw=0.0) -> types.State:
  f32 = lambda x: jnp.asarray(x, jnp.float32)
  i32 = lambda x: jnp.asarray(x, jnp.int32)
  house = types.House(room_rect=f32([[0, 0, 5, 5], [5, 0, 10, 5]]),
                      room_type=i32([0, 1]),
                      room_mask=jnp.array([True, True]),
                      door_pos=f32([[5.0, DOOR_Y]]),
                      door_rooms=i32([[0, 1]]),
                      door_mask=jnp.array([True]),
                      box_center=jnp.zeros((1, 3)),
                      box_half=jnp.zeros((1, 3)),
                      box_rgb=jnp.zeros((1, 3)),
                      box_solid=jnp.array([False]),
                      box_furn=i32([-1]),
                      box_mask=jnp.array([False]),
                      furn_kind=i32([0, 9]),
                      furn_room=i32([0, 1]),
                      furn_center=f32([[2.5, 4.55, 0.375], [9.6, 2.5, 0.15]]),
                      furn_half=f32([[0.6, 0.4, 0.375], [0.3, 0.3, 0.15]]),
                      furn_colour=i32([0, 1]),
                      furn_mask=jnp.array([True, True]),
                      surf_rect=f32([[0, 0, 5, 5], [5, 0, 10, 5], [1.9, 4.15, 3.1, 4.95],
                                     [9.35, 2.25, 9.85, 2.75]]),
                      surf_z=f32([0.0, 0.0, 0.75, 0.02]),
                      surf_furn=i32([-1, -1, 0, 1]),
                      surf_room=i32([0, 1, 0, 1]),
                      surf_container=jnp.array([False, False, False, True]),
                      surf_mask=jnp.array([True] * 4))
  objects = types.Objects(category=i32([0, 1, 2]),
                          colour=i32([0, 1, 2]),
                          mask=jnp.array([True] * 3),
                          pos=f32([[2.7, 4.5, 0.85], [7.0, 1.0, 0.1], [8.0, 4.0, 0.1]]),
                          quat=jnp.tile(f32([1, 0, 0, 0]), (3, 1)),
                          vel=jnp.zeros((3, 3)),
                          half=f32([[0.1, 0.1, 0.1]] * 3),
                          resting=jnp.array([True] * 3),
                          angvel=jnp.zeros((3, 3)))
  solver = types.Solver(pos=f32(solver_pos),
                        yaw=f32(solver_yaw),
                        pitch=f32(0.0),
                        vel=jnp.zeros(2),
                        held=i32(-1),
                        hold_dist=f32(1.0),
                        hold_quat=f32([1, 0, 0, 0]),
                        grab_prev=jnp.array(False))
  game = types.Game(prompt=i32(prompt),
                    args=i32(args),
                    answer=i32(-1),
                    setter_text=jnp.zeros(32, jnp.int32),
                    solver_text=jnp.zeros(25, jnp.int32),
                    t_instr=i32(0),
                    dwell=i32(0),
                    n_instr=i32(1),
                    n_success=i32(0),
                    success=jnp.array(False),
                    extra={})
  return types.State(house=house,
                     objects=objects,
                     solver=solver,
                     setter=types.Setter(pos=f32([4.0, 1.0]), yaw=f32(0.0)),
                     game=game,
                     obs={},
                     reward=f32(0),
                     done=jnp.array(False),
                     t=i32(0),
                     key=jax.random.PRNGKey(0))


def step(state: types.State, action: dict, cfg) -> types.State:
  a = specs.clip_action(action)
  s, o, h = state.solver, state.objects, state.house
  noop = a['move_noop'] == 1
  mv = jnp.where(noop, 0.0, specs.bin_to_unit(a['move'], specs.MOVE_BINS))
  lk = jnp.where(noop, 0.0, specs.bin_to_unit(a['look'], specs.LOOK_BINS))
  push = jnp.where(noop, 0.0, specs.ternary_to_unit(a['push_pull']))
  grab = jnp.where(noop, 0, a['grab']) == 1
  dt, r = cfg.dt, cfg.avatar_radius
  yaw = s.yaw - lk[0] * cfg.max_turn * dt  # look x > 0 turns right, as physics.py
  pitch = jnp.clip(s.pitch + lk[1] * cfg.max_turn * dt, -cfg.max_pitch, cfg.max_pitch)
  fwd = jnp.array([jnp.cos(yaw), jnp.sin(yaw)])
  right = jnp.array([jnp.sin(yaw), -jnp.cos(yaw)])
  vel = (fwd * mv[1] + right * mv[0]) * cfg.max_speed
  new = s.pos + vel * dt
  new = jnp.clip(new, jnp.array([r, r]), jnp.array([10 - r, 5 - r]))
  in_wall = (jnp.abs(new[0] - 5.0) < r + 0.05) & (jnp.abs(new[1] - DOOR_Y) > DOOR_HALF - r)
  in_furn = jnp.any(jnp.all(jnp.abs(new[None] - h.furn_center[:, :2]) < h.furn_half[:, :2] + r, -1))
  new = jnp.where(in_wall | in_furn, s.pos, new)
  eye = jnp.concatenate([new, jnp.array([cfg.eye_height])])
  d = jnp.array([jnp.cos(pitch) * jnp.cos(yaw), jnp.cos(pitch) * jnp.sin(yaw), jnp.sin(pitch)])
  rel = o.pos - eye
  t = rel @ d
  perp = jnp.linalg.norm(rel - t[:, None] * d, axis=-1)
  hit = (t > 0) & (t < cfg.reach) & (perp < jnp.max(o.half, -1) * 1.2) & o.mask
  cand = jnp.argmin(jnp.where(hit, t, 1e9))
  rising = grab & ~s.grab_prev & (s.held < 0) & jnp.any(hit)
  held = jnp.where(rising, cand, jnp.where(grab, s.held, -1))
  hold_dist = jnp.where(rising, jnp.clip(t[cand], *cfg.hold_dist), s.hold_dist)
  hold_dist = jnp.clip(hold_dist + push * 1.0 * dt, *cfg.hold_dist)
  pos = o.pos
  pos = jnp.where((jnp.arange(3) == held)[:, None] & (held >= 0), eye + d * hold_dist, pos)
  dropped = (s.held >= 0) & (held < 0)

  def land(p, half_z):
    inside = ((p[0] >= h.surf_rect[:, 0]) & (p[0] <= h.surf_rect[:, 2]) &
              (p[1] >= h.surf_rect[:, 1]) & (p[1] <= h.surf_rect[:, 3]) & (h.surf_z <= p[2]))
    z = jnp.max(jnp.where(inside, h.surf_z, 0.0))
    return p.at[2].set(z + half_z)

  idx = jnp.maximum(s.held, 0)
  pos = jnp.where(dropped & (jnp.arange(3) == idx)[:, None], land(pos[idx], o.half[idx, 2]), pos)
  solver = s.replace(pos=new,
                     yaw=yaw,
                     pitch=pitch,
                     vel=vel,
                     held=held.astype(jnp.int32),
                     hold_dist=hold_dist,
                     grab_prev=grab)
  g = state.game
  said = a['text_noop'] == 0
  game = g.replace(solver_text=jnp.where(said, a['text'], g.solver_text), t_instr=g.t_instr + 1)
  return state.replace(solver=solver, objects=o.replace(pos=pos), game=game, t=state.t + 1)
