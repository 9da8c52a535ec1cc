"""Terrain tasks (issue 4): families, task geometry, feasibility, sampling, drop test.

Compiles (cold cache, 2-core CPU): the default-grid sampler once (every
family through one traced lax.switch), the 1024-env mixed batch on a coarse
test grid, a small sequential/pool config, and one MJX policy step.
"""

import dataclasses
import math
from collections import deque

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy import ndimage, stats

from mjx_loco import robot
from mjx_loco import terrain as T
from mjx_loco.heightfield import GridConfig, height_at

# Full XLA optimisation (root conftest.py): the 1024-env generation and path
# checks run long enough that level-0 code costs more than compiling saves.
pytestmark = pytest.mark.xla_optimized

B = T.Bounds
CFG = T.TerrainConfig()  # the default grid and bounds
GRID = CFG.grid

# Coarse grid for the 1000-task statistics (cell 0.08 m: pillar, gap and
# stone sizes raised to >= 2 cells). Non-uniform weights, one family at 0,
# so the chi-square test means something.
COARSE_FAMILIES = T.FamilyBounds(
    holes=T.HolesBounds(size=B(0.16, 0.6)), obstacles=T.ObstaclesBounds(size=B(0.16, 0.6)),
    forest=T.ForestBounds(trunk=B(0.16, 0.24)),
    stepping_stones=T.SteppingStonesBounds(gap=B(0.16, 0.25)),
    gaps=T.GapsBounds(width=B(0.16, 0.35)))
COARSE_WEIGHTS = {name: float(1 + i % 4) for i, name in enumerate(T.FAMILIES)}
COARSE_WEIGHTS["hills"] = 0.0
COARSE = T.TerrainConfig(grid=GridConfig(size_x=10.0, size_y=10.0, cell=0.08),
                         families=COARSE_FAMILIES, weights=COARSE_WEIGHTS, path_stride=1)
NUM_ENVS = 1024

# Small grid, three families, sequential schedule (pool and schedule tests).
SMALL = T.TerrainConfig(grid=GridConfig(size_x=4.0, size_y=4.0, cell=0.04),
                        d0=B(1.0, 2.0), weights={"flat": 1.0, "stairs_up": 2.0, "holes": 1.0},
                        schedule="sequential", sequential_steps_per_family=10)


def task_of(name, seed, difficulty=1.0, cfg=CFG):
  task = T.sample_task_of_family_jit(jax.random.PRNGKey(seed), jnp.int32(T.FAMILY_ID[name]),
                                     cfg, jnp.float32(difficulty))
  return jax.device_get(task)


def p(task, name):
  return float(T.param(task, name))


def vertex_xy(grid=GRID):
  return np.meshgrid(grid.x_coords(), grid.y_coords())


def local_frame(task, grid=GRID):
  """(a, b) of every vertex: along and across the start -> target line."""
  x, y = vertex_xy(grid)
  s, t = np.asarray(task.start[:2], np.float64), np.asarray(task.target[:2], np.float64)
  u = (t - s) / np.linalg.norm(t - s)
  dx, dy = x - s[0], y - s[1]
  return dx * u[0] + dy * u[1], -dx * u[1] + dy * u[0]


def line_profile(task, grid=GRID):
  """Vertices within half a cell of the start -> target segment, sorted by a."""
  a, b = local_frame(task, grid)
  d0 = float(np.linalg.norm(task.target[:2] - task.start[:2]))
  on = (np.abs(b) < grid.cell / 2) & (a >= 0) & (a <= d0)
  order = np.argsort(a[on])
  return a[on][order], np.asarray(task.heights)[on][order]


def triangle_slopes_deg(h, cell):
  """Slope of both MuJoCo triangles of every cell (diagonal (r,c)-(r+1,c+1))."""
  h00, h10, h01, h11 = h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]
  # lower triangle (r,c),(r,c+1),(r+1,c+1); upper (r,c),(r+1,c),(r+1,c+1)
  lower = np.hypot(h10 - h00, h11 - h10) / cell
  upper = np.hypot(h11 - h01, h01 - h00) / cell
  return np.degrees(np.arctan(np.concatenate([lower.ravel(), upper.ravel()])))


# ----------------------------------------------------------------------------
# Every family: shape, dtype, range, determinism, task geometry


@pytest.fixture(scope="module")
def family_tasks():
  return {name: [task_of(name, seed, d) for seed, d in ((0, 1.0), (1, 1.0), (2, 0.3))]
          for name in T.FAMILIES}


@pytest.mark.parametrize("name", T.FAMILIES)
def test_family_shape_range_and_task_geometry(name, family_tasks):
  for task in family_tasks[name]:
    h = np.asarray(task.heights)
    assert h.shape == (301, 301) == GRID.shape and h.dtype == np.float32
    assert np.all(np.isfinite(h))
    assert GRID.z_min <= h.min() and h.max() <= GRID.z_max
    data = np.asarray(T.hfield_data(CFG, task))
    assert data.shape == (301 * 301,) and data.dtype == np.float32
    assert 0.0 <= data.min() and data.max() <= 1.0
    np.testing.assert_allclose(GRID.z_min + data * GRID.z_range, h.ravel(), atol=1e-6)
    assert int(task.family) == T.FAMILY_ID[name]
    assert bool(task.feasible) and not bool(task.repaired), (name, "needed repair")
    # start and target: inside the usable area, d0 apart, z = ground + nominal height
    for pt in (task.start, task.target):
      assert not bool(T.outside_usable_area(CFG, jnp.asarray(pt[:2])))
      ground = float(height_at(GRID, jnp.asarray(h), pt[0], pt[1]))
      assert abs(pt[2] - ground - robot.NOMINAL_HEIGHT) < 1e-5
    assert abs(np.linalg.norm(task.target[:2] - task.start[:2]) - task.d0) < 1e-4
    assert CFG.d0.lo <= task.d0 <= CFG.d0.hi
    # flat-enough spawn patches
    x, y = vertex_xy()
    for pt in (task.start, task.target):
      patch = np.hypot(x - pt[0], y - pt[1]) <= CFG.spawn_radius
      assert np.ptp(h[patch]) <= CFG.spawn_flatness + 1e-6, (name, np.ptp(h[patch]))
    # realised parameters: named entries used, the padding is zero
    n = len(T.PARAM_NAMES[name])
    assert np.all(np.asarray(task.params)[n:] == 0)


