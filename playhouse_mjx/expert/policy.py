"""The scripted expert solver: a small per-instruction state machine over privileged state.

Each step it decodes the current instruction (`tasks.decode`), picks a goal (fetch an object,
carry it to a destination, go to / look at a referent), routes there through doors
(`geometry.route_waypoint`; when furniture blocks the straight line, via an approach point out
in front of the goal whose last leg is clear, else via the room centre),
aims the view, grabs on a rising edge, keeps the held object upright and axis-aligned with the
rotate action (it would tilt with the view otherwise), releases over the drop point (for on / in:
the spot where the object fits, `setter.placement`) and, for questions, looks at what the answer
is about for a while before speaking it on a high-level step (t % 8 == 0). It stands back from
low shelves until the view ray passes below the board above.
When the setter named the object ambiguously (`Game.extra['ambiguous']`, privileged), the expert
first stands still and asks a clarifying question ("which ball?", `language.clarify_tokens`) on
high-level steps until the game's reply clears the flag, then does the task as usual.

It is reactive: everything except a few flags (reaction delay, released, spoken, retries, noise)
is recomputed from the state each step, so a failed grab or a drop that rolls away is retried.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from playhouse_mjx import geometry as geo
from playhouse_mjx import physics
from playhouse_mjx import specs
from playhouse_mjx.expert import control as C
from playhouse_mjx.expert import geometry as G
from playhouse_mjx.expert import targets as T
from playhouse_mjx.expert import tasks as K
from playhouse_mjx.language import answers
from playhouse_mjx.language import relations as R
from playhouse_mjx.language import setter as S
from playhouse_mjx.types import State


@struct.dataclass
class ExpertState:
  """Memory of the expert between steps (one per episode; vmap it with the env state)."""
  next_door: jax.Array  # i32[R, R] door to take from room a towards room b (from init)
  instr: jax.Array  # i32[]  Game.n_instr of the instruction being worked on
  wait: jax.Array  # i32[]  reaction steps left before acting on it
  released: jax.Array  # bool[] the carried object was released at the destination
  settle: jax.Array  # i32[]  steps since that release
  looked: jax.Array  # i32[]  steps the answer's referent has been in view
  spoken: jax.Array  # bool[] answered this instruction
  retries: jax.Array  # i32[]  wrong/failed grabs (shifts the stand point sideways)
  stuck: jax.Array  # i32[]  steps at the stand point without the view ray on the target
  noise_left: jax.Array  # i32[] steps of injected mistake left
  noise_val: jax.Array  # f32[4] (move x, move y, look x, look y) of that mistake
  t_act: jax.Array  # i32[]  steps spent acting on this instruction


def init(state: State, cfg) -> ExpertState:
  """Expert memory for a fresh episode: precomputes the room/door graph of the house."""
  del cfg
  return ExpertState(next_door=G.next_door_table(state.house),
                     instr=jnp.full((), -1, jnp.int32),
                     wait=jnp.zeros((), jnp.int32),
                     released=jnp.zeros((), bool),
                     settle=jnp.zeros((), jnp.int32),
                     looked=jnp.zeros((), jnp.int32),
                     spoken=jnp.zeros((), bool),
                     retries=jnp.zeros((), jnp.int32),
                     stuck=jnp.zeros((), jnp.int32),
                     noise_left=jnp.zeros((), jnp.int32),
                     noise_val=jnp.zeros((4,), jnp.float32),
                     t_act=jnp.zeros((), jnp.int32))


def _answer_tokens(game, key):
  """A correct, paraphrased answer utterance (int32[25])."""
  return jnp.asarray(answers.answer_tokens(game, key), jnp.int32).reshape(specs.SOLVER_TEXT_LEN)


def _clarify_tokens(category, key):
  """A clarifying question ("which ball?", int32[25])."""
  return jnp.asarray(answers.clarify_tokens(category, key),
                     jnp.int32).reshape(specs.SOLVER_TEXT_LEN)


class _W:
  """The working values of one expert step: each pass returns a copy with its results added."""

  def __init__(self, base=None, **new):
    if base is not None:
      self.__dict__.update(base.__dict__)
    self.__dict__.update(new)


def act(es: ExpertState, state: State, key: jax.Array, cfg) -> tuple[dict, ExpertState]:
  """One expert action for one env step (pure; vmap over a batch of (es, state, key)).

  A list of passes over the step's working values, in the order the decisions depend on each
  other: the new instruction and what to do now, where to stand and aim for fetching, carrying
  and looking, the route, the view, the hands, speech, idling and noise; then the action.
  """
  w = _start(es, state, key, cfg)
  w = _new_instruction(w)
  w = _what_now(w)
  w = _fetch_target(w)
  w = _carry_target(w)
  w = _goal(w)
  w = _navigate(w)
  w = _look(w)
  w = _hands(w)
  w = _speak(w)
  w = _idle_and_noise(w)
  return _emit(w)


def _start(es: ExpertState, state: State, key: jax.Array, cfg) -> _W:
  """The config's numbers (static), the step's keys and the parts of the state every pass reads."""
  k_wait, k_idle, k_noise, k_nlen, k_nval, k_text = jax.random.split(key, 6)
  return _W(es=es,
            state=state,
            cfg=cfg,
            radius=float(cfg.avatar_radius),
            eye_h=float(cfg.eye_height),
            reach=float(cfg.reach),
            hold_lo=float(cfg.hold_dist[0]),
            hold_hi=float(cfg.hold_dist[1]),
            dt=float(cfg.dt),
            max_speed=float(cfg.max_speed),
            max_turn=float(cfg.max_turn),
            max_pitch=float(cfg.max_pitch),
            push_speed=float(cfg.push_speed),
            rot_speed=float(cfg.rot_speed),
            react_lo=int(cfg.expert_react_steps[0]),
            react_hi=int(cfg.expert_react_steps[1]),
            idle_prob=float(cfg.expert_idle_prob),
            noise_prob=float(cfg.expert_noise_prob),
            noise_lo=int(cfg.expert_noise_steps[0]),
            noise_hi=int(cfg.expert_noise_steps[1]),
            look_steps=int(cfg.expert_look_steps),
            scan_steps=int(cfg.expert_scan_steps),
            settle_steps=int(cfg.expert_settle_steps),
            walk_ahead=float(cfg.expert_walk_ahead),
            press_on_frame=bool(cfg.expert_press_on_frame),
            aim_per_frame=bool(cfg.expert_aim_per_frame),
            k_wait=k_wait,
            k_idle=k_idle,
            k_noise=k_noise,
            k_nlen=k_nlen,
            k_nval=k_nval,
            k_text=k_text,
            k_clar=jax.random.fold_in(k_text, 1),
            house=state.house,
            objs=state.objects,
            sv=state.solver,
            g=state.game)


def _new_instruction(w: _W) -> _W:
  """A new instruction resets the per-instruction memory and draws the reaction delay."""
  es, g = w.es, w.g
  new = (g.prompt >= 0) & (g.n_instr != es.instr)
  zero = jnp.zeros((), jnp.int32)
  es = es.replace(instr=jnp.where(new, g.n_instr, es.instr),
                  wait=jnp.where(new, jax.random.randint(w.k_wait, (), w.react_lo, w.react_hi + 1),
                                 es.wait),
                  released=jnp.where(new, False, es.released),
                  settle=jnp.where(new, zero, es.settle),
                  looked=jnp.where(new, zero, es.looked),
                  spoken=jnp.where(new, False, es.spoken),
                  retries=jnp.where(new, zero, es.retries),
                  stuck=jnp.where(new, zero, es.stuck),
                  t_act=jnp.where(new, zero, es.t_act))
  return _W(w, es=es)


def _what_now(w: _W) -> _W:
  """The decoded task and the phase: fetching the object, carrying it, or finished; a release
  that settled without success is retried."""
  es, objs, g = w.es, w.objs, w.g
  task = K.decode(w.state)
  pos = w.sv.pos
  eye = jnp.concatenate([pos, jnp.array([w.eye_h])])
  held = w.sv.held
  n_obj = objs.pos.shape[0]
  mode = task.mode
  obj = jnp.clip(task.obj, 0, n_obj - 1)
  wants_obj = task.obj >= 0
  holding_it = wants_obj & (held == task.obj)
  # After a release wait for the judge; if the object settled and no success came, retry.
  retry = es.released & objs.resting[obj] & (es.settle > w.settle_steps) & ~g.success
  es = es.replace(released=es.released & ~retry)
  # A release waits for the judge before another fetch, except in clear, where the next object to
  # fetch is another one (the released one is off the furniture, or object_on names it again).
  fetching = wants_obj & ~holding_it & (~es.released | (mode == K.CLEAR)) & ~g.success
  carrying = holding_it & ~g.success
  finished = (g.success | es.spoken | (mode == K.IDLE) | ((mode == K.CLEAR) & ~wants_obj &
                                                          (held < 0)))
  holds_up = (mode == K.LIFT) | (mode == K.SHOW)
  # Referent geometry.
  ref_look = T.look_point(w.state, task.ref_kind, task.ref_idx, w.eye_h)
  ref_furn = T.referent_furniture(w.state, task.ref_kind, task.ref_idx)
  return _W(w,
            es=es,
            task=task,
            pos=pos,
            eye=eye,
            held=held,
            n_obj=n_obj,
            mode=mode,
            obj=obj,
            holding_it=holding_it,
            fetching=fetching,
            carrying=carrying,
            finished=finished,
            holds_up=holds_up,
            ref_look=ref_look,
            ref_furn=ref_furn)


def _fetch_target(w: _W) -> _W:
  """Fetch: stand in front of the object's furniture (shifted sideways after failed grabs) and
  aim at one of its primitives (cycling through them while the ray keeps hitting something else)."""
  house, objs, obj, es, radius, eye_h = w.house, w.objs, w.obj, w.es, w.radius, w.eye_h
  o_pos = objs.pos[obj]
  o_furn = geo.furniture_under(house, o_pos)
  o_stand, o_front = T.stand_and_front(house, o_pos, o_furn, radius, 0.3, 0.9)
  # Inside a container: from the side where the view ray clears the rim.
  o_surf = R.support_surface(house, objs)[obj]
  in_cont = (o_surf >= 0) & house.surf_container[jnp.maximum(o_surf, 0)] & (o_furn >= 0)
  rim_stand, rim_front = T.rim_view(house, o_pos, jnp.maximum(o_furn, 0), radius, eye_h, w.reach,
                                    0.3)
  o_stand = jnp.where(in_cont, rim_stand, o_stand)
  o_front = jnp.where(in_cont, rim_front, o_front)
  # Under a shelf board: stand back until the view ray passes below the board's front edge.
  o_top = o_pos[2] + physics.object_world_half(objs)[obj, 2]
  back = T.clear_view_distance(house, o_pos, o_top, o_front, eye_h, w.reach)
  back = back - jnp.dot(o_stand - o_pos[:2], o_front)
  o_stand = o_stand + o_front * jnp.where(o_furn >= 0, jnp.maximum(back, 0.0), 0.0)
  side = jnp.where(es.retries % 2 == 1, 1.0, -1.0) * 0.3 * jnp.minimum((es.retries + 1) // 2, 2)
  o_stand = G.clamp_to_room(house, G.room_of(house, o_pos),
                            o_stand + side * jnp.array([-o_front[1], o_front[0]]), radius + 0.05)
  prims = physics.object_prims(objs)
  n_prim = jnp.maximum(jnp.sum(prims['mask'][obj]), 1)
  k_prim = (es.t_act // 12) % n_prim
  o_aim = jnp.where(prims['mask'][obj, k_prim], prims['centre'][obj, k_prim], o_pos)
  return _W(w, o_stand=o_stand, o_front=o_front, o_aim=o_aim)


def _carry_target(w: _W) -> _W:
  """Carry: the drop point (3-D), where to stand for it, and the turn the object needs there."""
  objs, held = w.objs, w.held
  half_z = physics.object_world_half(objs)[w.obj, 2]
  held_s = jnp.maximum(held, 0)
  turn_now = T.nearest_turn(T.heading(objs.quat[held_s]))
  drop, drop_stand, drop_front, place_turn, place_clear = _drop_point(w.state, w.task, w.ref_look,
                                                                      w.ref_furn, half_z, w.radius,
                                                                      w.eye_h, turn_now)
  return _W(w,
            held_s=held_s,
            turn_now=turn_now,
            drop=drop,
            drop_stand=drop_stand,
            drop_front=drop_front,
            place_turn=place_turn,
            place_clear=place_clear)


def _goal(w: _W) -> _W:
  """Where to stand (goal), which way the furniture there faces (front) and what to aim at, for
  the phase: fetching, carrying, or going to / looking at the referent."""
  house, task, state, radius = w.house, w.task, w.state, w.radius
  # Go / look at a referent: stand in front of it; rooms: their centre; show: before the setter.
  ref_stand, ref_front = T.stand_and_front(house, w.ref_look, w.ref_furn, radius, 0.2, 1.0)
  n_room = house.room_rect.shape[0]
  look_stand = jnp.where(task.ref_kind == T.ROOM,
                         G.room_centres(house)[jnp.clip(task.ref_idx, 0, n_room - 1)], ref_stand)
  look_stand = jnp.where(task.ref_kind == T.NONE, w.pos, look_stand)
  show_stand = _show_stand(state, radius)
  look_stand = jnp.where(task.ref_kind == T.SETTER, show_stand, look_stand)

  fetching, carrying = w.fetching, w.carrying
  goal = jnp.where(fetching, w.o_stand, jnp.where(carrying, w.drop_stand, look_stand))
  goal = jnp.where(carrying & (w.mode == K.LIFT), w.pos, goal)
  front = jnp.where(fetching, w.o_front, jnp.where(carrying, w.drop_front, ref_front))
  # Never stand inside the setter (its body blocks the view ray): step sideways along the front
  # (except to show or bring it something, once fetched).
  goal = _avoid_setter(state, goal, front, (task.ref_kind == T.SETTER) & ~fetching, radius)
  aim = jnp.where(fetching, w.o_aim, jnp.where(carrying, w.drop, w.ref_look))
  return _W(w, goal=goal, front=front, aim=aim)


def _navigate(w: _W) -> _W:
  """The next waypoint (through doors; round furniture via an approach point or the room centre)
  and the move values towards it."""
  house, pos, goal, radius, sv = w.house, w.pos, w.goal, w.radius, w.sv
  wp, same_room = G.route_waypoint(house, w.es.next_door, pos, goal)
  fc, fh, fm = house.furn_center, house.furn_half, house.furn_mask
  inflate = radius + 0.03
  room_now = G.room_of(house, pos)
  blocked = G.segment_hits_boxes(pos, wp, fc, fh, fm, inflate)
  # Approach point 0.7 m out from the goal: along `front`, else turned by 45 or 90 degrees, the
  # first whose last leg to the goal is clear (from one whose last leg clips a neighbour's
  # corner the solver would stand at the approach point forever); the plain one if none is.
  approach, appr_ok = _approach(house, room_now, pos, goal, w.front, radius, inflate)
  appr_ok = same_room & appr_ok
  centre = G.room_centres(house)[room_now]
  at_centre = jnp.linalg.norm(centre - pos) < 0.4
  # The detour via the centre needs a clear line with margin, else near a corner the solver would
  # flip between heading for the centre and for the goal as either line is judged free in turn.
  centre_ok = ~at_centre & ~G.segment_hits_boxes(centre, goal, fc, fh, fm, inflate + 0.05)
  wp = jnp.where(blocked, jnp.where(appr_ok, approach, jnp.where(centre_ok, centre, wp)), wp)
  dist_goal = jnp.linalg.norm(goal - pos)
  arrived = dist_goal < 0.2
  mx, my = C.move_values(pos, sv.yaw, sv.vel, wp, w.max_speed, w.dt)
  # Walking ahead (expert_walk_ahead > 0): far from the goal, forward only, at the speed the
  # controller asks for scaled by how well the view faces the way (cos^2, none when past 90 deg).
  head = wp - pos
  head_yaw = jnp.where(jnp.linalg.norm(head) > 0.05, jnp.arctan2(head[1], head[0]), sv.yaw)
  walks_ahead = jnp.asarray(False)
  if w.walk_ahead > 0:  # a static setting: the default expert traces none of this
    walks_ahead = dist_goal > w.walk_ahead
    facing = jnp.square(jnp.maximum(jnp.cos(C.wrap_angle(head_yaw - sv.yaw)), 0.0))
    my = jnp.where(walks_ahead, jnp.minimum(jnp.hypot(mx, my), 1.0) * facing, my)
    mx = jnp.where(walks_ahead, 0.0, mx)
  return _W(w,
            wp=wp,
            same_room=same_room,
            dist_goal=dist_goal,
            arrived=arrived,
            head_yaw=head_yaw,
            walks_ahead=walks_ahead,
            mx=mx,
            my=my)


def _look(w: _W) -> _W:
  """The wanted view (the aim when close, else the way ahead; held up for lift / show; turning
  round to scan a room) and the look values towards it."""
  sv, mode, max_turn, dt = w.sv, w.mode, w.max_turn, w.dt
  want_yaw, want_pitch = C.aim_angles(w.eye, w.aim)
  close = w.same_room & (w.dist_goal < 2.5) & ~w.walks_ahead
  want_yaw = jnp.where(close, want_yaw, w.head_yaw)
  want_pitch = jnp.where(close, want_pitch, -0.15)
  # Holding up (lift/show): raise the object in front, towards the setter for show.
  hold_up = w.carrying & w.holds_up
  setter3 = jnp.concatenate([w.state.setter.pos, jnp.array([w.eye_h])])
  s_yaw, _ = C.aim_angles(w.eye, setter3)
  want_pitch = jnp.where(hold_up, 0.3, want_pitch)
  want_yaw = jnp.where(hold_up & (mode == K.SHOW) & (w.dist_goal < 0.6), s_yaw, want_yaw)
  want_yaw = jnp.where(hold_up & (mode == K.LIFT), sv.yaw, want_yaw)
  # Scanning a room: turn on the spot once there.
  scanning = w.task.scan & w.arrived & ~w.finished
  # Aiming per frame (`expert_aim_per_frame`): close to the goal, spread the turn to the aim over
  # the steps left before the next frame (the same look value on each of them while the target
  # keeps still), so it arrives on a frame; else close the error as fast as the turn allows.
  turn_dt = dt
  if w.aim_per_frame:  # a static setting: the default expert traces none of this
    left = specs.MACRO - w.state.t % specs.MACRO
    turn_dt = jnp.where(close & ~hold_up, dt * left, dt)
  lx, ly = C.look_values(sv.yaw, sv.pitch, want_yaw, want_pitch, max_turn, w.max_pitch, turn_dt)
  lx = jnp.where(scanning, 0.6 * C.LOOK_X_SIGN, lx)
  ly = jnp.where(scanning, C.LOOK_Y_SIGN * jnp.clip((-0.25 - sv.pitch) / (max_turn * dt), -1, 1),
                 ly)
  return _W(w, want_yaw=want_yaw, want_pitch=want_pitch, close=close, lx=lx, ly=ly)


def _hands(w: _W) -> _W:
  """Grabbing (a rising edge with the view ray on the object), carrying upright and turned for
  the drop spot, releasing over it, putting down a wrong object, and the push/pull distance."""
  sv, objs, house, task, held, cfg = w.sv, w.objs, w.house, w.task, w.held, w.cfg
  e_yaw = jnp.abs(C.wrap_angle(w.want_yaw - sv.yaw))
  e_pitch = jnp.abs(jnp.clip(w.want_pitch, -w.max_pitch, w.max_pitch) - sv.pitch)
  origin, direction = physics.view_ray(sv, cfg)
  t_hit, kind, idx = physics.cast_ray(house, objs, origin, direction, w.state.setter, cfg)
  on_target = (kind == 2) & (idx == task.obj) & (t_hit <= w.reach - 0.05)
  can_grab = w.fetching & on_target & (held < 0)
  press = can_grab & ~sv.grab_prev
  wait_frame = jnp.zeros((), bool)
  if w.press_on_frame:  # a static setting: hold still on target until a macro step begins
    wait_frame = press & (w.state.t % specs.MACRO != 0)
    press = press & ~wait_frame
  wrong = (held >= 0) & ~w.holding_it  # holding something else: drop it
  # At the stand point, aimed, but something else is in the way: try another stand point.
  blocked_view = w.fetching & w.arrived & (e_yaw < 0.1) & (e_pitch < 0.1) & ~on_target
  give_up = blocked_view & (w.es.stuck >= 36)
  held_pos = objs.pos[jnp.maximum(held, 0)]
  drop = w.drop
  err_xy = jnp.linalg.norm(held_pos[:2] - drop[:2])
  near_drop = jnp.linalg.norm(w.goal - w.pos) < 0.35  # goal = drop stand (moved off the setter)
  held_top = held_pos[2] + physics.object_world_half(objs)[jnp.maximum(held, 0), 2]
  under_ok = ((task.rel != T.UNDER) |
              (held_top < R.under_height(house, jnp.maximum(w.ref_furn, 0)) - 0.05))
  # Hold the object upright and axis-aligned (turned as the drop spot needs for on / in): it keeps
  # its pose in the view frame otherwise, so it tilts whenever the solver looks up or down.
  placing = (task.rel == T.ON) | (task.rel == T.IN)
  turn = jnp.where(placing, w.place_turn, w.turn_now)
  held_s = w.held_s
  want_q = C.upright_quat(T.snap_heading(T.heading(objs.quat[held_s]), turn))
  upright = 2.0 * jnp.arccos(jnp.clip(jnp.abs(jnp.dot(objs.quat[held_s], want_q)), 0.0, 1.0)) < 0.05
  at_drop = (w.carrying & ~w.holds_up & near_drop & (err_xy < _drop_tol(task, w.place_clear)) &
             under_ok & (jnp.abs(held_pos[2] - drop[2]) < 0.1) & (e_yaw < 0.1) & (e_pitch < 0.1) &
             upright)
  grab = jnp.where(w.holding_it & ~at_drop, 1, jnp.where(press, 1, 0))
  grab = jnp.where(wrong, 0, grab)
  want_hd = jnp.clip(jnp.linalg.norm(drop - w.eye), w.hold_lo, w.hold_hi)
  want_hd = jnp.where(w.holds_up, jnp.clip(1.0, w.hold_lo, w.hold_hi), want_hd)
  push = jnp.where(w.holding_it, jnp.clip((want_hd - sv.hold_dist) / (w.push_speed * w.dt), -1, 1),
                   0.0)
  return _W(w,
            e_yaw=e_yaw,
            e_pitch=e_pitch,
            press=press,
            wait_frame=wait_frame,
            wrong=wrong,
            blocked_view=blocked_view,
            give_up=give_up,
            want_q=want_q,
            at_drop=at_drop,
            grab=grab,
            push=push)


def _speak(w: _W) -> _W:
  """Answer a question once its referent has been in view long enough (on a high-level step);
  ask "which ...?" while the setter's instruction is ambiguous."""
  es, g, task, state = w.es, w.g, w.task, w.state
  is_q = w.mode == K.ANSWER
  sees = (((w.e_yaw < 0.12) & (w.e_pitch < 0.12)) & w.close) | (task.ref_kind == T.NONE)
  sees = jnp.where(task.scan, w.arrived, sees)
  need = jnp.where(task.scan, w.scan_steps, w.look_steps)
  looked = es.looked + (is_q & sees & ~es.spoken & (es.wait <= 0)).astype(jnp.int32)
  say = is_q & ~es.spoken & (looked >= need) & (state.t % specs.MACRO == 0) & (es.wait <= 0)
  text = jnp.where(say, _answer_tokens(g, w.k_text), jnp.zeros((specs.SOLVER_TEXT_LEN,), jnp.int32))
  # Ambiguous instruction: ask "which ...?" (after the reaction delay, on high-level steps) and
  # wait, idle, until the setter's reply clears the flag. Games without the key (the kinematic
  # test mock house's, tests/mock_house.py) never clarify.
  extra = g.extra if isinstance(g.extra, dict) else {}
  unclear = (g.prompt >= 0) & jnp.asarray(extra.get('ambiguous', False), bool)
  ask = unclear & (es.wait <= 0) & (state.t % specs.MACRO == 0)
  category = w.objs.category[jnp.clip(g.args[0], 0, w.n_obj - 1)]
  text = jnp.where(ask, _clarify_tokens(category, w.k_clar), text)
  return _W(w, looked=looked, say=say, unclear=unclear, ask=ask, text=text)


