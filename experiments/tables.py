"""Shared library of the zero-shot tables (issue 8: the paper's Tables II and III).

A table is a list of ``Row``s: a display name and the ``make_config``
arguments of its policy (variant, training families). For every row and
training seed one run is trained with ``mjx_loco.train.train`` into
``RUNS_DIR/<row id>_seed<k>``, where the row id depends on the
``make_config`` arguments only (``full``, ``reactive``, ``single_family-flat``,
...), never on the table: Table III's "full" row and Table II's "multi-task"
row are the same runs, trained once. A run directory that already holds a
finished run of the same configuration is reused as it is; an unfinished one
(killed, or ended by its ``--minutes`` budget) is resumed (``train(...,
resume=)``); one written with another configuration is refused (ValueError,
before anything compiles).

Every trained policy is evaluated zero-shot on the 8 held-out scenes
(``mjx_loco.scenes.SCENES``) with ``rollout.evaluate(..., tasks=, labels=)``:
one episode per environment, ``per_scene`` episodes per scene, deterministic
actions (the Gaussian's mean), the same scene tasks and evaluation key for
every row and seed. The evaluation environment is the run's environment in
the evaluation model variant (``model_variant='eval'``: dynamic_env's people
walk), with ``eval_physics='paper'`` at the paper's 1 kHz physics
(``robot.physics_preset('paper')``, same 100 Hz policy), with 'run' at the
run's own physics, and with the terrain's training-only fields (family
weights and schedule: they only decide which tasks training draws) set to
the preset's, so that every row's policy runs in one compiled evaluation per
network architecture and PMTG mode. ``--train-physics fast`` trains every
run at 500 Hz physics (the same 100 Hz policy; issue 8 allows the faster
preset for training while evaluation stays at the paper's 1 kHz). Scene
sizes come from ``render.scene_config_for`` (narrowed offices on small
grids). Evaluation
results are kept in the run directory (``scene_eval/<hash>.json``, keyed by
the evaluation environment, scene config, episode count, step cap, key and
the policy's iteration) and reused; delete it to recompute.

Aggregation, per (row, scene): tcr mean over seeds of each seed's
per-episode mean; ``tcr_std_seeds`` is the standard deviation (ddof=0) of
those per-seed means (the +- of the tables; 0 with one seed);
``tcr_std_episodes`` the standard deviation over every episode of every
seed. The 'mean' column averages the 8 scenes per seed first.

Outputs in ``out``: ``table.md`` (markdown, rows x 8 scenes + mean; Table
III adds action smoothness and the PMTG-vs-reactive improvement),
``heatmap.png`` (the paper's style: a white-to-gray cell per tcr, the value
+- std written in it, the best of each column bold) and ``results.json``
(every episode's metrics per row, seed and scene; the summary; a stamp with
the git revision -- ``MJX_LOCO_REV`` overrides ``git rev-parse --short
HEAD`` --, seeds, device kind, command line, date, and training wall
seconds per row).

Training calls pass ``evaluate=False`` to ``train.train`` (its own
evaluation on the training families, before and after, would be repeated
by every chained ``--minutes`` call); the tables' evaluation is the scenes'.
Each run directory also gets ``experiment_run.json`` (the arguments that
rebuild its config: ``load_run``) and ``train_calls.jsonl`` (one line per
training call: wall seconds, iterations before and after, revision).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import math
import os
import subprocess
import sys
import time
from typing import Optional, Sequence

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The held-out scenes (mjx_loco.scenes.SCENES, without importing jax here).
SCENES = ("maze", "mountain", "office_1", "office_2", "dynamic_env", "forest", "cliff",
          "continuous")
PRESETS = ("cpu", "gpu")
EVAL_PHYSICS = ("paper", "run")
VARIANTS = ("full", "reactive", "blind", "sequential", "single_family", "curriculum")
EVAL_SEED = 0          # scene tasks and evaluation key: the same for every row and seed
# The fall tests (mjx_loco.env.FALL_CAUSES, without importing jax here; a
# test checks they agree): each episode stores which of them fired.
FALL_CAUSES = ("trunk", "tilt", "height", "shin", "obstacle")
EPISODE_FIELDS = ("tcr", "success", "fall", "timeout", "out_of_bounds", "nonfinite", "length",
                  "mean_abs_action_change", "final_goal_distance") + tuple(
                      f"fall_{c}" for c in FALL_CAUSES)

# Smoke (toy scale on CPU): tests/test_train.py's tiny run -- 4 envs, 8-step
# unrolls, 2 minibatches, 1 epoch, 10-step episodes -- for 2 iterations.
SMOKE_ENVS = 4
SMOKE_UNROLL = 8
SMOKE_ITERATIONS = 2
SMOKE_EPISODE_STEPS = 10
SMOKE_PER_SCENE = 2
SMOKE_MAX_STEPS = 10
SMOKE_SEEDS = (0,)


def _err(field: str, value, accepted: str) -> ValueError:
  return ValueError(f"{field}={value!r} is invalid: accepted {accepted}")


def _is_int(v) -> bool:
  return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


# ----------------------------------------------------------------------------
# Rows and the experiment


@dataclasses.dataclass(frozen=True)
class Row:
  """One table row: a display ``name`` and its policy's ``make_config``
  arguments (``variant``, ``families``)."""

  name: str
  variant: str = "full"
  families: Optional[tuple] = None

  def __post_init__(self):
    from mjx_loco import terrain
    if not (isinstance(self.name, str) and self.name.strip()):
      raise _err("name", self.name, "a non-empty string")
    if self.variant not in VARIANTS:
      raise _err("variant", self.variant, f"values are {VARIANTS}")
    if self.families is not None:
      fams = tuple(self.families)
      if not fams or any(f not in terrain.FAMILIES for f in fams):
        raise _err("families", self.families, f"a non-empty tuple of {terrain.FAMILIES}")
      object.__setattr__(self, "families", fams)
    if self.variant == "single_family" and (self.families is None or len(self.families) != 1):
      raise _err("families", self.families, "exactly one family for variant='single_family'")

  @property
  def run_id(self) -> str:
    """Table-independent: the same policy configuration, the same runs."""
    return self.variant if not self.families else f"{self.variant}-{'+'.join(self.families)}"

  def make_config_args(self) -> dict:
    return {"variant": self.variant, "families": self.families}


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
  """A table run (module doc); ValueError names the field, value and range."""

  table: str
  rows: tuple
  preset: str = "gpu"
  seeds: tuple = (0, 1, 2)
  steps: Optional[int] = None
  envs: Optional[int] = None
  minutes: Optional[float] = None
  per_scene: int = 200
  max_steps: Optional[int] = None
  eval_physics: str = "paper"
  # Training physics (robot.PRESETS); None: the preset's. ``fast`` trains at
  # 500 Hz, half the physics steps of the paper's 1 kHz; evaluation keeps
  # eval_physics.
  train_physics: Optional[str] = None
  runs_dir: str = "runs/tables/gpu"
  out: str = "experiments/results/table_gpu"
  smoke: bool = False
  train_only: bool = False

  def __post_init__(self):
    if not (isinstance(self.table, str) and self.table):
      raise _err("table", self.table, "a non-empty string")
    rows = tuple(self.rows)
    if not rows or not all(isinstance(r, Row) for r in rows):
      raise _err("rows", self.rows, "a non-empty tuple of Row")
    ids = [r.run_id for r in rows]
    if len(set(ids)) != len(ids) or len({r.name for r in rows}) != len(rows):
      raise _err("rows", [r.name for r in rows], "rows with distinct names and configurations")
    object.__setattr__(self, "rows", rows)
    if self.preset not in PRESETS:
      raise _err("preset", self.preset, f"values are {PRESETS}")
    if self.smoke and self.preset != "cpu":
      raise _err("preset", self.preset, "'cpu' with smoke=True (the toy run is a CPU run)")
    seeds = tuple(self.seeds)
    if not seeds or not all(_is_int(s) and s >= 0 for s in seeds) or len(set(seeds)) != len(seeds):
      raise _err("seeds", self.seeds, "range is distinct integers in [0, inf), at least one")
    object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
    for name in ("steps", "envs", "max_steps"):
      v = getattr(self, name)
      if v is not None and not (_is_int(v) and v >= 1):
        raise _err(name, v, "range is integers in [1, inf) (or None: the preset's)")
    if self.minutes is not None and not (isinstance(self.minutes, (int, float))
                                         and not isinstance(self.minutes, bool)
                                         and math.isfinite(self.minutes) and self.minutes > 0):
      raise _err("minutes", self.minutes, "range is (0, inf) minutes (or None: no budget)")
    if not (_is_int(self.per_scene) and 1 <= self.per_scene <= 100_000):
      raise _err("per_scene", self.per_scene, "range is integers in [1, 100000]")
    if self.eval_physics not in EVAL_PHYSICS:
      raise _err("eval_physics", self.eval_physics, f"values are {EVAL_PHYSICS}")
    from mjx_loco import robot
    if self.train_physics is not None and self.train_physics not in robot.PRESETS:
      raise _err("train_physics", self.train_physics, f"values are None, {robot.PRESETS}")
    for name in ("runs_dir", "out"):
      v = getattr(self, name)
      if not (isinstance(v, str) and v):
        raise _err(name, v, "a directory path")
    for name in ("smoke", "train_only"):
      if not isinstance(getattr(self, name), bool):
        raise _err(name, getattr(self, name), "True or False")

  def to_json(self) -> dict:
    d = dataclasses.asdict(self)
    d["rows"] = [dict(dataclasses.asdict(r), run_id=r.run_id) for r in self.rows]
    return d


def run_config(preset: str, row: Row, seed: int, steps: Optional[int] = None,
               envs: Optional[int] = None, smoke: bool = False,
               physics: Optional[str] = None):
  """The ``TrainConfig`` of one (row, seed): ``make_config(preset, variant,
  envs, steps, seed, families, physics=)``; smoke: the tiny CPU run (module
  constants)."""
  from mjx_loco import train
  args = row.make_config_args()
  if smoke:
    cfg = train.make_config("cpu", args["variant"], num_envs=envs or SMOKE_ENVS,
                            num_timesteps=steps or (envs or SMOKE_ENVS) * SMOKE_UNROLL *
                            SMOKE_ITERATIONS,
                            seed=seed, families=args["families"], checkpoint_every=2,
                            physics=physics, unroll_length=SMOKE_UNROLL, num_minibatches=2,
                            num_updates_per_batch=1)
    env = dataclasses.replace(cfg.env, max_episode_steps=SMOKE_EPISODE_STEPS)
    return dataclasses.replace(cfg, env=env, eval_envs_per_family=2)
  return train.make_config(preset, args["variant"], envs, steps, seed, args["families"],
                           physics=physics)


def run_dir(exp: ExperimentConfig, row: Row, seed: int) -> str:
  return os.path.join(exp.runs_dir, f"{row.run_id}_seed{seed}")


def exp_run_config(exp: ExperimentConfig, row: Row, seed: int):
  return run_config(exp.preset, row, seed, exp.steps, exp.envs, exp.smoke, exp.train_physics)


# ----------------------------------------------------------------------------
# Run directories: new, unfinished or finished


RUN_MANIFEST = "experiment_run.json"
TRAIN_LEDGER = "train_calls.jsonl"


def _latest(directory: str) -> Optional[int]:
  from mjx_loco import checkpoint
  return checkpoint.latest_step(directory) if os.path.isdir(directory) else None


def run_status(path: str, cfg) -> str:
  """'new' (no checkpoint), 'unfinished' (fewer iterations than the config,
  or no exported policy at the last one) or 'finished'; ValueError when the
  directory holds a run of another configuration."""
  from mjx_loco import checkpoint
  ckpt = os.path.join(path, "checkpoints")
  step = _latest(ckpt)
  if step is None:
    return "new"
  meta = checkpoint.load_meta(ckpt)
  if checkpoint.config_fingerprint(meta["config"]) != checkpoint.config_fingerprint(cfg.to_json()):
    raise ValueError(f"runs_dir={os.path.dirname(path)!r} is invalid: {path} holds a run of "
                     "another configuration (accepted: a directory whose runs were trained "
                     "with the same preset, --steps, --envs and --smoke; pick another "
                     "--runs-dir)")
  if int(meta["iteration"]) < cfg.num_iterations:
    return "unfinished"
  return "finished" if _latest(os.path.join(path, "policy")) == int(meta["iteration"]) \
      else "unfinished"


def _ledger(path: str) -> list:
  f = os.path.join(path, TRAIN_LEDGER)
  if not os.path.exists(f):
    return []
  with open(f) as fh:
    return [json.loads(line) for line in fh if line.strip()]


def _write_manifest(path: str, exp: ExperimentConfig, row: Row, seed: int) -> None:
  os.makedirs(path, exist_ok=True)
  manifest = {"row": row.make_config_args(), "run_id": row.run_id, "preset": exp.preset,
              "seed": seed, "steps": exp.steps, "envs": exp.envs, "smoke": exp.smoke,
              "train_physics": exp.train_physics}
  with open(os.path.join(path, RUN_MANIFEST), "w") as f:
    json.dump(manifest, f, indent=1)


def load_run(path: str):
  """(Run, params, manifest) of a run directory written by these scripts."""
  from mjx_loco import train
  f = os.path.join(path, RUN_MANIFEST)
  if not os.path.exists(f):
    raise ValueError(f"run_dir={path!r} is invalid: no {RUN_MANIFEST} (accepted: a run "
                     "directory written by experiments/table2.py or table3.py)")
  with open(f) as fh:
    m = json.load(fh)
  row = Row(m["run_id"], m["row"]["variant"], m["row"]["families"])
  cfg = run_config(m["preset"], row, m["seed"], m["steps"], m["envs"], m["smoke"],
                   m.get("train_physics"))
  run, params = train.load_policy(path, cfg)
  return run, params, m


def load_any_run(path: str):
  """(Run, params, manifest or None) of ANY run directory holding an exported
  policy or a checkpoint: a table run is rebuilt from its manifest (its
  config is not ``make_config``'s alone), any other (``python -m
  mjx_loco.train --out DIR``, a committed results folder) from its recipe
  (``train.load_policy``)."""
  from mjx_loco import train
  if os.path.exists(os.path.join(path, RUN_MANIFEST)):
    return load_run(path)
  run, params = train.load_policy(path)
  return run, params, None


def plan(exp: ExperimentConfig) -> dict:
  """(row id, seed) -> status for every run; raises before anything compiles."""
  return {(r.run_id, s): run_status(run_dir(exp, r, s), exp_run_config(exp, r, s))
          for r in exp.rows for s in exp.seeds}


def train_row_seed(exp: ExperimentConfig, row: Row, seed: int, verbose: bool = True) -> dict:
  """Train, resume or reuse one run (module doc); returns what was done."""
  from mjx_loco import train
  cfg = exp_run_config(exp, row, seed)
  path = run_dir(exp, row, seed)
  status = run_status(path, cfg)
  info = {"run_dir": path, "status_before": status}
  if status == "finished":
    info.update(action="reused", train_wall_s_this_call=0.0)
  else:
    _write_manifest(path, exp, row, seed)
    if verbose:
      print(f"[{exp.table}] {'resume' if status == 'unfinished' else 'train'} {row.run_id} "
            f"seed {seed}: {cfg.ppo.num_envs} envs, {cfg.num_timesteps:,} steps -> {path}",
            flush=True)
    t0 = time.perf_counter()
    # 'new': no checkpoint, so whatever a run killed before its first one
    # left (metrics, events) is replaced
    summary = train.train(cfg, path, resume=path if status == "unfinished" else None,
                          progress=verbose and not exp.smoke, evaluate=False,
                          max_minutes=exp.minutes, overwrite=status == "new")
    wall = time.perf_counter() - t0
    before = _ledger(path)
    line = {"date": _now(), "wall_s": round(wall, 2), "from_status": status,
            "iterations": int(summary["iterations"]), "num_iterations": cfg.num_iterations,
            "stopped_early": summary.get("stopped_early"), "revision": git_revision(),
            "device_kind": device_kind(), "command": list(sys.argv)}
    with open(os.path.join(path, TRAIN_LEDGER), "a") as f:
      f.write(json.dumps(line) + "\n")
    info.update(action="resumed" if status == "unfinished" else "trained",
                train_wall_s_this_call=round(wall, 2), calls_before=len(before))
  ledger = _ledger(path)
  info["train_wall_s_total"] = round(sum(l["wall_s"] for l in ledger), 2)
  info["train_calls"] = len(ledger)
  info["status"] = run_status(path, cfg)
  info["finished"] = info["status"] == "finished"
  return info


# ----------------------------------------------------------------------------
# Evaluation on the held-out scenes


def reference_terrain(exp: ExperimentConfig):
  """The preset's terrain config (the 'full' row's): the scenes' grid and
  rules, and the evaluation environments' terrain."""
  return exp_run_config(exp, Row("reference", "full"), exp.seeds[0]).env.terrain


