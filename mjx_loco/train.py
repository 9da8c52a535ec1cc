"""``python -m mjx_loco.train``: multi-task PPO for LiDAR-driven locomotion.

One policy is trained over a stream of random terrain tasks, a fresh task for
every environment at every episode (``mjx_loco.env``), with the paper's
architecture (``mjx_loco.networks``) and Brax's PPO pieces in our own outer
loop (``mjx_loco.ppo``). Presets:

  cpu (default)  about 10 minutes on 2 CPU cores, compilation and the two
                 evaluations included (experiments/results/cpu_default_2026-12-14b):
                 flat tasks on a 6 x 6 m grid with targets within +-60 deg
                 of the start heading, 500 Hz physics, 16 x 8 LiDAR, 16 envs,
                 122,880 env steps; shaped reward (fall penalty and success
                 bonus), exploration noise 0.05 and learning rate 1e-4
                 (CPU_* and SHAPED_* constants below).
  gpu            the paper's task mix on the 12 x 12 m grid, 1 kHz physics,
                 16 x 32 LiDAR, 4096 envs; the shaped reward, exploration
                 noise 0.1 (GPU_NOISE_STD). ``--reward paper``: the paper's
                 reward (progress alone) on either preset. ``--physics fast``:
                 train at 500 Hz physics (5 steps per 100 Hz action) and
                 evaluate at the paper's 1 kHz.

Variants (the paper's ablations; any preset): full, reactive (no PMTG),
blind (no LiDAR input), sequential (one family at a time), single_family
(``--families`` names it), curriculum (legged_gym-style difficulty levels).

Outputs in ``--out``: ``metrics.jsonl`` (one line per iteration: losses,
gradient norms, the training episodes' tcr, falls and successes, the
policy's std and what its mean and sampled actions ask the TG for),
TensorBoard events, ``curve.png`` (training curve), ``checkpoints/`` (orbax,
full state without terrains, which regenerate from task keys; ``--resume
DIR`` continues a killed run to the same total steps), ``policy/`` (the
final normaliser and policy parameters alone: small, ``load_policy(DIR)``
reads it) and ``eval.json`` (deterministic evaluation before and after
training, beside the open-loop TG). A new run into a directory that already
holds a run is refused before anything compiles; ``--overwrite`` replaces it.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import sys
import time
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import checkpoint, compat, jax_cache, networks, pmtg, ppo, robot, symmetry, terrain
from mjx_loco import env as nav_env
from mjx_loco.config_numbers import store_python_numbers

PRESETS = ("cpu", "gpu")
VARIANTS = ("full", "reactive", "blind", "sequential", "single_family", "curriculum")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """A whole run: environment, networks, PPO, length, logging."""

  env: nav_env.EnvConfig
  net: networks.NetworkConfig
  ppo: ppo.PPOConfig
  num_timesteps: int
  seed: int = 0
  checkpoint_every: int = 20  # iterations
  eval_envs_per_family: int = 8
  action_offset_note: str = ""
  # make_config's arguments ((name, value) pairs), so a checkpoint rebuilds
  # its config with one call (load_policy); None for hand-made configs.
  recipe: Optional[tuple] = None
  # Physics preset of the evaluation env (robot.PRESETS); None: the training
  # env's. Trained at ``fast`` physics, a policy is still judged at the
  # paper's 1 kHz.
  eval_physics: Optional[str] = None

  def __post_init__(self):
    store_python_numbers(self)
    if not (isinstance(self.num_timesteps, int) and self.num_timesteps >= self.ppo.steps_per_iteration):
      raise ValueError(f"num_timesteps={self.num_timesteps!r} is invalid: accepted range is "
                       f"[{self.ppo.steps_per_iteration} (one iteration), inf)")
    if not (isinstance(self.checkpoint_every, int) and self.checkpoint_every >= 1):
      raise ValueError(f"checkpoint_every={self.checkpoint_every!r} is invalid: accepted range "
                       "is [1, inf)")
    if not (isinstance(self.eval_envs_per_family, int) and self.eval_envs_per_family >= 0):
      raise ValueError(f"eval_envs_per_family={self.eval_envs_per_family!r} is invalid: "
                       "accepted range is [0, inf)")
    if self.eval_physics is not None and self.eval_physics not in robot.PRESETS:
      raise ValueError(f"eval_physics={self.eval_physics!r} is invalid: accepted values are "
                       f"None, {robot.PRESETS}")

  @property
  def num_iterations(self) -> int:
    return -(-self.num_timesteps // self.ppo.steps_per_iteration)

  def to_json(self) -> dict:
    out = json.loads(json.dumps(dataclasses.asdict(self), default=str))
    # Fields added later are left out at their default, so the checkpoints
    # written before them keep their fingerprint (and still load).
    for name in _LATER_FIELDS:
      if out.get(name) is None:
        out.pop(name, None)
    for path, default in _LATER_NESTED_DEFAULTS:
      node = out
      for key in path[:-1]:
        node = node.get(key, {})
      if path[-1] in node and node[path[-1]] == default:
        node.pop(path[-1])
    return out


_LATER_FIELDS = ("eval_physics",)
# Nested fields added later, left out at their default value (as above).
_LATER_NESTED_DEFAULTS = ((("env", "pmtg", "steering"), 0.0), (("ppo", "symmetry_cost"), 0.0),
                          (("net", "encoder_activate_final"), True),
                          (("net", "normalize_lidar"), False), (("net", "lidar_std_floor"), 0.05),
                          (("net", "max_noise_std"), None),
                          (("ppo", "learning_rate_schedule"), "none"), (("ppo", "desired_kl"), 0.01),
                          (("ppo", "min_learning_rate"), 1e-5), (("ppo", "max_learning_rate"), 1e-2))


# Exploration noise of the CPU preset (the Gaussian's initial std before
# tanh). The open-loop trot is fragile under i.i.d. per-step noise: at 0.2 on
# every action entry 69% of flat-ground episodes fell, at 0.05 none did
# (experiments/exploration_noise.py at 1143a95, toes not fused), and a CPU
# run has too few steps to learn balance from falls first: with 0.2 the
# trained policy fell on every evaluation episode, with 0.05 on 1 of 32
# (README: Results so far).
CPU_NOISE_STD = 0.05
# The GPU preset's noise: twice the CPU's (0.1 toppled 19% of flat open-loop
# episodes in the same study): 4096 envs give the data to learn from those,
# and the terrain mix needs more exploration than flat ground.
GPU_NOISE_STD = 0.1
CPU_MAX_BEARING = math.pi / 3
# Shaping: a fall costs 3 m of progress, a success earns 1 m. With the fall
# at 1 m (100) the CPU preset's policies traded balance for progress (12 of
# 32 evaluation episodes fell at learning rate 1e-4); at 3 m one did, and
# tcr rose further (README: Results so far).
SHAPED_FALL_PENALTY = 300.0
SHAPED_SUCCESS_BONUS = 100.0
# Adam's learning rate on CPU: 3e-4 left the seed-0 run at tcr 0.435 and
# 1e-3 made most episodes fall; 1e-4 is the measured best of the three.
CPU_LEARNING_RATE = 1e-4
REWARDS = ("shaped", "paper")


def reward_config(name: str) -> nav_env.RewardConfig:
  """``shaped`` (both presets' default): the paper's progress reward plus a
  fall penalty worth 3 m of progress and a success bonus worth 1 m (the
  progress reward sums to 100 per metre at 100 Hz). With discount 0.99 at 100 Hz the
  horizon is ~1 s, so the paper's reward alone barely tells a fall or a
  success (both end the progress stream) from walking on. ``paper``: the
  progress reward alone (the paper's section III-A)."""
  if name == "paper":
    return nav_env.RewardConfig()
  if name == "shaped":
    return nav_env.RewardConfig(fall=SHAPED_FALL_PENALTY, success=SHAPED_SUCCESS_BONUS)
  raise ValueError(f"reward={name!r} is invalid: accepted values are {REWARDS}")


def _reward_weights(value) -> dict:
  """``make_config``'s ``reward_weights`` as {name: float}: None, a mapping,
  or (name, value) pairs (a recipe read back from JSON holds lists)."""
  if value is None:
    return {}
  try:
    pairs = list(value.items()) if isinstance(value, dict) else [tuple(p) for p in value]
    if any(len(p) != 2 for p in pairs):
      raise TypeError
  except TypeError:
    raise ValueError(f"reward_weights={value!r} is invalid: accepted is None, a mapping or "
                     "(name, value) pairs") from None
  out = {}
  for name, weight in pairs:
    if name not in nav_env.REWARD_TERMS:
      raise ValueError(f"reward_weights={value!r} is invalid: {name!r} is no reward term; "
                       f"accepted names are {nav_env.REWARD_TERMS}")
    if name in out:
      raise ValueError(f"reward_weights={value!r} is invalid: {name!r} is given twice")
    if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating, np.integer)):
      raise ValueError(f"reward_weights={value!r} is invalid: the weight of {name!r} must be "
                       "a number")
    out[name] = float(weight)
  return out