def _idle_and_noise(w: _W) -> _W:
  """No-op steps (reaction delay, finished, waiting for a clarification, random pauses) and
  injected mistakes (short random move/look bursts)."""
  es = w.es
  reacting = es.wait > 0
  idle = (w.finished | reacting | w.unclear | (jax.random.uniform(w.k_idle) < w.idle_prob)) & ~w.say
  idle = idle & ~w.wrong  # always put down a wrong object
  # Lift/show: keep holding it up through the dwell (a no-op keeps the button as it is).
  start_noise = (es.noise_left <= 0) & ~idle & (jax.random.uniform(w.k_noise) < w.noise_prob)
  n_len = jax.random.randint(w.k_nlen, (), w.noise_lo, w.noise_hi + 1)
  n_val = jax.random.uniform(w.k_nval, (4,), minval=-1.0, maxval=1.0)
  noise_left = jnp.where(start_noise, n_len, jnp.maximum(es.noise_left - 1, 0))
  noise_val = jnp.where(start_noise, n_val, es.noise_val)
  noisy = (noise_left > 0) & ~idle
  mx = jnp.where(noisy, noise_val[0], w.mx)
  my = jnp.where(noisy, noise_val[1], w.my)
  lx = jnp.where(noisy, noise_val[2], w.lx)
  ly = jnp.where(noisy, noise_val[3], w.ly)
  grab = jnp.where(noisy, jnp.where(w.holding_it, 1, 0), w.grab)
  return _W(w,
            idle=idle,
            noise_left=noise_left,
            noise_val=noise_val,
            noisy=noisy,
            mx=mx,
            my=my,
            lx=lx,
            ly=ly,
            grab=grab)


