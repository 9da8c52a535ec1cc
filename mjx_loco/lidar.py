"""Simulated Velodyne VLP-16 LiDAR in pure JAX.

The paper's robot perceives the world only through a VLP-16: 16 channels,
360 deg horizontally, 30 deg vertically, Gaussian range noise, distances
normalised to [0, 1] and flattened. This module provides

* ``LidarConfig``: the scan pattern, the mount and the refresh schedule;
* ``raycast_heightfield``: an exact ray cast against every environment's own
  MuJoCo heightfield (``mjx.ray`` does not intersect heightfields);
* ``raycast_geoms``: ``mjx.ray`` for every other geom (walls, furniture and
  the moving people of the evaluation scenes), the robot excluded;
* ``scan``: world-frame rays from the sensor pose -> noisy, clipped,
  normalised, flattened ranges (misses read 1.0);
* ``LidarState`` / ``init_state`` / ``reset_state`` / ``update`` /
  ``observation``: a scan every ``refresh_interval`` policy steps, holding the
  last one, with an optional short history.

Pattern and ordering
--------------------
Channel ``i`` has elevation ``-fov/2 + i * fov/(channels-1)`` (VLP-16: -15,
-13, ..., +15 deg); azimuth ``j`` is ``360 * j / azimuths`` deg counter-
clockwise from straight ahead. Rays are flattened channel-major:
``ray = i * azimuths + j``, so ``ranges.reshape(channels, azimuths)`` is the
range image with row 0 the lowest channel.

Default mount
-------------
The origin is the trunk's ``lidar`` site, (0.22, 0, 0.13) m in the trunk
frame, i.e. 0.56 m above flat ground at the nominal standing height, 0.02 m
ahead of the front toes (x = 0.20 m). Mounted level, the lowest channel
(-15 deg) first meets flat ground 2.1 m ahead and the robot is blind to a
hole under its feet. The default mount is pitched 36 deg nose down (a
rotation about the trunk's +y axis). The forward column (azimuth 0) then
has depressions 21..51 deg and all its 16 channels hit flat ground between
0.47 m and 1.45 m ahead of the front toes (sensor ranges 0.71 to 1.54 m);
the strip in front of the legs (|y| <= 0.15 m) is sampled from 0.46 m to
1.45 m ahead with gaps of at most 0.16 m. A 30 deg fan 0.56 m up cannot
cover all of 0.3-1.5 m (that takes 20.7..63.4 deg of depression): 36 deg
puts every forward ray inside the band and spans 80% of it; the first
0.16 m of it was in view 0.2-0.3 s earlier at walking speed.
``tests/test_lidar.py`` checks these numbers. The rear rays point upwards
(21..51 deg) and only see tall obstacles; the side rays stay near
horizontal: the trade any pitched 30 deg sensor makes for seeing the ground
in front of the feet.

Heightfield ray cast: algorithm
-------------------------------
MuJoCo's heightfield (``engine_ray.c``, ``mj_rayHfield``) is a solid: a base
box of thickness ``base`` under ``z_min``, and above it a "top box"
``[z_min, z_max]`` holding the surface, two triangles per cell split along
the diagonal from vertex (r, c) to (r+1, c+1), hit from either side; the top
box's four side walls are solid below the edge profile (linear interpolation
of the edge vertices). ``raycast_heightfield`` reproduces all three: the
base box and the side walls in closed form per ray, the surface by a search
along the cells that the ray's ground track crosses.

Along the track the surface is piecewise linear (one piece per triangle), so
a cell is tested exactly by evaluating the ray-to-surface gap where the track
enters the cell, crosses its diagonal and leaves, and interpolating the first
sign change (``_cell_crossing``). Where the track crosses a grid line both
neighbouring cells evaluate the surface with the same formula on the same
two vertices at the same parameter, so the test is watertight without any
tolerance (MuJoCo's own triangle test is not: in double precision it misses
some rays that run exactly along a grid line or through a vertex, see
``tests/test_lidar.py``).

The search is built for a GPU under ``vmap``, where a loop runs until the
slowest ray of the batch is done and every iteration streams the whole
loop state through memory. A cell-by-cell DDA walk with a max-height pyramid
(the textbook choice, tried first) needs few steps on average (~11) but its
slowest rays, which graze rough ground for metres, need 150-350, and the
batch pays for those: 47 ms for 4096 x 16 x 32 rays on an H100, six times
the naive 200-sample march. So the walk is replaced by rounds of two
fixed-size, fully fused reductions that keep no state in memory:

1. candidate search: the 8 x 8-cell blocks (``BLOCK_LEVEL``) along the
   track, two per block column, are tested against the block maxima
   (``build_pyramid``, 38 x 38 per terrain, built once per episode); the
   first block whose maximum the ray dips to is the candidate. The batched
   cast searches 16 block columns a round (``BATCH_SEARCH_BLOCKS``, 5.1 m
   of track); a ray without a candidate there resumes at the span's end;
2. exact window: the next cell columns from the candidate (32 in the
   per-env cast, ``WINDOW_COLUMNS``; 16 in the batched one,
   ``BATCH_WINDOW_COLUMNS``) are tested cell by cell (two cells per column),
   and the first crossing is the hit.

One round resolves ~96% of the rays with 32 columns, ~89% with 16 (hit, or
nothing before range, grid edge or the terrain's highest point; ~87% with
the 16-block search span). The rest, whose window ended without a hit (or
whose span ended without a candidate), are compacted into small buffers
(``BATCH_SCHEDULE``: 14% of the batch for one round, 4% for one, then 1%
until done) so the finishing loop runs over few rays; rays that overflow a
buffer carry on in the next one and finally in a loop that gathers them
``OVERFLOW_SHARE`` (6%) of the batch at a time, so the result never
depends on the buffer sizes.
``raycast_heightfield_batch`` compacts across all environments (the fast
path: 5.4 ms for 4096 x 16 x 32 rays on an H100 on 2026-12-14, 4.3x faster
than the per-env cast under ``vmap`` (23.2 ms) and faster than a naive
200-sample march (7.1 ms), which gets 1.6% of hit/miss wrong; ``benchmarks/gpu_lidar.py``,
``benchmarks/RESULTS.md``); the single-terrain ``raycast_heightfield``
gives the same numbers under ``vmap`` but compacts per environment, whose
share of leftovers varies far more. Heights are read
straight from ``hfield_data`` (decoded per gathered vertex), so a scan never
makes a pass over the terrain.

Observation normaliser
----------------------
The scan is already in [0, 1] and must NOT go through Brax's running
observation normaliser: rays that always read max range (the sky behind the
robot) have a near-zero running std and would be blown up to huge values.
The environment returns it under its own observation key, ``'lidar'``, and
the network factory feeds ``obs['lidar']`` to the LiDAR encoder raw, applying
``preprocess_observations_fn`` (the normaliser) only to the proprioceptive
key, as Brax's own networks do with ``obs_key``. With stock Brax PPO, naming
the key ``'pixels/lidar'`` instead would also keep it out of the running
statistics (``ppo/train.py::_remove_pixels``).

Refresh
-------
A real VLP-16 spins at 5-20 Hz (600 rpm = 10 Hz by default) while the
policy runs at 100 Hz: ``update`` takes a new scan every
``refresh_interval`` policy steps and holds the last one in between. The
sensor clock ``tick`` runs on through episode resets (``reset_state`` only
refills the history with a fresh scan of the new terrain), so every
environment refreshes on the same steps; ``update`` called on the whole
batch (outside ``vmap``) then wraps the scan in a ``lax.cond`` that really
skips the ray cast on the other steps. Inside a ``vmap`` the cond becomes a
select and the scan is computed every step (still correct, no saving).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Callable, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_loco.config_numbers import store_python_numbers
from mjx_loco.heightfield import GridConfig

# ----------------------------------------------------------------------------
# Configuration


def _check_int(name, value, lo, hi):
  if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
    raise ValueError(f"{name}={value!r} is invalid: accepted range is integers in [{lo}, {hi}]")


def _check_float(name, value, lo, hi, lo_open=False):
  ok = (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
        and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi)
  if not ok:
    bracket = "(" if lo_open else "["
    raise ValueError(f"{name}={value!r} is invalid: accepted range is {bracket}{lo}, {hi}]")


@dataclasses.dataclass(frozen=True)
class LidarConfig:
  """Scan pattern, mount and refresh schedule of the simulated VLP-16.

  Attributes:
    channels: number of laser channels (VLP-16: 16).
    vertical_fov_deg: total vertical field of view, channels evenly spread
      over [-fov/2, +fov/2] (VLP-16: 30 deg).
    azimuths: number of horizontal samples over 360 deg (16 x 32 for the
      policy by default; ``FULL_RESOLUTION`` is the real 16 x 1800).
    max_range: range in metres that maps to 1.0 (misses and anything beyond
      read 1.0). 10 m, not the sensor's 100 m, so distances fill [0, 1].
    mount_site: MuJoCo site on the trunk that carries the sensor.
    mount_offset: sensor origin relative to the site, in the site frame (m).
    mount_pitch_deg: nose-down pitch of the sensor about the site's +y axis.
    noise_std: standard deviation of the Gaussian range noise (m).
    refresh_interval: a new scan every this many policy steps.
    history_len: number of scans in the observation, newest first.
  """

  channels: int = 16
  vertical_fov_deg: float = 30.0
  azimuths: int = 32
  max_range: float = 10.0
  mount_site: str = "lidar"
  mount_offset: tuple = (0.0, 0.0, 0.0)
  mount_pitch_deg: float = 36.0
  noise_std: float = 0.02
  refresh_interval: int = 10
  history_len: int = 1

  def __post_init__(self):
    store_python_numbers(self)
    _check_int("channels", self.channels, 1, 256)
    _check_float("vertical_fov_deg", self.vertical_fov_deg, 0.0, 180.0)
    _check_int("azimuths", self.azimuths, 1, 36000)
    _check_float("max_range", self.max_range, 0.0, 1000.0, lo_open=True)
    if not isinstance(self.mount_site, str) or not self.mount_site:
      raise ValueError(f"mount_site={self.mount_site!r} is invalid: accepted values are "
                       "non-empty site names")
    off = tuple(self.mount_offset) if isinstance(self.mount_offset, (tuple, list)) else None
    if off is None or len(off) != 3:
      raise ValueError(f"mount_offset={self.mount_offset!r} is invalid: accepted values are "
                       "3 finite floats in [-1, 1] m")
    for v in off:
      _check_float("mount_offset", v, -1.0, 1.0)
    object.__setattr__(self, "mount_offset", tuple(float(v) for v in off))
    _check_float("mount_pitch_deg", self.mount_pitch_deg, -90.0, 90.0)
    _check_float("noise_std", self.noise_std, 0.0, 10.0)
    _check_int("refresh_interval", self.refresh_interval, 1, 100000)
    _check_int("history_len", self.history_len, 1, 64)

  @property
  def num_rays(self) -> int:
    return self.channels * self.azimuths

  @property
  def observation_size(self) -> int:
    """Length of ``observation(cfg, state)``: history_len x channels x azimuths."""
    return self.history_len * self.num_rays

  def elevations_deg(self) -> np.ndarray:
    if self.channels == 1:
      return np.zeros(1)
    return np.linspace(-self.vertical_fov_deg / 2, self.vertical_fov_deg / 2, self.channels)

  def azimuths_deg(self) -> np.ndarray:
    return 360.0 * np.arange(self.azimuths) / self.azimuths

  def sensor_directions(self) -> np.ndarray:
    """Unit ray directions in the mount-site frame, (num_rays, 3), channel-major."""
    el = np.deg2rad(self.elevations_deg())[:, None]
    az = np.deg2rad(self.azimuths_deg())[None, :]
    local = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                      np.sin(el) * np.ones_like(az)], axis=-1).reshape(-1, 3)
    return local @ pitch_matrix(self.mount_pitch_deg).T


def pitch_matrix(pitch_deg: float) -> np.ndarray:
  """Rotation about +y by ``pitch_deg``: positive pitches +x downwards."""
  p = math.radians(pitch_deg)
  return np.array([[math.cos(p), 0.0, math.sin(p)],
                   [0.0, 1.0, 0.0],
                   [-math.sin(p), 0.0, math.cos(p)]])


DEFAULT = LidarConfig()
# The real sensor's resolution (0.2 deg at 10 Hz), Isaac Lab's VLP-16 preset.
FULL_RESOLUTION = LidarConfig(azimuths=1800)
PRESETS = {"default": DEFAULT, "full": FULL_RESOLUTION}


def preset(name: str, **overrides) -> LidarConfig:
  """``default``: 16 x 32 for the policy. ``full``: the real 16 x 1800."""
  if name not in PRESETS:
    raise ValueError(f"preset={name!r} is invalid: accepted values are {tuple(PRESETS)}")
  return dataclasses.replace(PRESETS[name], **overrides)


# ----------------------------------------------------------------------------
# Heightfield access


class _Heights(NamedTuple):
  """A flat heightfield and the affine map from its values to metres."""

  flat: jax.Array     # (nrow * ncol,)
  scale: float        # metres per stored unit (1 for heights, z_range for data)
  offset: float       # metres at stored value 0 (0 for heights, z_min for data)
  # Optional column-major copy (same values, ``transpose_terrains``): rays
  # whose ground track runs along the rows read it, so the window's loads
  # along their major axis are contiguous in memory, as for the others.
  flat_t: Optional[jax.Array] = None


def _as_heights(grid: GridConfig, terrain: jax.Array) -> _Heights:
  """Heights ``(nrow, ncol)`` in metres, or MuJoCo ``hfield_data`` ``(nrow*ncol,)``."""
  terrain = jnp.asarray(terrain, jnp.float32)
  if terrain.shape == grid.shape:
    return _Heights(terrain.reshape(-1), 1.0, 0.0)
  if terrain.shape == (grid.nrow * grid.ncol,):
    return _Heights(terrain, float(grid.z_range), float(grid.z_min))
  raise ValueError(f"terrain shape {terrain.shape} is invalid: accepted shapes are "
                   f"{grid.shape} (heights in m) or {(grid.nrow * grid.ncol,)} (hfield data)")


def _metres(grid: GridConfig, hf: _Heights, stored: jax.Array) -> jax.Array:
  # Clipped like MuJoCo sees it: encode() clips the data to [0, 1].
  return jnp.clip(hf.offset + hf.scale * stored, grid.z_min, grid.z_max)


def _height(grid: GridConfig, hf: _Heights, index: jax.Array) -> jax.Array:
  return _metres(grid, hf, hf.flat[index])


def transpose_terrains(grid: GridConfig, terrains: jax.Array) -> jax.Array:
  """Column-major copies of a batch of terrains, ``(E, nrow * ncol)``.

  ``terrains`` as ``raycast_heightfield_batch`` takes them (heights ``(E,
  nrow, ncol)`` or hfield data ``(E, nrow * ncol)``); entry ``c * nrow + r``
  of row e is vertex (r, c) of terrain e. Pass it as ``terrains_t``: the
  result is unchanged (bitwise), only the memory access pattern differs.
  """
  terrains = jnp.asarray(terrains, jnp.float32)
  return terrains.reshape(terrains.shape[0], *grid.shape).transpose(0, 2, 1).reshape(
      terrains.shape[0], -1)


# Coarse blocks of the candidate search: 2**BLOCK_LEVEL cells a side (8 x 8
# cells = 0.32 m on the default grid).
BLOCK_LEVEL = 3
# Cell columns tested exactly per round, from the first candidate block on:
# the per-env cast and the batched one. A shorter window leaves more rays
# for later rounds (11% after round 1 with 16 columns, 4% with 32, on 4096
# benchmark terrains) but each round is cheaper; over a whole batch, whose
# leftovers are compacted, 16 columns won on an H100 (5.39 vs 6.41 ms for
# 4096 x 16 x 32 rays in one call, same hits and distances; the sweep of
# ``benchmarks/gpu_lidar.py``, ``benchmarks/RESULTS.md``, revision 8396f3b).
WINDOW_COLUMNS = 32
BATCH_WINDOW_COLUMNS = 16
# Rays still unresolved after the first round continue in compacted buffers:
# (share of the batch, rounds), the last entry looping until all are done.
# The first buffer has headroom over what round 1 leaves (batched, 16-column
# window: 11.2% on 4096 benchmark terrains, the sweep's continued_fraction);
# the later ones are smaller because each round resolves most of what is
# left (their fill is not measured: an overflow costs time, never accuracy).
# A single environment's share varies much more (up to ~40% with 32
# columns), hence larger per-environment buffers.
BATCH_SCHEDULE = ((0.14, 1), (0.04, 1), (0.01, None))
PER_ENV_SCHEDULE = ((0.25, 2), (0.06, None))
# Rays that overflow every buffer of the schedule are gathered again, this
# share of the batch at a time, each buffer run until its rays are done.
# Only a forest-only batch overflows on the env's terrains: its cast took
# 1.8x the mixed pool's with 6%, 1.6x with 14% (within noise), 2.3x with
# 25% on CPU (``python benchmarks/gpu_lidar.py --family-batches 256
# --overflow-shares 0.06,0.14,0.25``, RESULTS.md); the GPU is unmeasured.
OVERFLOW_SHARE = 0.06
# Round 1 of the batched cast runs the exact window only for rays whose
# candidate search found a block (``first_window_rays``: 53% of the default
# pattern's rays on 64 benchmark terrains, 45-68% per family, 100% for the
# worst single env; ``python benchmarks/gpu_lidar.py --window-fractions 64``);
# the rest point upwards, run out of range or leave the grid first. They are
# compacted into a buffer of this share of the batch; a batch with more
# candidates than fit takes the uncompacted window (a runtime branch, never
# a wrong answer). None: every ray runs the window.
BATCH_FIRST_SHARE = 0.7
# Block columns one round's candidate search spans in the batched cast
# (None: the whole reach, 34 block columns for 10 m on the default grid).
# Every ray pays for the whole span in round 1, though most of the default
# pattern's rays point down and find their candidate within a few block
# columns; a ray with no candidate in its span resumes at the span's end in
# the compacted later rounds. 16 leaves 12.9%
# of the rays after round 1 (11.2% with the whole reach), inside the first
# buffer's 14%; 12 or fewer overflow it (``python benchmarks/gpu_lidar.py
# --continued-fractions 4096``). On the env's own terrain mix it leaves
# 3.8%, but 23.6% on forest (a tree's block is a candidate for every ray
# below its top): a forest-only batch (sequential schedule,
# single_family) overflows the first buffer, which costs time, not
# accuracy (``--terrains env``, RESULTS.md): 1.8x the mixed pool's cast on
# CPU with the overflow loop (``OVERFLOW_SHARE``), 6.2x before it. On CPU
# the cast takes 20-33% less time than with the whole reach (two runs of
# ``benchmarks/test_bench_lidar.py``, RESULTS.md); on an H200 a full scan
# of 4096 envs takes 3.43 vs 4.84 ms, 18.1% vs 25.5% of the paper physics
# step (``gpu_suite.py --sections physics,lidar --lidar-light``, revision
# 231b856, RESULTS.md).
BATCH_SEARCH_BLOCKS = 16


def _block_shape(grid: GridConfig, block_level: int) -> tuple[int, int]:
  size = 2 ** block_level
  return -(-(grid.nrow - 1) // size), -(-(grid.ncol - 1) // size)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HeightPyramid:
  """Block maxima of one terrain (build once per episode, keep in the env state).

  ``block_max[br * nbc + bc]`` is the highest point (metres) of the block of
  2^block_level x 2^block_level cells at block row ``br``, block column
  ``bc``; ``top`` is the highest point of the whole terrain.
  """

  block_max: jax.Array
  top: jax.Array


def build_pyramid(grid: GridConfig, terrain: jax.Array, block_level: int = BLOCK_LEVEL
                  ) -> HeightPyramid:
  """Block maxima of ``terrain`` (heights or hfield data) for the ray cast."""
  _check_int("block_level", block_level, 0, 8)
  hf = _as_heights(grid, terrain)
  h = _height(grid, hf, jnp.arange(grid.nrow * grid.ncol)).reshape(grid.shape)
  cell_max = jnp.maximum(jnp.maximum(h[:-1, :-1], h[:-1, 1:]), jnp.maximum(h[1:, :-1], h[1:, 1:]))
  size = 2 ** block_level
  nbr, nbc = _block_shape(grid, block_level)
  padded = jnp.pad(cell_max, ((0, nbr * size - cell_max.shape[0]), (0, nbc * size - cell_max.shape[1])),
                   constant_values=-jnp.inf)
  block_max = jnp.max(padded.reshape(nbr, size, nbc, size), axis=(1, 3))
  return HeightPyramid(block_max=block_max.reshape(-1), top=jnp.max(cell_max))


def _check_pyramid(grid: GridConfig, pyramid: HeightPyramid, block_level: int) -> None:
  """A pyramid of another block level would be read at wrong indices and
  skip real hits: refuse it (its block count tells the level)."""
  _check_int("block_level", block_level, 0, 8)
  nbr, nbc = _block_shape(grid, block_level)
  got = np.shape(pyramid.block_max)[-1]
  if got != nbr * nbc:
    raise ValueError(f"pyramid block_max has {got} blocks per terrain, but block_level="
                     f"{block_level} on this grid needs {nbr * nbc} ({nbr} x {nbc}): build it "
                     f"with build_pyramid(grid, terrain, block_level={block_level})")


# ----------------------------------------------------------------------------
# Heightfield ray cast

# Slack that keeps the candidate search conservative against float32
# rounding (metres): a block is only ruled out when the ray clears its
# maximum by this much.
_SKIP_MARGIN = 1e-4
_TINY = 1e-12


def _slab(p, d, lo, hi):
  """Parameter interval where ``lo <= p + t d <= hi`` (empty: enter > exit)."""
  safe = jnp.where(d == 0, 1.0, d)
  t1, t2 = (lo - p) / safe, (hi - p) / safe
  inside = (p >= lo) & (p <= hi)
  enter = jnp.where(d == 0, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
  leave = jnp.where(d == 0, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
  return enter, leave


def _box_faces(o, d, lo, hi):
  """MuJoCo ``ray_box`` per face, order (-x, +x, -y, +y, -z, +z).

  The parameter at which the ray meets each face plane, where that is >= 0
  and inside the face rectangle, else inf (``all[]`` in engine_ray.c).
  """
  out = []
  for axis in range(3):
    a, b = [i for i in range(3) if i != axis]
    usable = jnp.abs(d[axis]) > _TINY
    safe = jnp.where(usable, d[axis], 1.0)
    for bound in (lo[axis], hi[axis]):
      t = (bound - o[axis]) / safe
      pa, pb = o[a] + t * d[a], o[b] + t * d[b]
      ok = usable & (t >= 0) & (pa >= lo[a]) & (pa <= hi[a]) & (pb >= lo[b]) & (pb <= hi[b])
      out.append(jnp.where(ok, t, jnp.inf))
  return out


def _side_walls(grid, hf, o, d, h_base):
  """Nearest hit on the top box's side walls below the edge profile."""
  hx, hy = grid.size_x / 2, grid.size_y / 2
  nrow, ncol = grid.shape
  faces = _box_faces(o, d, (-hx, -hy, grid.z_min), (hx, hy, grid.z_max))
  best = jnp.inf
  for i in range(4):
    t = faces[i]
    p = o + jnp.where(jnp.isfinite(t), t, 0.0) * d
    if i < 2:   # walls normal to x: column 0 or ncol-1, profile along rows
      s = (p[1] + hy) / grid.cell
      s0 = jnp.clip(jnp.floor(s), 0, nrow - 2)
      i0 = s0.astype(jnp.int32) * ncol + (0 if i == 0 else ncol - 1)
      i1 = i0 + ncol
    else:       # walls normal to y: row 0 or nrow-1, profile along columns
      s = (p[0] + hx) / grid.cell
      s0 = jnp.clip(jnp.floor(s), 0, ncol - 2)
      i0 = (0 if i == 2 else nrow - 1) * ncol + s0.astype(jnp.int32)
      i1 = i0 + 1
    profile = (_height(grid, hf, h_base + i0) * (s0 + 1 - s)
               + _height(grid, hf, h_base + i1) * (s - s0))
    best = jnp.minimum(best, jnp.where(jnp.isfinite(t) & (p[2] < profile), t, jnp.inf))
  return best


