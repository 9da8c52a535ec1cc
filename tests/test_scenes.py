"""Held-out scenes (issue 8): every scene builds, is feasible, has its
character, steps in the evaluation environment; people move, are seen by the
LiDAR and block the robot; the training model has none; bad input is refused.

CPU budget (cold cache, 2-core CPU): a coarse 8 x 8 m grid (cell 0.08 m);
each scene's generator compiles once and the feasibility stages once for all
scenes (``scenes.scene_tasks_jit``, batch 1, shared with the preview); the
environment compiles one reset and one step for a batch of 11 (the 8 scenes
plus 3 people set-ups on a flat floor). Everything else is host-side numpy
or ``jax.eval_shape``.
"""

import dataclasses
import math
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_loco import env as E
from mjx_loco import heightfield, lidar, robot, scenes
from mjx_loco import terrain as T

B = T.Bounds
GRID = heightfield.GridConfig(size_x=8.0, size_y=8.0, cell=0.08)
# Training-family bounds valid on the coarse grid (pillars >= 2 cells); only
# 'flat' has a weight: the environment here runs given tasks.
COARSE_FAMILIES = T.FamilyBounds(
    holes=T.HolesBounds(size=B(0.16, 0.6)), obstacles=T.ObstaclesBounds(size=B(0.16, 0.6)),
    forest=T.ForestBounds(trunk=B(0.16, 0.24)),
    stepping_stones=T.SteppingStonesBounds(gap=B(0.16, 0.25)),
    gaps=T.GapsBounds(width=B(0.16, 0.35)))
TERRAIN = T.TerrainConfig(grid=GRID, d0=B(2.5, 5.0), path_stride=1, families=COARSE_FAMILIES,
                          weights={"flat": 1.0})
# Scene sizes that fit the smaller grid and its coarser cell.
CFG = scenes.SceneConfig(terrain=TERRAIN, office=scenes.OfficeConfig(room_width=B(2.2, 3.2)),
                         forest=scenes.ForestConfig(trunk_radius=B(0.12, 0.24), passage=0.7,
                                                    candidates=300),
                         cliff=scenes.CliffConfig(width=B(0.9, 1.1)))
SEED = 0
N_VARIANTS = 3          # people set-ups appended to the 8 scenes in the env batch
STEPS = 40


def scene_key(seed, name):
  # The preview's keys: the tests and the preview share compiled functions.
  return jax.random.fold_in(jax.random.PRNGKey(seed), scenes.SCENE_ID[name])


def build(name, seed=SEED):
  task = scenes.scene_tasks_jit(scene_key(seed, name), name, CFG, 1)
  return jax.device_get(jax.tree_util.tree_map(lambda x: x[0], task))


@pytest.fixture(scope="module")
def built():
  return {name: build(name) for name in scenes.SCENES}


def xy(grid=GRID):
  return np.meshgrid(grid.x_coords(), grid.y_coords())


def near(point, radius, grid=GRID):
  x, y = xy(grid)
  return np.hypot(x - point[0], y - point[1]) <= radius


# ----------------------------------------------------------------------------
# Building, feasibility, character


def test_scene_names_and_ids():
  assert scenes.SCENES == ("maze", "mountain", "office_1", "office_2", "dynamic_env", "forest",
                           "cliff", "continuous")
  # Scene family ids never collide with a training family index.
  assert scenes.SCENE_FAMILY_OFFSET >= len(T.FAMILIES)
  assert all(len(scenes.PARAM_NAMES[n]) == T.NUM_PARAMS for n in scenes.SCENES)
  scenes.SceneConfig()      # the defaults are valid on the default grid


