"""The navigation environment: observation, reward, termination, fresh-task
auto-reset, curriculum, sequential schedule, NaN guard (issue 6).

CPU budget: every test shares ONE compiled wrapped reset and ONE compiled
wrapped step of the ``tiny`` preset with 4 environments (module fixtures);
one test compiles the per-env LiDAR cast beside them.
Scenarios are set up by editing the state on the host (teleporting the
trunk, moving the target, shortening the time limit), which costs no
compilation. The unwrapped single-environment API is checked with
``jax.eval_shape`` (traced, not compiled).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import envs as brax_envs

from mjx_loco import env as E
from mjx_loco import heightfield, pmtg, robot, terrain

N = 4


@pytest.fixture(scope="module")
def nav():
  return E.NavEnv(E.env_preset("tiny"))


@pytest.fixture(scope="module")
def wrapped(nav):
  return E.wrap_for_training(nav)


@pytest.fixture(scope="module")
def step_fn(wrapped):
  return jax.jit(wrapped.step)


@pytest.fixture(scope="module")
def started(wrapped):
  return jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), N))


@pytest.fixture(scope="module")
def stand(nav):
  return jnp.tile(jnp.asarray(nav.stand_action()), (N, 1))


# ----------------------------------------------------------------------------
# Host-side state edits


def set_info(state, **entries):
  info = dict(state.info)
  info.update(entries)
  return state.replace(info=info)


def set_task(state, **fields):
  return set_info(state, task=state.info["task"]._replace(**fields))


def set_qpos(state, i, values, start=0):
  d = state.pipeline_state
  qpos = d.qpos.at[i, start:start + len(values)].set(jnp.asarray(values, jnp.float32))
  return state.replace(pipeline_state=d.replace(qpos=qpos))


def ground(nav, state, i, x, y):
  h = heightfield.decode(nav.config.grid, state.info["hfield"][i])
  return float(heightfield.height_at(nav.config.grid, h, jnp.float32(x), jnp.float32(y)))


def per_env_leaves(state):
  """Every per-environment leaf (leading axis N), with its path."""
  out = {}
  for path, leaf in jax.tree_util.tree_leaves_with_path(state):
    name = jax.tree_util.keystr(path)
    if "'pool'" in name or not hasattr(leaf, "shape") or leaf.ndim == 0 or leaf.shape[0] != N:
      continue
    out[name] = np.asarray(leaf)
  return out


def assert_envs_identical(a, b, envs):
  la, lb = per_env_leaves(a), per_env_leaves(b)
  assert la.keys() == lb.keys()
  for name in la:
    if name.endswith("['new_task']"):
      continue
    np.testing.assert_array_equal(la[name][envs], lb[name][envs], err_msg=name)


# ----------------------------------------------------------------------------
# Configuration and the Brax API


def _valid_pool(cfg, size) -> bool:
  try:
    dataclasses.replace(cfg, pool_size=size)
    return True
  except ValueError as e:
    assert f"pool_size={size}" in str(e)
    return False


@pytest.mark.parametrize("levels, refresh, families, schedule", [
    (1, 2, ("flat",), "mixed"), (1, 1, ("flat",), "mixed"), (1, 3, ("flat", "holes"), "mixed"),
    (10, 2, ("flat",), "mixed"), (3, 1, terrain.FAMILIES, "mixed"),
    (10, 2, terrain.FAMILIES, "mixed"), (4, 3, terrain.FAMILIES, "sequential"),
])
def test_the_fitted_pool_is_the_smallest_valid_one_of_at_least_the_size(levels, refresh,
                                                                         families, schedule):
  # with_pool_at_least inverts EnvConfig's own pool check, checked against it
  # over every size: the fitted pool is accepted, every size between the
  # asked one and it is refused, and an accepted size is kept.
  base = E.env_preset("tiny")
  cfg = dataclasses.replace(
      base, pool_refresh=refresh, pool_size=None,
      curriculum=E.CurriculumConfig(enabled=levels > 1, levels=max(levels, 2)),
      terrain=dataclasses.replace(base.terrain, weights={f: 1.0 for f in families},
                                  schedule=schedule))
  for size in range(1, 3 * levels * refresh * len(families) + 2):
    fitted = cfg.with_pool_at_least(size).pool_size
    assert fitted >= size and _valid_pool(cfg, fitted), (size, fitted)
    assert not any(_valid_pool(cfg, s) for s in range(size, fitted)), (size, fitted)
  assert cfg.with_pool_at_least(None) == cfg
  with pytest.raises(ValueError, match="size=0"):
    cfg.with_pool_at_least(0)


def test_config_errors_name_the_field():
  with pytest.raises(ValueError, match="pool_size=7"):
    E.EnvConfig(pool_size=7)
  with pytest.raises(ValueError, match="action_offset='walk'"):
    E.EnvConfig(action_offset="walk")
  with pytest.raises(ValueError, match=r"fall_max_tilt_deg=-1.*\(0, 180\]"):
    E.EnvConfig(fall_max_tilt_deg=-1)
  with pytest.raises(ValueError, match="curriculum.demote_tcr=0.9"):
    E.CurriculumConfig(enabled=True, promote_tcr=0.5, demote_tcr=0.9)
  with pytest.raises(ValueError, match="reward.fall=nan"):
    E.RewardConfig(fall=float("nan"))
  with pytest.raises(ValueError, match="action_repeat=2"):
    E.wrap_for_training(E.NavEnv(E.env_preset("tiny")), 100, action_repeat=2)
  with pytest.raises(ValueError, match="preset='huge'"):
    E.env_preset("huge")
  # The default pool fits any curriculum: levels x refresh x enough chunks.
  assert E.EnvConfig().pool_slots == 512
  assert E.EnvConfig(curriculum=E.CurriculumConfig(enabled=True)).pool_slots == 3840


def test_registered_with_brax():
  env = brax_envs.get_environment("mjx_loco_nav", config=E.env_preset("tiny"))
  assert isinstance(env, E.NavEnv)
  assert env.action_size == pmtg.action_size(env.config.pmtg) == 16


def test_brax_episode_wrappers_are_refused(nav):
  """Brax's own training wrappers (what ppo.train uses without wrap_env_fn)
  would double-count the env's steps and carry its episode state over a
  reset: refused when the step is traced; Brax's VmapWrapper alone works."""
  from brax.envs.wrappers import training as brax_wrappers
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  action = jnp.zeros((2, nav.action_size))
  for wrapped in (brax_wrappers.wrap(nav, episode_length=20),
                  brax_wrappers.EpisodeWrapper(brax_wrappers.VmapWrapper(nav), 20, 1)):
    state = jax.eval_shape(wrapped.reset, keys)
    with pytest.raises(ValueError, match="env=NavEnv wrapped by Brax's EpisodeWrapper"):
      jax.eval_shape(wrapped.step, state, action)
  plain = brax_wrappers.VmapWrapper(nav)
  out = jax.eval_shape(plain.step, jax.eval_shape(plain.reset, keys), action)
  assert out.reward.shape == (2,)