def _cell_crossing(ray, c, r, h00, h10, h01, h11) -> jax.Array:
  """First parameter in cell (r, c) where the ray meets the surface, or inf.

  Along the ray's ground track the surface is piecewise linear: linear in
  each of the cell's two triangles (MuJoCo's diagonal from vertex (r, c) to
  (r+1, c+1)), with breaks where the track enters the cell, crosses the
  diagonal and leaves. The gap between ray and surface is evaluated at those
  breaks and the first sign change (from the side the ray started on) is
  interpolated, which is exact. Watertight: where the track crosses a grid
  line, both cells evaluate the surface there with the same formula on the
  same two vertices at the same parameter, bitwise, so no ray slips through
  between cells or triangles, and no tolerance is needed.
  """
  cf, rf = c.astype(jnp.float32), r.astype(jnp.float32)
  eu, lu = _slab(ray.u0, ray.du, cf, cf + 1.0)
  ev, lv = _slab(ray.v0, ray.dv, rf, rf + 1.0)
  enter = jnp.maximum(eu, ev)
  leave = jnp.minimum(lu, lv)
  # A vertical ray stays at one point of the ground: its stretch is t_start..t_stop.
  t_lo = jnp.maximum(enter, ray.t_start)
  t_hi = jnp.where(jnp.isfinite(leave), leave, ray.t_stop)

  def fu(t):
    return ray.u0 + t * ray.du - cf

  def fv(t):
    return ray.v0 + t * ray.dv - rf

  def on_column_line(t, right):    # the cell's edge u = c (left) or u = c + 1 (right)
    a, b = jnp.where(right, h10, h00), jnp.where(right, h11, h01)
    return a + fv(t) * (b - a)

  def on_row_line(t, top):         # the cell's edge v = r (bottom) or v = r + 1 (top)
    a, b = jnp.where(top, h01, h00), jnp.where(top, h11, h10)
    return a + fu(t) * (b - a)

  def inside(t):                   # an interior point (where the ray starts)
    x, y = fu(t), fv(t)
    upper = h00 + x * (h11 - h01) + y * (h01 - h00)
    lower = h00 + x * (h10 - h00) + y * (h11 - h10)
    return jnp.where(y >= x, upper, lower)

  surf_lo = jnp.where(ray.t_start >= enter, inside(t_lo),
                      jnp.where(eu >= ev, on_column_line(t_lo, ray.du < 0),
                                on_row_line(t_lo, ray.dv < 0)))
  surf_hi = jnp.where(~jnp.isfinite(leave), inside(t_hi),
                      jnp.where(lu <= lv, on_column_line(t_hi, ray.du > 0),
                                on_row_line(t_hi, ray.dv > 0)))
  slope = ray.du - ray.dv
  t_d = ((ray.v0 - rf) - (ray.u0 - cf)) / jnp.where(slope != 0, slope, 1.0)
  split = (slope != 0) & (t_d > t_lo) & (t_d < t_hi)
  t_mid = jnp.where(split, t_d, t_lo)
  surf_mid = h00 + fu(t_mid) * (h11 - h00)       # on the diagonal fu = fv

  def gap(t, surface):             # > 0 on the side the ray started on
    return ray.side * (ray.z0 + t * ray.dz - surface)

  g_lo = gap(t_lo, surf_lo)
  g_mid = jnp.where(split, gap(t_mid, surf_mid), g_lo)
  g_hi = gap(t_hi, surf_hi)

  def cross(ta, tb, ga, gb):       # ga > 0 >= gb: the linear gap's zero
    return ta + (tb - ta) * ga / jnp.where(ga - gb > 0, ga - gb, 1.0)

  hit = jnp.where(g_lo <= 0, t_lo,
                  jnp.where(g_mid <= 0, cross(t_lo, t_mid, g_lo, g_mid),
                            jnp.where(g_hi <= 0, cross(t_mid, t_hi, g_mid, g_hi), jnp.inf)))
  return jnp.where(t_lo <= t_hi, hit, jnp.inf)


