"""PMTG trajectory generator, policy interface and the open-loop MJX walk."""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_loco import pmtg, robot
from mjx_loco.heightfield import GridConfig, encode

DT = 0.01  # the paper's 100 Hz policy step
CONFIG = pmtg.PMTGConfig()


def params(f=2.0, i=0.5, h=0.32, r=1.0) -> pmtg.TGParams:
  return pmtg.make_tg_params(CONFIG, frequency=f, intensity=i, walking_height=h,
                             swing_stance_ratio=r)


def random_params(key, n, config=CONFIG) -> pmtg.TGParams:
  """n >= 16 parameter sets inside the config's ranges: the 16 corners of the
  parameter box first (where joint limits and rates bite), then uniform draws."""
  corners = np.array(np.meshgrid(*[config.param_range(name) for name in pmtg.TG_PARAM_NAMES],
                                 indexing="ij")).reshape(pmtg.NUM_TG_PARAMS, -1)
  lo = np.array([config.param_range(name)[0] for name in pmtg.TG_PARAM_NAMES])[:, None]
  hi = np.array([config.param_range(name)[1] for name in pmtg.TG_PARAM_NAMES])[:, None]
  u = jax.random.uniform(key, (pmtg.NUM_TG_PARAMS, n - corners.shape[1]))
  values = np.concatenate([corners, lo + (hi - lo) * np.asarray(u)], axis=1)
  return pmtg.TGParams(*jnp.asarray(values, jnp.float32))


def rollout(config, p, steps, dt=DT, phase0=0.0):
  targets, phases = jax.jit(pmtg.tg_rollout, static_argnums=(0, 2, 3))(config, p, steps, dt,
                                                                        phase0)
  return np.asarray(targets), np.asarray(phases)


# ----------------------------------------------------------------------------
# Phase integration


@pytest.mark.parametrize("f", [2.0, 2.7, 4.0])
def test_phase_advances_by_two_pi_f_dt(f):
  _, phases = rollout(CONFIG, params(f=f, r=1.0), 50, phase0=0.3)
  dphi = np.mod(np.diff(np.concatenate([[0.3], phases])), 2 * np.pi)
  np.testing.assert_allclose(dphi, 2 * np.pi * f * DT, atol=2e-5)


@pytest.mark.parametrize("r", [0.5, 2.0, 3.5])
def test_stance_and_swing_rates_follow_the_ratio(r):
  f = 2.0
  _, phases = rollout(CONFIG, params(f=f, r=r), 200, phase0=0.0)
  prev = np.concatenate([[0.0], phases[:-1]])
  dphi = np.mod(phases - prev, 2 * np.pi)
  stance_rate = 2 * np.pi * f * DT * (r + 1) / (2 * r)
  swing_rate = 2 * np.pi * f * DT * (r + 1) / 2
  # Steps entirely inside one half; steps that cross a boundary are mixed.
  in_stance = (prev + stance_rate < np.pi - 1e-4) & (prev < np.pi)
  in_swing = (prev >= np.pi) & (prev + swing_rate < 2 * np.pi - 1e-4)
  assert in_stance.sum() > 10 and in_swing.sum() > 10
  np.testing.assert_allclose(dphi[in_stance], stance_rate, atol=3e-5)
  np.testing.assert_allclose(dphi[in_swing], swing_rate, atol=3e-5)


@pytest.mark.parametrize("r", [0.5, 1.0, 3.0, 4.0])
def test_stance_takes_r_over_r_plus_one_of_a_cycle(r):
  f, dt = 2.0, 0.0005  # fine steps: the count resolves the fraction to 0.1%
  steps = int(round(1.0 / (f * dt)))  # exactly one cycle
  _, phases = rollout(CONFIG, params(f=f, r=r), steps, dt=dt, phase0=0.0)
  assert np.mean(phases < np.pi) == pytest.approx(r / (r + 1), abs=2e-3)


def test_boundary_crossing_step_matches_piecewise_integration():
  """A step that crosses stance -> swing spends its time at both rates."""
  f, r = 3.0, 3.0
  stance_rate = 2 * np.pi * f * (r + 1) / (2 * r)   # rad/s
  swing_rate = 2 * np.pi * f * (r + 1) / 2
  phi0 = np.pi - 0.02
  t_to_boundary = 0.02 / stance_rate
  expected = np.pi + swing_rate * (DT - t_to_boundary)
  new = pmtg.advance_phase(jnp.float32(phi0), jnp.float32(f), jnp.float32(r), DT)
  assert float(new) == pytest.approx(expected, abs=1e-5)


