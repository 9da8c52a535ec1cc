"""Foundation tests: the Laikago model, PD physics, per-environment heightfields.

One jitted rollout function (a lax.scan over policy steps of a vmapped
physics step) is compiled per physics preset and shared by every test.
"""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_loco import robot
from mjx_loco.heightfield import GridConfig, encode, height_at

# nrow != ncol on purpose: 81 rows (y) x 101 columns (x).
GRID = GridConfig(size_x=4.0, size_y=3.2, cell=0.04)
STANDING_HEIGHT = 0.4225  # trunk origin above flat ground at rest (measured)
CHUNK = 50  # policy steps per compiled rollout call (0.5 s at 100 Hz)
BATCH = 2


def rugged(seed, amplitude=0.04, smooth=4):
  rng = np.random.default_rng(seed)
  h = rng.uniform(-amplitude, amplitude, GRID.shape)
  k = np.ones(smooth) / smooth
  for axis in (0, 1):
    h = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, h)
  return h.astype(np.float32)


def tilt_deg(quat):
  """Angle between the trunk's z axis and the world's z axis."""
  w, x, y, z = np.moveaxis(np.asarray(quat), -1, 0)
  zz = 1 - 2 * (x * x + y * y)
  return np.degrees(np.arccos(np.clip(zz, -1, 1)))


class Sim:
  """A compiled batched rollout for one physics preset."""

  def __init__(self, physics):
    self.physics = physics
    self.model = robot.build_model(GRID, physics)
    self.mx = robot.put_model(self.model)
    step = jax.vmap(lambda d, h, t: robot.physics_step(self.mx, d, h, t, physics))

    def chunk(d, hd, targets):
      def body(d, t):
        d = step(d, hd, t)
        c = d._impl.contact
        return d, (d.qpos, robot_feet(d), c.dist, c.pos)
      return jax.lax.scan(body, d, targets)

    self.chunk = jax.jit(chunk)
    self.reset = jax.jit(jax.vmap(lambda h, q: robot.reset_data(self.mx, h, q)))

  def run(self, heights, qpos0, targets):
    """heights (B, nrow, ncol), qpos0 (B, 19), targets (T, B, 12) with T % CHUNK == 0."""
    hd = encode(GRID, jnp.asarray(heights))
    d = self.reset(hd, jnp.asarray(qpos0))
    out = []
    for i in range(0, targets.shape[0], CHUNK):
      d, o = self.chunk(d, hd, jnp.asarray(targets[i:i + CHUNK]))
      out.append(jax.tree_util.tree_map(np.asarray, o))
    qpos, feet, cdist, cpos = (np.concatenate(x) for x in zip(*out))
    return d, qpos, feet, cdist, cpos


def robot_feet(d):
  return jax.vmap(robot.foot_positions)(d)


@pytest.fixture(scope="module")
def paper():
  return Sim(robot.physics_preset("paper"))


@pytest.fixture(scope="module")
def fast():
  return Sim(robot.physics_preset("fast"))


def standing_targets(steps):
  return np.tile(robot.STANDING_POSE, (steps, BATCH, 1))


def c_rollout(physics, heights, qpos0, targets):
  """MuJoCo C reference: qpos after each policy step."""
  model = robot.build_model(GRID, physics, heights=heights)
  data = mujoco.MjData(model)
  data.qpos[:] = qpos0
  mujoco.mj_forward(model, data)
  out = []
  for t in targets:
    robot.physics_step_c(model, data, t, physics)
    out.append(data.qpos.copy())
  return model, data, np.array(out)


# ----------------------------------------------------------------------------


def test_model_compiles_with_laikago_numbers():
  model = robot.build_model(GRID, robot.PhysicsConfig())
  assert model.nu == 12 and model.njnt == 13 and model.nq == 19
  names = [model.joint(i).name for i in range(1, 13)]
  assert tuple(names) == robot.JOINT_NAMES
  np.testing.assert_allclose(model.jnt_range[1:, 0], robot.JOINT_LOWER, atol=1e-5)
  np.testing.assert_allclose(model.jnt_range[1:, 1], robot.JOINT_UPPER, atol=1e-5)
  np.testing.assert_allclose(np.degrees(model.jnt_range[1:4]),
                             [[-50, 60], [-30, 225], [-159, -35]], atol=1e-3)
  np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], robot.TORQUE_LIMIT, atol=1e-4)
  total = model.body_mass.sum()
  assert 22.0 <= total <= 26.0, total
  assert model.nmat >= 1
  assert model.nhfield == 1 and model.hfield_nrow[0] == 81 and model.hfield_ncol[0] == 101
  robot.put_model(model)  # converts to MJX
  # the evaluation variant adds the obstacle pool; training carries none
  ev = robot.build_model(GRID, robot.PhysicsConfig(), variant="eval", num_obstacles=3)
  assert ev.nmocap == 3 and model.nmocap == 0


