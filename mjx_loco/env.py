"""Multi-task LiDAR navigation for the Laikago: the paper's POMDP as a Brax env.

Escontrela et al. 2020, section III-A. Every episode is a task: a terrain of
some family (``mjx_loco.terrain``), a start pose and a target. The robot sees
its LiDAR scan and proprioception, never the task or family id, and is
rewarded for its speed towards the target.

ENTRY POINTS
------------
::

    env = NavEnv(EnvConfig())                   # or brax.envs.get_environment('mjx_loco_nav')
    train_env = wrap_for_training(env, episode_length=3200, action_repeat=1)
    state = train_env.reset(jax.random.split(key, num_envs))     # batched
    state = train_env.step(state, actions)                         # (num_envs, action_size)

``wrap_for_training`` has the signature of Brax PPO's ``wrap_env_fn``
(``ppo.train(..., wrap_env_fn=wrap_for_training)``); it returns
``FreshTaskAutoReset(BatchEpisodeWrapper(env))``, our equivalents of Brax's
VmapWrapper + EpisodeWrapper + AutoResetWrapper. ``NavEnv.reset(rng)`` /
``NavEnv.step(state, action)`` are the single-environment Brax ``Env`` API
(vmappable: Brax's own VmapWrapper works too, only slower, see LiDAR below);
``reset_batch`` / ``reset_from_tasks`` / ``step_batch`` are the batched
forms that everything here uses. Brax's EpisodeWrapper and AutoResetWrapper
(``brax.envs.training.wrap``, what ``ppo.train`` uses without a
``wrap_env_fn``) are refused when ``step`` is traced: the env counts its own
steps (the EpisodeWrapper would add its count on top, halving the time
limit) and the AutoResetWrapper restores only ``pipeline_state`` and
``obs``, so the TG phase, the previous goal distance and the LiDAR history
would run on into the next episode.

OBSERVATION (a dict; ``observation_size`` gives the shapes)
-----------------------------------------------------------
``'lidar'``    (history_len * channels * azimuths,) the scan in [0, 1], 1 =
               miss (``lidar.observation``). NOT to be normalised: the
               network factory must feed it raw to the LiDAR encoder and
               apply Brax's ``preprocess_observations_fn`` only to
               ``NORMALIZED_OBS_KEYS``.
``'proprio'``  [a_{t-1} (action_size, the raw policy action), torso angular
               velocity in the trunk frame (3, rad/s), 12 joint angles (rad,
               SDK convention), roll, pitch (rad), s_TG (2 for PMTG, 0 for the
               reactive policy)]: ``PROPRIO_LAYOUT`` names the slices.
``'target'``   [g_d (m), sin g_h, cos g_h]: distance from the trunk origin
               to the target and the target's heading relative to the
               robot's yaw (as sin/cos, so the +-pi wrap is no jump).
``'privileged'`` (only with ``EnvConfig.privileged_obs``; for an asymmetric
               critic) trunk linear velocity in the trunk frame (3), trunk
               height above the terrain under it (1), the four toes' heights
               above the terrain (4), and a heading-aligned
               ``privileged_scan_size`` x ``privileged_scan_size`` grid of
               terrain heights relative to the trunk (spacing
               ``privileged_scan_spacing``).
No task id, family id, difficulty or terrain parameter is observed.

ACTION
------
``pmtg.action_to_targets`` after adding ``action_offset``: ``'none'`` (the
paper) or ``'open_loop_gait'``, the encoded ``pmtg.OPEN_LOOP_PARAMS`` trot, so
that a zero policy output already walks. The default ``PMTGConfig`` here uses
``squash='clip'``: Brax PPO's ``NormalTanhDistribution`` applies tanh itself.

REWARD AND TERMINATION
----------------------
r_t = (g_{d,t-1} - g_{d,t}) / dt (speed towards the target; dt = control_dt)
plus optional shaping terms, all weighted 0 in the paper preset
(``RewardConfig``). g_d is measured from the trunk origin, which is where the
terrain puts the target's height (ground + NOMINAL_HEIGHT).

Terminal events (``info['truncation'] = 0``): success (trunk origin within
r_g of the target, ``terrain.reached_target``), fall (any trunk box point
below the terrain, tilt beyond ``fall_max_tilt_deg``, trunk origin less than
``fall_min_height`` above the terrain under it -- relative, so descending
stairs or stepping into a hole is no fall -- or, with ``shin_fall``, a knee
or shin point inside the terrain: the stand-in for shin collisions), leaving
the usable area (``terrain.outside_usable_area``) and non-finite physics.
The time limit truncates: ``done = 1`` with ``info['truncation'] = 1``, the
way Brax PPO expects, computed in one place (``step_batch``). The limit of an
episode is ``time_limit_factor * d_0 / time_limit_speed`` (default twice the
time d_0 takes at 0.5 m/s: 32 s for d_0 = 8 m), capped by
``max_episode_steps`` and by the wrapper's ``episode_length``. Evaluation
on winding scenes (a maze's route is much longer than d_0) may pass route
lengths to ``reset_from_tasks``: the limit then allows for the route.

METRICS
-------
``state.metrics`` holds per-step reward terms (``reward_*``) and episode
quantities that are non-zero only on an episode's final step (``tcr``,
``success``, ``fall``, ``out_of_bounds``, ``timeout``, ``nonfinite``,
``family``, ``difficulty``, ``mean_abs_action_change``, ``final_goal_distance``,
and per fall test ``fall_trunk``, ``fall_tilt``, ``fall_height``, ``fall_shin``,
``fall_obstacle``: which tests fired on a fall's final step, several at once
possibly, 0 for an episode that did not end in a fall),
so an episode's SUM of a metric is its value. ``BatchEpisodeWrapper`` keeps
those sums (plus ``sum_reward`` and ``length``) in ``info['episode_metrics']``
and sets ``info['episode_done']``, exactly Brax's EpisodeWrapper contract:
read ``info['episode_metrics'][name][info['episode_done'] > 0]``.
tcr = 1 on success, else clip(1 - g_{d,T} / g_{d,0}, 0, 1) (the paper's task
completion rate; a completed task counts as complete, not as 1 - r_g/d_0).
``mean_abs_action_change`` is the mean over the episode's steps and the 12
joints of |q*_t - q*_{t-1}| in rad (the paper's a_t are joint targets;
smoothness claim of PMTG vs reactive).

FRESH TASK PER EPISODE (``FreshTaskAutoReset``)
-----------------------------------------------
Brax's AutoResetWrapper restores each environment's FIRST state (the same
terrain forever). Ours gives every finished environment a new task drawn from
a task pool carried in the state, and leaves unfinished environments
bit-identical (they are not written). Why a pool: a task costs a terrain
generation with a path check, start kinematics and a LiDAR scan, far more
than the reset itself; and copying every environment's terrain on every step
(a ``jnp.where`` over all of them, 362 kB each on the default grid) would cost
more than 5% of a step. So:

* The pool holds ``pool_size`` ready tasks (terrain, start Data
  (``start_data``), noise-free first LiDAR ranges). Every
  ``pool_refresh_interval`` steps one chunk of ``pool_refresh`` slots is
  regenerated (a batch-level ``lax.cond``: the other steps skip it), cycling
  through the pool, with one family's generator (a scalar ``lax.switch``: one
  family evaluated); slot families follow the terrain weights
  (``terrain.pool_family_counts`` over chunks). A slot is regenerated every
  ``pool_size / pool_refresh * pool_refresh_interval`` steps. Why chunks at an
  interval: a generation is a chain of small dependent kernels (the path
  check's and the ray cast's while loops) whose latency, not work, would be
  paid on every step.
* A finished environment draws a slot of its curriculum level uniformly
  (never the slot it just used) with its own key; the start state, first
  scan (fresh noise) and observation are gathered from the slot.
* Only the finished environments are written, by scatter, in rounds of at
  most ``ceil(reset_capacity * num_envs)`` environments (a batch-level
  while loop: zero rounds when none finished, one in the usual case, more in
  bursts such as the first falls of a fresh policy). Every finished
  environment gets a new task in the same step; ``info['reset_rounds']``
  says how many rounds it took.
* NaN guard: an environment whose physics is non-finite is done (terminal),
  its reward is 0, its observation is zeroed, it is reset like any finished
  one and counted (episode metric ``nonfinite``; ``info['nonfinite_count']``
  is the running total of the batch).
* The terrain-change signal: ``info['new_task']`` is 1 on every step where
  an environment got a new task (= its ``done``); the task in effect is
  ``info['task']`` (family, difficulty, level, key, start, target, ...).

Checkpointing: every task regenerates from ``(task.key, task.family,
task.difficulty)`` (``terrain.sample_task_of_family``). The wrapper state
holds the per-env PRNG keys ``info['rng']``, the curriculum levels
``info['task'].level``, the batch step counter ``info['batch_step']`` (the
sequential schedule's clock) and the pool (``info['pool']``: its slot tasks
with their keys, its cursor and generation counter and key).

CURRICULUM AND SCHEDULE
-----------------------
``CurriculumConfig`` (off in the paper preset): ``levels`` difficulty levels
from ``min_difficulty`` to ``max_difficulty``; the pool holds
``pool_size / levels`` slots per level; a finished episode moves its
environment up a level when tcr >= ``promote_tcr``, down when tcr <
``demote_tcr`` (legged_gym style; ``curriculum_update``). The terrain
config's ``schedule='sequential'`` trains one family at a time: the family is
``terrain.sequential_family`` of the run's environment-step count
(``batch_step * num_envs * replicas``: every device's batch steps together,
``wrap_for_training(..., replicas=jax.device_count())``), the pool is regenerated
whole when the family changes, so every task drawn from that step on is of
the new family.

MOVING OBSTACLES (evaluation model)
-----------------------------------
With ``model_variant='eval'`` the model carries a pool of mocap capsules
(``robot.build_spec``), parked below the terrain. A task that has an
``obstacles`` field (``ObstaclePaths``, e.g. ``scenes.SceneTask``: the people
of the dynamic_env scene) moves them: obstacle i walks its closed polyline at
its speed, a pure function of the episode time (``obstacle_xy``), standing on
the terrain. Their poses are set at the start (so the first scan sees them)
and before every policy step's physics (time = steps * control_dt at the
step's end), so the feet collide with them and the LiDAR (``mjx.ray``) sees
them. The trunk has no collision geom (the terrain contact is a JAX test, see
the robot model), so a trunk touching an active capsule is tested the same
way and ends the episode as a ``fall``. Tasks without the field (every
training family) leave ``TaskState.obstacles`` None: nothing is computed and
the state is as before. The training model has no obstacle bodies: tasks
with obstacles are refused there (ValueError).

LIDAR
-----
``lidar.update`` scans every ``refresh_interval`` policy steps. In
``step_batch`` it is called on the whole batch, so its ``lax.cond`` really
skips the ray cast on the other steps; under Brax's VmapWrapper (the
single-env ``step``) the cond becomes a select and the cast runs every step
(correct, slower).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax import envs as brax_envs
from brax.envs.base import Env, State, Wrapper
from mujoco import mjx

from mjx_loco import heightfield, lidar, pmtg, robot, terrain
from mjx_loco.config_numbers import store_python_numbers
from mjx_loco.heightfield import GridConfig

ACTION_OFFSETS = ("none", "open_loop_gait")
MODEL_VARIANTS = ("train", "eval")
OBS_KEYS = ("lidar", "proprio", "target")
PRIVILEGED_KEY = "privileged"
# The keys the network may normalise with Brax's running statistics. 'lidar'
# is already in [0, 1] and has near-constant rays (the sky): never normalise.
NORMALIZED_OBS_KEYS = ("proprio", "target", PRIVILEGED_KEY)
RAW_OBS_KEYS = ("lidar",)

# The fall tests (``NavEnv._terminal_flags``): what a fall episode's
# ``fall_<cause>`` metrics tell apart. Not exclusive: a trunk that tips over
# may fire the tilt, height and trunk tests on the same step.
FALL_CAUSES = ("trunk", "tilt", "height", "shin", "obstacle")
# Episode quantities emitted on the final step only (an episode's sum = value).
EPISODE_METRICS = ("tcr", "success", "fall", "out_of_bounds", "timeout", "nonfinite",
                   "family", "difficulty", "mean_abs_action_change",
                   "final_goal_distance") + tuple(f"fall_{c}" for c in FALL_CAUSES)
REWARD_TERMS = ("progress", "success", "fall", "alive", "action_rate", "orientation", "torque")

_FOOT_RADIUS = 0.0265  # toe sphere (models/laikago.xml, class "foot")


# ----------------------------------------------------------------------------
# Configuration


def _err(name: str, value: Any, accepted: str) -> ValueError:
  return ValueError(f"{name}={value!r} is invalid: accepted range is {accepted}")


def _check_real(name, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
  ok = (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        and math.isfinite(float(value))
        and (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi))
  if not ok:
    raise _err(name, value, f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}")


def _check_int(name, value, lo, hi=None):
  ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= lo \
      and (hi is None or value <= hi)
  if not ok:
    raise _err(name, value, f"integers in [{lo}, {'inf' if hi is None else hi}]")


@dataclasses.dataclass(frozen=True)
class RewardConfig:
  """Reward weights. The paper's reward is ``progress`` alone (weight 1).

  Attributes:
    progress: weight of (g_{d,t-1} - g_{d,t}) / dt, m/s towards the target.
    success: bonus on the step the target is reached.
    fall: penalty (subtracted) on the step of a fall.
    alive: bonus per step (subtract by giving a negative weight).
    action_rate: penalty on the mean over joints of (q*_t - q*_{t-1})^2 / dt^2.
    orientation: penalty on roll^2 + pitch^2 (rad^2).
    torque: penalty on the mean over joints of (tau / tau_max)^2 at the last
      physics step.
  """

  progress: float = 1.0
  success: float = 0.0
  fall: float = 0.0
  alive: float = 0.0
  action_rate: float = 0.0
  orientation: float = 0.0
  torque: float = 0.0

  def __post_init__(self):
    store_python_numbers(self)
    for f in dataclasses.fields(self):
      _check_real(f"reward.{f.name}", getattr(self, f.name), -1e6, 1e6)


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
  """Per-environment difficulty levels, promoted/demoted on episode tcr.

  Attributes:
    enabled: off in the paper preset (every task at ``TerrainConfig.difficulty``).
    levels: number of difficulty levels (>= 2 when enabled).
    min_difficulty, max_difficulty: difficulty of the lowest / highest level.
    initial_max_level: new environments start at a level drawn uniformly
      from [0, initial_max_level] (legged_gym's max_init_terrain_level).
    promote_tcr: an episode with tcr >= this moves its env one level up.
    demote_tcr: an episode with tcr < this moves its env one level down.
  """

  enabled: bool = False
  levels: int = 10
  min_difficulty: float = 0.0
  max_difficulty: float = 1.0
  initial_max_level: int = 0
  promote_tcr: float = 0.8
  demote_tcr: float = 0.4

  def __post_init__(self):
    store_python_numbers(self)
    if not isinstance(self.enabled, bool):
      raise _err("curriculum.enabled", self.enabled, "True or False")
    _check_int("curriculum.levels", self.levels, 2 if self.enabled else 1, 1000)
    _check_real("curriculum.min_difficulty", self.min_difficulty, 0.0, 1.0)
    _check_real("curriculum.max_difficulty", self.max_difficulty, self.min_difficulty, 1.0)
    _check_int("curriculum.initial_max_level", self.initial_max_level, 0, self.levels - 1)
    _check_real("curriculum.promote_tcr", self.promote_tcr, 0.0, 1.0)
    _check_real("curriculum.demote_tcr", self.demote_tcr, 0.0, self.promote_tcr)

  @property
  def num_levels(self) -> int:
    return self.levels if self.enabled else 1

  def level_difficulties(self, default: float) -> np.ndarray:
    if not self.enabled:
      return np.array([default], np.float32)
    return np.linspace(self.min_difficulty, self.max_difficulty, self.levels).astype(np.float32)


def _default_pmtg() -> pmtg.PMTGConfig:
  return pmtg.PMTGConfig(squash="clip")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
  """Everything static about the environment (hashable).

  The defaults are the paper preset: 1 kHz physics / 100 Hz policy, PMTG,
  the default VLP-16 pattern, the progress reward alone, no curriculum, the
  mixed family schedule, no privileged observation.

  Attributes:
    terrain: task distribution and the grid (``terrain.TerrainConfig``).
    physics: PD physics (``robot.physics_preset('paper')``).
    pmtg: action space (``squash='clip'`` for Brax's tanh policies).
    lidar: scan pattern and refresh (``lidar.LidarConfig``).
    model_variant: 'train' (robot + terrain) or 'eval' (plus the movable
      obstacles of the held-out scenes; parked unless a scene moves them).
    action_offset: 'none' or 'open_loop_gait' (module doc).
    time_limit_speed: m/s; the time limit is time_limit_factor * d_0 / this.
    time_limit_factor: how many times over the time d_0 takes at that speed.
    max_episode_steps: optional cap (policy steps) on every episode.
    fall_max_tilt_deg: tilt of the trunk's z axis from vertical that is a fall.
    fall_min_height: trunk origin above the terrain under it below which the
      robot has fallen (m; standing is NOMINAL_HEIGHT = 0.43).
    fall_trunk_clearance: a trunk box point less than this above the
      terrain is a fall (m; 0 = touching).
    shin_fall: a knee/shin point inside the terrain ends the episode as a
      fall (the stand-in for shin collisions, ``PhysicsConfig.shin_collision``).
    spawn_height_margin: the robot starts this much above the standing height
      over the start (m): the spawn patch may have up to
      ``terrain.spawn_flatness`` of relief under the feet.
    random_initial_phase: start the TG at a random phase (else 0).
    reward: ``RewardConfig``.
    curriculum: ``CurriculumConfig``.
    privileged_obs: add the 'privileged' observation (module doc).
    privileged_scan_size, privileged_scan_spacing: its height grid.
    pool_size: tasks in the fresh-task pool (per device), a multiple of
      ``curriculum.num_levels * pool_refresh``; None: ``num_levels *
      pool_refresh * max(active families, ceil(16 / num_levels))`` (512
      without a curriculum, 3840 with 10 levels), see ``pool_slots``.
    pool_refresh: pool slots regenerated at a time (one chunk, one family).
    pool_refresh_interval: policy steps between chunk regenerations.
    reset_capacity: fraction of the batch reset per scatter round; more
      finished envs in one step take more rounds (module doc).
  """

  terrain: terrain.TerrainConfig = terrain.TerrainConfig()
  physics: robot.PhysicsConfig = robot.physics_preset("paper")
  pmtg: pmtg.PMTGConfig = dataclasses.field(default_factory=_default_pmtg)
  lidar: lidar.LidarConfig = lidar.LidarConfig()
  model_variant: str = "train"
  action_offset: str = "none"
  time_limit_speed: float = 0.5
  time_limit_factor: float = 2.0
  max_episode_steps: Optional[int] = None
  fall_max_tilt_deg: float = 60.0
  fall_min_height: float = 0.15
  fall_trunk_clearance: float = 0.0
  shin_fall: bool = True
  spawn_height_margin: float = 0.03
  random_initial_phase: bool = False
  reward: RewardConfig = RewardConfig()
  curriculum: CurriculumConfig = CurriculumConfig()
  privileged_obs: bool = False
  privileged_scan_size: int = 7
  privileged_scan_spacing: float = 0.15
  pool_size: Optional[int] = None
  pool_refresh: int = 32
  pool_refresh_interval: int = 10
  reset_capacity: float = 0.0625

  def __post_init__(self):
    store_python_numbers(self)
    checks = (("terrain", terrain.TerrainConfig), ("physics", robot.PhysicsConfig),
              ("pmtg", pmtg.PMTGConfig), ("lidar", lidar.LidarConfig),
              ("reward", RewardConfig), ("curriculum", CurriculumConfig))
    for name, cls in checks:
      if not isinstance(getattr(self, name), cls):
        raise _err(name, getattr(self, name), f"a {cls.__module__}.{cls.__name__}")
    if self.model_variant not in MODEL_VARIANTS:
      raise ValueError(f"model_variant={self.model_variant!r} is invalid: accepted values are "
                       f"{MODEL_VARIANTS}")
    if self.action_offset not in ACTION_OFFSETS:
      raise ValueError(f"action_offset={self.action_offset!r} is invalid: accepted values are "
                       f"{ACTION_OFFSETS}")
    if self.action_offset == "open_loop_gait" and self.pmtg.action_mode != "pmtg":
      raise ValueError("action_offset='open_loop_gait' is invalid with pmtg.action_mode="
                       f"{self.pmtg.action_mode!r}: accepted only with action_mode='pmtg'")
    _check_real("time_limit_speed", self.time_limit_speed, 0.0, 10.0, lo_open=True)
    _check_real("time_limit_factor", self.time_limit_factor, 0.0, 100.0, lo_open=True)
    if self.max_episode_steps is not None:
      _check_int("max_episode_steps", self.max_episode_steps, 1)
    _check_real("fall_max_tilt_deg", self.fall_max_tilt_deg, 0.0, 180.0, lo_open=True)
    _check_real("fall_min_height", self.fall_min_height, 0.0, robot.NOMINAL_HEIGHT, hi_open=True)
    _check_real("fall_trunk_clearance", self.fall_trunk_clearance, -0.2, 0.2)
    if not isinstance(self.shin_fall, bool):
      raise _err("shin_fall", self.shin_fall, "True or False")
    _check_real("spawn_height_margin", self.spawn_height_margin, 0.0, 0.5)
    for name in ("random_initial_phase", "privileged_obs"):
      if not isinstance(getattr(self, name), bool):
        raise _err(name, getattr(self, name), "True or False")
    _check_int("privileged_scan_size", self.privileged_scan_size, 1, 64)
    _check_real("privileged_scan_spacing", self.privileged_scan_spacing, 0.0, 2.0, lo_open=True)
    _check_int("pool_refresh", self.pool_refresh, 1)
    _check_int("pool_refresh_interval", self.pool_refresh_interval, 1)
    if self.pool_size is not None:
      _check_int("pool_size", self.pool_size, 2)
    unit, for_slots, for_families = self._pool_rule()
    if self.pool_slots % unit or self.pool_slots // unit < for_slots:
      raise _err("pool_size", self.pool_size,
                 f"multiples of curriculum.num_levels * pool_refresh = {unit} with at least "
                 "2 slots per level")
    if self.pool_slots // unit < for_families:
      n_active = len(self.terrain.active_families)
      raise _err("pool_size", self.pool_size,
                 f"at least {n_active * unit} (pool_refresh x levels x {n_active} active "
                 "families), so every family with a weight has a chunk on every level")
    _check_real("reset_capacity", self.reset_capacity, 0.0, 1.0, lo_open=True)

  @property
  def grid(self) -> GridConfig:
    return self.terrain.grid

  def _pool_rule(self) -> tuple[int, int, int]:
    """The pool-size rule, as (unit, fewest units for 2 slots per level, fewest
    units for a chunk of every active family on every level, 0 unless mixed).
    A pool is valid iff it holds a whole number of units, at least both
    fewest. One unit is a chunk (``pool_refresh`` slots) on every curriculum
    level: the refresh replaces one chunk, and a level's slots are whole
    chunks."""
    refresh, levels = self.pool_refresh, self.curriculum.num_levels
    for_families = (len(self.terrain.active_families) if self.terrain.schedule == "mixed"
                    else 0)
    return levels * refresh, -(-2 // refresh), for_families

  def with_pool_at_least(self, size: Optional[int]) -> "EnvConfig":
    """This config with the smallest valid pool of at least ``size`` tasks
    (``_pool_rule``); a size that is already valid is kept, so such configs
    are unchanged. ``size`` None: the default pool (``pool_slots``), which
    sizes itself. Used where a preset names a pool size but its families or
    curriculum levels may need more (``train.make_config``)."""
    if size is None:
      return dataclasses.replace(self, pool_size=None)
    _check_int("size", size, 1)
    unit, for_slots, for_families = self._pool_rule()
    return dataclasses.replace(self, pool_size=unit * max(-(-size // unit), for_slots,
                                                          for_families))

  @property
  def pool_slots(self) -> int:
    """The pool size in effect (``pool_size``, or its default when None)."""
    if self.pool_size is not None:
      return self.pool_size
    levels = self.curriculum.num_levels
    return levels * self.pool_refresh * max(len(self.terrain.active_families),
                                            -(-16 // levels))

  @property
  def control_dt(self) -> float:
    return self.physics.control_dt

  def time_limit_steps(self, d0) -> jax.Array:
    """Per-task time limit in policy steps (capped by ``max_episode_steps``)."""
    steps = jnp.ceil(self.time_limit_factor * d0 / self.time_limit_speed / self.control_dt)
    steps = steps.astype(jnp.int32)
    if self.max_episode_steps is not None:
      steps = jnp.minimum(steps, self.max_episode_steps)
    return jnp.maximum(steps, 1)

  @property
  def max_time_limit_steps(self) -> int:
    """The longest time limit any task of this config can get."""
    return int(self.time_limit_steps(jnp.float32(self.terrain.d0.hi)))


def time_limit_distance(d0, route_length) -> jax.Array:
  """The distance a time limit allows for: max(d_0, route length), d_0 where
  the route length is not finite (no route)."""
  d0 = jnp.asarray(d0, jnp.float32)
  route = jnp.asarray(route_length, jnp.float32)
  return jnp.where(jnp.isfinite(route), jnp.maximum(d0, route), d0)


def longest_time_limit(env_config, tasks, route_lengths=None) -> int:
  """The longest time limit (policy steps) of these tasks under an env config,
  with optional route lengths (``time_limit_distance``): a step cap under
  which every episode on them ends by itself."""
  d0 = jnp.asarray(tasks.d0)
  d = d0 if route_lengths is None else time_limit_distance(d0, route_lengths)
  return int(np.max(np.asarray(env_config.time_limit_steps(d))))


PRESETS = ("paper", "fast", "tiny")


def tiny_terrain() -> terrain.TerrainConfig:
  """A 6 x 6 m grid (151 x 151 vertices), d_0 in [2.5, 3.5] m, three families.

  The stairs are steep at every difficulty (0.12-0.17 m risers, 0.25-0.30 m
  treads): a flight of >= 3 steps, so its bottom lies more than
  NOMINAL_HEIGHT - fall_min_height below its top.
  """
  grid = GridConfig(size_x=6.0, size_y=6.0)
  stairs = terrain.StairsBounds(step_height=terrain.Bounds(0.12, 0.17),
                                step_length=terrain.Bounds(0.25, 0.30))
  return terrain.TerrainConfig(grid=grid, d0=terrain.Bounds(2.5, 3.5),
                               weights={"flat": 2.0, "rugged": 1.0, "stairs_down": 1.0},
                               families=terrain.FamilyBounds(stairs_down=stairs))


def env_preset(name: str, **overrides) -> EnvConfig:
  """Named configurations; keyword arguments override fields.

  ``paper``: the defaults (module doc). ``fast``: 500 Hz physics, same
  100 Hz policy. ``tiny``: a CPU test/smoke configuration with every feature
  on at toy size -- ``tiny_terrain()``, fast physics, a 16 x 8 LiDAR, the
  curriculum (3 levels), the privileged observation, a 24-task pool
  refreshed 2 slots every 2 steps, a reset capacity of a quarter of the batch.
  """
  if name == "paper":
    base = EnvConfig()
  elif name == "fast":
    base = EnvConfig(physics=robot.physics_preset("fast"))
  elif name == "tiny":
    base = EnvConfig(terrain=tiny_terrain(), physics=robot.physics_preset("fast"),
                     lidar=lidar.LidarConfig(channels=16, azimuths=8),
                     curriculum=CurriculumConfig(enabled=True, levels=3),
                     privileged_obs=True, pool_size=24, pool_refresh=2,
                     pool_refresh_interval=2, reset_capacity=0.25)
  else:
    raise ValueError(f"preset={name!r} is invalid: accepted values are {PRESETS}")
  return dataclasses.replace(base, **overrides)


# ----------------------------------------------------------------------------
# Per-environment state pieces


class ObstaclePaths(NamedTuple):
  """Where the evaluation model's movable obstacles walk (batched: leading env axis).

  Obstacle i walks the closed polyline ``waypoints[i]`` (the last point leads
  back to the first; A, B, B, A is a there-and-back walk) at ``speed[i]``,
  starting ``offset[i]`` metres along it at t = 0. Inactive ones stay parked.
  One row per obstacle body of the model (``NavEnv.num_obstacles``).
  """

  waypoints: jax.Array  # (num_obstacles, K, 2) world x, y (m)
  speed: jax.Array      # (num_obstacles,) m/s along the path
  offset: jax.Array     # (num_obstacles,) arc length (m) at t = 0
  active: jax.Array     # (num_obstacles,) bool


def obstacle_xy(paths: ObstaclePaths, t) -> jax.Array:
  """Positions (num_obstacles, 2) of one environment's obstacles at episode time ``t`` (s).

  Constant speed along each closed polyline: a pure function of time, so
  nothing is carried in the state and a replay is exact.
  """
  w = jnp.asarray(paths.waypoints, jnp.float32)
  nxt = jnp.roll(w, -1, axis=-2)
  seg = jnp.linalg.norm(nxt - w, axis=-1)                  # (N, K)
  end = jnp.cumsum(seg, axis=-1)
  total = jnp.maximum(end[:, -1], 1e-6)
  s = jnp.mod(paths.offset + paths.speed * t, total)       # (N,)
  k = jnp.minimum(jnp.sum(end <= s[:, None], axis=-1), w.shape[-2] - 1)
  rows = jnp.arange(w.shape[0])
  seg_k = seg[rows, k]
  frac = jnp.clip((s - (end[rows, k] - seg_k)) / jnp.maximum(seg_k, 1e-6), 0.0, 1.0)
  return w[rows, k] + frac[:, None] * (nxt[rows, k] - w[rows, k])


class TaskState(NamedTuple):
  """The task an environment is on (batched: leading env axis).

  ``key``, ``family`` and ``difficulty`` regenerate it (heights to float32 rounding)
  (``terrain.sample_task_of_family``). ``level`` is the curriculum level
  (0 without a curriculum); ``slot`` the pool slot it came from (-1: none).
  ``obstacles``: the moving obstacles' paths of a task that has them (module
  doc), else None (no leaves: training states are unchanged).
  """

  family: jax.Array
  difficulty: jax.Array
  level: jax.Array
  key: jax.Array
  start: jax.Array
  yaw: jax.Array
  target: jax.Array
  d0: jax.Array
  params: jax.Array
  slot: jax.Array
  obstacles: Optional[ObstaclePaths] = None


class PreparedTask(NamedTuple):
  """Everything an episode start needs that does not depend on the env's key."""

  task: TaskState
  hfield: jax.Array          # (nrow * ncol,) MuJoCo hfield data in [0, 1]
  pyramid: lidar.HeightPyramid
  data: mjx.Data             # at the start pose, kinematics on this terrain (start_data)
  ranges: jax.Array          # noise-free first LiDAR ranges (num_rays,), inf = miss


# The state.info entries an episode start overwrites (plus pipeline_state, obs).
RESET_INFO_KEYS = ("task", "hfield", "pyramid", "lidar_history", "tg_state", "prev_action",
                   "prev_targets", "prev_goal_dist", "goal_dist0", "time_limit",
                   "action_change_sum")


def _task_state(task: terrain.Task, level, slot) -> TaskState:
  return TaskState(family=task.family.astype(jnp.int32),
                   difficulty=task.difficulty.astype(jnp.float32),
                   level=jnp.asarray(level, jnp.int32) + jnp.zeros_like(task.family),
                   key=task.key, start=task.start, yaw=task.yaw, target=task.target,
                   d0=task.d0, params=task.params,
                   slot=jnp.asarray(slot, jnp.int32) + jnp.zeros_like(task.family),
                   obstacles=getattr(task, "obstacles", None))


def start_data(mx: mjx.Model, hfield: jax.Array, qpos: jax.Array,
               mocap_pos: Optional[jax.Array] = None) -> mjx.Data:
  """MJX data at rest at ``qpos`` with kinematics only (poses of bodies,
  geoms, sites: all an episode start reads).

  ``robot.reset_data`` runs a full ``mjx.forward`` (collisions, constraint
  solve); the first physics substep runs it again from qpos/qvel anyway, so
  the trajectory is bit-identical either way (checked over 20 policy steps
  on rugged terrain) and kinematics compiles ~4x faster (it is compiled
  into every program that regenerates pool tasks). Contacts, constraint and
  CoM fields are zeros until that first substep. ``mocap_pos``: the movable
  obstacles' poses (default: the model's, parked).
  """
  m = robot.with_terrain(mx, hfield)
  d = mjx.make_data(m)
  d = d.replace(qpos=qpos, qvel=jnp.zeros_like(d.qvel), ctrl=jnp.zeros_like(d.ctrl))
  if mocap_pos is not None:
    d = d.replace(mocap_pos=mocap_pos)
  return mjx.kinematics(m, d)


def _wrap_angle(a):
  return jnp.mod(a + jnp.pi, 2 * jnp.pi) - jnp.pi


def _rpy(quat):
  """Roll, pitch, yaw of a (w, x, y, z) quaternion, and the trunk z axis' world z."""
  w, x, y, z = quat[0], quat[1], quat[2], quat[3]
  roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
  yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
  up_z = 1 - 2 * (x * x + y * y)
  return roll, pitch, yaw, up_z


def reward_terms(w: RewardConfig, dt: float, prev_goal_dist, goal_dist, success, fall, quat,
                 d_targets, ctrl, finite) -> dict:
  """Each weighted reward term of a batch of steps (REWARD_TERMS; their sum
  is the reward). ``quat``: the trunk's (w, x, y, z) per env; ``d_targets``:
  this step's joint targets minus the last's (rad); ``ctrl``: the last
  physics step's torques. A non-finite step (``finite`` False) gets 0 in
  every term, so a blow-up never reaches the returns."""
  roll, pitch, _, _ = jax.vmap(_rpy)(quat)
  torque = ctrl / jnp.asarray(robot.TORQUE_LIMIT)
  terms = {"progress": w.progress * (prev_goal_dist - goal_dist) / dt,
           "success": w.success * success,
           "fall": -w.fall * fall,
           "alive": w.alive * jnp.ones_like(goal_dist),
           "action_rate": -w.action_rate * jnp.mean(jnp.square(d_targets / dt), axis=-1),
           "orientation": -w.orientation * (roll ** 2 + pitch ** 2),
           "torque": -w.torque * jnp.mean(jnp.square(torque), axis=-1)}
  return {k: jnp.where(finite, jnp.nan_to_num(v.astype(jnp.float32)), 0.0)
          for k, v in terms.items()}


def _expand(tree):
  return jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], tree)


