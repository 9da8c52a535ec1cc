"""Does a trained policy reach targets on both sides? tcr by target bearing.

    python experiments/bearing_eval.py experiments/results/gpu_fast_2026-12-20_0a2ce1f
    python experiments/bearing_eval.py RUN_DIR --families flat,holes --envs-per-family 48 --out b.json

The task's target lies at a bearing from the robot's start heading, drawn
uniformly in [-max_bearing, max_bearing) (any direction on the GPU preset).
A policy that turns only one way reaches the targets on that side and
behind it (by a half turn), and misses those on the other side. The family
table cannot show that; this script can. It runs the deterministic
evaluation of ``rollout.evaluate`` on ``--families`` (key ``seed + 1``, as
``physics_transfer.py`` and the training CLI do, so the same tasks for a
given count), for the policy and the open-loop TG, and prints and writes:

* per episode: family, bearing (degrees, counter-clockwise positive: left),
  d_0, tcr, success, fall, timeout, length;
* ``EvalResult.by_bearing()``: the table by six 60-degree bearing bins
  (``rollout.BEARING_BINS``), left and right apart.

``--physics``: the evaluation physics (default: the run's own).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

EPISODE_KEYS = ("tcr", "success", "fall", "timeout", "length")


def measure(run_dir: str, families: Sequence[str], envs_per_family: int,
            physics: Optional[str] = None, max_steps: Optional[int] = None,
            baseline: bool = True) -> dict:
  """{"policy": {...}, "open_loop_tg": {...}}, each with ``episodes`` (one
  dict per episode) and ``by_bearing`` (the table by bearing bin)."""
  import jax
  import numpy as np
  from experiments import tables
  from mjx_loco import rollout, train
  run, params = train.load_policy(run_dir)
  env = tables.run_env_at(run, physics)
  key = jax.random.PRNGKey(run.cfg.seed + 1)
  who = {"policy": (run.policy, params, True)}
  if baseline:
    tg, tg_params = rollout.open_loop_policy(env)
    who["open_loop_tg"] = (tg, tg_params, True)
  out = {}
  for name, (policy, p, det) in who.items():
    t0 = time.perf_counter()
    res = rollout.evaluate(env, policy, p, key, envs_per_family=envs_per_family,
                           families=families, deterministic=det, max_steps=max_steps,
                           verbose=False)
    e = res.episodes
    episodes = [dict(family=str(res.labels[i]), bearing_deg=round(float(np.degrees(e["bearing"][i])), 2),
                     d0=round(float(e["d0"][i]), 3),
                     **{k: float(e[k][i]) for k in EPISODE_KEYS})
                for i in range(len(res.labels))]
    out[name] = {"episodes": episodes, "by_bearing": res.by_bearing(), "table": res.table,
                 "wall_s": round(time.perf_counter() - t0, 1)}
  return out


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from mjx_loco import jax_cache, robot, terrain
  p = argparse.ArgumentParser(prog="python experiments/bearing_eval.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", help="a trained run (mjx_loco.train --out DIR, or its exported policy)")
  p.add_argument("--families", default="flat",
                 help=f"comma-separated families to evaluate (of {', '.join(terrain.FAMILIES)})")
  p.add_argument("--envs-per-family", type=int, default=24, help="episodes per family")
  p.add_argument("--physics", default=None, choices=robot.PRESETS,
                 help="evaluation physics (default: the run's own)")
  p.add_argument("--max-steps", type=int, default=None,
                 help="cap on the episode length (default: every episode ends by itself)")
  p.add_argument("--no-baseline", action="store_true", help="skip the open-loop TG")
  p.add_argument("--out", default=None, help="write the JSON here")
  args = p.parse_args(argv)
  from experiments import tables
  families = tables.family_names(args.families)
  if args.envs_per_family < 1:
    raise ValueError(f"envs_per_family={args.envs_per_family!r} is invalid: accepted range "
                     "is [1, inf)")
  if not os.path.isdir(args.run_dir):
    raise ValueError(f"run_dir={args.run_dir!r} is invalid: accepted is an existing run "
                     "directory")
  jax_cache.enable_from_env()
  rows = measure(args.run_dir, families, args.envs_per_family, args.physics, args.max_steps,
                 not args.no_baseline)
  for name, row in rows.items():
    print(f"{name} ({row['wall_s']:.1f} s): " + ", ".join(
        f"{g} tcr {r['tcr_mean']:.2f} success {r['success_mean']:.2f} fall {r['fall_rate']:.2f} "
        f"(n {r['n']})" for g, r in row["by_bearing"].items()), flush=True)
  report = {"run_dir": args.run_dir, "families": families, "rows": rows,
            "stamp": tables.script_stamp(argv)}
  tables.write_report(args.out, report)
  return report


if __name__ == "__main__":
  main()