def test_toe_fusion_keeps_the_rigid_bodies():
  """Fused (the default) and unfused models: 4 bodies fewer, the same toe
  centres, centre of mass and joint-space mass matrix at a random pose, and
  the body ids the env uses name the same bodies."""
  fused = robot.build_model(GRID)
  apart = robot.build_model(GRID, fuse_static=False)
  assert apart.nbody - fused.nbody == 4
  assert all(mujoco.mj_name2id(fused, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_toe") == -1
             for leg in robot.LEGS)
  for name, i in robot.body_ids().items():
    assert fused.body(i).name == name
  pose = robot.STANDING_POSE + np.random.default_rng(0).uniform(-0.3, 0.3, 12)
  qpos = np.asarray(robot.standing_qpos(z=0.8, yaw=0.4, pose=jnp.asarray(pose, jnp.float32)))
  out = []
  for m in (fused, apart):
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass)
    out.append((d.site_xpos[list(robot.foot_site_ids())].copy(), d.subtree_com[1].copy(), mass))
  (toes_f, com_f, mass_f), (toes_a, com_a, mass_a) = out
  np.testing.assert_allclose(toes_f, toes_a, atol=1e-9)
  np.testing.assert_allclose(com_f, com_a, atol=1e-9)
  np.testing.assert_allclose(mass_f, mass_a, rtol=1e-9, atol=1e-12)
  assert np.abs(mass_f).max() > 1.0   # not two empty matrices


def _check_standing(qpos, label):
  settle = qpos.shape[0] - 500  # the last 5 s
  window = qpos[settle:]
  height = window[:, 2]
  assert np.all(np.abs(height - robot.NOMINAL_HEIGHT) < 0.02), (label, height.min(), height.max())
  assert tilt_deg(window[:, 3:7]).max() < 2.0, label
  drift = np.linalg.norm(window[:, :2] - window[0, :2], axis=-1).max()
  assert drift < 0.02, (label, drift)


@pytest.mark.parametrize("preset", ["paper", "fast"])
def test_standing_after_drop_mjx_and_c(preset, paper, fast):
  sim = paper if preset == "paper" else fast
  steps = 600  # 1 s to settle, then 5 s observed
  q0 = np.asarray(robot.standing_qpos(z=robot.NOMINAL_HEIGHT + 0.05))
  heights = np.zeros((BATCH,) + GRID.shape, np.float32)
  _, qpos, _, _, _ = sim.run(heights, np.stack([q0] * BATCH), standing_targets(steps))
  assert np.all(np.isfinite(qpos))
  for b in range(BATCH):
    _check_standing(qpos[:, b], f"mjx env {b}")
  _, _, qc = c_rollout(sim.physics, heights[0], q0, standing_targets(steps)[:, 0])
  _check_standing(qc, "mujoco C")


def trot_targets(steps, dt):
  t = np.arange(steps)[:, None] * dt
  phase = np.array([0.0, np.pi, np.pi, 0.0])  # FR, FL, RR, RL: diagonal pairs
  s = np.sin(2 * np.pi * 2.0 * t + phase)
  tgt = np.tile(robot.STANDING_POSE, (steps, 1)).reshape(steps, 4, 3)
  tgt[:, :, 1] += 0.15 * s
  tgt[:, :, 2] -= 0.25 * np.maximum(s, 0)  # fold the knee in swing
  return tgt.reshape(steps, 12)


def test_mjx_matches_mujoco_c_on_rugged_heightfield(paper):
  h = rugged(1)
  ground = float(height_at(GRID, jnp.asarray(h), 0.0, 0.0))
  # a 5 cm drop: from 5 cm above the measured standing height (0.4225 m)
  q0 = np.asarray(robot.standing_qpos(z=ground + STANDING_HEIGHT + 0.05))
  # 0.5 s: drop and settle; then 0.5 s of a trotting-like sequence.
  tgt = np.concatenate([np.tile(robot.STANDING_POSE, (50, 1)), trot_targets(50, 0.01)])
  targets = np.stack([tgt] * BATCH, axis=1)
  _, qm, _, _, _ = paper.run(np.stack([h] * BATCH), np.stack([q0] * BATCH), targets)
  _, _, qc = c_rollout(paper.physics, h, q0, tgt)
  base_err = np.linalg.norm(qm[:, 0, :3] - qc[:, :3], axis=-1)
  joint_err = np.abs(qm[:, 0, 7:] - qc[:, 7:]).max(axis=-1)
  # the robot really moved: the trot lifted legs by tenths of a radian
  assert np.abs(qc[60:, 7:] - robot.STANDING_POSE).max() > 0.1
  assert base_err[-1] < 0.01, base_err
  assert joint_err[-1] < 0.05, joint_err
  # and stayed close all along (compared at every control step)
  assert base_err.max() < 0.02 and joint_err.max() < 0.1, (base_err.max(), joint_err.max())