def _squeeze(tree):
  return jax.tree_util.tree_map(lambda x: x[0], tree)


# ----------------------------------------------------------------------------
# The environment


class NavEnv(Env):
  """The multi-task navigation POMDP (module doc). Pure functions of the state.

  Construct with an ``EnvConfig`` or keyword overrides of its fields:
  ``NavEnv(EnvConfig(...))`` or ``NavEnv(physics=robot.physics_preset('fast'))``.
  The MJX model is built and put once, shared by every environment; each
  environment carries its own terrain in ``state.info['hfield']``.
  """

  def __init__(self, config: Optional[EnvConfig] = None, **overrides):
    if config is None:
      config = EnvConfig(**overrides)
    elif overrides:
      config = dataclasses.replace(config, **overrides)
    if not isinstance(config, EnvConfig):
      raise _err("config", config, "an env.EnvConfig")
    self.config = config
    self.mj_model = robot.build_model(config.grid, config.physics, config.model_variant)
    self.mx = robot.put_model(self.mj_model)
    foot = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, robot.FOOT_GEOMS[0])
    self.foot_radius = float(self.mj_model.geom_size[foot][0]) if foot >= 0 else _FOOT_RADIUS
    pc = config.pmtg
    if config.action_offset == "open_loop_gait":
      offset = np.asarray(pmtg.tg_action(pc, pmtg.make_tg_params(pc, **pmtg.OPEN_LOOP_PARAMS)))
    else:
      offset = np.zeros(pmtg.action_size(pc))
    self.action_offset = np.asarray(offset, np.float32)
    # PMTG resets into the TG's own neutral leg (no rocking at low intensity).
    self.reset_pose = np.asarray(pmtg.tg_neutral_pose() if pc.action_mode == "pmtg"
                                 else robot.STANDING_POSE, np.float32)
    self._proprio_size = pmtg.action_size(pc) + 3 + robot.NUM_JOINTS + 2 + \
        pmtg.tg_observation_size(pc)
    # The movable obstacles (eval model only), in mocap order: parking poses
    # and capsule geometry (radius, axis z range above the body) for the
    # trunk contact test.
    mj = self.mj_model
    bodies = np.nonzero(mj.body_mocapid >= 0)[0]
    bodies = bodies[np.argsort(mj.body_mocapid[bodies])]
    self.num_obstacles = len(bodies)
    self.parked_obstacles = np.asarray(mj.body_pos[bodies], np.float32).reshape(-1, 3)
    geoms = [int(np.nonzero(mj.geom_bodyid == b)[0][0]) for b in bodies]
    self.obstacle_radius = np.asarray([mj.geom_size[g][0] for g in geoms], np.float32)
    self.obstacle_axis = np.asarray([[mj.geom_pos[g][2] - mj.geom_size[g][1],
                                      mj.geom_pos[g][2] + mj.geom_size[g][1]] for g in geoms],
                                    np.float32).reshape(-1, 2)

  # -- Brax Env API -----------------------------------------------------------

  @property
  def observation_size(self) -> dict:
    """Shapes of the observation dict, as Brax expects for dict observations."""
    sizes = {"lidar": (self.config.lidar.observation_size,),
             "proprio": (self._proprio_size,),
             "target": (3,)}
    if self.config.privileged_obs:
      sizes[PRIVILEGED_KEY] = (8 + self.config.privileged_scan_size ** 2,)
    return sizes

  @property
  def action_size(self) -> int:
    return pmtg.action_size(self.config.pmtg)

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def dt(self) -> float:
    return self.config.control_dt

  @property
  def proprio_layout(self) -> dict:
    """Slices of the 'proprio' observation by name."""
    a = self.action_size
    tg = pmtg.tg_observation_size(self.config.pmtg)
    j = robot.NUM_JOINTS
    return {"prev_action": slice(0, a), "gyro": slice(a, a + 3),
            "joint_angles": slice(a + 3, a + 3 + j), "roll": slice(a + 3 + j, a + 4 + j),
            "pitch": slice(a + 4 + j, a + 5 + j), "tg_state": slice(a + 5 + j, a + 5 + j + tg)}

  def reset(self, rng: jax.Array) -> State:
    """One environment (Brax API). A task from the configured mix."""
    return _squeeze(self.reset_batch(jnp.asarray(rng)[None]))

  def step(self, state: State, action: jax.Array) -> State:
    """One environment (Brax API): vmappable, no auto-reset."""
    _refuse_brax_episode_wrappers(state.info)
    return _squeeze(self.step_batch(_expand(state), jnp.asarray(action)[None]))

  def stand_action(self) -> np.ndarray:
    """The raw policy action that holds the reset pose (scripted baseline).

    PMTG: intensity at its lower end (0: no stride, no lift), the neutral
    pose's walking height, zero residuals; reactive: zero (STANDING_POSE).
    """
    pc = self.config.pmtg
    if pc.action_mode != "pmtg":
      return np.zeros(self.action_size, np.float32)
    mid = lambda name: float(np.mean(pc.param_range(name)))  # noqa: E731
    params = pmtg.make_tg_params(pc, frequency=mid("frequency"),
                                 intensity=pc.intensity_range[0], walking_height=0.32,
                                 swing_stance_ratio=mid("swing_stance_ratio"))
    return (np.asarray(pmtg.tg_action(pc, params)) - self.action_offset).astype(np.float32)

  def open_loop_action(self) -> np.ndarray:
    """The raw policy action of the open-loop trot (``pmtg.OPEN_LOOP_PARAMS``).

    It walks straight ahead along the robot's heading, blind to the target:
    the baseline of a policy that learned nothing but the gait.
    """
    pc = self.config.pmtg
    if pc.action_mode != "pmtg":
      raise ValueError(f"pmtg.action_mode={pc.action_mode!r} is invalid for the open-loop "
                       "gait: accepted value is 'pmtg' (the reactive policy has no TG)")
    params = pmtg.make_tg_params(pc, **pmtg.OPEN_LOOP_PARAMS)
    return (np.asarray(pmtg.tg_action(pc, params)) - self.action_offset).astype(np.float32)

  # -- Tasks --------------------------------------------------------------------

  def sample_tasks(self, keys: jax.Array, difficulty=None, step=0) -> terrain.Task:
    """One task per key under the configured schedule (``lax.switch`` over
    families under vmap: for resets that happen once, not per step)."""
    tc = self.config.terrain
    d = tc.difficulty if difficulty is None else difficulty
    diffs = jnp.broadcast_to(jnp.asarray(d, jnp.float32), keys.shape[:1])
    if tc.schedule == "sequential":
      fam = terrain.sequential_family(tc, step)
      return jax.vmap(lambda k, dd: terrain.sample_task_of_family(k, fam, tc, dd))(keys, diffs)
    return jax.vmap(lambda k, dd: terrain.sample_task(k, tc, dd))(keys, diffs)

  def prepare(self, tasks: terrain.Task, level=0, slot=-1) -> PreparedTask:
    """Terrain data, LiDAR pyramid, start Data and first ranges of a task batch."""
    cfg = self.config
    grid = cfg.grid
    pose = jnp.asarray(self.reset_pose)
    paths = getattr(tasks, "obstacles", None)
    if paths is not None:
      self._check_obstacle_paths(paths)

    def one(task, lvl, slt, paths):
      hfield = terrain.hfield_data(cfg.terrain, task)
      pyramid = lidar.build_pyramid(grid, hfield)
      qpos = robot.standing_qpos(task.start[0], task.start[1],
                                 task.start[2] + cfg.spawn_height_margin, task.yaw, pose)
      mocap = None if paths is None else self.obstacle_positions(paths, hfield, 0.0)
      data = start_data(self.mx, hfield, qpos, mocap)
      return _task_state(task, lvl, slt), hfield, pyramid, data

    n = tasks.family.shape[0]
    lvl = jnp.broadcast_to(jnp.asarray(level, jnp.int32), (n,))
    slt = jnp.broadcast_to(jnp.asarray(slot, jnp.int32), (n,))
    task_state, hfields, pyramids, data = jax.vmap(one)(tasks, lvl, slt, paths)
    # The first ranges as the step scans them: one cast over the batch's
    # rays, outside the vmap. The per-env cast under vmap gives the same
    # numbers to float32 rounding (tests/test_lidar.py), but vmap's rule for
    # its while loops re-batches their bodies: on CPU at XLA level 0 the
    # reset compiled in 27.7 s instead of 36.8 (compile_time.py, RESULTS.md).
    ranges = lidar.ranges_batch(cfg.lidar, grid, self.mx, data, hfields, pyramids)
    return PreparedTask(task_state, hfields, pyramids, data, ranges)

  # -- Moving obstacles (module doc) ---------------------------------------------------

  def _check_obstacle_paths(self, paths: ObstaclePaths) -> None:
    if self.num_obstacles == 0:
      raise ValueError(
          f"model_variant={self.config.model_variant!r} is invalid for tasks with moving "
          "obstacles (people): the model has no obstacle bodies; accepted is "
          "model_variant='eval' (or tasks without them: scenes.drop_people)")
    n = paths.active.shape[-1]
    if n != self.num_obstacles:
      raise ValueError(f"obstacle paths for {n} obstacles are invalid: accepted is one row per "
                       f"obstacle body of the model ({self.num_obstacles})")

  def obstacle_positions(self, paths: ObstaclePaths, hfield: jax.Array, t) -> jax.Array:
    """One environment's ``mocap_pos`` (num_obstacles, 3) at episode time ``t``:
    active obstacles on their path, standing on the terrain; the rest parked."""
    xy = obstacle_xy(paths, t)
    ground = heightfield.height_at(self.config.grid, self._heights(hfield), xy[:, 0], xy[:, 1])
    pos = jnp.concatenate([xy, ground[:, None]], axis=-1)
    return jnp.where(paths.active[:, None], pos, jnp.asarray(self.parked_obstacles))

  def obstacle_contact(self, data: mjx.Data, paths: ObstaclePaths) -> jax.Array:
    """True when the trunk box touches an active obstacle capsule (one env).

    The capsules are upright: the axis point nearest the trunk is taken at
    the trunk centre's height (clipped to the axis), then its distance to the
    trunk box in the trunk frame is compared with the radius.
    """
    trunk = robot.body_ids()["trunk"]
    centre, rot = data.xpos[trunk], data.xmat[trunk]
    base = data.mocap_pos
    axis = jnp.asarray(self.obstacle_axis)
    z = jnp.clip(centre[2], base[:, 2] + axis[:, 0], base[:, 2] + axis[:, 1])
    nearest = jnp.stack([base[:, 0], base[:, 1], z], axis=-1)
    local = (nearest - centre) @ rot                    # rot^T (p - c), row vectors
    excess = jnp.maximum(jnp.abs(local) - jnp.asarray(robot.TRUNK_HALF), 0.0)
    dist = jnp.linalg.norm(excess, axis=-1)
    return jnp.any(paths.active & (dist < jnp.asarray(self.obstacle_radius)))

  # -- Episode start --------------------------------------------------------------

  def episode_start(self, prep: PreparedTask, keys: jax.Array) -> dict:
    """The per-env fields of a fresh episode: pipeline_state, obs and the
    ``RESET_INFO_KEYS`` of info (a dict). ``keys``: one per environment."""
    cfg = self.config
    pc = cfg.pmtg

    def one(p: PreparedTask, key):
      k_noise, k_phase = jax.random.split(key)
      scan = lidar.normalize_ranges(cfg.lidar, p.ranges, k_noise)
      history = jnp.repeat(scan[None], cfg.lidar.history_len, axis=0)
      phase = (jax.random.uniform(k_phase, (), maxval=2 * jnp.pi)
               if cfg.random_initial_phase else jnp.float32(0.0))
      tg_state = pmtg.initial_tg_state(phase)
      tg_obs = (pmtg.tg_observation(tg_state) if pc.action_mode == "pmtg"
                else jnp.zeros((0,), jnp.float32))
      prev_action = jnp.zeros((self.action_size,), jnp.float32)
      g_d, _ = self._goal(p.data, p.task)
      obs = self._observation(p.data, p.hfield, p.task, history.reshape(-1), prev_action, tg_obs,
                              jnp.bool_(True))
      info = dict(task=p.task, hfield=p.hfield, pyramid=p.pyramid, lidar_history=history,
                  tg_state=tg_state, prev_action=prev_action,
                  prev_targets=jnp.asarray(self.reset_pose), prev_goal_dist=g_d, goal_dist0=g_d,
                  time_limit=cfg.time_limit_steps(p.task.d0),
                  action_change_sum=jnp.float32(0.0))
      return dict(pipeline_state=p.data, obs=obs, info=info)

    return jax.vmap(one)(prep, keys)

  def _initial_state(self, start: dict, rng: jax.Array) -> State:
    n = rng.shape[0]
    info = dict(start["info"])
    history = info.pop("lidar_history")
    info["lidar"] = lidar.LidarState(history=history, tick=jnp.zeros((n,), jnp.int32))
    info.update(rng=rng, steps=jnp.zeros((n,), jnp.int32), truncation=jnp.zeros((n,)),
                nonfinite=jnp.zeros((n,)))
    zeros = jnp.zeros((n,))
    metrics = {f"reward_{t}": zeros for t in REWARD_TERMS}
    metrics.update({m: zeros for m in EPISODE_METRICS})
    return State(pipeline_state=start["pipeline_state"], obs=start["obs"], reward=zeros,
                 done=zeros, metrics=metrics, info=info)

  def reset_from_tasks(self, tasks: terrain.Task, rng: jax.Array, level=0,
                       route_length: Optional[jax.Array] = None) -> State:
    """A batch of environments on given tasks (one per row of ``tasks``).

    ``rng``: (num_envs, 2) per-environment keys (noise, TG phase, later
    steps). For evaluation and tests; training uses ``FreshTaskAutoReset``.
    ``route_length`` (num_envs,), optional: the time limit allows for
    max(d_0, route_length) instead of d_0 (``terrain.route_length``: winding
    evaluation scenes); a non-finite entry (no route) keeps d_0.
    """
    k_start, k_run = jax.vmap(jax.random.split, out_axes=1)(rng)
    prep = self.prepare(tasks, level)
    start = self.episode_start(prep, k_start)
    if route_length is not None:
      start["info"]["time_limit"] = self.config.time_limit_steps(
          time_limit_distance(tasks.d0, route_length))
    return self._initial_state(start, k_run)

  def reset_batch(self, rng: jax.Array) -> State:
    """``rng`` (num_envs, 2): each environment on a task from its own key."""
    k_task, k_env = jax.vmap(jax.random.split, out_axes=1)(rng)
    cc = self.config.curriculum
    level = 0
    difficulty = float(cc.level_difficulties(self.config.terrain.difficulty)[0])
    tasks = self.sample_tasks(k_task, difficulty)
    return self.reset_from_tasks(tasks, k_env, level)

  # -- Read-outs --------------------------------------------------------------------

  def _goal(self, data, task):
    base = data.qpos[:3]
    g_d = jnp.linalg.norm(task.target - base)
    _, _, yaw, _ = _rpy(data.qpos[3:7])
    delta = task.target[:2] - base[:2]
    g_h = _wrap_angle(jnp.arctan2(delta[1], delta[0]) - yaw)
    return g_d, g_h

  def _heights(self, hfield):
    # decode + height_at fuse into the gather (only the looked-up vertices
    # are decoded; checked on the optimised HLO).
    return heightfield.decode(self.config.grid, hfield)

  def _privileged(self, data, hfield):
    cfg = self.config
    grid = cfg.grid
    H = self._heights(hfield)
    base = data.qpos[:3]
    rot = data.xmat[robot.body_ids()["trunk"]]
    lin_vel = rot.T @ data.qvel[:3]
    ground = heightfield.height_at(grid, H, base[0], base[1])
    feet = robot.foot_positions(data)
    foot_h = feet[:, 2] - self.foot_radius - heightfield.height_at(grid, H, feet[:, 0], feet[:, 1])
    _, _, yaw, _ = _rpy(data.qpos[3:7])
    n = cfg.privileged_scan_size
    offs = (jnp.arange(n, dtype=jnp.float32) - (n - 1) / 2) * cfg.privileged_scan_spacing
    fx, fy = jnp.meshgrid(offs, offs, indexing="ij")
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    px = base[0] + c * fx - s * fy
    py = base[1] + s * fx + c * fy
    scan = heightfield.height_at(grid, H, px.reshape(-1), py.reshape(-1)) - base[2]
    return jnp.concatenate([lin_vel, (base[2] - ground)[None], foot_h, scan])

  def _observation(self, data, hfield, task, lidar_obs, prev_action, tg_obs, finite):
    q = data.qpos
    roll, pitch, _, _ = _rpy(q[3:7])
    g_d, g_h = self._goal(data, task)
    obs = {"lidar": lidar_obs,
           "proprio": jnp.concatenate([prev_action, data.qvel[3:6], q[7:7 + robot.NUM_JOINTS],
                                       roll[None], pitch[None], tg_obs]),
           "target": jnp.stack([g_d, jnp.sin(g_h), jnp.cos(g_h)])}
    if self.config.privileged_obs:
      obs[PRIVILEGED_KEY] = self._privileged(data, hfield)
    # A blown-up environment must not poison the batch (normaliser, losses).
    return jax.tree_util.tree_map(lambda x: jnp.where(finite, jnp.nan_to_num(x), 0.0), obs)

  def _terminal_flags(self, data, hfield, task):
    """(fall, success, out, causes): ``causes`` maps each of FALL_CAUSES to
    its test's verdict (False where the test is off); fall is their OR."""
    cfg = self.config
    grid = cfg.grid
    H = self._heights(hfield)
    base = data.qpos[:3]
    _, _, _, up_z = _rpy(data.qpos[3:7])
    ground = heightfield.height_at(grid, H, base[0], base[1])
    no = jnp.zeros((), bool)
    causes = {
        "trunk": robot.trunk_ground_clearance(grid, H, data) < cfg.fall_trunk_clearance,
        "tilt": up_z < math.cos(math.radians(cfg.fall_max_tilt_deg)),
        "height": (base[2] - ground) < cfg.fall_min_height,
        "shin": robot.shin_ground_clearance(grid, H, data) < 0.0 if cfg.shin_fall else no,
        "obstacle": (self.obstacle_contact(data, task.obstacles)
                     if task.obstacles is not None else no)}
    fall = functools.reduce(jnp.logical_or, causes.values())
    success = terrain.reached_target(cfg.terrain, task, base)
    out = terrain.outside_usable_area(cfg.terrain, base[:2])
    return fall, success, out, causes

  def foot_heights(self, state: State) -> jax.Array:
    """Toe bottoms above the terrain under them, (num_envs, 4) (FR, FL, RR, RL)."""
    grid = self.config.grid

    def one(data, hfield):
      feet = robot.foot_positions(data)
      ground = heightfield.height_at(grid, self._heights(hfield), feet[:, 0], feet[:, 1])
      return feet[:, 2] - self.foot_radius - ground

    return jax.vmap(one)(state.pipeline_state, state.info["hfield"])

  # -- The step ----------------------------------------------------------------

  def step_batch(self, state: State, action: jax.Array,
                 max_steps: Optional[int] = None) -> State:
    """Every environment one policy step; no reset. THE one place where the
    reward, termination and truncation are computed.

    ``max_steps`` (static) caps the time limit (the wrapper's episode_length).
    An environment already done keeps stepping (static shapes); callers that
    do not auto-reset must mask what follows its first ``done``.
    """
    cfg = self.config
    pc = cfg.pmtg
    info = dict(state.info)
    task: TaskState = info["task"]
    hfield = info["hfield"]
    action = jnp.asarray(action, jnp.float32)
    action_ok = jnp.all(jnp.isfinite(action), axis=-1)
    action = jnp.where(action_ok[:, None], action, 0.0)

    targets, tg_state, tg_obs = pmtg.action_to_targets(pc, action + self.action_offset,
                                                       info["tg_state"], cfg.control_dt)
    data = state.pipeline_state
    if task.obstacles is not None:
      # The obstacles' poses at the end of this step, set before the physics
      # (foot contacts) and the scan; a pure function of the episode time.
      t = (info["steps"] + 1).astype(jnp.float32) * cfg.control_dt
      data = data.replace(mocap_pos=jax.vmap(self.obstacle_positions)(task.obstacles, hfield, t))
    data = jax.vmap(robot.physics_step, in_axes=(None, 0, 0, 0, None))(
        self.mx, data, hfield, targets, cfg.physics)
    finite = jax.vmap(robot.is_finite)(data) & action_ok

    rng, k_noise = jax.vmap(jax.random.split, out_axes=1)(info["rng"])

    def scan_all():
      def safe(d, ok):
        # A NaN pose would send every ray to its iteration cap: cast from a
        # harmless pose instead (the observation is zeroed anyway).
        return d.replace(site_xpos=jnp.where(ok, d.site_xpos, 0.0),
                         site_xmat=jnp.where(ok, d.site_xmat, jnp.eye(3)),
                         geom_xpos=jnp.where(ok, d.geom_xpos, 0.0),
                         geom_xmat=jnp.where(ok, d.geom_xmat, jnp.eye(3)))
      # One cast over the whole batch (same numbers as a per-env scan under
      # vmap): it compacts the leftover rays across all environments, 3.3x
      # faster than the vmapped per-env cast for 4096 envs on an H100
      # (benchmarks/RESULTS.md, LiDAR).
      return lidar.scan_batch(cfg.lidar, cfg.grid, self.mx, jax.vmap(safe)(data, finite),
                              hfield, k_noise, info["pyramid"])

    lidar_state = lidar.update(cfg.lidar, info["lidar"], scan_all)

    g_d, _ = jax.vmap(self._goal)(data, task)
    g_d = jnp.where(finite, g_d, info["prev_goal_dist"])
    fall, success, out, causes = jax.vmap(self._terminal_flags)(data, hfield, task)
    # Exclusive causes, most specific first: a blown-up state says nothing.
    nonfinite = ~finite
    success = success & finite
    fall = fall & finite & ~success
    out = out & finite & ~success & ~fall
    terminated = nonfinite | success | fall | out

    steps = info["steps"] + 1
    limit = info["time_limit"] if max_steps is None else jnp.minimum(info["time_limit"], max_steps)
    truncation = (steps >= limit) & ~terminated
    done = terminated | truncation

    # Reward (paper: progress only; the rest weighted 0 by default).
    d_targets = targets - info["prev_targets"]
    terms = reward_terms(cfg.reward, cfg.control_dt, info["prev_goal_dist"], g_d, success, fall,
                         data.qpos[:, 3:7], d_targets, data.ctrl, finite)
    reward = sum(terms.values())

    # Episode metrics, non-zero on the final step only.
    action_change = info["action_change_sum"] + jnp.where(
        finite, jnp.mean(jnp.abs(d_targets), axis=-1), 0.0)
    tcr = jnp.where(success, 1.0, jnp.clip(1.0 - g_d / jnp.maximum(info["goal_dist0"], 1e-6),
                                           0.0, 1.0))
    f = done.astype(jnp.float32)
    metrics = {f"reward_{k}": v for k, v in terms.items()}
    metrics.update(tcr=f * tcr, success=f * success, fall=f * fall, out_of_bounds=f * out,
                   timeout=f * truncation, nonfinite=f * nonfinite,
                   family=f * task.family, difficulty=f * task.difficulty,
                   mean_abs_action_change=f * action_change / steps,
                   final_goal_distance=f * g_d)
    metrics.update({f"fall_{c}": f * (fall & causes[c]) for c in FALL_CAUSES})

    lidar_obs = lidar.observation(cfg.lidar, lidar_state)
    obs = jax.vmap(self._observation)(data, hfield, task, lidar_obs, action, tg_obs, finite)

    info.update(tg_state=tg_state, lidar=lidar_state, prev_action=action, prev_targets=targets,
                prev_goal_dist=g_d, steps=steps, truncation=truncation.astype(jnp.float32),
                action_change_sum=action_change, rng=rng,
                nonfinite=nonfinite.astype(jnp.float32))
    return State(pipeline_state=data, obs=obs, reward=reward, done=f, metrics=metrics, info=info)


