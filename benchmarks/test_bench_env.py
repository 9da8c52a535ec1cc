"""CPU benchmarks of the navigation env step, with and without fresh-task auto-reset.

    python -m pytest benchmarks/test_bench_env.py --benchmark-enable

Each round is one jitted policy step of the whole batch (the ``tiny`` preset:
6 x 6 m grid, 500 Hz physics x 5, default 16 x 32 LiDAR every 10 steps):
``plain`` is ``BatchEpisodeWrapper`` alone, ``auto_reset`` the full training
wrapper with episodes capped at 8 steps and staggered, so a batch of n has
n / 8 envs starting a new task every step (plus the pool's chunk refresh).
``extra_info`` holds env steps/s. On CPU the chunk refresh (2 task
generations + mjx.forward + a scan per step) is a fixed cost that small
batches cannot amortise; ``benchmarks/gpu_env.py`` measures the overhead at
training sizes.
"""

import jax
import jax.numpy as jnp
import pytest

from mjx_loco import env as E
from mjx_loco import lidar

EPISODE_LENGTH = 8


@pytest.fixture(scope="module")
def nav():
  return E.NavEnv(E.env_preset("tiny", lidar=lidar.LidarConfig()))


@pytest.mark.parametrize("variant", ["plain", "auto_reset"])
@pytest.mark.parametrize("num_envs", [4, 16])
def test_bench_env_step(benchmark, nav, num_envs, variant):
  wrapped = E.wrap_for_training(nav, EPISODE_LENGTH)
  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), num_envs))
  state = state.replace(info=dict(state.info, steps=jnp.arange(num_envs, dtype=jnp.int32)
                                  % EPISODE_LENGTH))
  step = jax.jit(wrapped.env.step if variant == "plain" else wrapped.step)
  action = jnp.tile(jnp.asarray(nav.stand_action()), (num_envs, 1))
  box = [jax.block_until_ready(step(state, action))]   # compile outside the timing

  def once():
    box[0] = jax.block_until_ready(step(box[0], action))
    return box[0]

  out = benchmark(once)
  assert out.reward.shape == (num_envs,)
  if benchmark.stats:
    benchmark.extra_info["env_steps_per_s"] = num_envs / benchmark.stats.stats.mean