def _active_toe_contacts_c(model, data):
  foot_ids = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in robot.FOOT_GEOMS}
  pts = []
  for i in range(data.ncon):
    c = data.contact[i]
    if c.dist < 0 and (c.geom1 in foot_ids or c.geom2 in foot_ids):
      pts.append(c.pos.copy())
  return np.array(pts)


def test_heightfield_encoding_ramp_nonsquare(paper):
  """Toe contacts on an asymmetric ramp sit on the ramp's analytic height."""
  xs, ys = GRID.x_coords(), GRID.y_coords()
  slope_x, slope_y = 0.05, -0.03
  ramp = (slope_x * xs[None, :] + slope_y * ys[:, None]).astype(np.float32) + 0.2
  analytic = lambda p: 0.2 + slope_x * p[..., 0] + slope_y * p[..., 1]
  # A transposed or flipped grid reads other heights at the robot's feet.
  feet_xy = np.array([[0.2, -0.13], [0.2, 0.13], [-0.24, -0.13], [-0.24, 0.13]])
  flipped = np.ascontiguousarray(ramp[::-1, ::-1])
  assert np.abs(np.asarray(height_at(GRID, jnp.asarray(flipped), feet_xy[:, 0], feet_xy[:, 1]))
                - analytic(feet_xy)).max() > 0.02
  x0, y0 = 0.3, -0.2
  q0 = np.asarray(robot.standing_qpos(x=x0, y=y0, z=analytic(np.array([x0, y0])) +
                                      robot.NOMINAL_HEIGHT + 0.05))
  tgt = standing_targets(100)
  heights = np.stack([ramp, flipped])
  _, _, feet, cdist, cpos = paper.run(heights, np.stack([q0] * BATCH), tgt)
  # MJX: active contacts of env 0 lie on the ramp
  active = cdist[-1, 0] < 0
  assert active.sum() >= 4
  pts = cpos[-1, 0][active]
  np.testing.assert_allclose(pts[:, 2], analytic(pts), atol=3e-3)
  # toe centres sit one radius above the ramp surface (along its normal)
  n = np.array([-slope_x, -slope_y, 1.0]) / np.linalg.norm([-slope_x, -slope_y, 1.0])
  clearance = (feet[-1, 0, :, 2] - analytic(feet[-1, 0])) * n[2]
  np.testing.assert_allclose(clearance, 0.0265, atol=4e-3)
  # the flipped terrain (env 1) gives other toe heights: the grid is not symmetric
  assert np.abs(feet[-1, 1, :, 2] - feet[-1, 0, :, 2]).max() > 0.01
  # MuJoCo C agrees
  model, data, _ = c_rollout(paper.physics, ramp, q0, tgt[:, 0])
  pc = _active_toe_contacts_c(model, data)
  assert len(pc) >= 4
  np.testing.assert_allclose(pc[:, 2], analytic(pc), atol=3e-3)
  toe_c = np.array([data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)]
                    for n in robot.FOOT_SITES])
  # toe heights agree with MJX's, each on the ramp under its own toe (where the
  # toes land differs by a centimetre of landing slip between the engines)
  clearance_c = (toe_c[:, 2] - analytic(toe_c)) * n[2]
  np.testing.assert_allclose(clearance_c, clearance, atol=3e-3)


def test_per_environment_terrain_in_one_vmap(paper):
  flat = np.zeros(GRID.shape, np.float32)
  block = flat.copy()
  xs, ys = GRID.x_coords(), GRID.y_coords()
  # a raised block under all four feet of env 1 only
  block[np.ix_(np.abs(ys) < 0.4, np.abs(xs) < 0.5)] = 0.06
  q0 = np.asarray(robot.standing_qpos(z=0.06 + robot.NOMINAL_HEIGHT + 0.02))
  _, _, feet, cdist, cpos = paper.run(np.stack([flat, block]), np.stack([q0] * BATCH),
                                      standing_targets(100))
  np.testing.assert_allclose(feet[-1, 0, :, 2], 0.0265, atol=5e-3)
  np.testing.assert_allclose(feet[-1, 1, :, 2], 0.06 + 0.0265, atol=5e-3)
  z0 = cpos[-1, 0][cdist[-1, 0] < 0][:, 2]
  z1 = cpos[-1, 1][cdist[-1, 1] < 0][:, 2]
  assert len(z0) >= 4 and len(z1) >= 4
  assert np.all(np.abs(z0) < 4e-3) and np.all(np.abs(z1 - 0.06) < 4e-3)