@pytest.mark.parametrize("name", T.FAMILIES)
def test_same_key_same_task_different_keys_differ(name, family_tasks):
  a, b = family_tasks[name][0], family_tasks[name][1]
  again = task_of(name, 0, 1.0)
  for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(again)):
    np.testing.assert_array_equal(x, y)
  assert not np.allclose(a.start, b.start)
  if name != "flat":
    assert not np.array_equal(a.heights, b.heights)


ONE_FAMILY = jax.jit(lambda k, d: [T.sample_task_of_family(k, T.FAMILY_ID[n], CFG, d)
                                    for n in ("cliff", "forest")])


def test_task_key_regenerates_through_the_one_family_path(family_tasks):
  # the pools' path: a Python-int family calls that family alone (no switch);
  # it must rebuild the switch-path task from its key (both tasks: seed 0)
  regens = jax.device_get(ONE_FAMILY(jax.random.PRNGKey(0), jnp.float32(1.0)))
  for name, regen in zip(("cliff", "forest"), regens):
    a = family_tasks[name][0]
    np.testing.assert_array_equal(regen.key, a.key)
    np.testing.assert_allclose(regen.heights, a.heights, atol=1e-5)
    np.testing.assert_allclose(regen.target, a.target, atol=1e-5)
    np.testing.assert_allclose(regen.params, a.params, atol=1e-6)


def test_difficulty_zero_gives_the_easy_end_exactly():
  bounds = CFG.families.stairs_up
  raw = np.asarray(T.draw_params(jax.random.PRNGKey(3), bounds, 0.0))
  np.testing.assert_allclose(raw, [bounds.step_height.lo, bounds.step_length.hi], rtol=1e-6)
  raw1 = np.asarray(jax.vmap(lambda k: T.draw_params(k, bounds, 1.0))(
      jax.random.split(jax.random.PRNGKey(4), 2000)))
  assert raw1[:, 0].min() >= 0.05 and raw1[:, 0].max() <= 0.17 and raw1[:, 0].max() > 0.16
  assert raw1[:, 1].min() >= 0.25 and raw1[:, 1].max() <= 0.45 and raw1[:, 1].min() < 0.26
  half = np.asarray(jax.vmap(lambda k: T.draw_params(k, bounds, 0.5))(
      jax.random.split(jax.random.PRNGKey(4), 2000)))
  assert half[:, 0].max() <= 0.05 + 0.5 * 0.12 + 1e-6  # halfway towards the hard end


# ----------------------------------------------------------------------------
# Each family's defining property, measured on the array


def test_flat_is_flat(family_tasks):
  for task in family_tasks["flat"]:
    assert np.all(np.asarray(task.heights) == 0.0)


@pytest.mark.parametrize("name", ["stairs_up", "stairs_down"])
def test_stairs_monotone_with_sampled_step_and_steep_risers(name):
  checked_steep = False
  for seed in range(6):
    task = task_of(name, 10 + seed)
    h = np.asarray(task.heights)
    step, tread, n = p(task, "step_height"), p(task, "step_length"), int(p(task, "num_steps"))
    a, prof = line_profile(task)
    diffs = np.diff(prof)
    if name == "stairs_up":
      assert np.all(diffs >= -1e-6), "not monotone up along the walking axis"
    else:
      assert np.all(diffs <= 1e-6), "not monotone down along the walking axis"
    levels = np.round(prof / step, 4)
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-3)  # multiples of h
    assert set(np.round(levels).astype(int)) == set(range(n + 1))
    # every tread between the first and last riser is l long (to the grid)
    k = np.round(levels).astype(int)
    for lev in range(1, n):
      extent = np.ptp(a[k == lev])
      assert abs(extent - tread) <= 2.5 * GRID.cell, (lev, extent, tread)
    # risers are one cell wide: adjacent vertices differ by 0 or exactly h
    for jump in (np.diff(h, axis=0), np.diff(h, axis=1)):
      jump = np.abs(jump[np.abs(jump) > 1e-6])
      np.testing.assert_allclose(jump, step, rtol=1e-5)
    # so every non-flat triangle of MuJoCo's triangulation rises at >= atan(h / cell)
    slopes = triangle_slopes_deg(h, GRID.cell)
    steep = slopes[slopes > 1e-3]
    riser = math.degrees(math.atan(step / GRID.cell))
    assert steep.min() >= riser - 1e-3
    if step >= 0.11:
      assert steep.min() >= 70.0
      checked_steep = True
    else:
      assert riser < 70.0  # the stated limit: steps under 0.11 m cannot reach 70 deg
  assert checked_steep


@pytest.mark.parametrize("name,sign,level", [("holes", -1, "depth"), ("obstacles", 1, "height")])
def test_holes_obstacles_count_footprint_and_level(name, sign, level):
  for seed in range(4):
    task = task_of(name, 20 + seed)
    h = np.asarray(task.heights)
    count, size, lev = int(p(task, "count")), p(task, "size"), p(task, level)
    assert count >= 2
    labels, num = ndimage.label(h != 0)
    assert num == count
    side = int(round(size / GRID.cell)) + 1
    assert side >= 3
    for sl in ndimage.find_objects(labels):
      block = h[sl]
      assert block.shape == (side, side)          # a full square pillar
      np.testing.assert_allclose(block, sign * lev, rtol=1e-6)  # flat top / bottom
    assert np.all(np.isin(np.unique(h), np.float32([0.0, sign * lev])))
    if lev >= 0.11:
      slopes = triangle_slopes_deg(h, GRID.cell)
      assert slopes[slopes > 1e-3].min() >= 70.0


