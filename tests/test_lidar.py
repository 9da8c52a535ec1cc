"""Tests of the simulated VLP-16 (mjx_loco/lidar.py, issue 5).

The heightfield ray cast is checked against MuJoCo C's ``mj_ray`` (geom
group 0 only: the terrain) on rugged, stair, pillar/hole and cliff terrains:
LiDAR-pattern rays from random poses 0.3-0.6 m above the ground, and
targeted rays (stair risers and treads at their own height, grazing rays,
rays through vertices and along grid lines, rays into the heightfield's side
walls and base from outside). Compiled functions are shared through module
fixtures: every jitted caster is compiled once for one padded shape.
"""

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.ndimage
from mujoco import mjx

from mjx_loco import lidar, robot
from mjx_loco import terrain as terrain_lib
from mjx_loco.heightfield import GridConfig, encode, height_at

# Full XLA optimisation (root conftest.py): the mj_ray agreement tests check
# rounding at grazing and vertex rays as users' optimised programs round.
pytestmark = pytest.mark.xla_optimized


def test_this_module_compiles_with_full_xla_optimisation():
  assert jax.config.values["jax_disable_most_optimizations"] is False
  assert "JAX_DISABLE_MOST_OPTIMIZATIONS" not in os.environ

# ----------------------------------------------------------------------------
# Terrains and the C reference

SMALL = GridConfig(size_x=6.0, size_y=6.0)      # 151 x 151: fast C reference
FAR = 50.0                                      # > the grid diagonal: no range cut
GROUP_TERRAIN = np.array([1, 0, 0, 0, 0, 0], np.uint8)


def make_terrains(grid: GridConfig, seed: int = 0) -> dict:
  """Heights (m) of the test families on ``grid``."""
  rng = np.random.default_rng(seed)
  x, y = np.meshgrid(grid.x_coords(), grid.y_coords())
  rugged = scipy.ndimage.gaussian_filter(rng.uniform(-1, 1, grid.shape), 3.0)
  rugged *= 0.25 / np.abs(rugged).max()
  # Stairs along a diagonal heading: risers cross cells at every angle.
  s = x * math.cos(0.5) + y * math.sin(0.5)
  stairs = np.clip(np.floor((s + 2.0) / 0.3), 0, 12) * 0.13
  # Axis-aligned stairs: risers exactly on grid lines (0.12 m = 3 cells).
  stairs_x = np.clip(np.floor((x + 2.0) / 0.12), 0, 30) * 0.05
  pillars = np.zeros(grid.shape)
  for cx, cy, h in zip(rng.uniform(-2.5, 2.5, 30), rng.uniform(-2.5, 2.5, 30),
                       rng.uniform(-0.8, 1.5, 30)):
    pillars = np.where((np.abs(x - cx) < 0.2) & (np.abs(y - cy) < 0.2), h, pillars)
  cliff = np.where(np.hypot(x, y) > 1.2, -0.9, 0.0) + 0.02 * rugged
  # A 2 m wall round the outer 0.5 m (a walled arena): rays that would fly
  # off the grid hit it, as they hit walls in the evaluation scenes.
  rim = (np.abs(x) > grid.size_x / 2 - 0.5) | (np.abs(y) > grid.size_y / 2 - 0.5)
  return {name: np.clip(np.where(rim, grid.z_max, h), grid.z_min,
                        grid.z_max).astype(np.float32)
          for name, h in dict(rugged=rugged, stairs=stairs, stairs_x=stairs_x, pillars=pillars,
                              cliff=cliff).items()}


def reference(grid: GridConfig, heights: np.ndarray, origins: np.ndarray,
              directions: np.ndarray) -> np.ndarray:
  """mj_ray against the terrain geom only (inf for a miss)."""
  model = robot.build_model(grid, heights=heights)
  data = mujoco.MjData(model)
  mujoco.mj_forward(model, data)
  geomid = np.zeros(1, np.int32)
  out = np.array([mujoco.mj_ray(model, data, o, d, GROUP_TERRAIN, 1, -1, geomid)
                  for o, d in zip(origins.astype(np.float64), directions.astype(np.float64))])
  return np.where(out < 0, np.inf, out)


def rot_z(yaw):
  c, s = math.cos(yaw), math.sin(yaw)
  return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_x(a):
  c, s = math.cos(a), math.sin(a)
  return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
  c, s = math.cos(a), math.sin(a)
  return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def pattern_rays(grid, heights, rng, poses, mirror_down):
  """Default LiDAR pattern from random poses 0.3-0.6 m above the terrain.

  With ``mirror_down`` the upward rays are reflected downwards (same angles),
  so that nearly all of them hit; otherwise the true pattern.
  """
  cfg = lidar.DEFAULT
  origins, dirs = [], []
  reach = grid.size_x / 2 - 1.0
  for _ in range(poses):
    x, y = rng.uniform(-reach, reach, 2)
    ground = float(height_at(grid, jnp.asarray(heights), x, y))
    o = np.array([x, y, ground + rng.uniform(0.3, 0.6)])
    rot = rot_z(rng.uniform(0, 2 * math.pi)) @ rot_y(rng.uniform(-0.3, 0.3)) @ rot_x(
        rng.uniform(-0.3, 0.3))
    d = cfg.sensor_directions() @ rot.T
    if mirror_down:
      d[:, 2] = -np.abs(d[:, 2])
    origins.append(np.broadcast_to(o, d.shape))
    dirs.append(d)
  return np.concatenate(origins), np.concatenate(dirs)


