"""PMTG throughput on CPU: one jitted policy-step of the TG over a batch.

The TG is a handful of elementwise ops per env; these numbers say whether it
is negligible next to the physics step (it should be: microseconds per batch).
"""

import jax
import jax.numpy as jnp
import pytest

from mjx_loco import pmtg

NUM_ENVS = 4096
DT = 0.01


def _batch_params(config, n):
  keys = jax.random.split(jax.random.PRNGKey(0), pmtg.NUM_TG_PARAMS)
  return pmtg.TGParams(*(jax.random.uniform(k, (n,), minval=config.param_range(name)[0],
                                            maxval=config.param_range(name)[1])
                         for k, name in zip(keys, pmtg.TG_PARAM_NAMES)))


@pytest.mark.parametrize("num_envs", [NUM_ENVS])
def test_bench_tg_step(benchmark, num_envs):
  config = pmtg.PMTGConfig()
  params = _batch_params(config, num_envs)
  state = pmtg.initial_tg_state(jnp.linspace(0.0, 6.0, num_envs))
  step = jax.jit(jax.vmap(lambda p, s: pmtg.tg_step(p, s, DT, config)))
  jax.block_until_ready(step(params, state))  # compile outside the timing

  def run():
    return jax.block_until_ready(step(params, state))

  targets, new_state = benchmark(run)
  assert targets.shape == (num_envs, 12) and new_state.phase.shape == (num_envs,)
  if benchmark.stats:  # None in the smoke run (benchmarks disabled)
    benchmark.extra_info["envs_per_second"] = num_envs / benchmark.stats.stats.mean


@pytest.mark.parametrize("mode", pmtg.ACTION_MODES)
def test_bench_action_to_targets(benchmark, mode):
  config = pmtg.PMTGConfig(action_mode=mode)
  action = jax.random.normal(jax.random.PRNGKey(1), (NUM_ENVS, pmtg.action_size(config)))
  state = pmtg.initial_tg_state(jnp.zeros(NUM_ENVS))
  step = jax.jit(jax.vmap(lambda a, s: pmtg.action_to_targets(config, a, s, DT)))
  jax.block_until_ready(step(action, state))

  def run():
    return jax.block_until_ready(step(action, state))

  targets, _, obs = benchmark(run)
  assert targets.shape == (NUM_ENVS, 12)
  assert obs.shape == (NUM_ENVS, pmtg.tg_observation_size(config))
  if benchmark.stats:  # None in the smoke run (benchmarks disabled)
    benchmark.extra_info["envs_per_second"] = NUM_ENVS / benchmark.stats.stats.mean