def test_constant_parameters_give_a_periodic_trajectory():
  f = 2.5  # 40 steps per cycle at dt = 0.01
  p = params(f=f, i=0.7, h=0.2, r=2.0)
  period = int(round(1 / (f * DT)))
  targets, _ = rollout(CONFIG, p, 3 * period)
  np.testing.assert_allclose(targets[period:2 * period], targets[:period], atol=2e-4)
  np.testing.assert_allclose(targets[2 * period:], targets[:period], atol=2e-4)
  # ... and not trivially constant.
  assert np.ptp(targets[:period], axis=0).max() > 0.3


# ----------------------------------------------------------------------------
# Gaits


def test_gait_offsets_in_our_leg_order():
  # FACTS.md lists legs FL, RL, FR, RR; ours are FR, FL, RR, RL.
  published = {"walk": (0, .25, .5, .75), "trot": (0, .5, .5, 0), "pace": (0, 0, .5, .5),
               "bound": (0, .5, 0, .5)}
  for gait, (fl, rl, fr, rr) in published.items():
    assert pmtg.GAIT_OFFSETS[gait] == (fr, fl, rr, rl), gait
  # Named pairs move together / in anti-phase, independent of any table.
  o = {g: dict(zip(robot.LEGS, pmtg.GAIT_OFFSETS[g])) for g in pmtg.GAITS}
  assert o["trot"]["FL"] == o["trot"]["RR"] and o["trot"]["FR"] == o["trot"]["RL"]
  assert o["pace"]["FL"] == o["pace"]["RL"] and o["pace"]["FR"] == o["pace"]["RR"]
  assert o["bound"]["FL"] == o["bound"]["FR"] and o["bound"]["RL"] == o["bound"]["RR"]
  for g, pair in (("trot", ("FL", "FR")), ("pace", ("FL", "FR")), ("bound", ("FL", "RL"))):
    assert abs(o[g][pair[0]] - o[g][pair[1]]) == 0.5
  assert sorted(o["walk"].values()) == [0, .25, .5, .75]


@pytest.mark.parametrize("gait", pmtg.GAITS)
@pytest.mark.parametrize("r", [1.0, 3.0])
def test_each_leg_is_the_reference_leg_shifted_in_time(gait, r):
  """Leg k at time t does what FL did at time t + offset_k / f (the offsets
  are fractions of the cycle time, so every leg keeps the stance fraction)."""
  config = dataclasses.replace(CONFIG, gait=gait)
  f = 2.5
  period = int(round(1 / (f * DT)))
  targets, phases = rollout(config, params(f=f, i=0.8, h=0.3, r=r), 2 * period)
  per_leg = targets.reshape(-1, 4, 3)
  fl = robot.LEGS.index("FL")
  for leg, offset in zip(range(4), config.leg_offsets):
    shift = int(round(offset * period))
    assert abs(offset * period - shift) < 1e-6  # offsets land on whole steps here
    np.testing.assert_allclose(per_leg[:period, leg], per_leg[shift:shift + period, fl],
                               atol=2e-4, err_msg=f"{gait} {robot.LEGS[leg]}")
  # The main phase (the observed one) is FL's phase: offset 0 in every gait.
  lp = np.asarray(pmtg.leg_phases(jnp.asarray(phases), jnp.full(phases.shape, r), config))
  np.testing.assert_allclose(np.cos(lp[:, fl]), np.cos(phases), atol=1e-5)


@pytest.mark.parametrize("gait", pmtg.GAITS)
def test_legs_lift_in_swing_and_push_back_in_stance(gait):
  """Stance (phi < pi): the foot moves backwards at an almost constant leg
  length; swing: the foot is lifted (sagittal FK of the joint targets)."""
  config = dataclasses.replace(CONFIG, gait=gait)
  p = params(f=2.0, i=0.5, h=0.32, r=2.0)
  targets, phases = rollout(config, p, 100)
  x, z = (np.asarray(a) for a in pmtg.foot_in_hip_frame(jnp.asarray(targets)))
  length = np.hypot(x, z)
  lp = np.asarray(pmtg.leg_phases(jnp.asarray(phases), jnp.full(phases.shape, 2.0), config))
  stance = lp < np.pi
  both_stance = stance[1:] & stance[:-1]
  assert np.all(np.diff(x, axis=0)[both_stance] < 0)  # foot moves backwards under the hip
  # Stance: hip-to-toe length nearly constant (stance_amplitude is -0.02 rad);
  # the toe follows an arc about the hip, so its height varies ~1 cm.
  assert np.ptp(length[stance]) < 0.005
  assert z[~stance].max() - z[stance].min() > 0.05  # swing lifts (0.45 rad of extension)
  assert stance.mean() == pytest.approx(2.0 / 3.0, abs=0.03)