def targeted_rays(grid, heights, name, rng):
  """Hand-made hard cases for one terrain: (origins, directions, labels)."""
  hx = grid.size_x / 2
  cases = []

  def add(label, o, d):
    o = np.atleast_2d(np.asarray(o, float))
    d = np.atleast_2d(np.asarray(d, float))
    o, d = np.broadcast_arrays(o, d)
    cases.append((label, o, d / np.linalg.norm(d, axis=1, keepdims=True)))

  n = 200
  # Grazing: nearly horizontal rays, 0.01-1 deg down, from 0.05-0.4 m up.
  xy = rng.uniform(-hx + 0.5, hx - 0.5, (n, 2))
  ground = np.asarray(height_at(grid, jnp.asarray(heights), xy[:, 0], xy[:, 1]))
  elev = -np.deg2rad(10 ** rng.uniform(-2, 0, n))
  yaw = rng.uniform(0, 2 * math.pi, n)
  add("grazing", np.c_[xy, ground + rng.uniform(0.05, 0.4, n)],
      np.c_[np.cos(elev) * np.cos(yaw), np.cos(elev) * np.sin(yaw), np.sin(elev)])
  # Horizontal rays 0.1 mm above a vertex (0.1 mm above flat treads and
  # plateaus: nearly coplanar), along the axes and the cell diagonal.
  idx = rng.integers(22, grid.nrow - 22, (n, 2))      # clear of the rim
  vx, vy = grid.x_coords()[idx[:, 1]], grid.y_coords()[idx[:, 0]]
  vz = heights[idx[:, 0], idx[:, 1]]
  angles = rng.choice([0, 0.5, 1, 1.5, 0.25, 0.75], n) * math.pi
  add("horizontal at vertex height", np.c_[vx, vy, vz + 1e-4],
      np.c_[np.cos(angles), np.sin(angles), np.zeros(n)])
  # Rays straight through vertices and along grid lines, from above.
  slant = np.c_[np.cos(angles), np.sin(angles), -np.ones(n)]
  add("through vertices", np.c_[vx, vy, vz] - 0.5 * slant, slant)
  add("vertical", np.c_[vx, vy, vz + 0.4], [0, 0, -1.0])
  add("vertical off-vertex", np.c_[vx + 0.013, vy + 0.027, vz + 0.4], [0, 0, -1.0])
  # Side walls: from outside the grid, at heights below and above the edge.
  side = rng.integers(0, 4, n)
  along = rng.uniform(-hx + 0.1, hx - 0.1, n)
  start = np.where(side[:, None] == 0, np.c_[np.full(n, -hx - 1.0), along],
                   np.where(side[:, None] == 1, np.c_[np.full(n, hx + 1.0), along],
                            np.where(side[:, None] == 2, np.c_[along, np.full(n, -hx - 1.0)],
                                     np.c_[along, np.full(n, hx + 1.0)])))
  inward = -np.sign(start) * (np.abs(start) > hx)
  add("into side walls", np.c_[start, rng.uniform(grid.z_min - grid.base - 0.1, 0.8, n)],
      np.c_[inward + rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-0.3, 0.1, n)])
  # From below the base, and down onto the edges and corners.
  add("from below", np.c_[rng.uniform(-hx - 0.2, hx + 0.2, (n, 2)), np.full(n, grid.z_min - 1.0)],
      np.c_[rng.uniform(-0.5, 0.5, (n, 2)), np.ones(n)])
  edge = np.c_[rng.choice([-hx, hx], n) + rng.uniform(-0.05, 0.05, n), rng.uniform(-hx, hx, n)]
  add("onto the edges", np.c_[edge, np.full(n, 2.5)],
      np.c_[rng.uniform(-0.6, 0.6, (n, 2)), -np.ones(n)])
  if name.startswith("stairs"):
    # Horizontal and slightly tilted rays into the risers, at and near the
    # step noses.
    s_dir = np.array([math.cos(0.5), math.sin(0.5)]) if name == "stairs" else np.array([1.0, 0])
    base = rng.uniform(-1.5, 1.0, (n, 1)) * s_dir + rng.uniform(-1, 1, (n, 1)) * s_dir[::-1] * [1, -1]
    ground = np.asarray(height_at(grid, jnp.asarray(heights), base[:, 0], base[:, 1]))
    rise = 0.13 if name == "stairs" else 0.05
    dz = rng.choice([1e-4, 1e-3, rise - 1e-4, rise + 1e-4, rise / 2], n)
    tilt = rng.uniform(-0.05, 0.05, n)
    add("stair risers", np.c_[base, ground + dz],
        np.c_[np.tile(s_dir, (n, 1)) + rng.uniform(-0.3, 0.3, (n, 2)), tilt])
  labels = np.concatenate([[label] * len(o) for label, o, _ in cases])
  return (np.concatenate([o for _, o, _ in cases]), np.concatenate([d for _, _, d in cases]),
          labels)


def explained_by_rounding(grid, heights, origin, direction, ours, tries=16, shift=2e-6):
  """Whether mj_ray gives our answer for the same ray moved by <= ``shift`` m.

  float32 places a ray to ~1e-7 m; rays through a vertex or a ridge, or
  along the grid line they graze, change answer under such shifts (and
  mj_ray in double misses hits on a grid line the ray runs along: both
  triangles of the edge reject the point, see the module doc).
  """
  rng = np.random.default_rng(0)
  moved = origin + rng.uniform(-shift, shift, (tries, 3))
  ref = reference(grid, heights, moved, np.broadcast_to(direction, moved.shape))
  return bool(np.any(~compare(np.full(tries, ours), ref)))


def compare(ours, ref, tol=1e-3):
  """Mask of rays where hit/miss or the distance (within ``tol``) disagree."""
  ours, ref = np.asarray(ours, np.float64), np.asarray(ref, np.float64)
  both = np.isfinite(ours) & np.isfinite(ref)
  return (np.isfinite(ours) != np.isfinite(ref)) | (both & (np.abs(ours - np.where(both, ref, 0))
                                                            > tol))


# ----------------------------------------------------------------------------
# Fixtures: one compile of each caster


@pytest.fixture(scope="module")
def agreement_data():
  """Rays and mj_ray answers on every test terrain, padded to one shape."""
  rng = np.random.default_rng(1)
  terrains = make_terrains(SMALL)
  sets = {}
  for name, heights in terrains.items():
    down = pattern_rays(SMALL, heights, rng, 10, mirror_down=True)
    raw = pattern_rays(SMALL, heights, rng, 4, mirror_down=False)
    o_t, d_t, labels = targeted_rays(SMALL, heights, name, rng)
    origins = np.concatenate([down[0], raw[0], o_t])
    dirs = np.concatenate([down[1], raw[1], d_t])
    kinds = np.concatenate([["pattern (mirrored down)"] * len(down[0]),
                            ["pattern"] * len(raw[0]), labels])
    sets[name] = (origins, dirs, kinds, reference(SMALL, heights, origins, dirs))
  width = max(len(v[0]) for v in sets.values())

  def pad(a, value):
    return np.concatenate([a, np.broadcast_to(value, (width - len(a),) + a.shape[1:])])
  names = list(sets)
  origins = np.stack([pad(sets[n][0], np.array([0.0, 0.0, 5.0])) for n in names])
  dirs = np.stack([pad(sets[n][1], np.array([0.0, 0.0, 1.0])) for n in names])
  refs = np.stack([pad(sets[n][3], np.inf) for n in names])
  kinds = np.stack([pad(sets[n][2].astype(object), "padding") for n in names])
  hfield = jnp.stack([encode(SMALL, jnp.asarray(terrains[n])) for n in names])
  return dict(names=names, terrains=terrains, origins=origins, dirs=dirs, refs=refs, kinds=kinds,
              hfield=hfield)


