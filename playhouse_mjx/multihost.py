"""Several processes (one per host) meeting at a named barrier: below both the world and the agent,
so the world's batched evaluation and the agent's trainer share it without the world importing the
agent."""
from __future__ import annotations

import jax


def barrier(name: str, timeout_s: float = 24 * 3600):
  """Wait until every process gets here (no-op alone), through the coordination service.

  Needed before a first collective: the CPU (gloo) collectives give up when the processes reach
  it more than 30 s apart, e.g. after compiles of unequal length on a loaded machine.
  """
  if jax.process_count() == 1:
    return
  from jax._src import distributed  # the only handle on the coordination service's barrier
  client = getattr(distributed.global_state, 'client', None)
  if client is None or not hasattr(client, 'wait_at_barrier'):
    from jax.experimental import multihost_utils
    multihost_utils.sync_global_devices(name)
    return
  client.wait_at_barrier(name, int(timeout_s * 1000))
