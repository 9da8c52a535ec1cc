"""Orbax checkpoints holding everything a run needs to continue.

A checkpoint step directory holds one pytree: the training state (parameters,
normaliser, optimiser state, env-step counter, RNG key; device 0's copy of
the replicated state), the environment state (per-device shards, with the
bulky per-environment terrain arrays removed: they are regenerated from each
environment's task key on restore; and each environment's mjx.Data reduced to
its state and inputs: the next physics step recomputes the rest), and a
JSON-able ``meta`` dict (config, iteration, device count). ``latest_step``
finds the newest complete one.

Leaves are stored by position, so a checkpoint fits only the tree layout it
was written from. Each one also records that layout (every leaf's path
and shape, under ``_layout`` in the stored meta; ``load`` and
``load_meta`` return the caller's meta without it), and ``load`` refuses a
tree of another layout with a ValueError naming the first difference: a
checkpoint written by code whose state has other fields (an added metric,
say) would otherwise fail deep in orbax, or restore leaves of equal shape
into the wrong fields. Checkpoints written before the layout was recorded
load unchecked.

Several processes (``jax.distributed``, one per host) each hold their own
environments, so each writes its own directory (``process_dir``). Process 0
writes orbax checkpoints as a single process does; orbax writes host (numpy)
arrays from process 0 only, so processes 1.. write each step as an ``.npz``
of the same flat leaves plus ``meta.json``, renamed into place when complete.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Optional

import jax
import numpy as np
import orbax.checkpoint as ocp


_KEEP = 3
_LAYOUT = "_layout"


def process_dir(directory: str) -> str:
  """This process's checkpoint directory: ``directory`` itself for process 0
  (and single-process runs), ``directory + '_process<k>'`` for process k."""
  k = jax.process_index()
  return directory if k == 0 else f"{directory.rstrip(os.sep)}_process{k}"


def _own_files() -> bool:
  """Whether this process writes its checkpoints as npz files (processes 1..)."""
  return jax.process_index() > 0


def _npz_steps(directory: str) -> list:
  if not os.path.isdir(directory):
    return []
  return sorted(int(n) for n in os.listdir(directory)
                if n.isdigit() and os.path.exists(os.path.join(directory, n, "meta.json")))


def _npz_save(directory: str, step: int, host_tree: dict, meta: dict) -> None:
  import shutil
  final = os.path.join(directory, str(step))
  tmp = final + ".tmp"
  shutil.rmtree(tmp, ignore_errors=True)
  os.makedirs(tmp)
  np.savez(os.path.join(tmp, "state.npz"), **host_tree)
  with open(os.path.join(tmp, "meta.json"), "w") as f:
    json.dump(meta, f)
  shutil.rmtree(final, ignore_errors=True)
  os.replace(tmp, final)
  for old in _npz_steps(directory)[:-_KEEP]:
    shutil.rmtree(os.path.join(directory, str(old)))


def _npz_step(directory: str, step: Optional[int]) -> int:
  steps = _npz_steps(directory)
  if step is None:
    if not steps:
      raise FileNotFoundError(f"no checkpoint in {directory}")
    return steps[-1]
  return step


def _manager(directory: str, max_to_keep: Optional[int] = _KEEP) -> ocp.CheckpointManager:
  if jax.process_count() == 1:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)
  # process 0 of several: it alone writes and reads this directory (the
  # manager and both item handlers would otherwise wait for the others)
  alone = ocp.options.MultiprocessingOptions(primary_host=0, active_processes={0},
                                             barrier_sync_key_prefix="process0")
  options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True,
                                         multiprocessing_options=alone)
  handlers = {"state": ocp.StandardCheckpointHandler(multiprocessing_options=alone),
              "meta": ocp.JsonCheckpointHandler(multiprocessing_options=alone)}
  return ocp.CheckpointManager(os.path.abspath(directory), options=options,
                               item_handlers=handlers)


def _flat(tree: Any) -> dict:
  """Non-empty leaves by position: orbax refuses zero-size arrays (MJX data has
  some, e.g. ``act`` for a model without activations); those come back from
  the ``like`` tree on load."""
  leaves = jax.tree_util.tree_leaves(tree)
  return {f"{i:05d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}


def layout(tree: Any) -> list:
  """Every leaf of ``tree`` as 'path shape', in the stored order. Not the
  dtype: templates hold Python scalars (float64 to numpy) where the saved
  tree held float32 arrays, and the restore casts to the template anyway."""
  leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
  return [f"{jax.tree_util.keystr(path)} {tuple(np.shape(x))}" for path, x in leaves]


def _check_layout(directory: str, stored: Optional[list], like: Any) -> None:
  if stored is None:   # written before layouts were recorded
    return
  wanted = layout(like)
  if stored == wanted:
    return
  first = next((i for i, (a, b) in enumerate(zip(stored, wanted)) if a != b),
               min(len(stored), len(wanted)))
  have = stored[first] if first < len(stored) else "(none)"
  want = wanted[first] if first < len(wanted) else "(none)"
  raise ValueError(
      f"directory={directory!r} is invalid: its checkpoint holds {len(stored)} leaves of "
      f"another layout than the {len(wanted)} asked for (accepted: a checkpoint written by "
      f"code with the same state fields); leaf {first}: stored {have!r}, asked {want!r}")


def save(directory: str, step: int, tree: Any, meta: dict) -> None:
  """Write ``tree`` (arrays) and ``meta`` (JSON) as checkpoint ``step``; waits for the write."""
  host_tree = _flat(tree)
  meta = dict(meta, **{_LAYOUT: layout(tree)})
  if _own_files():
    return _npz_save(directory, step, host_tree, meta)
  with _manager(directory) as mgr:
    mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(host_tree),
                                           meta=ocp.args.JsonSave(meta)))
    mgr.wait_until_finished()


def latest_step(directory: str) -> Optional[int]:
  if not os.path.isdir(directory):
    return None
  if _own_files():
    steps = _npz_steps(directory)
    return steps[-1] if steps else None
  with _manager(directory) as mgr:
    return mgr.latest_step()


def load_meta(directory: str, step: Optional[int] = None) -> dict:
  """The meta dict saved with ``step`` (default: latest)."""
  if _own_files():
    return _caller_meta(_npz_meta(directory, _npz_step(directory, step)))
  with _manager(directory) as mgr:
    return _caller_meta(_orbax_meta(mgr, _orbax_step(mgr, directory, step)))


def _caller_meta(stored: dict) -> dict:
  return {k: v for k, v in stored.items() if k != _LAYOUT}


def _npz_meta(directory: str, step: int) -> dict:
  with open(os.path.join(directory, str(step), "meta.json")) as f:
    return json.load(f)


def _orbax_step(mgr: ocp.CheckpointManager, directory: str, step: Optional[int]) -> int:
  step = mgr.latest_step() if step is None else step
  if step is None:
    raise FileNotFoundError(f"no checkpoint in {directory}")
  return step


def _orbax_meta(mgr: ocp.CheckpointManager, step: int) -> dict:
  return mgr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def load(directory: str, like: Any, step: Optional[int] = None) -> tuple[Any, dict]:
  """Restore the pytree (shaped like ``like``) and meta of ``step`` (default:
  latest). ValueError if the checkpoint was written from another layout;
  the meta is read first, and the arrays only once the layout fits."""
  if _own_files():
    step = _npz_step(directory, step)
    meta = _npz_meta(directory, step)
    _check_layout(directory, meta.get(_LAYOUT), like)
    with np.load(os.path.join(directory, str(step), "state.npz")) as z:
      state = {k: z[k] for k in z.files}
  else:
    with _manager(directory) as mgr:
      step = _orbax_step(mgr, directory, step)
      meta = _orbax_meta(mgr, step)
      _check_layout(directory, meta.get(_LAYOUT), like)
      abstract = {k: jax.ShapeDtypeStruct(v.shape, v.dtype) for k, v in _flat(like).items()}
      state = mgr.restore(step, args=ocp.args.Composite(
          state=ocp.args.StandardRestore(abstract)))["state"]
  leaves, treedef = jax.tree_util.tree_flatten(like)
  restored = [state.get(f"{i:05d}", np.asarray(x)) for i, x in enumerate(leaves)]
  return jax.tree_util.tree_unflatten(treedef, restored), _caller_meta(meta)


def config_fingerprint(config: dict) -> str:
  return json.dumps(config, sort_keys=True, default=str)