brax_envs.register_environment("mjx_loco_nav", NavEnv)


# ----------------------------------------------------------------------------
# Episode bookkeeping (the equivalent of Brax's VmapWrapper + EpisodeWrapper)


class BatchEpisodeWrapper(Wrapper):
  """Batched reset/step with Brax's episode bookkeeping.

  ``reset(rng)`` takes (num_envs, 2) keys. ``step`` zeroes ``info['steps']``
  and the episode sums of environments that were done on the previous step
  (as Brax's AutoResetWrapper + EpisodeWrapper do), steps the batch with the
  time limit capped at ``episode_length``, and keeps ``info['episode_metrics']``
  (per-episode sums of ``state.metrics``, plus ``sum_reward`` and ``length``)
  and ``info['episode_done']``. Truncation comes from the env alone.
  """

  def __init__(self, env: NavEnv, episode_length: Optional[int] = None):
    super().__init__(env)
    if episode_length is not None:
      _check_int("episode_length", episode_length, 1)
    self.episode_length = episode_length

  @property
  def nav(self) -> NavEnv:
    return self.env.unwrapped

  def init_episode_info(self, state: State) -> State:
    info = dict(state.info)
    zeros = jnp.zeros_like(state.reward)
    info["episode_metrics"] = {"sum_reward": zeros, "length": zeros,
                               **{k: zeros for k in state.metrics}}
    info["episode_done"] = zeros
    return state.replace(info=info)

  def reset(self, rng: jax.Array) -> State:
    return self.init_episode_info(self.nav.reset_batch(rng))

  def step(self, state: State, action: jax.Array) -> State:
    prev_done = state.done
    info = dict(state.info)
    info["steps"] = jnp.where(prev_done > 0, 0, info["steps"])
    state = self.nav.step_batch(state.replace(info=info), action, self.episode_length)
    info = dict(state.info)
    keep = 1.0 - prev_done
    em = {k: v * keep for k, v in info["episode_metrics"].items()}
    em["sum_reward"] = em["sum_reward"] + state.reward
    em["length"] = info["steps"].astype(jnp.float32)
    for k, v in state.metrics.items():
      em[k] = em[k] + v
    info["episode_metrics"] = em
    info["episode_done"] = state.done
    return state.replace(info=info)