def _emit(w: _W) -> tuple[dict, ExpertState]:
  """The contract action (still on the step it presses grab, nothing but the grab button on a
  no-op step, the rotate that keeps the held object upright) and the updated memory."""
  sv, idle, noisy, es = w.sv, w.idle, w.noisy, w.es
  # Physics moves the avatar before it casts the grab ray: keep still on the step we press (and
  # while waiting on target for a macro step to begin, `expert_press_on_frame`).
  still = (w.press | w.wait_frame) & ~noisy
  mx, my, lx, ly = (jnp.where(still, 0.0, v) for v in (w.mx, w.my, w.lx, w.ly))
  # A no-op step ignores every movement field and keeps the grab button as it was.
  move_noop = idle
  mx, my, lx, ly, push = (jnp.where(idle, 0.0, v) for v in (mx, my, lx, ly, w.push))
  grab = jnp.where(idle, sv.grab_prev.astype(jnp.int32), w.grab)

  yaw_n, pitch_n = C.next_view(sv.yaw, sv.pitch, lx, ly, w.max_turn, w.max_pitch, w.dt)
  rot = C.rotate_values(sv.hold_quat, yaw_n, pitch_n, w.want_q, w.rot_speed, w.dt)
  rot = jnp.where(w.holding_it & ~idle, rot, 0.0)
  action = C.encode(jnp.stack([mx, my]), jnp.stack([lx, ly]), push, grab, move_noop, w.text,
                    ~(w.say | w.ask), rot)
  released_now = w.at_drop & ~idle & ~noisy
  es = es.replace(wait=jnp.maximum(es.wait - 1, 0),
                  released=es.released | released_now,
                  settle=jnp.where(released_now, 0, es.settle + 1),
                  looked=w.looked,
                  spoken=es.spoken | w.say,
                  retries=es.retries + (w.wrong | w.give_up).astype(jnp.int32),
                  stuck=jnp.where(w.give_up | ~w.blocked_view, 0, es.stuck + 1),
                  noise_left=w.noise_left,
                  noise_val=w.noise_val,
                  t_act=es.t_act + (~idle).astype(jnp.int32))
  return action, es


