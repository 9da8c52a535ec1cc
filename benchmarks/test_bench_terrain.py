"""CPU benchmarks of terrain task generation (issue 4).

    python -m pytest benchmarks/test_bench_terrain.py --benchmark-enable

Each round generates a batch of tasks on the default 301 x 301 grid at
difficulty 1: ``mixed`` is ``terrain.sample_tasks`` from the weighted family
mix (the batched lax.switch evaluates every family for every env),
``one_family`` a batch of one family picked by a traced scalar (the
environment's pool refresh: only that family runs), ``path_check`` the
feasibility check alone. ``extra_info`` holds seconds per environment.
Compilation happens before the timed rounds.
"""

import jax
import jax.numpy as jnp
import pytest

from mjx_loco import terrain

CFG = terrain.TerrainConfig()
NUM_ENVS = 8
MIXED = jax.jit(lambda k: terrain.sample_tasks(k, CFG, NUM_ENVS))
ONE_FAMILY = jax.jit(lambda k, f: terrain.sample_tasks(k, CFG, NUM_ENVS, family=f))


def _per_env(benchmark, fn, args, num_envs=NUM_ENVS):
  jax.block_until_ready(fn(*args))          # compile outside the timing
  benchmark(lambda: jax.block_until_ready(fn(*args)))
  benchmark.extra_info["num_envs"] = num_envs
  if benchmark.stats:  # None in the smoke run (benchmarks disabled)
    benchmark.extra_info["seconds_per_env"] = benchmark.stats.stats.median / num_envs


def test_bench_terrain_mixed_batch(benchmark):
  _per_env(benchmark, MIXED, (jax.random.PRNGKey(0),))


@pytest.mark.parametrize("family", ["stairs_up", "forest"])
def test_bench_terrain_one_family_batch(benchmark, family):
  _per_env(benchmark, ONE_FAMILY, (jax.random.PRNGKey(1), jnp.int32(terrain.FAMILY_ID[family])))


def test_bench_terrain_path_check(benchmark):
  tasks = MIXED(jax.random.PRNGKey(2))
  fn = jax.jit(jax.vmap(lambda h, s, t: terrain.path_check(CFG, h, s, t)))
  _per_env(benchmark, fn, (tasks.heights, tasks.start[:, :2], tasks.target[:, :2]))