def test_default_time_limit_is_d0_at_half_speed_twice_over():
  cfg = E.EnvConfig()
  assert cfg.max_time_limit_steps == math.ceil(2 * 8.0 / 0.5 / 0.01)   # 32 s at 100 Hz
  assert int(cfg.time_limit_steps(jnp.float32(4.0))) == 1600


def test_single_env_api_shapes(nav):
  # Traced, not compiled: the Brax single-env API under Brax's vmap.
  batched = jax.eval_shape(jax.vmap(nav.reset), jax.random.split(jax.random.PRNGKey(0), 3))
  assert {k: v.shape[1:] for k, v in batched.obs.items()} == nav.observation_size
  out = jax.eval_shape(jax.vmap(nav.step), batched, jnp.zeros((3, nav.action_size)))
  assert {k: v.shape[1:] for k, v in out.obs.items()} == nav.observation_size
  assert out.reward.shape == (3,) and out.info["truncation"].shape == (3,)


# ----------------------------------------------------------------------------
# Observation


def test_observation_keys_shapes_and_content(nav, started, step_fn, stand):
  sizes = nav.observation_size
  assert set(sizes) == {"lidar", "proprio", "target", "privileged"}
  assert set(started.obs) == set(sizes)
  for k, shape in sizes.items():
    assert started.obs[k].shape == (N,) + tuple(shape), k
  action = stand + 0.3 * jax.random.uniform(jax.random.PRNGKey(1), stand.shape, minval=-1)
  s = step_fn(started, action)
  lay = nav.proprio_layout
  p = np.asarray(s.obs["proprio"])
  np.testing.assert_allclose(p[:, lay["prev_action"]], np.asarray(action), rtol=1e-6)
  np.testing.assert_allclose(p[:, lay["tg_state"]],
                             np.asarray(pmtg.tg_observation(s.info["tg_state"])), rtol=1e-6)
  np.testing.assert_allclose(p[:, lay["joint_angles"]], np.asarray(s.pipeline_state.qpos[:, 7:19]),
                             rtol=1e-6)
  g_d = np.linalg.norm(np.asarray(s.info["task"].target - s.pipeline_state.qpos[:, :3]), axis=1)
  np.testing.assert_allclose(np.asarray(s.obs["target"][:, 0]), g_d, rtol=1e-5)
  np.testing.assert_allclose(np.linalg.norm(np.asarray(s.obs["target"][:, 1:]), axis=1), 1.0,
                             rtol=1e-5)
  lid = np.asarray(s.obs["lidar"])
  assert lid.min() >= 0.0 and lid.max() <= 1.0 and (lid < 1.0).any()