@pytest.fixture(scope="module")
def cast_fn():
  """The batched cast on SMALL, compiled once for the agreement shapes."""
  return jax.jit(lambda t, o, d: lidar.raycast_heightfield_batch_stats(t, SMALL, o, d, FAR))


@pytest.fixture(scope="module")
def batch_cast(agreement_data, cast_fn):
  return cast_fn(agreement_data["hfield"], agreement_data["origins"], agreement_data["dirs"])


# ----------------------------------------------------------------------------
# Heightfield ray cast vs mj_ray


def test_matches_mj_ray_on_every_terrain(agreement_data, batch_cast):
  dist, rounds = (np.asarray(x) for x in batch_cast)
  kinds, refs = agreement_data["kinds"], agreement_data["refs"]
  real = kinds != "padding"
  bad = compare(dist, refs) & real
  lines = []
  for e, name in enumerate(agreement_data["names"]):
    for kind in sorted(set(kinds[e][real[e]])):
      sel = kinds[e] == kind
      lines.append(f"{name:9s} {kind:28s} rays {sel.sum():6d} hits "
                   f"{np.isfinite(refs[e][sel]).mean():6.1%} disagree {bad[e][sel].sum()}")
  print("\n".join(lines))
  print(f"max rounds {rounds.max()}, continued {(rounds[real] > 1).mean():.2%}")
  for e, i in zip(*np.nonzero(bad)):
    print("disagree:", agreement_data["names"][e], kinds[e, i], agreement_data["origins"][e, i],
          agreement_data["dirs"][e, i], "mj_ray", refs[e, i], "ours", dist[e, i])
  agree = 1.0 - bad[real].mean()
  print(f"agreement {agree:.5f} over {real.sum()} rays ({bad.sum()} disagree)")
  assert agree >= 0.999, f"agreement {agree:.5f} < 0.999 ({bad.sum()} rays)"
  # The realistic rays (the LiDAR pattern) on every terrain on its own, too.
  for e in range(len(agreement_data["names"])):
    sel = np.char.startswith(kinds[e].astype(str), "pattern")
    assert 1.0 - bad[e][sel].mean() >= 0.999
  # The rest is explained: each is a ray whose answer flips under a shift of
  # 2 micrometres (float32 resolution at these coordinates is ~0.2 um).
  for e, i in zip(*np.nonzero(bad)):
    name = agreement_data["names"][e]
    assert explained_by_rounding(SMALL, agreement_data["terrains"][name],
                                 agreement_data["origins"][e, i], agreement_data["dirs"][e, i],
                                 dist[e, i]), (name, kinds[e, i], i)
  # Within 1 mm means much tighter in practice (float32 vs double).
  both = np.isfinite(dist) & np.isfinite(refs) & real
  assert np.percentile(np.abs(dist[both] - refs[both]), 99) < 1e-4


def test_matches_mj_ray_on_every_terrain_family(agreement_data, cast_fn):
  """The terrain module's families (hardest difficulty) on the same grid, through
  the same compiled cast: LiDAR-pattern rays from the task's start pose and
  from random poses (mirrored down), against mj_ray."""
  cfg = terrain_lib.TerrainConfig(grid=SMALL, d0=terrain_lib.Bounds(1.0, 2.5))
  rng = np.random.default_rng(5)
  width = agreement_data["origins"].shape[1]
  names, heights, origins, dirs, refs = [], [], [], [], []
  for fid, name in enumerate(terrain_lib.FAMILIES):
    task = jax.device_get(terrain_lib.sample_task_of_family_jit(
        jax.random.PRNGKey(fid), jnp.int32(fid), cfg, jnp.float32(1.0)))
    h = np.asarray(task.heights, np.float32)
    start = np.asarray(task.start)
    d_start = lidar.DEFAULT.sensor_directions() @ rot_z(float(task.yaw)).T
    o_start = np.broadcast_to(start + [0.22 * math.cos(task.yaw), 0.22 * math.sin(task.yaw), 0.14],
                              d_start.shape)
    o_rand, d_rand = pattern_rays(SMALL, h, rng, 6, mirror_down=True)
    o = np.concatenate([o_start, o_rand])[:width]
    d = np.concatenate([d_start, d_rand])[:width]
    real = len(o)
    names.append(name)
    heights.append(h)
    origins.append(np.concatenate([o, np.broadcast_to([0.0, 0.0, 5.0], (width - len(o), 3))]))
    dirs.append(np.concatenate([d, np.broadcast_to([0.0, 0.0, 1.0], (width - len(d), 3))]))
    refs.append(np.concatenate([reference(SMALL, h, o, d), np.full(width - len(o), np.inf)]))
  batch = agreement_data["hfield"].shape[0]
  bad_total, rays_total = 0, 0
  for start in range(0, len(names), batch):
    group = list(range(start, min(start + batch, len(names))))
    pad = group + [group[-1]] * (batch - len(group))
    hf = jnp.stack([encode(SMALL, jnp.asarray(heights[i])) for i in pad])
    # The module's compiled cast: same shapes, same grid.
    dist = np.asarray(cast_fn(hf, np.stack([origins[i] for i in pad]),
                              np.stack([dirs[i] for i in pad]))[0])
    for row, i in enumerate(group):
      bad = compare(dist[row], refs[i])[:real]
      print(f"{names[i]:16s} rays {real} hits {np.isfinite(refs[i][:real]).mean():6.1%} "
            f"disagree {bad.sum()}")
      for j in np.nonzero(bad)[0]:
        assert explained_by_rounding(SMALL, heights[i], origins[i][j], dirs[i][j], dist[row, j]), \
            (names[i], j)
      bad_total += bad.sum()
      rays_total += len(bad)
  assert 1.0 - bad_total / rays_total >= 0.999


def test_lidar_pattern_rays_mostly_hit(agreement_data):
  kinds, refs = agreement_data["kinds"], agreement_data["refs"]
  for e, name in enumerate(agreement_data["names"]):
    sel = kinds[e] == "pattern (mirrored down)"
    assert sel.sum() >= 5000
    assert np.isfinite(refs[e][sel]).mean() >= 0.90, name


