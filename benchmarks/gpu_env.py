"""GPU benchmark of the navigation env step and its fresh-task auto-reset (issue 6).

``run(report, quick)`` measures, for each batch size (1024 to 16384 envs,
the ``paper`` preset: default 301 x 301 grid, default 16 x 32 LiDAR every 10
policy steps, 1 kHz physics x 10 per policy step, random actions):

* ``plain``: ``BatchEpisodeWrapper`` alone (env step, no reset, no pool);
* ``pool_only``: ``wrap_for_training`` with no episode ending (the pool's
  per-step chunk refresh, zero reset rounds);
* ``resets``: ``wrap_for_training`` with episodes capped at
  ``episode_length`` steps and staggered, so num_envs / episode_length envs
  get a new task every step (plus whatever falls under random actions);

env steps/s, physics steps/s, simulated seconds per second, peak device
memory per env (``memory_stats()['peak_bytes_in_use']``, None where the
backend does not report it), and the overhead of the auto-reset over the
plain step. Each variant is a jitted ``lax.scan`` of ``steps`` policy steps;
its first call's time (compile + one run) is reported separately as
``compile_plus_first_run_s``; rates come from the best of ``repeats`` timed
calls, the variants interleaved (shared machines drift between runs).

``quick=True``: toy sizes on the ``tiny`` grid and physics with the paper
preset's LiDAR, pool upkeep and reset capacity (a CPU smoke run). On its own::

    python benchmarks/gpu_env.py [--quick] [--sizes 1024,8192] [--variants plain,resets]
        [--json out.json]

Compilation dominates a GPU sweep (minutes per size, host work), so
``precompile_sizes`` (``gpu_suite.py --precompile-env``) compiles every size
at once in parallel subprocesses into the persistent cache
(``MJX_LOCO_JAX_CACHE=DIR``, required), then the sizes are timed one after
the other, each in a fresh process (``run(isolate=True)``: a second size traced
in one process misses the cache), loading those programs from the cache; their
``compile_plus_first_run_s`` is then a cache load plus one run, and each
row names the cache in ``compile_cache``. On its own:
``MJX_LOCO_JAX_CACHE=DIR python benchmarks/gpu_env.py --compile-only --sizes N``.

A progress line (``kind: env_progress``) is printed after the reset and
after each variant's compile, and ``--json`` is rewritten after every size,
so a device command cut off by its time limit still shows how far it got.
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
import jax.numpy as jnp  # noqa: E402

from mjx_loco import env as E  # noqa: E402
from mjx_loco import jax_cache, lidar  # noqa: E402




def _unroll(env_step, steps, action_size):
  """jit(scan) of ``steps`` env steps with uniform random actions in [-1, 1]."""
  def run(state, key):
    def body(state, k):
      a = jax.random.uniform(k, (state.done.shape[0], action_size), minval=-1.0, maxval=1.0)
      state = env_step(state, a)
      return state, (state.done.sum(), state.info.get("reset_rounds", jnp.int32(0)))
    state, (dones, rounds) = jax.lax.scan(body, state, jax.random.split(key, steps))
    return state, dones.sum(), rounds.sum()
  return jax.jit(run)


def _time(fn, *args):
  t0 = time.perf_counter()
  out = fn(*args)
  jax.block_until_ready(out)
  return time.perf_counter() - t0, out


VARIANTS = ("plain", "pool_only", "resets")


def check_variants(variants) -> None:
  if not variants or any(v not in VARIANTS for v in variants):
    raise ValueError(f"variants={list(variants)!r} is invalid: accepted is a non-empty subset "
                     f"of {VARIANTS}")


def _programs(cfg: E.EnvConfig, num_envs: int, steps: int, episode_length: int, variants):
  """What a size compiles: the jitted reset, its keys, and one jitted scan per variant.
  ``measure`` and ``precompile`` build them here, so both compile the same programs
  (the persistent cache keys on the program)."""
  nav = E.NavEnv(cfg)
  fresh = E.wrap_for_training(nav, episode_length)
  never = E.wrap_for_training(nav, None)
  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  step_of = {"plain": fresh.env.step, "pool_only": never.step, "resets": fresh.step}
  fns = {name: _unroll(step_of[name], steps, nav.action_size)
         for name in VARIANTS if name in variants}
  return jax.jit(fresh.reset), keys, fns


def _start_states(state, num_envs: int, episode_length: int) -> dict:
  """Each variant's start state from the reset's."""
  # Stagger the episodes: num_envs / episode_length finish on every step.
  staggered = state.replace(info=dict(state.info, steps=jnp.arange(num_envs, dtype=jnp.int32)
                                      % episode_length))
  # 'calm': no task ends by time (the per-task limits are far away).
  calm = state.replace(info=dict(state.info, steps=jnp.zeros((num_envs,), jnp.int32)))
  return {"plain": calm, "pool_only": calm, "resets": staggered}


def measure(cfg: E.EnvConfig, num_envs: int, steps: int, episode_length: int,
            repeats: int = 3, variants=VARIANTS, log=None) -> dict:
  """One batch size. ``variants``: a subset of ``VARIANTS`` (each compiles
  its own scan; on a GPU each takes minutes at the paper preset). ``log``:
  called with a progress dict after the reset and after each compile, so a
  command cut off by its time limit still tells how far it got."""
  check_variants(variants)
  log = log or (lambda d: None)
  peak_before = bench_util.peak_bytes()
  reset, keys, fns = _programs(cfg, num_envs, steps, episode_length, variants)
  reset_s, state = _time(reset, keys)
  starts = _start_states(state, num_envs, episode_length)
  log(dict(num_envs=num_envs, reset_compile_plus_run_s=round(reset_s, 2)))
  physics = cfg.physics
  out = dict(num_envs=num_envs, policy_steps=steps, episode_length=episode_length,
             grid=f"{cfg.grid.nrow}x{cfg.grid.ncol}@{cfg.grid.cell}",
             lidar=f"{cfg.lidar.channels}x{cfg.lidar.azimuths}/{cfg.lidar.refresh_interval}",
             physics_dt=physics.physics_dt, action_repeat=physics.action_repeat,
             pool_size=cfg.pool_slots, pool_refresh=cfg.pool_refresh,
             reset_compile_plus_run_s=round(reset_s, 2),
             compile_cache=jax.config.jax_compilation_cache_dir or None)
  compile_s = {}
  for name, fn in fns.items():
    compile_s[name], _ = _time(fn, starts[name], jax.random.PRNGKey(1))
    log(dict(num_envs=num_envs, variant=name, compile_plus_first_run_s=round(compile_s[name], 2)))
  # Interleaved repeats, best of each: shared machines drift between runs.
  best, counts = {}, {}
  for r in range(repeats):
    for name, fn in fns.items():
      run_s, (_, dones, rounds) = _time(fn, starts[name], jax.random.PRNGKey(2))
      best[name] = min(best.get(name, float("inf")), run_s)
      counts[name] = (int(dones), int(rounds))
  for name in fns:
    env_sps = num_envs * steps / best[name]
    out[name] = dict(compile_plus_first_run_s=round(compile_s[name], 2),
                     run_s=round(best[name], 4), env_steps_per_s=round(env_sps),
                     physics_steps_per_s=round(env_sps * physics.action_repeat),
                     sim_seconds_per_s=round(env_sps * physics.control_dt, 1),
                     episodes_ended=counts[name][0], reset_rounds=counts[name][1])
  if "plain" in out:  # overheads over the plain step, where both were measured
    plain = out["plain"]["run_s"]
    for name, key in (("pool_only", "pool_refresh_overhead"), ("resets", "auto_reset_overhead")):
      if name in out:
        out[key] = round(out[name]["run_s"] / plain - 1.0, 4)
  peak = bench_util.peak_bytes()
  own = bench_util.own_peak(peak_before, peak)  # None: an earlier size set the process peak
  out["peak_bytes"] = peak
  out["peak_bytes_is_this_rows"] = own is not None
  out["peak_bytes_per_env"] = round(own / num_envs) if own else None
  return out


def precompile(cfg: E.EnvConfig, num_envs: int, steps: int, episode_length: int,
               variants=VARIANTS) -> dict:
  """Compile one size's programs into the persistent cache without timing them.

  The reset runs once (its state gives the scans their inputs); the scans are
  compiled ahead of time (``lower().compile()``), not run. A later ``measure``
  of the same size in another process then loads them from the cache, so
  several sizes can compile in parallel processes (compilation is host work:
  16 cores on the GPU machines) and still be timed one at a time."""
  check_variants(variants)
  if not jax.config.jax_compilation_cache_dir:
    raise ValueError("precompile needs the persistent cache: set MJX_LOCO_JAX_CACHE=DIR")
  t0 = time.perf_counter()
  reset, keys, fns = _programs(cfg, num_envs, steps, episode_length, variants)
  starts = _start_states(reset(keys), num_envs, episode_length)
  out = dict(num_envs=num_envs, reset_s=round(time.perf_counter() - t0, 2))
  for name, fn in fns.items():
    t1 = time.perf_counter()
    fn.lower(starts[name], jax.random.PRNGKey(1)).compile()
    out[f"{name}_compile_s"] = round(time.perf_counter() - t1, 2)
  return out


def _config(quick: bool) -> E.EnvConfig:
  if quick:
    # The tiny grid and fast physics, with the paper preset's LiDAR, pool
    # upkeep rate (a chunk every 10 steps) and reset capacity.
    return E.env_preset("tiny", lidar=lidar.LidarConfig(), curriculum=E.CurriculumConfig(),
                        privileged_obs=False, pool_size=48, pool_refresh=8,
                        pool_refresh_interval=10, reset_capacity=0.0625)
  return E.env_preset("paper")


def _sizes_steps(quick: bool, sizes, steps):
  """The sweep's sizes and timed steps per call, defaults filled in (``run``
  and ``precompile_sizes`` must agree: the steps are part of the program)."""
  if quick:
    return sizes or [4, 8], steps or 4
  return sizes or [1024, 4096, 8192, 16384], steps or 20


def _read_and_close(f) -> str:
  f.seek(0)
  text = f.read()
  f.close()
  return text


def _child_command(quick: bool, steps: int, episode_length: int, variants) -> list:
  """This script with the settings that make its programs (a precompiling
  process and a timing one must build the same programs to meet in the
  cache); the caller adds ``--sizes`` and its own mode."""
  return [sys.executable, os.path.abspath(__file__), "--steps", str(steps), "--episode-length",
          str(episode_length), "--variants", ",".join(variants)] + (["--quick"] if quick else [])


def precompile_sizes(quick: bool, sizes=None, steps=None, episode_length: int = 100,
                     variants=VARIANTS, timeout_s: float = 900.0) -> dict:
  """Run ``precompile`` for every size at once, one subprocess each (the
  persistent cache, ``MJX_LOCO_JAX_CACHE``, is where they meet ``measure``).
  Returns each size's compile times (or its error) and the wall time."""
  import subprocess
  import tempfile
  check_variants(variants)
  if not os.environ.get(jax_cache.ENV_VAR):
    raise ValueError(f"precompiling needs the persistent cache: set {jax_cache.ENV_VAR}=DIR")
  sizes, steps = _sizes_steps(quick, sizes, steps)
  t0 = time.perf_counter()
  cmd = _child_command(quick, steps, episode_length, variants) + ["--compile-only"]
  # Output goes to files, not pipes: read one process at a time, the others'
  # full pipes (XLA's logs on stderr) would stall their compiles until read.
  procs = []
  for n in sizes:
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    procs.append((n, out, err, subprocess.Popen(cmd + ["--sizes", str(n)], stdout=out,
                                                stderr=err, text=True)))
  rows = []
  for n, out, err, proc in procs:
    killed = ""
    try:
      proc.wait(timeout=max(1.0, timeout_s - (time.perf_counter() - t0)))
    except subprocess.TimeoutExpired:
      proc.kill()
      proc.wait()
      killed = f"not compiled within {timeout_s} s (killed); "
    stdout, stderr = (_read_and_close(f) for f in (out, err))
    stderr = killed + stderr[-1500:]
    lines = [l for l in stdout.splitlines() if l.startswith("{")]
    rows.append(json.loads(lines[-1]) if proc.returncode == 0 and lines else
                dict(num_envs=n, error=stderr))
  return dict(rows=rows, wall_s=round(time.perf_counter() - t0, 1), processes=len(procs))


