"""GPU benchmark of the LiDAR heightfield ray cast (issue 5).

``run(report, quick)`` measures, for 4096 environments (each on its own
terrain) with the default 16 x 32 pattern on the default 301 x 301 grid:

* the time of one scan of all environments (exact pyramid walk, pyramid kept
  in the environment state), with and without building the pyramid inside;
* rays per second, and the walk's iteration counts (the batch's worst ray
  sets the loop length under vmap);
* the same for 16 x 64 rays (FACTS.md section 6's anchor pattern) and a
  sweep over pyramid levels;
* a naive 200-sample march (uniform samples over max_range on MuJoCo's
  triangulation, first sample under the surface, linear interpolation) for
  comparison, with its error against the exact cast;
* the amortised cost per policy step with the default refresh interval;
* a tuning sweep (``TUNING``): the batched cast at other block levels,
  window lengths and buffer schedules, with and without a column-major copy
  of the terrains (the result is the same to float
  rounding, ~1e-5 m; only the time changes), to choose the defaults.

Compile times are reported separately and excluded from the timings. The
lead's ``gpu_suite.py`` dumps ``report`` to JSON and divides by its physics
step time. ``quick=True`` runs a toy size (a CPU smoke run).

Usage on its own: ``python benchmarks/gpu_lidar.py [--quick] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import lidar
from mjx_loco.heightfield import GridConfig, encode, height_at


def benchmark_terrains(grid: GridConfig, key: jax.Array, num_envs: int) -> jax.Array:
  """A mix of terrain families, one per environment: (num_envs, nrow, ncol) heights.

  Family = env index mod 4: rugged hills, stairs at a random heading,
  pillars and holes, a cliff with rough ground. Stands in for the terrain
  module's samplers so the benchmark depends on nothing else.
  """
  x = jnp.asarray(grid.x_coords(), jnp.float32)[None, :]
  y = jnp.asarray(grid.y_coords(), jnp.float32)[:, None]

  def one(k, family):
    ks = jax.random.split(k, 8)
    # Rugged: a sum of random sinusoids of 0.3-2 m wavelength.
    freq = jax.random.uniform(ks[0], (12, 2), minval=-20.0, maxval=20.0)
    phase = jax.random.uniform(ks[1], (12,), maxval=2 * math.pi)
    amp = jax.random.uniform(ks[2], (12,), minval=0.005, maxval=0.03)
    rough = jnp.sum(amp[:, None, None] * jnp.sin(freq[:, 0, None, None] * x + freq[:, 1, None, None] * y
                                                 + phase[:, None, None]), axis=0)
    # Stairs: 0.3 m treads, 0.05-0.18 m risers, random heading.
    heading = jax.random.uniform(ks[3], (), maxval=2 * math.pi)
    rise = jax.random.uniform(ks[4], (), minval=0.05, maxval=0.18)
    s = x * jnp.cos(heading) + y * jnp.sin(heading)
    stairs = jnp.clip(jnp.floor((s - 0.5) / 0.3) + 1, 0, 12) * rise
    # Pillars and holes: a random 0.4 m checker of tall and sunk blocks.
    cells = jax.random.uniform(ks[5], (grid.nrow // 10 + 1, grid.ncol // 10 + 1))
    block = cells[(jnp.arange(grid.nrow) // 10)[:, None], (jnp.arange(grid.ncol) // 10)[None, :]]
    pillars = jnp.where(block > 0.9, 0.4 + 3 * (block - 0.9) * 2, jnp.where(block < 0.08, -0.6, 0.0))
    pillars = jnp.where(x * x + y * y < 1.0, 0.0, pillars)
    # Cliff: a 0.8 m drop 1-2 m ahead in a random direction.
    at = jax.random.uniform(ks[6], (), minval=1.0, maxval=2.0)
    cliff = jnp.where(s > at, -0.8, 0.0)
    h = jnp.select([family == 0, family == 1, family == 2], [3 * rough, stairs + 0.3 * rough,
                                                              pillars + 0.3 * rough],
                   cliff + rough)
    return jnp.clip(h, grid.z_min, grid.z_max)

  keys = jax.random.split(key, num_envs)
  return jax.jit(jax.vmap(one))(keys, jnp.arange(num_envs) % 4)


def sensor_poses(cfg: lidar.LidarConfig, grid: GridConfig, heights: jax.Array, key: jax.Array):
  """Per-env LiDAR origins and world directions (E, R, 3) for random standing poses."""
  num_envs = heights.shape[0]
  kx, ky, kyaw = jax.random.split(key, 3)
  # Inside the border band: poses at least 1 m from the grid's edge (3 m on the default).
  reach = min(3.0, min(grid.size_x, grid.size_y) / 2 - 1.0)
  px = jax.random.uniform(kx, (num_envs,), minval=-reach, maxval=reach)
  py = jax.random.uniform(ky, (num_envs,), minval=-reach, maxval=reach)
  yaw = jax.random.uniform(kyaw, (num_envs,), maxval=2 * math.pi)
  ground = jax.vmap(lambda h, a, b: height_at(grid, h, a, b))(heights, px, py)
  pz = ground + 0.56   # the lidar site above the toes at the nominal height
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  zero, one = jnp.zeros_like(c), jnp.ones_like(c)
  rot = jnp.stack([jnp.stack([c, -s, zero], -1), jnp.stack([s, c, zero], -1),
                   jnp.stack([zero, zero, one], -1)], -2)
  dirs = jnp.einsum("eij,rj->eri", rot, jnp.asarray(cfg.sensor_directions(), jnp.float32))
  origins = jnp.broadcast_to(jnp.stack([px, py, pz], -1)[:, None, :], dirs.shape)
  return origins, dirs


def naive_march(grid: GridConfig, heights: jax.Array, origins: jax.Array, directions: jax.Array,
                max_range: float, samples: int = 200) -> jax.Array:
  """The baseline: ``samples`` uniform steps over max_range, first one under the surface.

  Distances are linearly interpolated between the last sample above and the
  first below (inf for a miss). Not exact: it steps over features thinner
  than max_range / samples (5 cm here) and over grazing hits.
  """
  t = jnp.arange(1, samples + 1, dtype=jnp.float32) * (max_range / samples)
  p = origins[..., None, :] + t[:, None] * directions[..., None, :]
  below = p[..., 2] <= height_at(grid, heights, p[..., 0], p[..., 1])
  first = jnp.argmax(below, axis=-1)
  hit = jnp.any(below, axis=-1)

  def gap(k):
    tk = (k + 1).astype(jnp.float32) * (max_range / samples)
    q = origins + tk[..., None] * directions
    return tk, q[..., 2] - height_at(grid, heights, q[..., 0], q[..., 1])

  t1, g1 = gap(first)
  t0, g0 = gap(jnp.maximum(first - 1, 0))
  t0 = jnp.where(first == 0, 0.0, t0)
  g0 = jnp.where(first == 0, origins[..., 2] - height_at(grid, heights, origins[..., 0],
                                                         origins[..., 1]), g0)
  frac = jnp.clip(g0 / jnp.where(g0 - g1 > 0, g0 - g1, 1.0), 0.0, 1.0)
  return jnp.where(hit, t0 + frac * (t1 - t0), jnp.inf)


# (block level, window columns, buffer schedule, column-major copy, round-1
# buffer share). Shorter windows and larger blocks leave more rays
# unresolved after a round (each row reports its continued_fraction), so
# their buffers are sized with headroom over that; a buffer too small costs
# time (the full-batch fallback loop), never accuracy. The copy
# (``lidar.transpose_terrains``, built outside the timing like the pyramid)
# lets rays that run along the rows read contiguous memory in the window;
# the share is ``first_share`` (None: round 1 runs the window for every ray,
# as before 2026-12-14's compaction).
# The last field is the candidate search's span per round (``search_blocks``,
# None: the whole reach, as before 2026-12-18).
_S32 = ((0.06, 2), (0.01, None))
_S16 = ((0.14, 1), (0.04, 1), (0.01, None))
_S16_SHORT = ((0.23, 1), (0.065, 1), (0.02, None))   # 8-block spans leave ~20% after round 1
TUNING = (
    (3, 32, _S32, False, None, None),
    (3, 32, _S32, False, 0.7, None),
    (3, 32, _S32, True, 0.7, None),
    (3, 32, _S32, False, 0.6, None),
    (3, 16, _S16, False, 0.7, None),
    (3, 16, _S16, True, 0.7, None),
    (3, 16, _S16, False, 0.7, 24),
    (3, 16, _S16, False, 0.7, 16),
    (3, 16, _S16, True, 0.7, 16),
    (3, 16, _S16_SHORT, False, 0.7, 8),
    (2, 16, ((0.07, 1), (0.015, None)), False, 0.7, None),
    (2, 16, ((0.07, 1), (0.015, None)), False, 0.7, 32),
)
# Spans whose round counts ``continued_fractions`` reports (deterministic).
SEARCH_SPANS = (None, 24, 20, 16, 12, 8)


def _time(fn, *args, repeats: int) -> tuple[float, float, object]:
  """(compile seconds, median run seconds, output)."""
  t0 = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  compile_s = time.perf_counter() - t0
  return (compile_s, *_median_run(compiled, *args, repeats=repeats))


def _median_run(compiled, *args, repeats: int) -> tuple[float, object]:
  """(median run seconds, output) of an already compiled function."""
  out = jax.block_until_ready(compiled(*args))   # warm-up
  runs = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    runs.append(time.perf_counter() - t0)
  return float(np.median(runs)), out


def benchmark_scene(grid: GridConfig, num_envs: int, cfg: lidar.LidarConfig = lidar.DEFAULT):
  """(heights, hfield data, origins, directions) of the benchmark: key 0's
  terrains, key 1's sensor poses."""
  return _scene_of(grid, benchmark_terrains(grid, jax.random.PRNGKey(0), num_envs), cfg)