def _refuse_brax_episode_wrappers(info: dict) -> None:
  """A trace-time check of what Brax's wrappers leave in ``info``: the
  AutoResetWrapper's ``first_obs``, and the EpisodeWrapper's float step
  count (it replaces the env's int32 one at reset)."""
  steps = info.get("steps")
  if "first_obs" in info or (steps is not None and jnp.issubdtype(steps.dtype, jnp.floating)):
    raise ValueError("env=NavEnv wrapped by Brax's EpisodeWrapper/AutoResetWrapper is invalid: "
                     "they neither count its steps nor reset its per-episode state (TG phase, "
                     "goal distance, LiDAR history); accepted: mjx_loco.env.wrap_for_training "
                     "(ppo.train(..., wrap_env_fn=wrap_for_training)) or Brax's VmapWrapper alone")


# ----------------------------------------------------------------------------
# The fresh-task pool and auto-reset


class TaskPool(NamedTuple):
  """Ready tasks for resets (leading slot axis on ``prepared``) and the schedule.

  The schedule is data, not a compile-time constant: ``sequential`` and
  ``period`` start from the terrain config, and a run may switch schedule
  without recompiling by writing them.
  """

  prepared: PreparedTask
  cursor: jax.Array      # next chunk to regenerate
  generation: jax.Array  # chunks regenerated so far (their keys fold this in)
  key: jax.Array
  sequential: jax.Array  # bool: the sequential schedule is on
  period: jax.Array      # sequential: batch steps per family
  family_now: jax.Array  # sequential: index (into the active families) the pool holds; -1 mixed