def test_first_ranges_are_each_slots_own_cast(nav, started):
  """``prepare`` casts a batch's first LiDAR ranges in one flat cast (not
  per env under vmap): every pool slot's stored ranges are still the
  per-env cast from its own start pose on its own terrain."""
  from mjx_loco import lidar
  prep = started.info["pool"].prepared
  cfg = nav.config
  per_env = jax.jit(jax.vmap(lambda d, h, p: lidar.ranges(cfg.lidar, cfg.grid, nav.mx, d, h, p)))
  want = np.asarray(per_env(prep.data, prep.hfield, prep.pyramid))
  got = np.asarray(prep.ranges)
  assert got.shape == want.shape and got.shape[0] >= 2
  np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
  hit = np.isfinite(want)
  assert hit.any(axis=1).all()
  np.testing.assert_allclose(got[hit], want[hit], atol=1e-5)
  # the slots see different scenes: a mix-up of slots would fail above
  seen = np.where(hit, want, 0.0)
  assert np.abs(seen - np.roll(seen, 1, axis=0)).max() > 1e-3


def test_no_task_or_family_id_in_the_observation(started, step_fn, stand):
  # The same robot on relabelled tasks observes exactly the same thing.
  task = started.info["task"]
  relabelled = set_task(started, family=(task.family + 1) % 3, difficulty=1.0 - task.difficulty,
                        params=task.params + 1.0, key=task.key + 7)
  a, b = step_fn(started, stand), step_fn(relabelled, stand)
  assert not np.asarray(a.done).any()
  for k in a.obs:
    np.testing.assert_array_equal(np.asarray(a.obs[k]), np.asarray(b.obs[k]), err_msg=k)
  np.testing.assert_array_equal(np.asarray(a.reward), np.asarray(b.reward))


# ----------------------------------------------------------------------------
# Reward


def test_reward_sign(nav, started, step_fn, stand):
  dt = nav.config.control_dt
  s = started
  g0 = np.asarray(s.info["prev_goal_dist"])
  rewards = []
  for _ in range(100):   # 1 s standing still
    s = step_fn(s, stand)
    rewards.append(np.asarray(s.reward))
  assert not np.asarray(s.done).any()
  rewards = np.array(rewards)
  # The progress reward telescopes: its sum * dt is the net approach.
  np.testing.assert_allclose(rewards.sum(0) * dt, g0 - np.asarray(s.info["prev_goal_dist"]),
                             atol=1e-4)
  # Standing still: the robot rocks a little on its feet, but does not travel.
  assert np.abs(rewards.sum(0) * dt).max() < 0.03, rewards.sum(0) * dt
  assert np.abs(rewards).max() < 0.3

  base = s.pipeline_state.qpos[:, :3]
  to_target = s.info["task"].target[:, :2] - base[:, :2]
  unit = to_target / jnp.linalg.norm(to_target, axis=1, keepdims=True)
  for sign in (1.0, -1.0):
    d = s.pipeline_state
    moving = s.replace(pipeline_state=d.replace(qvel=d.qvel.at[:, 0:2].set(sign * 0.5 * unit)))
    out = step_fn(moving, stand)
    r = np.asarray(out.reward)
    assert (sign * r > 0.2).all(), (sign, r)
    g_d = np.linalg.norm(np.asarray(out.info["task"].target - out.pipeline_state.qpos[:, :3]),
                         axis=1)
    expected = (np.asarray(s.info["prev_goal_dist"]) - g_d) / dt
    np.testing.assert_allclose(r, expected, rtol=1e-4, atol=1e-3)


