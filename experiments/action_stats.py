"""What does a PMTG policy ask the trajectory generator for, acting its mean or sampling?

    python experiments/action_stats.py experiments/results/gpu_recipe_2026-12-21_dd4bf13
    python experiments/action_stats.py RUN_DIR --envs 16 --steps 300 --physics paper --out a.json

A policy can walk in training (actions sampled from its Gaussian) and stand
still when evaluated (its mean action): the GPU recipe run of 2026-12-21
reached tcr 0.46 in its training episodes and 0.05 deterministic. This
script shows what the two ask for. It runs ``rollout.rollout`` (the run's
own task mix, auto-reset, key ``seed + 1``) twice, once acting the mean and
once sampling, and decodes every action the env receives (the policy's
action plus the env's ``action_offset``) with ``pmtg.decode_tg_params``:
per TG parameter (frequency in Hz, intensity, walking height, swing/stance
ratio, and the steer where the run has one) the mean, std and 5/95th
percentiles over steps x envs; and the mean |residual| in radians. The
open-loop trot's values are printed beside them (``pmtg.OPEN_LOOP_PARAMS``).
PMTG runs only.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

MODES = ("mean", "sampled")


def decoded_stats(pmtg_config, actions, action_offset) -> dict:
  """{param: {"mean", "std", "p05", "p95"}, "residual_abs_mean_rad"} of the
  env-side actions ``actions + action_offset`` (..., action_size)."""
  import jax.numpy as jnp
  import numpy as np
  from mjx_loco import pmtg
  full = jnp.asarray(np.asarray(actions, np.float32) + np.asarray(action_offset, np.float32))
  full = full.reshape((-1, full.shape[-1]))
  tg = pmtg.decode_tg_params(pmtg_config, full)
  names = list(pmtg.TG_PARAM_NAMES) + (["steer"] if pmtg.num_steer_entries(pmtg_config) else [])
  out = {}
  for name in names:
    v = np.asarray(getattr(tg, name), np.float64)
    out[name] = {"mean": round(float(v.mean()), 4), "std": round(float(v.std()), 4),
                 "p05": round(float(np.quantile(v, 0.05)), 4),
                 "p95": round(float(np.quantile(v, 0.95)), 4)}
  res = pmtg.decode_residuals(pmtg_config, full)
  out["residual_abs_mean_rad"] = round(float(np.abs(np.asarray(res)).mean()), 4)
  return out


def measure(run_dir: str, num_envs: int, num_steps: int, physics: Optional[str] = None,
            modes: Sequence[str] = MODES) -> dict:
  """{mode: decoded_stats} for the run's policy, plus the open-loop trot's values."""
  import jax
  from experiments import tables
  from mjx_loco import pmtg, rollout, train
  run, params = train.load_policy(run_dir)
  env = tables.run_env_at(run, physics)
  pc = env.config.pmtg
  if pc.action_mode != "pmtg":
    raise ValueError(f"run_dir={run_dir!r} is invalid: its action mode is "
                     f"{pc.action_mode!r}; accepted are PMTG runs (no TG to decode otherwise)")
  key = jax.random.PRNGKey(run.cfg.seed + 1)
  out = {"open_loop": {k: float(v) for k, v in pmtg.OPEN_LOOP_PARAMS.items()}}
  for mode in modes:
    res = rollout.rollout(env, run.policy, params, key, num_envs, num_steps, record=("action",),
                          deterministic=mode == "mean")
    out[mode] = decoded_stats(pc, res.record["action"], env.action_offset)
    out[mode]["samples"] = int(num_envs * num_steps)
  return out


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from experiments import tables
  from mjx_loco import jax_cache, robot
  p = argparse.ArgumentParser(prog="python experiments/action_stats.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", help="a trained PMTG run (mjx_loco.train --out DIR)")
  p.add_argument("--envs", type=int, default=16, help="environments per rollout (default 16)")
  p.add_argument("--steps", type=int, default=300,
                 help="policy steps per rollout (default 300: 3 s at 100 Hz)")
  p.add_argument("--physics", default=None, choices=robot.PRESETS,
                 help="rollout physics (default: the run's own)")
  p.add_argument("--out", default=None, help="write the result here as JSON")
  args = p.parse_args(argv)
  for name in ("envs", "steps"):
    if getattr(args, name) < 1:
      raise ValueError(f"{name}={getattr(args, name)!r} is invalid: accepted range is [1, inf)")
  if not os.path.isdir(args.run_dir):
    raise ValueError(f"run_dir={args.run_dir!r} is invalid: accepted is an existing run "
                     "directory")
  jax_cache.enable_from_env()
  stamp = tables.script_stamp(argv)
  result = measure(args.run_dir, args.envs, args.steps, args.physics)
  for mode in MODES:
    print(f"{mode}: " + ", ".join(
        f"{k} {v['mean']:.3f} +- {v['std']:.3f} (open loop "
        f"{result['open_loop'].get(k, 0.0):.3f})"
        for k, v in result[mode].items() if isinstance(v, dict))
        + f", |residual| {result[mode]['residual_abs_mean_rad']:.3f} rad", flush=True)
  tables.write_report(args.out, {"run_dir": args.run_dir, "envs": args.envs,
                                 "steps": args.steps, "physics": args.physics,
                                 "result": result, "stamp": stamp})
  return result


if __name__ == "__main__":
  main()