def test_rugged_range_and_roughness_falls_with_sigma(family_tasks):
  for task in family_tasks["rugged"]:
    h = np.asarray(task.heights)
    lo, hi = p(task, "h_min"), p(task, "h_max")
    assert h.min() >= lo - 1e-6 and h.max() <= hi + 1e-6
    assert np.ptp(h) >= 0.8 * (hi - lo)  # the spawn patches clip little
  base = family_tasks["rugged"][0]
  lay = T.sample_layout(jax.random.fold_in(jnp.asarray(base.key), 1), CFG)
  ctx = T._ctx(CFG)
  rough = []
  for sigma in (0.08, 0.16, 0.32):
    _, h = T.rugged(jax.random.PRNGKey(7), jnp.array([0.2, sigma]), lay, ctx, None)
    h = np.asarray(h)
    assert abs(np.ptp(h) - 0.2) < 0.02
    rough.append(np.mean(np.abs(np.diff(h, axis=0))) + np.mean(np.abs(np.diff(h, axis=1))))
  assert rough[0] > 1.5 * rough[1] > 1.5 * 1.5 * rough[2], rough


def test_gaps_cut_the_straight_line():
  for seed in range(4):
    task = task_of("gaps", 30 + seed)
    width, depth, n = p(task, "width"), p(task, "depth"), int(p(task, "count"))
    s, t = task.start[:2], task.target[:2]
    f = np.linspace(0, 1, 4001)
    pts = s[None] + f[:, None] * (t - s)[None]
    prof = np.asarray(jax.vmap(lambda q: height_at(GRID, jnp.asarray(task.heights), q[0], q[1]))(
        jnp.asarray(pts)))
    below = prof < -depth / 2
    edges = np.flatnonzero(np.diff(below.astype(int)))
    assert len(edges) == 2 * n and not below[0] and not below[-1]
    step = float(task.d0) / (len(f) - 1)
    for i in range(n):
      measured = (edges[2 * i + 1] - edges[2 * i]) * step
      assert abs(measured - width) <= 2 * GRID.cell, (measured, width)
    assert abs(prof.min() + depth) < 1e-5  # the bottom is at -depth
    assert width <= CFG.max_gap_width


def test_cliff_connected_path_with_drops_on_both_sides():
  for seed in range(4):
    task = task_of("cliff", 40 + seed)
    h = np.asarray(task.heights)
    width, depth = p(task, "width"), p(task, "depth")
    amp, windings = p(task, "amplitude"), p(task, "windings")
    labels, _ = ndimage.label(h > -1e-6)
    rs, cs = (np.round([(task.start[1] + GRID.size_y / 2) / GRID.cell,
                        (task.start[0] + GRID.size_x / 2) / GRID.cell]).astype(int))
    rt, ct = (np.round([(task.target[1] + GRID.size_y / 2) / GRID.cell,
                        (task.target[0] + GRID.size_x / 2) / GRID.cell]).astype(int))
    assert labels[rs, cs] > 0 and labels[rs, cs] == labels[rt, ct]
    s = np.asarray(task.start[:2], np.float64)
    d0 = float(task.d0)
    u = (task.target[:2] - s) / d0
    n = np.array([-u[1], u[0]])
    drops = 0
    for a in np.linspace(0.25 * d0, 0.75 * d0, 11):
      bc, slope = (float(v) for v in T.cliff_centerline(jnp.float32(a), d0, amp, windings))
      half = width / 2 * math.sqrt(1 + slope ** 2)
      centre = s + a * u + bc * n
      assert float(height_at(GRID, jnp.asarray(h), *centre)) == 0.0
      for side in (-1, 1):
        q = centre + side * (half + 2 * GRID.cell) * n
        assert float(height_at(GRID, jnp.asarray(h), *q)) == pytest.approx(-depth, abs=1e-6)
        drops += 1
    assert drops == 22


def test_hills_smooth_and_bounded(family_tasks):
  for task in family_tasks["hills"]:
    h = np.asarray(task.heights)
    assert h.min() >= -1e-6 and h.max() <= p(task, "amplitude") + 1e-6
    assert triangle_slopes_deg(h, GRID.cell).max() < 40.0


def test_forest_trees_are_tall_flat_pillars_on_rugged_ground(family_tasks):
  for task in family_tasks["forest"]:
    h = np.asarray(task.heights)
    count, trunk, height, relief = (p(task, k) for k in ("count", "trunk", "height", "relief"))
    trees = h > relief / 2 + 0.3
    labels, num = ndimage.label(trees)
    assert num == int(count) >= 5
    side = int(round(trunk / GRID.cell)) + 1
    assert side >= 3
    for sl in ndimage.find_objects(labels):
      assert h[sl].shape == (side, side)
      np.testing.assert_allclose(h[sl], height, rtol=1e-6)
    ground = h[~trees]
    assert ground.min() >= -relief / 2 - 1e-6 and ground.max() <= relief / 2 + 1e-6


def test_slopes_follow_the_sampled_angle(family_tasks):
  for task in family_tasks["slopes"]:
    a, prof = line_profile(task)
    angle, rise, sign = p(task, "angle"), p(task, "rise"), p(task, "sign")
    grad = np.abs(np.diff(prof) / np.diff(a))
    grad = grad[np.diff(a) > 0.5 * GRID.cell]
    assert grad.max() == pytest.approx(math.tan(math.radians(angle)), rel=0.05)
    assert np.abs(prof).max() == pytest.approx(rise, abs=0.03)  # the realised rise
    assert rise <= CFG.families.slopes.rise.hi
    assert np.all(sign * prof >= -1e-6)
    assert prof[0] == 0.0 and prof[-1] == 0.0  # start and target on flat ground