def _scene_of(grid: GridConfig, heights: jax.Array, cfg: lidar.LidarConfig):
  """(heights, hfield data, origins, directions): key 1's sensor poses over ``heights``."""
  hfield = jax.jit(jax.vmap(lambda h: encode(grid, h)))(heights)
  origins, dirs = sensor_poses(cfg, grid, heights, jax.random.PRNGKey(1))
  return heights, hfield, origins, dirs


def env_scene(tcfg, num_envs: int, cfg: lidar.LidarConfig = lidar.DEFAULT):
  """(heights, hfield data, origins, directions, family names) on the
  environment's own terrain mix: a task pool of ``tcfg`` (a
  ``terrain.TerrainConfig``; ``terrain.make_task_pool``, key 0: every family
  at its weight's share, at the config's difficulty), with the benchmark's
  sensor poses (key 1). Where ``benchmark_scene`` stands in for the terrain
  module, this is what the env's scans actually meet."""
  from mjx_loco import terrain
  pool = terrain.make_task_pool(jax.random.PRNGKey(0), tcfg, num_envs, chunk=64)
  names = [terrain.FAMILIES[int(f)] for f in np.asarray(pool.family)]
  return (*_scene_of(tcfg.grid, pool.heights, cfg), names)


def window_fractions(grid: GridConfig, hfield, origins, dirs) -> dict:
  """Share of the default pattern's rays that round 1's window runs for
  (``lidar.first_window_rays``), overall and per benchmark family: what
  ``lidar.BATCH_FIRST_SHARE`` must hold. Deterministic (no timing): the
  same on any backend."""
  cfg = lidar.DEFAULT
  num_envs = hfield.shape[0]
  want = np.asarray(jax.jit(lambda h, o, d: lidar.first_window_rays(h, grid, o, d, cfg.max_range))(
      hfield, origins, dirs)).reshape(num_envs, -1)
  names = ("rugged", "stairs", "pillars_holes", "cliff")
  return dict(num_envs=num_envs, overall=float(want.mean()),
              per_family={n: float(want[f::4].mean()) for f, n in enumerate(names)},
              per_env_max=float(want.mean(axis=1).max()), first_share=lidar.BATCH_FIRST_SHARE)


