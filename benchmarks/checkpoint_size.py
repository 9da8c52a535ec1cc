"""Raw bytes of the env state a training checkpoint holds, per stripping step.

    python benchmarks/checkpoint_size.py [--preset paper] [--envs 4096] [--json out.json]

Shapes only (``jax.eval_shape`` of the training wrapper's reset: nothing is
compiled or run, so any batch size works on a CPU): the whole env state,
without its terrains (``strip_terrains``: regenerated from task keys on
restore), and without the per-env physics outputs as well
(``strip_physics_outputs``: recomputed by the next ``mjx.step``), which is
what ``mjx_loco.train`` stores. Orbax compresses on disk, so files are
smaller than these figures; the training state (parameters, optimiser,
normaliser) comes on top.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_loco import env as E  # noqa: E402


def _bytes(tree) -> int:
  return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize
             for x in jax.tree_util.tree_leaves(tree))


def measure(preset: str = "paper", num_envs: int = 4096) -> dict:
  if not (isinstance(num_envs, int) and num_envs >= 1):
    raise ValueError(f"num_envs={num_envs!r} is invalid: accepted range is [1, inf)")
  wrapper = E.wrap_for_training(E.NavEnv(E.env_preset(preset)), 1000)
  state = jax.eval_shape(wrapper.reset, jax.random.split(jax.random.PRNGKey(0), num_envs))
  no_terrain = jax.eval_shape(wrapper.strip_terrains, state)
  stored = jax.eval_shape(lambda s: wrapper.strip_physics_outputs(wrapper.strip_terrains(s)),
                          state)
  out = dict(preset=preset, num_envs=num_envs)
  for name, tree in (("full", state), ("terrains_stripped", no_terrain), ("stored", stored)):
    out[f"{name}_bytes"] = _bytes(tree)
    out[f"{name}_per_env_data_bytes"] = _bytes(tree.pipeline_state) / num_envs
  return out


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--preset", default="paper", help="env preset (mjx_loco.env.env_preset)")
  p.add_argument("--envs", type=int, default=4096, help="batch size")
  p.add_argument("--json", default=None, help="also write the figures here")
  args = p.parse_args(argv)
  out = measure(args.preset, args.envs)
  text = json.dumps(out, indent=1)
  print(text)
  if args.json:
    with open(args.json, "w") as f:
      f.write(text)
  return out


if __name__ == "__main__":
  main()