def test_every_scene_builds_and_passes_the_path_check(built):
  tc = CFG.terrain
  hx, hy = tc.usable_half_extent
  for name, task in built.items():
    h = np.asarray(task.heights)
    assert h.shape == GRID.shape and h.dtype == np.float32, name
    assert np.isfinite(h).all() and h.min() >= GRID.z_min and h.max() <= GRID.z_max, name
    assert int(task.family) == scenes.SCENE_FAMILY_OFFSET + scenes.SCENE_ID[name]
    assert bool(task.feasible), name
    # The terrain module's check, independently, on the final heights.
    assert bool(T.path_check(tc, jnp.asarray(h), task.start[:2], task.target[:2])), name
    assert int(task.params[-1]) in (0, 1, 2) and bool(task.repaired) == (task.params[-1] > 0)
    for p in (task.start, task.target):
      assert abs(p[0]) <= hx and abs(p[1]) <= hy, name
      ground = float(heightfield.height_at(GRID, jnp.asarray(h), p[0], p[1]))
      np.testing.assert_allclose(p[2], ground + tc.target_height, atol=1e-5, err_msg=name)
      if task.params[-1] < 2:   # a carved corridor ramps through the patch
        patch = h[near(p[:2], tc.spawn_radius)]
        assert patch.max() - patch.min() <= tc.spawn_flatness + 1e-5, name
    np.testing.assert_allclose(task.d0, np.linalg.norm(task.target[:2] - task.start[:2]),
                               rtol=1e-5)
    bearing = math.atan2(*(task.target[1::-1] - task.start[1::-1])) - float(task.yaw)
    assert abs(math.remainder(bearing - float(task.bearing), 2 * math.pi)) < 1e-4, name


def test_every_scene_has_its_character(built):
  o = CFG.office
  # maze: 1 m walls on a flat floor, corridors between them
  h = built["maze"].heights
  np.testing.assert_allclose(np.unique(h), [0.0, CFG.maze.wall_height])
  assert 0.1 < (h > 0).mean() < 0.5
  # mountain: the summit (target) high above the foot (start), a rugged hill
  m = built["mountain"]
  height = scenes.param(m, "height")      # lowered for short climbs (max_grade)
  assert height > 0.5 * CFG.mountain.height
  assert m.target[2] - m.start[2] > 0.5 * height
  assert m.heights.max() > 0.9 * height
  # offices: walls, and furniture at desk / chair height
  for name in ("office_1", "office_2", "dynamic_env"):
    values = np.unique(built[name].heights)
    for level in (0.0, o.wall_height, o.desk_height):
      assert np.isclose(values, level).any(), (name, level)
    assert scenes.param(built[name], "furniture") >= 3, name
  assert scenes.param(built["office_2"], "doors") >= scenes.param(built["office_2"], "rooms") - 1
  # forest: tall trunks standing out of rugged ground
  f = built["forest"]
  assert scenes.param(f, "trees") >= 10
  assert f.heights.max() > 1.0 and np.percentile(f.heights, 50) < 0.3
  # cliff: a narrow path, most of the grid is the drop
  c = built["cliff"]
  assert (c.heights < -0.5 * CFG.cliff.depth).mean() > 0.5
  assert (c.heights > -0.2).mean() < 0.3
  # continuous: smooth (no riser steeper than ~60 deg), real relief
  h = built["continuous"].heights
  step = max(np.abs(np.diff(h, axis=0)).max(), np.abs(np.diff(h, axis=1)).max())
  assert step < math.tan(math.radians(60)) * GRID.cell
  assert h.max() - h.min() > 0.3 * CFG.continuous.amplitude
  # only dynamic_env has people, away from start and target
  for name, task in built.items():
    active = np.asarray(task.obstacles.active)
    assert active.shape == (CFG.people.slots,)
    if name != "dynamic_env":
      assert not active.any(), name
  d = built["dynamic_env"]
  active = np.asarray(d.obstacles.active)
  assert 1 <= active.sum() <= CFG.people.count
  for p in (d.start[:2], d.target[:2]):
    dist = np.asarray(scenes._closed_path_distance(jnp.asarray(p), d.obstacles.waypoints))
    assert (dist[active] >= CFG.people.clearance).all()


def test_same_key_same_scene_other_key_other_scene(built):
  for name in scenes.SCENES:
    again = build(name)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(built[name])):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    other = build(name, seed=1)
    assert np.abs(other.heights - built[name].heights).max() > 0.1, name
    assert np.abs(other.start - built[name].start).max() > 1e-3, name