def parse_reward_weight(text: str) -> tuple:
  """``--reward-weight NAME=VALUE`` as (name, float); ValueError naming the
  flag otherwise (the name is checked by make_config)."""
  name, sep, number = text.partition("=")
  try:
    if not sep or not name:
      raise ValueError
    return name.strip(), float(number)
  except ValueError:
    raise ValueError(f"--reward-weight={text!r} is invalid: accepted is NAME=VALUE with NAME "
                     f"one of {nav_env.REWARD_TERMS} and VALUE a number") from None


def cpu_env_config() -> nav_env.EnvConfig:
  base = nav_env.env_preset("tiny")
  # Targets within +-60 deg of the start heading (the GPU preset: any
  # direction): a minutes-long CPU run can learn to steer and stop, not to
  # turn around.
  terr = dataclasses.replace(base.terrain, weights={"flat": 1.0}, max_bearing=CPU_MAX_BEARING)
  # Shaped reward (off in the env's paper preset; reward_config says why).
  return dataclasses.replace(base, terrain=terr, curriculum=nav_env.CurriculumConfig(),
                             privileged_obs=False, action_offset="open_loop_gait",
                             pool_size=16, pool_refresh=2, reward=reward_config("shaped"))


def make_config(preset: str = "cpu", variant: str = "full", num_envs: Optional[int] = None,
                num_timesteps: Optional[int] = None, seed: int = 0,
                families: Optional[tuple] = None, checkpoint_every: Optional[int] = None,
                reward: Optional[str] = None, physics: Optional[str] = None,
                steering: Optional[float] = None, max_bearing_deg: Optional[float] = None,
                random_initial_phase: Optional[bool] = None,
                linear_features: Optional[bool] = None,
                normalize_lidar: Optional[bool] = None, max_noise_std: Optional[float] = None,
                reward_weights=None, **ppo_overrides) -> TrainConfig:
  """The run for a preset and variant; raises ValueError on impossible settings.

  ``reward``: None (the preset's, ``shaped``) or one of REWARDS.
  ``physics``: None (the preset's: ``fast`` on cpu, ``paper`` on gpu) or
  one of ``robot.PRESETS`` for training; given, the evaluation runs at the
  ``paper`` physics (1 kHz) whatever the training physics.
  ``steering``: None or 0 (the paper's TG) or the TG's steer strength k in
  (0, 1] (``pmtg.PMTGConfig.steering``: one more action entry that turns the
  trot); PMTG variants only.
  ``max_bearing_deg``: None (the preset's: 60 on cpu, 180 on gpu) or the
  largest bearing of a target from the start heading, degrees in [0, 180].
  ``random_initial_phase``: None or False (every episode's TG starts at
  phase 0) or True (a phase drawn from the reset key,
  ``env.EnvConfig.random_initial_phase``).
  ``linear_features``: None or False (ReLU on every encoder layer, as the
  paper) or True (the encoders' last layer linear:
  ``networks.NetworkConfig.encoder_activate_final`` False).
  ``normalize_lidar``: None or False (the scan bypasses the running
  normaliser, as the issue asks) or True (each ray standardised by the
  running normaliser, std floored: ``networks.NetworkConfig.normalize_lidar``);
  not for the blind variant.
  ``max_noise_std``: None (the policy's std unbounded, as Brax's) or an
  upper bound on it (``networks.NetworkConfig.max_noise_std``).
  ``reward_weights``: None or a mapping (or (name, value) pairs) of
  ``env.RewardConfig`` fields set over the ``reward`` choice, e.g.
  ``{"orientation": 1.0}``; each value is checked by RewardConfig."""
  recipe = dict(ppo_overrides, preset=preset, variant=variant, num_envs=num_envs,
                num_timesteps=num_timesteps, seed=seed,
                families=tuple(families) if families else None,
                checkpoint_every=checkpoint_every)
  if reward is not None:  # absent from older recipes: they rebuild unchanged
    recipe["reward"] = reward
  if physics is not None:
    recipe["physics"] = physics
    if physics not in robot.PRESETS:
      raise ValueError(f"physics={physics!r} is invalid: accepted values are {robot.PRESETS}")
  if steering is not None:
    recipe["steering"] = steering
  if max_bearing_deg is not None:
    recipe["max_bearing_deg"] = max_bearing_deg
  if random_initial_phase is not None:
    recipe["random_initial_phase"] = random_initial_phase
  if linear_features is not None:
    recipe["linear_features"] = linear_features
  if normalize_lidar is not None:
    recipe["normalize_lidar"] = normalize_lidar
  if max_noise_std is not None:
    recipe["max_noise_std"] = max_noise_std
  weights = _reward_weights(reward_weights)
  if weights:
    recipe["reward_weights"] = tuple(sorted(weights.items()))
  if preset not in PRESETS:
    raise ValueError(f"preset={preset!r} is invalid: accepted values are {PRESETS}")
  if variant not in VARIANTS:
    raise ValueError(f"variant={variant!r} is invalid: accepted values are {VARIANTS}")
  if preset == "cpu":
    env_cfg = cpu_env_config()
    ppo_cfg = ppo.PPOConfig(num_envs=16, unroll_length=16, num_minibatches=4,
                            num_updates_per_batch=4, learning_rate=CPU_LEARNING_RATE,
                            entropy_cost=1e-3)
    steps = 16 * 16 * 480
    ckpt = 20
    # per-episode tcr std 0.22-0.35 (experiments/results/cpu_default_2026-12-14b/
    # eval.json): 8 episodes would leave the mean uncertain by 0.08-0.12
    eval_envs = 32
  else:
    env_cfg = dataclasses.replace(nav_env.env_preset("paper"), action_offset="open_loop_gait",
                                  reward=reward_config("shaped"))
    ppo_cfg = ppo.PPOConfig(num_envs=4096, unroll_length=20, num_minibatches=8,
                            num_updates_per_batch=4, learning_rate=3e-4, entropy_cost=1e-3)
    steps = 50_000_000
    ckpt = 50
    eval_envs = 84  # x 12 families: >= 1000 evaluation episodes
  if reward is not None:
    env_cfg = dataclasses.replace(env_cfg, reward=reward_config(reward))
  if weights:  # RewardConfig checks each value, by name
    env_cfg = dataclasses.replace(env_cfg, reward=dataclasses.replace(env_cfg.reward, **weights))
  if physics is not None:
    env_cfg = dataclasses.replace(env_cfg, physics=robot.physics_preset(physics))
  net_cfg = networks.NetworkConfig(
      init_noise_std=CPU_NOISE_STD if preset == "cpu" else GPU_NOISE_STD)
  # The env's default pool (always valid) while the families and the
  # curriculum change; the preset's size is fitted to them at the end.
  preset_pool = env_cfg.pool_size
  env_cfg = dataclasses.replace(env_cfg, pool_size=None)
  if families:
    unknown = [f for f in families if f not in terrain.FAMILIES]
    if unknown:
      raise ValueError(f"families={unknown!r} is invalid: accepted values are {terrain.FAMILIES}")
    env_cfg = dataclasses.replace(
        env_cfg, terrain=dataclasses.replace(env_cfg.terrain, weights={f: 1.0 for f in families}))
  if variant == "reactive":
    env_cfg = dataclasses.replace(env_cfg, action_offset="none",
                                  pmtg=dataclasses.replace(env_cfg.pmtg, action_mode="reactive"))
  elif variant == "blind":
    net_cfg = dataclasses.replace(net_cfg, use_lidar=False)
  elif variant == "sequential":
    env_cfg = dataclasses.replace(
        env_cfg, terrain=dataclasses.replace(env_cfg.terrain, schedule="sequential"))
  elif variant == "single_family":
    if not families or len(families) != 1:
      raise ValueError(f"families={families!r} is invalid for variant='single_family': "
                       "accepted is exactly one family name")
  elif variant == "curriculum":
    env_cfg = dataclasses.replace(env_cfg, curriculum=nav_env.CurriculumConfig(enabled=True))
  if linear_features is not None:
    if not isinstance(linear_features, bool):
      raise ValueError(f"linear_features={linear_features!r} is invalid: accepted values are "
                       "True, False or None")
    net_cfg = dataclasses.replace(net_cfg, encoder_activate_final=not linear_features)
  if normalize_lidar is not None:
    if not isinstance(normalize_lidar, bool):
      raise ValueError(f"normalize_lidar={normalize_lidar!r} is invalid: accepted values are "
                       "True, False or None")
    if normalize_lidar and not net_cfg.use_lidar:
      raise ValueError(f"normalize_lidar=True is invalid for variant={variant!r}: accepted is "
                       "False or None (the blind variant has no scan)")
    net_cfg = dataclasses.replace(net_cfg, normalize_lidar=normalize_lidar)
  if max_noise_std is not None:  # NetworkConfig checks the range, by name
    net_cfg = dataclasses.replace(net_cfg, max_noise_std=max_noise_std)
  if steering is not None:
    if variant == "reactive" and steering:
      raise ValueError(f"steering={steering!r} is invalid for variant='reactive': accepted "
                       "is 0 or None (the reactive policy has no TG to steer)")
    env_cfg = dataclasses.replace(  # PMTGConfig checks the range
        env_cfg, pmtg=dataclasses.replace(env_cfg.pmtg, steering=float(steering)))
  if max_bearing_deg is not None:
    if not (isinstance(max_bearing_deg, (int, float)) and 0.0 <= max_bearing_deg <= 180.0):
      raise ValueError(f"max_bearing_deg={max_bearing_deg!r} is invalid: accepted range is "
                       "[0, 180] degrees")
    env_cfg = dataclasses.replace(env_cfg, terrain=dataclasses.replace(
        env_cfg.terrain, max_bearing=math.radians(max_bearing_deg)))
  if random_initial_phase is not None:  # EnvConfig refuses a non-bool by name
    if variant == "reactive" and random_initial_phase:
      raise ValueError(f"random_initial_phase={random_initial_phase!r} is invalid for "
                       "variant='reactive': accepted is False or None (no TG, no phase)")
    env_cfg = dataclasses.replace(env_cfg, random_initial_phase=random_initial_phase)
  if num_envs is not None:
    if not (isinstance(num_envs, int) and num_envs >= 1):
      raise ValueError(f"num_envs={num_envs!r} is invalid: accepted range is [1, inf)")
    ppo_overrides["num_envs"] = num_envs
  ppo_cfg = dataclasses.replace(ppo_cfg, **ppo_overrides)
  if ppo_cfg.symmetry_cost > 0:  # a task without a mirror is refused here, not at compile
    symmetry.action_mirror(env_cfg.pmtg)
    symmetry.lidar_mirror(env_cfg.lidar)
  env_cfg = env_cfg.with_pool_at_least(preset_pool)
  return TrainConfig(env=env_cfg, net=net_cfg, ppo=ppo_cfg,
                     num_timesteps=num_timesteps or steps, seed=seed,
                     checkpoint_every=ckpt if checkpoint_every is None else checkpoint_every,
                     eval_envs_per_family=eval_envs,
                     recipe=tuple(sorted(recipe.items())),
                     eval_physics=None if physics is None else "paper")