def _measure_in_subprocess(quick: bool, n: int, steps: int, episode_length: int, repeats: int,
                           variants) -> dict:
  """``measure`` one size in a fresh process (its output goes to ours) and
  return its row. A process traces a size's programs the way the
  ``--compile-only`` process that precompiled them did only when that size is
  the first it traces: a second size traced in the same process lowers to
  other text and misses the persistent cache. On CPU (2026-12-18), with
  sizes 2 and 4 precompiled in two processes
  (``MJX_LOCO_JAX_CACHE=D python benchmarks/gpu_env.py --quick --compile-only
  --variants plain --sizes N``, 4 cache entries), timing both with
  ``--quick --sizes 2,4 --variants plain --repeats 1``: in one process size
  2's plain step took 5.7 s to load and run, size 4's 22.5 s, and the cache
  gained an entry (a recompile); with ``--isolate`` 5.4 s and 5.2 s, no new
  entry."""
  import subprocess
  import tempfile
  with tempfile.TemporaryDirectory() as tmp:
    path = os.path.join(tmp, "row.json")
    cmd = _child_command(quick, steps, episode_length, variants) + [
        "--sizes", str(n), "--repeats", str(repeats), "--json", path]
    proc = subprocess.run(cmd)
    if proc.returncode != 0 or not os.path.exists(path):
      raise RuntimeError(f"the process timing {n} envs exited with status {proc.returncode}")
    with open(path) as f:
      return json.load(f)["rows"][0]