def _approach(house, room, pos, goal, front, radius, inflate):
  """(approach point f32[2], the leg pos -> it is clear) for a goal blocked from pos: the point
  0.7 m from the goal along `front` turned by 0, +-45, +-90 degrees, the first whose legs
  pos -> point and point -> goal are both clear; else the unturned one."""
  fc, fh, fm = house.furn_center, house.furn_half, house.furn_mask
  ang = jnp.array([0.0, 1.0, -1.0, 2.0, -2.0]) * (jnp.pi / 4)
  ca, sa = jnp.cos(ang), jnp.sin(ang)
  dirs = jnp.stack([ca * front[0] - sa * front[1], sa * front[0] + ca * front[1]], -1)
  pts = jax.vmap(lambda q: G.clamp_to_room(house, room, q, radius + 0.05))(goal[None] + dirs * 0.7)
  hits = jax.vmap(lambda a, b: G.segment_hits_boxes(a, b, fc, fh, fm, inflate), in_axes=(None, 0))
  first_ok = ~hits(pos, pts)
  last_ok = ~jax.vmap(lambda a: G.segment_hits_boxes(a, goal, fc, fh, fm, inflate))(pts)
  both = first_ok & last_ok
  k = jnp.where(jnp.any(both), jnp.argmax(both), 0)
  return pts[k], first_ok[k]