def test_stepping_stones_squares_over_a_pit():
  for seed in range(3):
    task = task_of("stepping_stones", 50 + seed)
    h = np.asarray(task.heights)
    stone, gap, depth, jitter = (p(task, k) for k in ("stone", "gap", "depth", "jitter"))
    a, _ = local_frame(task)
    band = (a > CFG.keepout + 3 * GRID.cell) & (a < float(task.d0) - CFG.keepout - 3 * GRID.cell)
    vals = h[band]
    pit = vals == np.float32(-depth)
    assert pit.mean() > 0.05
    assert np.all(np.abs(vals[~pit]) <= jitter + 1e-6)  # stone tops
    stones, num = ndimage.label((h > -depth / 2) & band)
    side = int(round(stone / GRID.cell)) + 1
    full = [sl for sl in ndimage.find_objects(stones) if h[sl].shape == (side, side)
            and np.all(stones[sl] > 0)]
    assert len(full) >= 4
    for sl in full:
      assert np.ptp(h[sl]) == 0.0  # flat tops
    # lip-to-lip distance between horizontally adjacent stones = the sampled gap
    row_starts = [sl[0].start for sl in full]
    row = max(set(row_starts), key=row_starts.count)
    same_row = sorted(sl[1].start for sl in full if sl[0].start == row)
    assert len(same_row) >= 2
    spacing = np.diff(same_row)
    assert np.all(spacing == spacing[0])
    assert (spacing[0] - side + 1) * GRID.cell == pytest.approx(gap, abs=1e-6)


# ----------------------------------------------------------------------------
# The feasibility check


def numpy_reachable(walk, start):
  seen = np.zeros_like(walk)
  if not walk[start]:
    return seen
  seen[start] = True
  q = deque([start])
  while q:
    r, c = q.popleft()
    for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
      rr, cc = r + dr, c + dc
      if 0 <= rr < walk.shape[0] and 0 <= cc < walk.shape[1] and walk[rr, cc] and not seen[rr, cc]:
        seen[rr, cc] = True
        q.append((rr, cc))
  return seen


def test_sweep_reachability_equals_bfs(family_tasks):
  reach_fn = jax.jit(lambda h, s: T.reachable_nodes(CFG, h, s))
  for name in ("cliff", "forest", "holes", "obstacles"):
    for task in family_tasks[name]:
      reach, walk, sweeps = reach_fn(jnp.asarray(task.heights), jnp.asarray(task.start[:2]))
      start = tuple(int(v) for v in T.coarse_node(CFG, jnp.asarray(task.start[:2])))
      expected = numpy_reachable(np.asarray(walk), start)
      assert int(sweeps) < CFG.path_max_sweeps
      np.testing.assert_array_equal(np.asarray(reach), expected)
  # a maze-like mask: a serpentine corridor needs many sweeps, still exact
  walk = np.zeros((41, 41), bool)
  walk[1::4, 1:-1] = True
  for i, r in enumerate(range(1, 37, 4)):
    walk[r:r + 5, 1 if i % 2 else 39] = True
  reach = np.asarray(jax.lax.while_loop(
      lambda c: jnp.any(c[0] != c[1]), lambda c: (T._sweep(c[0], jnp.asarray(walk)), c[0]),
      (jnp.zeros(walk.shape, bool).at[1, 1].set(True), jnp.ones(walk.shape, bool)))[0])
  np.testing.assert_array_equal(reach, numpy_reachable(walk, (1, 1)))


def brute_closing_1d(v, length):
  """Reference closing of a 1-D profile: each point raised to the lowest
  maximum over the windows of ``length`` vertices that contain it (the part
  of a window off the profile is bottomless: it never raises the maximum)."""
  n = len(v)
  out = np.empty(n)
  for i in range(n):
    out[i] = min(v[max(0, s):min(n, s + length)].max() for s in range(i - length + 1, i + 1))
  return out


def test_gap_closing_fills_exactly_the_gaps_up_to_the_limit():
  cfg = T.TerrainConfig(grid=GridConfig(size_x=2.0, size_y=2.0, cell=0.04), d0=B(0.5, 1.0),
                        border=0.1)
  limit = int(math.floor(cfg.max_gap_width / cfg.grid.cell + 1e-6))  # 11 steps
  h = np.zeros(cfg.grid.shape, np.float32)
  h[:, 10:10 + limit - 1] = -0.5      # lips 11 steps apart: filled
  h[:, 30:30 + limit] = -0.5          # lips 12 steps apart: stays
  h[:, 46:] = -0.5                    # open to the grid's edge: stays
  filled = np.asarray(T.gap_closing(cfg, jnp.asarray(h)))
  assert np.all(filled[:, 10:10 + limit - 1] == 0.0)
  assert np.all(filled[:, 30:30 + limit] == -0.5)
  assert np.all(filled[:, 46:] == -0.5)
  rng = np.random.default_rng(0)
  for _ in range(5):
    v = rng.normal(size=cfg.grid.ncol).astype(np.float32)
    h = np.tile(v, (cfg.grid.nrow, 1))  # constant along columns: rows decide
    ref = brute_closing_1d(v, limit)
    np.testing.assert_allclose(np.asarray(T._closing_1d(jnp.asarray(h), limit, 1))[0], ref)
  # a gap at 45 deg: 12 steps lip to lip along rows and columns (too wide), 6
  # steps of cell * sqrt(2) along the diagonal (0.34 m: crossable)
  r, c = np.meshgrid(np.arange(cfg.grid.nrow), np.arange(cfg.grid.ncol), indexing="ij")
  h = np.where(np.abs(r + c - 50) <= 5, -0.5, 0.0).astype(np.float32)
  hj = jnp.asarray(h)
  rows_only = np.maximum(np.asarray(T._closing_1d(hj, limit, 1)),
                         np.asarray(T._closing_1d(hj, limit, 0)))
  assert rows_only[10:41, 10:41].min() == -0.5
  filled = np.asarray(T.gap_closing(cfg, hj))
  assert np.all(filled[10:41, 10:41] == 0.0)
  # where the gap runs off the grid (the corners) nothing bridges it
  assert filled[0, 50] == -0.5 and filled[50, 0] == -0.5
  # and a wider one (8 diagonal steps) stays
  h = np.where(np.abs(r + c - 50) <= 7, -0.5, 0.0).astype(np.float32)
  assert np.asarray(T.gap_closing(cfg, jnp.asarray(h))).min() == -0.5