_TRAINING_ONLY_TERRAIN = ("weights", "schedule", "sequential_steps_per_family")


def eval_env_config(exp: ExperimentConfig, run_cfg, reference=None):
  """The run's env config in the evaluation model variant, at the evaluation
  physics, with the terrain's training-only fields set to the reference's
  (module doc). ValueError if the terrain differs otherwise."""
  reference = reference_terrain(exp) if reference is None else reference
  ter = run_cfg.env.terrain
  same = dataclasses.replace(ter, **{k: getattr(reference, k) for k in _TRAINING_ONLY_TERRAIN})
  if same != reference:
    raise ValueError("run terrain is invalid for the shared evaluation: it differs from the "
                     "preset's in more than its training-only fields "
                     f"{_TRAINING_ONLY_TERRAIN} (accepted: rows differing in variant and "
                     "training families only)")
  return dataclasses.replace(scene_env_config(run_cfg, exp.eval_physics), terrain=reference)


def scene_env_config(run_cfg, eval_physics: str):
  """The run's env config in the evaluation model variant (dynamic_env's
  people walk) at the evaluation physics: 'paper' (1 kHz) or 'run' (its own)."""
  from mjx_loco import robot
  physics = robot.physics_preset("paper") if eval_physics == "paper" else run_cfg.env.physics
  return dataclasses.replace(run_cfg.env, model_variant="eval", physics=physics)