class _Ray(NamedTuple):
  """One ray in the grid's cell units, split into major/minor ground axes.

  The major axis is the one the ground track advances faster along (u =
  columns = x, or v = rows = y), so the track crosses at most two cells
  (two blocks) of every column (block column) along it.
  """

  u0: jax.Array
  v0: jax.Array
  du: jax.Array
  dv: jax.Array
  z0: jax.Array
  dz: jax.Array
  major_u: jax.Array   # bool
  t_start: jax.Array   # where the track enters the grid and the terrain's z range
  t_stop: jax.Array    # where it leaves them, or max range, or a base/wall hit
  t_solid: jax.Array   # nearest base-box or side-wall hit (inf if none)
  h_base: jax.Array    # offset of this ray's terrain in the flat heights
  b_base: jax.Array    # offset of this ray's terrain in the flat block maxima
  side: jax.Array      # +1: the ray starts above the surface, -1: below (inside)


def _setup(grid: GridConfig, hf: _Heights, origin, direction, max_range, top, h_base,
           b_base) -> _Ray:
  nrow, ncol = grid.shape
  hx, hy = grid.size_x / 2, grid.size_y / 2
  o = origin.astype(jnp.float32)
  d = direction.astype(jnp.float32)
  # Base box and side walls in closed form (mj_rayHfield's ray_box parts).
  t_base = jnp.min(jnp.stack(_box_faces(o, d, (-hx, -hy, grid.z_min - grid.base),
                                        (hx, hy, grid.z_min))))
  t_solid = jnp.minimum(t_base, _side_walls(grid, hf, o, d, h_base))
  u0, v0 = (o[0] + hx) / grid.cell, (o[1] + hy) / grid.cell
  du, dv = d[0] / grid.cell, d[1] / grid.cell
  eu, lu = _slab(u0, du, 0.0, ncol - 1.0)
  ev, lv = _slab(v0, dv, 0.0, nrow - 1.0)
  # Above the terrain's highest point nothing can be hit: clip the z range.
  ez, lz = _slab(o[2], d[2], grid.z_min, jnp.minimum(top + _SKIP_MARGIN, grid.z_max))
  t_start = jnp.maximum(jnp.maximum(eu, ev), jnp.maximum(ez, 0.0))
  t_stop = jnp.minimum(jnp.minimum(jnp.minimum(lu, lv), lz), jnp.minimum(max_range, t_solid))
  # Which side of the surface the walk starts on (MuJoCo's triangles are
  # two-sided: a ray from inside the solid meets the surface from below).
  t0 = jnp.where(jnp.isfinite(t_start), t_start, 0.0)
  us = jnp.clip(u0 + t0 * du, 0.0, ncol - 1.0)
  vs = jnp.clip(v0 + t0 * dv, 0.0, nrow - 1.0)
  c = jnp.clip(jnp.floor(us), 0, ncol - 2).astype(jnp.int32)
  r = jnp.clip(jnp.floor(vs), 0, nrow - 2).astype(jnp.int32)
  x, y = us - c, vs - r
  i00 = h_base + r * ncol + c
  h00, h10 = _height(grid, hf, i00), _height(grid, hf, i00 + 1)
  h01, h11 = _height(grid, hf, i00 + ncol), _height(grid, hf, i00 + ncol + 1)
  ground = jnp.where(y >= x, h00 + x * (h11 - h01) + y * (h01 - h00),
                     h00 + x * (h10 - h00) + y * (h11 - h10))
  side = jnp.where(o[2] + t0 * d[2] >= ground, 1.0, -1.0).astype(jnp.float32)
  return _Ray(u0, v0, du, dv, o[2], d[2], jnp.abs(du) >= jnp.abs(dv), t_start, t_stop, t_solid,
              h_base, b_base, side)