def test_path_check_walls_steps_and_gaps():
  cfg = T.TerrainConfig(grid=GridConfig(size_x=6.0, size_y=6.0, cell=0.04), d0=B(2.0, 3.0))
  x, y = vertex_xy(cfg.grid)
  s, t = jnp.array([-1.5, 0.0]), jnp.array([1.5, 0.0])
  check = jax.jit(lambda h: T.path_check(cfg, h, s, t))

  def wall(height, width=0.2):
    return np.where(np.abs(x) < width / 2, height, 0.0).astype(np.float32)

  assert bool(check(jnp.zeros(cfg.grid.shape)))
  assert not bool(check(jnp.asarray(wall(0.5))))     # too high to step up
  assert bool(check(jnp.asarray(wall(0.15))))        # a step the robot climbs
  assert not bool(check(jnp.asarray(wall(-0.5, 0.6))))   # a gap too wide
  assert bool(check(jnp.asarray(wall(-0.5, 0.3))))       # a gap it crosses
  # a door in the wall: wide enough for the clearance, then too narrow
  door = wall(0.5)
  door[np.abs(y) < 0.3] = 0.0
  assert bool(check(jnp.asarray(door)))
  door = wall(0.5)
  door[np.abs(y) < 0.08] = 0.0
  assert not bool(check(jnp.asarray(door)))
  # repair carves a corridor through an impassable wall
  lay = T.Layout(s, t, jnp.float32(0.0), jnp.float32(0.0), jnp.float32(3.0),
                 jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]))
  fixed = T.repair_corridor(cfg, jnp.asarray(wall(1.0)), lay)
  assert bool(check(fixed))


def dijkstra_route(walk, s, t, step):
  """Reference: shortest 8-connected route over ``walk`` (diagonals sqrt(2) x,
  no corner cutting), by Dijkstra; inf if none."""
  import heapq
  best = {s: 0.0}
  queue = [(0.0, s)]
  while queue:
    d, (r, c) = heapq.heappop(queue)
    if (r, c) == t:
      return d
    if d > best[(r, c)]:
      continue
    for dr in (-1, 0, 1):
      for dc in (-1, 0, 1):
        rr, cc = r + dr, c + dc
        if not (dr or dc) or not (0 <= rr < walk.shape[0] and 0 <= cc < walk.shape[1]):
          continue
        if not walk[rr, cc] or (dr and dc and not (walk[r + dr, c] and walk[r, c + dc])):
          continue
        nd = d + step * (math.sqrt(2) if dr and dc else 1.0)
        if nd < best.get((rr, cc), math.inf):
          best[(rr, cc)] = nd
          heapq.heappush(queue, (nd, (rr, cc)))
  return math.inf


def test_route_length_is_the_shortest_walkable_route():
  cfg = T.TerrainConfig(grid=GridConfig(size_x=4.0, size_y=4.0, cell=0.04), d0=B(1.0, 2.0))
  step = cfg.path_stride * cfg.grid.cell
  x, y = vertex_xy(cfg.grid)
  route = jax.jit(jax.vmap(lambda h, s, t: T.route_length(cfg, h, s, t)))
  rng = np.random.default_rng(3)
  heights, starts, targets = [], [], []
  for k in range(12):  # random walls and pillars, too high to climb
    h = np.zeros(cfg.grid.shape, np.float32)
    for _ in range(int(rng.integers(0, 25))):
      r, c = rng.integers(0, cfg.grid.nrow - 8, size=2)
      h[r:r + rng.integers(1, 10), c:c + rng.integers(1, 10)] = 0.5
    heights.append(h)
    starts.append(rng.uniform(-1.5, 1.5, 2))
    targets.append(rng.uniform(-1.5, 1.5, 2))
  # a serpentine: walls from alternate sides, the route 3 x the straight line
  serp = np.zeros(cfg.grid.shape, np.float32)
  for i, xw in enumerate((-0.8, 0.0, 0.8)):
    serp[(np.abs(x - xw) < 0.06) & ((y > -0.9) if i % 2 else (y < 0.9))] = 0.5
  heights += [np.zeros(cfg.grid.shape, np.float32), serp]
  # (node coordinates, not halfway between two: jit and eager may round a
  # tie differently)
  starts += [np.array([-1.2, -1.2]), np.array([-1.44, 0.0])]
  targets += [np.array([1.2, 0.8]), np.array([1.44, 0.0])]
  got = np.asarray(route(jnp.asarray(np.stack(heights)), jnp.asarray(np.stack(starts), jnp.float32),
                         jnp.asarray(np.stack(targets), jnp.float32)))
  found = 0
  for k, (h, s, t) in enumerate(zip(heights, starts, targets)):
    walk = np.asarray(T.walkable_nodes(cfg, jnp.asarray(h)))
    sn = tuple(int(v) for v in T.coarse_node(cfg, jnp.asarray(s, jnp.float32)))
    tn = tuple(int(v) for v in T.coarse_node(cfg, jnp.asarray(t, jnp.float32)))
    ref = dijkstra_route(walk, sn, tn, step) if walk[sn] else math.inf
    reach = bool(T.path_check(cfg, jnp.asarray(h), jnp.asarray(s, jnp.float32),
                              jnp.asarray(t, jnp.float32)))
    assert np.isfinite(got[k]) == reach  # the same routes path_check accepts
    if math.isinf(ref):
      assert math.isinf(got[k])
    else:
      found += 1
      assert got[k] == pytest.approx(ref, rel=1e-5), k
  assert found >= 8
  # flat: the octile distance between the two nodes (30 and 25 steps apart)
  assert got[-2] == pytest.approx(step * (25 * math.sqrt(2) + 5), rel=1e-5)
  # the serpentine's route winds round both wall ends: far longer than d0
  assert got[-1] > 2.5 * 2.8


