"""The browser's control state -> one contract action (numpy, host side, pure).

The page sends continuous values in [-1, 1] (keys give -1/0/1, the mouse gives fractions):
  move [strafe right, forward]   W/S forward/back, A/D strafe (physics: move[0] > 0 = right)
  look [turn right, look up]     arrow keys, or mouse drag / pointer lock on the view
  rotate [x, y, z]               held object: I/K roll, U/O pitch, J/L yaw
  push_pull                      held object: R pushes away, F pulls in (or the mouse wheel)
  grab                           Space toggles the grab button (held = carry, released = drop)
Values are quantised to the contract's bins (`specs.unit_to_bin` / `unit_to_ternary`); anything
malformed counts as "still", so a bad message can never break the session.
"""
from __future__ import annotations

import math

import numpy as np

from playhouse_mjx import specs

KEYMAP_HELP = ('W/S forward/back · A/D strafe · arrows or mouse drag: look · Space: grab/release · '
               'I/K U/O J/L: rotate held object · R/F: push/pull · Enter: type')


def _unit(x, n: int) -> list[float]:
  """n floats in [-1, 1] from anything (missing/NaN/garbage -> 0)."""
  vals = x if isinstance(x, (list, tuple)) else [x]
  out = []
  for i in range(n):
    try:
      v = float(vals[i])
    except (TypeError, ValueError, IndexError):
      v = 0.0
    out.append(0.0 if not math.isfinite(v) else min(1.0, max(-1.0, v)))
  return out


def _bin(v: float, n: int) -> int:
  return int(np.clip(np.round((v + 1.0) * ((n - 1) / 2.0)), 0, n - 1))


def _ternary(v: float) -> int:
  return int(np.clip(np.round(v * 13.0), -13, 13)) + 13


def noop() -> dict:
  return {k: np.asarray(v) for k, v in specs.noop_action().items()}


def action_from_controls(ctrl: dict | None, text_ids: np.ndarray | None = None) -> dict:
  """Control dict from the page (+ optional utterance ids int32[25]) -> contract action (numpy)."""
  ctrl = ctrl if isinstance(ctrl, dict) else {}
  a = noop()
  move = _unit(ctrl.get('move'), 2)
  look = _unit(ctrl.get('look'), 2)
  rot = _unit(ctrl.get('rotate'), 3)
  pp = _unit(ctrl.get('push_pull'), 1)[0]
  grab = 1 if ctrl.get('grab') in (True, 1, '1', 'true') else 0
  a['move'] = np.array([_bin(v, specs.MOVE_BINS) for v in move], np.int32)
  a['look'] = np.array([_bin(v, specs.LOOK_BINS) for v in look], np.int32)
  a['rotate'] = np.array([_ternary(v) for v in rot], np.int32)
  a['push_pull'] = np.asarray(_ternary(pp), np.int32)
  a['grab'] = np.asarray(grab, np.int32)
  # Always "moving": move_noop = 1 would also freeze the grab button (physics keeps it held).
  a['move_noop'] = np.asarray(0, np.int32)
  if text_ids is not None and np.any(text_ids != 0):
    a['text'] = np.asarray(text_ids, np.int32).reshape(specs.SOLVER_TEXT_LEN)
    a['text_noop'] = np.asarray(0, np.int32)
  return a