def test_per_env_vmap_equals_batch(agreement_data, batch_cast):
  """The vmappable single-terrain cast gives the batch cast's numbers."""
  sub = slice(0, 2048)   # the mirrored-pattern rays of every terrain
  fn = jax.jit(jax.vmap(lambda t, o, d: lidar.raycast_heightfield(t, SMALL, o, d, FAR)))
  per_env = np.asarray(fn(agreement_data["hfield"], agreement_data["origins"][:, sub],
                          agreement_data["dirs"][:, sub]))
  batch = np.asarray(batch_cast[0])[:, sub]
  np.testing.assert_array_equal(np.isfinite(per_env), np.isfinite(batch))
  # The same arithmetic per ray, compiled into other fusions (the batch's
  # compacted round 1): float32 rounding alone, a few ulps at these distances.
  np.testing.assert_allclose(per_env[np.isfinite(batch)], batch[np.isfinite(batch)], atol=1e-5)


def test_tiny_buffers_and_heights_input_give_the_same_answers(agreement_data, batch_cast):
  """Overflowing every continuation buffer, and heights instead of hfield data,
  change nothing: exactness does not depend on the speed knobs. The
  overflow loop's buffer is shrunk too, so it must gather the leftovers
  several times over; each ray still takes the rounds it takes anyway."""
  heights = jnp.stack([jnp.asarray(agreement_data["terrains"][n]) for n in agreement_data["names"]])
  sub = slice(0, 1024)
  fn = jax.jit(lambda t, o, d: lidar.raycast_heightfield_batch_stats(
      t, SMALL, o, d, FAR, schedule=((1e-4, 1), (1e-4, None)), overflow_share=0.02))
  out, rounds = (np.asarray(x) for x in fn(heights, agreement_data["origins"][:, sub],
                                           agreement_data["dirs"][:, sub]))
  ref, ref_rounds = (np.asarray(x)[:, sub] for x in batch_cast)
  assert not compare(out, ref, tol=1e-5).any()
  np.testing.assert_array_equal(rounds, ref_rounds)
  # The buffers hold one ray each; the overflow buffer ceil(2% of the rays):
  # more leftovers than three of those, so the loop ran at least three times.
  assert (rounds > 1).sum() - 2 > 3 * math.ceil(0.02 * rounds.size)
  for bad in (0.0, 1.5):
    with pytest.raises(ValueError, match=f"overflow_share={bad} is invalid"):
      lidar.raycast_heightfield_batch_stats(heights, SMALL, agreement_data["origins"][:, :4],
                                            agreement_data["dirs"][:, :4], FAR,
                                            overflow_share=bad)


def test_batches_past_int32_indices_are_cast_in_groups(agreement_data, batch_cast, monkeypatch):
  """The flat batched cast indexes every env's heights with int32: past 2**31
  entries (301 x 301 grids: 23,704 envs) it casts equal groups of envs one
  after the other, the last one overlapping the one before when the count
  has no fitting divisor. With the limit lowered to a few terrains here, the
  groups give the one-batch answers and round counts."""
  cells = SMALL.nrow * SMALL.ncol
  num_envs = agreement_data["hfield"].shape[0]
  assert lidar.max_envs_per_cast(lidar.GridConfig()) == 23698   # 301 x 301, with the margin
  monkeypatch.setattr(lidar, "_INDEX_LIMIT", 6 * cells)   # 2 envs per cast
  assert lidar.max_envs_per_cast(SMALL) == 2 and num_envs == 5
  assert lidar.group_layout(5, 2) == (3, 2)   # envs 0-1, 2-3, 3-4: not five groups of one
  assert lidar.group_layout(23719, 23698) == (2, 11860)   # a prime count
  assert lidar.group_layout(8, 4) == (2, 4) and lidar.group_layout(4, 4) == (1, 4)
  grouped = []
  real = lidar._grouped_cast
  monkeypatch.setattr(lidar, "_grouped_cast", lambda *a: grouped.append(1) or real(*a))
  sub = slice(0, 1024)
  o, d = agreement_data["origins"][:, sub], agreement_data["dirs"][:, sub]
  fn = jax.jit(lambda t, oo, dd: lidar.raycast_heightfield_batch_stats(t, SMALL, oo, dd, FAR))
  dist, rounds = (np.asarray(x) for x in fn(agreement_data["hfield"], o, d))
  assert grouped == [1]
  ref_d, ref_r = (np.asarray(x)[:, sub] for x in batch_cast)
  assert not compare(dist, ref_d, tol=1e-5).any()
  np.testing.assert_array_equal(rounds, ref_r)


def test_compacted_first_round_changes_nothing(agreement_data, batch_cast):
  """Round 1's compacted window (the default, on a partly filled buffer), its
  fallback when the buffer is too small (``first_share`` tiny: the
  uncompacted branch runs), a buffer that holds every ray (the compacted
  branch always runs) and no compaction at all give the same hits and round
  counts. One batch for all four (four compiles): 1024 rays of the
  agreement set and as many pointing straight up, which have no candidate."""
  sub = slice(0, 1024)
  o, d = agreement_data["origins"][:, sub], agreement_data["dirs"][:, sub]
  ref_d, ref_r = (np.asarray(x)[:, sub] for x in batch_cast)
  assert lidar.BATCH_FIRST_SHARE is not None
  up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), d.shape)
  o2 = np.concatenate([o, o + np.array([0.0, 0.0, 3.0])], axis=1)
  d2 = np.concatenate([d, up], axis=1)
  # the default share's buffer is partly filled: the candidates fit in it
  share_needed = np.asarray(lidar.first_window_rays(agreement_data["hfield"], SMALL, o2, d2,
                                                    FAR)).mean()
  assert 0 < share_needed <= lidar.BATCH_FIRST_SHARE
  assert share_needed > 1e-3   # so first_share=1e-3's buffer overflows: the fallback runs
  outs = {}
  for share in (None, 1e-3, 1.0, lidar.BATCH_FIRST_SHARE):
    fn = jax.jit(lambda t, oo, dd, fs=share: lidar.raycast_heightfield_batch_stats(
        t, SMALL, oo, dd, FAR, first_share=fs))
    outs[share] = dist, rounds = tuple(np.asarray(x) for x in fn(agreement_data["hfield"], o2, d2))
    assert not compare(dist[:, :1024], ref_d, tol=1e-5).any(), share
    np.testing.assert_array_equal(rounds[:, :1024], ref_r)
    assert not np.isfinite(dist[:, 1024:]).any(), share
    np.testing.assert_array_equal(rounds, outs[None][1])
  with pytest.raises(ValueError, match="first_share=0.0 is invalid"):
    lidar.raycast_heightfield_batch_stats(agreement_data["hfield"], SMALL, o[:, :4], d[:, :4],
                                          FAR, first_share=0.0)