def test_scenes_differ_from_each_other(built):
  names = list(built)
  for i, a in enumerate(names):
    for b in names[i + 1:]:
      diff = np.abs(built[a].heights - built[b].heights)
      assert (diff > 0.05).mean() > 0.05, (a, b)


def test_batches_have_static_shapes():
  shapes = jax.eval_shape(lambda k: scenes.scene_tasks(k, "forest", CFG, 3), jax.random.PRNGKey(0))
  assert shapes.heights.shape == (3,) + GRID.shape
  assert shapes.obstacles.waypoints.shape == (3, CFG.people.slots, scenes.WAYPOINTS, 2)
  one = jax.eval_shape(lambda k: scenes.sample_scene(k, "forest", CFG), jax.random.PRNGKey(0))
  assert jax.tree_util.tree_map(lambda s: s.shape, one) == jax.tree_util.tree_map(
      lambda s: s.shape[1:], shapes)
  tasks = jax.eval_shape(lambda k: scenes.evaluation_scenes(k, CFG, 2)[0], jax.random.PRNGKey(0))
  assert tasks.heights.shape == (2 * len(scenes.SCENES),) + GRID.shape
  env_cfg = E.EnvConfig(terrain=TERRAIN)
  d0 = np.array([2.0, 6.0], np.float32)
  assert scenes.max_episode_steps(env_cfg, T.Task(*[None] * 7, d0, *[None] * 4)) == int(
      env_cfg.time_limit_steps(jnp.float32(6.0)))
  # A Task-compatible superset: the terrain Task's fields, in its order.
  assert scenes.SceneTask._fields[:len(T.Task._fields)] == T.Task._fields
  assert isinstance(scenes.drop_people(shapes), T.Task)


# ----------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("make, text", [
    (lambda: scenes.sample_scene(jax.random.PRNGKey(0), "mall", CFG),
     r"name='mall' is invalid: accepted values are \('maze'"),
    (lambda: scenes.scene_tasks(jax.random.PRNGKey(0), "maze", CFG, 0),
     r"n=0 is invalid: accepted range is integers in \[1, inf\)"),
    (lambda: scenes.scene_tasks_jit(jax.random.PRNGKey(0), "maze", "cfg", 1),
     "cfg='cfg' is invalid: accepted range is a scenes.SceneConfig"),
    (lambda: scenes.SceneConfig(maze=scenes.MazeConfig(cell=-1.0)),
     r"maze.cell=-1.0 is invalid: accepted range is \[0.86"),
    (lambda: scenes.SceneConfig(maze=scenes.MazeConfig(wall_height=3.0)),
     r"maze.wall_height=3.0 is invalid: accepted range is \(0.2, 2\]"),
    (lambda: scenes.SceneConfig(people=scenes.PeopleConfig(count=9)),
     r"people.count=9 is invalid: accepted range is integers in \[0, 8\]"),
    (lambda: scenes.SceneConfig(people=scenes.PeopleConfig(speed=B(1.0, 0.5))),
     r"people.speed.lo=1.0 is invalid"),
    (lambda: dataclasses.replace(CFG, forest=scenes.ForestConfig(passage=0.7)),
     r"forest.trunk_radius.lo=0.08 is invalid: accepted range is \[0.12, 1\]"),
    (lambda: scenes.SceneConfig(cliff=scenes.CliffConfig(depth=1.5)),
     r"cliff.depth=1.5 is invalid: accepted range is \(0.2, 1\]"),
    (lambda: scenes.SceneConfig(office=scenes.OfficeConfig(door_width=B(0.3, 0.5))),
     r"office.door_width.lo=0.3 is invalid"),
    (lambda: scenes.SceneConfig(mountain="steep"),
     "mountain='steep' is invalid: accepted range is a scenes.MountainConfig"),
])
def test_bad_inputs_raise_value_errors_naming_the_field(make, text):
  with pytest.raises(ValueError, match=text):
    make()


# ----------------------------------------------------------------------------
# In the environment