# ----------------------------------------------------------------------------


class Run:
  """Environment, trainer and state of one training run."""

  def __init__(self, cfg: TrainConfig, like: Optional["Run"] = None):
    compat.install()
    self.cfg = cfg
    if like is not None and _compiled_key(like.cfg) == _compiled_key(cfg):
      # Same environment, networks and PPO settings (only the seed, length,
      # logging or recipe differ): share its env, trainer and policy object,
      # so nothing is traced or compiled again. (A second trainer would be
      # traced anew, and JAX does not always lower a re-trace to the same
      # text: the persistent compilation cache can miss.)
      self.env, self.train_env = like.env, like.train_env
      self.trainer, self.policy = like.trainer, like.policy
      return
    self.env = nav_env.NavEnv(cfg.env)
    # every device steps its own batch: the sequential schedule counts them all
    self.train_env = nav_env.wrap_for_training(self.env, replicas=jax.device_count())
    mirror = None
    if cfg.ppo.symmetry_cost > 0:
      mirror = (symmetry.observation_mirror(self.env),
                functools.partial(symmetry.mirror_action, cfg.env.pmtg))
    action_metrics = None
    if cfg.env.pmtg.action_mode == "pmtg":  # what the actions ask the TG for, logged
      action_metrics = functools.partial(_env_action_summary, cfg.env.pmtg,
                                         np.asarray(self.env.action_offset))
    self.trainer = ppo.Trainer(
        self.train_env, cfg.ppo, cfg.net, self.env.observation_size, self.env.action_size,
        extra_fields=("truncation", "episode_done", "episode_metrics"), mirror=mirror,
        action_metrics=action_metrics)

    from mjx_loco import rollout
    # one policy object per run: the rollout API caches its compilations by it
    self.policy = rollout.brax_policy(self.trainer.make_policy)

  @functools.cached_property
  def eval_env(self) -> nav_env.NavEnv:
    """The env evaluations run in: the training env, or the same tasks at
    ``cfg.eval_physics`` (same observation and action: one policy fits both)."""
    if self.cfg.eval_physics is None:
      return self.env
    physics = robot.physics_preset(self.cfg.eval_physics)
    if physics == self.cfg.env.physics:
      return self.env
    return nav_env.NavEnv(dataclasses.replace(self.cfg.env, physics=physics))


