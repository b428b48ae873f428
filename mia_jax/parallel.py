"""Running the per-device train step data-parallel: `jax.shard_map` over a Mesh, or `jax.pmap`.

Both take the step from `make_train_step(config, axis_name)` with the same axis name. The
global batch's rows are split in order over the devices (device i gets rows i*B/n ...), which is
what the CR modular shift (`train_step.shift_batch`) assumes.

Several processes (one per host, joined by `experiments.common.initialize`: it must run before
`import mia_jax`, whose env imports make device arrays) share one mesh over every device of
every process; each process then feeds only its own rows (`put_batch`): process p holds rows
p*B/P ... of the global batch, since `jax.devices()` lists the devices process by process.
"""
from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from playhouse_mjx.multihost import barrier  # noqa: F401  (the world and the agent share it)


def is_main() -> bool:
  """Whether this is process 0, the one that writes logs, configs and reports."""
  return jax.process_index() == 0


def make_mesh(devices=None, axis_name: str = 'data') -> Mesh:
  """1-D mesh over `devices` (default: every device of every process)."""
  devices = jax.devices() if devices is None else devices
  return Mesh(np.asarray(devices), (axis_name,))


class synced_first_call:  # noqa: N801  (used like a function wrapper)
  """`fn` (a jitted function) whose first call compiles ahead, then waits for every process.

  One process: `fn` itself. Several: the first call lowers and compiles for its arguments,
  meets the other processes at a barrier, then runs (and every later call runs) the compiled
  executable, so no process reaches the step's collectives while another still compiles.
  """

  def __init__(self, fn, name: str):
    self.fn, self.name, self.compiled = fn, name, None

  def __call__(self, *args):
    if jax.process_count() == 1:
      return self.fn(*args)
    if self.compiled is None:
      self.compiled = self.fn.lower(*args).compile()
      barrier(f'compiled_{self.name}')
    return self.compiled(*args)


def put_state(state, mesh: Mesh, axis_name: str = 'data'):
  """A host TrainState (the same on every process) -> the mesh layout of `state_specs`.

  Several processes: built from each process's own copy (`make_array_from_callback`), since
  `device_put` to a multi-process sharding first all-gathers every leaf to check it is equal.
  """
  sspec = state_specs(state, axis_name)
  if jax.process_count() == 1:
    return jax.tree.map(lambda x, s: jax.device_put(x, NamedSharding(mesh, s)), state, sspec)

  def put(x, s):
    host = np.asarray(x)
    return jax.make_array_from_callback(host.shape, NamedSharding(mesh, s), lambda i: host[i])

  return jax.tree.map(put, state, sspec)


def put_batch(batch, mesh: Mesh, axis_name: str = 'data'):
  """This process's rows of the global batch -> global arrays sharded on rows over `mesh`.

  One process: the batch is the whole global batch (`device_put`). Several: each process passes
  its own B/P rows (`jax.make_array_from_process_local_data`), the rows of its devices.
  """
  sharding = NamedSharding(mesh, P(axis_name))
  if jax.process_count() == 1:
    return jax.device_put(batch, sharding)
  return jax.tree.map(lambda x: jax.make_array_from_process_local_data(sharding, np.asarray(x)),
                      batch)


def local_rows(batch, process_index: int | None = None, process_count: int | None = None):
  """Rows of a global batch that one process feeds: [p*B/P, (p+1)*B/P)."""
  p = jax.process_index() if process_index is None else process_index
  n = jax.process_count() if process_count is None else process_count

  def f(x):
    if x.shape[0] % n:
      raise ValueError(f'global batch size {x.shape[0]} is not divisible by {n} processes')
    b = x.shape[0] // n
    return x[p * b:(p + 1) * b]

  return jax.tree.map(f, batch)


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
  f = jax.shard_map(step,
                    mesh=mesh,
                    in_specs=(sspec, P(axis_name)),
                    out_specs=(sspec, P()),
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
