"""Left-right mirror symmetry of the navigation task, for a symmetry loss.

The Laikago model, its PD controller, the terrain generators and the target
sampler are all symmetric under the reflection y -> -y of the trunk frame.
An optimal policy is therefore symmetric too: in the mirrored state it takes
the mirrored action. PPO does not know this. A policy trained on the GPU
preset for 10 minutes learned to turn left only (it reached the flat-ground
targets to its left and missed nearly all to its right:
experiments/results/gpu_fast_2026-12-20_0a2ce1f/README.md), a symmetric
policy could not have. ``ppo.PPOConfig.symmetry_cost`` adds the mirror
symmetry loss of Yu, Turk and Liu 2018 ("Learning Symmetric and Low-energy
Locomotion"): ``|mu(s) - M_a(mu(M_s(s)))|^2`` on the policy mean. This
module builds ``M_s`` (``observation_mirror``) and ``M_a``
(``action_mirror``) for an environment config; both are pure, jittable and
their own inverse.

What the reflection does to each piece (trunk frame x forward, y left):

* joints (order FR, FL, RR, RL x (abduction, hip, knee)): the right and
  left legs swap; abduction (about +x on every leg) changes sign, hip and
  knee (about +y) do not. Residuals and the previous action's residuals
  mirror the same way.
* gyro (body-frame angular velocity, a pseudovector): (-wx, wy, -wz); roll
  changes sign, pitch does not.
* LiDAR: azimuth j (counter-clockwise, 360 j / n deg) becomes azimuth
  (n - j) mod n; channels and the history are unchanged. Exact only for a
  sensor on the trunk's centre plane (``mount_offset`` y = 0, the lidar site
  at y = 0).
* target: g_h -> -g_h (sin g_h changes sign), g_d unchanged.
* TG: its four parameters are unchanged and the steer entry changes sign.
  The mirrored leg L' moves as the original's opposite-side leg; for the
  trot, the pace and the walk that is the same trajectory half a cycle
  later, so the mirrored integrator stands half a cycle (in cycle time tau)
  ahead; for the bound (left and right in phase) it is the same phase. The
  observed phase is converted to tau with the swing/stance ratio of the
  previous action, as the TG will when it next steps (its own ratio
  decides the next step's mapping: a policy that changes the ratio between
  steps sees a phase mirror that is off by that change). Leg offsets whose
  opposite legs are neither in phase nor half a cycle apart would have no
  such mirror; ``gait_mirror_shift`` refuses them (every built-in gait has
  one).
* privileged observations (the critic's, never the policy's) pass through
  unchanged: the loss only reads the policy.

Not mirrored, because not symmetric: the joint clip (abduction -50..+60 deg,
``robot.JOINT_LOWER``/``JOINT_UPPER``, the same on both sides about +x) acts
only beyond -50 deg, which the TG (abduction 0) plus the residual bound
(0.35 rad, 20 deg) never reaches.
"""

from __future__ import annotations

from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import lidar, pmtg, robot

# Legs FR, FL, RR, RL: each one's mirror image.
LEG_MIRROR = tuple(robot.LEGS.index(leg[0] + {"R": "L", "L": "R"}[leg[1]]) for leg in robot.LEGS)
_JOINT_SIGN = np.array([-1.0, 1.0, 1.0], np.float32)  # abduction, hip, knee


def joint_mirror() -> tuple[np.ndarray, np.ndarray]:
  """(index, sign) over the 12 joints: mirrored[i] = sign[i] * joints[index[i]]."""
  n = len(robot.JOINTS_PER_LEG)
  index = np.concatenate([np.arange(n) + n * LEG_MIRROR[leg] for leg in range(len(robot.LEGS))])
  return index, np.tile(_JOINT_SIGN, len(robot.LEGS))


def gait_mirror_shift(config: pmtg.PMTGConfig) -> float:
  """How far (cycle fraction) the mirrored TG integrator runs ahead: 0 where
  opposite legs move in phase (bound), 0.5 where half a cycle apart (trot,
  pace, walk). Raises ValueError for leg offsets with neither (front and
  rear pairs alike)."""
  o = np.asarray(config.leg_offsets, np.float64)
  legs = robot.LEGS
  shifts = [np.mod(o[legs.index(a)] - o[legs.index(b)], 1.0) for a, b in (("FL", "FR"), ("RL", "RR"))]
  for s in (0.0, 0.5):
    if all(min(abs(x - s), 1.0 - abs(x - s)) < 1e-9 for x in shifts):
      return s
  raise ValueError(f"gait={config.gait!r} is invalid for the mirror symmetry: accepted are "
                   "gaits whose left and right legs move in phase or half a cycle apart, "
                   f"front and rear alike (leg offsets {tuple(o)})")


