"""Running the per-device train step data-parallel: `jax.shard_map` over a Mesh, or `jax.pmap`.

Both take the step from `make_train_step(config, axis_name)` with the same axis name. The
global batch's rows are split in order over the devices (device i gets rows i*B/n ...), which is
what the CR modular shift (`train_step.shift_batch`) assumes.
"""
from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P


def make_mesh(devices=None, axis_name: str = 'data') -> Mesh:
  """1-D mesh over `devices` (default: all local devices)."""
  devices = jax.local_devices() if devices is None else devices
  return Mesh(np.asarray(devices), (axis_name,))


def state_specs(state, axis_name: str = 'data'):
  """PartitionSpecs of a TrainState: everything replicated except the carried memory state."""
  specs = jax.tree.map(lambda _: P(), state)
  if state.carry is not None:
    specs = specs.replace(carry=jax.tree.map(lambda _: P(axis_name), state.carry))
  return specs


def shard_map_step(step, mesh: Mesh, state=None, axis_name: str = 'data', donate: bool = False):
  """jit(shard_map(step)): `(state, global_batch) -> (state, metrics)` with replicated params.

  `state` (an example TrainState) is only used for its structure: pass it when
  train.carry_state is on so the carried memory state is sharded over rows; without it the
  whole state is replicated."""
  sspec = P() if state is None or state.carry is None else state_specs(state, axis_name)
  f = jax.shard_map(step, mesh=mesh, in_specs=(sspec, P(axis_name)), out_specs=(sspec, P()),
                    check_vma=False)  # grads are pmean-ed explicitly
  return jax.jit(f, donate_argnums=(0,) if donate else ())


def place(state, batch, mesh: Mesh, axis_name: str = 'data'):
  """device_put a state (replicated; carry sharded) and a global batch (sharded on rows)."""
  sspec = state_specs(state, axis_name)
  state = jax.tree.map(lambda x, s: jax.device_put(x, NamedSharding(mesh, s)), state, sspec)
  batch = jax.device_put(batch, NamedSharding(mesh, P(axis_name)))
  return state, batch


def pmap_step(step, axis_name: str = 'data', donate: bool = False):
  """jax.pmap(step): takes a replicated state (`replicate`) and a `split_batch` batch."""
  return jax.pmap(step, axis_name=axis_name, donate_argnums=(0,) if donate else ())


def split_batch(batch, n: int):
  """Global batch [B, ...] -> [n, B/n, ...] (device i gets rows i*B/n ...)."""
  def f(x):
    if x.shape[0] % n:
      raise ValueError(f'global batch size {x.shape[0]} is not divisible by {n} devices')
    return x.reshape((n, x.shape[0] // n) + x.shape[1:])
  return jax.tree.map(f, batch)


def replicate(state, n: int):
  """Host state -> pmap layout: leading device axis, carry split over devices."""
  rep = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)),
                     state.replace(carry=None))
  if state.carry is not None:
    rep = rep.replace(carry=split_batch(state.carry, n))
  return rep


def unreplicate(state):
  """pmap layout -> host state (device 0's copy; carry merged back)."""
  out = jax.tree.map(lambda x: x[0], state.replace(carry=None))
  if state.carry is not None:
    out = out.replace(carry=jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), state.carry))
  return out
