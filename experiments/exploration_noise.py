"""How much exploration noise the open-loop trot survives (why the CPU
preset's ``CPU_NOISE_STD`` is 0.05).

    python experiments/exploration_noise.py                  # CPU preset env, 16 flat tasks
    python experiments/exploration_noise.py --envs 64 --stds 0,0.05,0.1,0.2

A fresh PPO policy acts like ``tanh(0 + std * eps)`` per step (Brax's
tanh-Gaussian at mean 0, i.i.d. eps), and with ``action_offset =
'open_loop_gait'`` a zero action is the open-loop trot. This script runs
exactly that policy (``rollout.evaluate``, one episode per environment, the
CPU training preset's environment and tasks) for each std, on every action
entry, on the 4 TG parameters only, and on the 12 residuals only, and
prints tcr, fall and success rates. What it showed (2026-12-14, 16 flat
tasks, ``experiments/results/exploration_noise_2026-12-14.json``): with
the noise on every entry no falls at std 0.05, 19% at 0.1, 69% at 0.2
(62% with it on the residuals alone, 19% on the TG parameters alone). One compiled evaluation serves every row (the std vector
is the policy's parameter).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def noisy_policy(std, obs, key):
  """The untrained PPO policy: tanh of zero-mean Gaussian noise with per-entry ``std``."""
  import jax
  import jax.numpy as jnp
  n = obs["proprio"].shape[0]
  return jnp.tanh(std * jax.random.normal(key, (n, std.shape[-1])))


def measure(stds, envs: int, seed: int, preset: str = "cpu") -> list:
  import jax
  import jax.numpy as jnp
  import numpy as np
  from mjx_loco import pmtg, rollout, train
  from mjx_loco import env as nav_env
  env = nav_env.NavEnv(train.make_config(preset).env)
  tg = np.zeros(env.action_size, np.float32)
  tg[:pmtg.NUM_TG_PARAMS] = 1.0
  rows = []
  for std in stds:
    for where, mask in (("all", np.ones_like(tg)), ("tg", tg), ("residuals", 1.0 - tg)):
      if std == 0 and where != "all":
        continue
      t = time.perf_counter()
      res = rollout.evaluate(env, noisy_policy, jnp.asarray(std * mask), jax.random.PRNGKey(seed),
                             envs_per_family=envs, deterministic=False, verbose=False)
      e = res.episodes
      rows.append({"std": std, "on": where, "tcr": float(np.mean(e["tcr"])),
                   "fall": float(np.mean(e["fall"])), "success": float(np.mean(e["success"])),
                   "length": float(np.mean(e["length"])), "episodes": int(e["tcr"].shape[0]),
                   "seconds": round(time.perf_counter() - t, 1)})
      r = rows[-1]
      print(f"std {std:<5g} on {where:<9s} tcr {r['tcr']:.3f}  fall {r['fall']:.2f}  "
            f"success {r['success']:.2f}  length {r['length']:.0f}  ({r['seconds']} s)", flush=True)
  return rows


def main(argv=None):
  p = argparse.ArgumentParser(prog="python experiments/exploration_noise.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--stds", default="0,0.05,0.1,0.2",
                 help="comma-separated noise stds (pre-tanh), each run on all entries, the TG "
                      "parameters and the residuals")
  p.add_argument("--envs", type=int, default=16, help="episodes (environments) per row")
  p.add_argument("--seed", type=int, default=0, help="key of the tasks and the noise")
  p.add_argument("--preset", default="cpu", help="training preset whose environment is used")
  p.add_argument("--out", default=None, help="also write the rows as JSON here")
  args = p.parse_args(argv)
  error = ValueError(f"stds={args.stds!r} is invalid: accepted are non-negative numbers")
  try:
    stds = [float(s) for s in args.stds.split(",") if s.strip()]
  except ValueError:
    raise error from None
  if not stds or any(not s >= 0 for s in stds):
    raise error
  if args.envs < 1:
    raise ValueError(f"envs={args.envs!r} is invalid: accepted range is [1, inf)")
  rows = measure(stds, args.envs, args.seed, args.preset)
  if args.out:
    from experiments import tables
    with open(args.out, "w") as f:
      json.dump({"rows": rows, "command": " ".join(sys.argv),
                 "revision": tables.git_revision()}, f, indent=1)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