# ----------------------------------------------------------------------------
# Laikago mapping, checked against MuJoCo's kinematics


def test_leg_space_mapping_matches_mujoco_kinematics():
  """swing = angle of the hip-to-toe line (positive = foot forward), extend
  sets its length 2 L cos(pi/4 - extend/2); measured in the MuJoCo model."""
  grid = GridConfig(size_x=2, size_y=2, cell=0.5)
  model = robot.build_model(grid)
  data = mujoco.MjData(model)
  ids = robot.body_ids()
  rng = np.random.default_rng(0)
  swing = rng.uniform(-0.5, 0.5, (20, 4)).astype(np.float32)
  extend = rng.uniform(-0.6, 0.9, (20, 4)).astype(np.float32)
  joints = np.asarray(pmtg.leg_space_to_joints(jnp.asarray(swing), jnp.asarray(extend)))
  fk_x, fk_z = (np.asarray(a) for a in pmtg.foot_in_hip_frame(jnp.asarray(joints)))
  for k in range(len(joints)):
    data.qpos[:] = np.asarray(robot.standing_qpos(z=1.0, pose=joints[k]))
    mujoco.mj_kinematics(model, data)
    for leg_i, leg in enumerate(robot.LEGS):
      rel = data.site_xpos[robot.foot_site_ids()[leg_i]] - data.xpos[ids[f"{leg}_thigh"]]
      assert rel[0] == pytest.approx(fk_x[k, leg_i], abs=1e-5)
      assert rel[2] == pytest.approx(fk_z[k, leg_i], abs=1e-5)
      length = 2 * pmtg.LINK_LENGTH * math.cos(math.pi / 4 - extend[k, leg_i] / 2)
      assert math.hypot(rel[0], rel[2]) == pytest.approx(length, abs=1e-5)
      assert math.atan2(rel[0], -rel[2]) == pytest.approx(swing[k, leg_i], abs=1e-5)


def test_zero_intensity_is_the_standing_leg():
  targets, _ = rollout(CONFIG, params(i=0.0, h=0.32), 30)
  np.testing.assert_allclose(np.ptp(targets, axis=0), 0.0, atol=1e-7)
  per_leg = targets[0].reshape(4, 3)
  np.testing.assert_allclose(per_leg[:, 0], 0.0)
  np.testing.assert_allclose(per_leg[:, 1], math.pi / 4 - 0.16, atol=1e-6)
  np.testing.assert_allclose(per_leg[:, 2], -math.pi / 2 + 0.32, atol=1e-6)
  # Within a few degrees of robot.STANDING_POSE (same height, foot under the hip).
  np.testing.assert_allclose(targets[0], robot.STANDING_POSE, atol=0.05)
  np.testing.assert_allclose(np.asarray(pmtg.tg_neutral_pose(0.32)), targets[0], atol=1e-6)
  batch = pmtg.tg_neutral_pose(jnp.array([0.1, 0.5]))
  assert batch.shape == (2, 12)
  np.testing.assert_allclose(np.asarray(batch[:, 2]), -math.pi / 2 + np.array([0.1, 0.5]),
                             atol=1e-6)


# ----------------------------------------------------------------------------
# Joint limits and smoothness


def test_tg_targets_stay_inside_joint_limits_for_any_parameters_in_range():
  n = 256
  p = random_params(jax.random.PRNGKey(1), n)
  phases = jax.random.uniform(jax.random.PRNGKey(2), (n,), maxval=2 * np.pi)
  step = jax.jit(jax.vmap(lambda p, s: pmtg.tg_step(p, s, DT, CONFIG)))
  state = pmtg.TGState(phases)
  for _ in range(60):
    targets, state = step(p, state)
    assert np.all(np.asarray(targets) >= robot.JOINT_LOWER)
    assert np.all(np.asarray(targets) <= robot.JOINT_UPPER)