# ----------------------------------------------------------------------------
# 1024 mixed tasks: one compile, statistics, feasibility


TRACES = []


def _mixed_batch(key):
  TRACES.append(1)  # runs only while tracing
  return T.sample_tasks(key, COARSE, NUM_ENVS)


MIXED = jax.jit(_mixed_batch)


@pytest.fixture(scope="module")
def mixed():
  first = jax.device_get(MIXED(jax.random.PRNGKey(11)))
  second = jax.device_get(MIXED(jax.random.PRNGKey(12)))
  return first, second


def test_jit_vmap_1024_mixed_envs_compiles_once(mixed):
  first, second = mixed
  assert len(TRACES) == 1
  assert MIXED._cache_size() == 1
  assert first.heights.shape == (NUM_ENVS,) + COARSE.grid.shape
  assert len(np.unique(first.family)) == len(COARSE.active_families)  # mixed families
  assert not np.array_equal(first.heights, second.heights)
  # each env carries its own key (split of the batch key); its family is that key's
  np.testing.assert_array_equal(first.key, jax.random.split(jax.random.PRNGKey(11), NUM_ENVS))
  fam = jax.jit(jax.vmap(lambda k: T.sample_family(k, COARSE)))(first.key)
  np.testing.assert_array_equal(fam, first.family)


def test_family_frequencies_match_weights(mixed):
  fam = np.concatenate([mixed[0].family, mixed[1].family])
  w = COARSE.weight_vector
  counts = np.bincount(fam, minlength=len(T.FAMILIES))
  assert counts[w == 0].sum() == 0
  expected = w[w > 0] / w.sum() * len(fam)
  assert stats.chisquare(counts[w > 0], expected).pvalue > 1e-3


def test_d0_bearing_and_yaw_distributions(mixed):
  task = mixed[0]
  delta = task.target[:, :2] - task.start[:, :2]
  d0 = np.linalg.norm(delta, axis=1)
  np.testing.assert_allclose(d0, task.d0, atol=1e-4)
  d0_law = stats.uniform(COARSE.d0.lo, COARSE.d0.hi - COARSE.d0.lo)
  assert stats.kstest(d0, d0_law.cdf).pvalue > 1e-3
  bearing = np.angle(np.exp(1j * (np.arctan2(delta[:, 1], delta[:, 0]) - task.yaw)))
  np.testing.assert_allclose(np.exp(1j * bearing), np.exp(1j * task.bearing), atol=1e-4)
  uniform = stats.uniform(-np.pi, 2 * np.pi).cdf
  assert stats.kstest(bearing, uniform).pvalue > 1e-3
  assert stats.kstest(task.yaw, uniform).pvalue > 1e-3
  # a skewed distribution is rejected by the same test (it can fail)
  assert stats.kstest(np.abs(bearing) - np.pi / 2, uniform).pvalue < 1e-3


def test_every_task_passes_the_path_check(mixed):
  recheck = jax.jit(jax.vmap(lambda h, s, t: T.path_check(COARSE, h, s, t)))
  for task in mixed:
    assert task.feasible.all()  # the path check on every final terrain
    assert task.repaired.mean() < 0.1
    # and again, outside the sampler, on the repaired tasks and a few others
    pick = np.concatenate([np.flatnonzero(task.repaired), np.arange(8)])[:16]
    assert np.asarray(recheck(task.heights[pick], task.start[pick, :2],
                              task.target[pick, :2])).all()
    assert not np.asarray(T.outside_usable_area(COARSE, jnp.asarray(task.target[:, :2]))).any()
    assert np.all(task.heights >= COARSE.grid.z_min) and np.all(task.heights <= COARSE.grid.z_max)


# ----------------------------------------------------------------------------
# Sequential schedule and task pool


def test_sequential_schedule():
  fam = jax.jit(lambda s: T.sequential_family(SMALL, s))
  ids = [int(fam(s)) for s in (0, 9, 10, 19, 20, 29, 30, 45)]
  f, st, ho = T.FAMILY_ID["flat"], T.FAMILY_ID["stairs_up"], T.FAMILY_ID["holes"]
  assert ids == [f, f, ho, ho, st, st, f, ho]  # FAMILIES order: flat, holes, stairs_up
  assert fam._cache_size() == 1
  batch = jax.jit(lambda k, s: T.sample_tasks_for_step(k, SMALL, s, 8))
  for step, want in ((3, f), (14, ho), (27, st)):
    tasks = jax.device_get(batch(jax.random.PRNGKey(step), jnp.int32(step)))
    assert np.all(tasks.family == want) and tasks.feasible.all()
  assert batch._cache_size() == 1


