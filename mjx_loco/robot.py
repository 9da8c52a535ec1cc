"""Laikago: model assembly, joint conventions, PD motor model, physics step.

The robot MJCF (``models/laikago.xml``) holds the robot only. ``build_model``
adds the terrain heightfield sized from a ``GridConfig``, the solver options of
a ``PhysicsConfig`` and, for the evaluation variant, a pool of movable
obstacle bodies (mocap capsules) for the held-out scenes: training models
never carry them, so training never pays for them.

Joints (Unitree SDK convention, zero = leg straight down):
  order FR, FL, RR, RL, each (abduction, hip, knee); qpos[7:19], qvel[6:18].
  hip > 0 swings the knee backwards, knee < 0 folds the foot forwards.

The PD controller runs at the physics rate, inside ``lax.scan``, for
``action_repeat`` physics steps per policy step (paper: 1 kHz, x10 = 100 Hz).
Motor model (standing in for the paper's actuator network): torque
``tau = Kp (q* - q) - Kd qdot`` clipped to a linear torque-speed envelope,
``-tau_max * clip(1 + qdot/v_max, 0, 1) <= tau <= tau_max * clip(1 - qdot/v_max, 0, 1)``:
full torque at rest, no torque that would push a joint past its speed limit,
full braking torque.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from typing import Optional

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_loco.config_numbers import store_python_numbers
from mjx_loco.heightfield import GridConfig

MODEL_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                          "models", "laikago.xml")

LEGS = ("FR", "FL", "RR", "RL")
JOINTS_PER_LEG = ("abduction", "hip", "knee")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS_PER_LEG)
NUM_JOINTS = 12
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
FOOT_SITES = tuple(f"{leg}_foot_site" for leg in LEGS)  # at the toe sphere centres
SHIN_GEOMS = tuple(f"{leg}_shin" for leg in LEGS)

_deg = math.pi / 180.0
JOINT_LOWER = np.tile(np.array([-50 * _deg, -30 * _deg, -159 * _deg]), 4).astype(np.float32)
JOINT_UPPER = np.tile(np.array([60 * _deg, 225 * _deg, -35 * _deg]), 4).astype(np.float32)
TORQUE_LIMIT = np.tile(np.array([18.95, 40.0, 40.0]), 4).astype(np.float32)
VELOCITY_LIMIT = np.tile(np.array([27.0, 12.79, 12.79]), 4).astype(np.float32)
STANDING_POSE = np.tile(np.array([0.0, 0.67, -1.25]), 4).astype(np.float32)

# Trunk collision box half-sizes (FACTS.md: 0.5616 x 0.172 x 0.1875 m) and the
# points on it that are tested against the terrain for a trunk contact.
TRUNK_HALF = np.array([0.2808, 0.086, 0.09375], np.float32)
_corners = np.array([[sx, sy, sz] for sx in (-1, 0, 1) for sy in (-1, 1) for sz in (-1, 1)],
                    np.float32)
TRUNK_POINTS = _corners * TRUNK_HALF  # 12 points: corners and mid-edges
# Points along each shin, knee to just above the toe (calf frame z), for the
# cheap shin test: 5 cm apart, closer than any pillar footprint (>= 3 cells).
SHIN_POINTS_Z = np.array([0.0, -0.05, -0.10, -0.15, -0.20], np.float32)

PRESETS = ("paper", "fast")


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
  """Physics rate, PD gains and solver options.

  The defaults are the paper's: 1 kHz physics, PD at every physics step, the
  action held for 10 steps (policy at 100 Hz). ``physics_preset("fast")``
  gives 500 Hz physics with the same 100 Hz policy.

  Solver options are the same in MuJoCo C and MJX (both read the model), so
  fidelity tests compare like with like. Newton with 2 iterations converges
  at these step sizes (the residual is tiny at 1 kHz); pyramidal cones are
  cheaper than elliptic in MJX.
  """

  physics_dt: float = 0.001
  action_repeat: int = 10
  kp: float = 220.0
  kd_abduction: float = 0.3
  kd_hip: float = 2.0
  kd_knee: float = 2.0
  solver: str = "newton"
  iterations: int = 2
  ls_iterations: int = 4
  cone: str = "pyramidal"
  shin_collision: bool = False  # False: the knee-point test stands in (see README)
  armature: float = 0.005

  def __post_init__(self):
    store_python_numbers(self)
    if not (isinstance(self.physics_dt, (int, float)) and 0 < self.physics_dt <= 0.01):
      raise ValueError(f"physics_dt={self.physics_dt!r} is invalid: accepted range is (0, 0.01] s")
    if not (isinstance(self.action_repeat, int) and 1 <= self.action_repeat <= 1000):
      raise ValueError(f"action_repeat={self.action_repeat!r} is invalid: accepted range is [1, 1000]")
    for name in ("kp", "kd_abduction", "kd_hip", "kd_knee"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is [0, inf)")
    if self.solver not in ("newton", "cg"):
      raise ValueError(f"solver={self.solver!r} is invalid: accepted values are 'newton', 'cg'")
    if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 100):
      raise ValueError(f"iterations={self.iterations!r} is invalid: accepted range is [1, 100]")
    if not (isinstance(self.ls_iterations, int) and 1 <= self.ls_iterations <= 100):
      raise ValueError(f"ls_iterations={self.ls_iterations!r} is invalid: accepted range is [1, 100]")
    if self.cone not in ("pyramidal", "elliptic"):
      raise ValueError(f"cone={self.cone!r} is invalid: accepted values are 'pyramidal', 'elliptic'")
    if not (isinstance(self.armature, (int, float)) and self.armature >= 0):
      raise ValueError(f"armature={self.armature!r} is invalid: accepted range is [0, inf)")

  @property
  def control_dt(self) -> float:
    return self.physics_dt * self.action_repeat

  @property
  def kd(self) -> np.ndarray:
    return np.tile(np.array([self.kd_abduction, self.kd_hip, self.kd_knee], np.float32), 4)


def physics_preset(name: str, **overrides) -> PhysicsConfig:
  """``paper``: 1 kHz physics / 100 Hz policy. ``fast``: 500 Hz / 100 Hz."""
  if name == "paper":
    base = PhysicsConfig()
  elif name == "fast":
    base = PhysicsConfig(physics_dt=0.002, action_repeat=5)
  else:
    raise ValueError(f"preset={name!r} is invalid: accepted values are {PRESETS}")
  return dataclasses.replace(base, **overrides)


# ----------------------------------------------------------------------------
# Model assembly


def build_spec(grid: GridConfig, physics: PhysicsConfig = PhysicsConfig(),
               variant: str = "train", num_obstacles: int = 8,
               fuse_static: bool = True) -> mujoco.MjSpec:
  """The robot plus a heightfield of ``grid``; ``variant='eval'`` adds obstacles.

  ``fuse_static``: compile the jointless toe bodies into their calves
  (MuJoCo's ``fusestatic``; mocap obstacles are never fused). The rigid
  bodies are the same (mass and inertia are combined exactly), but the
  model has 4 bodies fewer and its kinematic tree one level less, which
  MJX walks level by level in every physics step. ``False`` only to
  measure the difference (benchmarks); everything else uses the fused model
  (``body_ids``).
  """
  if variant not in ("train", "eval"):
    raise ValueError(f"variant={variant!r} is invalid: accepted values are 'train', 'eval'")
  if not (isinstance(num_obstacles, int) and 0 <= num_obstacles <= 64):
    raise ValueError(f"num_obstacles={num_obstacles!r} is invalid: accepted range is [0, 64]")
  spec = mujoco.MjSpec.from_file(MODEL_PATH)
  spec.compiler.fusestatic = bool(fuse_static)
  spec.option.timestep = physics.physics_dt
  spec.option.iterations = physics.iterations
  spec.option.ls_iterations = physics.ls_iterations
  spec.option.solver = (mujoco.mjtSolver.mjSOL_NEWTON if physics.solver == "newton"
                        else mujoco.mjtSolver.mjSOL_CG)
  spec.option.cone = (mujoco.mjtCone.mjCONE_PYRAMIDAL if physics.cone == "pyramidal"
                      else mujoco.mjtCone.mjCONE_ELLIPTIC)
  # No joint damping in the model: the PD controller supplies it explicitly.
  spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  for j in spec.joints:
    if j.name != "root":
      j.armature = physics.armature
  if not physics.shin_collision:
    for g in spec.geoms:
      if g.name in SHIN_GEOMS:
        g.contype = 0
        g.conaffinity = 0

  hf = spec.add_hfield()
  hf.name = "terrain"
  hf.nrow = grid.nrow
  hf.ncol = grid.ncol
  hf.size = list(grid.mujoco_size)
  # MuJoCo normalises compile-time elevations; real data is written into
  # the compiled model's hfield_data instead (build_model, with_terrain).
  hf.userdata = [0.0] * (grid.nrow * grid.ncol)
  geom = spec.worldbody.add_geom()
  geom.name = "terrain"
  geom.type = mujoco.mjtGeom.mjGEOM_HFIELD
  geom.hfieldname = "terrain"
  geom.pos = list(grid.geom_pos)
  geom.contype = 0
  geom.conaffinity = 1
  geom.condim = 3
  geom.friction = [1.0, 0.005, 0.0001]
  geom.group = 0
  geom.material = "terrain"

  if variant == "eval":
    # Movable obstacles (people in the Dynamic scene): mocap capsules that
    # collide with the robot, not with the terrain, and are seen by mjx.ray
    # (geom group 2). Parked far below the terrain when unused.
    for i in range(num_obstacles):
      body = spec.worldbody.add_body()
      body.name = f"obstacle{i}"
      body.mocap = True
      body.pos = [0.0, 0.0, grid.z_min - 10.0 - i]
      g = body.add_geom()
      g.name = f"obstacle{i}"
      g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
      g.size = [0.25, 0.6, 0.0]
      g.pos = [0.0, 0.0, 0.85]
      g.contype = 0
      g.conaffinity = 1
      g.group = 2
      g.rgba = [0.8, 0.4, 0.3, 1.0]
  return spec


def build_model(grid: GridConfig, physics: PhysicsConfig = PhysicsConfig(),
                variant: str = "train", num_obstacles: int = 8,
                heights: Optional[np.ndarray] = None, fuse_static: bool = True) -> mujoco.MjModel:
  """Compiled MuJoCo model; the heightfield is flat unless ``heights`` given."""
  from mjx_loco.heightfield import encode
  model = build_spec(grid, physics, variant, num_obstacles, fuse_static).compile()
  h = grid.flat() if heights is None else jnp.asarray(heights, jnp.float32)
  model.hfield_data[:] = np.asarray(encode(grid, h))
  return model


def put_model(model: mujoco.MjModel) -> mjx.Model:
  return mjx.put_model(model, impl="jax")


# ----------------------------------------------------------------------------
# Poses


def standing_qpos(x=0.0, y=0.0, z=0.45, yaw=0.0, pose=STANDING_POSE) -> jax.Array:
  """Root position, heading ``yaw`` and the joint pose as a qpos vector."""
  quat = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
  return jnp.concatenate([jnp.array([x, y, z]), quat, jnp.asarray(pose)]).astype(jnp.float32)


NOMINAL_HEIGHT = 0.42  # trunk origin above flat ground when standing (0.4225 measured on flat)


# ----------------------------------------------------------------------------
# Motor model and the physics step


def pd_torque(q: jax.Array, qd: jax.Array, target: jax.Array,
              physics: PhysicsConfig) -> jax.Array:
  """PD torque clipped to the motors' torque-speed envelope (module doc)."""
  tau = physics.kp * (target - q) - physics.kd * qd
  tmax = TORQUE_LIMIT
  upper = tmax * jnp.clip(1.0 - qd / VELOCITY_LIMIT, 0.0, 1.0)
  lower = -tmax * jnp.clip(1.0 + qd / VELOCITY_LIMIT, 0.0, 1.0)
  return jnp.clip(tau, lower, upper)


def clip_targets(target: jax.Array) -> jax.Array:
  return jnp.clip(target, JOINT_LOWER, JOINT_UPPER)


def with_terrain(mx: mjx.Model, hfield_data: jax.Array) -> mjx.Model:
  """This environment's model: the shared model with its own heightfield."""
  return mx.replace(hfield_data=hfield_data)


def physics_step(mx: mjx.Model, data: mjx.Data, hfield_data: jax.Array,
                 target: jax.Array, physics: PhysicsConfig) -> mjx.Data:
  """One policy step: hold ``target`` for ``action_repeat`` PD physics steps.

  Pure and jittable; vmap it over (data, hfield_data, target) with the model
  shared (``in_axes=(None, 0, 0, 0)``) so every environment steps on its own
  terrain.
  """
  m = with_terrain(mx, hfield_data)
  target = clip_targets(target)

  def substep(d, _):
    tau = pd_torque(d.qpos[7:], d.qvel[6:], target, physics)
    d = mjx.step(m, d.replace(ctrl=tau))
    return d, None

  data, _ = jax.lax.scan(substep, data, None, length=physics.action_repeat)
  return data


def physics_step_c(model: mujoco.MjModel, data: mujoco.MjData, target: np.ndarray,
                   physics: PhysicsConfig) -> None:
  """The same policy step in MuJoCo C (the reference for fidelity tests)."""
  target = np.clip(np.asarray(target, np.float64), JOINT_LOWER, JOINT_UPPER)
  for _ in range(physics.action_repeat):
    data.ctrl[:] = pd_torque_np(data.qpos[7:], data.qvel[6:], target, physics)
    mujoco.mj_step(model, data)


def pd_torque_np(q, qd, target, physics: PhysicsConfig) -> np.ndarray:
  tau = physics.kp * (target - q) - physics.kd * qd
  upper = TORQUE_LIMIT * np.clip(1.0 - qd / VELOCITY_LIMIT, 0.0, 1.0)
  lower = -TORQUE_LIMIT * np.clip(1.0 + qd / VELOCITY_LIMIT, 0.0, 1.0)
  return np.clip(tau, lower, upper)


def reset_data(mx: mjx.Model, hfield_data: jax.Array, qpos: jax.Array) -> mjx.Data:
  """Fresh MJX data at ``qpos`` at rest, kinematics computed on this terrain."""
  m = with_terrain(mx, hfield_data)
  d = mjx.make_data(m)
  d = d.replace(qpos=qpos, qvel=jnp.zeros_like(d.qvel), ctrl=jnp.zeros_like(d.ctrl))
  return mjx.forward(m, d)


# ----------------------------------------------------------------------------
# State read-outs used by the environment


def is_finite(data: mjx.Data) -> jax.Array:
  """False when the physics blew up (any NaN/inf in the state or contacts)."""
  ok = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
  ok &= jnp.all(jnp.isfinite(data.qacc))
  # A state that is finite but absurd (a launched robot) also counts.
  ok &= jnp.all(jnp.abs(data.qvel) < 1e3)
  return ok


def body_frame_points(data: mjx.Data, body_id: int, points: np.ndarray) -> jax.Array:
  """World coordinates of ``points`` given in a body's frame."""
  return data.xpos[body_id] + jnp.einsum("ij,nj->ni", data.xmat[body_id], points)


@functools.lru_cache(maxsize=None)
def _fused_robot() -> mujoco.MjModel:
  return build_spec(GridConfig(size_x=1.0, size_y=1.0)).compile()


@functools.lru_cache(maxsize=None)
def body_ids() -> dict:
  """Body ids by name in the compiled (fused) model, the same in every variant:
  the obstacles of the eval variant come after the robot's bodies. The toes
  are fused into the calves (``build_spec``): their centres are the sites
  ``FOOT_SITES`` (``foot_site_ids``)."""
  model = _fused_robot()
  ids = {"trunk": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "trunk")}
  for leg in LEGS:
    for part in ("hip", "thigh", "calf"):
      ids[f"{leg}_{part}"] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_{part}")
  return ids