def continued_fractions(grid: GridConfig, hfield, origins, dirs, spans=SEARCH_SPANS,
                        families=None) -> list:
  """Per candidate-search span, the share of the default pattern's rays
  still unresolved after 1, 2 and 3 rounds (what the buffers of
  ``lidar.BATCH_SCHEDULE`` must hold) and the most rounds any ray took.
  ``families`` (a name per env): also the share after round 1 per family.
  Deterministic (no timing): the same on any backend."""
  cfg = lidar.DEFAULT
  rows = []
  for span in spans:
    rounds = np.asarray(jax.jit(lambda h, o, d, sb=span: lidar.raycast_heightfield_batch_stats(
        h, grid, o, d, cfg.max_range, search_blocks=sb)[1])(hfield, origins, dirs))
    rows.append(dict(search_blocks=span, after_round_1=float((rounds > 1).mean()),
                     after_round_2=float((rounds > 2).mean()),
                     after_round_3=float((rounds > 3).mean()), rounds_max=int(rounds.max())))
    if families is not None:
      per_env = (rounds > 1).reshape(len(families), -1).mean(axis=1)
      names = np.asarray(families)
      rows[-1]["after_round_1_per_family"] = {
          n: float(per_env[names == n].mean()) for n in sorted(set(families))}
      rows[-1]["after_round_1_per_env_max"] = float(per_env.max())
  return rows