@pytest.mark.parametrize("mode", pmtg.ACTION_MODES)
@pytest.mark.parametrize("squash", pmtg.SQUASHES)
def test_policy_targets_stay_inside_joint_limits_for_any_action(mode, squash):
  config = dataclasses.replace(CONFIG, action_mode=mode, squash=squash)
  n = 512
  # Unbounded policy outputs, including huge ones that saturate everything.
  action = 5.0 * jax.random.normal(jax.random.PRNGKey(3), (n, pmtg.action_size(config)))
  action = action.at[:4].set(jnp.array([[1e6], [-1e6], [3.0], [-3.0]]))
  state = pmtg.initial_tg_state(jax.random.uniform(jax.random.PRNGKey(4), (n,), maxval=6.28))
  step = jax.jit(lambda a, s: pmtg.action_to_targets(config, a, s, DT))
  for _ in range(20):
    targets, state, _ = step(action, state)
    t = np.asarray(targets)
    assert t.shape == (n, 12) and np.all(np.isfinite(t))
    assert np.all(t >= robot.JOINT_LOWER) and np.all(t <= robot.JOINT_UPPER)
  # Clipping is active (the unclipped reactive/TG+residual targets exceed the limits).
  if mode == "reactive":
    assert np.any(t == robot.JOINT_LOWER) or np.any(t == robot.JOINT_UPPER)


def test_per_step_change_is_bounded_for_constant_parameters():
  """|d target| <= (max phase step) * (max slope of the target in phase)."""
  n = 256
  p = random_params(jax.random.PRNGKey(5), n)
  targets, _ = jax.vmap(lambda q: pmtg.tg_rollout(CONFIG, q, 120, DT))(p)
  delta = np.abs(np.diff(np.asarray(targets), axis=1)).max(axis=1).reshape(n, 4, 3)
  f, i, r = (np.asarray(x) for x in (p.frequency, p.intensity, p.swing_stance_ratio))
  max_dphi = 2 * np.pi * f * DT * (r + 1) / 2 * np.maximum(1.0, 1.0 / r)
  a_ext = max(abs(CONFIG.lift_amplitude), abs(CONFIG.stance_amplitude))
  hip_bound = max_dphi * i * (CONFIG.swing_amplitude + 0.5 * a_ext)
  knee_bound = max_dphi * i * a_ext
  assert np.all(delta[:, :, 0] == 0)  # the TG does not use abduction
  assert np.all(delta[:, :, 1] <= hip_bound[:, None] + 1e-5)
  assert np.all(delta[:, :, 2] <= knee_bound[:, None] + 1e-5)
  # The bound is meaningful: a fast gait moves its joints by a good fraction of it.
  assert delta[:, :, 2].max() > 0.3 * knee_bound.max()


# ----------------------------------------------------------------------------
# Batching


def test_jit_vmap_over_a_batch_with_different_parameters_per_env():
  n = 64
  p = random_params(jax.random.PRNGKey(6), n)
  phases = jax.random.uniform(jax.random.PRNGKey(7), (n,), maxval=2 * np.pi)
  batched = jax.jit(jax.vmap(lambda p, s: pmtg.tg_step(p, s, DT, CONFIG)))
  targets, new_state = batched(p, pmtg.TGState(phases))
  assert targets.shape == (n, 12) and new_state.phase.shape == (n,)
  # Broadcasting over leading axes (no vmap) gives the same answer.
  t2, s2 = jax.jit(lambda p, s: pmtg.tg_step(p, s, DT, CONFIG))(p, pmtg.TGState(phases))
  np.testing.assert_allclose(np.asarray(t2), np.asarray(targets), atol=1e-6)
  # ... and so does each environment on its own.
  for k in (0, 1, 17, n - 1):
    pk = jax.tree.map(lambda x: x[k], p)   # (steer None: no leaf)
    tk, sk = pmtg.tg_step(pk, pmtg.TGState(phases[k]), DT, CONFIG)
    np.testing.assert_allclose(np.asarray(tk), np.asarray(targets[k]), atol=1e-6)
    assert float(sk.phase) == pytest.approx(float(new_state.phase[k]), abs=1e-6)
  # Different parameters really give different targets.
  assert np.ptp(np.asarray(targets), axis=0).max() > 0.2


def test_action_to_targets_vmaps_with_per_env_actions():
  n = 16
  action = jax.random.normal(jax.random.PRNGKey(8), (n, pmtg.action_size(CONFIG)))
  state = pmtg.initial_tg_state(jnp.zeros(n))
  fn = lambda a, s: pmtg.action_to_targets(CONFIG, a, s, DT)
  t_v, s_v, o_v = jax.jit(jax.vmap(fn))(action, state)
  t_b, s_b, o_b = jax.jit(fn)(action, state)
  assert t_v.shape == (n, 12) and o_v.shape == (n, 2)
  np.testing.assert_allclose(np.asarray(t_v), np.asarray(t_b), atol=1e-6)
  np.testing.assert_allclose(np.asarray(o_v), np.asarray(o_b), atol=1e-6)
  # Different frequencies per env -> different phases after one step.
  assert np.ptp(np.asarray(s_v.phase)) > 0.01