def _env_action_summary(pmtg_config, action_offset, action):
  """``pmtg.action_summary`` of the action the env receives (the policy's
  action plus the env's offset, as ``env.NavEnv.step`` adds it)."""
  return pmtg.action_summary(pmtg_config, action + action_offset)


_RUNS: dict = {}
_RUNS_KEPT = 2


def _compiled_key(cfg: TrainConfig) -> tuple:
  """What a Run's env and compiled trainer depend on."""
  return (cfg.env, cfg.net, cfg.ppo)


def cached_run(cfg: TrainConfig) -> Run:
  """The ``Run`` of ``cfg``, shared by the train/resume/load calls of one
  process: a Run holds no training state, only the env and the compiled
  trainer, so a resumed or reloaded run in the same process (a notebook, the
  tests) reuses its compilations instead of building and compiling again.
  The last ``_RUNS_KEPT`` configurations are kept. Configurations that
  differ only in what the trainer does not depend on (seed, length,
  checkpointing, recipe: ``_compiled_key``) share one env and trainer."""
  key = checkpoint.config_fingerprint(cfg.to_json())
  if key not in _RUNS:
    like = next((r for r in _RUNS.values() if _compiled_key(r.cfg) == _compiled_key(cfg)), None)
    while len(_RUNS) >= _RUNS_KEPT:
      _RUNS.pop(next(iter(_RUNS)))
    _RUNS[key] = Run(cfg, like)
  return _RUNS[key]


def _checkpoint_tree(run: "Run", state, env_state):
  """What a checkpoint holds: the training state and the env state without
  its terrains (GBs at thousands of envs), which regenerate from task keys,
  and without the per-env physics outputs (``FreshTaskAutoReset.
  strip_physics_outputs``: the next step recomputes them). At 4096 envs of
  the paper preset: 121.4 MB raw without the terrains, 34.1 MB without the
  physics outputs too (``python benchmarks/checkpoint_size.py``)."""
  wrapper = run.train_env
  return {"train": state, "env": wrapper.strip_physics_outputs(wrapper.strip_terrains(env_state))}


def _restore_env_state(run: "Run", stripped, template):
  """The env state of a checkpoint with its terrains regenerated (per device)
  and its physics outputs' placeholders taken from ``template``."""
  stripped = run.train_env.with_physics_outputs(stripped, template)
  full = run.train_env.with_terrain_parts(stripped, run.train_env.terrain_parts(template))
  return jax.pmap(run.train_env.restore_terrains, axis_name=ppo.AXIS)(full)


# What a run writes into its directory (``clear_or_refuse`` deletes these).
RUN_OUTPUTS = ("checkpoints", "policy", "tensorboard", "metrics.jsonl", "curve.png", "eval.json")


def clear_or_refuse(out_dir: str, overwrite: bool, names=RUN_OUTPUTS) -> None:
  """Before a new (not resumed) run into ``out_dir``: delete the outputs of
  an earlier run there (``names``: what this process writes) if
  ``overwrite``, else refuse with a ValueError."""
  found = [name for name in names if os.path.exists(os.path.join(out_dir, name))]
  if not found:
    return
  if not overwrite:
    raise ValueError(
        f"out_dir={out_dir!r} is invalid: it already holds a run ({', '.join(found)}); "
        f"accepted: a directory without one, resume={out_dir!r} (--resume) to continue it, "
        "or overwrite=True (--overwrite) to replace it")
  import shutil
  for name in found:
    path = os.path.join(out_dir, name)
    shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)


