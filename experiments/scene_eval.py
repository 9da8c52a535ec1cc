"""Zero-shot evaluation of trained runs on the 8 held-out scenes.

    python experiments/scene_eval.py RUN_DIR [RUN_DIR ...] --per-scene 32 --out DIR
    python experiments/scene_eval.py experiments/results/gpu_fast_2026-12-14 --baseline

What the tables do for the runs they train (``experiments/tables.py``:
``rollout.evaluate`` with one episode per environment, deterministic actions,
the scene tasks and evaluation key ``tables.EVAL_SEED`` of every table, the
evaluation model variant in which dynamic_env's people walk, the paper's
1 kHz physics unless ``--eval-physics run``), for ANY run directory holding
an exported policy or a checkpoint (``train.load_policy``): a run trained
by ``python -m mjx_loco.train`` elsewhere, one committed under
``experiments/results/``, or a table run (rebuilt from its manifest; on
the table's preset, step cap and physics it gives the table's episodes).
The scenes are sized for each run's terrain grid (``render.scene_config_for``),
so runs of different presets get different scene sizes: compare rows of
one preset.

With one run per row there is no spread over training seeds: the +- of
``table.md`` is the standard deviation over the row's episodes (the tables'
+- is over seeds). ``--baseline`` adds the open-loop PMTG trot (blind to
the target, zero residuals) of the first run's environment on the same
tasks.

Writes in ``--out``: ``table.md`` (tcr per scene and the 8-scene mean, the
outcome rates, evaluation wall time per row), ``results.json`` (every
episode's metrics per row and scene, the summaries, and a stamp: revision,
device, command, date).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Optional, Sequence


if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import tables  # noqa: E402

EVAL_PHYSICS = ("paper", "run")
BASELINE = "open-loop TG"


def summarize(episodes: dict) -> dict:
  """Per summary field: {scene: summarize_metric, 'mean': over the 8 scenes}."""
  return {f: tables.summarize_row([episodes], f) for f in tables.SUMMARY_FIELDS}


def evaluate_dirs(run_dirs: Sequence[str], per_scene: int, eval_physics: str = "paper",
                  baseline: bool = False, max_steps: Optional[int] = None,
                  verbose: bool = True) -> dict:
  """{row name: {"episodes", "summary", "eval_wall_s", "max_steps", ...}} per run
  directory (the row name is the directory's base name), plus the baseline."""
  import jax
  from mjx_loco import rollout, scenes
  from mjx_loco.env import NavEnv
  if eval_physics not in EVAL_PHYSICS:
    raise ValueError(f"eval_physics={eval_physics!r} is invalid: accepted values are "
                     f"{EVAL_PHYSICS}")
  if not (isinstance(per_scene, int) and per_scene >= 1):
    raise ValueError(f"per_scene={per_scene!r} is invalid: accepted range is [1, inf)")
  if max_steps is not None and not (isinstance(max_steps, int) and max_steps >= 1):
    raise ValueError(f"max_steps={max_steps!r} is invalid: accepted range is [1, inf) or None")
  if not run_dirs:
    raise ValueError("run_dirs=[] is invalid: accepted is one or more run directories")
  names = [os.path.basename(os.path.normpath(d)) for d in run_dirs]
  if len(set(names)) != len(names):
    raise ValueError(f"run_dirs={list(run_dirs)!r} is invalid: their base names (the row "
                     "names) must differ")
  rows = {}
  key = jax.random.PRNGKey(tables.EVAL_SEED)
  first_env = None
  for name, path in zip(names, run_dirs):
    run, params, _ = tables.load_any_run(path)
    ecfg = tables.scene_env_config(run.cfg, eval_physics)
    tasks, labels, note, routes = tables.scene_tasks(ecfg.terrain, per_scene)
    env = NavEnv(ecfg)
    cap = scenes.max_episode_steps(ecfg, tasks, routes)
    cap = cap if max_steps is None else min(cap, max_steps)
    first_env = first_env or (env, tasks, labels, note, cap, routes)
    t0 = time.perf_counter()
    res = rollout.evaluate(env, run.policy, params, key, tasks=tasks, labels=labels,
                           max_steps=cap, route_lengths=routes, verbose=False)
    wall = time.perf_counter() - t0
    rows[name] = _row(res, wall, cap, note, ecfg, path)
    if verbose:
      _print_row(name, rows[name])
  if baseline:
    env, tasks, labels, note, cap, routes = first_env
    tg, tg_params = rollout.open_loop_policy(env)
    t0 = time.perf_counter()
    res = rollout.evaluate(env, tg, tg_params, key, tasks=tasks, labels=labels,
                           max_steps=cap, route_lengths=routes, verbose=False)
    rows[BASELINE] = _row(res, time.perf_counter() - t0, cap, note, env.config, names[0])
    if verbose:
      _print_row(BASELINE, rows[BASELINE])
  return rows


def _row(res, wall, cap, note, ecfg, path) -> dict:
  episodes = tables.episodes_by_scene(res)
  return {"run_dir": path, "episodes": episodes, "summary": summarize(episodes),
          "eval_wall_s": round(wall, 2), "max_steps": int(cap), "scene_note": note,
          "physics": dataclasses.asdict(ecfg.physics)}


def _print_row(name, row):
  tcr = row["summary"]["tcr"]
  print(f"{name}: tcr " + ", ".join(f"{s} {tcr[s]['mean']:.3f}" for s in tables.SCENES)
        + f"; mean {tcr['mean']['mean']:.3f} ({row['eval_wall_s']:.1f} s)", flush=True)


def markdown(rows: dict) -> str:
  """tcr mean +- std over episodes per scene, then each row's outcome rates."""
  cols = tables.COLUMNS
  lines = ["| policy | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
  for name, row in rows.items():
    tcr = row["summary"]["tcr"]
    lines.append(f"| {name} | " + " | ".join(
        f"{tcr[c]['mean']:.2f} ± {tcr[c]['std_episodes']:.2f}" for c in cols) + " |")
  lines.append("")
  lines.append("± is the standard deviation over the row's episodes (one run per row). "
               "Outcomes over all 8 scenes:")
  lines.append("")
  for name, row in rows.items():
    s = row["summary"]
    n = s["tcr"]["mean"]["n_episodes"]
    lines.append(f"- {name}: {n} episodes, success {s['success']['mean']['mean']:.0%}, "
                 f"fall {s['fall']['mean']['mean']:.0%} (by test: " + ", ".join(
                     f"{c} {s[f'fall_{c}']['mean']['mean']:.0%}" for c in tables.FALL_CAUSES)
                 + "), timeout "
                 f"{s['timeout']['mean']['mean']:.0%}, mean |a_t - a_t-1| "
                 f"{s['mean_abs_action_change']['mean']['mean']:.4f}; evaluation "
                 f"{row['eval_wall_s']:.0f} s (compile included), episodes capped at "
                 f"{row['max_steps']} steps")
  return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> dict:
  from mjx_loco import jax_cache
  p = argparse.ArgumentParser(prog="python experiments/scene_eval.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dirs", nargs="+",
                 help="trained runs (mjx_loco.train --out DIR, or a committed results folder "
                      "holding policy/); each is a row named by its folder's base name")
  p.add_argument("--per-scene", type=int, default=32,
                 help="episodes (environments) per scene, one episode each (default 32)")
  p.add_argument("--eval-physics", default="paper",
                 help="paper: the paper's 1 kHz physics (default); run: each run's own")
  p.add_argument("--max-steps", type=int, default=None,
                 help="cap on the episode length in policy steps (default: the scenes' own "
                      "time limits)")
  p.add_argument("--baseline", action="store_true",
                 help="add the open-loop TG on the same tasks (the first run's environment)")
  p.add_argument("--out", default="experiments/results/scene_eval",
                 help="output folder (table.md, results.json)")
  args = p.parse_args(argv)
  for d in args.run_dirs:
    if not os.path.isdir(d):
      raise ValueError(f"run_dirs={d!r} is invalid: accepted is an existing run directory")
  jax_cache.enable_from_env()
  rows = evaluate_dirs(args.run_dirs, args.per_scene, args.eval_physics, args.baseline,
                       args.max_steps)
  os.makedirs(args.out, exist_ok=True)
  stamp = {"revision": tables.git_revision(), "device_kind": tables.device_kind(),
           "command": list(sys.argv), "argv": list(argv if argv is not None else sys.argv[1:]),
           "date": tables._now(), "per_scene": args.per_scene,
           "eval_physics": args.eval_physics, "eval_seed": tables.EVAL_SEED}
  report = {"rows": rows, "stamp": stamp}
  with open(os.path.join(args.out, "results.json"), "w") as f:
    json.dump(report, f)
  text = (f"# Zero-shot on the 8 held-out scenes\n\nRevision {stamp['revision']}, "
          f"{stamp['device_kind']}, {stamp['date']}; {args.per_scene} episodes per scene, "
          f"deterministic actions, {args.eval_physics} physics.\n\n    "
          + " ".join(["python", "experiments/scene_eval.py"] + list(stamp["argv"]))
          + "\n\n" + markdown(rows))
  with open(os.path.join(args.out, "table.md"), "w") as f:
    f.write(text)
  print(text, flush=True)
  return report


if __name__ == "__main__":
  main()