# ----------------------------------------------------------------------------
# Policy-facing interface


def test_action_and_observation_sizes():
  assert pmtg.action_size(CONFIG) == 16 and pmtg.tg_observation_size(CONFIG) == 2
  reactive = dataclasses.replace(CONFIG, action_mode="reactive")
  assert pmtg.action_size(reactive) == 12 and pmtg.tg_observation_size(reactive) == 0


def test_tg_observation_is_shifted_cos_sin_of_the_phase():
  phi = jnp.linspace(0, 2 * np.pi, 33, endpoint=False)
  obs = np.asarray(pmtg.tg_observation(pmtg.TGState(phi)))
  np.testing.assert_allclose(obs[:, 0], (np.cos(phi) + 1) / 2, atol=1e-6)
  np.testing.assert_allclose(obs[:, 1], (np.sin(phi) + 1) / 2, atol=1e-6)
  assert obs.min() >= 0 and obs.max() <= 1
  # action_to_targets observes the state it returns.
  action = jnp.zeros(16)
  _, state, obs1 = pmtg.action_to_targets(CONFIG, action, pmtg.initial_tg_state(1.0), DT)
  np.testing.assert_allclose(np.asarray(obs1), np.asarray(pmtg.tg_observation(state)))


@pytest.mark.parametrize("squash", pmtg.SQUASHES)
def test_squashing_maps_actions_into_the_ranges(squash):
  config = dataclasses.replace(CONFIG, squash=squash)
  mid = pmtg.decode_tg_params(config, jnp.zeros(16))
  big = pmtg.decode_tg_params(config, jnp.full(16, 1e3))
  small = pmtg.decode_tg_params(config, jnp.full(16, -1e3))
  for k, name in enumerate(pmtg.TG_PARAM_NAMES):
    lo, hi = config.param_range(name)
    assert float(mid[k]) == pytest.approx((lo + hi) / 2, abs=1e-6), name
    assert float(big[k]) == pytest.approx(hi, abs=1e-5), name
    assert float(small[k]) == pytest.approx(lo, abs=1e-5), name
  if squash == "tanh":
    half = pmtg.decode_tg_params(config, jnp.full(16, 0.5))
    lo, hi = config.frequency_range
    assert float(half.frequency) == pytest.approx(lo + (hi - lo) * (np.tanh(0.5) + 1) / 2)
  # encode is the inverse of decode inside the ranges.
  p = random_params(jax.random.PRNGKey(9), 32, config)
  back = pmtg.decode_tg_params(config, pmtg.encode_tg_params(config, p))
  for name, a, b in zip(pmtg.TG_PARAM_NAMES, p, back):
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=2e-4, err_msg=name)


def test_residuals_add_to_the_tg_targets_within_their_scale():
  p = params(f=3.0, i=0.0, h=0.32, r=1.0)  # constant TG: the standing leg
  tg_action = pmtg.encode_tg_params(CONFIG, p)
  state = pmtg.initial_tg_state(0.0)
  tg_targets, _ = pmtg.tg_step(pmtg.decode_tg_params(CONFIG, jnp.concatenate(
      [tg_action, jnp.zeros(12)])), state, DT, CONFIG)
  residual = jnp.linspace(-3.0, 3.0, 12)
  targets, _, _ = pmtg.action_to_targets(CONFIG, jnp.concatenate([tg_action, residual]),
                                         state, DT)
  expected = np.clip(np.asarray(tg_targets) + CONFIG.residual_scale * np.tanh(residual),
                     robot.JOINT_LOWER, robot.JOINT_UPPER)
  np.testing.assert_allclose(np.asarray(targets), expected, atol=1e-5)
  assert np.abs(np.asarray(targets) - np.asarray(tg_targets)).max() <= CONFIG.residual_scale + 1e-6


def test_reactive_action_is_the_standing_pose_plus_a_scaled_action():
  config = dataclasses.replace(CONFIG, action_mode="reactive", reactive_scale=0.4)
  state = pmtg.initial_tg_state(1.234)
  zero_targets, same_state, obs = pmtg.action_to_targets(config, jnp.zeros(12), state, DT)
  np.testing.assert_allclose(np.asarray(zero_targets), robot.STANDING_POSE, atol=1e-7)
  assert float(same_state.phase) == pytest.approx(1.234) and obs.shape == (0,)
  action = jnp.linspace(-0.8, 0.8, 12)
  targets, _, _ = pmtg.action_to_targets(config, action, state, DT)
  expected = np.clip(robot.STANDING_POSE + 0.4 * np.tanh(np.asarray(action)),
                     robot.JOINT_LOWER, robot.JOINT_UPPER)
  np.testing.assert_allclose(np.asarray(targets), expected, atol=1e-6)