def check_devices(meta: dict, resume: str) -> None:
  """A checkpoint holds the env state split over the devices it was written
  with: resuming needs the same count (all processes together)."""
  saved, now = meta.get("devices"), jax.device_count()
  if saved is not None and int(saved) != now:
    raise ValueError(f"resume={resume!r} is invalid: its checkpoint was written on {saved} "
                     f"devices and {now} are visible now (accepted: the same device count, "
                     "e.g. set CUDA_VISIBLE_DEVICES)")


def _earlier_eval_start(out_dir: str) -> dict:
  path = os.path.join(out_dir, "eval.json")
  if not os.path.exists(path):
    return {}
  with open(path) as f:
    earlier = json.load(f)
  return {"eval_start": earlier["eval_start"]} if "eval_start" in earlier else {}


def _log_line(it, env_steps, metrics, wall, steps_per_s):
  m = {k: float(np.asarray(v)[0]) for k, v in metrics.items()}
  eps = m.pop("episodes", 0.0)
  line = {"iteration": it, "env_steps": int(env_steps), "wall_s": round(wall, 2),
          "steps_per_s": round(steps_per_s, 1), "episodes": eps}
  for k, v in m.items():
    if k.startswith("episode/"):
      line[k] = (v / eps) if eps > 0 else None
    else:
      line[k] = v
  return line


def plot_curve(lines, path):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  steps = [l["env_steps"] for l in lines]

  def points(key):
    return [(s, l.get(key)) for s, l in zip(steps, lines) if l.get(key) is not None]

  fig, axes = plt.subplots(1, 4, figsize=(17, 3.6))
  for ax, key, title in zip(axes, ("reward_mean", "episode/tcr", "episode/success"),
                            ("reward per step (m/s towards target)", "episode tcr", "success rate")):
    pts = points(key)
    if pts:
      ax.plot(*zip(*pts), lw=1.5)
  # What the actions ask for (ppo.action_statistics): a policy that drops
  # the TG's gait or walks on its noise shows it here, not in the tcr.
  ax = axes[3]
  for key, label, style in (("tg_intensity", "TG intensity, mean action", "-"),
                            ("tg_intensity_sampled", "TG intensity, sampled", "--"),
                            ("residual_abs", "mean |residual| (rad), mean action", "-."),
                            ("policy_dist_mean_std", "policy std (before tanh)", ":")):
    pts = points(key)
    if pts:
      ax.plot(*zip(*pts), style, lw=1.5, label=label)
  if ax.lines:
    ax.legend(fontsize=7)
  for ax, title in zip(axes, ("reward per step (m/s towards target)", "episode tcr",
                              "success rate", "actions")):
    ax.set_title(title)
    ax.set_xlabel("env steps")
    ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def evaluate_policy(run: Run, params, seed: int, envs_per_family: int) -> dict:
  """Deterministic one-episode-per-env evaluation (``mjx_loco.rollout.evaluate``):
  the trained policy and, beside it, the open-loop TG baseline on the same tasks."""
  from mjx_loco import rollout
  key = jax.random.PRNGKey(seed)
  env = run.eval_env
  policy = rollout.evaluate(env, run.policy, params, key, envs_per_family=envs_per_family,
                            deterministic=True, verbose=False)
  base_policy, base_params = rollout.open_loop_policy(env)
  baseline = rollout.evaluate(env, base_policy, base_params, key,
                              envs_per_family=envs_per_family, verbose=False)
  return {"policy": policy.table, "open_loop_tg": baseline.table}