_SCENE_TASKS: dict = {}
_EVAL_ENVS: dict = {}
_POLICIES: dict = {}


def scene_config(terrain_cfg):
  """(SceneConfig for the grid, note): ``render.scene_config_for``."""
  from mjx_loco import render
  return render.scene_config_for(terrain_cfg)


def scene_tasks(terrain_cfg, per_scene: int):
  """(tasks, labels, note, routes): ``per_scene`` tasks of each scene, key
  EVAL_SEED, and each task's shortest walkable route in metres (the time
  limits allow for it: ``scenes.route_lengths``)."""
  import jax
  from mjx_loco import scenes
  scfg, note = scene_config(terrain_cfg)
  key = (scfg, int(per_scene))
  if key not in _SCENE_TASKS:
    tasks, labels = scenes.evaluation_scenes(jax.random.PRNGKey(EVAL_SEED), scfg, per_scene)
    _SCENE_TASKS[key] = (tasks, labels, note, scenes.route_lengths(scfg, tasks))
  return _SCENE_TASKS[key]


def _eval_env(cfg):
  from mjx_loco.env import NavEnv
  if cfg not in _EVAL_ENVS:
    _EVAL_ENVS[cfg] = NavEnv(cfg)
  return _EVAL_ENVS[cfg]


def shared_policy(run):
  """One policy object per network architecture and observation/action
  sizes: the rollout API caches compiled evaluations by the policy object,
  so runs of different seeds or rows with the same network share one."""
  key = (run.cfg.net, tuple(sorted((k, tuple(v)) for k, v in run.env.observation_size.items())),
         run.env.action_size)
  if key not in _POLICIES:
    _POLICIES[key] = run.policy
  return _POLICIES[key]