def _axes(ray: _Ray):
  """(a0, da, b0, db): major and minor coordinate and rate."""
  a0 = jnp.where(ray.major_u, ray.u0, ray.v0)
  da = jnp.where(ray.major_u, ray.du, ray.dv)
  b0 = jnp.where(ray.major_u, ray.v0, ray.u0)
  db = jnp.where(ray.major_u, ray.dv, ray.du)
  return a0, da, b0, db


def _first_index(lowest, rate):
  """Lowest cell (or block) index a stretch of the minor coordinate touches.

  ``lowest`` is the stretch's smallest coordinate. Moving down (rate < 0)
  from exactly an integer the ray is in the cell below, as the slab tests in
  ``_cell_crossing`` see it; this matters for rays running along a grid line.
  """
  return jnp.where(rate < 0, jnp.ceil(lowest) - 1, jnp.floor(lowest)).astype(jnp.int32)


def _first_candidate(grid: GridConfig, block_level: int, num_block_columns: int,
                     block_max: jax.Array, ray: _Ray, t_from):
  """The first block after ``t_from`` that the ray could hit, within a span.

  A block is a candidate when the ray's lowest point over its stretch in the
  block is not above the block's maximum. Blocks are enumerated by major
  block column, two block rows each, as one fixed-size reduction over
  ``num_block_columns`` block columns from the one holding ``t_from``.

  Returns (entry parameter of the candidate or inf, parameter where the
  span's last block column ends, whether the span covers the rest of the
  ray's stretch). Without a candidate in a span that does not cover the
  rest, the search resumes at the span's end in a later round.
  """
  size = 2 ** block_level
  nbr, nbc = _block_shape(grid, block_level)
  a0, da, b0, db = _axes(ray)
  n_a = jnp.where(ray.major_u, grid.ncol - 1, grid.nrow - 1)
  n_b = jnp.where(ray.major_u, grid.nrow - 1, grid.ncol - 1)
  blocks_a = jnp.where(ray.major_u, nbc, nbr)
  blocks_b = jnp.where(ray.major_u, nbr, nbc)
  step = jnp.where(da >= 0, 1, -1)
  ka0 = jnp.clip(jnp.floor((a0 + t_from * da) / size).astype(jnp.int32), 0, blocks_a - 1)
  ka = ka0 + step * jnp.arange(num_block_columns, dtype=jnp.int32)
  col_ok = (ka >= 0) & (ka < blocks_a)
  enter, leave = _slab(a0, da, (ka * size).astype(jnp.float32),
                       jnp.minimum(ka * size + size, n_a).astype(jnp.float32))
  t0 = jnp.maximum(enter, t_from)
  t1 = jnp.minimum(leave, ray.t_stop)
  # A ray lying exactly on the far edge (b == n_b) belongs to the last block.
  kb_lo = jnp.minimum(_first_index(jnp.minimum(b0 + t0 * db, b0 + t1 * db) / size, db),
                      blocks_b - 1)
  best = jnp.full(ka.shape, jnp.inf, jnp.float32)
  for row in range(2):   # |db| <= |da|: the track spans <= one block of b per block column
    kb = kb_lo + row
    r_enter, r_leave = _slab(b0, db, (kb * size).astype(jnp.float32),
                             jnp.minimum(kb * size + size, n_b).astype(jnp.float32))
    s0, s1 = jnp.maximum(t0, r_enter), jnp.minimum(t1, r_leave)
    ok = col_ok & (kb >= 0) & (kb < blocks_b) & (s0 <= s1)
    z_low = jnp.minimum(ray.z0 + s0 * ray.dz, ray.z0 + s1 * ray.dz)
    bc = jnp.where(ray.major_u, ka, kb)
    br = jnp.where(ray.major_u, kb, ka)
    top = block_max[ray.b_base + jnp.clip(br * nbc + bc, 0, nbr * nbc - 1)]
    best = jnp.minimum(best, jnp.where(ok & (z_low <= top + _SKIP_MARGIN), s0, jnp.inf))
  # A vertical ray (no ground motion) stays in its first block column.
  still = da == 0
  span_end = jnp.where(still, jnp.inf, leave[-1])
  at_edge = jnp.where(step > 0, ka[-1] >= blocks_a - 1, ka[-1] <= 0)
  return jnp.min(best), span_end, still | at_edge | (span_end >= ray.t_stop)


def _window(grid: GridConfig, hf: _Heights, num_columns: int, ray: _Ray, t_from):
  """Exact triangle tests over ``num_columns`` cell columns from ``t_from``.

  Returns (first hit parameter or inf, parameter where the window ends,
  whether the window reached the end of the ray's stretch in the grid).
  The first column is one before the one holding ``t_from``, so rounding at
  a column boundary never skips a cell.
  """
  nrow, ncol = grid.shape
  a0, da, b0, db = _axes(ray)
  n_a = jnp.where(ray.major_u, ncol - 1, nrow - 1)
  n_b = jnp.where(ray.major_u, nrow - 1, ncol - 1)
  step = jnp.where(da >= 0, 1, -1)
  ja = (jnp.floor(a0 + t_from * da).astype(jnp.int32) - step
        + step * jnp.arange(num_columns, dtype=jnp.int32))
  enter, leave = _slab(a0, da, ja.astype(jnp.float32), (ja + 1).astype(jnp.float32))
  # A vertical ray (no ground motion) stays in its column for its whole stretch.
  still = da == 0
  enter = jnp.where(still, t_from, enter)
  leave = jnp.where(still, ray.t_stop, leave)
  # A ray lying exactly on the far edge (b == n_b, e.g. vertical at y = +size_y / 2)
  # is in the last cell row; beyond it the slab tests reject the cell.
  rb0 = jnp.minimum(_first_index(jnp.minimum(b0 + enter * db, b0 + leave * db), db), n_b - 1)
  col_ok = (ja >= 0) & (ja < n_a) & (enter <= leave)

  def vertex(x, y):   # height at major offset x, minor offset y from (ja, rb0)
    a, b = ja + x, rb0 + y
    col = jnp.clip(jnp.where(ray.major_u, a, b), 0, ncol - 1)
    row = jnp.clip(jnp.where(ray.major_u, b, a), 0, nrow - 1)
    if hf.flat_t is None:
      return _height(grid, hf, ray.h_base + row * ncol + col)
    # Both copies are gathered (jnp.where evaluates both sides); the unused
    # one at a single address per ray, which costs one load per warp.
    row_major = hf.flat[jnp.where(ray.major_u, ray.h_base + row * ncol + col, ray.h_base)]
    col_major = hf.flat_t[jnp.where(ray.major_u, ray.h_base, ray.h_base + col * nrow + row)]
    return _metres(grid, hf, jnp.where(ray.major_u, row_major, col_major))

  v = {(x, y): vertex(x, y) for x in (0, 1) for y in (0, 1, 2)}
  best = jnp.full(ja.shape, jnp.inf, jnp.float32)
  for i in range(2):
    rb = rb0 + i
    c = jnp.where(ray.major_u, ja, rb)
    r = jnp.where(ray.major_u, rb, ja)
    h00, h11 = v[(0, i)], v[(1, i + 1)]
    h10 = jnp.where(ray.major_u, v[(1, i)], v[(0, i + 1)])   # vertex (r, c + 1)
    h01 = jnp.where(ray.major_u, v[(0, i + 1)], v[(1, i)])   # vertex (r + 1, c)
    hit = _cell_crossing(ray, c, r, h00, h10, h01, h11)
    ok = col_ok & (rb >= 0) & (rb < n_b)
    best = jnp.minimum(best, jnp.where(ok, hit, jnp.inf))
  t_hit = jnp.min(best)
  t_hit = jnp.where(t_hit <= ray.t_stop, t_hit, jnp.inf)
  last = ja[-1]
  t_end = jnp.where(still, ray.t_stop, leave[-1])
  at_edge = jnp.where(step > 0, last >= n_a - 1, last <= 0)
  return t_hit, t_end, at_edge | (t_end >= ray.t_stop) | still


