"""Offscreen pictures with MuJoCo's renderer (headless: EGL, or OSMesa).

    python -m mjx_loco.render --still out.png

writes an image of the Laikago standing on a procedurally generated terrain
(the terrain module's families when available). MUJOCO_GL selects the GL
backend; it defaults to EGL here.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_loco import robot  # noqa: E402
from mjx_loco.heightfield import GridConfig, height_at  # noqa: E402


def showcase_terrain(grid: GridConfig, seed: int) -> np.ndarray:
  """Rugged ground with a flight of steps and a few pillars in view."""
  rng = np.random.default_rng(seed)
  h = rng.uniform(-0.03, 0.03, grid.shape)
  k = np.ones(5) / 5
  for axis in (0, 1):
    h = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, h)
  xs, ys = grid.x_coords(), grid.y_coords()
  for i, x0 in enumerate(np.arange(0.8, 2.0, 0.3)):
    h[:, xs >= x0] = 0.08 * (i + 1)
  for _ in range(4):
    cx, cy = rng.uniform(-1.5, 0.3), rng.uniform(-1.5, 1.5)
    h[np.ix_(np.abs(ys - cy) < 0.12, np.abs(xs - cx) < 0.12)] = rng.uniform(0.2, 0.4)
  h[np.ix_(np.abs(ys) < 0.4, np.abs(xs) < 0.5)] = 0.0  # spawn patch
  return h.astype(np.float32)


def settle(model: mujoco.MjModel, data: mujoco.MjData, physics: robot.PhysicsConfig,
           seconds: float = 0.5) -> None:
  for _ in range(int(seconds / physics.control_dt)):
    robot.physics_step_c(model, data, robot.STANDING_POSE, physics)


def render_still(path: str, width: int = 960, height: int = 540, seed: int = 0) -> np.ndarray:
  grid = GridConfig(size_x=6.0, size_y=6.0)
  physics = robot.PhysicsConfig()
  heights = showcase_terrain(grid, seed)
  model = robot.build_model(grid, physics, heights=heights)
  data = mujoco.MjData(model)
  ground = float(height_at(grid, heights, 0.0, 0.0))
  data.qpos[:] = np.asarray(robot.standing_qpos(z=ground + robot.NOMINAL_HEIGHT + 0.02, yaw=0.3))
  mujoco.mj_forward(model, data)
  settle(model, data, physics)
  camera = mujoco.MjvCamera()
  camera.lookat[:] = [0.6, 0.0, 0.25]
  camera.distance = 2.6
  camera.azimuth = 215
  camera.elevation = -22
  renderer = mujoco.Renderer(model, height, width)
  try:
    renderer.update_scene(data, camera)
    image = renderer.render()
  finally:
    renderer.close()
  _write_png(path, image)
  return image


def _write_png(path: str, image: np.ndarray) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  plt.imsave(path, image)


def main(argv=None):
  p = argparse.ArgumentParser(prog="python -m mjx_loco.render", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--still", metavar="OUT.png", required=True,
                 help="write a still image of the robot on a terrain to this PNG")
  p.add_argument("--width", type=int, default=960, help="image width in pixels")
  p.add_argument("--height", type=int, default=540, help="image height in pixels")
  p.add_argument("--seed", type=int, default=0, help="seed of the terrain")
  args = p.parse_args(argv)
  for name in ("width", "height"):
    v = getattr(args, name)
    if not 16 <= v <= 4096:
      raise ValueError(f"--{name}={v} is invalid: accepted range is [16, 4096]")
  render_still(args.still, args.width, args.height, args.seed)
  print(f"wrote {args.still}")


if __name__ == "__main__":
  main()