def test_short_search_spans_give_the_same_answers(agreement_data, batch_cast):
  """A candidate search of 2 or 3 block columns a round (rays without a
  candidate resume at the span's end, often many rounds) gives the default's
  hits and distances; the whole reach (None) too. One block column, which
  could end a round where the next begins, is refused."""
  sub = slice(0, 1024)
  o, d = agreement_data["origins"][:, sub], agreement_data["dirs"][:, sub]
  ref_d, ref_r = (np.asarray(x)[:, sub] for x in batch_cast)
  for span in (2, 3, None):
    fn = jax.jit(lambda t, oo, dd, sb=span: lidar.raycast_heightfield_batch_stats(
        t, SMALL, oo, dd, FAR, search_blocks=sb))
    dist, rounds = (np.asarray(x) for x in fn(agreement_data["hfield"], o, d))
    assert not compare(dist, ref_d, tol=1e-5).any(), span
    if span is not None:   # the short spans really resumed: more rounds for some rays
      assert (rounds >= ref_r).all() and (rounds > ref_r).mean() > 0.05, span
  # The whole reach takes one search per round: no more rounds than the default.
  assert (rounds <= ref_r).all()
  for bad in (1, 0):
    with pytest.raises(ValueError, match=f"search_blocks={bad} is invalid"):
      lidar.raycast_heightfield_batch_stats(agreement_data["hfield"], SMALL, o[:, :4], d[:, :4],
                                            FAR, search_blocks=bad)


def test_first_window_rays_cover_every_hit(agreement_data, batch_cast):
  """The rays round 1 skips (no candidate block) are all misses, and there
  are some: the mask is what the compacted buffer has to hold."""
  sub = slice(0, 1024)
  o, d = agreement_data["origins"][:, sub], agreement_data["dirs"][:, sub]
  fn = jax.jit(lambda t, oo, dd: lidar.first_window_rays(t, SMALL, oo, dd, FAR))
  want = np.asarray(fn(agreement_data["hfield"], o, d))
  dist = np.asarray(batch_cast[0])[:, sub]
  assert want[np.isfinite(dist)].all()
  # Rays pointing up from above the terrain's top, or away over the edge, are out.
  up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), d.shape)
  assert not np.asarray(fn(agreement_data["hfield"], o + np.array([0.0, 0.0, 3.0]), up)).any()


def test_column_major_copy_changes_nothing(agreement_data, batch_cast):
  """``terrains_t`` (the layout for rows-major rays) gives the same distances
  and round counts, bitwise, on every terrain; a wrong shape is refused."""
  sub = slice(0, 1024)
  hfield = agreement_data["hfield"]
  fn = jax.jit(lambda t, tt, o, d: lidar.raycast_heightfield_batch_stats(
      t, SMALL, o, d, FAR, terrains_t=tt))
  dist, rounds = fn(hfield, lidar.transpose_terrains(SMALL, hfield),
                    agreement_data["origins"][:, sub], agreement_data["dirs"][:, sub])
  ref_d, ref_r = (np.asarray(x)[:, sub] for x in batch_cast)
  # Some rays of each major axis are in the comparison.
  d = agreement_data["dirs"][:, sub]
  assert (np.abs(d[..., 0]) >= np.abs(d[..., 1])).any() and (np.abs(d[..., 0]) < np.abs(d[..., 1])).any()
  np.testing.assert_array_equal(np.asarray(dist), ref_d)
  np.testing.assert_array_equal(np.asarray(rounds), ref_r)
  # Vertex (r, c) of terrain e is entry c * nrow + r of its copy.
  t = np.asarray(lidar.transpose_terrains(SMALL, hfield))
  r, c = 3, 5
  assert t[1, c * SMALL.nrow + r] == np.asarray(hfield)[1, r * SMALL.ncol + c]
  with pytest.raises(ValueError, match="terrains_t"):
    lidar.raycast_heightfield_batch_stats(hfield, SMALL, agreement_data["origins"][:, :4],
                                          agreement_data["dirs"][:, :4], FAR,
                                          terrains_t=hfield[:, :-1])


def test_max_range_and_direction_scaling():
  """Hits beyond max_range are misses; t scales like mj_ray's for long vectors."""
  heights = np.zeros(SMALL.shape, np.float32)
  o = np.array([[0.0, 0.0, 1.0]] * 3)
  d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -2.0], [1.0, 0.0, -0.05]])
  fn = jax.jit(lambda t, oo, dd: lidar.raycast_heightfield(t, SMALL, oo, dd, 10.0))
  out = np.asarray(fn(jnp.asarray(heights), o, d))
  assert out[0] == pytest.approx(1.0, abs=1e-6)
  assert out[1] == pytest.approx(0.5, abs=1e-6)      # mj_ray's t for |vec| = 2
  ref = reference(SMALL, heights, o, d)
  assert ref[2] > 10.0 and not np.isfinite(out[2])   # 20 m away: beyond 10 m
  np.testing.assert_allclose(out[:2], ref[:2], atol=1e-6)


def test_rays_on_the_far_grid_edges_meet_the_surface():
  """A ray lying exactly on the grid's last row or column (vertical at
  y = +size_y / 2, slanted along x = +size_x / 2) is in the last cell: it
  meets the surface, not the base below it (as on the near edges)."""
  grid = GridConfig(size_x=2.0, size_y=1.6)
  rng = np.random.default_rng(1)
  h = scipy.ndimage.gaussian_filter(rng.uniform(-1, 1, grid.shape), 2.0)
  h = (h * 0.4 / np.abs(h).max()).astype(np.float32)
  hx, hy = grid.size_x / 2, grid.size_y / 2
  n = 24
  along_x = rng.uniform(-hx, hx, n)
  along_y = rng.uniform(-hy, hy, n)
  origins = np.concatenate([np.c_[along_x, np.full(n, s * hy), np.full(n, 1.5)] for s in (-1, 1)]
                           + [np.c_[np.full(n, s * hx), along_y, np.full(n, 1.5)] for s in (-1, 1)])
  down = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
  fn = jax.jit(lambda t, o, d: lidar.raycast_heightfield(t, grid, o, d, FAR))
  got = np.asarray(fn(jnp.asarray(h), origins, down))
  truth = 1.5 - np.asarray(height_at(grid, jnp.asarray(h), origins[:, 0], origins[:, 1]))
  np.testing.assert_allclose(got, truth, atol=1e-4)
  batch = jax.jit(lambda t, o, d: lidar.raycast_heightfield_batch(t, grid, o, d, FAR))
  np.testing.assert_allclose(np.asarray(batch(jnp.asarray(h)[None], origins[None], down[None]))[0],
                             truth, atol=1e-4)
  # Slanted along x = +hx, dropping 1 m over 1 m of y: the first point at or
  # below the surface, found by dense sampling of that line.
  o = np.array([hx, -hy + 0.1, 1.0])
  d = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)
  t = np.linspace(0.0, 2.0, 200001)
  p = o + t[:, None] * d
  inside = p[:, 1] <= hy
  surface = np.asarray(height_at(grid, jnp.asarray(h), p[:, 0], p[:, 1]))
  first = t[np.argmax(inside & (p[:, 2] <= surface))]
  assert float(fn(jnp.asarray(h), o[None], d[None])[0]) == pytest.approx(first, abs=2e-4)


