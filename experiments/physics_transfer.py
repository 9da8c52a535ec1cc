"""Does a policy trained at one physics rate keep its tcr at another?

    python experiments/physics_transfer.py experiments/results/cpu_default_2026-12-14b
    python experiments/physics_transfer.py RUN_DIR --physics fast,paper --out transfer.json
    python experiments/physics_transfer.py --preset gpu --envs-per-family 4   # the TG alone
    python experiments/physics_transfer.py RUN_DIR --physics fast --stochastic  # sampled actions

Issue 8 allows training at the faster physics preset (``fast``: 500 Hz, 5
steps per 100 Hz action) only if fidelity measurably holds at the paper's
1 kHz (``paper``: 10 steps per action). This script measures it for a
trained run (``train.load_policy``): the same deterministic evaluation that
``mjx_loco.train`` writes to ``eval.json`` (``rollout.evaluate``, one episode
per environment, the run's ``eval_envs_per_family`` per family, key
``seed + 1``: the same tasks), once per physics preset in ``--physics``, for
the policy and the open-loop TG beside it. Only the physics differs between
the columns: same tasks, observation, action and policy. At the run's own
physics the policy's row reproduces its ``eval.json`` (a check that the
comparison is like for like). Without a run, ``--preset NAME`` evaluates the
open-loop TG alone on that training preset's task mix (``make_config(NAME)``,
seed 0): how the physics rate changes the gait the policies start from, on
every family.

Writes ``--out`` (JSON: per physics the policy's and the TG's table rows,
the same episodes grouped by the target's bearing from the start heading
(``<who>_by_bearing``: six 60-degree bins, left and right apart;
``rollout.BEARING_BINS``),
plus a stamp: revision, device, command, date) and prints a summary.
``--stochastic`` evaluates the policy as it acts in training (actions
sampled from its Gaussian, not its mean) on the same tasks: with the
deterministic row it splits the gap between the training episodes' tcr and
the evaluation's into what the sampling explains and what it does not (each
policy row says which: ``policy_actions``).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def measure(physics: Sequence[str], run_dir: Optional[str] = None, preset: Optional[str] = None,
            envs_per_family: Optional[int] = None, max_steps: Optional[int] = None,
            baseline: bool = True, stochastic: bool = False) -> dict:
  """Per physics preset: {"physics": PhysicsConfig fields, "own": whether it is
  the training physics, "policy": table (a run only), "open_loop_tg": table
  (with ``baseline``, and always without a run)}.

  ``run_dir``: a trained run (its env, policy and evaluation tasks);
  ``preset``: no run, the open-loop TG alone on that preset's tasks.
  ``stochastic``: the policy samples its actions from its Gaussian, as in
  training, instead of acting its mean (the same tasks either way: the key's
  task half is unchanged, the sampling draws from its other half).
  """
  import time

  import jax
  from mjx_loco import env as nav_env
  from mjx_loco import robot, rollout, train
  if run_dir is not None:
    run, params = train.load_policy(run_dir)
    cfg, own_env = run.cfg, run.env
  else:
    run, cfg = None, train.make_config(preset)
    own_env = None
  n = cfg.eval_envs_per_family if envs_per_family is None else envs_per_family
  key = jax.random.PRNGKey(cfg.seed + 1)   # train.evaluate_policy's key: the same tasks
  out = {}
  for name in physics:
    phys = robot.physics_preset(name)
    own = phys == cfg.env.physics
    env = own_env if (own and own_env is not None) else nav_env.NavEnv(
        dataclasses.replace(cfg.env, physics=phys))
    row = {"physics": dataclasses.asdict(phys), "own": own}
    t0 = time.perf_counter()
    if run is not None:
      row["policy_actions"] = "sampled" if stochastic else "mean"
      res = rollout.evaluate(env, run.policy, params, key, envs_per_family=n,
                             deterministic=not stochastic, max_steps=max_steps,
                             verbose=False)
      row["policy"], row["policy_by_bearing"] = res.table, res.by_bearing()
    if baseline or run is None:
      tg, tg_params = rollout.open_loop_policy(env)
      res = rollout.evaluate(env, tg, tg_params, key, envs_per_family=n,
                             max_steps=max_steps, verbose=False)
      row["open_loop_tg"], row["open_loop_tg_by_bearing"] = res.table, res.by_bearing()
    # compile included: what a device command must budget for this row
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    out[name] = row
  return out


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from mjx_loco import jax_cache, robot
  p = argparse.ArgumentParser(prog="python experiments/physics_transfer.py",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", nargs="?", default=None,
                 help="a trained run (mjx_loco.train --out DIR); or give --preset")
  p.add_argument("--preset", default=None,
                 help="no run: the open-loop TG alone on this training preset's tasks (cpu, gpu)")
  p.add_argument("--physics", default="fast,paper",
                 help=f"comma-separated physics presets to evaluate at (of {robot.PRESETS})")
  p.add_argument("--envs-per-family", type=int, default=None,
                 help="episodes per family (default: the run's, as in its eval.json)")
  p.add_argument("--max-steps", type=int, default=None,
                 help="cap on the episode length (default: every episode ends by itself)")
  p.add_argument("--no-baseline", action="store_true", help="skip the open-loop TG rows")
  p.add_argument("--stochastic", action="store_true",
                 help="the policy samples its actions (as in training) instead of acting its "
                      "mean: how much of the gap between training episodes and the "
                      "deterministic evaluation the sampling explains (same tasks)")
  p.add_argument("--out", default=None, help="write the JSON here")
  args = p.parse_args(argv)
  from mjx_loco import train
  if (args.run_dir is None) == (args.preset is None):
    raise ValueError(f"run_dir={args.run_dir!r} is invalid with preset={args.preset!r}: "
                     "accepted is exactly one of a run directory and --preset")
  if args.preset is not None and args.preset not in train.PRESETS:
    raise ValueError(f"preset={args.preset!r} is invalid: accepted values are {train.PRESETS}")
  physics = [s.strip() for s in args.physics.split(",") if s.strip()]
  bad = [s for s in physics if s not in robot.PRESETS]
  if not physics or bad or len(set(physics)) != len(physics):
    raise ValueError(f"physics={args.physics!r} is invalid: accepted values are distinct "
                     f"names of {robot.PRESETS}, comma-separated")
  if args.envs_per_family is not None and args.envs_per_family < 1:
    raise ValueError(f"envs_per_family={args.envs_per_family!r} is invalid: accepted range "
                     "is [1, inf)")
  jax_cache.enable_from_env()
  from experiments import tables
  from mjx_loco import env as nav_env
  if args.stochastic and args.run_dir is None:
    raise ValueError("stochastic=True is invalid with --preset: accepted only with a run "
                     "directory (the open-loop TG has no action distribution)")
  rows = measure(physics, args.run_dir, args.preset, args.envs_per_family, args.max_steps,
                 not args.no_baseline, args.stochastic)
  for name, row in rows.items():
    hz = 1.0 / row["physics"]["physics_dt"]
    line = f"{name:6s} {hz:5.0f} Hz" + (" (the run's own)" if row["own"] else "")
    if row.get("policy_actions") == "sampled":
      line += " [policy actions sampled]"
    for who in ("policy", "open_loop_tg"):
      if who in row:
        a = row[who]["all"]
        line += (f" | {who}: tcr {a['tcr_mean']:.3f} +- {a['tcr_std']:.3f}, success "
                 f"{a['success_mean']:.3f}, fall {a['fall_rate']:.3f}, n {a['n']}")
    print(line, flush=True)
    for who in ("policy", "open_loop_tg"):
      groups = [g for g in row.get(who, {}) if g != "all"]
      if len(groups) > 1:
        print("   " + who + ": " + ", ".join(
            f"{g} {row[who][g]['tcr_mean']:.2f}/{row[who][g]['fall_rate']:.2f}" for g in groups)
            + "  (tcr/fall rate per family)", flush=True)
      if who in row:
        a = row[who]["all"]
        print(f"   {who} falls by test (not exclusive): " + ", ".join(
            f"{c} {a[f'fall_{c}_rate']:.3f}" for c in nav_env.FALL_CAUSES), flush=True)
        by = row[who + "_by_bearing"]
        print(f"   {who} by target bearing (60-degree bins): " + ", ".join(
            f"{g} tcr {by[g]['tcr_mean']:.2f} success {by[g]['success_mean']:.2f} "
            f"fall {by[g]['fall_rate']:.2f} (n {by[g]['n']})" for g in by if g != "all"),
            flush=True)
  report = {"run_dir": args.run_dir, "preset": args.preset, "rows": rows,
            "stamp": tables.script_stamp(argv)}
  tables.write_report(args.out, report)
  return report


if __name__ == "__main__":
  main()