@pytest.fixture(scope="module")
def nav():
  cfg = E.EnvConfig(terrain=TERRAIN, physics=robot.physics_preset("fast"),
                    lidar=lidar.LidarConfig(channels=8, azimuths=16, noise_std=0.0,
                                            refresh_interval=1),
                    model_variant="eval")
  return E.NavEnv(cfg)


def _person(paths, waypoints, speed):
  """Paths with one active person (row 0) on ``waypoints`` (4, 2)."""
  n = paths.active.shape[0]
  return E.ObstaclePaths(
      waypoints=jnp.zeros_like(paths.waypoints).at[0].set(jnp.asarray(waypoints, jnp.float32)),
      speed=jnp.zeros((n,), jnp.float32).at[0].set(speed), offset=jnp.zeros((n,), jnp.float32),
      active=jnp.zeros((n,), bool).at[0].set(True))


def people_variants(task):
  """Flat-floor copies of a scene task: no people; one person crossing 1.1 m
  ahead of the robot (1.2 m/s); one walking into it from 0.8 m ahead (1 m/s)."""
  task = jax.tree_util.tree_map(jnp.asarray, task)
  start, yaw = np.asarray(task.start), float(task.yaw)
  fwd = np.array([math.cos(yaw), math.sin(yaw)])
  side = np.array([-fwd[1], fwd[0]])
  p = start[:2]
  flat = task._replace(heights=jnp.zeros_like(task.heights),
                       start=task.start.at[2].set(CFG.terrain.target_height),
                       target=task.target.at[2].set(CFG.terrain.target_height))
  empty = flat._replace(obstacles=flat.obstacles._replace(
      active=jnp.zeros_like(flat.obstacles.active)))
  a, b = p + 1.1 * fwd - 0.9 * side, p + 1.1 * fwd + 0.9 * side
  crossing = flat._replace(obstacles=_person(flat.obstacles, [a, b, b, a], 1.2))
  a, b = p + 0.8 * fwd, p - 1.5 * fwd
  walking_in = flat._replace(obstacles=_person(flat.obstacles, [a, b, b, a], 1.0))
  return [empty, crossing, walking_in]


@pytest.fixture(scope="module")
def episode(nav, built):
  """The 8 scenes and the 3 people set-ups, STEPS policy steps standing."""
  rows = [built[name] for name in scenes.SCENES]
  rows += people_variants(built["dynamic_env"])
  tasks = jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *rows)
  n = len(rows)
  routes = scenes.route_lengths(CFG, tasks)
  state = jax.jit(nav.reset_from_tasks)(tasks, jax.random.split(jax.random.PRNGKey(1), n),
                                        route_length=jnp.asarray(routes))
  step = jax.jit(nav.step_batch)
  action = jnp.tile(jnp.asarray(nav.stand_action()), (n, 1))
  states = [state]
  for _ in range(STEPS):
    states.append(step(states[-1], action))
  host = [jax.device_get(dict(mocap=s.pipeline_state.mocap_pos, lidar=s.obs["lidar"],
                              done=s.done, fall=s.metrics["fall"], steps=s.info["steps"],
                              nonfinite=s.info["nonfinite"], obs=s.obs,
                              hfield=s.info["hfield"], qpos=s.pipeline_state.qpos,
                              time_limit=s.info["time_limit"]))
          for s in states]
  host[0]["routes"] = routes
  return tasks, host


def test_time_limits_allow_for_the_shortest_route(nav, episode):
  tasks, host = episode
  routes, d0 = host[0]["routes"], np.asarray(tasks.d0)
  n_scenes = len(scenes.SCENES)
  assert np.isfinite(routes).all()   # every scene task is feasible: it has a route
  # a route is never much shorter than the straight line (node rounding)
  assert np.all(routes >= d0 - 2 * TERRAIN.path_stride * GRID.cell)
  # the maze's corridors wind: its route is longer than d0
  assert routes[scenes.SCENES.index("maze")] > 1.1 * d0[scenes.SCENES.index("maze")]
  expected = nav.config.time_limit_steps(jnp.maximum(jnp.asarray(d0), jnp.asarray(routes)))
  np.testing.assert_array_equal(host[0]["time_limit"], np.asarray(expected))
  assert np.any(host[0]["time_limit"][:n_scenes] > np.asarray(
      nav.config.time_limit_steps(jnp.asarray(d0)))[:n_scenes])
  assert scenes.max_episode_steps(nav.config, tasks, routes) == int(np.max(expected))
  # no route (inf) keeps d0's limit
  no_route = E.time_limit_distance(d0[:2], np.array([np.inf, 0.0], np.float32))
  np.testing.assert_array_equal(np.asarray(no_route), d0[:2])