def test_shin_against_stair_edge():
  """Default (shin_collision off): the knee-point test fires when a shin enters a
  step edge. With shin_collision on, the shin capsule rests on the edge."""
  xs = GRID.x_coords()
  ridge = np.zeros(GRID.shape, np.float32)
  ridge[:, (xs > 0.08) & (xs < 0.16)] = 0.12  # under the front shins, behind the toes
  q0 = np.asarray(robot.standing_qpos(z=robot.NOMINAL_HEIGHT + 0.06))
  tgt = np.tile(robot.STANDING_POSE, (40, 1))
  clear = {}
  for shin in (False, True):
    physics = robot.physics_preset("paper", shin_collision=shin)
    model, data, _ = c_rollout(physics, ridge, q0, tgt)
    clear[shin] = float(shin_clearance(robot.put_model(model), jnp.asarray(ridge),
                                       jnp.asarray(data.qpos, jnp.float32)))
  assert clear[False] < -0.01, clear  # passed into the edge: the test fires
  assert clear[True] > -0.006, clear  # the capsule holds the shin on the edge
  # clean stance on flat ground: no false alarm
  mx = robot.put_model(robot.build_model(GRID, robot.PhysicsConfig()))
  q = robot.standing_qpos(z=robot.NOMINAL_HEIGHT)
  assert float(shin_clearance(mx, GRID.flat(), q)) > 0.03
  assert float(trunk_clearance(mx, GRID.flat(), q)) > 0.2
  # a trunk lowered into the ground is detected
  assert float(trunk_clearance(mx, GRID.flat(), q.at[2].set(0.05))) < 0


@jax.jit
def shin_clearance(mx, heights, qpos):
  d = robot.reset_data(mx, mx.hfield_data, qpos)
  return robot.shin_ground_clearance(GRID, heights, d)


@jax.jit
def trunk_clearance(mx, heights, qpos):
  d = robot.reset_data(mx, mx.hfield_data, qpos)
  return robot.trunk_ground_clearance(GRID, heights, d)


def test_no_nan_on_rough_terrain_and_nan_detection(paper):
  steps = 1000  # 10 s
  heights = np.stack([rugged(2, 0.08, 3), rugged(3, 0.08, 3)])
  q0 = np.stack([np.asarray(robot.standing_qpos(z=robot.NOMINAL_HEIGHT + 0.15))] * BATCH)
  tgt = np.stack([trot_targets(steps, 0.01), trot_targets(steps, 0.013)], axis=1)
  d, qpos, _, _, _ = paper.run(heights, q0, tgt)
  assert np.all(np.isfinite(qpos))
  assert bool(jnp.all(jax.vmap(robot.is_finite)(d)))
  bad = jax.tree_util.tree_map(lambda x: x[0], d)
  bad = bad.replace(qvel=bad.qvel.at[3].set(jnp.nan))
  assert not bool(robot.is_finite(bad))
  assert not bool(robot.is_finite(bad.replace(qvel=jnp.full_like(bad.qvel, 5e3))))


@pytest.mark.parametrize("kwargs, field", [
    (dict(physics_dt=-0.001), "physics_dt"),
    (dict(action_repeat=0), "action_repeat"),
    (dict(kp=-1.0), "kp"),
    (dict(solver="pgs"), "solver"),
    (dict(iterations=0), "iterations"),
])
def test_bad_physics_config(kwargs, field):
  with pytest.raises(ValueError, match=field):
    robot.PhysicsConfig(**kwargs)


def test_bad_preset_and_grid():
  with pytest.raises(ValueError, match="preset.*'bogus'"):
    robot.physics_preset("bogus")
  with pytest.raises(ValueError, match="nrow"):
    GridConfig.from_shape(nrow=1, ncol=10, cell=0.1)
  with pytest.raises(ValueError, match="cell"):
    GridConfig(cell=-0.1)
  with pytest.raises(ValueError, match=r"^cell=-0.04 is invalid"):
    GridConfig.from_shape(nrow=10, ncol=10, cell=-0.04)
  assert GridConfig(cell=np.float64(0.04), size_x=np.int64(12)) == GridConfig()
  with pytest.raises(ValueError, match="size_x"):
    GridConfig(size_x=1.03, cell=0.1)
  with pytest.raises(ValueError, match="variant"):
    robot.build_spec(GRID, variant="demo")