def action_mirror(config: pmtg.PMTGConfig) -> tuple[np.ndarray, np.ndarray]:
  """(index, sign) over the policy's action: TG parameters unchanged,
  residuals (or the reactive joint offsets) mirrored as joints, steer
  negated. Raises ValueError for leg offsets without a mirror."""
  j_index, j_sign = joint_mirror()
  if config.action_mode != "pmtg":
    return j_index, j_sign
  gait_mirror_shift(config)  # refuses leg offsets without a mirror
  k = pmtg.NUM_TG_PARAMS
  index = [np.arange(k), k + j_index]
  sign = [np.ones(k, np.float32), j_sign]
  if pmtg.num_steer_entries(config):
    index.append(np.array([k + robot.NUM_JOINTS]))
    sign.append(np.array([-1.0], np.float32))
  return np.concatenate(index), np.concatenate(sign).astype(np.float32)


def mirror_action(config: pmtg.PMTGConfig, action: jax.Array) -> jax.Array:
  """The mirrored action (..., action_size); pre- or post-squash alike (the
  mirror permutes and negates entries: it commutes with tanh)."""
  index, sign = action_mirror(config)
  return jnp.asarray(action)[..., index] * sign


def lidar_mirror(config: lidar.LidarConfig) -> np.ndarray:
  """Index over the LiDAR observation (history x channels x azimuths):
  mirrored = obs[..., index]. Raises ValueError for an off-centre mount."""
  if config.mount_offset[1] != 0.0:
    raise ValueError(f"mount_offset={config.mount_offset!r} is invalid for the mirror symmetry: "
                     "accepted is a sensor on the trunk's centre plane (y = 0)")
  a = config.azimuths
  grid = np.arange(config.observation_size).reshape(config.history_len, config.channels, a)
  return grid[:, :, np.mod(-np.arange(a), a)].reshape(-1)


def mirror_tg_observation(config: pmtg.PMTGConfig, tg_obs: jax.Array,
                          swing_stance_ratio: jax.Array) -> jax.Array:
  """The TG observation [(cos phi + 1)/2, (sin phi + 1)/2] of the mirrored
  integrator: ``gait_mirror_shift`` cycles ahead at ``swing_stance_ratio``."""
  shift = gait_mirror_shift(config)
  phase = jnp.mod(jnp.arctan2(2.0 * tg_obs[..., 1] - 1.0, 2.0 * tg_obs[..., 0] - 1.0),
                  pmtg.TWO_PI)
  tau = pmtg.phase_to_cycle_fraction(phase, swing_stance_ratio)
  mirrored = pmtg.cycle_fraction_to_phase(jnp.mod(tau + shift, 1.0), swing_stance_ratio)
  return pmtg.tg_observation(pmtg.TGState(phase=mirrored))


def observation_mirror(env) -> Callable[[Mapping[str, jax.Array]], dict]:
  """``M_s`` for a ``NavEnv``'s observation dict (any leading batch dims).

  Reads the env's config, its proprio layout and its action offset (the TG
  ratio of the previous action is decoded from prev_action + offset, as the
  env decodes the actions it steps). Raises ValueError where the task has
  no mirror (see the module doc)."""
  cfg = env.config
  pc = cfg.pmtg
  a_index, a_sign = action_mirror(pc)
  j_index, j_sign = joint_mirror()
  l_index = lidar_mirror(cfg.lidar)
  layout = env.proprio_layout
  offset = jnp.asarray(env.action_offset)
  gyro_sign = np.array([-1.0, 1.0, -1.0], np.float32)

  def mirror(obs):
    p = obs["proprio"]
    part = lambda name: p[..., layout[name]]  # noqa: E731
    prev = part("prev_action")
    pieces = [prev[..., a_index] * a_sign, part("gyro") * gyro_sign,
              part("joint_angles")[..., j_index] * j_sign, -part("roll"), part("pitch")]
    if pc.action_mode == "pmtg":
      ratio = pmtg.decode_tg_params(pc, prev + offset).swing_stance_ratio
      pieces.append(mirror_tg_observation(pc, part("tg_state"), ratio))
    out = dict(obs)
    out["proprio"] = jnp.concatenate(pieces, axis=-1)
    out["lidar"] = obs["lidar"][..., l_index]
    t = obs["target"]
    out["target"] = jnp.stack([t[..., 0], -t[..., 1], t[..., 2]], axis=-1)
    return out

  return mirror


def mirror_qpos(qpos: np.ndarray) -> np.ndarray:
  """The reflected robot pose (free joint + 12 joints, MuJoCo order): world
  y -> -y, orientation S R S (quaternion (w, -x, y, -z)), joints mirrored.
  For the physics tests; the policy never sees a world pose."""
  q = np.array(qpos, np.float64)
  out = q.copy()
  out[1] = -q[1]
  out[3:7] = q[3:7] * np.array([1.0, -1.0, 1.0, -1.0])
  j_index, j_sign = joint_mirror()
  out[7:] = q[7:][j_index] * j_sign
  return out


def mirror_qvel(qvel: np.ndarray) -> np.ndarray:
  """The reflected velocities: world linear (vx, -vy, vz), body-frame
  angular (-wx, wy, -wz), joint velocities as joints."""
  v = np.array(qvel, np.float64)
  out = v.copy()
  out[1] = -v[1]
  out[3:6] = v[3:6] * np.array([-1.0, 1.0, -1.0])
  j_index, j_sign = joint_mirror()
  out[6:] = v[6:][j_index] * j_sign
  return out