def test_a_pyramid_of_another_block_level_is_refused():
  grid = GridConfig(size_x=2.0, size_y=2.0)
  flat = jnp.zeros(grid.shape, jnp.float32)
  level2 = lidar.build_pyramid(grid, flat, block_level=2)
  o, d = np.array([[0.0, 0.0, 0.3]]), np.array([[2.0, 0.0, -1.0]]) / math.sqrt(5.0)
  with pytest.raises(ValueError, match=r"block_level=3 .* needs 49 .*block_level=3"):
    lidar.raycast_heightfield(flat, grid, o, d, 10.0, pyramid=level2)
  with pytest.raises(ValueError, match="block_level=3"):
    lidar.raycast_heightfield_batch(flat[None], grid, o[None], d[None], 10.0,
                                    pyramids=jax.tree_util.tree_map(lambda x: x[None], level2))
  got = float(lidar.raycast_heightfield(flat, grid, o, d, 10.0, pyramid=level2, block_level=2)[0])
  assert got == pytest.approx(0.3 * math.sqrt(5.0), abs=1e-5)   # the ground 0.6 m ahead


def test_robot_is_the_tree_of_the_configured_mount_site():
  """The body tree hidden from the scan is the one carrying ``mount_site``,
  whatever the site is called; a missing site is an error, not site -1."""
  # (A material: mjx.ray indexes mat_rgba, which a model without one lacks.)
  xml = """<mujoco><asset><material name="m"/></asset><worldbody>
    <body name="robot" pos="0 0 1"><freejoint/><geom type="box" size=".2 .1 .05" material="m"/>
      <body name="arm" pos=".2 0 0"><geom type="sphere" size=".05" material="m"/></body>
      <site name="velodyne" pos="0 0 0"/></body>
    <body name="wall" pos="3 0 1"><geom type="box" size=".1 2 2" material="m"/>
      <site name="marker"/></body>
  </worldbody></mujoco>"""
  model = mujoco.MjModel.from_xml_string(xml)
  mx = mjx.put_model(model)
  cfg = lidar.LidarConfig(mount_site="velodyne", mount_pitch_deg=0.0, channels=1, azimuths=4,
                          noise_std=0.0)
  assert lidar.robot_bodies(mx, "velodyne") == (model.body("robot").id, model.body("arm").id)
  with pytest.raises(ValueError, match="mount_site='lidar'"):
    lidar.robot_bodies(mx)          # the default site name: not in this model
  data = mjx.kinematics(mx, mjx.make_data(mx))
  grid = GridConfig(size_x=2.0, size_y=2.0)
  out = np.asarray(lidar.ranges(cfg, grid, mx, data, jnp.zeros(grid.nrow * grid.ncol)))
  # Azimuth 0 sees the wall 2.9 m ahead; the robot's own box and arm are never hit.
  assert out[0] == pytest.approx(2.9, abs=1e-4) and not np.isfinite(out[1:]).any(), out


# ----------------------------------------------------------------------------
# The robot, obstacles and the default mount (default grid, MJX)


@pytest.fixture(scope="module")
def robot_env():
  grid = GridConfig()
  model = robot.build_model(grid, variant="eval", num_obstacles=2)
  mx = robot.put_model(model)
  kinematics = jax.jit(lambda qpos, mocap: mjx.kinematics(
      mx, mjx.make_data(mx).replace(qpos=qpos, mocap_pos=mocap)))
  cast = jax.jit(lambda d, h: lidar.ranges(lidar.DEFAULT, grid, mx, d, h))
  parked = np.asarray(model.body_pos[model.body_mocapid >= 0])
  return dict(grid=grid, model=model, mx=mx, kinematics=kinematics, cast=cast, parked=parked)


def standing(env, x=0.0, y=0.0, yaw=0.0, heights=None, mocap=None, pose=robot.STANDING_POSE):
  grid = env["grid"]
  ground = 0.0 if heights is None else float(height_at(grid, jnp.asarray(heights), x, y))
  qpos = robot.standing_qpos(x, y, ground + robot.NOMINAL_HEIGHT, yaw, pose=pose)
  mocap = env["parked"] if mocap is None else mocap
  return env["kinematics"](qpos, jnp.asarray(mocap, jnp.float32))


def c_reference(env, data, heights, groups):
  """mj_ray from the LiDAR's rays on the same state, geom groups as given."""
  model = env["model"]
  model.hfield_data[:] = np.asarray(encode(env["grid"], jnp.asarray(heights)))
  d = mujoco.MjData(model)
  d.qpos[:] = np.asarray(data.qpos)
  d.mocap_pos[:] = np.asarray(data.mocap_pos)
  mujoco.mj_forward(model, d)
  origins, dirs = lidar.sensor_rays(lidar.DEFAULT, env["mx"], data)
  geomid = np.zeros(1, np.int32)
  dist, ids = [], []
  for o, v in zip(np.asarray(origins, np.float64), np.asarray(dirs, np.float64)):
    dist.append(mujoco.mj_ray(model, d, o, v, groups, 1, -1, geomid))
    ids.append(int(geomid[0]))
  dist = np.array(dist)
  return np.where(dist < 0, np.inf, dist), np.array(ids)