# ----------------------------------------------------------------------------
# Termination


def test_fall_success_timeout_border(nav, started, step_fn, stand):
  s = started
  q = np.asarray(s.pipeline_state.qpos)
  # env 0: trunk pushed down to 12 cm above the ground: a fall.
  s = set_qpos(s, 0, [ground(nav, s, 0, q[0, 0], q[0, 1]) + 0.12], start=2)
  # env 1: the target moved onto the robot: success.
  target = s.info["task"].target.at[1].set(jnp.asarray(q[1, :3]))
  s = set_task(s, target=target)
  # env 2: one step left: truncated by the time limit.
  s = set_info(s, time_limit=s.info["time_limit"].at[2].set(1))
  # env 3: teleported into the border band, standing.
  hx, _ = nav.config.terrain.usable_half_extent
  x, y = hx + 0.2, 0.0
  s = set_qpos(s, 3, [x, y, ground(nav, s, 3, x, y) + robot.NOMINAL_HEIGHT + 0.02])

  out = step_fn(s, stand)
  m = {k: np.asarray(v) for k, v in out.metrics.items()}
  np.testing.assert_array_equal(np.asarray(out.done), [1, 1, 1, 1])
  np.testing.assert_array_equal(m["fall"], [1, 0, 0, 0])
  # which fall tests fired: 12 cm is below fall_min_height, the trunk is level
  assert m["fall_height"][0] == 1 and m["fall_tilt"][0] == 0
  causes = np.stack([m[f"fall_{c}"] for c in E.FALL_CAUSES])
  np.testing.assert_array_equal(causes.max(axis=0), m["fall"])   # fall = any test
  assert not causes[:, 1:].any()                                  # no fall, no cause
  np.testing.assert_array_equal(m["success"], [0, 1, 0, 0])
  np.testing.assert_array_equal(m["timeout"], [0, 0, 1, 0])
  np.testing.assert_array_equal(m["out_of_bounds"], [0, 0, 0, 1])
  np.testing.assert_array_equal(np.asarray(out.info["truncation"]), [0, 0, 1, 0])
  assert m["tcr"][1] == 1.0
  # Brax's contract: per-episode sums at the done step.
  em = {k: np.asarray(v) for k, v in out.info["episode_metrics"].items()}
  np.testing.assert_array_equal(np.asarray(out.info["episode_done"]), [1, 1, 1, 1])
  np.testing.assert_array_equal(em["length"], [1, 1, 1, 1])
  for k in ("fall", "success", "timeout", "out_of_bounds", "tcr", "fall_height"):
    np.testing.assert_array_equal(em[k], m[k], err_msg=k)
  # Everyone restarted: steps restart on the next step, new episode running.
  again = step_fn(out, stand)
  np.testing.assert_array_equal(np.asarray(again.info["steps"]), [1, 1, 1, 1])
  assert not np.asarray(again.done).any()


def _stairs_env(nav, started, step_fn, stand):
  """A state where env 0 is on a stairs_down task (forced resets until it is)."""
  s = started
  for _ in range(40):
    if int(s.info["task"].family[0]) == terrain.FAMILY_ID["stairs_down"]:
      return s
    s = step_fn(_force_done(s, [0]), stand)
    s = step_fn(s, stand)   # one step into the new episode (steps restart)
  pytest.fail("no stairs_down task drawn in 40 resets")