def _drop_tol(task: K.Task, clear: jax.Array) -> jax.Array:
  """How close (xy) the held object must be to the drop point before letting go: loose for
  "near", and for on / in a share of the clearance round the chosen spot (`setter.placement`), so
  a big toy beside another one or in a small box comes down where it fits."""
  loose = (task.rel == T.NEAR) & (task.ref_kind != T.OBJECT)
  placing = (task.rel == T.ON) | (task.rel == T.IN)
  tight = jnp.where(placing, jnp.clip(clear * 0.6, 0.012, 0.08), 0.08)
  return jnp.where(task.rel == T.NEAR_SETTER, 0.5, jnp.where(loose, 0.3, tight))


def _near_setter(state: State, dist: float) -> jax.Array:
  """A point `dist` metres from the setter, on the solver's side."""
  d = state.solver.pos - state.setter.pos
  n = jnp.linalg.norm(d)
  u = jnp.where(n > 1e-3, d / (n + 1e-6), jnp.array([1.0, 0.0]))
  return state.setter.pos + u * dist


def _avoid_setter(state: State,
                  goal: jax.Array,
                  front: jax.Array,
                  exempt: jax.Array,
                  radius: float,
                  clear: float = 0.7) -> jax.Array:
  """Move a stand point out of the setter's body: sideways along the furniture front (the nearer
  side first, then the other), else further out in front; the first such point the avatar fits at
  (off furniture: a point inside a neighbour's footprint would leave the route planner circling
  its approach point forever)."""
  d = goal - state.setter.pos
  tangent = jnp.array([-front[1], front[0]])
  along = jnp.dot(d, tangent)
  side = jnp.where(along >= 0, 1.0, -1.0)
  room = G.room_of(state.house, goal)
  cands = jnp.stack([
      goal + tangent * side * (clear - jnp.abs(along)),
      goal - tangent * side * (clear + jnp.abs(along)), goal + front * (clear + 0.05)
  ])
  cands = jax.vmap(lambda q: G.clamp_to_room(state.house, room, q, 0.3))(cands)
  ok = (T.spots_free(state.house, room, cands, radius - 0.02) &
        (jnp.linalg.norm(cands - state.setter.pos, axis=-1) >= clear - 0.05))
  shifted = cands[jnp.where(jnp.any(ok), jnp.argmax(ok), 0)]
  too_close = (jnp.linalg.norm(d) < clear) & ~exempt
  return jnp.where(too_close, shifted, goal)


