"""Summary of a training run's ``metrics.jsonl`` (what RESULTS.md quotes).

    python experiments/run_summary.py RUN_DIR [--window 30] [--bins STEPS]

Prints one JSON object: iterations and env steps; when the first iteration
(compiling) ended in the loop's clock and what it reported as compile time
(setup and reset included); training env steps/s per iteration (median,
min, max over iterations 2 on) and over the loop after the first iteration
(logging and checkpoints included); and episode-weighted tcr, fall and
success rates of the training episodes over the first and the last
``--window`` iterations. Pure reading: no JAX, no device.

A run continued with ``--resume`` has one loop per call, each with its own
clock and its own compiling first iteration (the line that carries
``first_iteration_includes_compile_s``). Such a run also gets ``calls``
(each call's figures as above), and its totals add the calls up:
``loop_wall_s`` is the sum of the loops' times, and the rates leave out
every call's first iteration.

``--bins STEPS`` adds ``bins``: the same episode-weighted rates per span of
STEPS env steps (with each span's iterations and median steps/s), so that a
shorter run can be set beside the same span of a longer one: learning at
matched env steps, not at each run's end.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from typing import Optional, Sequence


def _weighted(lines, key):
  with_eps = [l for l in lines if l.get("episodes") and l.get(key) is not None]
  n = sum(l["episodes"] for l in with_eps)
  return round(sum(l[key] * l["episodes"] for l in with_eps) / n, 4) if n else None


def split_calls(lines: Sequence[dict]) -> list:
  """The metrics lines of each training call, in order: a call starts at a
  line that reports its compile, or where the loop clock goes back."""
  calls = []
  for l in lines:
    if not calls or "first_iteration_includes_compile_s" in l or l["wall_s"] < calls[-1][-1]["wall_s"]:
      calls.append([])
    calls[-1].append(l)
  return calls


def _call_figures(call: Sequence[dict]) -> dict:
  first, last = call[0], call[-1]
  out = dict(iterations=[first["iteration"], last["iteration"]], env_steps=last["env_steps"],
             loop_wall_s=last["wall_s"], first_iteration_wall_s=first["wall_s"],
             first_iteration_includes_compile_s=first.get("first_iteration_includes_compile_s"))
  if len(call) > 1:
    out["steps_per_s_after_first"] = round((last["env_steps"] - first["env_steps"])
                                           / (last["wall_s"] - first["wall_s"]), 1)
  return out


def summarize(lines: Sequence[dict], window: int = 30) -> dict:
  if not lines:
    raise ValueError("lines=[] is invalid: accepted is a metrics.jsonl with at least one line")
  if not (isinstance(window, int) and window >= 1):
    raise ValueError(f"window={window!r} is invalid: accepted range is [1, inf)")
  calls = split_calls(lines)
  first, last = lines[0], lines[-1]
  rates = [l["steps_per_s"] for c in calls for l in c[1:]]
  out = dict(iterations=last["iteration"], env_steps=last["env_steps"],
             loop_wall_s=round(sum(c[-1]["wall_s"] for c in calls), 2),
             first_iteration_wall_s=first["wall_s"],
             first_iteration_includes_compile_s=first.get("first_iteration_includes_compile_s"))
  if rates:
    steps = sum(c[-1]["env_steps"] - c[0]["env_steps"] for c in calls)
    wall = sum(c[-1]["wall_s"] - c[0]["wall_s"] for c in calls)
    out.update(steps_per_s_median=round(statistics.median(rates), 1), steps_per_s_min=min(rates),
               steps_per_s_max=max(rates), steps_per_s_after_first=round(steps / wall, 1))
  if len(calls) > 1:
    out["calls"] = [_call_figures(c) for c in calls]
  for name, part in (("first", lines[:window]), ("last", lines[-window:])):
    out[f"{name}_{window}"] = {k: _weighted(part, f"episode/{k}") for k in ("tcr", "fall", "success")}
    out[f"{name}_{window}"]["episodes"] = sum(l.get("episodes") or 0 for l in part)
  return out


# ppo.gradient_metrics, the value loss, the KL from the acting policy and the
# learning rate, per iteration (means over its minibatches): in a span, their
# mean over its iterations, to 6 significant digits (a rate of 1e-5 too).
OPTIMISER_KEYS = ("grad_norm", "grad_norm_policy", "grad_norm_value", "grad_clipped", "v_loss",
                  "kl_mean", "learning_rate")
# The policy's std (Brax's loss metrics) and ppo.action_statistics (PMTG
# runs: pmtg.action_summary of the mean and the sampled actions), per
# iteration; binned as OPTIMISER_KEYS.
ACTION_KEYS = ("policy_dist_mean_std", "tg_intensity", "tg_intensity_sampled", "tg_walking_height",
               "tg_walking_height_sampled", "residual_abs", "residual_abs_sampled",
               "steer_abs", "steer_abs_sampled")


def by_env_steps(lines: Sequence[dict], bin_steps: int) -> list:
  """Episode-weighted tcr, fall and success of the training episodes per
  span (k * bin_steps, (k + 1) * bin_steps] of env steps (a line counts
  where its iteration ended: an iteration that ends on a span's last step
  collected its steps inside that span, not the next); spans no line ended
  in are left out. The median steps/s leaves out each call's compiling
  first iteration, as ``summarize`` does (None in a span that holds
  nothing else). Where the lines have them, the span's mean of
  ``OPTIMISER_KEYS`` and ``ACTION_KEYS`` too, and the episode-weighted
  task difficulty."""
  if not (isinstance(bin_steps, int) and bin_steps >= 1):
    raise ValueError(f"bin_steps={bin_steps!r} is invalid: accepted range is [1, inf)")
  firsts = {id(c[0]) for c in split_calls(lines)}
  groups = {}
  for l in lines:
    groups.setdefault(max(l["env_steps"] - 1, 0) // bin_steps, []).append(l)
  out = []
  for k in sorted(groups):
    part = groups[k]
    rates = [l["steps_per_s"] for l in part if id(l) not in firsts]
    row = dict(env_steps=[k * bin_steps, (k + 1) * bin_steps],
               iterations=[part[0]["iteration"], part[-1]["iteration"]],
               episodes=sum(l.get("episodes") or 0 for l in part),
               steps_per_s_median=round(statistics.median(rates), 1) if rates else None)
    row.update({k2: _weighted(part, f"episode/{k2}") for k2 in ("tcr", "fall", "success")})
    if any(l.get("episode/difficulty") is not None for l in part):  # the curriculum's climb
      row["difficulty"] = _weighted(part, "episode/difficulty")
    for k2 in OPTIMISER_KEYS + ACTION_KEYS:  # runs before these metrics existed lack them
      vals = [l[k2] for l in part if l.get(k2) is not None]
      if vals:
        row[k2] = float(f"{statistics.fmean(vals):.6g}")
    out.append(row)
  return out


def read_metrics(run_dir: str) -> list:
  """The lines of ``RUN_DIR/metrics.jsonl``, in order."""
  path = os.path.join(run_dir, "metrics.jsonl")
  if not os.path.exists(path):
    raise ValueError(f"run_dir={run_dir!r} is invalid: it holds no metrics.jsonl")
  with open(path) as f:
    return [json.loads(l) for l in f if l.strip()]


def main(argv: Optional[Sequence[str]] = None) -> dict:
  p = argparse.ArgumentParser(prog="python experiments/run_summary.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", help="a training run's output directory (mjx_loco.train --out DIR)")
  p.add_argument("--window", type=int, default=30, help="iterations averaged at each end")
  p.add_argument("--bins", type=int, default=None, metavar="STEPS",
                 help="also the rates per span of this many env steps (see above)")
  args = p.parse_args(argv)
  lines = read_metrics(args.run_dir)
  out = summarize(lines, args.window)
  if args.bins is not None:
    out["bins"] = by_env_steps(lines, args.bins)
  print(json.dumps(out, indent=1))
  return out


if __name__ == "__main__":
  main()
