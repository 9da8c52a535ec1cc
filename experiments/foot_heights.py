"""The paper's Figs. 5-6: foot heights of a trained policy on rugged terrain
and among obstacles, PMTG (the full policy) vs reactive where both runs exist.

    python experiments/foot_heights.py                 # runs/tables/gpu: full_seed0 (+ reactive_seed0)
    python experiments/foot_heights.py --smoke         # toy scale on CPU (trains the tiny full run if missing)
    python experiments/foot_heights.py --run experiments/results/gpu_fast_2026-12-14 --baseline

Reads the run directories of ``experiments/table3.py`` (``full_seed<k>``
and, if present, ``reactive_seed<k>`` in --runs-dir; ``tables.load_run``),
draws one rugged and one obstacles task (``rollout.evaluation_tasks``, key
--seed, at --difficulty) and runs each policy deterministically on both for
--seconds, recording every policy step the toes' heights above the terrain
under them (``NavEnv.foot_heights``, the quantity ``rollout``'s
``record=('foot_heights',)`` returns; FR, FL, RR, RL) until the episode ends
(success, fall, out of bounds, time limit). Both policies get the same
tasks; each runs in its own run's environment (training model) at the
evaluation physics (--eval-physics: paper = 1 kHz, run = the run's own).

``--run [LABEL=]DIR`` (repeatable) traces ANY run directories instead of
table3's (a ``python -m mjx_loco.train`` output, a committed results folder
holding ``policy/``, a table run: ``tables.load_any_run``), each a panel row
named LABEL (default: the folder's base name). ``--baseline`` adds the
open-loop PMTG trot (zero residuals, blind to the target) in the first
policy's environment on the same tasks: the gait the policy starts from.

Writes --out (PNG: one panel per policy and terrain, the four feet over
time, the outcome in the title) and the same path with .json: the traces,
outcomes and a stamp (revision, device, command, date).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from typing import Optional, Sequence

import numpy as np

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import tables  # noqa: E402

TERRAINS = ("rugged", "obstacles")
FEET = ("FR", "FL", "RR", "RL")
POLICY_ROWS = (("full", "PMTG (full)"), ("reactive", "reactive (no PMTG)"))
SMOKE_SECONDS = 0.1
OUTCOMES = ("success", "fall", "out_of_bounds", "timeout", "nonfinite")
BASELINE = "open-loop TG"


@dataclasses.dataclass(frozen=True)
class FootConfig:
  """What to trace; ValueError names the field, value and accepted range."""

  runs_dir: str = "runs/tables/gpu"
  out: str = "experiments/results/foot_heights_gpu.png"
  seed: int = 0
  seconds: float = 5.0
  difficulty: Optional[float] = None
  eval_physics: str = "paper"
  smoke: bool = False
  runs: tuple = ()          # ((label, run_dir), ...): traced instead of runs_dir's
  baseline: bool = False    # add the open-loop TG row

  def __post_init__(self):
    for name in ("runs_dir", "out"):
      if not (isinstance(getattr(self, name), str) and getattr(self, name)):
        raise tables._err(name, getattr(self, name), "a path")
    if not self.out.lower().endswith(".png"):
      raise tables._err("out", self.out, "a .png path")
    if not (tables._is_int(self.seed) and self.seed >= 0):
      raise tables._err("seed", self.seed, "range is integers in [0, inf)")
    if not (isinstance(self.seconds, (int, float)) and not isinstance(self.seconds, bool)
            and math.isfinite(self.seconds) and 0 < self.seconds <= 120):
      raise tables._err("seconds", self.seconds, "range is (0, 120] s")
    if self.difficulty is not None and not (isinstance(self.difficulty, (int, float))
                                            and 0.0 <= self.difficulty <= 1.0):
      raise tables._err("difficulty", self.difficulty, "range is [0, 1] (or None: the run's)")
    if self.eval_physics not in tables.EVAL_PHYSICS:
      raise tables._err("eval_physics", self.eval_physics, f"values are {tables.EVAL_PHYSICS}")
    if not (isinstance(self.runs, tuple)
            and all(isinstance(r, tuple) and len(r) == 2 and all(isinstance(x, str) and x
                                                               for x in r) for r in self.runs)):
      raise tables._err("runs", self.runs, "a tuple of (label, run directory) string pairs")
    labels = [label for label, _ in self.runs]
    if len(set(labels)) != len(labels) or BASELINE in labels:
      raise tables._err("runs", self.runs, f"distinct labels, none of them {BASELINE!r}")
    for _, path in self.runs:
      if not os.path.isdir(path):
        raise tables._err("runs", self.runs, f"existing run directories ({path!r} is not one)")
    if self.runs and self.smoke:
      raise tables._err("runs", self.runs, "() with smoke=True (the toy run is table3's)")
    if not isinstance(self.baseline, bool):
      raise tables._err("baseline", self.baseline, "True or False")


_TRACE_CACHE: dict = {}


def _make_trace(env, policy, num_steps: int):
  import jax
  from mjx_loco import rollout

  def run(params, key, tasks):
    n = tasks.family.shape[0]
    k_reset, k_act = jax.random.split(key)
    state = env.reset_from_tasks(tasks, jax.random.split(k_reset, n))

    def body(state, k):
      feet = env.foot_heights(state)   # at the state this step's action is chosen in
      action = rollout.act(policy, params, state.obs, k, True)
      nstate = env.step_batch(state, action)
      out = {"feet": feet, "done": nstate.done}
      out.update({m: nstate.metrics[m] for m in ("tcr",) + OUTCOMES})
      return nstate, out

    return jax.lax.scan(body, state, jax.random.split(k_act, num_steps))[1]

  return jax.jit(run)


def trace(env, policy, params, tasks, key, num_steps: int) -> list:
  """Per task: foot heights (T, 4) up to and including the step the episode
  ended in (or num_steps), outcome and tcr."""
  import jax
  cache_key = (env.config, policy, int(num_steps))
  if cache_key not in _TRACE_CACHE:
    _TRACE_CACHE[cache_key] = _make_trace(env, policy, int(num_steps))
  out = jax.device_get(_TRACE_CACHE[cache_key](params, key, tasks))
  return [episode_trace({k: np.asarray(v)[:, i] for k, v in out.items()})
          for i in range(np.asarray(out["done"]).shape[1])]


def episode_trace(out: dict) -> dict:
  """One environment's scan outputs (time-major) -> its episode (pure)."""
  done = np.asarray(out["done"]) > 0
  ended = np.nonzero(done)[0]
  steps = int(ended[0]) + 1 if ended.size else len(done)
  outcome = "running"
  tcr = None
  if ended.size:
    t = ended[0]
    outcome = next((m for m in OUTCOMES if out[m][t] > 0), "done")
    tcr = float(out["tcr"][t])
  return {"foot_heights": np.asarray(out["feet"])[:steps].tolist(), "steps": steps,
          "outcome": outcome, "tcr": tcr}