def train(cfg: TrainConfig, out_dir: str, resume: Optional[str] = None, progress: bool = True,
          evaluate: bool = True, stop_after: Optional[int] = None,
          max_minutes: Optional[float] = None, evaluate_start: bool = True,
          background_compile: bool = True, overwrite: bool = False) -> dict:
  """Run (or continue) training; returns a summary dict.

  ``stop_after`` ends the process-side loop after that many iterations of
  this call (used to simulate a killed run in tests); checkpoints are
  written every ``checkpoint_every`` iterations and at the end.
  ``max_minutes``: a wall-clock budget for this call's training loop; when
  spent, the run ends early as if complete (checkpoint, exported policy,
  curve, evaluation; ``summary['stopped_early']``) and ``--resume`` can
  continue it to ``num_timesteps`` later.
  ``background_compile``: compile the iteration in a background thread
  while the reset and the first evaluation compile (single-process runs;
  ``ppo.Trainer.compile_in_background``); False compiles it on its first
  call, as plain ``jax.pmap`` does (same numbers either way).
  ``overwrite``: a new run into a directory that already holds one replaces
  it (its ``RUN_OUTPUTS`` are deleted first). Without it that is a
  ValueError: orbax skips every save whose step is not newer than the
  directory's newest, so the old checkpoints and exported policy would
  silently stay beside the new run's metrics.
  """
  if max_minutes is not None and not max_minutes > 0:
    raise ValueError(f"max_minutes={max_minutes!r} is invalid: accepted range is (0, inf)")
  # Several processes (--distributed): each checkpoints its own environments
  # (checkpoint.process_dir); process 0 alone writes the metrics, curve,
  # TensorBoard events, exported policy and evaluations.
  primary = jax.process_index() == 0
  ckpt_dir = checkpoint.process_dir(os.path.join(resume or out_dir, "checkpoints"))
  start_it = 0
  if resume is not None:
    step = checkpoint.latest_step(ckpt_dir)
    if step is None:
      raise ValueError(f"resume={resume!r} is invalid: it holds no checkpoint "
                       f"(looked in {ckpt_dir})")
    meta = checkpoint.load_meta(ckpt_dir)
    if checkpoint.config_fingerprint(meta["config"]) != checkpoint.config_fingerprint(cfg.to_json()):
      raise ValueError(f"resume={resume!r} is invalid: its checkpoint was written with another "
                       "configuration (accepted: the same preset, variant and flags)")
    check_devices(meta, resume)
    out_dir = resume
  else:   # processes 1.. write only their own checkpoint directory
    clear_or_refuse(out_dir, overwrite,
                    RUN_OUTPUTS if primary else (os.path.basename(ckpt_dir),))
  os.makedirs(out_dir, exist_ok=True)

  run = cached_run(cfg)
  t_compile = time.perf_counter()
  if background_compile and jax.process_count() == 1:
    # The iteration compiles while the reset and the first evaluation do.
    run.trainer.compile_in_background(cfg.seed)
  state, env_state = run.trainer.init(cfg.seed)
  if resume is not None:
    restored, meta = checkpoint.load(ckpt_dir, _checkpoint_tree(run, state, env_state))
    restored = compat.shard(restored, run.trainer.devices)
    env_state = _restore_env_state(run, restored["env"], env_state)
    state, env_state = run.trainer.as_pmapped((restored["train"], env_state))
    start_it = int(meta["iteration"])

  summary = {"config": cfg.to_json(), "out_dir": out_dir}
  if start_it > 0 and primary:
    # the evaluation before training ran in the first call: keep it
    summary.update(_earlier_eval_start(out_dir))
  evaluate = evaluate and primary
  if evaluate and evaluate_start and start_it == 0 and cfg.eval_envs_per_family:
    summary["eval_start"] = evaluate_policy(run, run.trainer.policy_params(state), cfg.seed + 1,
                                            cfg.eval_envs_per_family)

  writer = _tensorboard(out_dir) if primary else None
  lines = _read_lines(os.path.join(out_dir, "metrics.jsonl"), start_it) if primary else []
  bar = _progress(cfg.num_iterations, start_it, progress and primary)
  wall0 = time.perf_counter()
  it = start_it
  done_here = 0
  while it < cfg.num_iterations:
    t0 = time.perf_counter()
    state, env_state, metrics = run.trainer.iteration(state, env_state)
    jax.block_until_ready(metrics)
    dt = time.perf_counter() - t0
    it += 1
    done_here += 1
    line = _log_line(it, it * cfg.ppo.steps_per_iteration, metrics,
                     time.perf_counter() - wall0, cfg.ppo.steps_per_iteration / dt)
    if it == start_it + 1:
      line["first_iteration_includes_compile_s"] = round(time.perf_counter() - t_compile, 1)
    lines.append(line)
    if primary:
      with open(os.path.join(out_dir, "metrics.jsonl"), "a") as f:
        f.write(json.dumps(line) + "\n")
    if writer is not None:
      for k, v in line.items():
        if isinstance(v, (int, float)) and v is not None:
          writer.add_scalar(k.replace("episode/", "episode_"), v, line["env_steps"])
    bar(line)
    out_of_time = max_minutes is not None and time.perf_counter() - wall0 > 60 * max_minutes
    if max_minutes is not None and jax.process_count() > 1:
      # process 0's clock decides for all: the processes stop on one iteration
      from jax.experimental import multihost_utils
      out_of_time = bool(multihost_utils.broadcast_one_to_all(np.bool_(out_of_time)))
    if it % cfg.checkpoint_every == 0 or it == cfg.num_iterations or out_of_time:
      checkpoint.save(ckpt_dir, it,
                      _checkpoint_tree(run, state, env_state),
                      {"iteration": it, "config": cfg.to_json(),
                       "devices": jax.device_count()})
    if stop_after is not None and done_here >= stop_after:
      break
    if out_of_time:
      summary["stopped_early"] = f"max_minutes={max_minutes} spent at iteration {it}"
      break
  if writer is not None:
    writer.close()
  summary["iterations"] = it
  # Counted on the host: the state's int32 counter wraps past 2**31 steps
  # (about two hours at 300k env steps/s); Python ints do not.
  summary["env_steps"] = it * cfg.ppo.steps_per_iteration
  summary["params"] = run.trainer.policy_params(state)
  if primary and (it >= cfg.num_iterations or "stopped_early" in summary):
    export_policy(run, summary["params"], out_dir, it,
                  {"iteration": it, "env_steps": summary["env_steps"], "config": cfg.to_json()})
    plot_curve(lines, os.path.join(out_dir, "curve.png"))
    if evaluate and cfg.eval_envs_per_family:
      summary["eval_end"] = evaluate_policy(run, summary["params"], cfg.seed + 1,
                                            cfg.eval_envs_per_family)
    with open(os.path.join(out_dir, "eval.json"), "w") as f:
      json.dump({k: v for k, v in summary.items() if k.startswith("eval") or k in (
                 "stopped_early", "env_steps", "iterations")}, f, indent=1, default=_json_default)
  return summary


def load_policy(run_dir: str, cfg: Optional[TrainConfig] = None):
  """(Run, inference params) of a trained run: evaluate it with ``mjx_loco.rollout``.

  Reads the run's exported policy (``policy/``: normaliser and policy
  parameters, written at the end of training; small enough to commit) or,
  without one, its latest full checkpoint. ``cfg`` defaults to the config
  rebuilt from the checkpoint's ``make_config`` recipe; hand-made configs
  (not from ``make_config`` alone) must be passed.
  """
  policy_dir = os.path.join(run_dir, "policy")
  ckpt_dir = os.path.join(run_dir, "checkpoints")
  source = policy_dir if checkpoint.latest_step(policy_dir) is not None else ckpt_dir
  if checkpoint.latest_step(source) is None:
    raise ValueError(f"run_dir={run_dir!r} is invalid: it holds no policy/ or checkpoints/")
  meta = checkpoint.load_meta(source)
  if cfg is None:
    recipe = meta["config"].get("recipe")
    if not recipe:
      raise ValueError(f"cfg is required: the run in {run_dir!r} has no make_config recipe")
    cfg = make_config(**{k: v for k, v in recipe})
  if checkpoint.config_fingerprint(meta["config"]) != checkpoint.config_fingerprint(cfg.to_json()):
    raise ValueError(f"run_dir={run_dir!r} is invalid: written with another configuration "
                     "(pass the TrainConfig it was trained with)")
  run = cached_run(cfg)
  if source == policy_dir:
    like = _policy_template(run)
    restored, _ = checkpoint.load(policy_dir, like)
    return run, (restored["normalizer"], restored["policy"])
  state, env_state = run.trainer.init(cfg.seed)
  restored, _ = checkpoint.load(ckpt_dir, _checkpoint_tree(run, state, env_state))
  restored = compat.shard(restored, run.trainer.devices)
  return run, run.trainer.policy_params(restored["train"])


def _policy_template(run: Run) -> dict:
  """The shapes of an exported policy, without building any env state."""
  return {"normalizer": networks.init_normalizer(run.env.observation_size, run.cfg.net),
          "policy": run.trainer.network.policy_network.init(jax.random.PRNGKey(0))}


def export_policy(run: Run, params, out_dir: str, step: int, meta: dict) -> None:
  """Write (normaliser, policy parameters) of ``params`` to ``out_dir/policy``."""
  normalizer, policy = jax.device_get(params)
  checkpoint.save(os.path.join(out_dir, "policy"), step,
                  {"normalizer": normalizer, "policy": policy}, meta)


def _json_default(o):
  if isinstance(o, (np.ndarray, jnp.ndarray)):
    return np.asarray(o).tolist()
  if isinstance(o, (np.floating, np.integer)):
    return o.item()
  return str(o)


