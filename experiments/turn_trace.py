"""Which way does a trained policy turn to its target, and does it fall doing so?

    python experiments/turn_trace.py experiments/results/gpu_maxstd_2026-12-22_558b88c \
        --family flat --envs 32 --steps 1200 --physics paper --out turns.json

``bearing_eval.py`` tells where the targets were that a policy missed; this
script tells what the robot did on the way. It runs ``rollout.rollout``
(mean actions) on tasks of one family and reads each environment's FIRST
episode from the recorded steps (the rollout resets into new tasks after
it): from the ``target`` observation (recorded alone, not the whole
observation) the target's heading relative to the robot (g_h,
counter-clockwise positive, so negative is to the right), and from the
trunk's yaw the turn it makes:

* ``heading0_deg``: g_h at the episode's first step (the side it starts to);
* ``turned_deg``: the trunk's net yaw change (unwrapped) from the first step
  to the first step with |g_h| <= ``--aligned-deg`` (the end of the episode
  if it never gets there); ``short_way``: whether that turn has g_h's sign
  (None when the target starts within ``--aligned-deg``: no turn needed);
* ``aligned_step`` (None: never aligned), ``length``, ``outcome`` (fall,
  success, timeout, out_of_bounds, nonfinite, or unfinished when the
  rollout ended first), the fall tests that fired;
* ``roll_deg``/``pitch_deg``: the largest |roll| and |pitch| over the
  episode's last ``TAIL`` steps, and ``yaw_rate_deg_s``: the mean |yaw rate|
  over the whole episode.

Grouped (``groups``) by the side the target starts on and by whether the
robot turned the short way: episodes, falls and successes of each. Banded
(``bands``) by side and by whether |g_h| started within 90 deg: outcomes,
how many episodes ever faced the target, the yaw rates' median and range,
the falls' final |roll| range and the largest |roll| of the other episodes.
``--physics``: the rollout's physics (default: the run's own). ``--scan``:
what the policy is shown as its LiDAR scan (``scan_probe.MODES``): its own
(default), another episode's of the same family, or every ray a miss; the
env, its physics and its rewards are untouched. A trace with ``--scan miss``
beside the ordinary one tells whether a turn or a fall comes from what the
policy sees (a blind policy's traces are the same by construction).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

TAIL = 25  # steps before an episode's end whose roll and pitch are reported
OUTCOMES = ("fall", "success", "timeout", "out_of_bounds", "nonfinite")


def check_args(family: str, envs: int, steps: int, aligned_deg: float,
               scan: str = "own") -> None:
  from experiments import scan_probe
  from mjx_loco import terrain
  if scan not in scan_probe.MODES:
    raise ValueError(f"scan={scan!r} is invalid: accepted values are {scan_probe.MODES}")
  if family not in terrain.FAMILIES:
    raise ValueError(f"family={family!r} is invalid: accepted values are {terrain.FAMILIES}")
  for name, v in (("envs", envs), ("steps", steps)):
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
      raise ValueError(f"{name}={v!r} is invalid: accepted range is integers in [1, inf)")
  if not (isinstance(aligned_deg, (int, float)) and 0.0 < aligned_deg < 180.0):
    raise ValueError(f"aligned_deg={aligned_deg!r} is invalid: accepted range is (0, 180)")


def first_episodes(done, heading, yaw, roll, pitch, metrics: dict, aligned_deg: float,
                   policy_dt: float = 0.01) -> list:
  """Per-environment rows of the first episode, from recorded (steps, envs)
  arrays: ``done`` (bool), ``heading`` (g_h, rad), ``yaw``, ``roll``,
  ``pitch`` (rad) and the episode ``metrics`` (valid where done);
  ``policy_dt``: seconds per recorded step (the yaw rate's unit)."""
  import numpy as np
  done = np.asarray(done, bool)
  steps, envs = done.shape
  rows = []
  for e in range(envs):
    ends = np.flatnonzero(done[:, e])
    end = int(ends[0]) if ends.size else steps - 1
    h = np.asarray(heading[:end + 1, e], np.float64)
    unwrapped = np.unwrap(np.asarray(yaw[:end + 1, e], np.float64))
    close = np.flatnonzero(np.abs(h) <= math.radians(aligned_deg))
    aligned = int(close[0]) if close.size else None
    turned = float(unwrapped[aligned if aligned is not None else end] - unwrapped[0])
    tail = slice(max(0, end + 1 - TAIL), end + 1)
    if ends.size:
      outcome = next((o for o in OUTCOMES if float(metrics[o][end, e]) > 0), "other")
      causes = [k[5:] for k in sorted(metrics) if k.startswith("fall_")
                and float(metrics[k][end, e]) > 0]
    else:
      outcome, causes = "unfinished", []
    rate = (float(np.mean(np.abs(np.diff(unwrapped)))) / policy_dt if end > 0 else 0.0)
    rows.append(dict(
        env=e, heading0_deg=round(math.degrees(float(h[0])), 2),
        turned_deg=round(math.degrees(turned), 1),
        short_way=(None if aligned == 0 else
                   bool(turned != 0 and np.sign(turned) == np.sign(h[0]))),
        aligned_step=aligned, length=end + 1, outcome=outcome, fall_tests=causes,
        roll_deg=round(math.degrees(float(np.max(np.abs(roll[tail, e])))), 1),
        pitch_deg=round(math.degrees(float(np.max(np.abs(pitch[tail, e])))), 1),
        yaw_rate_deg_s=round(math.degrees(rate), 1)))
  return rows


def group(rows: list) -> dict:
  """Episodes, falls and successes by start side and turn direction
  (``target_<side>_ahead``: the target started within the aligned cone)."""
  out = {}
  for side in ("left", "right"):
    for way, name in ((True, "turned_short_way"), (False, "turned_long_way"), (None, "ahead")):
      sel = [r for r in rows if (r["heading0_deg"] >= 0) == (side == "left")
             and r["short_way"] is way]
      out[f"target_{side}_{name}"] = dict(
          n=len(sel), fall=sum(r["outcome"] == "fall" for r in sel),
          success=sum(r["outcome"] == "success" for r in sel))
  return out


def bands(rows: list) -> dict:
  """The episodes by start side and |g_h| within / beyond 90 deg (module doc)."""
  import numpy as np
  out = {}
  for side in ("left", "right"):
    for reach in ("within", "beyond"):
      sel = [r for r in rows if (r["heading0_deg"] >= 0) == (side == "left")
             and (abs(r["heading0_deg"]) < 90.0) == (reach == "within")]
      falls = [r["roll_deg"] for r in sel if r["outcome"] == "fall"]
      others = [r["roll_deg"] for r in sel if r["outcome"] != "fall"]
      rates = [r["yaw_rate_deg_s"] for r in sel]
      band = dict(n=len(sel), faced=sum(r["aligned_step"] is not None for r in sel))
      band.update({o: sum(r["outcome"] == o for r in sel) for o in OUTCOMES + ("unfinished",)})
      band.update(
          yaw_rate_deg_s=(dict(median=float(np.median(rates)), min=min(rates), max=max(rates))
                          if rates else None),
          fall_roll_deg=[min(falls), max(falls)] if falls else None,
          max_roll_no_fall_deg=max(others) if others else None)
      out[f"{side}_{reach}_90"] = band
  return out


def measure(run_dir: str, family: str, envs: int, steps: int, physics: Optional[str] = None,
            aligned_deg: float = 30.0, seed_offset: int = 1, scan: str = "own") -> dict:
  import dataclasses

  import jax
  import numpy as np
  from experiments import scan_probe, tables
  from mjx_loco import env as nav_env
  from mjx_loco import rollout, train
  run, params = train.load_policy(run_dir)
  base = tables.run_env_at(run, physics)
  cfg = base.config
  env = nav_env.NavEnv(dataclasses.replace(
      cfg, terrain=dataclasses.replace(cfg.terrain, weights={family: 1.0})))
  # One family in the whole batch: ``swapped`` rolls the scans across all envs.
  policy = scan_probe.scan_swapped_policy(run.policy, scan, envs)
  t0 = time.perf_counter()
  res = rollout.rollout(env, policy, params, jax.random.PRNGKey(run.cfg.seed + seed_offset),
                        envs, steps, record=("target", "base_rpy"), deterministic=True)
  target = np.asarray(res.record["target"])          # (steps, envs, 3)
  rpy = np.asarray(res.record["base_rpy"])
  rows = first_episodes(res.done, np.arctan2(target[..., 1], target[..., 2]), rpy[..., 2],
                        rpy[..., 0], rpy[..., 1], res.episode_metrics, aligned_deg,
                        cfg.physics.control_dt)
  return dict(episodes=rows, groups=group(rows), bands=bands(rows), wall_s=round(time.perf_counter() - t0, 1))


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from experiments import tables
  from mjx_loco import jax_cache, robot, terrain
  p = argparse.ArgumentParser(prog="python experiments/turn_trace.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", help="a trained run (mjx_loco.train --out DIR, or its exported policy)")
  p.add_argument("--family", default="flat",
                 help=f"the one terrain family of every task (one of {', '.join(terrain.FAMILIES)})")
  p.add_argument("--envs", type=int, default=32, help="environments: one first episode each")
  p.add_argument("--steps", type=int, default=1200,
                 help="policy steps of the rollout (an episode still running at the end is "
                      "reported as unfinished)")
  p.add_argument("--physics", default=None, choices=robot.PRESETS,
                 help="the rollout's physics preset (default: the run's own)")
  p.add_argument("--aligned-deg", type=float, default=30.0,
                 help="|g_h| at or below which the robot counts as turned to its target")
  p.add_argument("--scan", default="own",
                 help="the LiDAR scan the policy is shown: own (default), swapped (another "
                      "episode's, same family) or miss (every ray at the maximum range)")
  p.add_argument("--out", default=None, help="write the JSON here")
  args = p.parse_args(argv)
  check_args(args.family, args.envs, args.steps, args.aligned_deg, args.scan)
  if not os.path.isdir(args.run_dir):
    raise ValueError(f"run_dir={args.run_dir!r} is invalid: accepted values are existing run "
                     "directories")
  jax_cache.enable_from_env()
  report = dict(run_dir=args.run_dir, family=args.family, scan=args.scan,
                **measure(args.run_dir, args.family, args.envs, args.steps, args.physics,
                          args.aligned_deg, scan=args.scan),
                stamp=tables.script_stamp(argv))
  for name, g in report["groups"].items():
    print(f"{name}: n {g['n']}, fall {g['fall']}, success {g['success']}")
  for name, b in report["bands"].items():
    print(f"{name}: " + ", ".join(f"{k} {v}" for k, v in b.items()))
  tables.write_report(args.out, report)
  return report


if __name__ == "__main__":
  main()
