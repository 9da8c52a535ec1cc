"""Does a trained policy use its LiDAR scan? Evaluate it with the scan swapped.

    python experiments/scan_probe.py experiments/results/lidar_blind_obstacles_cpu_2026-12-21/full4x_seed1
    python experiments/scan_probe.py RUN_DIR --families obstacles,flat --envs-per-family 32 --out p.json

A LiDAR policy can beat its blind twin for reasons that have nothing to do
with perception (a better gait found by chance, another network's
optimisation path: ``lidar_blind_obstacles_cpu_2026-12-21``). This probe
asks the policy itself. It runs the deterministic ``rollout.evaluate`` of
one policy on the same tasks (key ``seed + 1``, as ``bearing_eval.py`` and
the training CLI) three times, changing only the ``'lidar'`` observation the
policy is given (the env, its physics and its rewards are untouched):

* ``own``: the scan of the robot's own terrain (the ordinary evaluation);
* ``swapped``: the scan of ANOTHER episode of the same family, read at the
  same step (the batch rolled by one within each family's block): a real
  scan of the same kind of terrain, but not of this robot's surroundings;
* ``miss``: every ray a miss (1.0 everywhere, the normalised maximum range).

A policy that steers by what it sees loses tcr under ``swapped`` on
families with obstacles, and little on flat ground (where every scan looks
alike). A policy whose tcr does not move under ``swapped`` does not use the
scan for that family, whatever it scores. ``miss`` shows how far the policy
relies on the scan being in-distribution at all. A blind policy's three
rows are equal by construction (its network never reads the scan): the
test suite checks that, and the probe reports it as a control.

Writes the per-family tables of the three modes and the per-family
difference from ``own`` (tcr, success, fall), then the ENCODERS' FEATURES
along a training-style rollout at the evaluation physics (``--feature-steps`` policy steps of
``--feature-envs`` environments of the run's own task mix, stochastic
actions): per feature, the fraction of steps it is above 0, its mean and
its std, for the LiDAR and the proprioception encoders. With the paper's
ReLU on the last layer a LiDAR feature at 0 on every step is dead, and
features whose std is far below the proprioception's carry little of
the scan: either way the head cannot be steered by what the robot sees.
The same rollout's raw scans give each ray's std (``"scan"``: quantiles
over the rays, in units of the range): the size of the signal the LiDAR
encoder gets, beside the normalised proprioception's std of about 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Callable, Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

MODES = ("own", "swapped", "miss")
DELTA_KEYS = ("tcr_mean", "success_mean", "fall_rate")

_WRAPPED: dict = {}


def scan_swapped_policy(policy, mode: str, group: int):
  """``policy`` with its ``'lidar'`` observation replaced per ``mode``
  (module doc). ``group``: episodes per family block in the evaluation batch
  (``rollout.evaluation_tasks`` puts each family's episodes together), so
  ``swapped`` stays within a family. Cached per (policy, mode, group), so
  ``rollout.evaluate`` compiles each once."""
  import jax.numpy as jnp
  from mjx_loco import rollout
  if mode not in MODES:
    raise ValueError(f"mode={mode!r} is invalid: accepted values are {MODES}")
  if not isinstance(group, int) or group < 1:
    raise ValueError(f"group={group!r} is invalid: accepted range is integers in [1, inf)")
  if mode == "own":
    return policy
  cache_key = (policy, mode, group)
  if cache_key in _WRAPPED:
    return _WRAPPED[cache_key]

  def replace(scan):
    if mode == "miss":
      return jnp.ones_like(scan)
    n = scan.shape[0]
    if n % group:
      raise ValueError(f"a batch of {n} episodes is invalid for group={group}: accepted are "
                       "whole family blocks")
    blocks = scan.reshape((n // group, group) + scan.shape[1:])
    return jnp.roll(blocks, 1, axis=1).reshape(scan.shape)

  def wrapped(params, obs, key, deterministic: bool = False):
    obs = dict(obs, lidar=replace(obs["lidar"]))
    return rollout.act(policy, params, obs, key, deterministic)

  _WRAPPED[cache_key] = wrapped
  return wrapped


def scan_variation(scans) -> dict:
  """How much each ray of the raw scans (samples x rays, in [0, 1]) varies:
  quantiles over the rays of each ray's std, and the fractions of rays
  whose std is below 0.01 and 0.05 of the range, or that always miss."""
  import numpy as np
  std = scans.std(axis=0)
  q = np.quantile(std, [0.1, 0.5, 0.9])
  return {"rays": int(scans.shape[1]),
          "ray_std_p10": round(float(q[0]), 5), "ray_std_median": round(float(q[1]), 5),
          "ray_std_p90": round(float(q[2]), 5), "ray_std_max": round(float(std.max()), 5),
          "fraction_std_below_0.01": round(float((std < 0.01).mean()), 4),
          "fraction_std_below_0.05": round(float((std < 0.05).mean()), 4),
          "fraction_always_miss": round(float((scans >= 1.0).all(axis=0).mean()), 4)}


def feature_activity(run, env, params, key, num_envs: int, num_steps: int) -> dict:
  """{"scan" (``scan_variation`` of the raw scans; absent for a blind
  policy's env without one), "lidar" (absent for a blind policy),
  "proprio": {"active_fraction", "mean", "std"}: one value per encoder
  feature} over ``num_steps`` x ``num_envs`` observations of a
  training-style rollout (module doc)."""
  import jax.numpy as jnp
  import numpy as np
  from brax.training.acme import running_statistics
  from mjx_loco import networks, rollout
  res = rollout.rollout(env, run.policy, params, key, num_envs, num_steps, record=("obs",))
  obs = {k: jnp.asarray(v.reshape((-1,) + v.shape[2:])) for k, v in res.record["obs"].items()}
  out = {}
  if networks.LIDAR_KEY in obs:
    out["scan"] = scan_variation(np.asarray(obs[networks.LIDAR_KEY], np.float64))
  normalizer, policy_params = params
  obs.update(running_statistics.normalize(networks.normalized_subset(obs, run.cfg.net),
                                          normalizer))
  lidar_feat, proprio_feat = networks.branch_features(run.cfg.net, env.observation_size,
                                                      policy_params, obs)
  for name, feat in (("lidar", lidar_feat), ("proprio", proprio_feat)):
    if feat is not None:
      f = np.asarray(feat, np.float64)
      out[name] = {"active_fraction": [round(float(v), 4) for v in (f > 0).mean(axis=0)],
                   "mean": [round(float(v), 4) for v in f.mean(axis=0)],
                   "std": [round(float(v), 4) for v in f.std(axis=0)]}
  out["samples"] = int(num_envs * num_steps)
  return out


def probe(run_dir: str, families: Sequence[str], envs_per_family: int,
          modes: Sequence[str] = MODES, max_steps: Optional[int] = None,
          physics: Optional[str] = None, on_mode: Optional[Callable[[dict], None]] = None,
          feature_envs: int = 16, feature_steps: int = 0) -> dict:
  """{mode: {"table": per-family table, "wall_s"}, "delta": {mode: {family:
  {key: mode - own}}}, "features": ``feature_activity`` (with
  ``feature_steps`` > 0)} for the run's policy on the same tasks. ``physics``:
  the evaluation physics (default: the run's own). ``on_mode(rows so far)``
  after each mode (the CLI writes its report there: a run cut off keeps
  the modes it finished)."""
  import jax
  from experiments import tables
  from mjx_loco import rollout, train
  run, params = train.load_policy(run_dir)
  env = tables.run_env_at(run, physics)
  key = jax.random.PRNGKey(run.cfg.seed + 1)
  out = {}
  for mode in modes:
    policy = scan_swapped_policy(run.policy, mode, envs_per_family)
    t0 = time.perf_counter()
    res = rollout.evaluate(env, policy, params, key, envs_per_family=envs_per_family,
                           families=families, deterministic=True, max_steps=max_steps,
                           verbose=False)
    out[mode] = {"table": res.table, "wall_s": round(time.perf_counter() - t0, 1)}
    others = [m for m in out if m not in ("own", "delta")]
    if "own" in out and others:
      out["delta"] = {m: {fam: {k: round(out[m]["table"][fam][k] - row[k], 4)
                                for k in DELTA_KEYS}
                          for fam, row in out["own"]["table"].items()}
                      for m in others}
    if on_mode is not None:
      on_mode(out)
  if feature_steps > 0:
    out["features"] = feature_activity(run, env, params, jax.random.fold_in(key, 1),
                                       feature_envs, feature_steps)
    if on_mode is not None:
      on_mode(out)
  return out


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from mjx_loco import jax_cache, robot, terrain
  p = argparse.ArgumentParser(prog="python experiments/scan_probe.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", help="a trained run (mjx_loco.train --out DIR, or its exported policy)")
  p.add_argument("--families", default="obstacles,flat",
                 help=f"comma-separated families to evaluate (of {', '.join(terrain.FAMILIES)})")
  p.add_argument("--envs-per-family", type=int, default=32,
                 help="episodes per family (>= 2: 'swapped' needs another episode to take from)")
  p.add_argument("--modes", default=",".join(MODES),
                 help=f"comma-separated scan modes (of {', '.join(MODES)}; 'own' gives the deltas)")
  p.add_argument("--physics", default=None, choices=robot.PRESETS,
                 help="evaluation physics (default: the run's own)")
  p.add_argument("--max-steps", type=int, default=None,
                 help="cap on the episode length (default: every episode ends by itself)")
  p.add_argument("--feature-steps", type=int, default=200,
                 help="policy steps of the encoder-feature rollout (0: none)")
  p.add_argument("--feature-envs", type=int, default=16,
                 help="environments of the encoder-feature rollout")
  p.add_argument("--out", default=None, help="write the JSON here")
  args = p.parse_args(argv)
  from experiments import tables
  families = tables.family_names(args.families)
  modes = [m.strip() for m in args.modes.split(",") if m.strip()]
  if not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
    raise ValueError(f"modes={args.modes!r} is invalid: accepted values are distinct "
                     f"comma-separated names of {MODES}")
  if args.envs_per_family < 2:
    raise ValueError(f"envs_per_family={args.envs_per_family!r} is invalid: accepted range "
                     "is [2, inf) (a swapped scan comes from another episode)")
  for name, lowest in (("feature_steps", 0), ("feature_envs", 1)):
    if getattr(args, name) < lowest:
      raise ValueError(f"{name}={getattr(args, name)!r} is invalid: accepted range is "
                       f"[{lowest}, inf)")
  if not os.path.isdir(args.run_dir):
    raise ValueError(f"run_dir={args.run_dir!r} is invalid: accepted is an existing run "
                     "directory")
  jax_cache.enable_from_env()
  stamp = tables.script_stamp(argv)

  def report_of(rows):
    return {"run_dir": args.run_dir, "families": families,
            "envs_per_family": args.envs_per_family, "physics": args.physics, "rows": rows,
            "stamp": stamp}

  def after_mode(rows):
    if args.out:   # first: a report line that fails cannot lose what was measured
      tables.write_report(args.out, report_of(rows))
    if "features" in rows:
      for name, f in rows["features"].items():
        if name in ("lidar", "proprio"):
          print(f"{name} features: active {f['active_fraction']} std {f['std']}", flush=True)
        elif name == "scan":
          print("scan ray std: " + ", ".join(f"{k} {v}" for k, v in f.items()), flush=True)
    else:
      mode = [m for m in rows if m != "delta"][-1]
      print(f"{mode} ({rows[mode]['wall_s']:.1f} s): " + ", ".join(
        f"{fam} tcr {r['tcr_mean']:.3f} success {r['success_mean']:.2f} fall {r['fall_rate']:.2f}"
          f" (n {r['n']})" for fam, r in rows[mode]["table"].items()), flush=True)

  rows = probe(args.run_dir, families, args.envs_per_family, modes, args.max_steps,
               args.physics, after_mode, args.feature_envs, args.feature_steps)
  report = report_of(rows)
  tables.write_report(args.out, report)
  return report


if __name__ == "__main__":
  main()
