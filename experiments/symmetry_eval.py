"""How far is a trained policy from left-right mirror symmetric?

    python experiments/symmetry_eval.py RUN_DIR [RUN_DIR ...] --envs 16 --steps 300 --out s.json

Each run's policy walks ``--envs`` environments of its own training task
mix for ``--steps`` policy steps (fresh tasks as episodes end; the policy
samples its actions, as in training). On every visited state ``s`` it
compares the policy's mean action mu(s) (before tanh, where PPO's
symmetry loss acts) with the mirror of its mean action in the mirrored
state, M_a(mu(M_s(s))) (``mjx_loco/symmetry.py``). A symmetric policy
gives 0. Reported per run, over all visited states:

* ``error``: mean of |mu(s) - M_a mu(M_s s)|^2 summed over the action's
  entries (what ``ppo.symmetry_error`` computes and ``--symmetry-cost``
  weighs);
* ``error_by_part``: the same sum over the TG parameters, the residuals
  and the steer entry separately;
* ``action_rms``: the RMS difference after tanh (the executed action's
  scale, each entry in [-1, 1]);
* ``symmetry_cost``: the run's own weight (0: trained without the loss).

The rollout key is ``seed + 2`` of each run, so runs of one recipe see the
same first tasks.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from typing import Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def measure(run_dir: str, envs: int, steps: int) -> dict:
  import jax
  import jax.numpy as jnp
  import numpy as np
  from mjx_loco import pmtg, ppo, robot, rollout, symmetry, train
  run, params = train.load_policy(run_dir)
  env = run.env
  t0 = time.perf_counter()
  result = rollout.rollout(env, run.policy, params, jax.random.PRNGKey(run.cfg.seed + 2),
                           num_envs=envs, num_steps=steps, record=("obs",))
  obs = jax.tree_util.tree_map(jnp.asarray, result.record["obs"])
  normalizer, policy = params
  network = run.trainer.network.policy_network
  mirror_obs = symmetry.observation_mirror(env)
  pc = env.config.pmtg
  mirror_act = functools.partial(symmetry.mirror_action, pc)

  @jax.jit
  def diffs(obs):
    mu, mu_m = ppo.mirror_means(network, normalizer, policy, obs, mirror_obs, mirror_act)
    return mu - mu_m, jnp.tanh(mu) - jnp.tanh(mu_m)

  d, d_tanh = (np.asarray(x, np.float64) for x in diffs(obs))
  sq = d.reshape(-1, d.shape[-1]) ** 2
  if pc.action_mode == "pmtg":
    k, j = pmtg.NUM_TG_PARAMS, pmtg.NUM_TG_PARAMS + robot.NUM_JOINTS
    parts = {"tg_params": sq[:, :k], "residuals": sq[:, k:j]}
    if pmtg.num_steer_entries(pc):
      parts["steer"] = sq[:, j:]
  else:
    parts = {"joints": sq}
  return {"run": run_dir, "symmetry_cost": run.cfg.ppo.symmetry_cost,
          "steering": pc.steering, "states": int(sq.shape[0]),
          "error": float(sq.sum(axis=1).mean()),
          "error_by_part": {name: float(v.sum(axis=1).mean()) for name, v in parts.items()},
          "action_rms": float(np.sqrt(np.mean(d_tanh ** 2))),
          "seconds": round(time.perf_counter() - t0, 1)}


def main(argv: Sequence[str] = None) -> int:
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="trained run directories")
  p.add_argument("--envs", type=int, default=16, help="environments per run (>= 1)")
  p.add_argument("--steps", type=int, default=300, help="policy steps per environment (>= 1)")
  p.add_argument("--out", default=None, help="write the results here as JSON")
  args = p.parse_args(argv)
  for name in ("envs", "steps"):
    if getattr(args, name) < 1:
      raise ValueError(f"{name}={getattr(args, name)!r} is invalid: accepted range is [1, inf)")
  from experiments import tables
  from mjx_loco import jax_cache
  jax_cache.enable_from_env()
  rows = [measure(r, args.envs, args.steps) for r in args.runs]
  for r in rows:
    parts = ", ".join(f"{k} {v:.4f}" for k, v in r["error_by_part"].items())
    print(f"{r['run']}: symmetry_cost {r['symmetry_cost']:g}, {r['states']} states: "
          f"error {r['error']:.4f} ({parts}), action rms {r['action_rms']:.4f}")
  if args.out:
    tables.write_report(args.out, {"script": tables.script_stamp(argv), "runs": rows})
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
