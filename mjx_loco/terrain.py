"""Procedural terrain tasks: the paper's terrain families plus a navigation task.

Escontrela et al. 2020, section III-C and Table I: every episode of every
environment gets a fresh terrain ``H`` drawn from a family and its parameter
bounds phi, plus a target ``g`` to walk to. This module draws both, on the
static grid of ``mjx_loco.heightfield`` (default 12 x 12 m, cell 0.04 m,
301 x 301 vertices, heights in [z_min, z_max] = [-1, 2] m).

Families (``FAMILIES``), each a pure, jittable, vmappable function
``(key, raw_params, layout, ctx) -> (params, H)``: ``raw_params`` are drawn
from the family's bounds (scaled by difficulty), ``layout`` is the task's
start/target frame, ``params`` the realised parameter vector (with derived
values such as the number of steps actually built) and ``H`` the heights in
metres, shape ``grid.shape``:

  flat             H = 0.
  rugged           H ~ U per vertex, Gaussian smoothing with sigma (FFT,
                   periodic), rescaled to exactly [h_min, h_max].
  holes            n square pits (flat bottom, depth h) around the route.
  obstacles        n square pillars (flat top, height h) around the route.
  stairs_up/down   rows of tread l, each h higher (lower), the rows across
                   the start->target line; start on the bottom (top) landing.
  gaps             n trenches of width w, depth h, across the line.
  hills            smooth large-scale relief (sigma ~ 1 m) of amplitude A.
  cliff            a winding path of width W at 0 with a drop of depth h on
                   both sides (everything off the path is the drop).
  forest           thin tall trees (square pillars) on rugged ground.
  slopes           a ramp of angle theta up (or down) to a plateau and back,
                   all between start and target (rise and plateau shortened
                   to fit d_0: the realised values are in the params).
  stepping_stones  a pit across the line, crossed on square stones of size
                   s separated by gaps g, tops jittered in height.

Pillars and steepness. Heights live on vertices and MuJoCo triangulates each
cell, so a one-vertex hole or obstacle is a dimple or a spike. Every pillar
here (holes, obstacles, trees, stepping stones) has a flat top spanning at
least 3 x 3 vertices (size >= 2 cells = 0.08 m; the config refuses less),
and every riser (stairs, pillar sides, gap and cliff edges) is one cell wide:
the height jumps between two adjacent vertices, the steepest the grid can
represent. A riser of height h then rises at atan(h / cell) on every
triangle it touches (the plane's gradient has a component h / cell), so at
cell 0.04 m: h >= 0.11 m -> >= 70 deg (0.11 m: 70.0 deg, 0.17 m: 76.8 deg,
0.5 m: 85.4 deg); lower steps are as steep as the grid allows (0.05 m: 51
deg, 0.08 m: 63 deg). All difficulty-1 pillars, drops and stairs above
0.11 m therefore meet the 70-deg rule; low steps (easy difficulties) do not,
by the grid's resolution. A finer grid (cell c) meets it from h >= 2.75 c.

Difficulty d in [0, 1] scales every bound: a parameter with bounds
[lo, hi] is drawn as ``easy + u * d * (hard - easy)``, u ~ U(0, 1), where
``easy`` is lo or hi depending on which end is harder (``harder`` in the
bounds' field metadata). d = 0 gives the easy end exactly, d = 1 the full
bounds. The difficulty-1 bounds are listed in the family dataclasses below.

The task. ``sample_task`` draws the start yaw ~ U(-pi, pi), the bearing of
the target relative to the yaw ~ U(-pi, pi), d_0 ~ U(d0.lo, d0.hi) (default
4-8 m, horizontal), and the midpoint of start and target uniformly where both
(with their spawn patch) fit inside the usable area. The terrain is then
built in the task's frame (structures between start and target, kept at
least ``keepout`` from both), the start and target stand on flat-enough
patches (relief <= ``spawn_flatness`` within ``spawn_radius``), and the
target's height is the ground under it plus ``target_height`` (the robot's
nominal trunk height), so the Euclidean g_d is meaningful. Success: the CoM
within ``success_radius`` (r_g, default 0.5 m) of the target. Border band:
the outer ``border`` metres of the grid are outside the usable area; leaving
it is a terminal event (``outside_usable_area``).

Feasibility (``path_check``): the terrain's narrow depressions are bridged by
a morphological closing along the 4 grid directions (rows, columns, both
diagonals) with a window of ``max_gap_width`` (so a gap up to that wide, in
some direction, counts as crossable); a vertex is blocked when its 3 x 3
neighbourhood rises more than ``max_step_height``; blocked vertices are
inflated by ``robot_clearance`` (the trunk's centre path needs that much room
on both sides) and sampled at every ``path_stride``-th vertex; the coarse
nodes reachable from the start are found by alternating row/column sweeps
(segmented cummax/cummin scans, each sweep propagates along whole rows or
columns, so the number of sweeps is the number of turns of the path, not its
length) inside a ``lax.while_loop`` of at most ``path_max_sweeps`` sweeps.
The task is feasible when the target's node is reached. An infeasible sample
is repaired: a corridor (about 1 m wide on the default grid) is carved along
the straight line, a ramp between the start and target levels; the
repaired terrain is checked again (``Task.feasible``) and flagged
(``Task.repaired``).

MuJoCo reads ``hfield_data`` in [0, 1]: ``hfield_data(cfg, task)`` maps
``data = (H - z_min) / (z_max - z_min)`` (``heightfield.encode``), so flat
ground is (0 - z_min) / range = 1/3 by default and holes, gaps and drops down
to z_min = -1 m map to [0, 1/3). The config refuses bounds that could leave
[z_min, z_max], and the generator clips as a last guard.

Reproducibility: every random choice comes from the task key, so
``sample_task_of_family(task.key, task.family, cfg, task.difficulty)``
regenerates a task (a resumed run regenerates its terrains instead of
checkpointing them): the same start, target and parameters, and the same
heights up to float32 rounding where the regenerating program fuses the
arithmetic differently (slopes: 4.5e-8 m measured, a vmapped pool against
``env.regenerate``'s ``lax.map``).

Cost. Under ``vmap``, ``lax.switch`` on a batched family index evaluates
every (positive-weight) family for every environment, then selects; a
traced but unbatched index (the sequential schedule, a pool chunk of one
family) runs one family. ``make_task_pool`` avoids the waste for a mixed
pool: each family's share (``pool_family_counts``: the weights, largest
remainder) is generated by that family's function alone. Measured on the
shared 2-core CPU, default grid, difficulty 1, batches of 8
(benchmarks/test_bench_terrain.py): mixed ``sample_tasks`` 29 ms per env,
one family 11 ms (stairs) to 15 ms (forest) per env, the path check alone
4.3 ms per env (it runs twice under vmap: the repair branch is a select).
So never generate per step: draw fresh tasks from a pool refreshed in chunks
(the environment's pool: chunks of one family, a scalar switch) or between
training iterations (``make_task_pool``: at 1000-step episodes about
num_envs / 1000 envs finish per step, so num_envs * unroll / 1000 per
iteration; a pool several times that, e.g. num_envs / 8 for unrolls up to
~30 steps, keeps repeats rare).
benchmarks/gpu_terrain.py measures 4096 envs on a GPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
from typing import Any, Callable, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import heightfield
from mjx_loco.config_numbers import store_python_numbers
from mjx_loco.heightfield import GridConfig
from mjx_loco.robot import NOMINAL_HEIGHT

FAMILIES = ("flat", "rugged", "holes", "obstacles", "stairs_up", "stairs_down",
            "gaps", "hills", "cliff", "forest", "slopes", "stepping_stones")
FAMILY_ID = {name: i for i, name in enumerate(FAMILIES)}
SCHEDULES = ("mixed", "sequential")

NUM_PARAMS = 6  # length of the realised parameter vector (padded with 0)

# The continuous families are levelled around the start and target inside
# this envelope: within spawn_radius the relief is at most spawn_flatness,
# outside it the clip widens at 45 deg, so no new step edges appear.
_SPAWN_BLEND_SLOPE = 1.0
# Between two gaps the robot needs a platform at least this long.
_MIN_GAP_PLATFORM = 0.5
# Rugged ground under the forest's trees: smoothing length (m).
_FOREST_GROUND_SIGMA = 0.15
# Free width (m) of a repair corridor beyond what the path check needs.
_REPAIR_EXTRA_WIDTH = 0.3


# ----------------------------------------------------------------------------
# Configuration


@dataclasses.dataclass(frozen=True)
class Bounds:
  """Sampling bounds [lo, hi] of one parameter (validated by TerrainConfig)."""

  lo: float
  hi: float

  def __post_init__(self):
    store_python_numbers(self)


def _param(lo: float, hi: float, harder: int, kind: str, unit: str = "m"):
  """A bounds field; ``harder`` = +1 if larger is harder, -1 if smaller is.

  ``kind`` decides validation: length (> 0), size (pillar flat-top width,
  >= 2 cells), gap (>= 2 cells), height (in [0, z_max]), depth (in
  [0, -z_min]), signed (in [0, min(z_max, -z_min)]: used up or down), span
  (a relief centred on 0: span / 2 <= min(z_max, -z_min)), count (integer
  >= 0), angle (degrees in (0, 60]).
  """
  return dataclasses.field(default=Bounds(lo, hi),
                           metadata=dict(harder=harder, kind=kind, unit=unit))


@dataclasses.dataclass(frozen=True)
class FlatBounds:
  """Flat: H = 0, no parameters."""


@dataclasses.dataclass(frozen=True)
class RuggedBounds:
  relief: Bounds = _param(0.02, 0.20, +1, "span")     # h_max - h_min, centred on 0
  sigma: Bounds = _param(0.08, 0.40, -1, "length")    # Gaussian smoothing std


@dataclasses.dataclass(frozen=True)
class HolesBounds:
  count: Bounds = _param(2, 30, +1, "count", "")
  size: Bounds = _param(0.12, 0.60, +1, "size")       # flat bottom width
  depth: Bounds = _param(0.05, 1.0, +1, "depth")
  passage: Bounds = _param(0.35, 1.0, -1, "length")   # min clear way between holes


@dataclasses.dataclass(frozen=True)
class ObstaclesBounds:
  count: Bounds = _param(2, 30, +1, "count", "")
  size: Bounds = _param(0.12, 0.60, +1, "size")       # flat top width
  height: Bounds = _param(0.05, 0.50, +1, "height")
  passage: Bounds = _param(0.35, 1.0, -1, "length")


@dataclasses.dataclass(frozen=True)
class StairsBounds:
  step_height: Bounds = _param(0.05, 0.17, +1, "height")
  step_length: Bounds = _param(0.25, 0.45, -1, "length")  # tread


@dataclasses.dataclass(frozen=True)
class GapsBounds:
  width: Bounds = _param(0.10, 0.35, +1, "gap")       # lip to lip, along the line
  depth: Bounds = _param(0.20, 1.0, +1, "depth")
  count: Bounds = _param(1, 4, +1, "count", "")


@dataclasses.dataclass(frozen=True)
class HillsBounds:
  amplitude: Bounds = _param(0.20, 1.0, +1, "height")  # max - min over the grid
  sigma: Bounds = _param(0.8, 1.5, -1, "length")       # smoothing std (slopes <~ 25 deg)


@dataclasses.dataclass(frozen=True)
class CliffBounds:
  width: Bounds = _param(0.6, 1.2, -1, "length")      # path width
  depth: Bounds = _param(0.3, 1.0, +1, "depth")       # drop beside the path
  amplitude: Bounds = _param(0.2, 1.2, +1, "length")  # lateral winding
  windings: Bounds = _param(1, 2, +1, "count", "")    # half-waves between start and target


@dataclasses.dataclass(frozen=True)
class ForestBounds:
  count: Bounds = _param(10, 60, +1, "count", "")
  trunk: Bounds = _param(0.08, 0.24, +1, "size")      # square trunk width
  height: Bounds = _param(0.8, 1.9, +1, "height")     # tree top above 0
  passage: Bounds = _param(0.45, 0.9, -1, "length")
  relief: Bounds = _param(0.0, 0.10, +1, "span")      # rugged ground under the trees


@dataclasses.dataclass(frozen=True)
class SlopesBounds:
  angle: Bounds = _param(5.0, 25.0, +1, "angle", "deg")
  rise: Bounds = _param(0.2, 1.0, +1, "signed")       # plateau above (or below) the start
  plateau: Bounds = _param(0.5, 2.0, -1, "length")


@dataclasses.dataclass(frozen=True)
class SteppingStonesBounds:
  stone: Bounds = _param(0.16, 0.40, -1, "size")      # stone top width
  gap: Bounds = _param(0.08, 0.25, +1, "gap")         # lip to lip between stones
  depth: Bounds = _param(0.2, 1.0, +1, "depth")       # pit between the stones
  jitter: Bounds = _param(0.0, 0.08, +1, "signed")    # stone tops in [-jitter, jitter]


@dataclasses.dataclass(frozen=True)
class FamilyBounds:
  """Every family's parameter bounds phi (difficulty-1 values by default)."""

  flat: FlatBounds = FlatBounds()
  rugged: RuggedBounds = RuggedBounds()
  holes: HolesBounds = HolesBounds()
  obstacles: ObstaclesBounds = ObstaclesBounds()
  stairs_up: StairsBounds = StairsBounds()
  stairs_down: StairsBounds = StairsBounds()
  gaps: GapsBounds = GapsBounds()
  hills: HillsBounds = HillsBounds()
  cliff: CliffBounds = CliffBounds()
  forest: ForestBounds = ForestBounds()
  slopes: SlopesBounds = SlopesBounds()
  stepping_stones: SteppingStonesBounds = SteppingStonesBounds()