def _round(grid, hf, block_max, block_level, num_block_columns, window, ray: _Ray, t_from):
  """Candidate search then one exact window: (hit or inf, resume at, done)."""
  search = _first_candidate(grid, block_level, num_block_columns, block_max, ray, t_from)
  return _window_from(grid, hf, window, ray, t_from, search)


def _window_from(grid, hf, window, ray: _Ray, t_from, search):
  """The exact window from a candidate; without one no hit, and the ray
  resumes at the search span's end unless the span covered the rest."""
  t_cand, span_end, span_done = search
  none = ~(t_cand <= ray.t_stop)
  t_hit, t_end, finished = _window(grid, hf, window, ray, jnp.where(none, t_from, t_cand))
  t_hit = jnp.where(none, jnp.inf, t_hit)
  return (t_hit, jnp.where(none, span_end, t_end),
          jnp.where(none, span_done, finished | jnp.isfinite(t_hit)))


def _first_round(grid, hf, block_max, block_level, num_block_columns, window, rays: _Ray,
                 first_share):
  """Round 1 over the whole batch: (hit or inf, resume at, done) per ray.

  With ``first_share`` the candidate search runs over every ray and the
  window only over those with a candidate, gathered into a buffer of
  ``first_share`` of the batch; when more than that have one, the window
  runs over every ray instead (``lax.cond``: only one branch executes).
  Both give the same per-ray results as ``_round``.
  """
  if first_share is None:
    return jax.vmap(lambda ray, t: _round(grid, hf, block_max, block_level, num_block_columns,
                                          window, ray, t))(rays, rays.t_start)
  window_from = jax.vmap(lambda ray, t, c: _window_from(grid, hf, window, ray, t, c))
  num_rays = rays.t_start.shape[0]
  search, want = _round1_candidates(grid, block_max, block_level, num_block_columns, rays)
  _, span_end, span_done = search
  count = jnp.sum(want)
  capacity = max(1, min(num_rays, int(math.ceil(first_share * num_rays))))

  def compacted(_):
    (index,) = jnp.nonzero(want, size=capacity, fill_value=0)
    used = jnp.arange(capacity) < count
    sub = jax.tree_util.tree_map(lambda x: x[index], rays)
    h, t_e, fin = window_from(sub, sub.t_start, jax.tree_util.tree_map(lambda x: x[index], search))
    target = jnp.where(used, index, num_rays)   # out of range: dropped
    # The others have no candidate in the span: no hit, resume at its end.
    t_hit = jnp.full(num_rays, jnp.inf, jnp.float32).at[target].set(h, mode="drop")
    t_next = span_end.at[target].set(t_e, mode="drop")
    done = span_done.at[target].set(fin, mode="drop")
    return t_hit, t_next, done

  def everyone(_):
    return window_from(rays, rays.t_start, search)

  return jax.lax.cond(count <= capacity, compacted, everyone, None)


def _round1_candidates(grid, block_max, block_level, num_block_columns, rays: _Ray):
  """Round 1's candidate search over a batch: (``_first_candidate``'s
  triple, whether the ray needs the exact window: live and with a candidate)."""
  search = jax.vmap(lambda ray: _first_candidate(grid, block_level, num_block_columns, block_max,
                                                 ray, ray.t_start))(rays)
  return search, (rays.t_start <= rays.t_stop) & (search[0] <= rays.t_stop)