def test_robot_never_sees_itself(robot_env):
  grid = robot_env["grid"]
  flat = np.zeros(grid.shape, np.float32)
  rng = np.random.default_rng(3)
  every_group = np.ones(6, np.uint8)
  robot_geoms = set(np.nonzero(np.isin(robot_env["model"].geom_bodyid,
                                       lidar.robot_bodies(robot_env["mx"])))[0])
  self_hits = 0
  for trial in range(3):
    pose = robot.STANDING_POSE + (0 if trial == 0 else rng.uniform(-0.4, 0.4, 12).astype(np.float32))
    data = standing(robot_env, yaw=trial, pose=pose)
    ours = np.asarray(robot_env["cast"](data, encode(grid, jnp.asarray(flat))))
    terrain_only, _ = c_reference(robot_env, data, flat, GROUP_TERRAIN)
    everything, ids = c_reference(robot_env, data, flat, every_group)
    assert not compare(ours, np.where(terrain_only <= 10.0, terrain_only, np.inf)).any()
    self_hits += sum(i in robot_geoms for i in ids)
  # The test means something: without the exclusion, rays would hit the robot.
  assert self_hits > 0


def test_default_mount_sees_ground_ahead_of_the_toes(robot_env):
  grid = robot_env["grid"]
  flat = np.zeros(grid.shape, np.float32)
  data = standing(robot_env)
  dist = np.asarray(robot_env["cast"](data, encode(grid, jnp.asarray(flat))))
  origins, dirs = (np.asarray(x) for x in lidar.sensor_rays(lidar.DEFAULT, robot_env["mx"], data))
  toe_x = float(np.max(np.asarray(robot.foot_positions(data))[:2, 0]))
  hit = np.isfinite(dist)
  points = origins + dirs * np.where(hit, dist, 0)[:, None]
  assert np.all(np.abs(points[hit, 2]) < 1e-4)                    # flat ground at z = 0
  ahead = points[:, 0] - toe_x
  forward = np.arange(lidar.DEFAULT.channels) * lidar.DEFAULT.azimuths   # azimuth 0
  assert hit[forward].all()
  assert ahead[forward].min() >= 0.3 and ahead[forward].max() <= 1.5
  assert ahead[forward].max() - ahead[forward].min() >= 0.9       # spans most of the band
  # In front of the legs (|y| <= 0.15 m) the band is sampled densely.
  front = np.sort(ahead[hit & (np.abs(points[:, 1]) <= 0.15) & (ahead >= 0.3) & (ahead <= 1.5)])
  assert np.diff(front).max() <= 0.2


@pytest.mark.parametrize("ahead", [0.5, 0.9, 1.35])
def test_a_hole_ahead_changes_the_scan(robot_env, ahead):
  grid = robot_env["grid"]
  flat = np.zeros(grid.shape, np.float32)
  data = standing(robot_env)
  toe_x = float(np.max(np.asarray(robot.foot_positions(data))[:2, 0]))
  x, y = np.meshgrid(grid.x_coords(), grid.y_coords())
  hole = np.where((np.abs(x - toe_x - ahead) <= 0.1) & (np.abs(y) <= 0.15), -0.5, 0.0)
  before = np.asarray(robot_env["cast"](data, encode(grid, jnp.asarray(flat))))
  after = np.asarray(robot_env["cast"](data, encode(grid, jnp.asarray(hole.astype(np.float32)))))
  longer = after > before + 0.05
  assert longer.sum() >= 1
  assert np.all(after >= before - 1e-4)                            # a hole only lengthens rays


def test_moving_capsule_is_hit_at_the_analytic_distance(robot_env):
  grid = robot_env["grid"]
  flat = np.zeros(grid.shape, np.float32)
  mx = robot_env["mx"]
  sensor_z = 0.0 + robot.NOMINAL_HEIGHT + 0.13
  radius, half = 0.25, 0.6
  origin = jnp.array([[0.22, 0.0, sensor_z]])
  for cx, cy in ((1.3, 0.0), (1.0, 0.9), (0.2, -1.6)):   # where the pitched scan sees it
    mocap = robot_env["parked"].copy()
    mocap[0] = (cx, cy, 0.0)       # geom sits 0.85 m above the body: z 0..1.7 m
    data = standing(robot_env, mocap=mocap)
    towards = np.array([cx - 0.22, cy, 0.0])
    towards /= np.linalg.norm(towards)
    got = float(jax.jit(lambda d, o, v: lidar.raycast_geoms(mx, d, o, v))(
        data, origin, jnp.asarray(towards[None], jnp.float32))[0])
    assert got == pytest.approx(math.hypot(cx - 0.22, cy) - radius, abs=1e-4)
    # The whole scan: the nearer of capsule and ground, as mj_ray sees it.
    ours = np.asarray(robot_env["cast"](data, encode(grid, jnp.asarray(flat))))
    ref, ids = c_reference(robot_env, data, flat, np.array([1, 0, 1, 0, 0, 0], np.uint8))
    ref = np.where(ref <= 10.0, ref, np.inf)
    assert not compare(ours, ref).any()
    capsule = mujoco.mj_name2id(robot_env["model"], mujoco.mjtObj.mjOBJ_GEOM, "obstacle0")
    assert (ids == capsule).sum() >= 3


# ----------------------------------------------------------------------------
# Scan output, noise, refresh


def test_scan_shape_range_misses_and_determinism(robot_env):
  grid = robot_env["grid"]
  cfg = lidar.DEFAULT
  data = standing(robot_env)
  hfield = encode(grid, jnp.zeros(grid.shape))
  dist = robot_env["cast"](data, hfield)
  norm = jax.jit(lambda d, k: lidar.normalize_ranges(cfg, d, k))
  a = np.asarray(norm(dist, jax.random.PRNGKey(0)))
  b = np.asarray(norm(dist, jax.random.PRNGKey(0)))
  c = np.asarray(norm(dist, jax.random.PRNGKey(1)))
  assert a.shape == (cfg.num_rays,) == (cfg.observation_size,)
  assert a.dtype == np.float32
  assert np.all((a >= 0) & (a <= 1))
  miss = ~np.isfinite(np.asarray(dist))
  assert miss.any() and np.all(a[miss] == 1.0)
  np.testing.assert_array_equal(a, b)
  assert np.any(a != c)
  # The same numbers through the per-env scan and the batched scan.
  one = jax.jit(lambda d, h, k: lidar.scan(cfg, grid, robot_env["mx"], d, h, k))
  np.testing.assert_allclose(np.asarray(one(data, hfield, jax.random.PRNGKey(0))), a, atol=1e-6)
  # Row e of the batched scan (the env's) is env e's scan with keys[e]: two
  # envs on different terrains and poses, each with its own key.
  step = np.zeros(grid.shape, np.float32)
  step[:, grid.ncol // 2 + 10:] = 0.3
  hfields = jnp.stack([hfield, encode(grid, jnp.asarray(step))])
  datas = [data, standing(robot_env, x=0.3, yaw=0.5)]
  both = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *datas)
  keys = jax.random.split(jax.random.PRNGKey(5), 2)
  batch = np.asarray(jax.jit(lambda d, h, k: lidar.scan_batch(cfg, grid, robot_env["mx"], d, h, k))(
      both, hfields, keys))
  for e in range(2):
    np.testing.assert_allclose(batch[e], np.asarray(one(datas[e], hfields[e], keys[e])), atol=1e-6)
  assert np.any(batch[0] != batch[1])