def family_batch_times(tcfg, num_envs: int, families=None, repeats: int = 5,
                       variants=None) -> dict:
  """The batched cast's time on the env's mixed pool and on single-family
  batches of the same size (what the sequential schedule's phases and the
  single_family ablation scan), with what round 1 leaves in each.

  ``tcfg``: a ``terrain.TerrainConfig`` (its weights make the mixed batch;
  each single-family batch reweights it to that family alone). ``families``:
  names to time alone (default: every family the mix draws). ``variants``:
  name -> keyword arguments of ``lidar.raycast_heightfield_batch_stats``
  (``schedule``, ``overflow_share``, ...), each timed on every batch
  (default: ``{"default": {}}``, the library's defaults). One compiled cast
  per variant serves every batch (same shapes); compile time is excluded.
  Ratios are to the mixed batch under the same variant, so a machine's
  speed cancels. ``after_round_1`` and ``hit_fraction`` are the last
  variant's: the same for every variant unless one changes round 1
  (``search_blocks``)."""
  import dataclasses
  from mjx_loco import terrain
  cfg = lidar.DEFAULT
  grid = tcfg.grid
  variants = dict(variants or {"default": {}})
  if families is None:
    families = [n for n, w in zip(terrain.FAMILIES, tcfg.weight_vector) if w > 0]
  for name in families:
    if name not in terrain.FAMILIES:
      raise ValueError(f"families={families!r}: {name!r} is not a terrain family; "
                       f"accepted: {', '.join(terrain.FAMILIES)}")
  if num_envs < 1:
    raise ValueError(f"num_envs={num_envs} is invalid: accepted values are >= 1")
  batches = {"mixed": tcfg, **{n: dataclasses.replace(tcfg, weights={n: 1.0}) for n in families}}
  build = jax.jit(jax.vmap(lambda h: lidar.build_pyramid(grid, h)))
  scenes = {}
  for name, c in batches.items():   # pyramids built once, outside the timings
    _, hfield, origins, dirs = env_scene(c, num_envs, cfg)[:4]
    scenes[name] = (hfield, build(hfield), origins, dirs)
  rows = {name: dict(batch=name) for name in batches}
  for sname, kwargs in variants.items():
    def cast(data, pyr, o, d, kw=kwargs):
      return lidar.raycast_heightfield_batch_stats(data, grid, o, d, cfg.max_range, pyr, **kw)
    compiled = None
    for name, (hfield, pyr, origins, dirs) in scenes.items():
      if compiled is None:
        t0 = time.perf_counter()
        compiled = jax.jit(cast).lower(hfield, pyr, origins, dirs).compile()
        rows[name][f"{sname}_compile_s"] = time.perf_counter() - t0
      t_s, (dist, rounds) = _median_run(compiled, hfield, pyr, origins, dirs, repeats=repeats)
      rounds = np.asarray(rounds)
      rows[name].update({f"{sname}_cast_s": t_s, f"{sname}_rounds_max": int(rounds.max())})
      rows[name]["after_round_1"] = float((rounds > 1).mean())
      rows[name]["hit_fraction"] = float(np.isfinite(np.asarray(dist)).mean())
    for name in batches:
      rows[name][f"{sname}_ratio_to_mixed"] = (rows[name][f"{sname}_cast_s"]
                                               / rows["mixed"][f"{sname}_cast_s"])
  return dict(device=str(jax.devices()[0].device_kind), backend=jax.default_backend(),
              num_envs=num_envs, grid=list(grid.shape), repeats=repeats,
              pattern=[cfg.channels, cfg.azimuths],
              variants={k: {a: str(b) for a, b in v.items()} for k, v in variants.items()},
              defaults=dict(schedule=str(lidar.BATCH_SCHEDULE),
                            overflow_share=lidar.OVERFLOW_SHARE),
              rows=list(rows.values()))


