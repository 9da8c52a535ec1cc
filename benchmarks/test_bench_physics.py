"""CPU benchmarks of the batched physics step, beside PyBullet (the paper's simulator).

    python -m pytest benchmarks/test_bench_physics.py --benchmark-enable

Each round is one policy step (action_repeat PD physics steps) for every
environment; pytest-benchmark reports seconds per round, and ``extra_info``
holds physics steps/s. PyBullet runs one env per process (``pip install
-e ".[bench]"``); it is skipped with a reason where it is not installed.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from mjx_loco import robot
from mjx_loco.heightfield import GridConfig, encode

GRID = GridConfig(size_x=4.0, size_y=4.0)
PEERS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "..", "shared",
                     "tools", "peers")


@pytest.fixture(scope="module")
def model():
  return robot.put_model(robot.build_model(GRID, robot.PhysicsConfig()))


@pytest.mark.parametrize("num_envs", [1, 8, 32])
def test_bench_physics_step(benchmark, model, num_envs):
  physics = robot.PhysicsConfig()
  key = jax.random.PRNGKey(0)
  heights = jax.random.uniform(key, (num_envs,) + GRID.shape, minval=-0.02, maxval=0.02)
  hdata = encode(GRID, heights)
  qpos = jnp.tile(robot.standing_qpos(z=robot.NOMINAL_HEIGHT + 0.03), (num_envs, 1))
  data = jax.jit(jax.vmap(lambda h, q: robot.reset_data(model, h, q)))(hdata, qpos)
  tgt = jnp.tile(jnp.asarray(robot.STANDING_POSE), (num_envs, 1))
  step = jax.jit(jax.vmap(lambda d, h, t: robot.physics_step(model, d, h, t, physics)))
  data = jax.block_until_ready(step(data, hdata, tgt))

  def once():
    return jax.block_until_ready(step(data, hdata, tgt))

  out = benchmark(once)
  assert bool(jnp.all(jax.vmap(robot.is_finite)(out)))
  if benchmark.stats:
    sec = benchmark.stats.stats.mean
    benchmark.extra_info["physics_steps_per_s"] = num_envs * physics.action_repeat / sec


def test_bench_pybullet_peer(benchmark):
  pytest.importorskip("pybullet", reason="PyBullet peer not installed (pip install -e '.[bench]')")
  script = os.path.join(PEERS, "pybullet_bench.py")
  if not os.path.exists(script):
    pytest.skip(f"peer script not found at {script}")

  def once():
    out = subprocess.run([sys.executable, "-c",
                          f"import runpy, sys; sys.argv=['x']; m = runpy.run_path({script!r});"
                          "m['bench']('heightfield', seconds=1.0)"],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])

  res = benchmark.pedantic(once, rounds=1, iterations=1)
  assert res["physics_steps_per_s"] > 0
  benchmark.extra_info.update(res)
