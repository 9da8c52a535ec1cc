"""The peer's training throughput: MuJoCo Playground's own Brax PPO (issue 7).

Runs Playground's PPO recipe for one of its envs (default
``Go1JoystickRoughTerrain``: ``locomotion_params.brax_ppo_config``, its
network factory and ``wrapper.wrap_for_brax_training``) unchanged but for
the run's length and the number of evaluations, and times the run from
Brax's ``progress_fn`` calls. ``brax.training.agents.ppo.train`` evaluates
once before training and then after every training epoch, so with
``--evals N`` (N >= 3) the gaps between calls are:

* first gap: the training epoch's compilation plus the first epoch;
* later gaps: one epoch each, plus one evaluation rollout (Playground's
  128 evaluation envs; a small share of an epoch at 8192 training envs).

Reported: ``steady_env_steps_per_s`` (training env steps over the later
gaps: compilation excluded, as ``gpu_train.py`` excludes ours),
``with_compile_env_steps_per_s`` (every training step over everything after
the first evaluation, the figure ``playground_bench.py ppo`` prints) and
the wall times. The peer folder (a copy of ``../shared/tools/peers``)
supplies the jax-compatibility shim for brax 0.14.2 and the offline
menagerie path by being imported.

    python benchmarks/peer_ppo.py --peers .peers --steps 30000000 --evals 4 --json out.json
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import bench_util  # noqa: E402


def check_args(steps: int, evals: int, num_envs=None) -> None:
  if not (isinstance(steps, int) and steps >= 1):
    raise ValueError(f"steps={steps!r} is invalid: accepted range is [1, inf)")
  if not (isinstance(evals, int) and evals >= 3):
    raise ValueError(f"evals={evals!r} is invalid: accepted range is [3, inf) (one gap holds "
                     "the compilation, the later ones are timed)")
  if num_envs is not None and not (isinstance(num_envs, int) and num_envs >= 1):
    raise ValueError(f"num_envs={num_envs!r} is invalid: accepted range is [1, inf)")


def summarize(calls) -> dict:
  """Rates from ``progress_fn`` calls ``[(env_steps, wall_s), ...]`` (the
  first is the evaluation before training, at step 0). Every gap's rate is
  kept: on jax 0.10 (CPU, benchmarks/RESULTS.md) the second gap took as long
  as the first, so the second epoch compiles again (likely because its input
  state leaves the first epoch with another sharding than the shim's
  replicated start; not traced further), and the steady figure is the last
  gap's."""
  if len(calls) < 3:
    raise ValueError(f"calls={len(calls)} is invalid: accepted range is [3, inf) progress calls")
  gaps = [dict(env_steps=s1 - s0, wall_s=round(t1 - t0, 2),
               env_steps_per_s=round((s1 - s0) / (t1 - t0)))
          for (s0, t0), (s1, t1) in zip(calls[:-1], calls[1:])]
  (s0, t0), (sn, tn) = calls[0], calls[-1]
  return dict(progress_calls=len(calls), total_env_steps=sn, gaps=gaps,
              steady_env_steps_per_s=gaps[-1]["env_steps_per_s"],
              with_compile_env_steps_per_s=round((sn - s0) / (tn - t0)))


def run(peers_dir: str, name: str, steps: int, evals: int, num_envs=None) -> dict:
  check_args(steps, evals, num_envs)
  sys.path.insert(0, os.path.abspath(peers_dir))
  import playground_bench  # noqa: F401 -- the shim and the offline menagerie path
  import jax
  from brax.training.agents.ppo import networks as ppo_networks
  from brax.training.agents.ppo import train as ppo
  from mujoco_playground import registry, wrapper
  from mujoco_playground.config import locomotion_params
  env_cfg = registry.get_default_config(name)
  env_cfg.impl = "jax"
  env = registry.load(name, config=env_cfg)
  p = locomotion_params.brax_ppo_config(name, impl="jax")
  p.num_timesteps = steps
  p.num_evals = evals
  if num_envs is not None:  # a CPU smoke run: the peer's recipe is sized for a GPU
    p.num_envs = num_envs
    p.num_eval_envs = num_envs
    p.batch_size = num_envs
    p.num_minibatches = 1
  kw = p.to_dict()
  factory = kw.pop("network_factory")
  kw.pop("num_resets_per_eval", None)
  calls = []
  t_start = time.perf_counter()

  def progress(step, metrics):
    calls.append((int(step), time.perf_counter() - t_start))
    # one line per call: a run cut off at its time limit still shows its gaps
    print(json.dumps(dict(kind="progress", env_steps=calls[-1][0],
                          wall_s=round(calls[-1][1], 2))), flush=True)
  ppo.train(environment=env, progress_fn=progress,
            network_factory=functools.partial(ppo_networks.make_ppo_networks, **factory),
            wrap_env_fn=wrapper.wrap_for_brax_training, **kw)
  report = dict(env=name, device=str(jax.devices()[0]), num_envs=p.num_envs,
                unroll_length=p.unroll_length, num_minibatches=p.num_minibatches,
                batch_size=p.batch_size, epochs=p.num_updates_per_batch,
                ctrl_dt=env_cfg.ctrl_dt, sim_dt=env_cfg.sim_dt, evals=evals,
                requested_steps=steps, wall_s=round(time.perf_counter() - t_start, 1),
                calls=[[s, round(t, 2)] for s, t in calls])
  report.update(summarize(calls))
  return report


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("--peers", default=os.path.join(os.path.dirname(HERE), ".peers"),
                  help="folder holding a copy of ../shared/tools/peers")
  ap.add_argument("--env", default="Go1JoystickRoughTerrain", help="Playground env name")
  ap.add_argument("--steps", type=int, default=30_000_000, help="training env steps")
  ap.add_argument("--evals", type=int, default=4,
                  help="Brax's num_evals (>= 3: the first gap holds the compile)")
  ap.add_argument("--envs", type=int, default=None,
                  help="override the recipe's envs (and batch): CPU smoke runs only")
  ap.add_argument("--json", default=None, help="write the report here")
  args = ap.parse_args(argv)
  check_args(args.steps, args.evals, args.envs)
  report = run(args.peers, args.env, args.steps, args.evals, args.envs)
  print(json.dumps(report), flush=True)
  bench_util.write_report(report, args.json)
  return report


if __name__ == "__main__":
  main()