def test_route_stats_per_scene(monkeypatch, built, capsys):
  names = ["maze", "continuous"]

  def fake_scenes(key, cfg, n, names_):  # the built tasks, n copies each
    rows = [built[name] for name in names_ for _ in range(n)]
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *rows)
    return stacked, np.repeat(np.array(names_), n)

  monkeypatch.setattr(scenes, "evaluation_scenes", fake_scenes)
  stats = scenes.route_stats(CFG, SEED, names, 2)
  assert list(stats) == names
  for name in names:
    ratio = scenes.route_lengths(CFG, fake_scenes(None, CFG, 1, [name])[0])[0] / float(
        built[name].d0)
    assert stats[name]["mean"] == pytest.approx(ratio) == stats[name]["max"]
    assert stats[name]["reachable"] == 1.0
  assert stats["maze"]["mean"] > stats["continuous"]["mean"] >= 0.95
  scenes.print_route_stats(CFG, SEED, names, 2)
  out = capsys.readouterr().out
  assert "maze" in out and "reachable 100%" in out
  with pytest.raises(SystemExit):
    scenes.main(["--routes", "0"])


def test_every_scene_steps_in_the_environment(nav, episode):
  tasks, host = episode
  n_scenes = len(scenes.SCENES)
  np.testing.assert_allclose(host[0]["qpos"][:n_scenes, :2], np.asarray(tasks.start)[:n_scenes, :2],
                             atol=1e-5)
  for t in range(1, 4):
    h = host[t]
    assert not h["nonfinite"].any()
    assert not h["done"][:n_scenes].any(), h["done"]
    for k, v in h["obs"].items():
      assert np.isfinite(v).all(), k
  # The env's terrain is the scene's.
  np.testing.assert_allclose(
      heightfield.decode(GRID, jnp.asarray(host[0]["hfield"][:n_scenes])),
      np.asarray(tasks.heights)[:n_scenes], atol=1e-5)


def test_people_move_on_their_paths_and_the_rest_stay_parked(nav, episode):
  tasks, host = episode
  dyn = scenes.SCENE_ID["dynamic_env"]
  paths = jax.tree_util.tree_map(lambda x: x[dyn], tasks.obstacles)
  active = np.asarray(paths.active)
  dt = nav.config.control_dt
  for t in (0, 1, 5, STEPS):
    expect = nav.obstacle_positions(paths, jnp.asarray(host[t]["hfield"][dyn]), t * dt)
    np.testing.assert_allclose(host[t]["mocap"][dyn], np.asarray(expect), atol=1e-5)
  track = np.stack([h["mocap"][dyn, :, :2] for h in host])
  walked = np.linalg.norm(np.diff(track, axis=0), axis=-1).sum(0)
  expect = np.asarray(paths.speed) * STEPS * dt
  assert (walked[active] > 0.9 * expect[active]).all(), (walked, expect)
  assert (walked[active] < 1.001 * expect[active]).all(), (walked, expect)
  assert (walked[~active] == 0).all()
  np.testing.assert_array_equal(host[STEPS]["mocap"][dyn][~active], nav.parked_obstacles[~active])
  # Static scenes: every obstacle parked below the terrain all along.
  for name in scenes.SCENES:
    if name != "dynamic_env":
      i = scenes.SCENE_ID[name]
      for t in (0, STEPS):
        np.testing.assert_array_equal(host[t]["mocap"][i], nav.parked_obstacles)


