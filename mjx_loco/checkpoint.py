"""Orbax checkpoints holding everything a run needs to continue.

A checkpoint step directory holds one pytree: the training state (parameters,
normaliser, optimiser state, env-step counter, RNG key; device 0's copy of
the replicated state), the environment state (per-device shards, with the
bulky per-environment terrain arrays removed: they are regenerated from each
environment's task key on restore; and each environment's mjx.Data reduced to
its state and inputs: the next physics step recomputes the rest), and a
JSON-able ``meta`` dict (config, iteration, device count). ``latest_step``
finds the newest complete one.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Optional

import jax
import numpy as np
import orbax.checkpoint as ocp


def _manager(directory: str, max_to_keep: Optional[int] = 3) -> ocp.CheckpointManager:
  options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
  return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def _flat(tree: Any) -> dict:
  """Non-empty leaves by position: orbax refuses zero-size arrays (MJX data has
  some, e.g. ``act`` for a model without activations); those come back from
  the ``like`` tree on load."""
  leaves = jax.tree_util.tree_leaves(tree)
  return {f"{i:05d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}


def save(directory: str, step: int, tree: Any, meta: dict) -> None:
  """Write ``tree`` (arrays) and ``meta`` (JSON) as checkpoint ``step``; waits for the write."""
  host_tree = _flat(tree)
  with _manager(directory) as mgr:
    mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(host_tree),
                                           meta=ocp.args.JsonSave(meta)))
    mgr.wait_until_finished()


def latest_step(directory: str) -> Optional[int]:
  if not os.path.isdir(directory):
    return None
  with _manager(directory) as mgr:
    return mgr.latest_step()


def load_meta(directory: str, step: Optional[int] = None) -> dict:
  with _manager(directory) as mgr:
    step = mgr.latest_step() if step is None else step
    if step is None:
      raise FileNotFoundError(f"no checkpoint in {directory}")
    return mgr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def load(directory: str, like: Any, step: Optional[int] = None) -> tuple[Any, dict]:
  """Restore the pytree (shaped like ``like``) and meta of ``step`` (default: latest)."""
  with _manager(directory) as mgr:
    step = mgr.latest_step() if step is None else step
    if step is None:
      raise FileNotFoundError(f"no checkpoint in {directory}")
    abstract = {k: jax.ShapeDtypeStruct(v.shape, v.dtype) for k, v in _flat(like).items()}
    out = mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                    meta=ocp.args.JsonRestore()))
  leaves, treedef = jax.tree_util.tree_flatten(like)
  restored = [out["state"].get(f"{i:05d}", np.asarray(x)) for i, x in enumerate(leaves)]
  return jax.tree_util.tree_unflatten(treedef, restored), out["meta"]


def config_fingerprint(config: dict) -> str:
  return json.dumps(config, sort_keys=True, default=str)