def test_task_pool_counts_reproducibility_and_draws():
  counts = T.pool_family_counts(SMALL, 10)
  assert counts.sum() == 10
  assert list(counts[[T.FAMILY_ID[n] for n in ("flat", "stairs_up", "holes")]]) in ([3, 5, 2],
                                                                                   [2, 5, 3])
  assert T.pool_family_counts(COARSE, 1000)[T.FAMILY_ID["hills"]] == 0
  pool = jax.device_get(jax.jit(lambda k: T.make_task_pool(k, SMALL, 16))(jax.random.PRNGKey(5)))
  np.testing.assert_array_equal(np.bincount(pool.family, minlength=len(T.FAMILIES)),
                                T.pool_family_counts(SMALL, 16))
  assert pool.feasible.all()
  # pool keys: split(fold_in(key, family), count), so (key, family) rebuilds a
  # task through the one-family path (tested on the default grid above)
  start = 0
  for f, n in enumerate(T.pool_family_counts(SMALL, 16)):
    if n:
      np.testing.assert_array_equal(
          pool.key[start:start + n],
          jax.random.split(jax.random.fold_in(jax.random.PRNGKey(5), f), int(n)))
      assert np.all(pool.family[start:start + n] == f)
      start += n
  drawn = jax.device_get(T.draw_from_pool(jax.random.PRNGKey(0), pool, 64))
  assert drawn.heights.shape == (64,) + SMALL.grid.shape
  for i in range(64):
    j = int(np.flatnonzero((pool.key == drawn.key[i]).all(axis=1))[0])
    np.testing.assert_array_equal(pool.heights[j], drawn.heights[i])


# ----------------------------------------------------------------------------
# The robot dropped at the start pose rests with its toes on the surface


@pytest.fixture(scope="module")
def settle_mjx():
  physics = robot.physics_preset("paper")
  mx = robot.put_model(robot.build_model(GRID, physics))
  target = jnp.asarray(robot.STANDING_POSE)

  @jax.jit
  def settle(hfield, qpos):
    d = robot.reset_data(mx, hfield, qpos)
    step = lambda i, d: robot.physics_step(mx, d, hfield, target, physics)  # noqa: E731
    d = jax.lax.fori_loop(0, 100, step, d)  # 1 s at 100 Hz
    return d.qpos, robot.foot_positions(d)

  return physics, settle


def _toe_gaps(h, feet, toe_radius):
  """Toe sphere bottom minus the terrain under the toe centre (m)."""
  ground = np.array([float(height_at(GRID, jnp.asarray(h), f[0], f[1])) for f in feet])
  return feet[:, 2] - toe_radius - ground


@pytest.mark.slow
@pytest.mark.parametrize("name,seed", [("stairs_up", 60), ("stairs_down", 61), ("rugged", 62)])
def test_robot_rests_with_toes_on_the_surface_mjx_and_c(name, seed, settle_mjx):
  physics, settle = settle_mjx
  task = task_of(name, seed)
  h = np.asarray(task.heights)
  qpos0 = np.asarray(robot.standing_qpos(task.start[0], task.start[1], task.start[2] + 0.03,
                                         task.yaw))
  qpos, feet = jax.device_get(settle(T.hfield_data(CFG, task), jnp.asarray(qpos0)))
  model = robot.build_model(GRID, physics, heights=h)
  toe_radius = float(model.geom_size[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM,
                                                       robot.FOOT_GEOMS[0]), 0])
  gaps_mjx = _toe_gaps(h, np.asarray(feet), toe_radius)
  assert np.all(np.abs(gaps_mjx) < 5e-3), (name, gaps_mjx)
  # MuJoCo C on the same terrain
  data = mujoco.MjData(model)
  data.qpos[:] = qpos0
  mujoco.mj_forward(model, data)
  for _ in range(100):
    robot.physics_step_c(model, data, robot.STANDING_POSE, physics)
  feet_c = data.site_xpos[list(robot.foot_site_ids())]
  gaps_c = _toe_gaps(h, feet_c, toe_radius)
  assert np.all(np.abs(gaps_c) < 5e-3), (name, gaps_c)
  foot_geoms = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in robot.FOOT_GEOMS}
  touching = {c.geom1 if c.geom1 in foot_geoms else c.geom2
              for c in data.contact[:data.ncon] if c.dist < 1e-3
              and (c.geom1 in foot_geoms or c.geom2 in foot_geoms)}
  assert touching == foot_geoms
  # standing, where it was dropped
  for q in (np.asarray(qpos), data.qpos):
    assert np.linalg.norm(q[:2] - task.start[:2]) < 0.05
    assert abs(q[2] - task.start[2]) < 0.05


# ----------------------------------------------------------------------------
# Config validation and the preview command


BAD = [
    (dict(families=dataclasses.replace(T.FamilyBounds(), holes=T.HolesBounds(depth=B(0.5, 0.2)))),
     "families.holes.depth", "lo <= hi"),
    (dict(families=dataclasses.replace(T.FamilyBounds(),
                                       obstacles=T.ObstaclesBounds(size=B(-0.1, 0.2)))),
     "families.obstacles.size.lo", "-0.1"),
    (dict(families=dataclasses.replace(T.FamilyBounds(),
                                       obstacles=T.ObstaclesBounds(size=B(0.04, 0.2)))),
     "families.obstacles.size.lo", "3 x 3 vertices"),
    (dict(families=dataclasses.replace(T.FamilyBounds(), cliff=T.CliffBounds(width=B(-1.0, 1.0)))),
     "families.cliff.width.lo", "(0, inf)"),
    (dict(families=dataclasses.replace(T.FamilyBounds(),
                                       obstacles=T.ObstaclesBounds(height=B(0.1, 3.0)))),
     "families.obstacles.height.hi", "z_max=2"),
    (dict(families=dataclasses.replace(T.FamilyBounds(), holes=T.HolesBounds(depth=B(0.1, 1.5)))),
     "families.holes.depth.hi", "-z_min=1"),
    (dict(families=dataclasses.replace(T.FamilyBounds(),
                                       rugged=T.RuggedBounds(relief=B(0.1, 5.0)))),
     "families.rugged.relief.hi", "accepted range"),
    (dict(families=dataclasses.replace(T.FamilyBounds(), holes=T.HolesBounds(count=B(2, 3.5)))),
     "families.holes.count.hi", "integers"),
    (dict(weights={"flat": 1.0, "lava": 1.0}), "family='lava'", "accepted values"),
    (dict(weights={"flat": 0.0, "rugged": 0.0}), "weights", "positive sum"),
    (dict(weights={"flat": -1.0, "rugged": 2.0}), "weights['flat']", "[0, inf)"),
    (dict(d0=B(6.0, 4.0)), "d0.lo", "min > max"),
    (dict(d0=B(4.0, 20.0)), "d0.hi", "accepted range"),
    (dict(success_radius=-0.5), "success_radius", "(0, inf]"),
    (dict(difficulty=1.5), "difficulty", "[0, 1]"),
    (dict(max_bearing=4.0), "max_bearing", "accepted range"),
    (dict(schedule="random"), "schedule", "accepted values"),
    (dict(path_stride=0), "path_stride", "integers"),
    (dict(keepout=0.1), "keepout", "accepted range"),
    (dict(spawn_radius=7.0), "spawn_radius=7.0", "(0, 6]"),
    (dict(weights=[("gaps", 1.0), ("gaps", 0.0), ("flat", 1.0)]), "family='gaps'", "at most once"),
]