def test_steering_adds_one_action_entry_that_scales_each_sides_stride():
  steer_cfg = dataclasses.replace(CONFIG, steering=0.5)
  assert pmtg.action_size(steer_cfg) == 17 and pmtg.num_steer_entries(CONFIG) == 0
  reactive = dataclasses.replace(steer_cfg, action_mode="reactive")
  assert pmtg.action_size(reactive) == 12   # no TG, no steer
  walk = pmtg.make_tg_params(steer_cfg, **pmtg.OPEN_LOOP_PARAMS)
  state = pmtg.initial_tg_state(0.7)
  # Zero steer is the paper's TG exactly (same targets as the 16-entry action).
  plain, _, _ = pmtg.action_to_targets(CONFIG, pmtg.tg_action(CONFIG, walk), state, DT)
  straight, _, _ = pmtg.action_to_targets(steer_cfg, pmtg.tg_action(steer_cfg, walk), state, DT)
  np.testing.assert_array_equal(np.asarray(plain), np.asarray(straight))
  # steer s: the right legs' swing x (1 + 0.5 s), the left legs' x (1 - 0.5 s)
  for s in (0.6, -1.0):
    action = pmtg.tg_action(steer_cfg, walk._replace(steer=jnp.float32(s)))
    decoded = pmtg.decode_tg_params(steer_cfg, action)
    assert float(decoded.steer) == pytest.approx(s, abs=1e-5)
    phase = pmtg.advance_phase(state.phase, walk.frequency, walk.swing_stance_ratio, DT)
    legs = pmtg.leg_phases(phase, walk.swing_stance_ratio, steer_cfg)
    swing0, extend0 = pmtg.swing_extend(legs, walk.intensity, walk.walking_height, steer_cfg)
    swing, extend = pmtg.swing_extend(legs, walk.intensity, walk.walking_height, steer_cfg, s)
    side = np.array([1.0, -1.0, 1.0, -1.0])   # FR, FL, RR, RL
    np.testing.assert_allclose(np.asarray(swing), np.asarray(swing0) * (1 + 0.5 * s * side),
                               atol=1e-6)
    np.testing.assert_array_equal(np.asarray(extend), np.asarray(extend0))  # lift unchanged
    targets, _, _ = pmtg.action_to_targets(steer_cfg, action, state, DT)
    expected = robot.clip_targets(pmtg.leg_space_to_joints(swing, extend))
    np.testing.assert_allclose(np.asarray(targets), np.asarray(expected), atol=1e-6)
  # the residuals are still entries 4:16, the steer entry is the last
  residual = jnp.linspace(-0.3, 0.3, 12)
  a = pmtg.tg_action(steer_cfg, walk, residual)
  assert a.shape == (17,)
  with_res, _, _ = pmtg.action_to_targets(steer_cfg, a, state, DT)
  np.testing.assert_allclose(np.asarray(with_res), np.clip(
      np.asarray(straight) + np.asarray(residual), robot.JOINT_LOWER, robot.JOINT_UPPER),
      atol=1e-5)
  with pytest.raises(ValueError, match="^steer=1.5 is invalid"):
    pmtg.make_tg_params(steer_cfg, **pmtg.OPEN_LOOP_PARAMS, steer=1.5)


# ----------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("field, value", [
    ("frequency_range", (-1.0, 3.0)),
    ("frequency_range", (0.0, 3.0)),
    ("frequency_range", (4.0, 2.0)),
    ("gait", "gallop"),
    ("action_mode", "torque"),
    ("squash", "sigmoid"),
    ("intensity_range", (-0.1, 1.0)),
    ("intensity_range", (0.0, float("nan"))),
    ("walking_height_range", (0.0, 1.5)),
    ("swing_stance_ratio_range", (0.0, 2.0)),
    ("residual_scale", -0.1),
    ("reactive_scale", float("inf")),
    ("lift_amplitude", -1.0),
    ("steering", 1.5),
    ("steering", -0.1),
])
def test_bad_config_raises_value_error_naming_the_field(field, value):
  with pytest.raises(ValueError, match=field) as info:
    pmtg.PMTGConfig(**{field: value})
  assert repr(value) in str(info.value) and "accepted" in str(info.value)