def run(report: dict, quick: bool, sizes=None, steps=None, episode_length: int = 100,
        repeats: int = 3, variants=VARIANTS, save=None, isolate: bool = False) -> None:
  """Fill ``report`` (the gpu_suite section dict); see the module doc.

  ``isolate``: time each size in its own process (``_measure_in_subprocess``
  says why: after ``precompile_sizes`` every size then loads from the cache,
  and each row's peak memory is its own)."""
  cfg = _config(quick)
  sizes, steps = _sizes_steps(quick, sizes, steps)
  check_variants(variants)  # before the loop, whose errors are recorded per size
  report["device"] = str(jax.devices()[0])
  report["preset"] = "tiny grid/physics, paper lidar/pool" if quick else "paper"
  report["isolated_sizes"] = isolate
  rows = []
  for n in sizes:
    try:
      if isolate:  # the child prints its own progress and row lines
        rows.append(_measure_in_subprocess(quick, n, steps, episode_length, repeats, variants))
      else:
        rows.append(measure(cfg, n, steps, episode_length, repeats, variants,
                            log=lambda d: print(json.dumps(dict(kind="env_progress", **d)),
                                                flush=True)))
    except Exception as e:  # e.g. out of memory at the largest size: record it
      rows.append(dict(num_envs=n, error=f"{type(e).__name__}: {str(e)[:500]}"))
    if not isolate or "error" in rows[-1]:
      print(json.dumps(dict(kind="env", **rows[-1])), flush=True)
    report["rows"] = rows
    ok = [r for r in rows if "error" not in r]
    overheads = [r["auto_reset_overhead"] for r in ok if "auto_reset_overhead" in r]
    if overheads:
      report["auto_reset_overhead_max"] = max(overheads)
    if ok and "resets" in ok[0]:
      report["env_steps_per_s_max"] = max(r["resets"]["env_steps_per_s"] for r in ok)
    if save is not None:  # after every size: a cut-off command keeps what it measured
      save()


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--quick", action="store_true", help="toy sizes (CPU smoke run)")
  p.add_argument("--sizes", default=None, help="comma-separated env counts")
  p.add_argument("--steps", type=int, default=None, help="policy steps per timed call")
  p.add_argument("--episode-length", type=int, default=100,
                 help="episode cap of the 'resets' variant (resets per step = envs / this)")
  p.add_argument("--repeats", type=int, default=3, help="timed calls per variant (best kept)")
  p.add_argument("--variants", default=",".join(VARIANTS),
                 help=f"comma-separated subset of {','.join(VARIANTS)}: plain is the env step "
                      "alone, pool_only adds the task pool's upkeep, resets the fresh-task "
                      "auto-reset too (each variant compiles on its own)")
  p.add_argument("--json", default=None, help="write the report here (after every size)")
  p.add_argument("--isolate", action="store_true",
                 help="time each size in its own process (after --compile-only runs, so "
                      "that every size loads from the cache: one process tracing a second "
                      "size misses it)")
  p.add_argument("--compile-only", action="store_true",
                 help="compile each size's programs into the persistent cache "
                      "(MJX_LOCO_JAX_CACHE=DIR) and print their compile times; time nothing")
  args = p.parse_args(argv)
  sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else None
  jax_cache.enable_from_env()
  variants = tuple(args.variants.split(","))
  if args.compile_only:
    sizes, steps = _sizes_steps(args.quick, sizes, args.steps)
    rows = [precompile(_config(args.quick), n, steps, args.episode_length, variants)
            for n in sizes]
    for row in rows:
      print(json.dumps(dict(kind="env_precompile", **row)), flush=True)
    return rows
  report = {}
  run(report, args.quick, sizes, args.steps, args.episode_length, args.repeats,
      variants, save=lambda: bench_util.write_report(report, args.json), isolate=args.isolate)
  bench_util.write_report(report, args.json)
  return report


if __name__ == "__main__":
  main()
