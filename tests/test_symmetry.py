"""The left-right mirror (mjx_loco/symmetry.py) against the physics, the TG,
the LiDAR geometry and the env's observation; the symmetry loss in PPO."""

import dataclasses
import os
import sys
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_wrappers
from mujoco import mjx

from mjx_loco import env as nav_env
from mjx_loco import lidar, networks, pmtg, ppo, robot, symmetry, train
from mjx_loco.heightfield import encode

sys.path.insert(0, os.path.dirname(__file__))
from toy_env import PointNav  # noqa: E402

J_INDEX, J_SIGN = symmetry.joint_mirror()
STEER = pmtg.PMTGConfig(steering=0.5)


def mirror_joints(q):
  return np.asarray(q)[..., J_INDEX] * J_SIGN


def test_the_joint_and_action_mirrors_swap_sides_and_are_their_own_inverse():
  assert symmetry.LEG_MIRROR == (1, 0, 3, 2)   # FR <-> FL, RR <-> RL
  names = [robot.JOINT_NAMES[i] for i in J_INDEX]
  assert names[:3] == ["FL_abduction", "FL_hip", "FL_knee"]
  assert list(J_SIGN[:3]) == [-1.0, 1.0, 1.0]
  a = np.random.default_rng(0).normal(size=pmtg.action_size(STEER)).astype(np.float32)
  m = np.asarray(symmetry.mirror_action(STEER, a))
  np.testing.assert_array_equal(m[:4], a[:4])            # TG parameters unchanged
  np.testing.assert_array_equal(m[4:16], mirror_joints(a[4:16]))
  assert m[16] == -a[16]                                  # steer negated
  np.testing.assert_array_equal(np.asarray(symmetry.mirror_action(STEER, m)), a)
  reactive = pmtg.PMTGConfig(action_mode="reactive")
  np.testing.assert_array_equal(np.asarray(symmetry.mirror_action(reactive, a[:12])),
                                mirror_joints(a[:12]))


def test_gaits_without_a_mirror_are_refused():
  assert symmetry.gait_mirror_shift(pmtg.PMTGConfig(gait="trot")) == 0.5
  assert symmetry.gait_mirror_shift(pmtg.PMTGConfig(gait="pace")) == 0.5
  assert symmetry.gait_mirror_shift(pmtg.PMTGConfig(gait="walk")) == 0.5
  assert symmetry.gait_mirror_shift(pmtg.PMTGConfig(gait="bound")) == 0.0
  # no built-in gait lacks a mirror; offsets whose front and rear pairs differ do
  odd = types.SimpleNamespace(gait="custom", leg_offsets=(0.0, 0.5, 0.0, 0.0))
  with pytest.raises(ValueError, match="^gait='custom' is invalid for the mirror symmetry"):
    symmetry.gait_mirror_shift(odd)
  with pytest.raises(ValueError, match="^mount_offset=.* is invalid for the mirror"):
    symmetry.lidar_mirror(lidar.LidarConfig(mount_offset=(0.0, 0.05, 0.0)))


@pytest.mark.parametrize("gait", pmtg.GAITS)
def test_the_mirrored_tg_gives_the_mirrored_joint_targets(gait):
  """Start the mirrored TG at the mirrored phase, feed it the mirrored actions
  (fixed TG parameters, fresh residuals and steer each step): every step's
  joint targets are the mirror of the original's, over 1.5 gait cycles."""
  cfg = dataclasses.replace(STEER, gait=gait)
  rng = np.random.default_rng(1)
  size = pmtg.action_size(cfg)
  tg_raw = rng.normal(size=4).astype(np.float32)
  ratio = pmtg.decode_tg_params(cfg, np.concatenate([tg_raw, np.zeros(size - 4, np.float32)]))
  ratio = ratio.swing_stance_ratio
  state = pmtg.initial_tg_state(rng.uniform(0, 2 * np.pi))
  mirrored_obs = symmetry.mirror_tg_observation(cfg, pmtg.tg_observation(state), ratio)
  state_m = pmtg.TGState(phase=jnp.mod(jnp.arctan2(2 * mirrored_obs[1] - 1,
                                                   2 * mirrored_obs[0] - 1), 2 * np.pi))
  for _ in range(50):
    a = np.concatenate([tg_raw, rng.normal(size=size - 4).astype(np.float32)])
    targets, state, _ = pmtg.action_to_targets(cfg, a, state, 0.01)
    targets_m, state_m, _ = pmtg.action_to_targets(cfg, symmetry.mirror_action(cfg, a),
                                                   state_m, 0.01)
    np.testing.assert_allclose(np.asarray(targets_m), mirror_joints(targets), atol=2e-5)