def _floats(values) -> list:
  """float32 values as the shortest decimals that give them back (compact JSON)."""
  return [float(str(np.float32(x))) for x in np.asarray(values).ravel()]


def episodes_by_scene(res) -> dict:
  """{scene: {field: [...]}} of an ``EvalResult`` on the scene tasks."""
  labels = np.asarray(res.labels)
  return {s: {k: _floats(np.asarray(res.episodes[k])[labels == s]) for k in EPISODE_FIELDS}
          for s in SCENES}


def family_names(text: str) -> list:
  """The family names of a comma-separated ``--families`` flag; ValueError
  naming the flag and the accepted names for an empty list or an unknown
  name (before anything loads)."""
  from mjx_loco import terrain
  families = [f.strip() for f in text.split(",") if f.strip()]
  if not families or any(f not in terrain.FAMILIES for f in families):
    raise ValueError(f"families={text!r} is invalid: accepted values are comma-separated "
                     f"names of {terrain.FAMILIES}")
  return families


def run_env_at(run, physics: Optional[str]):
  """The run's environment, or the same config at ``physics`` (a
  ``robot.PRESETS`` name; None: the run's own physics)."""
  from mjx_loco import env as nav_env
  from mjx_loco import robot
  if physics is None or robot.physics_preset(physics) == run.cfg.env.physics:
    return run.env
  return nav_env.NavEnv(dataclasses.replace(run.cfg.env, physics=robot.physics_preset(physics)))