def plot(traces: dict, dt: float, path: str, title: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  names = list(traces)
  fig, axes = plt.subplots(len(names), len(TERRAINS), figsize=(6 * len(TERRAINS),
                                                               2.8 * len(names) + 0.6),
                           squeeze=False, sharey=True)
  for i, name in enumerate(names):
    for j, ter in enumerate(TERRAINS):
      tr = traces[name][ter]
      h = np.asarray(tr["foot_heights"])
      t = np.arange(len(h)) * dt
      ax = axes[i, j]
      for k, foot in enumerate(FEET):
        ax.plot(t, h[:, k], lw=1.2, label=foot)
      end = tr["outcome"] + ("" if tr["tcr"] is None else f", tcr {tr['tcr']:.2f}")
      ax.set_title(f"{name} on {ter}: {tr['steps']} steps ({end})", fontsize=9)
      ax.set_xlabel("time (s)")
      ax.grid(alpha=0.3)
      if j == 0:
        ax.set_ylabel("toe height above terrain (m)")
  axes[0, -1].legend(loc="upper right", fontsize=8, ncol=4)
  fig.suptitle(title, fontsize=10)
  fig.tight_layout()
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  fig.savefig(path, dpi=120)
  plt.close(fig)


def _ensure_smoke_run(fc: FootConfig) -> None:
  """--smoke: train (or reuse) the tiny full run, as table3.py --smoke would."""
  exp = tables.ExperimentConfig(table="foot_heights", rows=(tables.Row("full", "full"),),
                                preset="cpu", seeds=(fc.seed,), runs_dir=fc.runs_dir,
                                out=os.path.dirname(os.path.abspath(fc.out)), smoke=True,
                                eval_physics="run", per_scene=tables.SMOKE_PER_SCENE)
  tables.plan(exp)
  tables.train_row_seed(exp, exp.rows[0], fc.seed, verbose=False)


def run(fc: FootConfig, argv: Sequence[str] = ()) -> dict:
  import jax
  from mjx_loco import robot, rollout
  from mjx_loco.env import NavEnv
  loaded = {}
  if fc.runs:
    for label, path in fc.runs:
      loaded[label] = (path,) + tables.load_any_run(path)
  else:
    full_dir = os.path.join(fc.runs_dir, f"full_seed{fc.seed}")
    if fc.smoke:
      _ensure_smoke_run(fc)
    if not os.path.isdir(os.path.join(full_dir, "policy")):
      raise ValueError(f"runs_dir={fc.runs_dir!r} is invalid: no trained full run in "
                       f"{full_dir} (accepted: a --runs-dir of experiments/table3.py; run it "
                       "first, or name run directories with --run)")
    for row_id, label in POLICY_ROWS:
      path = os.path.join(fc.runs_dir, f"{row_id}_seed{fc.seed}")
      if os.path.isdir(os.path.join(path, "policy")):
        loaded[label] = (path,) + tables.load_run(path)
  envs = {}
  for label, (path, run_, params, manifest) in loaded.items():
    cfg = run_.cfg.env
    if fc.eval_physics == "paper":
      cfg = dataclasses.replace(cfg, physics=robot.physics_preset("paper"))
    envs[label] = run_.env if cfg == run_.env.config else NavEnv(cfg)
  first_env = next(iter(envs.values()))
  for label, env in envs.items():   # every row is traced on the first run's tasks
    if env.config.grid != first_env.config.grid:
      raise ValueError(f"runs={fc.runs!r} is invalid: {loaded[label][0]!r} has the terrain grid "
                       f"{env.config.grid}, the first run {first_env.config.grid}; accepted: "
                       "runs of one grid (one preset), traced on the same tasks")
  tasks, _ = rollout.evaluation_tasks(first_env, jax.random.PRNGKey(fc.seed), 1,
                                      families=list(TERRAINS), difficulty=fc.difficulty)
  # (label, env, policy, params, run_dir, manifest) per traced row
  rows = [(label, envs[label], run_.policy, params, path, manifest)
          for label, (path, run_, params, manifest) in loaded.items()]
  if fc.baseline:
    rows.append((BASELINE, first_env) + rollout.open_loop_policy(first_env) + (None, None))
  traces, runs = {}, {}
  for label, env, policy, params, path, manifest in rows:
    n = max(1, int(round(fc.seconds / env.config.control_dt)))
    eps = trace(env, policy, params, tasks, jax.random.PRNGKey(fc.seed), n)
    traces[label] = dict(zip(TERRAINS, eps))
    runs[label] = {"run_dir": path, "manifest": manifest,
                   "physics_hz": round(1 / env.config.physics.physics_dt)}
  dt = first_env.config.control_dt
  # every traced row, the baseline too, named in the title
  title = ("Foot heights (toe above terrain): " + " vs ".join(traces)
           + (" (smoke: toy run)" if fc.smoke else ""))
  plot(traces, dt, fc.out, title)
  result = {"title": title, "traces": traces, "runs": runs, "terrains": list(TERRAINS),
            "feet": list(FEET),
            "dt": dt, "config": dataclasses.asdict(fc),
            "stamp": {"revision": tables.git_revision(), "device_kind": tables.device_kind(),
                      "command": list(sys.argv), "argv": list(argv), "date": tables._now()}}
  tables._write_json(os.path.splitext(fc.out)[0] + ".json", result)
  return result


def make_parser():
  p = tables._Parser(prog="python experiments/foot_heights.py", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--runs-dir", default=None,
                 help="run directories of table3.py (default runs/tables/PRESET; --smoke: "
                      "runs/tables/smoke)")
  p.add_argument("--preset", default=None,
                 help="gpu or cpu: only picks the default --runs-dir, --out and "
                      "--eval-physics (default gpu; --smoke: cpu)")
  p.add_argument("--seed", type=int, default=0,
                 help="which training seed's runs (full_seedN, reactive_seedN) and the task key")
  p.add_argument("--seconds", type=float, default=None,
                 help=f"trace length (s) unless the episode ends first (default 5; --smoke: "
                      f"{SMOKE_SECONDS})")
  p.add_argument("--difficulty", type=float, default=None,
                 help="difficulty of the rugged and obstacles tasks in [0, 1] (default: the "
                      "run's terrain difficulty)")
  p.add_argument("--eval-physics", default=None,
                 help="paper (1 kHz) or run (the run's own physics); default paper with "
                      "--preset gpu, run with cpu")
  p.add_argument("--out", default=None,
                 help="PNG to write (a .json of the traces beside it; default "
                      "experiments/results/foot_heights_PRESET.png; --smoke: "
                      "runs/tables/smoke/foot_heights.png)")
  p.add_argument("--run", action="append", default=[], metavar="[LABEL=]DIR",
                 help="trace this run directory instead of --runs-dir's table3 runs (a "
                      "mjx_loco.train --out DIR, a committed results folder holding policy/, a "
                      "table run); repeatable; LABEL names its panel row (default: the "
                      "folder's base name)")
  p.add_argument("--baseline", action="store_true",
                 help="add the open-loop TG (zero residuals) in the first policy's "
                      "environment on the same tasks")
  p.add_argument("--smoke", action="store_true",
                 help="toy scale on CPU: the tiny full run of table3.py --smoke (trained if "
                      f"missing), a {SMOKE_SECONDS} s trace")
  return p


def config_from_args(args) -> FootConfig:
  preset = args.preset if args.preset is not None else ("cpu" if args.smoke else "gpu")
  if preset not in tables.PRESETS:
    raise tables._err("preset", preset, f"values are {tables.PRESETS}")
  if args.smoke and preset != "cpu":
    raise tables._err("preset", preset, "'cpu' with smoke=True (the toy run is a CPU run)")
  tag = "smoke" if args.smoke else preset
  return FootConfig(
      runs_dir=args.runs_dir or os.path.join("runs", "tables", tag),
      out=args.out or (os.path.join("runs", "tables", "smoke", "foot_heights.png") if args.smoke
                       else os.path.join("experiments", "results", f"foot_heights_{preset}.png")),
      seed=args.seed,
      seconds=args.seconds if args.seconds is not None else (SMOKE_SECONDS if args.smoke
                                                             else 5.0),
      difficulty=args.difficulty,
      eval_physics=args.eval_physics or ("paper" if preset == "gpu" else "run"),
      smoke=bool(args.smoke), runs=tuple(_parse_run(r) for r in args.run),
      baseline=bool(args.baseline))


def _parse_run(text: str) -> tuple:
  """'LABEL=DIR' or 'DIR' (label: the folder's base name)."""
  label, sep, path = text.partition("=")
  if not sep:
    label, path = os.path.basename(os.path.normpath(text)), text
  return label.strip(), path


def main(argv: Optional[Sequence[str]] = None) -> dict:
  argv = list(sys.argv[1:] if argv is None else argv)
  fc = config_from_args(make_parser().parse_args(argv))
  from mjx_loco import jax_cache
  jax_cache.enable_from_env()
  return run(fc, argv)


if __name__ == "__main__":
  main()