def test_people_are_seen_by_the_lidar(episode):
  _, host = episode
  empty, crossing = len(scenes.SCENES), len(scenes.SCENES) + 1
  hits = []
  for t in (0, STEPS):
    shorter = host[t]["lidar"][crossing] < host[t]["lidar"][empty] - 0.03
    assert shorter.sum() >= 2, t
    hits.append(shorter)
  # The person walked on: other rays hit it now.
  assert (hits[0] != hits[1]).any()


def test_a_person_walking_into_the_robot_blocks_it(episode):
  _, host = episode
  empty, walking_in = len(scenes.SCENES), len(scenes.SCENES) + 2
  assert not any(h["done"][empty] for h in host)
  ends = [t for t, h in enumerate(host) if h["done"][walking_in]]
  assert ends, "the person passed through the robot"
  assert host[ends[0]]["fall"][walking_in] == 1.0


def test_training_model_carries_no_people(built):
  train = E.NavEnv(E.EnvConfig(terrain=TERRAIN, model_variant="train"))
  assert train.mj_model.nmocap == 0 and train.num_obstacles == 0
  assert not any(train.mj_model.geom(i).name.startswith("obstacle")
                 for i in range(train.mj_model.ngeom))
  tasks = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], built["dynamic_env"])
  rng = jax.random.split(jax.random.PRNGKey(0), 1)
  with pytest.raises(ValueError, match="model_variant='train' is invalid for tasks with moving"):
    jax.eval_shape(train.reset_from_tasks, tasks, rng)
  state = jax.eval_shape(train.reset_from_tasks, scenes.drop_people(tasks), rng)
  assert state.info["task"].obstacles is None


def test_obstacle_paths_must_match_the_model(nav, built):
  tasks = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], built["dynamic_env"])
  short = tasks._replace(obstacles=jax.tree_util.tree_map(lambda x: x[:, :3], tasks.obstacles))
  with pytest.raises(ValueError, match=r"obstacle paths for 3 obstacles are invalid.*\(8\)"):
    jax.eval_shape(nav.reset_from_tasks, short, jax.random.split(jax.random.PRNGKey(0), 1))


def test_obstacle_xy_walks_closed_paths_at_constant_speed():
  square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]], np.float32)
  back_and_forth = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [0.0, 0.0]], np.float32)
  paths = E.ObstaclePaths(waypoints=jnp.asarray(np.stack([square, back_and_forth])),
                          speed=jnp.array([1.0, 1.5]), offset=jnp.array([0.5, 0.0]),
                          active=jnp.array([True, True]))
  at = lambda t: np.asarray(E.obstacle_xy(paths, t))  # noqa: E731
  np.testing.assert_allclose(at(0.0), [[0.5, 0.0], [0.0, 0.0]], atol=1e-6)
  np.testing.assert_allclose(at(2.0), [[2.0, 0.5], [3.0, 0.0]], atol=1e-6)
  np.testing.assert_allclose(at(3.0), [[1.5, 1.0], [1.5, 0.0]], atol=1e-6)
  np.testing.assert_allclose(at(12.0), at(0.0), atol=1e-5)  # periods 6 s and 4 s


# ----------------------------------------------------------------------------
# Preview and command line


def test_preview_writes_one_png_per_scene_and_a_montage(tmp_path, built):
  montage = tmp_path / "all.png"
  tasks = scenes.preview(str(tmp_path / "previews"), CFG, seed=SEED, montage=str(montage))
  for name in scenes.SCENES:
    png = tmp_path / "previews" / f"{name}.png"
    assert png.stat().st_size > 5000, name
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_array_equal(tasks[name].heights, built[name].heights)
  assert montage.stat().st_size > 20000
  with pytest.raises(SystemExit):
    scenes.main([])            # nothing to do: argparse error


def test_cli_help():
  out = subprocess.run([sys.executable, "-m", "mjx_loco.scenes", "--help"], capture_output=True,
                       text=True, timeout=120)
  assert out.returncode == 0, out.stderr
  assert "--preview OUT_DIR" in out.stdout and "--montage" in out.stdout
  for name in scenes.SCENES:
    assert name in out.stdout