@pytest.mark.parametrize("field, value", [
    ("frequency", -2.0), ("frequency", 10.0), ("intensity", -0.5),
    ("walking_height", 2.0), ("swing_stance_ratio", 0.0), ("frequency", float("nan"))])
def test_bad_tg_parameters_raise_value_error_naming_the_field(field, value):
  values = dict(frequency=3.0, intensity=0.3, walking_height=0.32, swing_stance_ratio=3.0)
  values[field] = value
  with pytest.raises(ValueError, match=f"^{field}=") as info:
    pmtg.make_tg_params(CONFIG, **values)
  assert "accepted range" in str(info.value)


def test_wrong_action_size_raises():
  with pytest.raises(ValueError, match="action.shape"):
    pmtg.action_to_targets(CONFIG, jnp.zeros(12), pmtg.initial_tg_state(), DT)


def test_default_configs_are_valid_and_hashable():
  assert hash(pmtg.PMTGConfig()) == hash(pmtg.PMTGConfig())
  pmtg.make_tg_params(pmtg.OPEN_LOOP_CONFIG, **pmtg.OPEN_LOOP_PARAMS)


# ----------------------------------------------------------------------------
# Command line


def test_cli_writes_the_plot(tmp_path, capsys):
  out = tmp_path / "pmtg.png"
  pmtg.main(["--plot", str(out), "--gaits", "trot", "walk", "--cycles", "1.5"])
  assert out.stat().st_size > 10_000
  with open(out, "rb") as fh:
    assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
  with pytest.raises(SystemExit):
    pmtg.main(["--help"])
  help_text = capsys.readouterr().out
  for flag in ("--plot", "--gaits", "--frequency", "--intensity", "--walking-height",
               "--swing-stance-ratio", "--cycles", "--dt"):
    assert flag in help_text
  with pytest.raises(ValueError, match="frequency"):
    pmtg.main(["--plot", str(out), "--frequency", "-1"])


# ----------------------------------------------------------------------------
# Open loop in MJX: the TG alone walks, and at zero intensity stands


WALK_SECONDS = 10.0


@pytest.fixture(scope="module")
def open_loop_rollouts():
  """One compile: jit(vmap(lax.scan over 1000 policy steps)) for 4 envs,
  env 0 = the default open-loop trot, env 1 = the same TG at zero intensity,
  envs 2 and 3 = the trot steered fully left and right (steering 0.5).
  Actions go through the policy interface (action_to_targets), as in the env;
  the config has the steer entry, at zero for envs 0 and 1 (the paper's TG:
  tested equal to the config without it above).
  """
  grid = GridConfig(size_x=16, size_y=8, cell=0.1)
  heights = grid.flat()
  hfield = encode(grid, heights)
  physics = robot.physics_preset("paper")
  mx = robot.put_model(robot.build_model(grid, physics))
  config = dataclasses.replace(pmtg.OPEN_LOOP_CONFIG, steering=0.5)
  steps = int(round(WALK_SECONDS / physics.control_dt))
  trunk = robot.body_ids()["trunk"]

  def rollout(action):
    data = robot.reset_data(mx, hfield, robot.standing_qpos(z=robot.NOMINAL_HEIGHT))

    def policy_step(carry, _):
      data, tg_state = carry
      targets, tg_state, _ = pmtg.action_to_targets(config, action, tg_state,
                                                     physics.control_dt)
      data = robot.physics_step(mx, data, hfield, targets, physics)
      record = dict(pos=data.qpos[:3], up_z=data.xmat[trunk][2, 2],
                    heading=jnp.arctan2(data.xmat[trunk][1, 0], data.xmat[trunk][0, 0]),
                    clearance=robot.trunk_ground_clearance(grid, heights, data),
                    finite=robot.is_finite(data), targets=targets)
      return (data, tg_state), record

    _, records = jax.lax.scan(policy_step, (data, pmtg.initial_tg_state()), None, length=steps)
    return records

  walk = pmtg.make_tg_params(config, **pmtg.OPEN_LOOP_PARAMS)
  stand = walk._replace(intensity=jnp.float32(0.0))
  left, right = (walk._replace(steer=jnp.float32(v)) for v in (1.0, -1.0))
  actions = jnp.stack([pmtg.tg_action(config, p) for p in (walk, stand, left, right)])
  records = jax.jit(jax.vmap(rollout))(actions)
  records = jax.tree.map(np.asarray, records)
  records["tilt_deg"] = np.degrees(np.arccos(np.clip(records["up_z"], -1.0, 1.0)))
  records["decoded"] = pmtg.decode_tg_params(config, actions)
  records["dt"] = physics.control_dt
  return records