def run(report: dict, quick: bool, light: bool = False) -> None:
  """Fill ``report`` with LiDAR timings (seconds, rays/s, round counts).

  ``light``: only what issue 5's share needs (the default pattern's batched
  cast, the full scan on every policy step and at the default refresh): no
  16 x 64 pattern, per-env cast, naive march, window shares or tuning sweep,
  each of which compiles on its own (minutes of device time in all)."""
  num_envs = 8 if quick else 4096
  grid = GridConfig(size_x=4.0, size_y=4.0) if quick else GridConfig()
  repeats = 2 if quick else 10
  cfg = lidar.DEFAULT
  key = jax.random.PRNGKey(0)
  heights, hfield, origins_default, dirs_default = benchmark_scene(grid, num_envs, cfg)
  report.update(device=str(jax.devices()[0].device_kind), backend=jax.default_backend(),
                num_envs=num_envs, grid=list(grid.shape), cell=grid.cell, quick=quick,
                pattern=[cfg.channels, cfg.azimuths], max_range=cfg.max_range,
                block_level=lidar.BLOCK_LEVEL, window_columns=lidar.BATCH_WINDOW_COLUMNS,
                batch_schedule=str(lidar.BATCH_SCHEDULE), first_share=lidar.BATCH_FIRST_SHARE,
                refresh_interval=cfg.refresh_interval, light=light)

  build = jax.vmap(lambda h: lidar.build_pyramid(grid, h))
  c_s, t_s, pyramids = _time(build, hfield, repeats=repeats)
  report.update(pyramid_build_s=t_s, pyramid_build_compile_s=c_s)

  def batch_cast(data, pyr, o, d):
    return lidar.raycast_heightfield_batch_stats(data, grid, o, d, cfg.max_range, pyr)

  def per_env_cast(data, pyr, o, d):
    return jax.vmap(lambda h, p, oo, dd: lidar.raycast_heightfield_stats(
        h, grid, oo, dd, cfg.max_range, p))(data, pyr, o, d)

  for azimuths in ((cfg.azimuths,) if quick or light else (cfg.azimuths, 64)):
    pat = lidar.LidarConfig(azimuths=azimuths)
    origins, dirs = sensor_poses(pat, grid, heights, jax.random.PRNGKey(1))
    rays = num_envs * pat.num_rays
    tag = f"{pat.channels}x{azimuths}"
    c_s, t_s, (dist, rounds) = _time(batch_cast, hfield, pyramids, origins, dirs, repeats=repeats)
    rounds = np.asarray(rounds)
    report[f"scan_{tag}_s"] = t_s
    report[f"scan_{tag}_compile_s"] = c_s
    report[f"scan_{tag}_rays_per_s"] = rays / t_s
    report[f"scan_{tag}_hit_fraction"] = float(np.isfinite(np.asarray(dist)).mean())
    report[f"scan_{tag}_rounds_max"] = int(rounds.max())
    report[f"scan_{tag}_continued_fraction"] = float((rounds > 1).mean())
    if light:
      continue

    def with_build(data, o, d):
      return lidar.raycast_heightfield_batch(data, grid, o, d, cfg.max_range)
    _, t_s, _ = _time(with_build, hfield, origins, dirs, repeats=repeats)
    report[f"scan_{tag}_with_pyramid_build_s"] = t_s

    _, t_s, (dist_env, _) = _time(per_env_cast, hfield, pyramids, origins, dirs, repeats=repeats)
    report[f"scan_{tag}_vmapped_per_env_s"] = t_s
    same = np.asarray(dist_env) == np.asarray(dist)
    report[f"scan_{tag}_vmapped_equals_batch"] = float(same.mean())

    march = jax.vmap(lambda h, oo, dd: naive_march(grid, h, oo, dd, cfg.max_range))
    c_s, t_s, naive = _time(march, heights, origins, dirs, repeats=repeats)
    report[f"naive_march200_{tag}_s"] = t_s
    report[f"naive_march200_{tag}_compile_s"] = c_s
    report[f"naive_march200_{tag}_rays_per_s"] = rays / t_s
    exact_d, naive = np.asarray(dist), np.asarray(naive)
    agree = (np.isfinite(exact_d) == np.isfinite(naive))
    both = np.isfinite(exact_d) & np.isfinite(naive)
    report[f"naive_march200_{tag}_hitmiss_agree"] = float(agree.mean())
    report[f"naive_march200_{tag}_within_1cm"] = float(
        (agree & (~both | (np.abs(exact_d - np.where(both, naive, 0)) <= 0.01))).mean())

  # Per policy step: a scan every step (noise and normalisation included), and
  # the default refresh: refresh_interval policy steps of ``update`` (the
  # batch-level cond skips the cast on the other steps), divided by it.
  origins, dirs = origins_default, dirs_default

  def full_scan(data, pyr, o, d, k):
    dist = lidar.raycast_heightfield_batch(data, grid, o, d, cfg.max_range, pyr)
    keys = jax.random.split(k, num_envs)
    return jax.vmap(lambda x, kk: lidar.normalize_ranges(cfg, x, kk))(dist, keys)

  c_s, t_s, first = _time(full_scan, hfield, pyramids, origins, dirs, key, repeats=repeats)
  report["scan_per_policy_step_every_step_s"] = t_s

  def refresh_steps(data, pyr, o, d, k, first):
    state = lidar.init_state(cfg, first)

    def policy_step(st, kk):
      st = lidar.update(cfg, st, lambda: full_scan(data, pyr, o, d, kk))
      return st, None
    state, _ = jax.lax.scan(policy_step, state, jax.random.split(k, cfg.refresh_interval))
    return lidar.observation(cfg, state)

  _, t_s, _ = _time(refresh_steps, hfield, pyramids, origins, dirs, key, first, repeats=repeats)
  report["scan_per_policy_step_default_refresh_s"] = t_s / cfg.refresh_interval

  # The same full scan with the candidate search over the whole reach in one
  # round (``search_blocks=None``, the cast before 2026-12-18): the default
  # span's gain, measured in this process. Same hits, distances to rounding.
  def full_scan_whole_reach(data, pyr, o, d, k):
    dist = lidar.raycast_heightfield_batch_stats(data, grid, o, d, cfg.max_range, pyr,
                                                 search_blocks=None)[0]
    keys = jax.random.split(k, num_envs)
    return jax.vmap(lambda x, kk: lidar.normalize_ranges(cfg, x, kk))(dist, keys)

  _, t_s, whole = _time(full_scan_whole_reach, hfield, pyramids, origins, dirs, key,
                        repeats=repeats)
  report["scan_per_policy_step_every_step_whole_reach_s"] = t_s
  whole, first = np.asarray(whole), np.asarray(first)
  report["whole_reach_hitmiss_agree"] = float(((whole < 1.0) == (first < 1.0)).mean())
  report["whole_reach_max_abs_diff"] = float(np.abs(whole - first).max())
  report["search_blocks"] = lidar.BATCH_SEARCH_BLOCKS
  if light:
    return

  report["round1_window_fraction"] = window_fractions(grid, hfield, origins, dirs)

  # Tuning sweep: the batched cast (pyramids of each level built outside).
  rows = []
  ref = np.asarray(jax.jit(lambda data, pyr, o, d: lidar.raycast_heightfield_batch(
      data, grid, o, d, cfg.max_range, pyr))(hfield, pyramids, origins, dirs))
  hfield_t = jax.jit(lambda h: lidar.transpose_terrains(grid, h))(hfield)
  for block_level, window, schedule, column_major, share, span in (
      TUNING[:3] if quick else TUNING):
    pyr = jax.jit(jax.vmap(lambda h: lidar.build_pyramid(grid, h, block_level)))(hfield)

    def cast(data, data_t, p, o, d, bl=block_level, w=window, sc=schedule, fs=share, sb=span):
      return lidar.raycast_heightfield_batch_stats(data, grid, o, d, cfg.max_range, p,
                                                   block_level=bl, window=w, schedule=sc,
                                                   terrains_t=data_t, first_share=fs,
                                                   search_blocks=sb)
    c_s, t_s, (dist, rounds) = _time(cast, hfield, hfield_t if column_major else None, pyr,
                                     origins, dirs, repeats=repeats)
    dist, rounds = np.asarray(dist), np.asarray(rounds)
    agree = np.isfinite(dist) == np.isfinite(ref)
    both = np.isfinite(dist) & np.isfinite(ref)
    rows.append(dict(block_level=block_level, window=window, schedule=str(schedule),
                     column_major_copy=column_major, first_share=share, search_blocks=span,
                     scan_s=t_s, compile_s=c_s, rays_per_s=num_envs * cfg.num_rays / t_s,
                     continued_fraction=float((rounds > 1).mean()),
                     rounds_max=int(rounds.max()), hitmiss_agree_with_default=float(agree.mean()),
                     max_abs_diff_m=float(np.abs(dist[both] - ref[both]).max()) if both.any() else 0.0))
    print(json.dumps(dict(kind="lidar_tuning", **rows[-1])), flush=True)
  report["tuning"] = rows


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--quick", action="store_true", help="toy size (CPU smoke run)")
  parser.add_argument("--json", default="", help="also write the report to this JSON file")
  parser.add_argument("--light", action="store_true",
                      help="only the default pattern's cast and per-policy-step scan costs")
  parser.add_argument("--window-fractions", type=int, default=0, metavar="ENVS",
                      help="only report round 1's window share for ENVS envs on the default "
                           "grid (no timing; runs on CPU)")
  parser.add_argument("--continued-fractions", type=int, default=0, metavar="ENVS",
                      help="only report, per candidate-search span (SEARCH_SPANS), the share "
                           "of rays left after 1-3 rounds for ENVS envs on the default grid "
                           "(no timing; runs on CPU)")
  parser.add_argument("--terrains", choices=("benchmark", "env"), default="benchmark",
                      help="terrains of --continued-fractions: benchmark (this script's four "
                           "stand-in families, as the timings use) or env (a task pool of the "
                           "environment's own default mix, difficulty 1; also per family)")
  parser.add_argument("--family-batches", type=int, default=0, metavar="ENVS",
                      help="only time the default pattern's batched cast on the env's mixed "
                           "task pool and on single-family pools, ENVS envs each, default "
                           "grid (what the sequential schedule's phases cost; ratios to mixed)")
  parser.add_argument("--families", default="",
                      help="with --family-batches: comma-separated families to time alone "
                           "(default: every family of the default mix)")
  parser.add_argument("--overflow-shares", default="",
                      help="with --family-batches: comma-separated overflow buffer shares "
                           "(lidar.OVERFLOW_SHARE) to time, each its own variant (default: "
                           "the library's)")
  parser.add_argument("--repeats", type=int, default=5,
                      help="with --family-batches: timed runs per batch (median reported)")
  args = parser.parse_args(argv)
  report: dict = {}
  if args.terrains != "benchmark" and not args.continued_fractions:
    parser.error("--terrains applies to --continued-fractions only")
  if (args.families or args.overflow_shares or args.repeats != 5) and not args.family_batches:
    parser.error("--families, --overflow-shares and --repeats apply to --family-batches only")
  if args.repeats < 1:
    parser.error(f"--repeats={args.repeats} is invalid: accepted values are >= 1")
  if args.family_batches:
    from mjx_loco.terrain import TerrainConfig
    families = [f for f in args.families.split(",") if f] or None
    try:
      shares = [float(x) for x in args.overflow_shares.split(",") if x]
      if not all(0.0 < x <= 1.0 for x in shares):
        raise ValueError
    except ValueError:
      parser.error(f"--overflow-shares={args.overflow_shares!r} is invalid: accepted values "
                   "are comma-separated numbers in (0, 1]")
    variants = {f"overflow_{x:g}": dict(overflow_share=x) for x in shares} or None
    report["family_batches"] = family_batch_times(TerrainConfig(), args.family_batches,
                                                  families, repeats=args.repeats,
                                                  variants=variants)
  elif args.window_fractions:
    grid = GridConfig()
    _, hfield, origins, dirs = benchmark_scene(grid, args.window_fractions)
    report["round1_window_fraction"] = window_fractions(grid, hfield, origins, dirs)
  elif args.continued_fractions:
    grid = GridConfig()
    families = None
    if args.terrains == "env":
      from mjx_loco.terrain import TerrainConfig
      _, hfield, origins, dirs, families = env_scene(TerrainConfig(grid=grid),
                                                     args.continued_fractions)
    else:
      _, hfield, origins, dirs = benchmark_scene(grid, args.continued_fractions)
    report.update(num_envs=args.continued_fractions, terrains=args.terrains,
                  continued_fractions=continued_fractions(grid, hfield, origins, dirs,
                                                          families=families))
  else:
    run(report, args.quick, light=args.light)
  text = json.dumps(report, indent=1, sort_keys=True)
  print(text)
  if args.json:
    with open(args.json, "w") as f:
      f.write(text)
  return report


if __name__ == "__main__":
  main()