def test_noise_statistics():
  cfg = dataclasses.replace(lidar.DEFAULT, noise_std=0.05)
  n = 200_000
  true = jnp.full((n,), 4.0)
  out = np.asarray(lidar.normalize_ranges(cfg, true, jax.random.PRNGKey(7))) * cfg.max_range
  err = out - 4.0
  assert abs(err.mean()) < 4 * 0.05 / math.sqrt(n)
  assert err.std() == pytest.approx(0.05, rel=0.02)
  # Near zero range the noise is clipped at 0, and misses stay exactly 1.
  near = np.asarray(lidar.normalize_ranges(cfg, jnp.full((1000,), 0.01), jax.random.PRNGKey(8)))
  assert near.min() == 0.0
  miss = np.asarray(lidar.normalize_ranges(cfg, jnp.full((1000,), jnp.inf), jax.random.PRNGKey(9)))
  assert np.all(miss == 1.0)
  quiet = dataclasses.replace(cfg, noise_std=0.0)
  exact = np.asarray(lidar.normalize_ranges(quiet, jnp.array([0.0, 2.5, 10.0, 12.0]),
                                            jax.random.PRNGKey(0)))
  np.testing.assert_allclose(exact, [0.0, 0.25, 1.0, 1.0])


def test_refresh_holds_scans_and_keeps_history():
  cfg = dataclasses.replace(lidar.DEFAULT, refresh_interval=3, history_len=2, azimuths=2,
                            channels=1)
  envs = 4

  @jax.jit
  def run(state, steps):
    def body(st, t):
      # The "scan" is the step number, so held and fresh scans are told apart.
      st = lidar.update(cfg, st, lambda: jnp.full((envs, cfg.num_rays), t, jnp.float32))
      return st, lidar.observation(cfg, st)
    return jax.lax.scan(body, state, steps)

  state = lidar.init_state(cfg, -jnp.ones((envs, cfg.num_rays)))
  assert lidar.observation(cfg, state).shape == (envs, cfg.observation_size)
  state, obs = run(state, jnp.arange(1, 8, dtype=jnp.float32))
  newest, older = np.asarray(obs[:, 0, 0]), np.asarray(obs[:, 0, cfg.num_rays])
  # New scans at steps 3 and 6 (every 3rd update), held in between.
  np.testing.assert_array_equal(newest, [-1, -1, 3, 3, 3, 6, 6])
  np.testing.assert_array_equal(older, [-1, -1, -1, -1, -1, 3, 3])
  assert np.all(np.asarray(state.tick) == 7)
  # An episode reset refills the history and keeps the clock (phase lock).
  reset = lidar.reset_state(cfg, state, jnp.full((envs, cfg.num_rays), 42.0))
  assert np.all(np.asarray(reset.history) == 42.0)
  np.testing.assert_array_equal(np.asarray(reset.tick), np.asarray(state.tick))
  np.testing.assert_array_equal(np.asarray(lidar.refresh_due(cfg, reset)), [False] * envs)


def test_full_resolution_preset_runs():
  cfg = lidar.preset("full")
  assert (cfg.channels, cfg.azimuths, cfg.num_rays) == (16, 1800, 28800)
  heights = make_terrains(SMALL)["stairs"]
  dirs = cfg.sensor_directions()
  origin = np.array([0.0, 0.0, float(height_at(SMALL, jnp.asarray(heights), 0.0, 0.0)) + 0.56])
  out = np.asarray(jax.jit(lambda t, o, d: lidar.raycast_heightfield(t, SMALL, o, d, 10.0))(
      jnp.asarray(heights), np.broadcast_to(origin, dirs.shape), dirs))
  assert out.shape == (28800,)
  ref = reference(SMALL, heights, np.broadcast_to(origin, dirs.shape)[::97], dirs[::97])
  assert not compare(out[::97], np.where(ref <= 10.0, ref, np.inf)).any()
  assert np.isfinite(out).mean() > 0.3


# ----------------------------------------------------------------------------
# Configuration


@pytest.mark.parametrize("field, value", [
    ("channels", 0), ("channels", 2.5), ("vertical_fov_deg", 181.0), ("vertical_fov_deg", -1.0),
    ("azimuths", 0), ("max_range", -1.0), ("max_range", 0.0), ("noise_std", -0.01),
    ("noise_std", float("nan")), ("mount_pitch_deg", 95.0), ("refresh_interval", 0),
    ("history_len", 0), ("mount_offset", (0.0, 0.0)), ("mount_site", ""),
])
def test_bad_config_raises_naming_the_field(field, value):
  with pytest.raises(ValueError) as err:
    lidar.LidarConfig(**{field: value})
  assert field in str(err.value) and repr(value) in str(err.value)


def test_default_config_and_presets():
  cfg = lidar.DEFAULT
  assert (cfg.channels, cfg.vertical_fov_deg, cfg.azimuths) == (16, 30.0, 32)
  np.testing.assert_allclose(cfg.elevations_deg(), np.arange(-15, 16, 2))
  dirs = cfg.sensor_directions()
  np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
  # Azimuth 0 of the lowest channel points 15 + 36 deg below the horizon.
  assert math.degrees(math.asin(-dirs[0, 2])) == pytest.approx(15 + cfg.mount_pitch_deg)
  with pytest.raises(ValueError, match="preset"):
    lidar.preset("vlp32")
  with pytest.raises(ValueError, match="terrain shape"):
    lidar.raycast_heightfield(jnp.zeros((3, 3)), SMALL, jnp.zeros((1, 3)), jnp.ones((1, 3)))


def test_preview_cli_help_lists_every_flag(capsys):
  with pytest.raises(SystemExit) as done:
    lidar.main(["--help"])
  assert done.value.code == 0
  text = capsys.readouterr().out
  for flag in ("--preview", "--terrain", "--full", "--azimuths", "--pitch", "--noise", "--yaw",
               "--size", "--seed", "--dpi"):
    assert flag in text
