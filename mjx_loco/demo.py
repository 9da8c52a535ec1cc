"""Physics demo: a batch of Laikagos holding the standing pose, each on its own
heightfield, stepped on-device in MJX.

    python -m mjx_loco.demo --envs 16 --seconds 5

Prints, per simulated second, mean/min trunk height above the terrain, the
number of fallen robots and throughput (env steps/s and physics steps/s).
Everything runs in one jitted ``lax.scan`` per chunk: no Python loop over
environments and no host sync inside it.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import robot
from mjx_loco.heightfield import GridConfig, encode, height_at


def demo_terrains(key: jax.Array, grid: GridConfig, num_envs: int) -> jax.Array:
  """Gentle random rugged ground, a different one per environment.

  Smoothed uniform noise of up to +-3 cm: standing on it is a fair test of the
  PD controller and contacts without a policy.
  """
  def one(k):
    h = jax.random.uniform(k, grid.shape, minval=-0.03, maxval=0.03)
    kernel = jnp.ones((5, 5)) / 25.0
    return jax.scipy.signal.convolve2d(h, kernel, mode="same")
  return jax.vmap(one)(jax.random.split(key, num_envs))


def make_rollout(mx, grid: GridConfig, physics: robot.PhysicsConfig, steps: int):
  """jit(scan(vmap(physics_step))) over ``steps`` policy steps."""
  step = jax.vmap(lambda d, h: robot.physics_step(mx, d, h, jnp.asarray(robot.STANDING_POSE),
                                                  physics))

  def rollout(data, hdata, heights):
    def body(d, _):
      d = step(d, hdata)
      ground = jax.vmap(lambda h, p: height_at(grid, h, p[0], p[1]))(heights, d.qpos[:, :2])
      return d, d.qpos[:, 2] - ground
    return jax.lax.scan(body, data, None, length=steps)

  return jax.jit(rollout)


def main(argv=None):
  p = argparse.ArgumentParser(prog="python -m mjx_loco.demo", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--envs", type=int, default=16, help="number of environments (each its own terrain)")
  p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds")
  p.add_argument("--preset", default="paper", choices=robot.PRESETS,
                 help="physics preset: paper = 1 kHz physics / 100 Hz policy, fast = 500 Hz / 100 Hz")
  p.add_argument("--seed", type=int, default=0, help="seed of the terrains")
  p.add_argument("--size", type=float, default=4.0, help="terrain extent in metres (square)")
  args = p.parse_args(argv)
  if args.envs < 1:
    raise ValueError(f"--envs={args.envs} is invalid: accepted range is [1, inf)")
  if args.seconds <= 0:
    raise ValueError(f"--seconds={args.seconds} is invalid: accepted range is (0, inf)")

  grid = GridConfig(size_x=args.size, size_y=args.size)
  physics = robot.physics_preset(args.preset)
  mx = robot.put_model(robot.build_model(grid, physics))
  heights = demo_terrains(jax.random.PRNGKey(args.seed), grid, args.envs)
  hdata = encode(grid, heights)
  ground0 = jax.vmap(lambda h: height_at(grid, h, 0.0, 0.0))(heights)
  qpos0 = jax.vmap(lambda z: robot.standing_qpos(z=z + robot.NOMINAL_HEIGHT + 0.03))(ground0)
  data = jax.jit(jax.vmap(lambda h, q: robot.reset_data(mx, h, q)))(hdata, qpos0)

  per_second = int(round(1.0 / physics.control_dt))
  chunks = max(1, int(round(args.seconds)))
  rollout = make_rollout(mx, grid, physics, per_second)
  print(f"{args.envs} envs on {grid.nrow}x{grid.ncol} heightfields ({args.size} m, "
        f"{grid.cell} m cells), preset {args.preset}: physics {1 / physics.physics_dt:.0f} Hz, "
        f"policy {1 / physics.control_dt:.0f} Hz; device {jax.devices()[0]}")
  t0 = time.perf_counter()
  data, h = rollout(data, hdata, heights)
  jax.block_until_ready(h)
  print(f"compiled and ran the first second in {time.perf_counter() - t0:.1f} s")
  fallen_total = np.zeros(args.envs, bool)
  for sec in range(1, chunks):
    t0 = time.perf_counter()
    data, h = rollout(data, hdata, heights)
    h = np.asarray(h)
    dt = time.perf_counter() - t0
    fallen = h.min(axis=0) < 0.25
    fallen_total |= fallen
    env_sps = args.envs * per_second / dt
    print(f"t={sec + 1:3d} s  height mean {h[-1].mean():.3f} m  min {h.min():.3f} m  "
          f"fallen {int(fallen.sum())}/{args.envs}  {env_sps:,.0f} env steps/s  "
          f"{env_sps * physics.action_repeat:,.0f} physics steps/s")
  finite = bool(jnp.all(jax.vmap(robot.is_finite)(data)))
  print(f"done: {int(fallen_total.sum())} of {args.envs} robots fell; state finite: {finite}")
  return 0 if finite else 1


if __name__ == "__main__":
  raise SystemExit(main())