def _bottom_landing_spot(nav, s, i, task):
  """A spot on the stairs' bottom landing, flat under the whole robot, inside
  the usable area and outside the success radius (None if there is none)."""
  tc = nav.config.terrain
  start, target = task.start, task.target
  u = (target[:2] - start[:2]) / np.linalg.norm(target[:2] - start[:2])
  n = np.array([-u[1], u[0]])
  bottom = ground(nav, s, i, *target[:2])
  hx, hy = tc.usable_half_extent
  for along in (0.0, -0.2, 0.2, -0.4):
    for across in (0.9, -0.9, 1.1, -1.1):
      xy = target[:2] + along * u + across * n
      if abs(xy[0]) > hx - 0.4 or abs(xy[1]) > hy - 0.4:
        continue
      footprint = [xy + a * u + b * n for a in (-0.4, 0.0, 0.4) for b in (-0.25, 0.0, 0.25)]
      if all(abs(ground(nav, s, i, *p) - bottom) < 1e-3 for p in footprint):
        return xy, math.atan2(u[1], u[0])
  return None


def test_walking_down_stairs_is_no_fall(nav, started, step_fn, stand):
  s = _stairs_env(nav, started, step_fn, stand)
  task = jax.tree_util.tree_map(lambda x: np.asarray(x[0]), s.info["task"])
  spot = _bottom_landing_spot(nav, s, 0, task)
  assert spot is not None, "no flat spot on the bottom landing of the drawn stairs"
  xy, yaw = spot
  z = ground(nav, s, 0, *xy) + robot.NOMINAL_HEIGHT + 0.01
  # Measured from the start, the trunk is lower than any absolute-height
  # rule would allow: only the terrain-relative height keeps it standing.
  assert task.start[2] - z > robot.NOMINAL_HEIGHT - nav.config.fall_min_height
  s = set_qpos(s, 0, [xy[0], xy[1], z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
  d = s.pipeline_state
  s = s.replace(pipeline_state=d.replace(qvel=d.qvel.at[0].set(0.0)))
  for _ in range(10):
    s = step_fn(s, stand)
    assert float(s.done[0]) == 0.0
  assert float(s.pipeline_state.qpos[0, 2]) < task.start[2] - 0.28


# ----------------------------------------------------------------------------
# Fresh task per episode


def _force_done(state, envs):
  """A zero time limit: done on the next step, whatever the step count."""
  limit = state.info["time_limit"]
  for i in envs:
    limit = limit.at[i].set(0)
  return set_info(state, time_limit=limit)


@pytest.mark.parametrize("finished,rounds", [((0,), 1), ((0, 2), 2), ((0, 1, 2, 3), 4)])
def test_fresh_task_and_untouched_others(started, step_fn, stand, finished, rounds):
  others = [i for i in range(N) if i not in finished]
  a = _force_done(started, finished)
  b = started
  a1, b1 = step_fn(a, stand), step_fn(b, stand)
  assert int(a1.info["reset_rounds"]) == rounds    # scatter rounds of capacity 1
  assert int(b1.info["reset_rounds"]) == 0
  np.testing.assert_array_equal(np.asarray(a1.done)[list(finished)], 1.0)
  before, after = started.info, a1.info
  for i in finished:
    assert not np.array_equal(np.asarray(before["task"].key[i]), np.asarray(after["task"].key[i]))
    # A new terrain, unless both are flat (H = 0 is the same terrain).
    both_flat = (int(before["task"].family[i]) == int(after["task"].family[i])
                 == terrain.FAMILY_ID["flat"])
    assert both_flat or not np.array_equal(np.asarray(before["hfield"][i]),
                                           np.asarray(after["hfield"][i]))
    assert not np.allclose(np.asarray(before["task"].start[i]), np.asarray(after["task"].start[i]))
    assert not np.allclose(np.asarray(before["task"].target[i]),
                           np.asarray(after["task"].target[i]))
    # The robot stands at the new start.
    np.testing.assert_allclose(np.asarray(a1.pipeline_state.qpos[i, :2]),
                               np.asarray(after["task"].start[i, :2]), atol=1e-6)
  np.testing.assert_array_equal(np.asarray(a1.info["new_task"]),
                                [1.0 if i in finished else 0.0 for i in range(N)])
  # Unfinished environments are bit-identical to a run without any reset.
  assert_envs_identical(a1, b1, others)
  a2, b2 = step_fn(a1, stand), step_fn(b1, stand)
  assert_envs_identical(a2, b2, others)


def test_family_frequencies_over_1000_resets(nav, wrapped, started, step_fn, stand):
  counts = np.zeros(len(terrain.FAMILIES))
  s = started
  repeats = 0
  for _ in range(1000 // N):
    s = set_info(s, time_limit=jnp.zeros_like(s.info["time_limit"]))
    prev = np.asarray(s.info["task"].slot)
    s = step_fn(s, stand)
    assert np.asarray(s.done).all()
    counts += np.bincount(np.asarray(s.info["task"].family), minlength=len(counts))
    repeats += int((np.asarray(s.info["task"].slot) == prev).sum())
  assert counts.sum() == 1000
  w = nav.config.terrain.weight_vector
  freq = counts / counts.sum()
  np.testing.assert_allclose(freq, w / w.sum(), atol=0.05)
  assert repeats == 0   # never the slot just used


# ----------------------------------------------------------------------------
# Curriculum and sequential schedule


def test_curriculum_update_rule():
  cc = E.CurriculumConfig(enabled=True, levels=5, promote_tcr=0.8, demote_tcr=0.4)
  level = jnp.array([0, 2, 2, 4, 2, 0])
  tcr = jnp.array([1.0, 0.9, 0.1, 1.0, 0.6, 0.0])
  done = jnp.array([True, True, True, True, True, False])
  np.testing.assert_array_equal(np.asarray(E.curriculum_update(cc, level, tcr, done)),
                                [1, 3, 1, 4, 2, 0])
  off = E.CurriculumConfig()
  np.testing.assert_array_equal(np.asarray(E.curriculum_update(off, level, tcr, done)), level)


def test_curriculum_moves_difficulty(nav, wrapped, started, step_fn, stand):
  diffs = wrapped.level_difficulty
  s = started
  assert (np.asarray(s.info["task"].level) == 0).all()     # initial_max_level = 0
  q = np.asarray(s.pipeline_state.qpos)
  # env 1 succeeds (up a level); env 2 starts at level 2 and falls (down).
  s = set_task(s, target=s.info["task"].target.at[1].set(jnp.asarray(q[1, :3])),
               level=s.info["task"].level.at[2].set(2))
  s = set_qpos(s, 2, [ground(nav, s, 2, q[2, 0], q[2, 1]) + 0.12], start=2)
  out = step_fn(s, stand)
  assert float(out.metrics["success"][1]) == 1.0 and float(out.metrics["fall"][2]) == 1.0
  level = np.asarray(out.info["task"].level)
  np.testing.assert_array_equal(level, [0, 1, 1, 0])
  np.testing.assert_allclose(np.asarray(out.info["task"].difficulty)[[1, 2]],
                             [diffs[1], diffs[1]])
  assert diffs[1] > diffs[0]
  # The drawn slots are of the new level.
  assert (np.asarray(out.info["task"].slot)[[1, 2]] // wrapped.slots_per_level == 1).all()


def test_sequential_schedule_switches_family(nav, wrapped, started, step_fn, stand):
  tc = nav.config.terrain
  seq_cfg = E.NavEnv(dataclasses.replace(
      E.env_preset("tiny"), terrain=dataclasses.replace(
          tc, schedule="sequential", sequential_steps_per_family=12)))
  assert E.wrap_for_training(seq_cfg).initial_schedule(N) == (True, 3)
  # two devices, each with a batch of N: 12 env steps are 1.5 batch steps
  assert E.wrap_for_training(seq_cfg, replicas=2).initial_schedule(N) == (True, 2)
  assert E.wrap_for_training(seq_cfg, replicas=3).initial_schedule(N) == (True, 1)
  with pytest.raises(ValueError, match="replicas=0"):
    E.wrap_for_training(seq_cfg, replicas=0)
  # The schedule lives in the state: switch this run to sequential, 3 batch
  # steps (12 env steps) per family, from batch step 0.
  pool = started.info["pool"]._replace(sequential=jnp.bool_(True), period=jnp.int32(3))
  s = set_info(started, pool=pool)
  period_cfg = dataclasses.replace(tc, sequential_steps_per_family=3)
  for t in range(1, 7):
    s = step_fn(_force_done(s, range(N)), stand)
    assert int(s.info["batch_step"]) == t
    expected = int(terrain.sequential_family(period_cfg, t))
    assert expected == tc.active_families[(t // 3) % 3]
    fam = np.asarray(s.info["task"].family)
    np.testing.assert_array_equal(fam, expected, err_msg=f"batch step {t}")
    pool_fam = np.asarray(s.info["pool"].prepared.task.family)
    assert (pool_fam == expected).all(), (t, pool_fam)


def test_pool_upkeep_traces_each_generator_once(wrapped, started, monkeypatch):
  """The step's pool upkeep (a chunk, or the whole pool on a sequential
  switch) holds one copy of each family's generator: a second copy doubled
  the training step's compile time."""
  traced = []
  generate = terrain.sample_task_of_family
  monkeypatch.setattr(terrain, "sample_task_of_family",
                      lambda key, family, *a, **kw: (traced.append(family),
                                                     generate(key, family, *a, **kw))[1])
  jax.eval_shape(wrapped.refresh_pool, started.info["pool"], jnp.int32(1))
  assert sorted(traced) == sorted(wrapped.active), traced


# ----------------------------------------------------------------------------
# NaN guard


def test_nonfinite_env_is_reset_and_counted(started, step_fn, stand):
  d = started.pipeline_state
  bad = started.replace(pipeline_state=d.replace(qvel=d.qvel.at[3, 8].set(jnp.nan)))
  out = step_fn(bad, stand)
  ref = step_fn(started, stand)
  assert float(out.done[3]) == 1.0
  assert float(out.metrics["nonfinite"][3]) == 1.0
  assert float(out.info["episode_metrics"]["nonfinite"][3]) == 1.0
  assert int(out.info["nonfinite_count"]) == 1
  assert bool(jax.vmap(robot.is_finite)(out.pipeline_state).all())
  for k, v in out.obs.items():
    assert np.isfinite(np.asarray(v)).all(), k
  assert np.isfinite(np.asarray(out.reward)).all()
  assert_envs_identical(out, ref, [0, 1, 2])
  again = step_fn(out, stand)
  assert not np.asarray(again.done).any()
  assert int(again.info["nonfinite_count"]) == 1


def test_reward_terms_weigh_each_term_and_zero_a_nonfinite_step():
  """``env.reward_terms``, the pure function behind every step's reward: each
  term as its docstring says, for a batch of two steps, and nothing from a
  non-finite one."""
  w = E.RewardConfig(progress=1.0, success=100.0, fall=300.0, alive=0.5, action_rate=2.0,
                     orientation=3.0, torque=4.0)
  dt = 0.01
  roll = 0.2  # about the trunk's x axis, no pitch
  quat = jnp.array([[1.0, 0.0, 0.0, 0.0], [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]])
  d_targets = jnp.stack([jnp.zeros(12), jnp.full(12, 0.01)])
  ctrl = jnp.stack([jnp.zeros(12), jnp.asarray(robot.TORQUE_LIMIT) * 0.5])
  terms = E.reward_terms(w, dt, jnp.array([2.0, 2.0]), jnp.array([1.995, 2.0]),
                         jnp.array([True, False]), jnp.array([False, True]), quat, d_targets,
                         ctrl, jnp.array([True, True]))
  assert set(terms) == set(E.REWARD_TERMS)
  # one weight per term, of the same name (train --reward-weight accepts REWARD_TERMS)
  assert tuple(f.name for f in dataclasses.fields(E.RewardConfig)) == E.REWARD_TERMS
  got = {k: np.asarray(v) for k, v in terms.items()}
  np.testing.assert_allclose(got["progress"], [0.5, 0.0], atol=1e-4)   # 5 mm in 10 ms
  np.testing.assert_allclose(got["success"], [100.0, 0.0])
  np.testing.assert_allclose(got["fall"], [0.0, -300.0])
  np.testing.assert_allclose(got["alive"], [0.5, 0.5])
  np.testing.assert_allclose(got["action_rate"], [0.0, -2.0 * 1.0], rtol=1e-5)  # (0.01/0.01)^2
  np.testing.assert_allclose(got["orientation"], [0.0, -3.0 * roll ** 2], rtol=1e-5, atol=1e-7)
  np.testing.assert_allclose(got["torque"], [0.0, -4.0 * 0.25], rtol=1e-5)
  bad = E.reward_terms(w, dt, jnp.array([2.0]), jnp.array([jnp.nan]), jnp.array([False]),
                       jnp.array([False]), quat[:1], d_targets[:1], ctrl[:1], jnp.array([False]))
  assert all(float(v[0]) == 0.0 for v in bad.values())