def _mirrored_runs(model, physics, z, target_amp, vel_scale, steps=30):
  """Two MuJoCo C runs of 1 kHz PD (``steps`` policy steps of random joint
  targets): from a perturbed start, and from its mirror with the mirrored
  targets. Returns each run's final (qpos, qvel) and contact count."""
  rng = np.random.default_rng(2)
  pose = robot.STANDING_POSE + rng.uniform(-0.2, 0.2, 12).astype(np.float32)
  qpos = np.asarray(robot.standing_qpos(x=0.1, y=0.15, z=z, yaw=0.4, pose=pose), np.float64)
  qvel = rng.normal(scale=vel_scale, size=model.nv)
  runs = []
  for mirrored in (False, True):
    data = mujoco.MjData(model)
    data.qpos[:] = symmetry.mirror_qpos(qpos) if mirrored else qpos
    data.qvel[:] = symmetry.mirror_qvel(qvel) if mirrored else qvel
    mujoco.mj_forward(model, data)
    step_rng = np.random.default_rng(3)
    contacts = 0
    for _ in range(steps):
      target = robot.STANDING_POSE + step_rng.uniform(-target_amp, target_amp, 12)
      robot.physics_step_c(model, data, mirror_joints(target) if mirrored else target, physics)
      contacts += data.ncon
    runs.append((data.qpos.copy(), data.qvel.copy(), contacts))
  return runs


def test_the_robot_dynamics_are_mirror_symmetric():
  """MuJoCo C, 1 kHz PD, in the air (no contact): a moving, perturbed start
  and random joint targets against the mirrored start and targets stay each
  other's mirror image to rounding for 0.3 s. This pins the signs: the
  abduction's, the quaternion's and the body-frame angular velocity's."""
  grid = nav_env.env_preset("tiny").grid
  physics = robot.physics_preset("paper")
  model = robot.build_model(grid, physics)
  (q, v, c), (q_m, v_m, c_m) = _mirrored_runs(model, physics, z=2.0, target_amp=0.3,
                                              vel_scale=0.3)
  assert c == c_m == 0
  assert abs(q[1] - q_m[1]) > 0.1   # the two runs really are on opposite sides
  np.testing.assert_allclose(q_m, symmetry.mirror_qpos(q), atol=1e-9)
  np.testing.assert_allclose(v_m, symmetry.mirror_qvel(v), atol=1e-9)


def test_heightfield_contacts_are_mirror_symmetric_only_approximately():
  """On the (flat) heightfield the mirror is not exact: MuJoCo's heightfield
  prisms are split along one diagonal, so a foot and its mirror image touch
  different triangles and get different contact sets. Standing 0.3 s from
  rest (the TG's targets held), the two runs part by millimetres."""
  grid = nav_env.env_preset("tiny").grid
  physics = robot.physics_preset("paper")
  model = robot.build_model(grid, physics)
  (q, v, c), (q_m, v_m, c_m) = _mirrored_runs(model, physics, z=robot.NOMINAL_HEIGHT,
                                              target_amp=0.0, vel_scale=0.0)
  assert c > 30 and c_m > 30 and c != c_m   # both stand, on different contact sets
  error = np.abs(q_m - symmetry.mirror_qpos(q)).max()
  assert 1e-6 < error < 0.01, error


def test_the_lidar_mirror_reflects_every_ray_direction():
  cfg = lidar.LidarConfig(channels=4, azimuths=12, history_len=2)
  index = symmetry.lidar_mirror(cfg)
  dirs = cfg.sensor_directions()
  per_scan = index[:cfg.num_rays]
  np.testing.assert_allclose(dirs[per_scan], dirs * np.array([1.0, -1.0, 1.0]), atol=1e-12)
  np.testing.assert_array_equal(index[cfg.num_rays:], per_scan + cfg.num_rays)  # history
  np.testing.assert_array_equal(index[index], np.arange(cfg.observation_size))


@pytest.fixture(scope="module")
def steer_env():
  cfg = nav_env.env_preset("tiny", action_offset="open_loop_gait")
  return nav_env.NavEnv(dataclasses.replace(cfg, pmtg=dataclasses.replace(cfg.pmtg,
                                                                          steering=0.5)))


