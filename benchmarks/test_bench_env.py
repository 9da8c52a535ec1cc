"""CPU benchmarks of the navigation env step, with and without fresh-task auto-reset.

    python -m pytest benchmarks/test_bench_env.py --benchmark-enable

Each round is one jitted policy step of the whole batch (the ``tiny`` preset:
6 x 6 m grid, 500 Hz physics x 5, with the default 16 x 32 LiDAR every 10
steps): ``plain`` is ``BatchEpisodeWrapper`` alone, ``auto_reset`` the full
training wrapper with episodes capped at 8 steps and staggered, so n / 8
envs start a new task every step (plus the pool's chunk refresh, 2 tasks
every 2 steps in this preset). ``extra_info`` holds env steps/s. On CPU the
chunk refresh is a fixed cost that small batches cannot amortise;
``benchmarks/gpu_env.py`` measures the overhead at training sizes. One reset
of the largest batch serves every size (four compilations; CI's smoke run
keeps the first case only: two).
"""

import jax
import jax.numpy as jnp
import pytest

from mjx_loco import env as E
from mjx_loco import lidar

EPISODE_LENGTH = 8
MAX_ENVS = 16


@pytest.fixture(scope="module")
def nav():
  return E.NavEnv(E.env_preset("tiny", lidar=lidar.LidarConfig()))


@pytest.fixture(scope="module")
def wrapped(nav):
  return E.wrap_for_training(nav, EPISODE_LENGTH)


@pytest.fixture(scope="module")
def started(wrapped):
  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), MAX_ENVS))
  return state.replace(info=dict(state.info, steps=jnp.arange(MAX_ENVS, dtype=jnp.int32)
                                 % EPISODE_LENGTH))


def _first_envs(state, n):
  """The first n environments of a batched state (the pool is shared, kept whole)."""
  pool = state.info["pool"]
  info = {k: v for k, v in state.info.items() if k != "pool"}
  cut = jax.tree_util.tree_map(
      lambda x: x[:n] if getattr(x, "ndim", 0) and x.shape[0] == MAX_ENVS else x,
      state.replace(info=info))
  return cut.replace(info=dict(cut.info, pool=pool))


# The smoke run (benchmarks disabled) keeps only the first case: the full wrapper.
@pytest.mark.parametrize("num_envs,variant", [(16, "auto_reset"), (4, "plain"), (16, "plain")])
def test_bench_env_step(benchmark, nav, wrapped, started, num_envs, variant):
  state = _first_envs(started, num_envs)
  step = jax.jit(wrapped.env.step if variant == "plain" else wrapped.step)
  action = jnp.tile(jnp.asarray(nav.stand_action()), (num_envs, 1))
  box = [jax.block_until_ready(step(state, action))]   # compile outside the timing

  def once():
    box[0] = jax.block_until_ready(step(box[0], action))
    return box[0]

  out = benchmark(once)
  assert out.reward.shape == (num_envs,)
  assert bool(jnp.isfinite(out.reward).all())
  if variant == "auto_reset":
    assert int(out.info["batch_step"]) > 0
  if benchmark.stats:
    benchmark.extra_info["env_steps_per_s"] = num_envs / benchmark.stats.stats.mean