def _show_stand(state: State, radius: float) -> jax.Array:
  """Where to stand to show something: 1.8 m in front of the setter, in the setter's room."""
  se = state.setter
  p = se.pos + 1.8 * jnp.stack([jnp.cos(se.yaw), jnp.sin(se.yaw)])
  return G.clamp_to_room(state.house, G.room_of(state.house, se.pos), p, radius + 0.3)


def _drop_point(state: State, task: K.Task, ref_look, ref_furn, half_z, radius, eye_h, turn_now):
  """(drop point f32[3], stand point f32[2], front f32[2], turn i32, clearance f32) to release the
  carried object.

  on / in: above the spot of the furniture's highest plain / container surface where the object
  fits best upright (`setter.placement`: its turn and clearance come back too; `turn_now` breaks
  ties); under: just above the floor below the furniture's centre, seen from far enough out that
  the view ray passes under the top; near a furniture piece: on the floor in front of it; near an
  object: beside it on the surface it rests on (so "near"/"together" hold however deep that
  surface is), or on the floor in front of its furniture when a shelf board is over it (the held
  object could not pass below the board); near the setter: in front of the setter.
  """
  house, objs = state.house, state.objects
  up = lambda xy, z: jnp.concatenate([xy, jnp.reshape(z, (1,))])
  f = jnp.maximum(ref_furn, 0)
  held_slot = jnp.clip(task.obj, 0, objs.pos.shape[0] - 1)
  foot = jnp.max(physics.object_world_half(objs)[held_slot, :2])
  surf = S.drop_surface(house, f, task.rel == T.IN)
  slots = jnp.arange(objs.pos.shape[0])
  skip = (slots == held_slot) | (slots == state.solver.held)
  xy, turn, clear = S.placement(house, objs, surf, held_slot, skip, prefer=turn_now)
  top = top_of(house, ref_furn)
  on_pt = up(xy, house.surf_z[surf] + half_z + 0.1)
  in_pt = up(xy, jnp.maximum(top, house.surf_z[surf]) + half_z + 0.1)
  # Under: just inside the footprint on a side the avatar can stand at (front first, then the
  # other sides; chairs and tables are open underneath on every side), so the view ray can pass
  # below the top.
  u_under, depth = _under_side(house, f, radius)
  under_pt = up(house.furn_center[f, :2] + u_under * jnp.maximum(depth - 0.1, 0.0), half_z + 0.03)
  front_f, u_f = T.stand_and_front(house, ref_look, ref_furn, radius, 0.05, 0.45)
  near_f_pt = up(front_f, half_z + 0.1)
  # Near an object: next to it on its own support surface.
  o2 = jnp.clip(task.ref_idx, 0, objs.pos.shape[0] - 1)
  s2 = R.support_surface(house, objs)[o2]
  s2c = jnp.maximum(s2, 0)
  f2 = jnp.where(s2 >= 0, house.surf_furn[s2c], -1)
  p2 = objs.pos[o2]
  away = T.stand_and_front(house, p2, f2, radius, 0.0, 1.0)[0] - p2[:2]
  away = away / (jnp.linalg.norm(away) + 1e-6)
  rect = house.surf_rect[s2c]
  m = 0.04 + jnp.max(physics.object_world_half(objs)[o2, :2])
  beside = p2[:2] + away * 0.3
  beside = jnp.stack([
      jnp.clip(beside[0], rect[0] + m, jnp.maximum(rect[2] - m, rect[0] + m)),
      jnp.clip(beside[1], rect[1] + m, jnp.maximum(rect[3] - m, rect[1] + m))
  ])
  on_furn2 = (s2 >= 0) & (f2 >= 0)
  s2_top = jnp.where(house.surf_container[s2c], top_of(house, f2), house.surf_z[s2c])
  near_o_pt = jnp.where(on_furn2, up(beside, s2_top + half_z + 0.1),
                        up(p2[:2] + away * 0.3, half_z + 0.1))
  # A shelf board over it: on the floor just in front of its furniture instead.
  f2s = jnp.maximum(f2, 0)
  u2 = T.front_dir(house, f2s)
  top2 = p2[2] + physics.object_world_half(objs)[o2, 2]
  shelved = on_furn2 & (T.ceiling(house, p2, top2)[0] < eye_h + 0.3)
  e2 = G.exit_distance(p2, u2, house.furn_center[f2s], house.furn_half[f2s])
  floor2 = p2[:2] + u2 * (e2 + foot + 0.04)
  near_o_pt = jnp.where(shelved, up(floor2, half_z + 0.1), near_o_pt)
  near_pt = jnp.where(task.ref_kind == T.OBJECT, near_o_pt, near_f_pt)
  setter_pt = up(_near_setter(state, 0.6), half_z + 0.3)
  pts = jnp.stack([on_pt, in_pt, near_pt, under_pt, near_pt, setter_pt])
  rel = jnp.clip(task.rel, 0, 5)
  drop = pts[rel]
  # Stand in front of the furniture the drop point is over (or beside it on the floor), close
  # enough that the object hangs within hold range in front of the eye.
  drop_furn = jnp.where(rel == T.NEAR, jnp.where(task.ref_kind == T.OBJECT, f2, -1), ref_furn)
  drop_furn = jnp.where(rel == T.NEAR_SETTER, -1, drop_furn)
  stand, front = T.stand_and_front(house, drop, drop_furn, radius, 0.25, 0.75)
  # Under: far enough out that the eye-to-drop ray passes below the furniture's lowest top at
  # its front edge (0.1 m before the drop point), near enough to hold the object there.
  ub = R.under_height(house, f) - 0.09
  hc = drop[2]
  need = (eye_h - hc) * 0.1 / jnp.maximum(ub - hc, 0.02) + 0.15
  far = jnp.sqrt(jnp.maximum(1.55**2 - (eye_h - hc)**2, 0.0))
  d_min = 0.1 + radius + 0.08
  d_under = jnp.clip(jnp.maximum(need, 0.8), d_min, jnp.maximum(far, d_min))
  under_stand = G.clamp_to_room(house, house.furn_room[f], drop[:2] + u_under * d_under,
                                radius + 0.05)
  stand = jnp.where(rel == T.UNDER, under_stand, stand)
  front = jnp.where(rel == T.UNDER, u_under, front)
  stand = jnp.where(rel == T.NEAR_SETTER, _near_setter(state, 1.2), stand)
  near_shelf = (rel == T.NEAR) & (task.ref_kind == T.OBJECT) & shelved
  shelf_stand = G.clamp_to_room(house, G.room_of(house, floor2), floor2 + u2 * 0.75, radius + 0.05)
  stand = jnp.where(near_shelf, shelf_stand, stand)
  front = jnp.where(near_shelf, u2, front)
  return drop, stand, front, turn, clear


def _under_side(house, f, radius):
  """(unit axis direction, half depth along it) of the side of furniture f to reach under from:
  the first of (front, left, right, back) whose stand spot is free of furniture and in the room."""
  u0 = T.front_dir(house, f)
  dirs = jnp.stack([u0, jnp.array([-u0[1], u0[0]]), jnp.array([u0[1], -u0[0]]), -u0])
  c, h = house.furn_center[f, :2], house.furn_half[f, :2]
  depth = jnp.abs(dirs @ h)
  spot = c[None, :] + dirs * (depth + 0.75)[:, None]
  ok = T.spots_free(house, house.furn_room[f], spot, radius)
  k = jnp.where(jnp.any(ok), jnp.argmax(ok), 0)
  return dirs[k], depth[k]


def top_of(house, f):
  """Height of the top of furniture f's bounding box (0 for -1)."""
  fs = jnp.maximum(f, 0)
  return jnp.where(f >= 0, house.furn_center[fs, 2] + house.furn_half[fs, 2], 0.0)