def _num_block_columns(grid: GridConfig, max_range: float, block_level: int) -> int:
  """Block columns the candidate search spans: unit directions advance the
  track at most max_range / cell columns (plus the partial blocks at both ends)."""
  reach = min(max(grid.ncol, grid.nrow), int(math.ceil(max_range / grid.cell)) + 2)
  return -(-reach // (2 ** block_level)) + 2


def _search_span(grid: GridConfig, max_range: float, block_level: int,
                 search_blocks: Optional[int]) -> int:
  """Block columns one round's candidate search spans: ``search_blocks``,
  at most the whole reach (None: the whole reach, one search per ray)."""
  full = _num_block_columns(grid, max_range, block_level)
  return full if search_blocks is None else min(int(search_blocks), full)


def _cast_rays(grid: GridConfig, hf: _Heights, block_max: jax.Array, rays: _Ray,
               max_range: float, block_level: int, window: int, schedule, first_share=None,
               search_blocks=None, overflow_share=None):
  """Every ray of a flat batch (from any terrains): (distances, rounds per ray).

  Round 1 runs over the whole batch. The rays it leaves unresolved (a
  window without a hit before the end of their stretch, or a candidate
  search span of ``search_blocks`` block columns without a candidate that
  ends before the stretch does) are compacted into
  ever smaller buffers, ``schedule`` = ((share of the batch, rounds), ...,
  (share, None)), the last one looping until done; rays that do not fit a
  buffer carry on in the next, and a final loop takes any left, gathered
  ``overflow_share`` (default ``OVERFLOW_SHARE``) of the batch at a time (it
  runs zero times unless a buffer overflowed).
  """
  num_rays = rays.t_start.shape[0]
  num_block_columns = _search_span(grid, max_range, block_level, search_blocks)
  one_round = jax.vmap(lambda ray, t: _round(grid, hf, block_max, block_level, num_block_columns,
                                             window, ray, t))
  live = rays.t_start <= rays.t_stop
  t_hit, t_next, done = _first_round(grid, hf, block_max, block_level, num_block_columns, window,
                                     rays, first_share)
  t_hit = jnp.where(live, t_hit, jnp.inf)
  pending = live & ~done
  rounds = live.astype(jnp.int32)

  def step(sub_rays, state):
    t_a, best, act, n = state
    h, t_e, fin = one_round(sub_rays, t_a)
    best = jnp.where(act, jnp.minimum(best, h), best)
    return jnp.where(act, t_e, t_a), best, act & ~fin, n + act.astype(jnp.int32)

  def run(sub_rays, t_from, active, num_rounds):
    init = (t_from, jnp.full(t_from.shape, jnp.inf, jnp.float32), active,
            jnp.zeros(t_from.shape, jnp.int32))
    if num_rounds is None:
      out = jax.lax.while_loop(lambda s: jnp.any(s[2]), lambda s: step(sub_rays, s), init)
    else:
      out = jax.lax.fori_loop(0, num_rounds, lambda _, s: step(sub_rays, s), init)
    return out

  def compacted(state, share, num_rounds):
    """Up to ``share`` of the batch's pending rays, gathered into a buffer
    and run for ``num_rounds`` rounds (None: until done), written back."""
    t_hit, rounds, t_next, pending = state
    capacity = max(1, min(num_rays, int(math.ceil(share * num_rays))))
    (index,) = jnp.nonzero(pending, size=capacity, fill_value=0)
    used = jnp.arange(capacity) < jnp.sum(pending)
    sub = jax.tree_util.tree_map(lambda x: x[index], rays)
    t_a, best, act, n = run(sub, t_next[index], used, num_rounds)
    target = jnp.where(used, index, num_rays)   # out of range: dropped
    t_hit = t_hit.at[target].min(best, mode="drop")
    rounds = rounds.at[target].add(n, mode="drop")
    t_next = t_next.at[target].set(t_a, mode="drop")
    still = jnp.zeros(num_rays, bool).at[target].set(act, mode="drop")
    pending = jnp.where(jnp.zeros(num_rays, bool).at[target].set(True, mode="drop"), still, pending)
    return t_hit, rounds, t_next, pending

  state = (t_hit, rounds, t_next, pending)
  for share, num_rounds in schedule:
    state = compacted(state, share, num_rounds)
  # Whatever overflowed the buffers (a batch whose terrains leave more rays
  # than the schedule planned for, e.g. forest alone): gathered again,
  # ``overflow_share`` of the batch at a time, each buffer run until done.
  # Zero iterations unless a buffer overflowed. Running the whole batch
  # masked instead (before 2026-12-19) made a forest-only batch cost 6.2x
  # the mixed one on CPU (``gpu_lidar.py --family-batches 256``, RESULTS.md).
  state = jax.lax.while_loop(lambda st: jnp.any(st[3]),
                             lambda st: compacted(st, overflow_share or OVERFLOW_SHARE, None),
                             state)
  t_hit, rounds, _, _ = state
  dist = jnp.minimum(t_hit, rays.t_solid)
  return jnp.where(dist <= max_range, dist, jnp.inf), rounds


def _check_schedule(schedule):
  ok = isinstance(schedule, (tuple, list)) and len(schedule) >= 1
  for i, entry in enumerate(schedule if ok else ()):
    share, num_rounds = entry
    ok &= isinstance(share, (int, float)) and 0 < share <= 1
    last = i == len(schedule) - 1
    ok &= (num_rounds is None) if last else (isinstance(num_rounds, int) and num_rounds >= 1)
  if not ok:
    raise ValueError(f"schedule={schedule!r} is invalid: accepted values are ((share in (0, 1], "
                     "rounds >= 1), ..., (share, None))")


def _unit(directions):
  norm = jnp.linalg.norm(directions, axis=-1)
  return directions / jnp.where(norm > 0, norm, 1.0)[..., None], norm


def raycast_heightfield_stats(terrain: jax.Array, grid: GridConfig, origins: jax.Array,
                              directions: jax.Array, max_range: float = 10.0,
                              pyramid: Optional[HeightPyramid] = None,
                              block_level: int = BLOCK_LEVEL, window: int = WINDOW_COLUMNS,
                              schedule=PER_ENV_SCHEDULE):
  """``raycast_heightfield`` plus the number of search rounds per ray."""
  _check_float("max_range", max_range, 0.0, 1e4, lo_open=True)
  _check_int("window", window, 2, 4096)
  _check_schedule(schedule)
  hf = _as_heights(grid, terrain)
  if pyramid is None:
    pyramid = build_pyramid(grid, terrain, block_level)
  _check_pyramid(grid, pyramid, block_level)
  origins = jnp.asarray(origins, jnp.float32)
  directions = jnp.broadcast_to(jnp.asarray(directions, jnp.float32), origins.shape)
  batch = origins.shape[:-1]
  # Cast with unit directions (the column bound needs them), report mj_ray's t.
  unit, norm = _unit(directions)
  zero = jnp.int32(0)
  rays = jax.vmap(lambda o, d: _setup(grid, hf, o, d, max_range, pyramid.top, zero, zero))(
      origins.reshape(-1, 3), unit.reshape(-1, 3))
  dist, rounds = _cast_rays(grid, hf, pyramid.block_max, rays, float(max_range), block_level,
                            window, schedule)
  return dist.reshape(batch) / norm, rounds.reshape(batch)


def raycast_heightfield(terrain: jax.Array, grid: GridConfig, origins: jax.Array,
                        directions: jax.Array, max_range: float = 10.0,
                        pyramid: Optional[HeightPyramid] = None,
                        block_level: int = BLOCK_LEVEL) -> jax.Array:
  """Exact ray cast against one MuJoCo heightfield of ``grid``.

  Args:
    terrain: heights ``(nrow, ncol)`` in metres, or the environment's MuJoCo
      ``hfield_data`` ``(nrow * ncol,)`` in [0, 1].
    grid: the static heightfield geometry (geom at ``grid.geom_pos``, unrotated).
    origins: ``(..., 3)`` world ray origins.
    directions: ``(..., 3)`` world ray directions.
    max_range: static, metres; hits further away count as misses.
    pyramid: ``build_pyramid(grid, terrain, block_level)``, built here if omitted.
    block_level: candidate blocks are 2^block_level cells a side.

  Returns:
    ``(...,)`` ray parameter ``t`` of the nearest hit (``origin + t *
    direction``, as ``mujoco.mj_ray``: metres for unit directions), ``inf``
    for a miss. Surface, side walls and base as in MuJoCo's ``mj_rayHfield``.
    Vmap over environments with ``in_axes=(0, None, 0, 0)`` (and the pyramid,
    if given, at 0); ``raycast_heightfield_batch`` does the same faster.
  """
  return raycast_heightfield_stats(terrain, grid, origins, directions, max_range, pyramid,
                                   block_level)[0]


def raycast_heightfield_batch_stats(terrains: jax.Array, grid: GridConfig, origins: jax.Array,
                                    directions: jax.Array, max_range: float = 10.0,
                                    pyramids: Optional[HeightPyramid] = None,
                                    block_level: int = BLOCK_LEVEL,
                                    window: int = BATCH_WINDOW_COLUMNS,
                                    schedule=BATCH_SCHEDULE,
                                    terrains_t: Optional[jax.Array] = None,
                                    first_share: Optional[float] = BATCH_FIRST_SHARE,
                                    search_blocks: Optional[int] = BATCH_SEARCH_BLOCKS,
                                    overflow_share: float = OVERFLOW_SHARE):
  """``raycast_heightfield_batch`` plus the number of search rounds per ray.

  ``terrains_t``: optional ``transpose_terrains(grid, terrains)`` (same
  results, bitwise; the window reads rows-major rays from it).
  ``first_share``: buffer of round 1's compacted window (``BATCH_FIRST_SHARE``),
  None for an uncompacted round 1 (same results).
  ``search_blocks``: block columns one round's candidate search spans
  (``BATCH_SEARCH_BLOCKS``), None for the whole reach (same results).
  ``overflow_share``: buffer of the loop that takes rays overflowing every
  buffer of ``schedule`` (``OVERFLOW_SHARE``; same results).
  """
  _check_float("max_range", max_range, 0.0, 1e4, lo_open=True)
  _check_int("window", window, 2, 4096)
  _check_schedule(schedule)
  _check_float("overflow_share", overflow_share, 0.0, 1.0, lo_open=True)
  if first_share is not None:
    _check_float("first_share", first_share, 0.0, 1.0, lo_open=True)
  if search_blocks is not None:
    # One block column would let a round end where the next starts again.
    _check_int("search_blocks", search_blocks, 2, 4096)
  num_envs = np.shape(terrains)[0]
  if num_envs > max_envs_per_cast(grid):
    return _grouped_cast(terrains, grid, origins, directions, max_range, pyramids, block_level,
                         window, schedule, terrains_t, first_share, search_blocks,
                         overflow_share)
  hf, pyramids, rays, batch, norm = _batch_rays(terrains, grid, origins, directions, max_range,
                                                pyramids, block_level, terrains_t)
  dist, rounds = _cast_rays(grid, hf, pyramids.block_max.reshape(-1), rays, float(max_range),
                            block_level, window, schedule, first_share, search_blocks,
                            overflow_share)
  return dist.reshape(batch) / norm, rounds.reshape(batch)


# The batched cast addresses every env's heights in one flat array with
# int32 indices (env * cells + cell): past 2**31 entries they would wrap and
# read other envs' terrain (301 x 301 grids: from 23,704 envs on one device).
_INDEX_LIMIT = 2 ** 31 - 1


def max_envs_per_cast(grid: GridConfig) -> int:
  """Most environments one flat batched cast addresses (int32 indices, with
  a few rows of margin for the neighbour reads); more are cast in groups."""
  cells = grid.nrow * grid.ncol
  return max(1, (_INDEX_LIMIT - 4 * cells) // cells)


def group_layout(num_envs: int, limit: int) -> tuple[int, int]:
  """(groups, envs per group) for casting ``num_envs`` at most ``limit`` at a
  time: the fewest groups, all of one size. The last group starts early
  enough to end at the last env, so it may overlap the one before (a few
  envs cast twice) instead of one-env groups when ``num_envs`` has no
  fitting divisor (a prime count would otherwise cast env by env)."""
  groups = -(-num_envs // limit)
  return groups, -(-num_envs // groups)


def _grouped_cast(terrains, grid, origins, directions, max_range, pyramids, block_level, window,
                  schedule, terrains_t, first_share, search_blocks, overflow_share):
  """The batched cast over equal groups of environments, one after the other
  (``lax.map``), each small enough for int32 indices: the same distances."""
  terrains = jnp.asarray(terrains, jnp.float32)
  origins = jnp.asarray(origins, jnp.float32)
  directions = jnp.broadcast_to(jnp.asarray(directions, jnp.float32), origins.shape)
  num_envs = terrains.shape[0]
  if origins.shape[0] != num_envs:
    raise ValueError(f"origins shape {origins.shape} is invalid: accepted shapes are "
                     f"({num_envs}, ..., 3), one leading entry per terrain")
  groups, size = group_layout(num_envs, max_envs_per_cast(grid))
  if pyramids is None:
    pyramids = jax.vmap(lambda t: build_pyramid(grid, t, block_level))(terrains)
  whole = dict(terrains=terrains, origins=origins, directions=directions, pyramids=pyramids,
               terrains_t=None if terrains_t is None else jnp.asarray(terrains_t))
  starts = np.minimum(np.arange(groups) * size, num_envs - size).astype(np.int32)

  def one(start):
    p = jax.tree_util.tree_map(lambda x: jax.lax.dynamic_slice_in_dim(x, start, size), whole)
    return raycast_heightfield_batch_stats(p["terrains"], grid, p["origins"], p["directions"],
                                           max_range, p["pyramids"], block_level, window,
                                           schedule, p["terrains_t"], first_share,
                                           search_blocks, overflow_share)

  dist, rounds = jax.lax.map(one, jnp.asarray(starts))
  # Env i is read from its own group (i // size), the overlap's second copy unused.
  env = np.arange(num_envs)
  group = env // size
  at = (jnp.asarray(group), jnp.asarray(env - starts[group]))
  return dist[at], rounds[at]


def _batch_rays(terrains, grid, origins, directions, max_range, pyramids, block_level,
                terrains_t=None):
  """Every terrain's heights in one flat array and every ray set up against
  its own: (heights, pyramids, rays, ray batch shape, direction norms)."""
  terrains = jnp.asarray(terrains, jnp.float32)
  num_envs = terrains.shape[0]
  if pyramids is None:
    pyramids = jax.vmap(lambda t: build_pyramid(grid, t, block_level))(terrains)
  _check_pyramid(grid, pyramids, block_level)
  per_env = jax.vmap(lambda t: _as_heights(grid, t).flat)(terrains)
  scale_offset = _as_heights(grid, terrains[0])
  flat_t = None
  if terrains_t is not None:
    flat_t = jnp.asarray(terrains_t, jnp.float32)
    if flat_t.shape != per_env.shape:
      raise ValueError(f"terrains_t shape {flat_t.shape} is invalid: accepted shape is "
                       f"{per_env.shape} (transpose_terrains of the terrains)")
    flat_t = flat_t.reshape(-1)
  hf = _Heights(per_env.reshape(-1), scale_offset.scale, scale_offset.offset, flat_t)
  origins = jnp.asarray(origins, jnp.float32)
  directions = jnp.broadcast_to(jnp.asarray(directions, jnp.float32), origins.shape)
  if origins.ndim < 2 or origins.shape[0] != num_envs:
    raise ValueError(f"origins shape {origins.shape} is invalid: accepted shapes are "
                     f"({num_envs}, ..., 3), one leading entry per terrain")
  batch = origins.shape[:-1]
  unit, norm = _unit(directions)
  env = jnp.repeat(jnp.arange(num_envs, dtype=jnp.int32), int(np.prod(batch[1:])))
  num_blocks = pyramids.block_max.shape[-1]
  rays = jax.vmap(lambda o, d, e: _setup(grid, hf, o, d, max_range, pyramids.top[e],
                                         e * grid.nrow * grid.ncol, e * num_blocks))(
      origins.reshape(-1, 3), unit.reshape(-1, 3), env)
  return hf, pyramids, rays, batch, norm


def first_window_rays(terrains: jax.Array, grid: GridConfig, origins: jax.Array,
                      directions: jax.Array, max_range: float = 10.0,
                      pyramids: Optional[HeightPyramid] = None,
                      block_level: int = BLOCK_LEVEL,
                      search_blocks: Optional[int] = BATCH_SEARCH_BLOCKS) -> jax.Array:
  """Which rays round 1's exact window runs for: ``(E, ...)`` bool.

  A ray is in when the candidate search finds a block it could hit; the
  others (upwards, out of range, leaving the grid first) are misses decided
  by the block maxima alone. The share of True is what ``BATCH_FIRST_SHARE``
  must hold. Arguments as ``raycast_heightfield_batch``.
  """
  _, pyramids, rays, batch, _ = _batch_rays(terrains, grid, origins, directions, max_range,
                                            pyramids, block_level)
  span = _search_span(grid, float(max_range), block_level, search_blocks)
  _, want = _round1_candidates(grid, pyramids.block_max.reshape(-1), block_level, span, rays)
  return want.reshape(batch)


def raycast_heightfield_batch(terrains: jax.Array, grid: GridConfig, origins: jax.Array,
                              directions: jax.Array, max_range: float = 10.0,
                              pyramids: Optional[HeightPyramid] = None,
                              block_level: int = BLOCK_LEVEL) -> jax.Array:
  """``raycast_heightfield`` for a batch of environments, each on its own terrain.

  ``terrains`` ``(E, nrow, ncol)`` heights or ``(E, nrow * ncol)`` hfield
  data; ``origins``/``directions`` ``(E, ..., 3)``; ``pyramids`` the batched
  ``build_pyramid`` (leading axis E). Same results as vmapping
  ``raycast_heightfield``, but the rays left over by the first round are
  compacted across the whole batch (not per environment), so the loop that
  finishes them runs over a few percent of the rays: the fast path on a GPU.
  """
  return raycast_heightfield_batch_stats(terrains, grid, origins, directions, max_range,
                                         pyramids, block_level)[0]


# ----------------------------------------------------------------------------
# Other geoms, sensor pose and the scan


def robot_bodies(mx, mount_site: str = DEFAULT.mount_site) -> tuple:
  """Ids of every body of the robot (the tree that carries the LiDAR site)."""
  site = _site_id(mount_site, mx)
  root = np.asarray(mx.body_rootid)[np.asarray(mx.site_bodyid)[site]]
  return tuple(int(b) for b in np.nonzero(np.asarray(mx.body_rootid) == root)[0] if b != 0)


def _site_id(mount_site: str, mx) -> int:
  # name2id answers -1 for a missing name, and index -1 would silently be
  # the model's last site (another body's tree hidden, the robot seen).
  sid = mjx.name2id(mx, mujoco.mjtObj.mjOBJ_SITE, mount_site)
  if sid < 0:
    raise ValueError(f"mount_site={mount_site!r} is invalid: no such site in the model")
  return sid


def has_ray_geoms(mx, mount_site: str = DEFAULT.mount_site) -> bool:
  """Whether the model has any geom ``mjx.ray`` can see besides the robot."""
  robot = set(robot_bodies(mx, mount_site))
  types = np.asarray(mx.geom_type)
  bodies = np.asarray(mx.geom_bodyid)
  rayable = {int(t) for t in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_SPHERE,
                                mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                                mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_MESH)}
  seen = [int(t) in rayable for t in types]
  return any(s and int(b) not in robot for s, b in zip(seen, bodies))


def sensor_rays(cfg: LidarConfig, mx, data) -> tuple[jax.Array, jax.Array]:
  """World ray origins (num_rays, 3) and unit directions (num_rays, 3)."""
  sid = _site_id(cfg.mount_site, mx)
  rot = data.site_xmat[sid]
  origin = data.site_xpos[sid] + rot @ jnp.asarray(cfg.mount_offset, jnp.float32)
  dirs = jnp.asarray(cfg.sensor_directions(), jnp.float32) @ rot.T
  return jnp.broadcast_to(origin, dirs.shape), dirs


def raycast_geoms(mx, data, origins: jax.Array, directions: jax.Array,
                  mount_site: str = DEFAULT.mount_site) -> jax.Array:
  """``mjx.ray`` against every non-robot geom (heightfields excluded by MJX).

  The robot (the body tree carrying ``mount_site``) is excluded by
  ``bodyexclude`` over all of its bodies, whatever geom group its geoms are
  in. Returns distances, inf for a miss; a model without such geoms
  (training) costs nothing.
  """
  if not has_ray_geoms(mx, mount_site):
    return jnp.full(origins.shape[:-1], jnp.inf, jnp.float32)
  exclude = robot_bodies(mx, mount_site)
  fn = jax.vmap(lambda p, v: mjx.ray(mx, data, p, v, bodyexclude=exclude)[0])
  dist = fn(origins.reshape(-1, 3), directions.reshape(-1, 3)).reshape(origins.shape[:-1])
  return jnp.where(dist < 0, jnp.inf, dist)


def ranges(cfg: LidarConfig, grid: GridConfig, mx, data, terrain: jax.Array,
           pyramid: Optional[HeightPyramid] = None) -> jax.Array:
  """Noise-free metric ranges of one environment (num_rays,), inf beyond max_range."""
  origins, dirs = sensor_rays(cfg, mx, data)
  d_terrain = raycast_heightfield(terrain, grid, origins, dirs, cfg.max_range, pyramid)
  d = jnp.minimum(d_terrain, raycast_geoms(mx, data, origins, dirs, cfg.mount_site))
  return jnp.where(d <= cfg.max_range, d, jnp.inf)


def ranges_batch(cfg: LidarConfig, grid: GridConfig, mx, data, terrains: jax.Array,
                 pyramids: Optional[HeightPyramid] = None) -> jax.Array:
  """``ranges`` for a batch: ``data`` and ``terrains`` with a leading env axis.

  The fast path is one flat call over every env (the training step and
  ``NavEnv.prepare``). Under an outer ``vmap`` (Brax's single-env API,
  ``jax.vmap(env.reset)``, gives each call a batch of one) the numbers are
  the same, but the first round's leftovers are compacted per outer element.
  """
  origins, dirs = jax.vmap(lambda d: sensor_rays(cfg, mx, d))(data)
  d_terrain = raycast_heightfield_batch(terrains, grid, origins, dirs, cfg.max_range, pyramids)
  d_geoms = jax.vmap(lambda d, o, v: raycast_geoms(mx, d, o, v, cfg.mount_site))(
      data, origins, dirs)
  d = jnp.minimum(d_terrain, d_geoms)
  return jnp.where(d <= cfg.max_range, d, jnp.inf)


def normalize_ranges(cfg: LidarConfig, distances: jax.Array, key: jax.Array) -> jax.Array:
  """Gaussian noise on hits, clip to [0, max_range], divide; misses read 1.0."""
  noise = cfg.noise_std * jax.random.normal(key, distances.shape, jnp.float32)
  hit = jnp.isfinite(distances)
  noisy = jnp.clip(jnp.where(hit, distances, 0.0) + noise, 0.0, cfg.max_range)
  return jnp.where(hit, noisy / cfg.max_range, 1.0)


def scan(cfg: LidarConfig, grid: GridConfig, mx, data, terrain: jax.Array, key: jax.Array,
         pyramid: Optional[HeightPyramid] = None) -> jax.Array:
  """One LiDAR scan of one environment: (num_rays,) in [0, 1], channel-major.

  Vmappable over environments (data, terrain, key, pyramid); on a GPU
  ``scan_batch`` gives the same numbers (same keys) faster.

  Args:
    cfg: the LiDAR config (static).
    grid: the terrain grid (static).
    mx: the MJX model (its static fields say where the site and obstacles are).
    data: this environment's MJX data after kinematics (site and geom poses).
    terrain: this environment's ``hfield_data`` (or heights ``(nrow, ncol)``).
    key: PRNG key for the range noise.
    pyramid: this terrain's ``build_pyramid`` (built here if omitted).
  """
  return normalize_ranges(cfg, ranges(cfg, grid, mx, data, terrain, pyramid), key)


def scan_batch(cfg: LidarConfig, grid: GridConfig, mx, data, terrains: jax.Array,
               keys: jax.Array, pyramids: Optional[HeightPyramid] = None) -> jax.Array:
  """Scans of a batch of environments: (E, num_rays) in [0, 1].

  ``data``, ``terrains``, ``keys`` (one PRNG key per env) and ``pyramids``
  carry a leading env axis; row e equals ``scan`` of env e with ``keys[e]``.
  Call it outside ``vmap`` (the heightfield cast compacts its leftover rays
  across the whole batch).
  """
  dist = ranges_batch(cfg, grid, mx, data, terrains, pyramids)
  return jax.vmap(lambda d, k: normalize_ranges(cfg, d, k))(dist, keys)


# ----------------------------------------------------------------------------
# Refresh and history


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LidarState:
  """Held scans and the sensor clock of one environment (or a batch).

  Attributes:
    history: ``(..., history_len, num_rays)`` scans, newest first.
    tick: ``(...)`` int32 policy steps since the sensor started; it is NOT
      reset by episode resets, so all environments refresh on the same steps.
  """

  history: jax.Array
  tick: jax.Array


def init_state(cfg: LidarConfig, first_scan: jax.Array, tick=0) -> LidarState:
  """A sensor that has just taken ``first_scan`` ``(..., num_rays)``."""
  first_scan = jnp.asarray(first_scan, jnp.float32)
  history = jnp.repeat(first_scan[..., None, :], cfg.history_len, axis=-2)
  return LidarState(history=history, tick=jnp.full(first_scan.shape[:-1], tick, jnp.int32))


def reset_state(cfg: LidarConfig, state: LidarState, fresh_scan: jax.Array) -> LidarState:
  """Episode reset: the history is refilled with a scan of the new terrain;
  the clock runs on (phase lock across environments)."""
  return LidarState(history=init_state(cfg, fresh_scan).history, tick=state.tick)


def refresh_due(cfg: LidarConfig, state: LidarState) -> jax.Array:
  """Whether the next ``update`` takes a new scan (per environment)."""
  return (state.tick + 1) % cfg.refresh_interval == 0


def update(cfg: LidarConfig, state: LidarState, scan_fn: Callable[[], jax.Array]) -> LidarState:
  """Advance the sensor clock by one policy step; scan when due, else hold.

  ``scan_fn()`` returns new scans shaped like ``state.history[..., 0, :]``.
  It runs under ``lax.cond(any environment due)``: called on the whole batch
  (outside vmap) with phase-locked clocks, the ray cast really runs only
  every ``refresh_interval`` steps.
  """
  due = refresh_due(cfg, state)

  def push():
    new = jnp.asarray(scan_fn(), jnp.float32)
    shifted = jnp.concatenate([new[..., None, :], state.history[..., :-1, :]], axis=-2)
    return jnp.where(due[..., None, None], shifted, state.history)

  history = jax.lax.cond(jnp.any(due), push, lambda: state.history)
  return LidarState(history=history, tick=state.tick + 1)


def observation(cfg: LidarConfig, state: LidarState) -> jax.Array:
  """The 'lidar' observation: ``(..., history_len * num_rays)`` in [0, 1]."""
  return state.history.reshape(state.history.shape[:-2] + (cfg.observation_size,))


# ----------------------------------------------------------------------------
# Preview


def demo_terrain(grid: GridConfig, kind: str, key: jax.Array) -> np.ndarray:
  """Small procedural terrains for the preview (the terrain module has the real ones)."""
  x, y = np.meshgrid(grid.x_coords(), grid.y_coords())
  k1, k2 = jax.random.split(key)
  if kind == "flat":
    return np.zeros(grid.shape, np.float32)
  if kind == "stairs":
    return (np.clip(np.floor((x - 0.8) / 0.3) + 1, 0, 8) * 0.12).astype(np.float32)
  if kind == "pillars":
    h = np.zeros(grid.shape, np.float32)
    centres = np.asarray(jax.random.uniform(k1, (40, 2), minval=-4.0, maxval=4.0))
    tall = np.asarray(jax.random.uniform(k2, (40,), minval=0.2, maxval=1.2))
    for (cx, cy), hh in zip(centres, tall):
      if math.hypot(cx, cy) > 0.8:
        h = np.where((np.abs(x - cx) < 0.2) & (np.abs(y - cy) < 0.2), hh, h)
    return h.astype(np.float32)
  if kind == "holes":
    return np.where((x > 0.7) & (x < 1.1) & (np.abs(y) < 0.4), -0.5, 0.0).astype(np.float32)
  if kind == "rugged":
    import scipy.ndimage
    noise = np.asarray(jax.random.uniform(k1, grid.shape, minval=-0.15, maxval=0.15))
    return scipy.ndimage.gaussian_filter(noise, 2.0).astype(np.float32) * 3
  raise ValueError(f"terrain={kind!r} is invalid: accepted values are "
                   "flat, stairs, pillars, holes, rugged")


def _preview(args) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  from mjx_loco import robot

  cfg = preset("full" if args.full else "default", mount_pitch_deg=args.pitch,
               noise_std=args.noise)
  if args.azimuths:
    cfg = dataclasses.replace(cfg, azimuths=args.azimuths)
  grid = GridConfig(size_x=args.size, size_y=args.size)
  heights = demo_terrain(grid, args.terrain, jax.random.PRNGKey(args.seed))
  from mjx_loco.heightfield import encode, height_at
  model = robot.build_model(grid, heights=heights)
  mx = robot.put_model(model)
  ground = float(height_at(grid, jnp.asarray(heights), 0.0, 0.0))
  qpos = robot.standing_qpos(0.0, 0.0, ground + robot.NOMINAL_HEIGHT, math.radians(args.yaw))
  data = jax.jit(mjx.kinematics)(mx, mjx.make_data(mx).replace(qpos=qpos))
  hfield = encode(grid, jnp.asarray(heights))
  obs = jax.jit(lambda d, h, k: scan(cfg, grid, mx, d, h, k))(data, hfield,
                                                               jax.random.PRNGKey(args.seed))
  origins, dirs = sensor_rays(cfg, mx, data)
  dist = np.asarray(obs) * cfg.max_range
  hit = np.asarray(obs) < 1.0
  pts = np.asarray(origins) + np.asarray(dirs) * dist[:, None]

  fig = plt.figure(figsize=(15, 6.5))
  ax = fig.add_subplot(1, 2, 1, projection="3d")
  lim = min(3.0, args.size / 2)
  xs, ys = np.abs(grid.x_coords()) <= lim, np.abs(grid.y_coords()) <= lim
  stride = max(1, int(0.08 / grid.cell))
  X, Y = np.meshgrid(grid.x_coords()[xs][::stride], grid.y_coords()[ys][::stride])
  Z = heights[np.ix_(ys, xs)][::stride, ::stride]
  ax.plot_surface(X, Y, Z, cmap="Greys", vmin=Z.min() - 1.0, vmax=Z.max() + 0.5, alpha=0.45,
                  linewidth=0, antialiased=False, shade=False)
  shown = hit & (np.abs(pts[:, 0]) <= lim) & (np.abs(pts[:, 1]) <= lim)
  p = pts[shown]
  sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=dist[shown], cmap="viridis", s=3 if args.full else 14,
                  vmin=0, vmax=cfg.max_range / 2, depthshade=False)
  o = np.asarray(origins[0])
  ax.scatter([o[0]], [o[1]], [o[2]], c="red", s=60, marker="^", label="sensor")
  toes = np.asarray(robot.foot_positions(data))
  ax.scatter(toes[:, 0], toes[:, 1], toes[:, 2], c="black", s=25, label="toes")
  ax.set_xlim(-lim, lim)
  ax.set_ylim(-lim, lim)
  ax.set_zlim(min(-0.5, float(Z.min())), max(1.0, float(Z.max()) + 0.2))
  ax.set_box_aspect((1, 1, 0.45))
  ax.view_init(elev=32, azim=-135)
  ax.set_xlabel("x (m, robot heading)")
  ax.set_ylabel("y (m)")
  ax.legend(loc="upper left")
  ax.set_title(f"{cfg.channels} x {cfg.azimuths} scan over '{args.terrain}', mount pitch "
               f"{cfg.mount_pitch_deg:g} deg: {hit.mean():.0%} of rays hit within "
               f"{cfg.max_range:g} m")
  fig.colorbar(sc, ax=ax, shrink=0.6, label="range (m)")
  ax2 = fig.add_subplot(1, 2, 2)
  image = np.asarray(obs).reshape(cfg.channels, cfg.azimuths)[::-1]
  el = cfg.elevations_deg()
  im = ax2.imshow(image, aspect="auto", cmap="viridis", vmin=0, vmax=1, interpolation="nearest",
                  extent=(0, 360, el[0] - 1, el[-1] + 1))
  ax2.set_xlabel("azimuth (deg, counter-clockwise from ahead)")
  ax2.set_ylabel("channel elevation in the sensor frame (deg)")
  ax2.set_title("range image (normalised, 1 = miss / >= max range)")
  fig.colorbar(im, ax=ax2, shrink=0.8)
  fig.tight_layout()
  fig.savefig(args.preview, dpi=args.dpi)
  print(f"wrote {args.preview}: {cfg.num_rays} rays, {hit.mean():.1%} hits, "
        f"nearest {np.min(dist[hit]) if hit.any() else float('nan'):.3f} m")


def main(argv: Optional[Sequence[str]] = None) -> None:
  parser = argparse.ArgumentParser(prog="python -m mjx_loco.lidar",
                                   description="Preview the simulated VLP-16 scan of a standing "
                                   "Laikago as a point cloud over the terrain and a range image.")
  parser.add_argument("--preview", required=True, metavar="PNG", help="output image path")
  parser.add_argument("--terrain", default="stairs",
                      choices=("flat", "stairs", "pillars", "holes", "rugged"),
                      help="demo terrain under and around the robot (default: stairs)")
  parser.add_argument("--full", action="store_true",
                      help="use the full-resolution 16 x 1800 preset instead of the default")
  parser.add_argument("--azimuths", type=int, default=0,
                      help="override the number of azimuths (0: the preset's)")
  parser.add_argument("--pitch", type=float, default=DEFAULT.mount_pitch_deg,
                      help="mount pitch in degrees, positive nose down (default: %(default)s)")
  parser.add_argument("--noise", type=float, default=DEFAULT.noise_std,
                      help="range noise std in metres (default: %(default)s)")
  parser.add_argument("--yaw", type=float, default=0.0, help="robot heading in degrees")
  parser.add_argument("--size", type=float, default=8.0,
                      help="terrain extent in metres, square (default: %(default)s)")
  parser.add_argument("--seed", type=int, default=0, help="PRNG seed for terrain and noise")
  parser.add_argument("--dpi", type=int, default=110, help="image resolution (default: %(default)s)")
  _preview(parser.parse_args(argv))


if __name__ == "__main__":
  main()