def _read_lines(path, upto):
  if not os.path.exists(path):
    return []
  with open(path) as f:
    lines = [json.loads(l) for l in f if l.strip()]
  kept = [l for l in lines if l["iteration"] <= upto]
  with open(path, "w") as f:  # drop iterations after the checkpoint we resume from
    f.writelines(json.dumps(l) + "\n" for l in kept)
  return kept


def _tensorboard(out_dir):
  try:
    from tensorboardX import SummaryWriter
  except ImportError:
    return None
  return SummaryWriter(os.path.join(out_dir, "tensorboard"))


def _progress(total, start, enabled):
  if not enabled:
    return lambda line: None
  from tqdm import tqdm
  bar = tqdm(total=total, initial=start, unit="it", dynamic_ncols=True, file=sys.stderr)

  def update(line):
    post = {"steps/s": f"{line['steps_per_s']:,.0f}", "reward": f"{line['reward_mean']:.3f}"}
    for k, label in (("episode/tcr", "tcr"), ("episode/success", "success")):
      if line.get(k) is not None:
        post[label] = f"{line[k]:.2f}"
    bar.set_postfix(post)
    bar.update(1)
  return update


def main(argv=None):
  p = argparse.ArgumentParser(prog="python -m mjx_loco.train", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--preset", default="cpu", choices=PRESETS,
                 help="cpu: minutes on 2 cores (flat, tiny grid); gpu: the paper's mix, 4096 envs")
  p.add_argument("--variant", default="full", choices=VARIANTS,
                 help="ablation: full, reactive (no PMTG), blind (no LiDAR), sequential, "
                      "single_family (needs --families NAME), curriculum")
  p.add_argument("--reward", default=None, choices=REWARDS,
                 help="shaped (default): the paper's progress reward plus a fall penalty worth "
                      "3 m of progress and a success bonus worth 1 m; paper: progress alone")
  p.add_argument("--reward-weight", action="append", default=None, metavar="NAME=VALUE",
                 help="set one reward weight over --reward's (repeatable): "
                      f"{', '.join(nav_env.REWARD_TERMS)}; e.g. orientation=1 (a penalty on "
                      "roll^2 + pitch^2 per step, rad^2) or action_rate=1e-4 (mean squared "
                      "joint-target rate, rad^2/s^2); the terms are env.RewardConfig's. "
                      "Measured: orientation=1 on the CPU recipe made both seeds fall more "
                      "(17 and 28 of 32 against 7 and 10; experiments/results/"
                      "orientation_cpu_2026-12-22); the others are unmeasured")
  p.add_argument("--physics", default=None, choices=robot.PRESETS,
                 help="training physics: paper (1 kHz x 10) or fast (500 Hz x 5; same 100 Hz "
                      "policy); default: the preset's (cpu: fast, gpu: paper). Given, the "
                      "evaluations run at the paper's 1 kHz")
  p.add_argument("--steering", type=float, default=None,
                 help="the TG's steer strength k in [0, 1]: one more action entry that "
                      "lengthens one side's strides by up to k and shortens the other's, so "
                      "the trot turns (not in the paper's TG; at 0.5 and full steer the "
                      "open-loop trot turns over 90 deg in 10 s either way, tests/test_pmtg.py). "
                      "Default: none (the paper's TG); PMTG variants only")
  p.add_argument("--max-bearing", type=float, default=None, metavar="DEG",
                 help="targets lie within +-DEG of the start heading, in [0, 180]; default: "
                      "the preset's (cpu: 60, gpu: 180, any direction)")
  p.add_argument("--random-initial-phase", action="store_true", default=None,
                 help="start every episode's TG at a phase drawn from the reset key (the "
                      "legs start in different parts of the trot); default: phase 0, as "
                      "the paper's PMTG; PMTG variants only. On the CPU preset, with "
                      "--steering 0.5 --symmetry-cost 1, it closed the left-right gap of the "
                      "phase-0 start (experiments/results/steer_symmetry_cpu_60deg_2026-12-21)")
  p.add_argument("--linear-features", action="store_true", default=None,
                 help="the encoders' last layer (their 4 features) without ReLU, so no "
                      "feature can sit at 0 for every input; default: ReLU on every layer, "
                      "as the paper. With it, a dead LiDAR encoder (every feature 0 on "
                      "every scan, as in one of the CPU preset's obstacle runs: "
                      "experiments/scan_probe.py) cannot happen")
  p.add_argument("--normalize-lidar", action="store_true", default=None,
                 help="put the LiDAR scan through the running observation normaliser, each "
                      "ray with its own mean and std (the std held at 0.05 of the range or "
                      "above); default: the scan enters as ranges in [0, 1], bypassing the "
                      "normaliser (the paper's input). Why: the median ray's std was "
                      "0.002-0.027 of the range in the CPU obstacle runs, against the "
                      "normalised proprioception's 1, and under Adam a branch learns at its "
                      "inputs' scale (experiments/results/"
                      "normalize_lidar_obstacles_cpu_2026-12-21). Not with --variant blind")
  p.add_argument("--max-noise-std", type=float, default=None, metavar="STD",
                 help="upper bound on the policy's exploration std (before tanh), > 0.001; "
                      "default: none (Brax's learnt std, unbounded). Why: on the GPU preset "
                      "PPO widened its std from 0.10 to 0.43 in 10 minutes and its sampled "
                      "actions came to walk where its mean ones, which the evaluation runs, "
                      "do not (experiments/results/gpu_recipe_nosym_2026-12-21_a684242). "
                      "At 0.1 (with --steering 0.5 --random-initial-phase, one H200 run) the "
                      "std sat at the bound, the trot stayed and tcr rose from 0.332 to 0.421, "
                      "with more falls (0.749 against 0.611; "
                      "experiments/results/gpu_maxstd_2026-12-22_558b88c)")
  p.add_argument("--envs", type=int, default=None, help="parallel environments (all devices)")
  p.add_argument("--steps", type=int, default=None, help="total environment steps to train for")
  p.add_argument("--seed", type=int, default=0, help="seed of everything random")
  p.add_argument("--families", default=None,
                 help=f"comma-separated training families, equal weights (of {', '.join(terrain.FAMILIES)})")
  p.add_argument("--out", default="runs/train", help="output directory")
  p.add_argument("--resume", default=None, metavar="DIR",
                 help="continue the run in DIR (same flags) to its total steps")
  p.add_argument("--overwrite", action="store_true",
                 help="replace a run already in --out (its checkpoints, policy, metrics, "
                      "curve, TensorBoard events and eval.json are deleted first); without "
                      "it a new run into such a directory is refused")
  p.add_argument("--unroll-length", type=int, default=None, help="policy steps per unroll")
  p.add_argument("--minibatches", type=int, default=None, help="minibatches per epoch")
  p.add_argument("--epochs", type=int, default=None, help="SGD passes over each batch")
  p.add_argument("--learning-rate", type=float, default=None, help="Adam learning rate")
  p.add_argument("--lr-schedule", default=None, choices=ppo.LR_SCHEDULES,
                 help="learning-rate schedule: none (default: --learning-rate throughout) or "
                      "adaptive_kl (Brax's rsl_rl-style rule: each minibatch the rate is "
                      "divided by 1.5 where the KL from the acting policy exceeds twice "
                      "--desired-kl, multiplied by 1.5 where it is under half, within "
                      "[1e-5, 1e-2]; the rate is checkpointed and logged as learning_rate). "
                      "Why: with a constant rate, a CPU run four times the preset's length "
                      "peaked and then fell into falls, on flat ground too, as its KL per "
                      "minibatch rose from 0.03 to 0.05, and its trot faded; with "
                      "adaptive_kl two seeds ended at tcr 0.442 and 0.849 against 0.694 "
                      "and 0.742: no effect shown (experiments/results/"
                      "long_cpu_runs_2026-12-21). Not yet measured on a GPU")
  p.add_argument("--desired-kl", type=float, default=None,
                 help="the adaptive_kl schedule's target KL per minibatch, > 0 (default 0.01, "
                      "rsl_rl's and Brax's)")
  p.add_argument("--discount", type=float, default=None,
                 help="PPO's discount per 100 Hz policy step, in (0, 1] (default 0.99: a "
                      "1 s horizon; a half turn towards a target behind takes longer)")
  p.add_argument("--gae-lambda", type=float, default=None,
                 help="GAE's lambda, in (0, 1] (default 0.95)")
  p.add_argument("--entropy-cost", type=float, default=None,
                 help="weight of the entropy bonus in PPO's loss, >= 0 (default 1e-3)")
  p.add_argument("--symmetry-cost", type=float, default=None,
                 help="weight of the mirror symmetry loss, >= 0: the policy's mean action in "
                      "the left-right mirrored state is pulled towards the mirror of its mean "
                      "action (Yu et al. 2018; mjx_loco/symmetry.py). Default 0 (off: PPO's "
                      "loss alone). At 1 with --steering 0.5 it helped on the CPU preset "
                      "(experiments/results/steer_symmetry_cpu_60deg_2026-12-21), but on the "
                      "GPU preset the policy then stood still acting its mean (tcr 0.053 on "
                      "1008 episodes, against 0.332 without it: experiments/results/"
                      "gpu_recipe_2026-12-21_dd4bf13, gpu_recipe_nosym_2026-12-21_a684242)")
  p.add_argument("--reward-scaling", type=float, default=None,
                 help="factor on every reward inside PPO's loss (Brax's reward_scaling), > 0: "
                      "the value targets shrink with it, the advantages are normalised "
                      "anyway. Default 1 (the shaped reward's returns are in the hundreds, "
                      "its fall penalty 300)")
  p.add_argument("--max-grad-norm", type=float, default=None,
                 help="cap on the global norm of each minibatch's gradient (policy and "
                      "value together), > 0, before Adam. Default 1 (MuJoCo Playground's PPO "
                      "configs; Brax's own default is no clip); in the CPU preset's runs "
                      "with the shaped reward every minibatch exceeded it (grad_clipped "
                      "in metrics.jsonl)")
  p.add_argument("--checkpoint-every", type=int, default=None, help="iterations between checkpoints")
  p.add_argument("--minutes", type=float, default=None,
                 help="wall-clock budget of this call's training loop: when spent, end early "
                      "as if complete (checkpoint, policy export, curve, evaluation); "
                      "--resume continues to --steps later")
  p.add_argument("--no-eval", action="store_true", help="skip the evaluations before and after")
  p.add_argument("--no-eval-start", action="store_true",
                 help="skip only the evaluation before training (the untrained policy); the "
                      "final one still compares the policy with the open-loop TG")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  p.add_argument("--no-background-compile", action="store_true",
                 help="compile the training iteration on its first call instead of in a "
                      "background thread beside the reset and first evaluation (the same "
                      "numbers; for debugging, or where concurrent compilation misbehaves)")
  p.add_argument("--distributed", action="store_true",
                 help="call jax.distributed.initialize() first (multi-host; reads the cluster "
                      "from the environment, e.g. JAX_COORDINATOR_ADDRESS / process ids)")
  args = p.parse_args(argv)
  jax_cache.enable_from_env()  # opt-in: MJX_LOCO_JAX_CACHE=DIR
  if args.distributed:
    jax.distributed.initialize()
  overrides = {k: v for k, v in (("unroll_length", args.unroll_length),
                                 ("num_minibatches", args.minibatches),
                                 ("num_updates_per_batch", args.epochs),
                                 ("learning_rate", args.learning_rate),
                                 ("learning_rate_schedule", args.lr_schedule),
                                 ("desired_kl", args.desired_kl),
                                 ("discounting", args.discount),
                                 ("gae_lambda", args.gae_lambda),
                                 ("entropy_cost", args.entropy_cost),
                                 ("symmetry_cost", args.symmetry_cost),
                                 ("reward_scaling", args.reward_scaling),
                                 ("max_grad_norm", args.max_grad_norm)) if v is not None}
  families = tuple(args.families.split(",")) if args.families else None
  cfg = make_config(args.preset, args.variant, args.envs, args.steps, args.seed, families,
                    args.checkpoint_every, args.reward, args.physics, args.steering,
                    args.max_bearing, args.random_initial_phase, args.linear_features,
                    args.normalize_lidar, args.max_noise_std,
                    reward_weights=[parse_reward_weight(t) for t in args.reward_weight or ()] or None,
                    **overrides)
  print(f"mjx_loco.train: preset {args.preset}, variant {args.variant}, "
        f"{cfg.ppo.num_envs} envs, {cfg.num_timesteps:,} steps "
        f"({cfg.num_iterations} iterations), devices {jax.local_devices()}", flush=True)
  summary = train(cfg, args.out, args.resume, progress=not args.no_progress,
                  evaluate=not args.no_eval, max_minutes=args.minutes,
                  evaluate_start=not args.no_eval_start,
                  background_compile=not args.no_background_compile, overwrite=args.overwrite)
  for key in ("eval_start", "eval_end"):
    if key in summary:
      print(key, json.dumps(summary[key], default=_json_default)[:2000])
  print(f"done: {summary['env_steps']:,} env steps; outputs in {summary['out_dir']}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
