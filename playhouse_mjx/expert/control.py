"""Low-level controllers of the expert: turn/pitch towards a point, walk to a way-point in the
body frame, and encode the result as contract actions (bins, ternary codes).

Conventions (types.py): yaw 0 looks along +x, positive yaw turns left; positive pitch looks up.
The signs below say how the Playhouse maps action values to motion (physics.py) and live in one
place so the controllers stay readable.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from playhouse_mjx import geometry as geo
from playhouse_mjx import physics
from playhouse_mjx import specs

# +1: a positive look-x value increases yaw (turns left); -1: it turns right (mouse-like, as
# physics.move_avatar does: yaw -= look_x * max_turn * dt).
LOOK_X_SIGN = -1.0
# +1: a positive look-y value increases pitch (looks up).
LOOK_Y_SIGN = 1.0
# +1: a positive move-x value strafes right; move-y positive walks forward.
MOVE_X_RIGHT = 1.0
MOVE_Y_FORWARD = 1.0
# +1: a positive push_pull value pushes the held object away (increases hold_dist).
PUSH_SIGN = 1.0


def wrap_angle(a: jax.Array) -> jax.Array:
  """Angle into (-pi, pi]."""
  return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def aim_angles(eye: jax.Array, target: jax.Array) -> tuple[jax.Array, jax.Array]:
  """(yaw, pitch) of the ray from eye (3-D) to target (3-D)."""
  d = target - eye
  yaw = jnp.arctan2(d[1], d[0])
  pitch = jnp.arctan2(d[2], jnp.sqrt(d[0]**2 + d[1]**2) + 1e-6)
  return yaw, pitch


def look_values(yaw: jax.Array, pitch: jax.Array, want_yaw: jax.Array, want_pitch: jax.Array,
                max_turn: float, max_pitch: float, dt: float) -> tuple[jax.Array, jax.Array]:
  """Look values in [-1, 1] that close the yaw/pitch error in one step when they can."""
  per_step = max_turn * dt
  e_yaw = wrap_angle(want_yaw - yaw)
  e_pitch = jnp.clip(want_pitch, -max_pitch, max_pitch) - pitch
  lx = jnp.clip(e_yaw / per_step, -1.0, 1.0) * LOOK_X_SIGN
  ly = jnp.clip(e_pitch / per_step, -1.0, 1.0) * LOOK_Y_SIGN
  return lx, ly


def move_values(pos: jax.Array,
                yaw: jax.Array,
                vel: jax.Array,
                goal: jax.Array,
                max_speed: float,
                dt: float,
                gain: float = 2.0) -> tuple[jax.Array, jax.Array]:
  """Body-frame move values in [-1, 1] towards goal (2-D), slowing down as it nears.

  Wanted velocity = gain * error, capped at max_speed; the value asks for that velocity (a
  first-order controller that also works when move sets a force/acceleration, since the
  current velocity is subtracted).
  """
  del dt
  err = goal[:2] - pos[:2]
  want = err * gain
  n = jnp.linalg.norm(want)
  want = want * jnp.minimum(1.0, max_speed / (n + 1e-6))
  fwd = jnp.array([jnp.cos(yaw), jnp.sin(yaw)])
  left = jnp.array([-jnp.sin(yaw), jnp.cos(yaw)])
  v_f = jnp.dot(want, fwd) / max_speed
  v_l = jnp.dot(want, left) / max_speed
  return jnp.clip(-v_l, -1, 1) * MOVE_X_RIGHT, jnp.clip(v_f, -1, 1) * MOVE_Y_FORWARD


def next_view(yaw: jax.Array, pitch: jax.Array, lx: jax.Array, ly: jax.Array, max_turn: float,
              max_pitch: float, dt: float) -> tuple[jax.Array, jax.Array]:
  """(yaw, pitch) after one step of the look values (lx, ly), binned as the physics applies them."""
  qx = specs.bin_to_unit(specs.unit_to_bin(lx, specs.LOOK_BINS), specs.LOOK_BINS)
  qy = specs.bin_to_unit(specs.unit_to_bin(ly, specs.LOOK_BINS), specs.LOOK_BINS)
  new_yaw = wrap_angle(yaw + LOOK_X_SIGN * qx * max_turn * dt)
  new_pitch = jnp.clip(pitch + LOOK_Y_SIGN * qy * max_turn * dt, -max_pitch, max_pitch)
  return new_yaw, new_pitch


def upright_quat(heading: jax.Array) -> jax.Array:
  """World orientation (w, x, y, z) of an object standing upright with its x axis at `heading`."""
  return jnp.stack([jnp.cos(heading / 2), 0.0 * heading, 0.0 * heading, jnp.sin(heading / 2)])


def rotate_values(hold_quat: jax.Array, yaw: jax.Array, pitch: jax.Array, target: jax.Array,
                  rot_speed: float, dt: float) -> jax.Array:
  """Rotate values in [-1, 1]^3 that turn the held object towards the world orientation `target`.

  The held object's world orientation is view(yaw, pitch) * hold_quat, and a rotate action r sets
  hold_quat <- exp(r * rot_speed * dt) * hold_quat (physics.step), so the wanted rotation vector is
  log(conj(view) * target * conj(hold_quat)). (yaw, pitch) = the view after this step's look.
  Without it the object keeps its pose in the view frame and tilts as the solver looks up/down.
  """
  view = physics.view_quat(yaw, pitch)
  want = geo.quat_mul(geo.quat_conj(view), target)
  e = geo.quat_mul(want, geo.quat_conj(hold_quat))
  e = jnp.where(e[0] < 0, -e, e)
  s = jnp.linalg.norm(e[1:])
  rotvec = e[1:] / jnp.maximum(s, 1e-9) * 2.0 * jnp.arctan2(s, e[0])
  return jnp.clip(rotvec / (rot_speed * dt), -1.0, 1.0)


def encode(move_xy: jax.Array,
           look_xy: jax.Array,
           push: jax.Array,
           grab: jax.Array,
           move_noop: jax.Array,
           text: jax.Array,
           text_noop: jax.Array,
           rotate: jax.Array | None = None) -> dict[str, jax.Array]:
  """Unit values -> one contract action (all int32, every field at its spec shape)."""
  rot = jnp.zeros((3,), jnp.float32) if rotate is None else jnp.asarray(rotate, jnp.float32)
  return {
      'move': specs.unit_to_bin(jnp.asarray(move_xy, jnp.float32), specs.MOVE_BINS),
      'look': specs.unit_to_bin(jnp.asarray(look_xy, jnp.float32), specs.LOOK_BINS),
      'rotate': specs.unit_to_ternary(rot),
      'push_pull': specs.unit_to_ternary(jnp.asarray(push, jnp.float32) * PUSH_SIGN),
      'grab': jnp.asarray(grab, jnp.int32),
      'move_noop': jnp.asarray(move_noop, jnp.int32),
      'text': jnp.asarray(text, jnp.int32),
      'text_noop': jnp.asarray(text_noop, jnp.int32),
  }
