"""Everything the issues ask of the GPU, measured in one device command.

    python benchmarks/gpu_suite.py --out benchmarks/results/gpu_suite.json [--peers .peers]
    python benchmarks/gpu_suite.py --quick          # toy sizes, runs on CPU (CI smoke)

Sections (each a key of the JSON report, also printed as one JSON line each):
  physics   batched PD physics steps/s on per-env heightfields for each
            preset and size, compile time, peak device memory per env; a
            "matched" row at the peer's solver settings; shin-collision cost.
  terrain   terrain generation cost (benchmarks/gpu_terrain.py), when present.
  lidar     heightfield ray casting cost (benchmarks/gpu_lidar.py), when present.
  env       env step, fresh-task auto-reset overhead, memory (benchmarks/gpu_env.py).
  train     PPO training env steps/s, learning included (benchmarks/gpu_train.py).
  peers     MuJoCo Playground's Go1 envs measured in the same call, from a
            copy of ../shared/tools/peers (run as a subprocess), and with
            --peer-ppo its own Go1 PPO training throughput.
Physics steps/s counts one environment advancing one physics step; simulated
seconds per second is physics steps/s times the physics timestep.

With MJX_LOCO_JAX_CACHE=DIR the persistent compilation cache is on, and
--precompile-env compiles the env section's sizes in parallel subprocesses
first (compilation is most of a GPU sweep's time), then times them one at a
time from the cache.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import jax  # noqa: E402

import bench_util  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mjx_loco import jax_cache, robot  # noqa: E402
from mjx_loco.heightfield import GridConfig, encode  # noqa: E402




def _terrains(key, grid, n):
  def one(k):
    h = jax.random.uniform(k, grid.shape, minval=-0.05, maxval=0.05)
    return jax.scipy.signal.convolve2d(h, jnp.ones((3, 3)) / 9.0, mode="same")
  return jax.jit(jax.vmap(one))(jax.random.split(key, n))


def physics_throughput(grid, physics, num_envs, policy_steps, label, fuse_static=True):
  """Steps ``num_envs`` robots for ``policy_steps`` policy steps, twice (compile, run).

  ``fuse_static=False``: the toe bodies kept apart from the calves (the model
  before ``robot.build_spec`` fused them), to measure what the fusion buys."""
  mx = robot.put_model(robot.build_model(grid, physics, fuse_static=fuse_static))
  heights = _terrains(jax.random.PRNGKey(0), grid, num_envs)
  hdata = encode(grid, heights)
  qpos = jnp.tile(robot.standing_qpos(z=robot.NOMINAL_HEIGHT + 0.06), (num_envs, 1))
  data = jax.jit(jax.vmap(lambda h, q: robot.reset_data(mx, h, q)))(hdata, qpos)
  stand = jnp.asarray(robot.STANDING_POSE)

  # hdata is an argument, never a closure constant: captured per-env
  # terrains (GBs at 8192 envs) would be baked into the executable.
  @jax.jit
  def run(d, hdata, key):
    def body(carry, _):
      d, k = carry
      k, sub = jax.random.split(k)
      tgt = stand + 0.2 * jax.random.uniform(sub, (num_envs, 12), minval=-1, maxval=1)
      d = jax.vmap(lambda dd, hh, tt: robot.physics_step(mx, dd, hh, tt, physics))(d, hdata, tgt)
      return (d, k), ()
    (d, _), _ = jax.lax.scan(body, (d, key), (), length=policy_steps)
    return d

  peak_before = bench_util.peak_bytes()
  t0 = time.perf_counter()
  d = run(data, hdata, jax.random.PRNGKey(1))
  jax.block_until_ready(d.qpos)
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  d = run(d, hdata, jax.random.PRNGKey(2))
  jax.block_until_ready(d.qpos)
  dt = time.perf_counter() - t0
  env_sps = num_envs * policy_steps / dt
  phys_sps = env_sps * physics.action_repeat
  peak = bench_util.peak_bytes()
  # memory_stats' peak is the process's so far: it is this row's own peak
  # only where this row raised it (else an earlier, bigger row set it).
  own_peak = bench_util.own_peak(peak_before, peak)
  finite = bool(jnp.all(jax.vmap(robot.is_finite)(d)))
  return dict(label=label, num_envs=num_envs, physics_dt=physics.physics_dt,
              action_repeat=physics.action_repeat, iterations=physics.iterations,
              ls_iterations=physics.ls_iterations, shin_collision=physics.shin_collision,
              fuse_static=fuse_static,
              grid=f"{grid.nrow}x{grid.ncol}@{grid.cell}", policy_steps=policy_steps,
              env_steps_per_s=round(env_sps), physics_steps_per_s=round(phys_sps),
              sim_seconds_per_s=round(phys_sps * physics.physics_dt, 1),
              compile_plus_first_run_s=round(compile_s, 1), run_s=round(dt, 3),
              peak_bytes=peak, peak_bytes_is_this_rows=own_peak is not None,
              peak_bytes_per_env=(round(own_peak / num_envs) if own_peak else None),
              finite=finite)


def run_physics(report, quick, sizes, labels=None):
  grid = GridConfig(size_x=4.0, size_y=4.0) if quick else GridConfig()
  steps = 5 if quick else 50
  rows = []
  variants = [("paper", robot.physics_preset("paper")), ("fast", robot.physics_preset("fast"))]
  variants = [v for v in variants if labels is None or v[0] in labels]
  for label, physics in variants:
    for n in sizes:
      rows.append(physics_throughput(grid, physics, n, steps, label))
      print(json.dumps(dict(kind="physics", **rows[-1])), flush=True)
  mid = sizes[len(sizes) // 2]
  # (label, physics, toes fused into the calves)
  extra = [("paper+unfused_toes", robot.physics_preset("paper"), False),
           ("paper+shin_collision", robot.physics_preset("paper", shin_collision=True), True),
           # Playground Go1 rough terrain (go1_mjx_feetonly.xml): sim 0.004 s,
           # ctrl 0.02 s, Newton with 1 iteration and 5 line-search
           # iterations, pyramidal cones, Euler without eulerdamp, 4 foot
           # spheres against the heightfield: the same contact set as ours.
           ("matched_playground_dt", robot.physics_preset(
               "paper", physics_dt=0.004, action_repeat=5, iterations=1, ls_iterations=5), True)]
  for label, physics, fused in extra:
    if labels is not None and label not in labels:
      continue
    rows.append(physics_throughput(grid, physics, mid, steps, label, fuse_static=fused))
    print(json.dumps(dict(kind="physics", **rows[-1])), flush=True)
  report["physics"] = rows


def lidar_share(report):
  """Issue 5's ratio from one report: the scan's cost per policy step over
  the ``paper`` physics policy step (physics step x action_repeat) at the
  same env count, both measured in this process. None without both rows."""
  scan = report.get("lidar") or {}
  n = scan.get("num_envs")
  rows = [r for r in report.get("physics", []) if r.get("label") == "paper"
          and r.get("num_envs") == n]
  keys = ("scan_per_policy_step_every_step_s", "scan_per_policy_step_default_refresh_s")
  if not rows or any(k not in scan for k in keys):
    return None
  step_s = n / rows[0]["env_steps_per_s"]
  share = dict(num_envs=n, physics_policy_step_s=step_s,
               every_step=scan[keys[0]] / step_s, default_refresh=scan[keys[1]] / step_s,
               target_every_step=0.25)
  whole = scan.get("scan_per_policy_step_every_step_whole_reach_s")
  if whole is not None:   # the same scan, candidate search over the whole reach at once
    share["every_step_whole_reach"] = whole / step_s
  return share


def run_optional(report, quick, module, key, **kwargs):
  try:
    mod = importlib.import_module(module)
  except ImportError as e:
    report[key] = {"skipped": f"{module} not importable: {e}"}
    return
  t0 = time.perf_counter()
  sub = {}
  try:
    mod.run(sub, quick, **kwargs)
  except Exception as e:  # one broken section must not lose the others' figures
    sub["error"] = repr(e)[-2000:]
  sub["section_wall_s"] = round(time.perf_counter() - t0, 1)
  report[key] = sub
  print(json.dumps(dict(kind=key, **{k: v for k, v in sub.items()
                                      if isinstance(v, (int, float, str, bool))})), flush=True)


def _json_lines(cmd, name):
  """The JSON lines a peer subprocess prints (echoed), plus its error if it failed."""
  proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
  rows = []
  for line in proc.stdout.splitlines():
    if line.startswith("{"):
      rows.append(json.loads(line))
      print(line, flush=True)
  if proc.returncode != 0:
    rows.append({"env": name, "error": proc.stderr[-2000:]})
  return rows


def run_peers(report, peers_dir, sizes, names, ppo_name=None, ppo_steps=0):
  script = os.path.join(peers_dir, "playground_bench.py")
  if not os.path.exists(script):
    report["peers"] = {"skipped": f"{script} missing"}
    return
  ppo = _json_lines([sys.executable, script, "ppo", ppo_name, str(ppo_steps)],
                     ppo_name) if ppo_name else []
  out = []
  for name in names:
    out += _json_lines([sys.executable, script, "env", name, ",".join(map(str, sizes))], name)
  # The peer's solver settings, for the matched comparison.
  probe = subprocess.run([sys.executable, "-c", (
      "import sys; sys.path.insert(0, %r); import playground_bench; "
      "from mujoco_playground import registry; "
      "c = registry.get_default_config('Go1JoystickRoughTerrain'); c.impl = 'jax'; "
      "e = registry.load('Go1JoystickRoughTerrain', config=c); o = e.mj_model.opt; "
      "print(dict(timestep=o.timestep, iterations=o.iterations, ls_iterations=o.ls_iterations, "
      "solver=int(o.solver), cone=int(o.cone), ngeom=e.mj_model.ngeom))") % peers_dir],
      capture_output=True, text=True, timeout=600)
  report["peers"] = {"env": out, "ppo": ppo, "go1_rough_options": proc_tail(probe)}


def proc_tail(proc):
  return (proc.stdout.strip().splitlines() or [""])[-1] if proc.returncode == 0 else proc.stderr[-1000:]


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--quick", action="store_true", help="toy sizes (CPU smoke test)")
  p.add_argument("--sizes", default=None, help="comma-separated env counts (default 1024,4096,8192,16384)")
  p.add_argument("--sections", default="physics,terrain,lidar,env,train,peers",
                 help="which sections to run, comma-separated")
  p.add_argument("--peers", default=os.path.join(os.path.dirname(HERE), ".peers"),
                 help="folder holding a copy of ../shared/tools/peers")
  p.add_argument("--peer-sizes", default=None, help="env counts for the peers (default: sizes >= 4096)")
  p.add_argument("--peer-envs", default="Go1JoystickRoughTerrain,Go1JoystickFlatTerrain",
                 help="Playground envs to measure beside ours")
  p.add_argument("--peer-ppo", default=None, metavar="ENV",
                 help="also run Playground's own PPO on ENV (e.g. Go1JoystickRoughTerrain)")
  p.add_argument("--peer-ppo-steps", type=int, default=20_000_000,
                 help="env steps of the peer PPO run")
  p.add_argument("--physics", default=None,
                 help="physics rows to run (paper,fast,paper+unfused_toes,paper+shin_collision,"
                      "matched_playground_dt); default all")
  p.add_argument("--lidar-light", action="store_true",
                 help="lidar section: only the default pattern's cast and per-policy-step "
                      "scan costs (no tuning sweep or comparison casts)")
  p.add_argument("--env-variants", default=None,
                 help="env section: comma-separated subset of plain,pool_only,resets")
  p.add_argument("--precompile-env", action="store_true",
                 help="env section: compile every size at once in parallel subprocesses "
                      "into the persistent cache (needs MJX_LOCO_JAX_CACHE=DIR), then time "
                      "the sizes one after the other from the cache")
  p.add_argument("--out", default=None, help="write the JSON report here")
  args = p.parse_args(argv)
  sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else (
      [2, 4] if args.quick else [1024, 4096, 8192, 16384])
  sections = args.sections.split(",")
  env_variants = tuple(args.env_variants.split(",")) if args.env_variants else None
  if env_variants is not None and "env" in sections:
    import gpu_env  # bad variants fail here, before any section compiles
    gpu_env.check_variants(env_variants)
  if args.precompile_env and "env" not in sections:
    raise ValueError(f"--precompile-env needs the env section: sections={args.sections!r}")
  if args.precompile_env and not os.environ.get(jax_cache.ENV_VAR):
    raise ValueError(f"--precompile-env needs the persistent cache: {jax_cache.ENV_VAR} is "
                     "unset (set it to a directory)")
  jax_cache.enable_from_env()  # opt-in, as for training: MJX_LOCO_JAX_CACHE=DIR
  report = dict(device=str(jax.devices()[0]), jax=jax.__version__,
                date=time.strftime("%Y-%m-%d %H:%M:%S"), quick=args.quick, sizes=sizes,
                git=_git_rev(), compile_cache=os.environ.get(jax_cache.ENV_VAR) or None,
                command=" ".join([os.path.basename(sys.argv[0])] + (argv or sys.argv[1:])))
  print(json.dumps({k: report[k] for k in ("device", "jax", "date", "git")}), flush=True)

  def save():  # after every section: a command cut off at its time limit keeps what it measured
    if args.out:
      os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
      with open(args.out, "w") as f:
        json.dump(report, f, indent=1)
  if "physics" in sections:
    run_physics(report, args.quick, sizes, args.physics.split(",") if args.physics else None)
    save()
  if "terrain" in sections:
    run_optional(report, args.quick, "gpu_terrain", "terrain")
    save()
  if "lidar" in sections:
    run_optional(report, args.quick, "gpu_lidar", "lidar", light=args.lidar_light)
    share = lidar_share(report)
    if share is not None:
      report["lidar_share"] = share
      print(json.dumps(dict(kind="lidar_share", **share)), flush=True)
    save()
  if "env" in sections:
    # the env section sweeps --sizes when given (its own default otherwise)
    env_kwargs = {"variants": list(env_variants)} if env_variants else {}
    if args.precompile_env:
      import gpu_env
      pre = gpu_env.precompile_sizes(args.quick, sizes if args.sizes else None, **env_kwargs)
      report["env_precompile"] = pre
      print(json.dumps(dict(kind="env_precompile", **pre)), flush=True)
      save()
      env_kwargs["isolate"] = True  # every size from the cache: gpu_env.run says why
    run_optional(report, args.quick, "gpu_env", "env",
                 sizes=sizes if args.sizes else None, **env_kwargs)
    save()
  if "train" in sections:
    run_optional(report, args.quick, "gpu_train", "train")
    save()
  if "peers" in sections and not args.quick:
    peer_sizes = ([int(s) for s in args.peer_sizes.split(",")] if args.peer_sizes
                  else [s for s in sizes if s >= 4096] or sizes)
    run_peers(report, args.peers, peer_sizes,
              [e for e in args.peer_envs.split(",") if e], args.peer_ppo, args.peer_ppo_steps)
  save()
  return report


def _git_rev():
  if os.environ.get("MJX_LOCO_REV"):  # the device copy of the tree may carry no .git
    return os.environ["MJX_LOCO_REV"]
  try:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          cwd=os.path.dirname(HERE)).stdout.strip() or None
  except OSError:
    return None


if __name__ == "__main__":
  main()