@pytest.mark.parametrize("kwargs,field,accepted", BAD, ids=[b[1] for b in BAD])
def test_bad_config_raises_naming_field_value_and_range(kwargs, field, accepted):
  with pytest.raises(ValueError) as err:
    T.TerrainConfig(**kwargs)
  msg = str(err.value)
  assert field in msg and accepted in msg, msg
  assert "accepted" in msg


def test_grid_changes_validate_family_bounds():
  # cell 0.08 m: the default 0.12 m pillars would be under 3 x 3 vertices
  with pytest.raises(ValueError, match=r"families\.holes\.size\.lo=0\.12.*3 x 3"):
    T.TerrainConfig(grid=GridConfig(size_x=10.0, size_y=10.0, cell=0.08))
  assert T.TerrainConfig(weights={"flat": 2}).weights[0] == ("flat", 2.0)
  hash(CFG)  # a static jit argument


def test_preview_cli(tmp_path, capsys):
  with pytest.raises(SystemExit) as ex:
    T.main(["--help"])
  assert ex.value.code == 0
  out = capsys.readouterr().out
  for flag in ("--preview", "--seed", "--difficulties", "--families", "--size", "--cell"):
    assert flag in out
  path = tmp_path / "preview.png"
  T.main(["--preview", str(path), "--families", "stairs_up", "cliff", "--difficulties", "1.0"])
  assert path.stat().st_size > 10_000
  import matplotlib.image
  img = matplotlib.image.imread(str(path))
  assert img.shape[0] > 200 and img.std() > 0.05


def test_max_bearing_bounds_the_target_direction():
  cfg = T.TerrainConfig(max_bearing=math.pi / 4)
  lay = jax.jit(jax.vmap(lambda k: T.sample_layout(k, cfg)))(
      jax.random.split(jax.random.PRNGKey(3), 2000))
  bearing = np.asarray(lay.bearing)
  assert np.all(np.abs(bearing) <= math.pi / 4 + 1e-6)
  assert bearing.min() < -0.7 and bearing.max() > 0.7  # spread over the whole range
  # the target lies on that bearing from the start heading
  delta = np.asarray(lay.target - lay.start)
  seen = np.angle(np.exp(1j * (np.arctan2(delta[:, 1], delta[:, 0]) - np.asarray(lay.yaw))))
  np.testing.assert_allclose(seen, bearing, atol=1e-4)


def test_family_index_is_checked_or_reported_as_built():
  """A Python family index outside the families (or an inactive one with
  ``active_only``) raises; a traced one cannot, so the task reports the
  family it was actually built as, never a label that disagrees with it."""
  cfg = T.TerrainConfig(grid=GridConfig(size_x=4.0, size_y=4.0), d0=B(1.5, 2.0),
                        weights={"flat": 1.0, "stairs_up": 1.0})
  key = jax.random.PRNGKey(0)
  for bad in (-1, len(T.FAMILIES)):
    with pytest.raises(ValueError, match=f"family={bad} is invalid"):
      T.sample_task_of_family(key, bad, cfg)
  with pytest.raises(ValueError, match="positive-weight"):
    T.sample_task_of_family(key, T.FAMILY_ID["gaps"], cfg, active_only=True)
  fn = jax.jit(lambda k, f: T.sample_task_of_family(k, f, cfg, active_only=True).family)
  assert int(fn(key, jnp.int32(T.FAMILY_ID["stairs_up"]))) == T.FAMILY_ID["stairs_up"]
  assert int(fn(key, jnp.int32(T.FAMILY_ID["gaps"]))) in cfg.active_families


def test_no_room_between_the_keepouts_means_no_feature():
  """Gaps with count 0 build none; a route shorter than the two keepouts
  (d0 < 2 * keepout) gets no gap and no slope (not a gap on the spawn patch,
  not a negative rise that shifts the whole terrain)."""
  grid = GridConfig(size_x=4.0, size_y=4.0)
  none = dataclasses.replace(T.FamilyBounds(), gaps=T.GapsBounds(count=B(0, 0)))
  cfg = T.TerrainConfig(grid=grid, d0=B(1.5, 2.0), families=none)
  short = T.TerrainConfig(grid=grid, d0=B(1.0, 1.0))    # keepout 0.6: span -0.2 m
  keys = jax.random.split(jax.random.PRNGKey(5), 3)
  for c, name in ((cfg, "gaps"), (short, "gaps"), (short, "slopes")):
    fid = T.FAMILY_ID[name]    # a Python int: this family's generator alone
    tasks = jax.jit(jax.vmap(lambda k: T.sample_task_of_family(k, fid, c, 1.0)))(keys)
    assert float(jnp.abs(tasks.heights).max()) == 0.0, (name, c.d0)
    if name == "gaps":
      np.testing.assert_array_equal(np.asarray(tasks.params[:, 2]), 0.0)   # count
  # The default route length still gets its gaps.
  assert task_of("gaps", 0).heights.min() < -0.1