DEFAULT_WEIGHTS = tuple((name, 1.0) for name in FAMILIES)


def _err(field: str, value: Any, accepted: str) -> ValueError:
  return ValueError(f"{field}={value!r} is invalid: accepted range is {accepted}")


def _real(x) -> bool:
  return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) \
      and math.isfinite(float(x))


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
  """Everything that decides the task distribution. Hashable: a static jit arg.

  Attributes:
    grid: the heightfield grid (shape, cell, vertical range).
    weights: family -> sampling weight, as a dict or (name, weight) pairs;
      families not named get weight 0. Stored as a tuple over ``FAMILIES``.
    families: every family's parameter bounds (``FamilyBounds``).
    difficulty: default difficulty in [0, 1] when a call passes none.
    d0: start-to-target horizontal distance bounds (m), drawn uniformly.
    success_radius: r_g (m), task complete when the CoM is this close.
    max_bearing: the target's bearing from the start heading is drawn in
      [-max_bearing, max_bearing) (rad); pi (default): any direction.
    border: width (m) of the band at the grid's edge outside the usable area.
    spawn_radius: radius (m) of the flat-enough patch at start and target.
    spawn_flatness: max relief (m) of H inside a spawn patch.
    keepout: structures keep at least this far (m) from start and target.
    target_height: target z above the ground under it (robot nominal height).
    max_step_height: feasibility: largest step (m) the robot climbs.
    max_gap_width: feasibility: widest gap (m, lip to lip) it crosses.
    robot_clearance: feasibility: free half-width (m) of the trunk's path.
    path_stride: feasibility search on every ``path_stride``-th vertex.
    path_max_sweeps: cap on row+column sweeps of the reachability search.
    schedule: 'mixed' (weighted family per env) or 'sequential' (every env
      on one family for ``sequential_steps_per_family`` steps, then the next).
    sequential_steps_per_family: steps (of the caller's global counter) per
      family in the sequential schedule.
  """

  grid: GridConfig = GridConfig()
  weights: Any = DEFAULT_WEIGHTS
  families: FamilyBounds = FamilyBounds()
  difficulty: float = 1.0
  d0: Bounds = Bounds(4.0, 8.0)
  success_radius: float = 0.5
  max_bearing: float = math.pi
  border: float = 0.5
  spawn_radius: float = 0.35
  spawn_flatness: float = 0.04
  keepout: float = 0.6
  target_height: float = NOMINAL_HEIGHT
  max_step_height: float = 0.20
  max_gap_width: float = 0.45
  robot_clearance: float = 0.12
  path_stride: int = 2
  path_max_sweeps: int = 64
  schedule: str = "mixed"
  sequential_steps_per_family: int = 5_000_000

  def __post_init__(self):
    store_python_numbers(self)
    if not isinstance(self.grid, GridConfig):
      raise _err("grid", self.grid, "a heightfield.GridConfig")
    object.__setattr__(self, "weights", self._normalised_weights(self.weights))
    if not isinstance(self.families, FamilyBounds):
      raise _err("families", self.families, "a terrain.FamilyBounds")
    g = self.grid
    for name in FAMILIES:
      fam = getattr(self.families, name)
      for f in dataclasses.fields(fam):
        self._check_bounds(f"families.{name}.{f.name}", getattr(fam, f.name),
                           f.metadata["kind"])
    self._check_scalar("difficulty", self.difficulty, 0.0, 1.0)
    self._check_scalar("max_bearing", self.max_bearing, 0.0, math.pi)
    for name in ("success_radius", "spawn_radius", "target_height", "max_step_height",
                 "robot_clearance"):
      self._check_scalar(name, getattr(self, name), 0.0, math.inf, open_lo=True)
    for name in ("border", "spawn_flatness", "max_gap_width"):
      self._check_scalar(name, getattr(self, name), 0.0, math.inf)
    half = min(g.size_x, g.size_y) / 2
    self._check_scalar("spawn_radius", self.spawn_radius, 0.0, half, open_lo=True)
    self._check_scalar("keepout", self.keepout, self.spawn_radius, half)
    self._check_scalar("border", self.border, 0.0, half - self.spawn_radius, open_hi=True)
    if not isinstance(self.d0, Bounds):
      raise _err("d0", self.d0, "a terrain.Bounds")
    for end in ("lo", "hi"):
      if not _real(getattr(self.d0, end)):
        raise _err(f"d0.{end}", getattr(self.d0, end), "a finite number")
    if not self.d0.lo > 0:
      raise _err("d0.lo", self.d0.lo, "(0, d0.hi]")
    if self.d0.lo > self.d0.hi:
      raise _err("d0.lo", self.d0.lo, f"(0, d0.hi={self.d0.hi!r}]: min > max")
    # Both ends of the segment (with their spawn patch) must fit inside the
    # usable area whatever the direction, so the bearing stays uniform.
    fit = 2 * (half - self.border - self.spawn_radius)
    if self.d0.hi > fit:
      raise _err("d0.hi", self.d0.hi,
                 f"[d0.lo, {fit:.3f}] (2 * (min(size)/2 - border - spawn_radius))")
    for name, lo in (("path_stride", 1), ("path_max_sweeps", 1),
                     ("sequential_steps_per_family", 1)):
      v = getattr(self, name)
      if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
        raise _err(name, v, f"integers in [{lo}, inf)")
    if self.schedule not in SCHEDULES:
      raise ValueError(f"schedule={self.schedule!r} is invalid: accepted values are {SCHEDULES}")

  @staticmethod
  def _normalised_weights(weights) -> tuple:
    if isinstance(weights, dict):
      items = tuple(weights.items())
    else:
      try:
        items = tuple((n, w) for n, w in weights)
      except (TypeError, ValueError):
        raise _err("weights", weights, "a dict or (family, weight) pairs") from None
    given = {}
    for name, w in items:
      if name not in FAMILY_ID:
        raise ValueError(f"weights: family={name!r} is invalid: accepted values are {FAMILIES}")
      if not _real(w) or w < 0:
        raise _err(f"weights[{name!r}]", w, "[0, inf)")
      if name in given:   # pairs may repeat a name; a silent last-one-wins is a trap
        raise ValueError(f"weights: family={name!r} is given twice: accepted is each family "
                         "at most once")
      given[name] = float(w)
    if sum(given.values()) <= 0:
      raise _err("weights", weights, "weights >= 0 with a positive sum (all zero given)")
    return tuple((name, given.get(name, 0.0)) for name in FAMILIES)

  @staticmethod
  def _check_scalar(name, v, lo, hi, open_lo=False, open_hi=False):
    ok = _real(v) and (v > lo if open_lo else v >= lo) and (v < hi if open_hi else v <= hi)
    if not ok:
      lb = "(" if open_lo else "["
      rb = ")" if open_hi else "]"
      raise _err(name, v, f"{lb}{lo:g}, {hi:g}{rb}")

  def _check_bounds(self, name: str, b, kind: str) -> None:
    g = self.grid
    if not isinstance(b, Bounds):
      raise _err(name, b, "a terrain.Bounds(lo, hi)")
    for end in ("lo", "hi"):
      if not _real(getattr(b, end)):
        raise _err(f"{name}.{end}", getattr(b, end), "a finite number")
    if b.lo > b.hi:
      raise ValueError(f"{name}: lo={b.lo!r} > hi={b.hi!r} is invalid: accepted is lo <= hi "
                       "(min > max)")
    updown = min(g.z_max, -g.z_min)
    ranges = {
        "length": (0.0, math.inf, True, "(0, inf) m"),
        "size": (2 * g.cell, math.inf, False,
                 f"[{2 * g.cell:g}, inf) m (>= 2 cells: a flat top of >= 3 x 3 vertices)"),
        "gap": (2 * g.cell, math.inf, False, f"[{2 * g.cell:g}, inf) m (>= 2 cells)"),
        "height": (0.0, g.z_max, False, f"[0, z_max={g.z_max:g}] m"),
        "depth": (0.0, -g.z_min, False, f"[0, -z_min={-g.z_min:g}] m"),
        "signed": (0.0, updown, False, f"[0, min(z_max, -z_min)={updown:g}] m"),
        "span": (0.0, 2 * updown, False, f"[0, 2 * min(z_max, -z_min)={2 * updown:g}] m"),
        "count": (0.0, 10_000, False, "integers in [0, 10000]"),
        "angle": (0.0, 60.0, True, "(0, 60] deg"),
    }
    lo, hi, open_lo, text = ranges[kind]
    for end in ("lo", "hi"):
      v = getattr(b, end)
      if (v <= lo if open_lo else v < lo) or v > hi:
        raise _err(f"{name}.{end}", v, text)
      if kind == "count" and float(v) != int(v):
        raise _err(f"{name}.{end}", v, text)

  # -- derived ---------------------------------------------------------------

  @property
  def weight_vector(self) -> np.ndarray:
    return np.array([w for _, w in self.weights], np.float64)

  @property
  def active_families(self) -> tuple[int, ...]:
    """Family ids with a positive weight, in ``FAMILIES`` order."""
    return tuple(i for i, (_, w) in enumerate(self.weights) if w > 0)

  @property
  def usable_half_extent(self) -> tuple[float, float]:
    return (self.grid.size_x / 2 - self.border, self.grid.size_y / 2 - self.border)

  @property
  def coarse_shape(self) -> tuple[int, int]:
    s = self.path_stride
    return ((self.grid.nrow - 1) // s + 1, (self.grid.ncol - 1) // s + 1)


# ----------------------------------------------------------------------------
# The task


class Layout(NamedTuple):
  """The task's frame: start, target, their direction ``u`` and normal ``n``."""

  start: jax.Array    # (2,) x, y
  target: jax.Array   # (2,)
  yaw: jax.Array      # start heading
  bearing: jax.Array  # target direction relative to yaw, in [-pi, pi)
  d0: jax.Array       # horizontal start-to-target distance
  u: jax.Array        # (2,) unit vector start -> target
  n: jax.Array        # (2,) u rotated by +90 deg


class Task(NamedTuple):
  """One sampled task (a pytree; batched tasks have a leading env axis).

  ``start`` and ``target`` are 3-D: x, y and ground + ``cfg.target_height``
  (drop the robot at ``start``, e.g. ``robot.standing_qpos(*start, yaw)``).
  ``params`` are the realised family parameters, named by
  ``PARAM_NAMES[FAMILIES[family]]`` (zero padded to ``NUM_PARAMS``).
  """

  family: jax.Array      # int32 index into FAMILIES
  difficulty: jax.Array  # float32 in [0, 1]
  params: jax.Array      # (NUM_PARAMS,) float32
  heights: jax.Array     # (nrow, ncol) float32, metres
  start: jax.Array       # (3,)
  yaw: jax.Array
  target: jax.Array      # (3,)
  d0: jax.Array          # sampled horizontal distance
  bearing: jax.Array     # target bearing relative to the start yaw
  key: jax.Array         # the task key: regenerates this task exactly
  feasible: jax.Array    # bool: the final terrain passes path_check
  repaired: jax.Array    # bool: the family's terrain failed and was repaired


def hfield_data(cfg: TerrainConfig, task: Task) -> jax.Array:
  """MuJoCo ``hfield_data`` of a task (or a batch), flattened, in [0, 1]."""
  return heightfield.encode(cfg.grid, task.heights)


def outside_usable_area(cfg: TerrainConfig, xy: jax.Array) -> jax.Array:
  """True where a point (..., 2) is in the border band or off the grid: terminal."""
  hx, hy = cfg.usable_half_extent
  return (jnp.abs(xy[..., 0]) > hx) | (jnp.abs(xy[..., 1]) > hy)


def reached_target(cfg: TerrainConfig, task: Task, com: jax.Array) -> jax.Array:
  """True when the CoM (..., 3) is within the success radius of the target."""
  return jnp.linalg.norm(com - task.target, axis=-1) < cfg.success_radius


# ----------------------------------------------------------------------------
# Shared geometry helpers (all jittable, static shapes)


class _Ctx(NamedTuple):
  """Static context of the family functions (hashable)."""

  grid: GridConfig
  spawn_radius: float
  spawn_flatness: float
  keepout: float
  border: float


def _ctx(cfg: TerrainConfig) -> _Ctx:
  return _Ctx(cfg.grid, cfg.spawn_radius, cfg.spawn_flatness, cfg.keepout, cfg.border)


def _xy(grid: GridConfig):
  x = jnp.asarray(grid.x_coords(), jnp.float32)[None, :]
  y = jnp.asarray(grid.y_coords(), jnp.float32)[:, None]
  return x, y


def _local(lay: Layout, grid: GridConfig):
  """Every vertex in the task frame: a along start->target, b across."""
  x, y = _xy(grid)
  dx = x - lay.start[0]
  dy = y - lay.start[1]
  a = dx * lay.u[0] + dy * lay.u[1]
  b = dx * lay.n[0] + dy * lay.n[1]
  return a, b


def _dist_to(p: jax.Array, grid: GridConfig) -> jax.Array:
  x, y = _xy(grid)
  return jnp.sqrt((x - p[0]) ** 2 + (y - p[1]) ** 2)


def _nearest_vertex_height(h: jax.Array, p: jax.Array, grid: GridConfig) -> jax.Array:
  r, c = heightfield.world_to_index(grid, p[0], p[1])
  r = jnp.clip(jnp.round(r).astype(jnp.int32), 0, grid.nrow - 1)
  c = jnp.clip(jnp.round(c).astype(jnp.int32), 0, grid.ncol - 1)
  return h[r, c]


def _level_patches(h: jax.Array, lay: Layout, ctx: _Ctx) -> jax.Array:
  """Flatten-enough spawn patches on continuous terrain.

  Inside ``spawn_radius`` of the start (then the target) H is clipped to
  within spawn_flatness / 2 of the height at the nearest vertex; outside, the
  clip widens at 45 deg, so the patch merges into the terrain without new
  step edges. Texture below the tolerance stays (the robot still stands on
  rugged ground).
  """
  for p in (lay.start, lay.target):
    level = _nearest_vertex_height(h, p, ctx.grid)
    d = _dist_to(p, ctx.grid)
    m = ctx.spawn_flatness / 2 + jnp.maximum(d - ctx.spawn_radius, 0.0) * _SPAWN_BLEND_SLOPE
    h = jnp.clip(h, level - m, level + m)
  return h


def _smooth_noise01(key: jax.Array, sigma: jax.Array, grid: GridConfig) -> jax.Array:
  """U(0, 1) per vertex, Gaussian-smoothed with std ``sigma`` (m), rescaled to [0, 1].

  The smoothing is an FFT product with the Gaussian's transfer function
  exp(-2 pi^2 sigma^2 |f|^2): its cost does not depend on sigma, and the
  terrain is periodic over the grid (harmless for a stationary texture).
  """
  u = jax.random.uniform(key, grid.shape, jnp.float32)
  fy = jnp.fft.fftfreq(grid.nrow, d=grid.cell)[:, None]
  fx = jnp.fft.rfftfreq(grid.ncol, d=grid.cell)[None, :]
  transfer = jnp.exp(-2.0 * (jnp.pi ** 2) * sigma ** 2 * (fx ** 2 + fy ** 2))
  s = jnp.fft.irfft2(jnp.fft.rfft2(u - 0.5) * transfer, s=grid.shape).astype(jnp.float32)
  lo, hi = jnp.min(s), jnp.max(s)
  return (s - lo) / jnp.maximum(hi - lo, 1e-12)


def size_in_vertices(size, cell):
  """Vertices across a flat top of width ``size`` (m): round(size / cell) + 1."""
  return jnp.round(size / cell).astype(jnp.int32) + 1


def _slot_pitch(size, passage):
  # Each slot holds at most one pillar, inset by passage / 2 on each side, with
  # passage / 4 of room to jitter: neighbours are >= passage apart.
  return size + 1.25 * passage


def _pillar_slots(key, n_requested, size, passage, lay: Layout, ctx: _Ctx, k_max: int,
                  pitch_min: float, region: tuple[float, float, float]):
  """Non-overlapping square pillars on a jittered slot lattice around the route.

  Returns (r0, c0, active, s_v): lower-left vertex indices (k_max,), which of
  the k_max pillars exist, and the pillar width in vertices. ``region`` is
  (a_before, a_after, b_half): slots whose pillar centre lies at
  a in [-a_before, d0 + a_after], |b| <= b_half, inside the usable area and
  at least keepout + size from start and target are candidates; n of them
  are chosen at random (fewer if fewer exist: the realised count).
  """
  g = ctx.grid
  n_sx = max(1, int(g.size_x // pitch_min))
  n_sy = max(1, int(g.size_y // pitch_min))
  k_off, k_jit, k_pick = jax.random.split(key, 3)
  pitch = _slot_pitch(size, passage)
  s_v = size_in_vertices(size, g.cell)
  off = jax.random.uniform(k_off, (2,), minval=0.0, maxval=1.0) * pitch
  jit = jax.random.uniform(k_jit, (n_sy, n_sx, 2))
  j = jnp.arange(n_sx, dtype=jnp.float32)[None, :]
  i = jnp.arange(n_sy, dtype=jnp.float32)[:, None]
  slot_x = -g.size_x / 2 + off[0] + j * pitch           # slot lower-left corner
  slot_y = -g.size_y / 2 + off[1] + i * pitch
  room = pitch - size - passage
  px = slot_x + passage / 2 + jit[..., 0] * room        # pillar lower-left corner
  py = slot_y + passage / 2 + jit[..., 1] * room
  c0 = jnp.ceil((px + g.size_x / 2) / g.cell - 1e-4).astype(jnp.int32)
  r0 = jnp.ceil((py + g.size_y / 2) / g.cell - 1e-4).astype(jnp.int32)
  width = (s_v - 1).astype(jnp.float32) * g.cell
  cx = -g.size_x / 2 + c0 * g.cell + width / 2          # pillar centre (m)
  cy = -g.size_y / 2 + r0 * g.cell + width / 2
  dx, dy = cx - lay.start[0], cy - lay.start[1]
  a = dx * lay.u[0] + dy * lay.u[1]
  b = dx * lay.n[0] + dy * lay.n[1]
  a_before, a_after, b_half = region
  hx = g.size_x / 2 - ctx.border
  hy = g.size_y / 2 - ctx.border
  clear = ctx.keepout + width * 0.7072
  candidate = ((a >= -a_before) & (a <= lay.d0 + a_after) & (jnp.abs(b) <= b_half)
               & (jnp.abs(cx) + width / 2 <= hx) & (jnp.abs(cy) + width / 2 <= hy)
               & (jnp.hypot(cx - lay.start[0], cy - lay.start[1]) > clear)
               & (jnp.hypot(cx - lay.target[0], cy - lay.target[1]) > clear))
  prio = jnp.where(candidate, jax.random.uniform(k_pick, candidate.shape), -1.0)
  k = min(k_max, n_sx * n_sy)
  best, idx = jax.lax.top_k(prio.reshape(-1), k)
  active = (jnp.arange(k) < n_requested) & (best >= 0.0)
  if k < k_max:  # a tiny grid: fewer slots than the count's upper bound
    pad = k_max - k
    idx = jnp.concatenate([idx, jnp.zeros(pad, idx.dtype)])
    active = jnp.concatenate([active, jnp.zeros(pad, bool)])
  return r0.reshape(-1)[idx], c0.reshape(-1)[idx], active, s_v


def _rasterize_squares(r0, c0, active, s_v, grid: GridConfig) -> jax.Array:
  """Boolean map of the union of squares of s_v x s_v vertices (separable)."""
  r = jnp.arange(grid.nrow)[None, :]
  c = jnp.arange(grid.ncol)[None, :]
  rows = ((r >= r0[:, None]) & (r < r0[:, None] + s_v) & active[:, None]).astype(jnp.float32)
  cols = ((c >= c0[:, None]) & (c < c0[:, None] + s_v)).astype(jnp.float32)
  inside = jnp.einsum("kr,kc->rc", rows, cols, precision=jax.lax.Precision.HIGHEST)
  return inside > 0.5


def _pad(p: Sequence) -> jax.Array:
  p = [jnp.asarray(v, jnp.float32) for v in p]
  p += [jnp.zeros((), jnp.float32)] * (NUM_PARAMS - len(p))
  return jnp.stack(p)


# ----------------------------------------------------------------------------
# Families: (key, raw, layout, ctx, bounds) -> (params, H)
#
# ``raw`` holds the drawn bounds fields in dataclass order.


def flat(key, raw, lay, ctx, bounds):
  del key, raw, bounds
  # 0 * d0 rather than a literal 0: a constant terrain would make XLA
  # constant-fold the whole path check at compile time (seconds).
  return _pad([]), jnp.broadcast_to(0.0 * lay.d0, ctx.grid.shape).astype(jnp.float32)


def rugged(key, raw, lay, ctx, bounds):
  del bounds
  relief, sigma = raw[0], raw[1]
  h_min, h_max = -relief / 2, relief / 2
  h = h_min + _smooth_noise01(key, sigma, ctx.grid) * relief
  return _pad([h_min, h_max, sigma]), _level_patches(h, lay, ctx)


def _pillar_family(sign, key, raw, lay, ctx, bounds):
  count, size, level, passage = raw[0], raw[1], raw[2], raw[3]
  pitch_min = _slot_pitch(min(bounds.size.lo, bounds.size.hi),
                          min(bounds.passage.lo, bounds.passage.hi))
  r0, c0, active, s_v = _pillar_slots(key, count, size, passage, lay, ctx,
                                      int(bounds.count.hi), pitch_min, (1.0, 1.0, 2.0))
  inside = _rasterize_squares(r0, c0, active, s_v, ctx.grid)
  h = jnp.where(inside, sign * level, 0.0).astype(jnp.float32)
  size_real = (s_v - 1).astype(jnp.float32) * ctx.grid.cell
  return _pad([jnp.sum(active), size_real, level, passage]), h


def holes(key, raw, lay, ctx, bounds):
  return _pillar_family(-1.0, key, raw, lay, ctx, bounds)


def obstacles(key, raw, lay, ctx, bounds):
  return _pillar_family(+1.0, key, raw, lay, ctx, bounds)


def _stairs_up_heights(key, raw, lay, ctx):
  step_h, tread = raw[0], raw[1]
  g = ctx.grid
  a, _ = _local(lay, g)
  first = ctx.keepout + 0.5 * jax.random.uniform(key)
  # The last row starts no later than keepout before the target, and the
  # whole flight stays below z_max.
  n_geo = jnp.floor((lay.d0 - ctx.keepout - first) / tread) + 1
  n_z = jnp.floor((g.z_max - 0.02) / step_h)
  n = jnp.maximum(jnp.minimum(n_geo, n_z), 1.0)
  level = jnp.clip(jnp.floor((a - first) / tread) + 1.0, 0.0, n)
  return (step_h, tread, n, first), level, n


def stairs_up(key, raw, lay, ctx, bounds):
  del bounds
  p, level, _ = _stairs_up_heights(key, raw, lay, ctx)
  return _pad(p), (level * p[0]).astype(jnp.float32)


def stairs_down(key, raw, lay, ctx, bounds):
  # The same flight seen from the top: start on the upper landing.
  del bounds
  p, level, n = _stairs_up_heights(key, raw, lay, ctx)
  return _pad(p), ((n - level) * p[0]).astype(jnp.float32)


def gaps(key, raw, lay, ctx, bounds):
  del key, bounds
  width, depth, count = raw[0], raw[1], raw[2]
  a, _ = _local(lay, ctx.grid)
  first = ctx.keepout
  span = lay.d0 - 2 * ctx.keepout
  # As many gaps as fit with platforms between them, at least one where one
  # fits between the keepouts at all; none when count is 0 or the keepouts
  # leave less than a gap's width (d0 < 2 * keepout + width).
  fits = (count >= 1) & (span >= width)
  n = jnp.where(fits, jnp.clip(jnp.minimum(count, jnp.floor(span / (width + _MIN_GAP_PLATFORM))),
                               1.0, None), 0.0)
  spacing = jnp.maximum(span, 1e-3) / jnp.maximum(n, 1.0)
  t = (a - first) / spacing
  k = jnp.floor(t)
  in_gap = (k >= 0) & (k < n) & (jnp.abs(t - k - 0.5) * spacing < width / 2)
  h = jnp.where(in_gap, -depth, 0.0).astype(jnp.float32)
  return _pad([width, depth, n, first + spacing / 2, spacing]), h


def hills(key, raw, lay, ctx, bounds):
  del bounds
  amplitude, sigma = raw[0], raw[1]
  h = amplitude * _smooth_noise01(key, sigma, ctx.grid)
  return _pad([amplitude, sigma]), _level_patches(h, lay, ctx)


def cliff_centerline(a, d0, amplitude, windings):
  """Lateral offset of the cliff path's centre and its slope, at a (clipped)."""
  ac = jnp.clip(a, 0.0, d0)
  w = jnp.pi * windings / d0
  inside = (a >= 0) & (a <= d0)
  return amplitude * jnp.sin(w * ac), jnp.where(inside, amplitude * w * jnp.cos(w * ac), 0.0)


def cliff(key, raw, lay, ctx, bounds):
  del bounds
  width, depth, amplitude, windings = raw[0], raw[1], raw[2], raw[3]
  amplitude = amplitude * jnp.where(jax.random.bernoulli(key), 1.0, -1.0)
  g = ctx.grid
  a, b = _local(lay, g)
  bc, slope = cliff_centerline(a, lay.d0, amplitude, windings)
  # |b - bc| <= W/2 * sqrt(1 + slope^2): the path's width measured across it.
  on_path = (jnp.abs(b - bc) <= width / 2 * jnp.sqrt(1.0 + slope ** 2)) \
      & (a >= 0) & (a <= lay.d0)
  pad_r = jnp.maximum(width / 2, ctx.spawn_radius + 0.1)
  on_path |= _dist_to(lay.start, g) <= pad_r
  on_path |= _dist_to(lay.target, g) <= pad_r
  h = jnp.where(on_path, 0.0, -depth).astype(jnp.float32)
  return _pad([width, depth, amplitude, windings]), h


def forest(key, raw, lay, ctx, bounds):
  count, trunk, height, passage, relief = raw[0], raw[1], raw[2], raw[3], raw[4]
  k_ground, k_trees = jax.random.split(key)
  ground = (_smooth_noise01(k_ground, _FOREST_GROUND_SIGMA, ctx.grid) - 0.5) * relief
  ground = _level_patches(ground, lay, ctx)
  pitch_min = _slot_pitch(min(bounds.trunk.lo, bounds.trunk.hi),
                          min(bounds.passage.lo, bounds.passage.hi))
  r0, c0, active, s_v = _pillar_slots(k_trees, count, trunk, passage, lay, ctx,
                                      int(bounds.count.hi), pitch_min, (1.5, 1.5, 2.5))
  inside = _rasterize_squares(r0, c0, active, s_v, ctx.grid)
  h = jnp.where(inside, height, ground).astype(jnp.float32)
  trunk_real = (s_v - 1).astype(jnp.float32) * ctx.grid.cell
  return _pad([jnp.sum(active), trunk_real, height, passage, relief]), h


def slopes(key, raw, lay, ctx, bounds):
  del bounds
  angle, rise, plateau = raw[0], raw[1], raw[2]
  sign = jnp.where(jax.random.bernoulli(key), 1.0, -1.0)
  a, _ = _local(lay, ctx.grid)
  t = jnp.tan(jnp.deg2rad(angle))
  # Up, plateau, down, all between the keepouts (start and target on flat
  # ground): shorten the plateau first, then lower the rise, to fit d0.
  a0 = ctx.keepout
  span = lay.d0 - 2 * ctx.keepout
  plateau = jnp.clip(span - 2 * rise / t, 0.0, plateau)
  # No room between the keepouts (d0 < 2 * keepout): flat, not a negative rise.
  rise = jnp.clip(t * (span - plateau) / 2, 0.0, rise)
  a2 = a0 + 2 * rise / t + plateau
  h = sign * jnp.clip(jnp.minimum(t * (a - a0), t * (a2 - a)), 0.0, rise)
  return _pad([angle, rise, plateau, sign, a0]), h.astype(jnp.float32)


def stepping_stone_lattice(stone, gap, cell):
  """(stone width, lattice pitch) in vertices; gap is lip to lip."""
  s_v = size_in_vertices(stone, cell)
  p_v = s_v - 1 + jnp.maximum(jnp.round(gap / cell).astype(jnp.int32), 2)
  return s_v, p_v


def stepping_stones(key, raw, lay, ctx, bounds):
  stone, gap, depth, jitter = raw[0], raw[1], raw[2], raw[3]
  g = ctx.grid
  k_off, k_top = jax.random.split(key)
  s_v, p_v = stepping_stone_lattice(stone, gap, g.cell)
  off = jax.random.randint(k_off, (2,), 0, 10_000) % p_v
  r = jnp.arange(g.nrow)[:, None]
  c = jnp.arange(g.ncol)[None, :]
  on_stone = (((r - off[0]) % p_v) < s_v) & (((c - off[1]) % p_v) < s_v)
  # One height per stone from a table indexed by the stone's lattice cell.
  p_min = int(min(bounds.stone.lo, bounds.stone.hi) / g.cell + 0.5) + 1
  n_tab_r, n_tab_c = g.nrow // p_min + 2, g.ncol // p_min + 2
  tops = jax.random.uniform(k_top, (n_tab_r, n_tab_c), minval=-1.0, maxval=1.0) * jitter
  ir = jnp.clip((r - off[0]) // p_v + 1, 0, n_tab_r - 1)
  ic = jnp.clip((c - off[1]) // p_v + 1, 0, n_tab_c - 1)
  top = tops[ir, ic]
  a, _ = _local(lay, g)
  in_pit = (a >= ctx.keepout) & (a <= lay.d0 - ctx.keepout)
  h = jnp.where(in_pit, jnp.where(on_stone, top, -depth), 0.0).astype(jnp.float32)
  gap_real = (p_v - s_v + 1).astype(jnp.float32) * g.cell
  stone_real = (s_v - 1).astype(jnp.float32) * g.cell
  return _pad([stone_real, gap_real, depth, jitter]), h


FAMILY_FNS: dict[str, Callable] = {
    "flat": flat, "rugged": rugged, "holes": holes, "obstacles": obstacles,
    "stairs_up": stairs_up, "stairs_down": stairs_down, "gaps": gaps, "hills": hills,
    "cliff": cliff, "forest": forest, "slopes": slopes, "stepping_stones": stepping_stones,
}

PARAM_NAMES: dict[str, tuple[str, ...]] = {
    "flat": (),
    "rugged": ("h_min", "h_max", "sigma"),
    "holes": ("count", "size", "depth", "passage"),
    "obstacles": ("count", "size", "height", "passage"),
    "stairs_up": ("step_height", "step_length", "num_steps", "first_riser"),
    "stairs_down": ("step_height", "step_length", "num_steps", "first_riser"),
    "gaps": ("width", "depth", "count", "first_centre", "spacing"),
    "hills": ("amplitude", "sigma"),
    "cliff": ("width", "depth", "amplitude", "windings"),
    "forest": ("count", "trunk", "height", "passage", "relief"),
    "slopes": ("angle", "rise", "plateau", "sign", "ramp_start"),
    "stepping_stones": ("stone", "gap", "depth", "jitter"),
}
assert set(FAMILY_FNS) == set(FAMILIES) == set(PARAM_NAMES)
assert max(len(v) for v in PARAM_NAMES.values()) <= NUM_PARAMS


def param(task: Task, name: str) -> jax.Array:
  """A named realised parameter of a single (unbatched) task, by its family."""
  fam = FAMILIES[int(task.family)]
  return task.params[PARAM_NAMES[fam].index(name)]


def draw_params(key: jax.Array, bounds, difficulty) -> jax.Array:
  """Draw a family's bounds fields: easy + u * difficulty * (hard - easy).

  Counts are rounded to integers. Returns the raw vector in field order.
  """
  fields = dataclasses.fields(bounds)
  if not fields:
    return jnp.zeros((0,), jnp.float32)
  u = jax.random.uniform(key, (len(fields),))
  out = []
  for i, f in enumerate(fields):
    b = getattr(bounds, f.name)
    easy, hard = (b.lo, b.hi) if f.metadata["harder"] > 0 else (b.hi, b.lo)
    v = easy + u[i] * difficulty * (hard - easy)
    if f.metadata["kind"] == "count":
      v = jnp.round(v)
    out.append(v)
  return jnp.stack(out).astype(jnp.float32)


# ----------------------------------------------------------------------------
# Feasibility: closing, blocked vertices, clearance, reachability sweeps


def _skew(f: jax.Array, fill) -> jax.Array:
  """(R, C) -> (R, C + R - 1) with out[r, j] = f[r, j - r] (``fill`` elsewhere).

  Anti-diagonals (steps of (+1, -1)) of f become columns of the result, so a
  column-wise reduce_window is a diagonal window. Pure pad + reshape.
  """
  nr, nc = f.shape
  flat = jnp.pad(f, ((0, 0), (0, nr)), constant_values=fill).reshape(-1)
  return flat[:nr * (nc + nr - 1)].reshape(nr, nc + nr - 1)


def _unskew(g: jax.Array, nc: int) -> jax.Array:
  """Inverse of ``_skew``: (R, C + R - 1) -> (R, C)."""
  nr = g.shape[0]
  flat = jnp.pad(g.reshape(-1), (0, nr))
  return flat.reshape(nr, nc + nr)[:, :nc]


def _closing_1d(f: jax.Array, length: int, axis: int) -> jax.Array:
  """Grey closing along one axis with a window of ``length`` vertices.

  Dilation: max over the window ending at x; erosion: min over the windows
  starting at x. Off the grid counts as bottomless (-inf) and the dilation is
  evaluated there too, so a depression that runs off the grid is never
  bridged by a window reaching past the edge.
  """
  n = f.shape[axis]
  ext = [(0, 0), (0, 0)]
  ext[axis] = (length - 1, length - 1)
  f = jnp.pad(f, ext, constant_values=-jnp.inf)
  window = [1, 1]
  window[axis] = length
  before = [(0, 0), (0, 0)]
  before[axis] = (length - 1, 0)
  after = [(0, 0), (0, 0)]
  after[axis] = (0, length - 1)
  dil = jax.lax.reduce_window(f, -jnp.inf, jax.lax.max, window, (1, 1), before)
  ero = jax.lax.reduce_window(dil, jnp.inf, jax.lax.min, window, (1, 1), after)
  return jax.lax.slice_in_dim(ero, length - 1, length - 1 + n, axis=axis)


def gap_closing(cfg: TerrainConfig, h: jax.Array) -> jax.Array:
  """H with every depression up to ``max_gap_width`` wide (lip to lip, in one
  of the 4 grid directions) filled to its lower lip: a crossable gap.

  A closing along a direction with a window of L vertices fills a depression
  whose lips are j - i steps apart iff j - i <= L, so L = floor(gap / step)
  with step = cell along rows/columns and cell * sqrt(2) along diagonals.
  Rows and columns first, then both diagonals on that result: the cross
  between four stepping stones is bridged once the gaps beside it are. Written
  as reduce_window ops (diagonals on a skewed copy) so XLA keeps the terrain
  as one buffer instead of re-evaluating it in every shifted read.
  """
  cell = cfg.grid.cell
  out = h
  l_axis = int(math.floor(cfg.max_gap_width / cell + 1e-6))
  l_diag = int(math.floor(cfg.max_gap_width / (cell * math.sqrt(2)) + 1e-6))
  if l_axis >= 2:
    out = jnp.maximum(jnp.maximum(out, _closing_1d(h, l_axis, 1)), _closing_1d(h, l_axis, 0))
  if l_diag >= 2:
    base, nc = out, h.shape[1]
    for flip in (False, True):  # anti-diagonal, then diagonal (columns flipped)
      f = base[:, ::-1] if flip else base
      c = _unskew(_closing_1d(_skew(f, -jnp.inf), l_diag, 0), nc)
      out = jnp.maximum(out, c[:, ::-1] if flip else c)
  return out


def walkable_nodes(cfg: TerrainConfig, h: jax.Array) -> jax.Array:
  """Coarse nodes (every path_stride-th vertex) where the trunk's centre may go.

  Bool (nrow_c, ncol_c): not within robot_clearance of a vertex whose 3 x 3
  neighbourhood (after gap closing) rises more than max_step_height, and
  inside the usable area.
  """
  g = cfg.grid
  filled = gap_closing(cfg, h)
  hi = jax.lax.reduce_window(filled, -jnp.inf, jax.lax.max, (3, 3), (1, 1), "SAME")
  lo = jax.lax.reduce_window(filled, jnp.inf, jax.lax.min, (3, 3), (1, 1), "SAME")
  blocked = (hi - lo > cfg.max_step_height).astype(jnp.float32)
  rc = int(math.ceil(cfg.robot_clearance / g.cell - 1e-6))
  s = cfg.path_stride
  # Separable square inflation, sampled at the coarse nodes.
  inflated = jax.lax.reduce_window(blocked, 0.0, jax.lax.max, (1, 2 * rc + 1), (1, s),
                                   ((0, 0), (rc, rc)))
  inflated = jax.lax.reduce_window(inflated, 0.0, jax.lax.max, (2 * rc + 1, 1), (s, 1),
                                   ((rc, rc), (0, 0)))
  nr, nc = cfg.coarse_shape
  inflated = inflated[:nr, :nc]
  xc = jnp.asarray(g.x_coords()[::s], jnp.float32)[None, :nc]
  yc = jnp.asarray(g.y_coords()[::s], jnp.float32)[:nr, None]
  hx, hy = cfg.usable_half_extent
  inside = (jnp.abs(xc) <= hx) & (jnp.abs(yc) <= hy)
  return (inflated < 0.5) & inside


def coarse_node(cfg: TerrainConfig, xy: jax.Array) -> tuple[jax.Array, jax.Array]:
  """The coarse node nearest to a point: (row, col) int32."""
  r, c = heightfield.world_to_index(cfg.grid, xy[0], xy[1])
  s = cfg.path_stride
  nr, nc = cfg.coarse_shape
  return (jnp.clip(jnp.round(r / s).astype(jnp.int32), 0, nr - 1),
          jnp.clip(jnp.round(c / s).astype(jnp.int32), 0, nc - 1))


def _spread(reach: jax.Array, walk: jax.Array, axis: int, reverse: bool) -> jax.Array:
  """Carry reach along runs of walkable nodes in one direction of one axis.

  The recurrence r[c] = s[c] | (e[c] & r[c-1]), with e[c] = the edge from the
  previous node (both walkable), is an associative scan over pairs (s, e):
  log-depth, so a whole row or column is covered in one go.
  """
  step = -1 if reverse else 1
  pad = [(0, 0), (0, 0)]
  pad[axis] = (1, 0) if step == 1 else (0, 1)
  n = walk.shape[axis]
  prev = jnp.pad(walk, pad, constant_values=False)
  prev = jax.lax.slice_in_dim(prev, 0 if step == 1 else 1, n + (0 if step == 1 else 1),
                              axis=axis)
  edge = walk & prev

  def combine(a, b):
    sa, ea = a
    sb, eb = b
    return sb | (eb & sa), ea & eb

  spread, _ = jax.lax.associative_scan(combine, (reach, edge), reverse=reverse, axis=axis)
  return spread


def _sweep(reach: jax.Array, walk: jax.Array) -> jax.Array:
  """One sweep: spread along rows (both ways), then along columns (both ways)."""
  for axis in (1, 0):
    reach = _spread(reach, walk, axis, False) | _spread(reach, walk, axis, True)
  return reach


def reachable_nodes(cfg: TerrainConfig, h: jax.Array, start_xy: jax.Array):
  """(reached, walkable, sweeps used): coarse nodes reachable from the start."""
  walk = walkable_nodes(cfg, h)
  r, c = coarse_node(cfg, start_xy)
  reach0 = jnp.zeros_like(walk).at[r, c].set(True) & walk

  def cond(state):
    _, changed, it = state
    return changed & (it < cfg.path_max_sweeps)

  def body(state):
    reach, _, it = state
    new = _sweep(reach, walk)
    return new, jnp.any(new != reach), it + 1

  reach, _, sweeps = jax.lax.while_loop(cond, body, (reach0, jnp.array(True), jnp.array(0)))
  return reach, walk, sweeps


def path_check(cfg: TerrainConfig, h: jax.Array, start_xy: jax.Array,
               target_xy: jax.Array) -> jax.Array:
  """True iff a path from start to target exists under the feasibility limits."""
  reach, _, _ = reachable_nodes(cfg, h, start_xy)
  r, c = coarse_node(cfg, target_xy)
  return reach[r, c]


def _relax_line(dist: jax.Array, link: jax.Array, step: float, axis: int,
                reverse: bool) -> jax.Array:
  """d[i] = min(d[i], d[i-1] + step) along ``axis`` wherever ``link[i]`` (the
  edge between i-1 and i is walkable); i+1 instead of i-1 when ``reverse``.

  The min-plus recurrence d[i] = min(s[i], a[i] + d[i-1]), a[i] = step on a
  link and inf elsewhere, composes associatively as (s_a, a_a) then
  (s_b, a_b) -> (min(s_b, a_b + s_a), a_a + a_b): a log-depth scan, like
  ``_spread``'s, so a whole line is relaxed in one go.
  """
  if reverse:  # the edge (i, i+1) is link[i + 1]
    n = link.shape[axis]
    pad = [(0, 0), (0, 0)]
    pad[axis] = (0, 1)
    link = jax.lax.slice_in_dim(jnp.pad(link, pad, constant_values=False), 1, n + 1, axis=axis)
  add = jnp.where(link, jnp.float32(step), jnp.inf)

  def combine(a, b):
    sa, aa = a
    sb, ab = b
    return jnp.minimum(sb, ab + sa), aa + ab

  out, _ = jax.lax.associative_scan(combine, (dist, add), reverse=reverse, axis=axis)
  return out


def _shifted(x: jax.Array, dr: int, dc: int, fill) -> jax.Array:
  """y[r, c] = x[r - dr, c - dc] (``fill`` off the grid)."""
  nr, nc = x.shape
  x = jnp.pad(x, ((1, 1), (1, 1)), constant_values=fill)
  return jax.lax.slice(x, (1 - dr, 1 - dc), (1 - dr + nr, 1 - dc + nc))


def _relax_round(dist: jax.Array, walk: jax.Array, step: float) -> jax.Array:
  """Relax every row and column, then every diagonal, both ways (one round)."""
  for axis in (1, 0):
    link = walk & _shifted(walk, 1 - axis, axis, False)
    for reverse in (False, True):
      dist = _relax_line(dist, link, step, axis, reverse)
  nc = walk.shape[1]
  for flip in (False, True):  # anti-diagonals, then diagonals (columns flipped)
    w = walk[:, ::-1] if flip else walk
    d = dist[:, ::-1] if flip else dist
    # The anti-diagonal edge (r-1, c+1) -> (r, c), no corner cutting (as
    # find_path_np): both ends and both corners walkable. _skew makes
    # anti-diagonals columns.
    link = (w & _shifted(w, 1, -1, False) & _shifted(w, 1, 0, False)
            & _shifted(w, 0, -1, False))
    d, link = _skew(d, jnp.inf), _skew(link, False)
    for reverse in (False, True):
      d = _relax_line(d, link, step * math.sqrt(2), 0, reverse)
    d = _unskew(d, nc)
    dist = jnp.minimum(dist, d[:, ::-1] if flip else d)
  return dist


def route_length(cfg: TerrainConfig, h: jax.Array, start_xy: jax.Array,
                 target_xy: jax.Array) -> jax.Array:
  """Length (m) of the shortest 8-connected path over the walkable coarse nodes
  from the start's node to the target's (inf if none): the route
  ``path_check`` accepts, measured. Jittable and vmappable.

  Steps cost the node spacing (diagonals sqrt(2) x, no corner cutting).
  Each round relaxes whole rows, columns and diagonals (min-plus scans), so
  a route needs about one round per change of direction; at the fixed point
  every edge is relaxed and the distances are exact shortest paths on that
  graph (capped at ``cfg.path_max_sweeps`` rounds: beyond it, an upper bound).
  """
  walk = walkable_nodes(cfg, h)
  st = cfg.path_stride * cfg.grid.cell
  r, c = coarse_node(cfg, start_xy)
  dist0 = jnp.full(walk.shape, jnp.inf, jnp.float32).at[r, c].set(
      jnp.where(walk[r, c], 0.0, jnp.inf))

  def body(state):
    dist, _, it = state
    new = jnp.where(walk, _relax_round(dist, walk, st), jnp.inf)
    return new, jnp.any(new < dist), it + 1

  dist, _, _ = jax.lax.while_loop(lambda s: s[1] & (s[2] < cfg.path_max_sweeps), body,
                                  (dist0, jnp.array(True), jnp.array(0)))
  tr, tc = coarse_node(cfg, target_xy)
  return dist[tr, tc]


def repair_corridor(cfg: TerrainConfig, h: jax.Array, lay: Layout) -> jax.Array:
  """Carve a straight walkable corridor: a ramp from the start to the target level."""
  g = cfg.grid
  a, b = _local(lay, g)
  ls = _nearest_vertex_height(h, lay.start, g)
  lt = _nearest_vertex_height(h, lay.target, g)
  ramp = ls + (lt - ls) * jnp.clip(a / lay.d0, 0.0, 1.0)
  # Wide enough for the check at any angle: the blocked rim (one vertex), the
  # clearance inflation (a square: up to sqrt(2) x along a diagonal) and the
  # coarse nodes' spacing, plus a margin.
  half = (cfg.robot_clearance * math.sqrt(2) + (2 + cfg.path_stride) * g.cell
          + _REPAIR_EXTRA_WIDTH / 2)
  inside = (jnp.abs(b) <= half) & (a >= -cfg.spawn_radius) & (a <= lay.d0 + cfg.spawn_radius)
  return jnp.where(inside, ramp, h)


# ----------------------------------------------------------------------------
# Sampling


def sample_layout(key: jax.Array, cfg: TerrainConfig) -> Layout:
  """Start, yaw, bearing, d_0 and target (see the module doc)."""
  k_yaw, k_bear, k_d, k_mid = jax.random.split(key, 4)
  yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
  bearing = jax.random.uniform(k_bear, (), minval=-cfg.max_bearing, maxval=cfg.max_bearing)
  d0 = jax.random.uniform(k_d, (), minval=cfg.d0.lo, maxval=cfg.d0.hi)
  theta = yaw + bearing
  u = jnp.stack([jnp.cos(theta), jnp.sin(theta)])
  n = jnp.stack([-u[1], u[0]])
  hx, hy = cfg.usable_half_extent
  room = jnp.array([hx, hy]) - cfg.spawn_radius - jnp.abs(u) * d0 / 2
  mid = (jax.random.uniform(k_mid, (2,)) * 2 - 1) * jnp.maximum(room, 0.0)
  start = mid - u * d0 / 2
  target = mid + u * d0 / 2
  return Layout(start, target, yaw, bearing, d0, u, n)


def _family_generator(cfg: TerrainConfig, family: int) -> Callable:
  name = FAMILIES[family]
  bounds = getattr(cfg.families, name)
  fn = FAMILY_FNS[name]
  ctx = _ctx(cfg)

  def generate(key, difficulty, lay):
    k_params, k_terrain = jax.random.split(key)
    raw = draw_params(k_params, bounds, difficulty)
    params, h = fn(k_terrain, raw, lay, ctx, bounds)
    return params.astype(jnp.float32), h.astype(jnp.float32)

  return generate


def sample_task_of_family(key: jax.Array, family, cfg: TerrainConfig,
                          difficulty=None, active_only: bool = False) -> Task:
  """The task of a given family from a key (family: int or traced int32).

  A Python int calls that family's function alone; a traced index goes
  through ``lax.switch`` (under vmap with a batched index, every branch is
  evaluated: see the module doc). ``active_only``: the switch has branches
  for the positive-weight families only (the family must be one of them), so
  zero-weight families cost nothing; the task is the same. A Python int
  outside the families (or, with ``active_only``, not an active one) raises;
  a traced index cannot, so an invalid one builds the family ``lax.switch``
  clamps it to, and ``Task.family`` reports the family actually built.
  """
  difficulty = cfg.difficulty if difficulty is None else difficulty
  difficulty = jnp.asarray(difficulty, jnp.float32)
  k_layout = jax.random.fold_in(key, 1)
  k_terrain = jax.random.fold_in(key, 2)
  lay = sample_layout(k_layout, cfg)
  if isinstance(family, (int, np.integer)) and not isinstance(family, bool):
    allowed = cfg.active_families if active_only else tuple(range(len(FAMILIES)))
    if int(family) not in allowed:
      raise ValueError(f"family={family!r} is invalid: accepted values are {allowed}"
                       + (" (the positive-weight families)" if active_only else
                          f" (indices of {FAMILIES})"))
    params, h = _family_generator(cfg, int(family))(k_terrain, difficulty, lay)
    built = jnp.asarray(family, jnp.int32)
  else:
    ids = cfg.active_families if active_only else tuple(range(len(FAMILIES)))
    branches = [_family_generator(cfg, f) for f in ids]
    position = np.zeros(len(FAMILIES), np.int32)
    position[list(ids)] = np.arange(len(ids))
    index = jnp.asarray(position)[family]
    params, h = jax.lax.switch(index, branches, k_terrain, difficulty, lay)
    built = jnp.asarray(ids, jnp.int32)[jnp.clip(index, 0, len(ids) - 1)]
  g = cfg.grid
  h = jnp.clip(h, g.z_min, g.z_max)
  ok = path_check(cfg, h, lay.start, lay.target)

  def repair(h):
    h = repair_corridor(cfg, h, lay)
    return h, path_check(cfg, h, lay.start, lay.target)

  # A real branch for one task; under vmap with a batched ``ok`` both run.
  h, feasible = jax.lax.cond(ok, lambda h: (h, ok), repair, h)
  ground_s = heightfield.height_at(g, h, lay.start[0], lay.start[1])
  ground_t = heightfield.height_at(g, h, lay.target[0], lay.target[1])
  start = jnp.stack([lay.start[0], lay.start[1], ground_s + cfg.target_height])
  target = jnp.stack([lay.target[0], lay.target[1], ground_t + cfg.target_height])
  return Task(family=built, difficulty=difficulty, params=params,
              heights=h, start=start, yaw=lay.yaw, target=target, d0=lay.d0,
              bearing=lay.bearing, key=key, feasible=feasible, repaired=~ok)


# One compiled sampler per config, shared by every caller in a process (the
# preview, tests): family and difficulty are traced, so all families share it.
sample_task_of_family_jit = jax.jit(sample_task_of_family, static_argnames=("cfg",))


def sample_family(key: jax.Array, cfg: TerrainConfig) -> jax.Array:
  """The family of a task key under the weighted mix (int32)."""
  logits = jnp.log(jnp.asarray(cfg.weight_vector, jnp.float32))  # -inf for weight 0
  return jax.random.categorical(jax.random.fold_in(key, 0), logits).astype(jnp.int32)


def sample_task(key: jax.Array, cfg: TerrainConfig, difficulty=None) -> Task:
  """One task from the weighted family mix; reproducible from ``key``."""
  return sample_task_of_family(key, sample_family(key, cfg), cfg, difficulty, active_only=True)


def _per_env(difficulty, cfg, num_envs):
  d = cfg.difficulty if difficulty is None else difficulty
  return jnp.broadcast_to(jnp.asarray(d, jnp.float32), (num_envs,))


def sample_tasks(key: jax.Array, cfg: TerrainConfig, num_envs: int, difficulty=None,
                 family=None, chunk: Optional[int] = None, active_only: bool = False) -> Task:
  """``num_envs`` tasks, one key each (``split(key, num_envs)``).

  family None: the weighted mix (lax.switch under vmap: every family is
  evaluated per env). family given (int or traced scalar, e.g. from
  ``sequential_family``): every env on that family, only it evaluated.
  difficulty: scalar or (num_envs,). chunk: generate in chunks of this many
  envs (lax.map) to bound memory. active_only: see ``sample_task_of_family``.
  """
  keys = jax.random.split(key, num_envs)
  diffs = _per_env(difficulty, cfg, num_envs)
  if family is None:
    fn = lambda kd: sample_task(kd[0], cfg, kd[1])  # noqa: E731
  else:
    fn = lambda kd: sample_task_of_family(kd[0], family, cfg, kd[1], active_only)  # noqa: E731
  if chunk is None or chunk >= num_envs:
    return jax.vmap(fn)((keys, diffs))
  return jax.lax.map(fn, (keys, diffs), batch_size=chunk)


def sequential_family(cfg: TerrainConfig, step) -> jax.Array:
  """The sequential schedule: the active family for a global step (jittable).

  Families with a positive weight take turns in ``FAMILIES`` order, each for
  ``cfg.sequential_steps_per_family`` steps, cycling.
  """
  active = jnp.asarray(cfg.active_families, jnp.int32)
  k = (jnp.asarray(step) // cfg.sequential_steps_per_family) % len(cfg.active_families)
  return active[k]


def sample_tasks_for_step(key: jax.Array, cfg: TerrainConfig, step, num_envs: int,
                          difficulty=None, chunk: Optional[int] = None) -> Task:
  """Tasks under ``cfg.schedule``: 'mixed' ignores step, 'sequential' uses it."""
  if cfg.schedule == "sequential":
    return sample_tasks(key, cfg, num_envs, difficulty, family=sequential_family(cfg, step),
                        chunk=chunk, active_only=True)
  return sample_tasks(key, cfg, num_envs, difficulty, chunk=chunk)


# ----------------------------------------------------------------------------
# Task pool


def pool_family_counts(cfg: TerrainConfig, size: int) -> np.ndarray:
  """Static tasks per family in a pool of ``size``: weights, largest remainder."""
  w = cfg.weight_vector / cfg.weight_vector.sum()
  exact = w * size
  counts = np.floor(exact).astype(int)
  order = np.argsort(-(exact - counts), kind="stable")
  counts[order[:size - counts.sum()]] += 1
  return counts


def make_task_pool(key: jax.Array, cfg: TerrainConfig, size: int, difficulty=None,
                   family=None, chunk: Optional[int] = None) -> Task:
  """A pool of ``size`` tasks without the lax.switch waste.

  Each family's share (``pool_family_counts``) is generated by that family's
  function alone (vmapped), so a pool task costs one family, not all of them.
  Task keys are ``split(fold_in(key, family), count)``: every task still
  regenerates from (task.key, task.family). With ``family`` given (the
  sequential schedule), the whole pool is that family. Draw from it with
  ``draw_from_pool``; refresh it between training iterations.
  """
  if family is not None:
    return sample_tasks(key, cfg, size, difficulty, family=family, chunk=chunk)
  parts = []
  for f, n in enumerate(pool_family_counts(cfg, size)):
    if n == 0:
      continue
    keys = jax.random.split(jax.random.fold_in(key, f), int(n))
    diffs = _per_env(difficulty, cfg, int(n))
    fn = functools.partial(lambda f, kd: sample_task_of_family(kd[0], f, cfg, kd[1]), f)
    if chunk is None or chunk >= n:
      parts.append(jax.vmap(fn)((keys, diffs)))
    else:
      parts.append(jax.lax.map(fn, (keys, diffs), batch_size=chunk))
  return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)


def draw_from_pool(key: jax.Array, pool: Task, num: int) -> Task:
  """``num`` tasks drawn uniformly (with replacement) from a pool."""
  size = pool.family.shape[0]
  idx = jax.random.randint(key, (num,), 0, size)
  return jax.tree_util.tree_map(lambda x: x[idx], pool)


# ----------------------------------------------------------------------------
# Host-side helpers: a concrete path (for the preview) and the preview image


def find_path_np(cfg: TerrainConfig, h, start_xy, target_xy) -> Optional[np.ndarray]:
  """A shortest 8-connected path over the walkable coarse nodes, (k, 2) x, y.

  Host-side BFS (numpy) for drawing; the jittable ``path_check`` decides
  feasibility (4-connected, the same walkable nodes). None if unreachable.
  """
  from collections import deque
  walk = np.asarray(walkable_nodes(cfg, jnp.asarray(h)))
  s = tuple(int(v) for v in coarse_node(cfg, jnp.asarray(start_xy)))
  t = tuple(int(v) for v in coarse_node(cfg, jnp.asarray(target_xy)))
  if not (walk[s] and walk[t]):
    return None
  prev = -np.ones(walk.shape + (2,), np.int64)
  prev[s] = s
  q = deque([s])
  nbrs = [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
  while q:
    r, c = q.popleft()
    if (r, c) == t:
      break
    for dr, dc in nbrs:
      rr, cc = r + dr, c + dc
      if 0 <= rr < walk.shape[0] and 0 <= cc < walk.shape[1] and walk[rr, cc] \
          and prev[rr, cc, 0] < 0:
        if dr and dc and not (walk[r + dr, c] and walk[r, c + dc]):
          continue  # no corner cutting
        prev[rr, cc] = (r, c)
        q.append((rr, cc))
  if prev[t][0] < 0:
    return None
  nodes = [t]
  while nodes[-1] != s:
    nodes.append(tuple(prev[nodes[-1]]))
  nodes = np.array(nodes[::-1], np.float64)
  st = cfg.path_stride * cfg.grid.cell
  return np.stack([-cfg.grid.size_x / 2 + nodes[:, 1] * st,
                   -cfg.grid.size_y / 2 + nodes[:, 0] * st], axis=1)


def preview(path: str, cfg: TerrainConfig = TerrainConfig(), seed: int = 0,
            difficulties: Sequence[float] = (0.3, 1.0),
            families: Sequence[str] = FAMILIES) -> list[Task]:
  """One image: every family at each difficulty; heights, start, target, path."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  from matplotlib.patches import Circle, Rectangle

  panels = [(f, d) for f in families for d in difficulties]
  ncols = 2 * len(difficulties) if len(difficulties) <= 3 else len(difficulties)
  nrows = math.ceil(len(panels) / ncols)
  fig, axes = plt.subplots(nrows, ncols, figsize=(3.3 * ncols, 3.3 * nrows), squeeze=False)
  g = cfg.grid
  extent = (-g.size_x / 2, g.size_x / 2, -g.size_y / 2, g.size_y / 2)
  tasks = []
  for ax in axes.ravel()[len(panels):]:
    ax.axis("off")
  for i, ((name, d), ax) in enumerate(zip(panels, axes.ravel())):
    key = jax.random.fold_in(jax.random.PRNGKey(seed), i)
    task = jax.device_get(sample_task_of_family_jit(key, jnp.int32(FAMILY_ID[name]), cfg,
                                                    jnp.float32(d)))
    tasks.append(task)
    h = np.asarray(task.heights)
    im = ax.imshow(h, origin="lower", extent=extent, cmap="terrain",
                   vmin=min(h.min(), -0.05), vmax=max(h.max(), 0.05), interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
    hx, hy = cfg.usable_half_extent
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, ls=":", lw=0.8, ec="k"))
    route = find_path_np(cfg, h, task.start[:2], task.target[:2])
    if route is not None:
      ax.plot(route[:, 0], route[:, 1], "-", color="magenta", lw=1.2)
    sx, sy = task.start[:2]
    ax.plot(sx, sy, "o", ms=5, mfc="white", mec="k")
    ax.arrow(sx, sy, 0.8 * math.cos(task.yaw), 0.8 * math.sin(task.yaw), width=0.05,
             color="k", length_includes_head=True)
    ax.add_patch(Circle(task.target[:2], cfg.success_radius, fill=False, ec="red", lw=1.5))
    ax.plot(*task.target[:2], "x", color="red", ms=6)
    names = PARAM_NAMES[name]
    ptxt = " ".join(f"{n[:5]}={v:.2f}" for n, v in zip(names, np.asarray(task.params)))
    flag = " REPAIRED" if bool(task.repaired) else ""
    flag += "" if bool(task.feasible) else " INFEASIBLE"
    ax.set_title(f"{name} d={d:.1f} d0={float(task.d0):.1f}{flag}\n{ptxt}", fontsize=6.5)
    ax.tick_params(labelsize=6)
  fig.suptitle("mjx_loco terrain families: heights (m); o start + heading, x target "
               f"(r_g={cfg.success_radius} m), magenta: feasible path, dotted: usable area",
               fontsize=9)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)
  return tasks


def main(argv: Optional[Sequence[str]] = None) -> None:
  parser = argparse.ArgumentParser(
      prog="python -m mjx_loco.terrain",
      description="Procedural terrain tasks: write a preview image of every family.")
  parser.add_argument("--preview", metavar="OUT.png", required=True,
                      help="write the preview image here")
  parser.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
  parser.add_argument("--difficulties", type=float, nargs="+", default=[0.3, 1.0],
                      help="difficulties in [0, 1] to show per family (default 0.3 1.0)")
  parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES,
                      metavar="FAMILY", help=f"families to show (default all: {FAMILIES})")
  parser.add_argument("--size", type=float, nargs=2, default=None, metavar=("X", "Y"),
                      help="grid extent in metres (default 12 12)")
  parser.add_argument("--cell", type=float, default=None, help="grid cell in metres (default 0.04)")
  args = parser.parse_args(argv)
  grid_kw = {}
  if args.size:
    grid_kw.update(size_x=args.size[0], size_y=args.size[1])
  if args.cell:
    grid_kw.update(cell=args.cell)
  cfg = TerrainConfig(grid=GridConfig(**grid_kw))
  for d in args.difficulties:
    if not 0.0 <= d <= 1.0:
      parser.error(f"difficulty={d!r} is invalid: accepted range is [0, 1]")
  tasks = preview(args.preview, cfg, args.seed, args.difficulties, args.families)
  repaired = sum(bool(t.repaired) for t in tasks)
  print(f"wrote {args.preview}: {len(tasks)} tasks, {repaired} repaired")


if __name__ == "__main__":
  main()