@functools.lru_cache(maxsize=None)
def foot_site_ids() -> tuple:
  """Site ids of the toe centres, order FR, FL, RR, RL (the same in every variant)."""
  model = _fused_robot()
  return tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in FOOT_SITES)


def trunk_ground_clearance(grid: GridConfig, heights: jax.Array, data: mjx.Data) -> jax.Array:
  """Smallest height of the trunk box's corner/edge points above the terrain.

  Negative means the trunk touches or penetrates the ground (a fall).
  """
  from mjx_loco.heightfield import height_at
  pts = body_frame_points(data, body_ids()["trunk"], TRUNK_POINTS)
  return jnp.min(pts[:, 2] - height_at(grid, heights, pts[:, 0], pts[:, 1]))


def shin_ground_clearance(grid: GridConfig, heights: jax.Array, data: mjx.Data) -> jax.Array:
  """Smallest clearance of the knees and mid-shins above the terrain.

  The cheap stand-in for shin collision: negative means a knee or shin is
  inside a stair edge or an obstacle side.
  """
  from mjx_loco.heightfield import height_at
  ids = body_ids()
  n = len(SHIN_POINTS_Z)
  local = np.stack([np.zeros(n), np.zeros(n), SHIN_POINTS_Z], axis=1).astype(np.float32)
  pts = jnp.concatenate([body_frame_points(data, ids[f"{leg}_calf"], local) for leg in LEGS])
  return jnp.min(pts[:, 2] - height_at(grid, heights, pts[:, 0], pts[:, 1]))


def foot_positions(data: mjx.Data) -> jax.Array:
  """World positions of the four toe centres, (4, 3), order FR, FL, RR, RL."""
  return data.site_xpos[jnp.asarray(foot_site_ids())]
