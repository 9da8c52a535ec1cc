"""CPU benchmarks of the LiDAR heightfield ray cast (issue 5).

    python -m pytest benchmarks/test_bench_lidar.py --benchmark-enable

Each round casts every ray of a batch of environments, each on its own
terrain of the default 301 x 301 grid (the GPU benchmark's terrain mix),
from random standing poses: the exact batched cast with its pyramids kept
(as the environment does), the same with the pyramids built inside, the
same with the candidate search over the whole reach in one round
(``search_blocks=None``, against the default ``BATCH_SEARCH_BLOCKS``), the
full-resolution 16 x 1800 scan of one environment, and the naive
200-sample march for comparison. ``extra_info`` holds rays/s. Compilation
happens before the timed rounds.
"""

import jax
import pytest

from benchmarks.gpu_lidar import benchmark_terrains, naive_march, sensor_poses
from mjx_loco import lidar
from mjx_loco.heightfield import GridConfig, encode

GRID = GridConfig()


@pytest.fixture(scope="module")
def scene():
  num_envs = 16
  heights = benchmark_terrains(GRID, jax.random.PRNGKey(0), num_envs)
  hfield = jax.jit(jax.vmap(lambda h: encode(GRID, h)))(heights)
  pyramids = jax.jit(jax.vmap(lambda h: lidar.build_pyramid(GRID, h)))(hfield)
  return dict(heights=heights, hfield=hfield, pyramids=pyramids, num_envs=num_envs)


def _rays_per_second(benchmark, fn, args, rays):
  jax.block_until_ready(fn(*args))          # compile outside the timing
  benchmark(lambda: jax.block_until_ready(fn(*args)))
  benchmark.extra_info["rays"] = rays
  if benchmark.stats:  # None in the smoke run (benchmarks disabled)
    benchmark.extra_info["rays_per_s"] = rays / benchmark.stats.stats.median


@pytest.mark.parametrize("variant", ["pyramids_kept", "pyramids_built", "whole_reach_search"])
def test_bench_lidar_batch_cast(benchmark, scene, variant):
  cfg = lidar.DEFAULT
  origins, dirs = sensor_poses(cfg, GRID, scene["heights"], jax.random.PRNGKey(1))
  if variant == "pyramids_kept":
    fn = jax.jit(lambda t, p, o, d: lidar.raycast_heightfield_batch(t, GRID, o, d, cfg.max_range, p))
    args = (scene["hfield"], scene["pyramids"], origins, dirs)
  elif variant == "whole_reach_search":   # the candidate search before BATCH_SEARCH_BLOCKS
    fn = jax.jit(lambda t, p, o, d: lidar.raycast_heightfield_batch_stats(
        t, GRID, o, d, cfg.max_range, p, search_blocks=None)[0])
    args = (scene["hfield"], scene["pyramids"], origins, dirs)
  else:
    fn = jax.jit(lambda t, o, d: lidar.raycast_heightfield_batch(t, GRID, o, d, cfg.max_range))
    args = (scene["hfield"], origins, dirs)
  _rays_per_second(benchmark, fn, args, scene["num_envs"] * cfg.num_rays)


def test_bench_lidar_full_resolution_one_env(benchmark, scene):
  cfg = lidar.FULL_RESOLUTION
  origins, dirs = sensor_poses(cfg, GRID, scene["heights"][:1], jax.random.PRNGKey(2))
  fn = jax.jit(lambda t, p, o, d: lidar.raycast_heightfield_batch(t, GRID, o, d, cfg.max_range, p))
  pyramids = jax.tree_util.tree_map(lambda x: x[:1], scene["pyramids"])
  _rays_per_second(benchmark, fn, (scene["hfield"][:1], pyramids, origins, dirs), cfg.num_rays)


def test_bench_lidar_naive_march_baseline(benchmark, scene):
  cfg = lidar.DEFAULT
  origins, dirs = sensor_poses(cfg, GRID, scene["heights"], jax.random.PRNGKey(1))
  fn = jax.jit(jax.vmap(lambda h, o, d: naive_march(GRID, h, o, d, cfg.max_range)))
  _rays_per_second(benchmark, fn, (scene["heights"], origins, dirs),
                   scene["num_envs"] * cfg.num_rays)