def curriculum_update(cc: CurriculumConfig, level: jax.Array, tcr: jax.Array,
                      done: jax.Array) -> jax.Array:
  """Next curriculum level of each environment (unchanged unless ``done``)."""
  if not cc.enabled:
    return level
  move = (tcr >= cc.promote_tcr).astype(jnp.int32) - (tcr < cc.demote_tcr).astype(jnp.int32)
  return jnp.where(done, jnp.clip(level + move, 0, cc.levels - 1), level)


class FreshTaskAutoReset(Wrapper):
  """Every finished environment starts a NEW task; the others are untouched.

  Wraps a ``BatchEpisodeWrapper``. See the module doc for the pool, the
  scatter reset rounds and what the state carries.
  """

  def __init__(self, env: BatchEpisodeWrapper, replicas: int = 1):
    if not isinstance(env, BatchEpisodeWrapper):
      raise _err("env", env, "a BatchEpisodeWrapper (use wrap_for_training)")
    _check_int("replicas", replicas, 1)
    super().__init__(env)
    self.replicas = replicas
    nav = env.nav
    cfg = nav.config
    tc = cfg.terrain
    cc = cfg.curriculum
    self.levels = cc.num_levels
    self.pool_size = cfg.pool_slots
    self.chunk = cfg.pool_refresh
    self.refresh_interval = cfg.pool_refresh_interval
    self.slots_per_level = self.pool_size // self.levels
    self.num_chunks = self.pool_size // self.chunk
    chunks_per_level = self.slots_per_level // self.chunk
    self.level_difficulty = cc.level_difficulties(tc.difficulty)
    self.active = tc.active_families
    # Chunk families follow the weights on every level; shuffled (fixed seed)
    # so that a level's families are spread over the refresh cycle.
    shuffle = np.random.default_rng(0)
    table = []
    for _ in range(self.levels):
      counts = terrain.pool_family_counts(tc, chunks_per_level)
      fams = np.repeat(np.arange(len(terrain.FAMILIES)), counts)
      table.append(shuffle.permutation([self.active.index(f) for f in fams]))
    self.chunk_family = np.concatenate(table).astype(np.int32)   # index into self.active
    self.chunk_level = np.repeat(np.arange(self.levels), chunks_per_level).astype(np.int32)

  @property
  def nav(self) -> NavEnv:
    return self.env.nav

  # -- pool ---------------------------------------------------------------------

  def initial_schedule(self, num_envs: int) -> tuple[bool, int]:
    """(sequential?, batch steps per family) from the terrain config.

    The terrain schedule counts environment steps; the clock here is the
    batch step (int32-safe for any run length), so its period is converted.
    ``num_envs`` is this batch's; the run steps ``replicas`` such batches at
    once (one per device), and the schedule counts all of their steps.
    """
    tc = self.nav.config.terrain
    period = max(1, int(round(tc.sequential_steps_per_family / (num_envs * self.replicas))))
    return tc.schedule == "sequential", period

  def sequential_index(self, pool: TaskPool, batch_step) -> jax.Array:
    """Index into the active families of the sequential schedule at a batch
    step: ``terrain.sequential_family`` with the period in batch steps."""
    return ((jnp.asarray(batch_step) // pool.period) % len(self.active)).astype(jnp.int32)

  def _generate_chunk(self, key, family_index, level):
    """``pool_refresh`` prepared tasks of one family (scalar switch: one family runs)."""
    nav = self.nav
    tc = nav.config.terrain
    keys = jax.random.split(key, self.chunk)
    diff = jnp.asarray(self.level_difficulty)[level]

    def branch(f):
      def gen(keys, diff):
        return jax.vmap(lambda k: terrain.sample_task_of_family(k, f, tc, diff))(keys)
      return gen

    tasks = jax.lax.switch(family_index, [branch(f) for f in self.active], keys, diff)
    return nav.prepare(tasks, level)

  def _refresh_chunk(self, pool: TaskPool, chunk, family_index) -> TaskPool:
    level = jnp.asarray(self.chunk_level)[chunk]
    key = jax.random.fold_in(pool.key, pool.generation)
    new = self._generate_chunk(key, family_index, level)
    first = chunk * self.chunk
    new = new._replace(task=new.task._replace(
        slot=first + jnp.arange(self.chunk, dtype=jnp.int32)))
    prepared = jax.tree_util.tree_map(
        lambda p, n: jax.lax.dynamic_update_slice_in_dim(p, n, first, axis=0), pool.prepared, new)
    return pool._replace(prepared=prepared, generation=pool.generation + 1)

  def _chunk_family(self, pool: TaskPool, chunk, sequential_index):
    return jnp.where(pool.sequential, sequential_index, jnp.asarray(self.chunk_family)[chunk])

  def _refresh_chunks(self, pool: TaskPool, first, count, family_index) -> TaskPool:
    """Regenerate ``count`` chunks from chunk ``first`` on (wrapping round).

    The one place the terrain generators and ``prepare`` are traced: every
    caller goes through this loop, whose trip count may be traced, so a
    step's pool upkeep compiles one copy of them (two branches that each
    called ``_refresh_chunk`` compiled two: most of the env step's compile
    time)."""
    def body(i, pool):
      c = (first + i) % self.num_chunks
      return self._refresh_chunk(pool, c, self._chunk_family(pool, c, family_index))

    return jax.lax.fori_loop(0, count, body, pool)

  def _fill_pool(self, pool: TaskPool, batch_step) -> TaskPool:
    """Regenerate every chunk (the sequential family of ``batch_step``, or the table's)."""
    fi = self.sequential_index(pool, batch_step)
    pool = self._refresh_chunks(pool, 0, self.num_chunks, fi)
    return pool._replace(cursor=jnp.int32(0),
                         family_now=jnp.where(pool.sequential, fi, -1).astype(jnp.int32))

  def refresh_pool(self, pool: TaskPool, batch_step) -> TaskPool:
    """One step's pool upkeep: the whole pool when the sequential schedule
    has just moved to a new family (once per family period), the next chunk
    every ``pool_refresh_interval`` steps, else nothing (a loop of zero
    trips: only the chunks due are generated)."""
    fi = self.sequential_index(pool, batch_step)
    switched = pool.sequential & (fi != pool.family_now)
    due = jnp.asarray(batch_step) % self.refresh_interval == 0
    count = jnp.where(switched, self.num_chunks, jnp.where(due, 1, 0)).astype(jnp.int32)
    first = jnp.where(switched, 0, pool.cursor).astype(jnp.int32)
    pool = self._refresh_chunks(pool, first, count, fi)
    cursor = jnp.where(switched, 0, jnp.where(due, (pool.cursor + 1) % self.num_chunks,
                                              pool.cursor))
    family_now = jnp.where(switched, jnp.where(pool.sequential, fi, -1), pool.family_now)
    return pool._replace(cursor=cursor.astype(jnp.int32),
                         family_now=family_now.astype(jnp.int32))

  def _empty_pool(self, key, num_envs: int) -> TaskPool:
    nav = self.nav
    tc = nav.config.terrain
    # Shapes only (eval_shape: nothing is computed), zeros until filled.
    shapes = jax.eval_shape(lambda k: nav.prepare(jax.vmap(
        lambda kk: terrain.sample_task_of_family(kk, self.active[0], tc, 0.0))(k[None])), key)
    prepared = jax.tree_util.tree_map(
        lambda x: jnp.zeros((self.pool_size,) + x.shape[1:], x.dtype), shapes)
    sequential, period = self.initial_schedule(num_envs)
    return TaskPool(prepared=prepared, cursor=jnp.int32(0), generation=jnp.int32(0), key=key,
                    sequential=jnp.bool_(sequential), period=jnp.int32(period),
                    family_now=jnp.int32(-1))

  # -- drawing and starting ---------------------------------------------------------

  def _draw_slots(self, keys, level, slot):
    """A slot of each env's level, uniformly, never the one it just used."""
    m = self.slots_per_level

    def one(k, lvl, cur):
      k1, k2 = jax.random.split(k)
      same = (cur >= 0) & (cur // m == lvl)
      other = (cur % m + 1 + jax.random.randint(k1, (), 0, m - 1)) % m
      fresh = jax.random.randint(k2, (), 0, m)
      return lvl * m + jnp.where(same, other, fresh)

    return jax.vmap(one)(keys, level, slot)

  def _start_fields(self, pool: TaskPool, slots, keys) -> dict:
    prep = jax.tree_util.tree_map(lambda x: x[slots], pool.prepared)
    return self.nav.episode_start(prep, keys)

  @staticmethod
  def _state_fields(state: State) -> dict:
    info = {k: state.info[k] for k in RESET_INFO_KEYS if k != "lidar_history"}
    info["lidar_history"] = state.info["lidar"].history
    return dict(pipeline_state=state.pipeline_state, obs=state.obs, info=info)

  @staticmethod
  def _with_fields(state: State, fields: dict) -> State:
    info = dict(state.info)
    new_info = dict(fields["info"])
    history = new_info.pop("lidar_history")
    info.update(new_info)
    info["lidar"] = dataclasses.replace(info["lidar"], history=history)
    return state.replace(pipeline_state=fields["pipeline_state"], obs=fields["obs"], info=info)

  # -- Brax API -----------------------------------------------------------------------

  def reset(self, rng: jax.Array) -> State:
    """``rng`` (num_envs, 2). Builds the pool, starts every env from it."""
    nav = self.nav
    cfg = nav.config
    n = rng.shape[0]
    k_pool = jax.random.fold_in(rng[0], 0x7001)
    k_slot, k_start, k_env, k_level = jax.vmap(lambda k: jax.random.split(k, 4), out_axes=1)(rng)
    pool = self._fill_pool(self._empty_pool(k_pool, n), jnp.int32(0))
    level = jax.vmap(lambda k: jax.random.randint(
        k, (), 0, cfg.curriculum.initial_max_level + 1))(k_level) if cfg.curriculum.enabled \
        else jnp.zeros((n,), jnp.int32)
    slots = self._draw_slots(k_slot, level, -jnp.ones((n,), jnp.int32))
    state = nav._initial_state(self._start_fields(pool, slots, k_start), k_env)
    state = self.env.init_episode_info(state)
    info = dict(state.info)
    info.update(pool=pool, batch_step=jnp.int32(0), new_task=jnp.zeros((n,)),
                nonfinite_count=jnp.int32(0), reset_rounds=jnp.int32(0))
    return state.replace(info=info)

  def step(self, state: State, action: jax.Array) -> State:
    nav = self.nav
    cfg = nav.config
    n = state.done.shape[0]
    capacity = max(1, math.ceil(cfg.reset_capacity * n))
    pool = state.info["pool"]
    batch_step = state.info["batch_step"]
    state = self.env.step(state, action)
    info = dict(state.info)
    pool = self.refresh_pool(pool, batch_step + 1)

    done = state.done > 0
    task: TaskState = info["task"]
    # Per-env reset keys, derived without consuming the env's own stream, so
    # an unfinished environment's future is the same whether others reset.
    reset_keys = jax.vmap(lambda k: jax.random.fold_in(k, 0x5e7))(info["rng"])
    k_slot, k_start = jax.vmap(jax.random.split, out_axes=1)(reset_keys)
    level = curriculum_update(cfg.curriculum, task.level, state.metrics["tcr"], done)
    slots = self._draw_slots(k_slot, level, task.slot)
    n_done = jnp.sum(done.astype(jnp.int32))
    # The finished envs, first, padded with n (an index that is dropped).
    max_rounds = -(-n // capacity)
    order = jnp.nonzero(done, size=max_rounds * capacity, fill_value=n)[0]
    rounds = (n_done + capacity - 1) // capacity

    def reset_round(r, state):
      # Up to ``capacity`` finished envs per round, written by scatter: the
      # cost is that of the finished envs only, unfinished ones are not
      # touched. Usually one round; zero when none finished.
      idx = jax.lax.dynamic_slice_in_dim(order, r * capacity, capacity)
      take = jnp.minimum(idx, n - 1)
      new = self._start_fields(pool, slots[take], k_start[take])
      merged = jax.tree_util.tree_map(lambda o, x: o.at[idx].set(x, mode="drop"),
                                      self._state_fields(state), new)
      return self._with_fields(state, merged)

    state = jax.lax.fori_loop(0, rounds, reset_round, state)
    info = dict(state.info)
    info.update(pool=pool, batch_step=batch_step + 1, new_task=done.astype(jnp.float32),
                nonfinite_count=info["nonfinite_count"] + jnp.sum(
                    info["nonfinite"].astype(jnp.int32)),
                reset_rounds=rounds.astype(jnp.int32))
    return state.replace(info=info)


  # -- checkpoints ----------------------------------------------------------------------

  @staticmethod
  def terrain_parts(state: State) -> dict:
    """The bulky terrain arrays of a state: per-env and pool heightfield data
    and LiDAR pyramids (362 kB + pyramid per task on the default grid)."""
    prep = state.info["pool"].prepared
    return dict(hfield=state.info["hfield"], pyramid=state.info["pyramid"],
                pool_hfield=prep.hfield, pool_pyramid=prep.pyramid)

  @staticmethod
  def with_terrain_parts(state: State, parts: dict) -> State:
    """``state`` with ``terrain_parts`` replaced by ``parts``."""
    info = dict(state.info)
    pool = info["pool"]
    info.update(hfield=parts["hfield"], pyramid=parts["pyramid"],
                pool=pool._replace(prepared=pool.prepared._replace(
                    hfield=parts["pool_hfield"], pyramid=parts["pool_pyramid"])))
    return state.replace(info=info)

  def strip_terrains(self, state: State) -> State:
    """``state`` with its terrain arrays emptied (zero-size leaves): what a
    checkpoint stores. ``restore_terrains`` regenerates them."""
    parts = jax.tree_util.tree_map(lambda x: jnp.zeros((0,), x.dtype), self.terrain_parts(state))
    return self.with_terrain_parts(state, parts)

  # What the next ``mjx.step`` reads of an environment's ``mjx.Data``: the
  # state and inputs. Everything else (kinematics, contacts, constraint rows,
  # forces, sensors, qacc) is an output that ``mjx.step``'s forward pass
  # recomputes from these before anything reads it: the env step reads the
  # Data only through ``robot.physics_step`` (PD from qpos/qvel, then
  # ``mjx.step``) before the physics, and the observation of the stored state
  # lives in ``State.obs``. 680 of a Data's 21,976 bytes per env on the paper
  # preset: the env state a checkpoint holds at 4096 envs falls from 121.4 to
  # 34.1 MB raw (``python benchmarks/checkpoint_size.py``).
  PHYSICS_STATE_FIELDS = ("time", "qpos", "qvel", "act", "history", "qacc_warmstart",
                          "plugin_state", "ctrl", "qfrc_applied", "xfrc_applied", "eq_active",
                          "mocap_pos", "mocap_quat", "userdata")

  def strip_physics_outputs(self, state: State) -> State:
    """``state`` with every per-env ``mjx.Data`` field outside
    ``PHYSICS_STATE_FIELDS`` emptied (zero-size leaves): what a checkpoint
    stores. ``with_physics_outputs`` fills them back from any state of the
    same shapes; the next step recomputes them, so stepping on gives the
    same numbers as stepping the unstripped state."""
    data = state.pipeline_state
    keep = {f: getattr(data, f) for f in self.PHYSICS_STATE_FIELDS if hasattr(data, f)}
    empty = jax.tree_util.tree_map(lambda x: jnp.zeros((0,), x.dtype), data)
    return state.replace(pipeline_state=empty.replace(**keep))

  def with_physics_outputs(self, stripped: State, template: State) -> State:
    """``stripped`` (from ``strip_physics_outputs``) with the emptied Data
    fields taken from ``template`` (placeholders of the right shapes: the
    next ``mjx.step`` overwrites them before they are read)."""
    data = stripped.pipeline_state
    keep = {f: getattr(data, f) for f in self.PHYSICS_STATE_FIELDS if hasattr(data, f)}
    return stripped.replace(pipeline_state=template.pipeline_state.replace(**keep))

  def regenerate(self, task: TaskState):
    """(hfield data, LiDAR pyramid) of a batch of tasks, regenerated from
    (key, family, difficulty) as the pool made them (heights to float32 rounding); chunks of
    ``pool_refresh`` tasks bound the memory of the family switch."""
    cfg = self.nav.config
    tc = cfg.terrain

    def one(x):
      key, family, difficulty = x
      t = terrain.sample_task_of_family(key, family, tc, difficulty, active_only=True)
      hfield = terrain.hfield_data(tc, t)
      return hfield, lidar.build_pyramid(cfg.grid, hfield)

    return jax.lax.map(one, (task.key, task.family, task.difficulty), batch_size=self.chunk)

  def restore_terrains(self, state: State) -> State:
    """``state`` (one device's batch, terrain arrays of any content but full
    shape) with every terrain array regenerated from its task: the inverse of
    ``strip_terrains`` after a checkpoint load."""
    hfield, pyramid = self.regenerate(state.info["task"])
    pool_hfield, pool_pyramid = self.regenerate(state.info["pool"].prepared.task)
    return self.with_terrain_parts(state, dict(hfield=hfield, pyramid=pyramid,
                                               pool_hfield=pool_hfield,
                                               pool_pyramid=pool_pyramid))


def wrap_for_training(env: NavEnv, episode_length: Optional[int] = None, action_repeat: int = 1,
                      randomization_fn: Optional[Callable] = None,
                      replicas: int = 1) -> FreshTaskAutoReset:
  """Brax PPO's ``wrap_env_fn``: batched episodes with fresh-task auto-reset.

  ``replicas``: how many such batches run at once (devices, all hosts
  together): the sequential schedule's family period counts their steps.

  ``episode_length`` caps every episode's time limit (policy steps); the
  per-task limit of ``EnvConfig`` applies below it. ``action_repeat`` must be
  1: the policy rate is ``PhysicsConfig.action_repeat`` PD steps per action.
  Domain randomisation (``randomization_fn``) is NOT implemented.
  """
  if not isinstance(env, NavEnv):
    raise _err("env", env, "an env.NavEnv")
  if action_repeat != 1:
    raise ValueError(f"action_repeat={action_repeat!r} is invalid: accepted value is 1 (the "
                     "physics action repeat is PhysicsConfig.action_repeat)")
  if randomization_fn is not None:
    raise ValueError("randomization_fn is not supported: domain randomisation is not "
                     "implemented in mjx_loco.env (accepted value: None)")
  return FreshTaskAutoReset(BatchEpisodeWrapper(env, episode_length), replicas)