def script_stamp(argv) -> dict:
  """How a script's JSON came about: revision, device, command line, date."""
  return {"revision": git_revision(), "device_kind": device_kind(), "command": list(sys.argv),
          "argv": list(argv or sys.argv[1:]), "date": _now()}


def write_report(path: Optional[str], report: dict) -> None:
  """``report`` as indented JSON at ``path`` (nothing for None)."""
  if path:
    with open(path, "w") as f:
      json.dump(report, f, indent=1, default=float)


def _hash(obj) -> str:
  return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def evaluate_run(exp: ExperimentConfig, row: Row, seed: int, verbose: bool = True) -> dict:
  """Per-episode results of one run on the 8 scenes: {scene: {field: [..]}},
  plus how they were obtained (computed or cached)."""
  import jax
  from mjx_loco import checkpoint, rollout, scenes, train
  cfg = exp_run_config(exp, row, seed)
  path = run_dir(exp, row, seed)
  reference = reference_terrain(exp)
  ecfg = eval_env_config(exp, cfg, reference)
  scfg, _ = scene_config(reference)
  policy_meta = checkpoint.load_meta(os.path.join(path, "policy"))
  # Everything the episodes depend on (the tasks follow from the scene
  # config, per_scene and EVAL_SEED; the step cap from those and max_steps).
  ident = {"env": dataclasses.asdict(ecfg), "scenes": repr(scfg), "per_scene": exp.per_scene,
           "max_steps_flag": exp.max_steps, "eval_seed": EVAL_SEED, "time_limit": "route",
           "policy_iteration": policy_meta["iteration"], "deterministic": True,
           # a cache written before a field was stored misses it: computed anew
           "episode_fields": list(EPISODE_FIELDS)}
  cache = os.path.join(path, "scene_eval", _hash(ident) + ".json")
  if os.path.exists(cache):
    with open(cache) as f:
      stored = json.load(f)
    return dict(stored, source="cached", cache=cache)
  tasks, labels, note, routes = scene_tasks(reference, exp.per_scene)
  env = _eval_env(ecfg)
  cap = scenes.max_episode_steps(ecfg, tasks, routes)
  if exp.max_steps is not None:
    cap = min(cap, exp.max_steps)
  run, params = train.load_policy(path, cfg)
  policy = shared_policy(run)
  t0 = time.perf_counter()
  res = rollout.evaluate(env, policy, params, jax.random.PRNGKey(EVAL_SEED), tasks=tasks,
                         labels=labels, max_steps=cap, route_lengths=routes, verbose=False)
  wall = time.perf_counter() - t0
  episodes = episodes_by_scene(res)
  if verbose:
    print(f"[{exp.table}] {row.run_id} seed {seed}: tcr " + ", ".join(
        f"{s} {np.mean(episodes[s]['tcr']):.3f}" for s in SCENES) + f" ({wall:.1f} s)",
        flush=True)
  stored = {"episodes": episodes, "max_steps": cap, "policy_iteration": policy_meta["iteration"],
            "eval_wall_s": round(wall, 2), "revision": git_revision(), "date": _now(),
            "scene_note": note, "eval_physics": exp.eval_physics,
            "physics": dataclasses.asdict(ecfg.physics)}
  os.makedirs(os.path.dirname(cache), exist_ok=True)
  with open(cache, "w") as f:
    json.dump(stored, f)
  return dict(stored, source="computed", cache=cache)


# ----------------------------------------------------------------------------
# Aggregation (pure)


def summarize_metric(per_seed: Sequence[Sequence[float]]) -> dict:
  """Mean over seeds of per-seed means, their std (ddof=0), the pooled
  per-episode std, counts."""
  means = [float(np.mean(v)) for v in per_seed]
  pooled = np.concatenate([np.asarray(v, np.float64) for v in per_seed])
  return {"mean": float(np.mean(means)), "std_seeds": float(np.std(means)),
          "std_episodes": float(np.std(pooled)), "seed_means": means,
          "n_seeds": len(means), "n_episodes": int(pooled.size)}


def summarize_row(per_seed_episodes: Sequence[dict], field: str = "tcr") -> dict:
  """{scene: summarize_metric, 'mean': the same over each seed's 8-scene
  pool} for one row; ``per_seed_episodes``: per seed {scene: {field: [..]}}."""
  out = {s: summarize_metric([e[s][field] for e in per_seed_episodes]) for s in SCENES}
  out["mean"] = summarize_metric([np.concatenate([e[s][field] for s in SCENES])
                                  for e in per_seed_episodes])
  return out


def improvement_percent(better: float, base: float) -> Optional[float]:
  """100 (better - base) / base; None where base is 0 (undefined)."""
  return None if base == 0 else 100.0 * (better - base) / base


def improvement_range(full: dict, reactive: dict) -> dict:
  """Per-scene PMTG-vs-reactive tcr improvement (%) and its range over the scenes."""
  per = {s: improvement_percent(full[s]["mean"], reactive[s]["mean"]) for s in SCENES}
  vals = [v for v in per.values() if v is not None]
  return {"per_scene": per, "mean_column": improvement_percent(full["mean"]["mean"],
                                                               reactive["mean"]["mean"]),
          "min": min(vals) if vals else None, "max": max(vals) if vals else None,
          "undefined": [s for s, v in per.items() if v is None]}


COLUMNS = SCENES + ("mean",)
# Per-episode fields each row summarises (results.json ``rows.<id>.summary``);
# fall and timeout say how a low tcr came about (table.md's outcomes line).
# fall_<test>: the share of episodes each fall test ended (not exclusive).
SUMMARY_FIELDS = ("tcr", "success", "fall", "timeout", "mean_abs_action_change") + tuple(
    f"fall_{c}" for c in FALL_CAUSES)