def test_the_observation_mirror_matches_the_env_in_the_mirrored_world(steer_env):
  """The env's observation of a mirrored robot state (pose, velocities,
  target, previous action) is the observation mirror of the original's."""
  env = steer_env
  model = env.mj_model
  hfield = encode(env.config.grid, env.config.grid.flat())
  rng = np.random.default_rng(4)
  pose = robot.STANDING_POSE + rng.uniform(-0.2, 0.2, 12).astype(np.float32)
  qpos = np.asarray(robot.standing_qpos(x=0.2, y=-0.3, z=1.0, yaw=-0.7, pose=pose), np.float64)
  qpos[3:7] = (qpos[3:7] + rng.normal(scale=0.05, size=4))  # some roll and pitch too
  qpos[3:7] /= np.linalg.norm(qpos[3:7])
  qvel = rng.normal(scale=0.5, size=model.nv)
  target = np.array([1.5, 0.8, 0.3], np.float32)
  prev = rng.normal(size=env.action_size).astype(np.float32)
  scan = rng.uniform(size=env.config.lidar.observation_size).astype(np.float32)
  tg_obs = pmtg.tg_observation(pmtg.initial_tg_state(1.3))
  mirror = symmetry.observation_mirror(env)

  def observe(qp, qv, tgt, prev_action, lidar_obs, tg):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qp, qv
    mujoco.mj_forward(model, data)
    return env._observation(mjx.put_data(model, data), hfield, types.SimpleNamespace(target=tgt),
                            lidar_obs, prev_action, tg, jnp.bool_(True))

  obs = observe(qpos, qvel, target, prev, scan, tg_obs)
  expected = mirror(obs)
  ratio = pmtg.decode_tg_params(env.config.pmtg, prev + env.action_offset).swing_stance_ratio
  obs_m = observe(symmetry.mirror_qpos(qpos), symmetry.mirror_qvel(qvel),
                  target * np.array([1, -1, 1], np.float32),
                  symmetry.mirror_action(env.config.pmtg, prev),
                  scan[symmetry.lidar_mirror(env.config.lidar)],
                  symmetry.mirror_tg_observation(env.config.pmtg, tg_obs, ratio))
  for key in ("proprio", "target", "lidar"):
    np.testing.assert_allclose(np.asarray(obs_m[key]), np.asarray(expected[key]), atol=2e-5,
                               err_msg=key)
  again = mirror(expected)   # its own inverse (the TG phase to float precision)
  for key in ("proprio", "target", "lidar"):
    np.testing.assert_allclose(np.asarray(again[key]), np.asarray(obs[key]), atol=2e-5)
  layout = env.proprio_layout
  assert float(expected["proprio"][layout["roll"]][0]) == -float(obs["proprio"][layout["roll"]][0])
  assert abs(float(obs["proprio"][layout["roll"]][0])) > 0.01   # a real roll was mirrored


def test_symmetry_cost_is_validated_and_needs_a_mirror():
  with pytest.raises(ValueError, match=r"^symmetry_cost=-1.0 is invalid: accepted range is \[0"):
    ppo.PPOConfig(symmetry_cost=-1.0)
  env = PointNav()
  wrapped = brax_wrappers.wrap(env, episode_length=30, action_repeat=1)
  with pytest.raises(ValueError, match="^symmetry_cost=1.0 is invalid without a mirror"):
    ppo.Trainer(wrapped, ppo.PPOConfig(symmetry_cost=1.0), NET, env.observation_size,
                env.action_size)
  with pytest.raises(ValueError, match="^symmetry_cost=-2.0 is invalid"):
    train.make_config("cpu", symmetry_cost=-2.0)
  cfg = train.make_config("cpu", symmetry_cost=1.0)
  assert cfg.ppo.symmetry_cost == 1.0 and dict(cfg.recipe)["symmetry_cost"] == 1.0
  # off, the fingerprint is the one written before the option existed
  assert "symmetry_cost" not in train.make_config("cpu").to_json()["ppo"]
  assert train.make_config("cpu", symmetry_cost=1.0).to_json()["ppo"]["symmetry_cost"] == 1.0


# The toy point-navigation task is mirror symmetric about its x axis.
NET = networks.NetworkConfig(encoder_sizes=(8, 4), policy_sizes=(16,), value_sizes=(16,),
                             policy_head_init_scale=1.0)
FLIP = jnp.array([1.0, -1.0])


def toy_mirror_obs(obs):
  return {"lidar": obs["lidar"], "proprio": obs["proprio"] * FLIP, "target": obs["target"] * FLIP}


def toy_mirror_action(action):
  return action * FLIP


def test_the_symmetry_loss_makes_the_trained_policy_symmetric():
  """Same toy run with and without the loss: with it the policy's mean ends
  at least 5x closer to mirror symmetric, and it still learns the task."""
  env = PointNav()
  obs = jax.vmap(lambda k: env.reset(k).obs)(jax.random.split(jax.random.PRNGKey(9), 256))
  results = {}
  for cost in (0.0, 10.0):
    cfg = ppo.PPOConfig(num_envs=8, unroll_length=10, num_minibatches=2,
                        num_updates_per_batch=2, learning_rate=1e-3, symmetry_cost=cost)
    wrapped = brax_wrappers.wrap(env, episode_length=30, action_repeat=1)
    trainer = ppo.Trainer(wrapped, cfg, NET, env.observation_size, env.action_size,
                          extra_fields=("truncation", "episode_done", "episode_metrics"),
                          mirror=(toy_mirror_obs, toy_mirror_action) if cost else None)
    state, env_state = trainer.init(seed=0)
    rewards = []
    for _ in range(40):   # as tests/test_ppo.py's learning test
      state, env_state, m = trainer.iteration(state, env_state)
      rewards.append(float(np.asarray(m["reward_mean"])[0]))
      assert ("symmetry_error" in m) == (cost > 0)
    normalizer, policy = trainer.policy_params(state)
    error = float(ppo.symmetry_error(trainer.network.policy_network, normalizer, policy, obs,
                                     toy_mirror_obs, toy_mirror_action))
    results[cost] = (error, np.mean(rewards[:5]), np.mean(rewards[-5:]))
  (plain, _, _), (sym, early, late) = results[0.0], results[10.0]
  assert sym < plain / 5, results
  assert late > early + 0.1, results
