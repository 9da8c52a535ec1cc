"""Compile time of the training env's pieces (trace + lower, then XLA compile).

    python benchmarks/compile_time.py [--preset paper] [--envs 8] [--json out.json]

What a user waits for before the first training iteration: the env's reset
(task pool filled, first observation), its plain step (PMTG, PD physics,
LiDAR, observation), the pool upkeep alone (``refresh_pool``: one chunk of
terrains generated and prepared) and the training step (``wrap_for_training``:
plain step + upkeep + fresh-task resets). Each is lowered and compiled on its
own, with the persistent compilation cache off (a warm cache would time a
lookup), so run it in a fresh process. Compile time barely depends on the
batch size, so a few envs tell the cost on any batch; the figures depend on
the machine (and are noisy on shared ones): compare revisions in one run.

``--level0`` compiles as the tests do (XLA's optimisation passes off:
``jax_disable_most_optimizations``, root ``conftest.py``), and the report
names the ``XLA_FLAGS`` in force, so flags can be compared one process
each, e.g. ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false python
benchmarks/compile_time.py --preset tiny --envs 2 --level0``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mjx_loco import env as E  # noqa: E402

PIECES = ("reset", "plain_step", "refresh_pool", "wrapped_step")


def _lower_and_compile(fn, *args) -> tuple[dict, object]:
  t0 = time.perf_counter()
  lowered = jax.jit(fn).lower(*args)
  t1 = time.perf_counter()
  compiled = lowered.compile()
  t2 = time.perf_counter()
  return dict(trace_lower_s=round(t1 - t0, 2), compile_s=round(t2 - t1, 2),
              total_s=round(t2 - t0, 2)), compiled


def measure(preset: str = "paper", num_envs: int = 8, pieces=PIECES, episode_length: int = 1000,
            level0: bool = False) -> dict:
  """``{piece: {trace_lower_s, compile_s, total_s}}`` plus the setting."""
  unknown = [p for p in pieces if p not in PIECES]
  if unknown:
    raise ValueError(f"pieces={unknown!r} is invalid: accepted are {PIECES}")
  if jax.config.jax_compilation_cache_dir:
    raise ValueError("the persistent compilation cache is on "
                     f"({jax.config.jax_compilation_cache_dir!r}): unset MJX_LOCO_JAX_CACHE, "
                     "a warm cache times a lookup")
  # level0 holds for this call only: jax's flag is process-wide, and a
  # caller (a test at another level) keeps its own setting afterwards.
  level_before = jax.config.read("jax_disable_most_optimizations")
  if level0:
    jax.config.update("jax_disable_most_optimizations", True)
  try:
    nav = E.NavEnv(E.env_preset(preset))
    fresh = E.wrap_for_training(nav, episode_length)
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    out = dict(preset=preset, num_envs=num_envs, device=str(jax.devices()[0]), jax=jax.__version__,
               xla_level0=bool(jax.config.read("jax_disable_most_optimizations")),
               xla_flags=os.environ.get("XLA_FLAGS", ""))
    # The reset is always compiled: the other pieces need its state.
    out["reset"], reset = _lower_and_compile(fresh.reset, keys)
    state = reset(keys)
    action = jnp.zeros((num_envs, nav.action_size))
    if "plain_step" in pieces:
      out["plain_step"], _ = _lower_and_compile(fresh.env.step, state, action)
    if "refresh_pool" in pieces:
      out["refresh_pool"], _ = _lower_and_compile(fresh.refresh_pool, state.info["pool"],
                                                  jnp.int32(1))
    if "wrapped_step" in pieces:
      out["wrapped_step"], _ = _lower_and_compile(fresh.step, state, action)
    return out
  finally:
    jax.config.update("jax_disable_most_optimizations", level_before)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--preset", default="paper", help="env preset (mjx_loco.env.env_preset)")
  p.add_argument("--envs", type=int, default=8, help="batch size of the compiled functions")
  p.add_argument("--pieces", default=",".join(PIECES),
                 help=f"comma-separated subset of {','.join(PIECES)} (reset always runs)")
  p.add_argument("--level0", action="store_true",
                 help="XLA's optimisation passes off, as in the tests (default: full)")
  p.add_argument("--json", default=None, help="write the report here")
  args = p.parse_args(argv)
  report = measure(args.preset, args.envs, tuple(args.pieces.split(",")), level0=args.level0)
  print(json.dumps(report, indent=1))
  if args.json:
    with open(args.json, "w") as f:
      json.dump(report, f, indent=1)
  return report


if __name__ == "__main__":
  main()