def _cell(m: dict, digits: int = 2) -> str:
  return f"{m['mean']:.{digits}f} ± {m['std_seeds']:.{digits}f}"


def markdown_table(names: Sequence[str], summaries: Sequence[dict], header: str = "policy",
                   digits: int = 2, bold_best: bool = True, higher_is_better: bool = True) -> str:
  """Rows x (8 scenes + mean) of 'mean ± std over seeds'; the best of each
  column bold (more than one row)."""
  lines = ["| " + header + " | " + " | ".join(COLUMNS) + " |",
           "| --- |" + " --- |" * len(COLUMNS)]
  best = {}
  if bold_best and len(summaries) > 1:
    for c in COLUMNS:
      vals = [round(s[c]["mean"], digits) for s in summaries]
      best[c] = max(vals) if higher_is_better else min(vals)
  for name, s in zip(names, summaries):
    cells = []
    for c in COLUMNS:
      text = _cell(s[c], digits)
      if c in best and round(s[c]["mean"], digits) == best[c]:
        text = f"**{text}**"
      cells.append(text)
    lines.append(f"| {name} | " + " | ".join(cells) + " |")
  return "\n".join(lines)


def plot_heatmap(names: Sequence[str], summaries: Sequence[dict], path: str, title: str) -> None:
  """The paper's heat map: cell shade white (tcr 0) to gray (tcr 1), 'tcr
  ± std' written in it, the best of each column bold."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  from matplotlib.colors import LinearSegmentedColormap
  cmap = LinearSegmentedColormap.from_list("paper_gray", [(1, 1, 1), (0.5, 0.5, 0.5)])
  values = np.array([[s[c]["mean"] for c in COLUMNS] for s in summaries])
  fig, ax = plt.subplots(figsize=(1.15 * len(COLUMNS) + 2.2, 0.55 * len(names) + 1.6))
  ax.imshow(values, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
  shown = np.round(values, 2)   # bold as in table.md: the best value as printed
  best = shown.max(axis=0) if len(names) > 1 else np.full(len(COLUMNS), np.inf)
  for i, s in enumerate(summaries):
    for j, c in enumerate(COLUMNS):
      ax.text(j, i, f"{s[c]['mean']:.2f}\n± {s[c]['std_seeds']:.2f}", ha="center",
              va="center", fontsize=8,
              fontweight="bold" if shown[i, j] == best[j] else "normal")
  ax.set_xticks(range(len(COLUMNS)), [c.replace("_", " ") for c in COLUMNS], rotation=30,
                ha="right")
  ax.set_yticks(range(len(names)), names)
  ax.axvline(len(SCENES) - 0.5, color="k", lw=1.5)
  ax.set_title(title, fontsize=10)
  fig.tight_layout()
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  fig.savefig(path, dpi=130)
  plt.close(fig)


# ----------------------------------------------------------------------------
# Stamp


def git_revision() -> str:
  if os.environ.get("MJX_LOCO_REV"):
    return os.environ["MJX_LOCO_REV"]
  try:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                          text=True, check=True).stdout.strip()
  except (OSError, subprocess.CalledProcessError):
    return "unknown"


def device_kind() -> str:
  import jax
  return jax.devices()[0].device_kind


def _now() -> str:
  return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def stamp(exp: ExperimentConfig, argv: Sequence[str], train_wall: dict) -> dict:
  return {"revision": git_revision(), "seeds": list(exp.seeds), "device_kind": device_kind(),
          "command": list(sys.argv), "argv": list(argv), "date": _now(),
          "train_wall_s_per_row": train_wall}


# ----------------------------------------------------------------------------
# The whole table


def run_experiment(exp: ExperimentConfig, argv: Sequence[str] = (), verbose: bool = True,
                   title: Optional[str] = None, extra_markdown=None) -> dict:
  """Train (or reuse) every run, evaluate, aggregate and write the outputs;
  returns the results dict (also written to ``out/results.json``).
  ``extra_markdown(exp, results) -> str`` appends sections to table.md."""
  plan(exp)   # every run directory checked before anything compiles
  scene_config(reference_terrain(exp))   # the scenes fit the grid
  trained = {r.run_id: {s: train_row_seed(exp, r, s, verbose) for s in exp.seeds}
             for r in exp.rows}
  train_wall = {r.run_id: {"this_call_s": round(sum(t["train_wall_s_this_call"]
                                                    for t in trained[r.run_id].values()), 2),
                           "total_s": round(sum(t["train_wall_s_total"]
                                                for t in trained[r.run_id].values()), 2)}
                for r in exp.rows}
  results = {"table": exp.table, "title": title or exp.table, "config": exp.to_json(),
             "scenes": list(SCENES), "rows": {}}
  if exp.train_only:
    results["stamp"] = stamp(exp, argv, train_wall)
    for r in exp.rows:
      results["rows"][r.run_id] = {"name": r.name, "make_config": r.make_config_args(),
                                   "seeds": {str(s): trained[r.run_id][s] for s in exp.seeds}}
    _write_json(os.path.join(exp.out, "train_only.json"), results)
    return results
  for r in exp.rows:
    seeds = {}
    for s in exp.seeds:
      ev = evaluate_run(exp, r, s, verbose)
      seeds[str(s)] = dict(trained[r.run_id][s], **{k: ev[k] for k in (
          "source", "cache", "max_steps", "policy_iteration", "eval_wall_s", "revision",
          "scene_note", "eval_physics", "physics")}, episodes=ev["episodes"])
      seeds[str(s)]["eval_revision"] = seeds[str(s)].pop("revision")
    per_seed = [seeds[str(s)]["episodes"] for s in exp.seeds]
    results["rows"][r.run_id] = {
        "name": r.name, "make_config": r.make_config_args(), "seeds": seeds,
        "summary": {f: summarize_row(per_seed, f) for f in SUMMARY_FIELDS},
        "train_wall_s": train_wall[r.run_id]}
  results["stamp"] = stamp(exp, argv, train_wall)
  write_outputs(exp, results, extra_markdown)
  return results


def _write_json(path: str, obj, indent: Optional[int] = None) -> None:
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  with open(path, "w") as f:
    json.dump(obj, f, indent=indent)


def notes(exp: ExperimentConfig, results: dict) -> str:
  st = results["stamp"]
  rows = results["rows"]
  first = next(iter(next(iter(rows.values()))["seeds"].values()))
  lines = [
      f"tcr (task completion rate): for each seed, the mean over {exp.per_scene} episodes "
      "per scene (one per environment, deterministic actions, zero-shot); a cell is the mean "
      f"over {len(exp.seeds)} seed(s) ({', '.join(map(str, exp.seeds))}) ± the standard "
      "deviation (ddof=0) of those per-seed means (0 with one seed); the std over all "
      "episodes of all seeds is in results.json (`rows.<id>.summary.tcr.<scene>.std_episodes`"
      "). 'mean': the 8 scenes pooled per seed. Bold: the best of each column.",
      f"Preset `{exp.preset}`{' (smoke: toy scale, not a result)' if exp.smoke else ''}; "
      f"evaluation physics `{exp.eval_physics}` ({1 / first['physics']['physics_dt']:.0f} Hz); "
      f"episodes capped at {first['max_steps']} policy steps; each time limit allows for "
      "max(d0, the task's shortest walkable route) instead of d0.",
  ]
  if first.get("scene_note"):
    lines.append(first["scene_note"] + ".")
  unfinished = [f"{v['name']} seed {s}" for v in rows.values() for s, d in v["seeds"].items()
                if not d["finished"]]
  if unfinished:
    lines.append("Unfinished runs (time budget spent; evaluated at their last export): " +
                 ", ".join(unfinished) + ".")
  lines.append("Episode outcomes, every scene and seed pooled (success / fall / timeout "
               "rates of the episodes): " + "; ".join(outcome_text(v) for v in rows.values()) +
               ".")
  cost = ", ".join(f"{v['name']} {v['train_wall_s']['total_s']:.0f} s" for v in rows.values())
  lines.append(f"Training wall time per row (all seeds, all calls): {cost}.")
  evals = ", ".join(f"{v['name']} {sum(d['eval_wall_s'] for d in v['seeds'].values()):.0f} s"
                    for v in rows.values())
  lines.append(f"Evaluation wall time per row (all seeds; a cached evaluation counts the time "
               f"it took when computed): {evals}.")
  lines.append(f"Revision `{st['revision']}`, device `{st['device_kind']}`, {st['date']}; "
               f"command: `{' '.join(st['command'])}`.")
  return "\n".join(f"- {l}" for l in lines)


def outcome_text(row: dict) -> str:
  """``name: success a, fall b (by test: ...), timeout c (n episodes)`` from a
  row's summary (the tests are not exclusive; a row summarised before they
  were stored has no breakdown)."""
  sm = row["summary"]
  causes = ""
  if all(f"fall_{c}" in sm for c in FALL_CAUSES):
    causes = " (by test: " + ", ".join(
        f"{c} {sm[f'fall_{c}']['mean']['mean']:.2f}" for c in FALL_CAUSES) + ")"
  return (f"{row['name']}: success {sm['success']['mean']['mean']:.2f}, fall "
          f"{sm['fall']['mean']['mean']:.2f}{causes}, timeout "
          f"{sm['timeout']['mean']['mean']:.2f} ({sm['tcr']['mean']['n_episodes']} episodes)")


def write_outputs(exp: ExperimentConfig, results: dict, extra_markdown=None) -> None:
  os.makedirs(exp.out, exist_ok=True)
  names = [v["name"] for v in results["rows"].values()]
  tcr = [v["summary"]["tcr"] for v in results["rows"].values()]
  title = results["title"]
  md = [f"# {title}", "", markdown_table(names, tcr), "", notes(exp, results)]
  if extra_markdown is not None:
    md += ["", extra_markdown(exp, results)]
  with open(os.path.join(exp.out, "table.md"), "w") as f:
    f.write("\n".join(md) + "\n")
  plot_heatmap(names, tcr, os.path.join(exp.out, "heatmap.png"),
               f"{title}: tcr mean ± std over seeds" + (" (smoke)" if exp.smoke else ""))
  _write_json(os.path.join(exp.out, "results.json"), results)


# ----------------------------------------------------------------------------
# Command line (shared by table2.py and table3.py)


class _Parser(argparse.ArgumentParser):
  """argparse whose errors are ValueErrors (naming the flag), not exits."""

  def error(self, message):
    raise ValueError(f"{self.prog}: {message}")


def make_parser(prog: str, description: str, row_keys: Sequence[str], table: str):
  p = _Parser(prog=prog, description=description,
              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--preset", default=None,
                 help="cpu (the CPU default: flat tasks, 6 x 6 m grid, 16 envs) or gpu (the "
                      "paper's mix, 12 x 12 m grid, 1 kHz, 4096 envs); default gpu, and cpu "
                      "with --smoke (the only preset it accepts)")
  p.add_argument("--seeds", default=None,
                 help="comma-separated training seeds, one run per row and seed (default "
                      "0,1,2; --smoke: 0)")
  p.add_argument("--rows", default=None,
                 help=f"comma-separated subset of the rows: {', '.join(row_keys)} (default: all)")
  p.add_argument("--steps", type=int, default=None,
                 help="environment steps per training run (default: the preset's; --smoke: "
                      f"{SMOKE_ITERATIONS} iterations of {SMOKE_ENVS} x {SMOKE_UNROLL})")
  p.add_argument("--envs", type=int, default=None,
                 help=f"parallel training environments (default: the preset's; --smoke: "
                      f"{SMOKE_ENVS})")
  p.add_argument("--minutes", type=float, default=None,
                 help="wall-clock budget of each training run (one row, one seed) in this "
                      "call: when spent it ends early and is evaluated at its last export; "
                      "the next call resumes it (default: none)")
  p.add_argument("--per-scene", type=int, default=None,
                 help="evaluation episodes per held-out scene, one per environment (default "
                      f"200; --smoke: {SMOKE_PER_SCENE})")
  p.add_argument("--max-steps", type=int, default=None,
                 help="cap on evaluation episodes in policy steps (default: the scenes' "
                      f"longest time limit; --smoke: {SMOKE_MAX_STEPS})")
  p.add_argument("--eval-physics", default=None,
                 help="paper (1 kHz physics, the paper's) or run (the run's own physics) for "
                      "the evaluation; default paper with --preset gpu, run with cpu")
  p.add_argument("--train-physics", default=None,
                 help="training physics: paper (1 kHz) or fast (500 Hz, same 100 Hz policy); "
                      "default the preset's (gpu: paper). Use another --runs-dir per choice")
  p.add_argument("--runs-dir", default=None,
                 help="where the training runs live, shared by both tables (default "
                      "runs/tables/PRESET; --smoke: runs/tables/smoke)")
  p.add_argument("--out", default=None,
                 help=f"output directory for table.md, heatmap.png, results.json (default "
                      f"experiments/results/{table}_PRESET; --smoke: runs/tables/smoke/{table})")
  p.add_argument("--smoke", action="store_true",
                 help="toy scale on CPU: the tiny run of tests/test_train.py (4 envs, "
                      f"{SMOKE_ITERATIONS} iterations, {SMOKE_EPISODE_STEPS}-step episodes), "
                      f"{SMOKE_PER_SCENE} episodes per scene capped at {SMOKE_MAX_STEPS} "
                      "steps, seed 0, scene sizes narrowed for the 6 x 6 m grid; "
                      "its numbers are not results")
  p.add_argument("--train-only", action="store_true",
                 help="train or resume the runs, write out/train_only.json and stop (no "
                      "evaluation): chain device commands, evaluate in the last")
  p.add_argument("--quiet", action="store_true", help="no progress output")
  return p


def _csv(field: str, text: str, cast, accepted: str) -> tuple:
  items = [t.strip() for t in text.split(",")] if text is not None else []
  if not items or any(not t for t in items):
    raise _err(field, text, accepted)
  try:
    return tuple(cast(t) for t in items)
  except ValueError:
    raise _err(field, text, accepted) from None


def config_from_args(args, table: str, table_rows: dict) -> ExperimentConfig:
  """ExperimentConfig from parsed flags (defaults module doc); ValueError on bad flags."""
  smoke = bool(args.smoke)
  preset = args.preset if args.preset is not None else ("cpu" if smoke else "gpu")
  seeds = SMOKE_SEEDS if (smoke and args.seeds is None) else (
      (0, 1, 2) if args.seeds is None else _csv("seeds", args.seeds, int,
                                                "comma-separated integers >= 0, e.g. 0,1,2"))
  if args.rows is None:
    keys = tuple(table_rows)
  else:
    keys = _csv("rows", args.rows, str, f"a comma-separated subset of {tuple(table_rows)}")
    bad = [k for k in keys if k not in table_rows]
    if bad or len(set(keys)) != len(keys):
      raise _err("rows", args.rows, f"a comma-separated subset of {tuple(table_rows)} "
                 "without repeats")
  eval_physics = args.eval_physics or ("paper" if preset == "gpu" else "run")
  tag = "smoke" if smoke else preset
  return ExperimentConfig(
      table=table, rows=tuple(table_rows[k] for k in keys), preset=preset, seeds=seeds,
      steps=args.steps, envs=args.envs, minutes=args.minutes,
      per_scene=args.per_scene if args.per_scene is not None else (
          SMOKE_PER_SCENE if smoke else 200),
      max_steps=args.max_steps if args.max_steps is not None else (
          SMOKE_MAX_STEPS if smoke else None),
      eval_physics=eval_physics, train_physics=args.train_physics,
      runs_dir=args.runs_dir or os.path.join("runs", "tables", tag),
      out=args.out or (os.path.join("runs", "tables", "smoke", table) if smoke
                       else os.path.join("experiments", "results", f"{table}_{preset}")),
      smoke=smoke, train_only=bool(args.train_only))


def check_row_configs(exp: ExperimentConfig) -> None:
  """Build every run's config (make_config validates it) before compiling."""
  for r in exp.rows:
    for s in exp.seeds:
      exp_run_config(exp, r, s)
