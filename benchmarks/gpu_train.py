"""GPU benchmark of PPO training throughput, learning included (issue 7).

``run(report, quick)`` builds the ``gpu`` training preset (``mjx_loco.train``:
the paper's task mix on the 12 x 12 m grid, 1 kHz physics x 10, 16 x 32
LiDAR, 4096 envs, unroll 20, 8 minibatches x 4 epochs) and times whole
iterations -- unroll with fresh-task resets, normaliser update, SGD -- after
the first (compile) iteration:

* ``train_env_steps_per_s``: env steps per second of wall time over the
  timed iterations (``jax.block_until_ready`` on each iteration's metrics);
* ``init_s`` (trainer init + first reset, compiles included),
  ``first_iteration_s`` (compile + one iteration);
* ``peak_bytes`` / ``peak_bytes_per_env`` (device ``memory_stats()``).

The peer, MuJoCo Playground's own Go1 rough-terrain PPO, runs in the
``peers`` section of ``gpu_suite.py`` (``--peer-ppo``) in the same call.
``quick=True``: the ``cpu`` preset, 2 timed iterations (a CPU smoke run).
On its own::

    python benchmarks/gpu_train.py [--quick] [--envs 4096] [--iterations 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402

import bench_util  # noqa: E402

from mjx_loco import train  # noqa: E402




def run(report: dict, quick: bool, num_envs=None, iterations=None) -> None:
  preset = "cpu" if quick else "gpu"
  cfg = train.make_config(preset, num_envs=num_envs)
  iterations = iterations or (2 if quick else 5)
  report.update(device=str(jax.devices()[0]), preset=preset, num_envs=cfg.ppo.num_envs,
                unroll_length=cfg.ppo.unroll_length, num_minibatches=cfg.ppo.num_minibatches,
                epochs=cfg.ppo.num_updates_per_batch,
                steps_per_iteration=cfg.ppo.steps_per_iteration,
                physics_dt=cfg.env.physics.physics_dt, action_repeat=cfg.env.physics.action_repeat,
                lidar=f"{cfg.env.lidar.channels}x{cfg.env.lidar.azimuths}",
                grid=f"{cfg.env.grid.nrow}x{cfg.env.grid.ncol}@{cfg.env.grid.cell}")
  t0 = time.perf_counter()
  r = train.Run(cfg)
  state, env_state = r.trainer.init(cfg.seed)
  jax.block_until_ready(env_state.obs)
  report["init_s"] = round(time.perf_counter() - t0, 1)
  print(json.dumps(dict(init_s=report["init_s"])), flush=True)  # a cut-off run shows how far
  t0 = time.perf_counter()
  state, env_state, metrics = r.trainer.iteration(state, env_state)
  jax.block_until_ready(metrics)
  report["first_iteration_s"] = round(time.perf_counter() - t0, 1)
  print(json.dumps(dict(first_iteration_s=report["first_iteration_s"])), flush=True)
  times = []
  for _ in range(iterations):
    t0 = time.perf_counter()
    state, env_state, metrics = r.trainer.iteration(state, env_state)
    jax.block_until_ready(metrics)
    times.append(time.perf_counter() - t0)
  total = sum(times)
  report.update(timed_iterations=iterations, iteration_s=[round(t, 3) for t in times],
                train_env_steps_per_s=round(iterations * cfg.ppo.steps_per_iteration / total),
                train_physics_steps_per_s=round(iterations * cfg.ppo.steps_per_iteration
                                                * cfg.env.physics.action_repeat / total),
                reward_mean_last=float(metrics["reward_mean"][0]))
  peak = bench_util.peak_bytes()
  report["peak_bytes"] = peak
  report["peak_bytes_per_env"] = round(peak / cfg.ppo.num_envs) if peak else None


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--quick", action="store_true", help="the cpu preset (CPU smoke run)")
  p.add_argument("--envs", type=int, default=None, help="parallel environments")
  p.add_argument("--iterations", type=int, default=None, help="timed iterations after the first")
  p.add_argument("--json", default=None, help="write the report here")
  args = p.parse_args(argv)
  report = {}
  run(report, args.quick, args.envs, args.iterations)
  print(json.dumps(report))
  bench_util.write_report(report, args.json)
  return report


if __name__ == "__main__":
  main()