@pytest.mark.slow
def test_open_loop_tg_walks_forward_without_falling(open_loop_rollouts):
  r = open_loop_rollouts
  pos = r["pos"][0]
  assert r["finite"][0].all()
  forward = pos[-1, 0] - pos[0, 0]
  assert forward >= 1.0, f"walked {forward:.2f} m in {WALK_SECONDS} s"
  assert r["tilt_deg"][0].max() < 30.0
  assert r["clearance"][0].min() > 0.05  # the trunk never comes near the ground
  assert pos[:, 2].min() > 0.3
  # It is a gait, not a slide: the joint targets cycle at the TG frequency.
  knee = r["targets"][0][:, 2]
  assert np.ptp(knee) > 0.2
  # Progress is steady, not one lucky lurch: every 2 s window moves forward.
  window = int(round(2.0 / r["dt"]))
  assert np.all(np.diff(pos[::window, 0]) > 0.1)


@pytest.mark.slow
def test_steer_turns_the_trot_left_and_right_without_falling(open_loop_rollouts):
  """Full steer (steering 0.5) turns the trot more than 90 degrees each way
  in 10 s on flat ground at 1 kHz, where the unsteered trot holds its
  heading to within 30 degrees."""
  r = open_loop_rollouts
  turn = np.degrees(np.unwrap(r["heading"], axis=1))
  turn = turn[:, -1] - turn[:, 0]
  assert abs(turn[0]) < 30.0                       # straight
  assert turn[2] > 90.0 and turn[3] < -90.0        # left (steer +1), right (steer -1)
  assert 0.6 < -turn[3] / turn[2] < 1.6            # the two turns are alike
  for env in (2, 3):
    assert r["finite"][env].all() and r["tilt_deg"][env].max() < 30.0
    assert r["clearance"][env].min() > 0.05
    # it walks while it turns: not a spin in place
    assert np.linalg.norm(r["pos"][env][-1, :2] - r["pos"][env][0, :2]) > 0.5


@pytest.mark.slow
def test_zero_intensity_tg_stands_still(open_loop_rollouts):
  r = open_loop_rollouts
  assert float(r["decoded"].intensity[1]) < 1e-5
  pos = r["pos"][1]
  assert r["finite"][1].all()
  assert r["tilt_deg"][1].max() < 3.0
  # Starting from robot.STANDING_POSE (hip 0.67) the TG's neutral leg (hip
  # 0.625, foot under the hip) moves the trunk ~4 cm back, and the lightly
  # damped stance rocks for a few seconds; over the last 5 s it is still.
  settle = int(round(5.0 / r["dt"]))
  assert np.abs(pos[:, :2] - pos[0, :2]).max() < 0.07
  assert np.abs(pos[settle:, :2] - pos[settle, :2]).max() < 0.005
  assert np.ptp(pos[settle:, 2]) < 0.002
  assert np.ptp(r["targets"][1], axis=0).max() < 1e-5


def test_action_summary_reads_back_the_encoded_gait():
  cfg = pmtg.PMTGConfig(steering=0.5)
  params = pmtg.make_tg_params(cfg, frequency=3.0, intensity=0.3, walking_height=0.32,
                               swing_stance_ratio=3.0)
  residuals = jnp.asarray([0.1, -0.2] * 6)
  base = pmtg.tg_action(cfg, params._replace(steer=-0.5), residuals)
  batch = jnp.stack([base, pmtg.tg_action(cfg, params._replace(intensity=0.1, steer=0.5))])
  np.testing.assert_allclose(np.asarray(pmtg.decode_residuals(cfg, base)), residuals, atol=1e-5)
  out = {k: float(v) for k, v in jax.jit(functools.partial(pmtg.action_summary, cfg))(batch).items()}
  assert out["tg_intensity"] == pytest.approx(0.2, abs=1e-4)  # (0.3 + 0.1) / 2
  assert out["tg_walking_height"] == pytest.approx(0.32, abs=1e-4)
  assert out["residual_abs"] == pytest.approx(0.15 / 2, abs=1e-4)  # second row: none
  assert out["steer_abs"] == pytest.approx(0.5, abs=1e-4)
  assert "steer_abs" not in pmtg.action_summary(pmtg.PMTGConfig(), base[:-1])
  with pytest.raises(ValueError, match="action_mode='reactive'"):
    pmtg.action_summary(pmtg.PMTGConfig(action_mode="reactive"), base[:12])
