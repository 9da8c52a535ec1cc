"""Compatibility layer between brax 0.14.2 and the jax versions we run.

brax 0.14.2's PPO calls ``jax.device_put_replicated``, which jax 0.10 (CPU
machines) and 0.11 (the GPU image) no longer have: ``ppo.train`` fails at
start. ``install()`` supplies the drop-in replacement from JAX's pmap
migration notes: stack one copy per device and shard the stack over a 1-D
mesh of those devices. It is a no-op where jax still has the function.
Remove this module when Brax releases a fix.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_put_replicated(x, devices):
  """One copy of every leaf of ``x`` per device, stacked on a leading axis."""
  devices = list(devices)
  sharding = NamedSharding(Mesh(np.array(devices), ("d",)), PartitionSpec("d"))
  return jax.tree_util.tree_map(
      lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


def install() -> bool:
  """Make ``jax.device_put_replicated`` available; True if this installed it."""
  try:
    jax.device_put_replicated  # noqa: B018 -- probing the attribute
    return False
  except AttributeError:
    jax.device_put_replicated = device_put_replicated
    return True


def shard(x, devices):
  """Put leaves whose leading axis has one entry per device onto those devices
  (the replacement for the removed ``jax.device_put_sharded``)."""
  devices = list(devices)
  sharding = NamedSharding(Mesh(np.array(devices), ("d",)), PartitionSpec("d"))
  return jax.tree_util.tree_map(lambda a: jax.device_put(jnp.asarray(a), sharding), x)
