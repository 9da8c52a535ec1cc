"""Held-out evaluation scenes: 8 worlds no training family draws (issue 8).

Escontrela et al. 2020 (Table II) test their policies zero-shot in 8 Gibson
scenes. The scans are not available, so this module builds 8 scenes of the
same character on the terrain grid, each by its own generator (none of the
training families of ``mjx_loco.terrain`` is used; only its low-level helpers:
noise smoothing, the start/target layout, the path check and its corridor
repair). Sizes below are the defaults on the default 12 x 12 m grid:

  maze         corridors between 1 m walls (0.16 m thick, 1.2 m pitch: 9 x 9
               cells): a random spanning tree of the cells (Prim on random
               edge weights) plus a few loops.
  mountain     a Gaussian hill, summit up to 1.7 m above the foot (lower for
               short climbs: fall-line grade <= 0.55), irregular flanks with
               0.35 m rocks, climbed by a 0.8-1.1 m zig-zag trail benched
               into it (2 switchbacks, 1.2 m to each side).
  office_1     a 1.6-2.2 m corridor with rooms (2.4-3.6 m wide) on both
               sides, one 0.9-1.1 m door each; 1.2 m walls; desks (0.75 m)
               with chairs (0.45 m), cabinets (1.1-1.8 m) and shelves
               (1.8 m) along the room walls, meeting tables.
  office_2     a suite of 4 x 4 rooms on a jittered grid, connected by doors
               on a random spanning tree (plus 30% extra doors), furnished
               the same way.
  dynamic_env  an office_1 layout, start and target on opposite sides of the
               corridor, with up to 6 people walking at 0.4-1.0 m/s: along
               the corridor, in and out of rooms, in loops inside rooms.
  forest       undulating (0.4 m), rough (0.14 m) ground with ~100 round
               trees (trunk radius 0.08-0.22 m, 1.2-1.9 m tall) placed by
               dart throwing, at least 0.55 m apart.
  cliff        a 0.6-0.9 m path along a random Fourier curve (it may double
               back) with 0.9 m drops on both sides; it rises and falls by
               0.15 m.
  continuous   a random smooth surface: three octaves of smoothed noise,
               1 m of relief, slopes up to ~25-35 deg.

Walls, furniture and trees are heightfield pillars (every flat top spans at
least 3 x 3 vertices); only the people are bodies: the evaluation model's
mocap capsules (``robot.build_spec``, radius 0.25 m, 1.7 m tall), moved by
the environment along ``env.ObstaclePaths`` (closed polylines at constant
speed: a pure function of the episode time, deterministic given the scene
key), seen by the LiDAR, pushing the feet, and ending the episode when they
touch the trunk (``env`` module doc).

API. ``sample_scene(key, name, cfg) -> SceneTask``: a pure, jittable function
of (key, config) with static shapes (``name`` and ``cfg`` static);
``scene_tasks(key, name, cfg, n)`` vmaps it over ``split(key, n)``;
``evaluation_scenes(key, cfg, n)`` gives every scene's tasks with labels for
``rollout.evaluate(env, policy, params, key, tasks=..., labels=...)`` (the
environment needs ``model_variant='eval'``; ``drop_people`` turns tasks into
plain ``terrain.Task`` for a training-model environment). A ``SceneTask``
has every field of ``terrain.Task`` plus ``obstacles`` (all inactive except
in dynamic_env); ``family`` is ``SCENE_FAMILY_OFFSET + SCENE_ID[name]``
(100..107, never a training family index), ``difficulty`` 1, ``params`` the
realised scene parameters (``PARAM_NAMES``).

Start and target. Each generator places them where the scene makes sense
(maze and office: cell and room centres with the start-target distance in
``terrain.d0`` when any pair allows it, else the nearest to it; mountain: the
foot and the summit; the rest: ``terrain.sample_layout``), both on flat
enough patches. Feasibility: the scene, then the scene without its
clutter (furniture, rocks, trees near the straight line), then that with
``terrain.repair_corridor`` carved, are checked with ``terrain.path_check``
(batched over the three, so it compiles once); the first feasible one is
the task (``params[-1]`` = stage 0, 1 or 2; ``repaired`` = stage > 0;
``feasible`` = the check on the final heights). People are not in the check:
they move, and may block the way for a while. Measured on the default grid
(2 x 32 tasks per scene): stage 0 everywhere except office_2 (1 in 32
without furniture); every task feasible. Spawn patches (``terrain.spawn_radius``)
are level.

Cost. ``scene_tasks_jit`` compiles each scene's generator once and the
feasibility stages once for all scenes (a traced scene id). Measured on the
shared 2-core CPU, default grid, batches of 32: the first batch of a scene
7-23 s (compilation), then 1.0-1.9 s per batch (30-60 ms per task; the
three path checks dominate, forest's dart throwing is O(candidates^2)).
Generate evaluation tasks once, not per step.

Time limits. The environment's limit is ``time_limit_factor * d0 /
time_limit_speed``, d0 the straight-line distance. A maze's or an office's
route is longer than d0, so the evaluation scripts pass each task's shortest
walkable route (``route_lengths``, ``terrain.route_length``) to
``rollout.evaluate(route_lengths=)``: the limit then allows for
max(d0, route) at the same speed, twice over, and ``max_episode_steps(
env.config, tasks, routes)`` is the step cap that lets every episode end by
itself. ``python -m mjx_loco.scenes --routes N`` prints route / d0 per scene;
``--routes 32`` on the default grid (seed 0): maze mean 1.83, max 4.20;
office_2 1.49, max 3.32; office_1 1.35, max 2.69; dynamic_env, cliff 1.17;
forest, mountain, continuous 1.06-1.08. With d0 alone, the worst maze task
would have asked for 2.1 m/s along its route.

Preview: ``python -m mjx_loco.scenes --preview OUT_DIR`` writes one PNG per
scene (heights, start and heading, target, a feasible path, the people's
paths); ``--montage FILE`` one image of all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
from typing import Any, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import heightfield, terrain
from mjx_loco.config_numbers import store_python_numbers
from mjx_loco.env import ObstaclePaths, longest_time_limit, obstacle_xy
from mjx_loco.heightfield import GridConfig
from mjx_loco.terrain import Bounds, TerrainConfig

SCENES = ("maze", "mountain", "office_1", "office_2", "dynamic_env", "forest", "cliff",
          "continuous")
SCENE_ID = {name: i for i, name in enumerate(SCENES)}
SCENE_FAMILY_OFFSET = 100   # Task.family of a scene: never a training family index

NUM_PARAMS = terrain.NUM_PARAMS
PARAM_NAMES: dict[str, tuple[str, ...]] = {
    "maze": ("cell", "wall_thickness", "wall_height", "cells_x", "cells_y", "stage"),
    "mountain": ("height", "sigma", "trail_width", "trail_length", "switchbacks", "stage"),
    "office_1": ("rooms", "corridor_width", "door_width", "furniture", "wall_height", "stage"),
    "office_2": ("rooms", "doors", "door_width", "furniture", "wall_height", "stage"),
    "dynamic_env": ("rooms", "corridor_width", "people", "mean_speed", "furniture", "stage"),
    "forest": ("trees", "mean_radius", "passage", "relief", "cleared", "stage"),
    "cliff": ("width", "depth", "path_length", "undulation", "swing", "stage"),
    "continuous": ("amplitude", "sigma", "max_slope_deg", "mean_slope_deg", "relief", "stage"),
}
assert set(PARAM_NAMES) == set(SCENES)
assert all(len(v) == NUM_PARAMS for v in PARAM_NAMES.values())

WAYPOINTS = 4           # points per obstacle path (a closed polyline)
_PATH_SAMPLES = 48      # points of the cliff's centre curve
_DOOR_MARGIN = 0.15     # door jamb to the room's corner (m)
_PEOPLE_KINDS = (0.4, 0.3, 0.3)  # corridor walker, door walker, room loop


# ----------------------------------------------------------------------------
# Configuration


def _err(field: str, value: Any, accepted: str) -> ValueError:
  return ValueError(f"{field}={value!r} is invalid: accepted range is {accepted}")


def _real(x) -> bool:
  return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) \
      and math.isfinite(float(x))


def _check(field, v, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, unit=""):
  ok = _real(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
  if not ok:
    text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    raise _err(field, v, text + (f" {unit}" if unit else ""))


def _check_int(field, v, lo, hi):
  if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and lo <= v <= hi):
    raise _err(field, v, f"integers in [{lo}, {hi}]")


def _check_bounds(field, b, lo=-math.inf, hi=math.inf, lo_open=False, unit="m"):
  if not isinstance(b, Bounds):
    raise _err(field, b, "a terrain.Bounds(lo, hi)")
  _check(f"{field}.lo", b.lo, lo, hi, lo_open=lo_open, unit=unit)
  _check(f"{field}.hi", b.hi, lo, hi, lo_open=lo_open, unit=unit)
  if b.lo > b.hi:
    raise _err(f"{field}.lo", b.lo, f"[{lo:g}, {field}.hi={b.hi!r}] (lo <= hi)")


@dataclasses.dataclass(frozen=True)
class MazeConfig:
  """Maze: square cells of ``cell`` (wall centre to wall centre)."""

  cell: float = 1.2             # corridor pitch (m), snapped to the grid
  wall_thickness: float = 0.16  # (m), >= 2 grid cells
  wall_height: float = 1.0
  loop_fraction: float = 0.08   # share of the tree's closed inner walls knocked out

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class MountainConfig:
  """Mountain: a Gaussian hill (sigma = spread * d0) with a zig-zag trail."""

  height: float = 1.7              # summit above the foot of the hill (m), at most
  spread: float = 0.45             # hill sigma as a fraction of the foot-summit distance
  max_grade: float = 0.55          # steepest fall line (rise / run); caps small hills' summits
  undulation: float = 0.3          # large-scale irregularity of the hill (m, span)
  trail_width: Bounds = Bounds(0.8, 1.1)
  switchbacks: int = 2             # corners of the zig-zag
  trail_swing: float = 1.2         # lateral reach of the corners (m)
  trail_relief: float = 0.06       # texture on the trail (m, span)
  rock_relief: float = 0.35        # rocks off the trail (m, span)

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class OfficeConfig:
  """Offices (office_1, office_2, dynamic_env): walls, doors, furniture."""

  wall_height: float = 1.2
  wall_thickness: float = 0.16
  door_width: Bounds = Bounds(0.9, 1.1)
  corridor_width: Bounds = Bounds(1.6, 2.2)   # office_1 / dynamic_env
  room_width: Bounds = Bounds(2.4, 3.6)       # along the corridor; office_2: its mean is the pitch
  desk_height: float = 0.75
  chair_height: float = 0.45
  cabinet_height: Bounds = Bounds(1.1, 1.8)
  furniture_clearance: float = 0.7  # furniture keeps this far from start, target and doors (m)
  extra_doors: float = 0.3          # office_2: chance of a door on a wall off the spanning tree

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class PeopleConfig:
  """People of dynamic_env: the evaluation model's mocap capsules."""

  slots: int = 8                 # rows of ObstaclePaths: the model's obstacle bodies
  count: int = 6                 # people (<= slots) before the clearance rule
  speed: Bounds = Bounds(0.4, 1.0)   # m/s
  clearance: float = 1.0         # a path coming closer to start or target is dropped (m)

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class ForestConfig:
  """Forest: round trunks by dart throwing on rugged ground."""

  trunk_radius: Bounds = Bounds(0.08, 0.22)  # lo >= 1.5 grid cells (a 3 x 3 flat top)
  tree_height: Bounds = Bounds(1.2, 1.9)     # trunk top above the ground under it
  passage: float = 0.55          # least free way between two trunk surfaces (m)
  candidates: int = 1000         # dart throws (static; cost ~ candidates^2)
  relief: float = 0.14           # small-scale roughness (m, span)
  undulation: float = 0.4        # large-scale ground relief (m, span)

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class CliffConfig:
  """Cliff: a winding path with drops on both sides."""

  width: Bounds = Bounds(0.6, 0.9)
  depth: float = 0.9             # drop below the path's start level (m)
  swing: float = 1.5             # lateral reach of the bends (m)
  bends: int = 4                 # Fourier modes of the centre curve
  undulation: float = 0.15       # the path rises and falls by this much (m)

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class ContinuousConfig:
  """Continuous: a smooth random surface, three octaves of smoothed noise."""

  amplitude: float = 1.0         # total relief (m)
  sigma: float = 1.2             # smoothing length of the largest octave (m)

  def __post_init__(self):
    store_python_numbers(self)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
  """Everything that decides the scenes. Hashable: a static jit argument.

  ``terrain`` gives the grid (it must be the environment's), the start and
  target rules (d0, spawn patch, target height, success radius) and the
  feasibility limits of the path check.
  """

  terrain: TerrainConfig = TerrainConfig()
  maze: MazeConfig = MazeConfig()
  mountain: MountainConfig = MountainConfig()
  office: OfficeConfig = OfficeConfig()
  people: PeopleConfig = PeopleConfig()
  forest: ForestConfig = ForestConfig()
  cliff: CliffConfig = CliffConfig()
  continuous: ContinuousConfig = ContinuousConfig()

  def __post_init__(self):
    store_python_numbers(self)
    parts = (("terrain", TerrainConfig), ("maze", MazeConfig), ("mountain", MountainConfig),
             ("office", OfficeConfig), ("people", PeopleConfig), ("forest", ForestConfig),
             ("cliff", CliffConfig), ("continuous", ContinuousConfig))
    for name, cls in parts:
      if not isinstance(getattr(self, name), cls):
        raise _err(name, getattr(self, name), f"a scenes.{cls.__name__}")
    tc = self.terrain
    g = tc.grid
    hx, hy = tc.usable_half_extent
    short = 2 * min(hx, hy)
    step = tc.max_step_height
    walk = round(2 * (tc.robot_clearance + 2 * g.cell) + 0.1, 6)  # narrowest way to plan for

    m = self.maze
    _check("maze.wall_thickness", m.wall_thickness, 2 * g.cell, 1.0, unit="m (>= 2 grid cells)")
    _check("maze.wall_height", m.wall_height, step, g.z_max, lo_open=True,
           unit="m (above max_step_height, at most z_max)")
    lo = m.wall_thickness + max(walk, 2 * tc.spawn_radius)
    _check("maze.cell", m.cell, lo, (short - m.wall_thickness) / 2,
           unit="m (a corridor the robot fits in; at least 2 x 2 cells in the usable area)")
    _check("maze.loop_fraction", m.loop_fraction, 0.0, 1.0)

    mt = self.mountain
    _check("mountain.height", mt.height, 0.0, g.z_max - 0.1, lo_open=True,
           unit="m (the summit below z_max; rocks above it are clipped)")
    _check("mountain.spread", mt.spread, 0.1, 2.0)
    _check("mountain.max_grade", mt.max_grade, 0.0, 2.0, lo_open=True)
    _check("mountain.undulation", mt.undulation, 0.0, g.z_max)
    _check_bounds("mountain.trail_width", mt.trail_width, walk, short / 2)
    _check_int("mountain.switchbacks", mt.switchbacks, 0, 8)
    _check("mountain.trail_swing", mt.trail_swing, 0.0, min(hx, hy) / 2)
    _check("mountain.trail_relief", mt.trail_relief, 0.0, step)
    _check("mountain.rock_relief", mt.rock_relief, 0.0, g.z_max)

    o = self.office
    _check("office.wall_height", o.wall_height, step, g.z_max, lo_open=True,
           unit="m (above max_step_height, at most z_max)")
    _check("office.wall_thickness", o.wall_thickness, 2 * g.cell, 1.0,
           unit="m (>= 2 grid cells)")
    _check_bounds("office.door_width", o.door_width, walk, 3.0)
    _check_bounds("office.corridor_width", o.corridor_width, max(walk, 1.0), short / 3)
    room_lo = o.door_width.hi + 2 * (o.wall_thickness + _DOOR_MARGIN)
    _check_bounds("office.room_width", o.room_width, room_lo, short / 2)
    for name in ("desk_height", "chair_height"):
      _check(f"office.{name}", getattr(o, name), 0.0, g.z_max, lo_open=True)
    _check_bounds("office.cabinet_height", o.cabinet_height, 0.0, g.z_max, lo_open=True)
    _check("office.furniture_clearance", o.furniture_clearance, tc.spawn_radius, 3.0,
           unit="m (at least terrain.spawn_radius)")
    _check("office.extra_doors", o.extra_doors, 0.0, 1.0)
    depth = (short - o.corridor_width.hi) / 2 - 2 * o.wall_thickness
    if depth < 2 * tc.spawn_radius + 0.5:
      raise _err("office.corridor_width.hi", o.corridor_width.hi,
                 f"at most {short - 2 * (2 * tc.spawn_radius + 0.5 + 2 * o.wall_thickness):.3f} m "
                 "on this grid (rooms on both sides need depth for the robot)")

    p = self.people
    _check_int("people.slots", p.slots, 1, 64)
    _check_int("people.count", p.count, 0, p.slots)
    _check_bounds("people.speed", p.speed, 0.0, 3.0, unit="m/s")
    _check("people.clearance", p.clearance, 0.5, 5.0, unit="m (a capsule of 0.25 m beside "
           "the robot)")

    f = self.forest
    _check_bounds("forest.trunk_radius", f.trunk_radius, 1.5 * g.cell, 1.0,
                  unit="m (>= 1.5 grid cells: a 3 x 3 flat top)")
    _check_bounds("forest.tree_height", f.tree_height, step, g.z_max, lo_open=True,
                  unit="m (above max_step_height, at most z_max)")
    _check("forest.passage", f.passage, walk, 5.0, unit="m (the robot fits between trees)")
    _check_int("forest.candidates", f.candidates, 0, 5000)
    _check("forest.relief", f.relief, 0.0, step)
    _check("forest.undulation", f.undulation, 0.0, 1.0)

    c = self.cliff
    _check_bounds("cliff.width", c.width, walk, short / 2)
    _check("cliff.depth", c.depth, step, -g.z_min, lo_open=True,
           unit="m (above max_step_height, at most -z_min)")
    _check("cliff.swing", c.swing, 0.0, min(hx, hy))
    _check_int("cliff.bends", c.bends, 1, 16)
    _check("cliff.undulation", c.undulation, 0.0, 1.0)

    co = self.continuous
    _check("continuous.amplitude", co.amplitude, 0.0, min(g.z_max, -g.z_min) * 1.6,
           lo_open=True)
    _check("continuous.sigma", co.sigma, 4 * g.cell, short, unit="m (>= 4 grid cells)")

  @property
  def grid(self) -> GridConfig:
    return self.terrain.grid


def scene_id(name: str) -> int:
  if name not in SCENE_ID:
    raise ValueError(f"name={name!r} is invalid: accepted values are {SCENES}")
  return SCENE_ID[name]


# ----------------------------------------------------------------------------
# The task


class SceneTask(NamedTuple):
  """A scene: every field of ``terrain.Task`` (same meaning) plus the people.

  ``obstacles`` has ``people.slots`` rows; all inactive except in dynamic_env.
  The environment moves them (model_variant='eval').
  """

  family: jax.Array
  difficulty: jax.Array
  params: jax.Array
  heights: jax.Array
  start: jax.Array
  yaw: jax.Array
  target: jax.Array
  d0: jax.Array
  bearing: jax.Array
  key: jax.Array
  feasible: jax.Array
  repaired: jax.Array
  obstacles: ObstaclePaths


def drop_people(tasks: SceneTask) -> terrain.Task:
  """The plain ``terrain.Task`` of scene tasks (for a training-model env: no people)."""
  return terrain.Task(*tasks[:len(terrain.Task._fields)])


def param(task: SceneTask, name: str) -> jax.Array:
  """A named realised parameter of a single scene task."""
  scene = SCENES[int(task.family) - SCENE_FAMILY_OFFSET]
  return task.params[PARAM_NAMES[scene].index(name)]


def max_episode_steps(env_config, tasks, route_lengths=None) -> int:
  """The longest time limit of these tasks under an env config, with optional
  route lengths (``evaluate``'s max_steps)."""
  return longest_time_limit(env_config, tasks, route_lengths)


@functools.partial(jax.jit, static_argnums=0)
def _route_lengths(cfg: TerrainConfig, heights, starts, targets):
  return jax.vmap(lambda h, s, t: terrain.route_length(cfg, h, s, t))(heights, starts, targets)


def route_lengths(cfg: SceneConfig, tasks, batch: int = 64) -> np.ndarray:
  """(num_tasks,) metres: each task's shortest walkable route from start to
  target (``terrain.route_length``), for time limits that allow for the
  route (``rollout.evaluate(route_lengths=)``). Batches of ``batch`` tasks
  (one compilation per batch size)."""
  if not (isinstance(batch, int) and batch >= 1):
    raise ValueError(f"batch={batch!r} is invalid: accepted range is integers in [1, inf)")
  n = int(np.asarray(tasks.d0).shape[0])
  size = min(batch, n)
  # Once, not per batch: host tasks would otherwise be copied whole each time.
  heights = jnp.asarray(tasks.heights)
  starts, targets = jnp.asarray(tasks.start)[:, :2], jnp.asarray(tasks.target)[:, :2]
  out = []
  for i in range(0, n, size):
    idx = np.minimum(np.arange(i, i + size), n - 1)  # the last batch padded: one shape
    got = _route_lengths(cfg.terrain, heights[idx], starts[idx], targets[idx])
    out.append(np.asarray(got)[:min(n, i + size) - i])
  return np.concatenate(out)


class _Scene(NamedTuple):
  """What a generator returns (before the feasibility stages)."""

  heights: jax.Array     # the scene
  clear: jax.Array       # the scene without its clutter (stage 1)
  start: jax.Array       # (2,)
  target: jax.Array      # (2,)
  yaw: jax.Array
  params: jax.Array      # (NUM_PARAMS,), the last (stage) filled in later
  obstacles: ObstaclePaths


# ----------------------------------------------------------------------------
# Geometry helpers (jittable, static shapes)


def _pad(values) -> jax.Array:
  v = [jnp.asarray(x, jnp.float32) for x in values]
  v += [jnp.zeros((), jnp.float32)] * (NUM_PARAMS - len(v))
  return jnp.stack(v)


def _uniform(key, b: Bounds, shape=()) -> jax.Array:
  return jax.random.uniform(key, shape, minval=b.lo, maxval=b.hi)


def _grid_xy(g: GridConfig):
  x = jnp.asarray(g.x_coords(), jnp.float32)[None, :]
  y = jnp.asarray(g.y_coords(), jnp.float32)[:, None]
  return x, y


def _layout(start, target, yaw) -> terrain.Layout:
  delta = target - start
  d0 = jnp.linalg.norm(delta)
  u = delta / jnp.maximum(d0, 1e-6)
  bearing = jnp.mod(jnp.arctan2(u[1], u[0]) - yaw + jnp.pi, 2 * jnp.pi) - jnp.pi
  return terrain.Layout(start, target, yaw, bearing, d0, u, jnp.stack([-u[1], u[0]]))


def _level(cfg: SceneConfig, h, start, target, blend: float = 1.0):
  """Level spawn patches on continuous ground: H is pulled to the height at
  the start (then the target) by a weight that is 0 within spawn_radius and
  rises smoothly (smoothstep) to 1 over ``blend`` metres, so the patch is
  flat and merges without creases (terrain's levelling clips at 45 deg,
  which would put steep cones around the spawns of smooth scenes)."""
  g = cfg.grid
  x, y = _grid_xy(g)
  for p in (start, target):
    level = heightfield.height_at(g, h, p[0], p[1])
    d = jnp.hypot(x - p[0], y - p[1])
    w = jnp.clip((d - cfg.terrain.spawn_radius) / blend, 0.0, 1.0)
    h = level + (h - level) * w * w * (3 - 2 * w)
  return h


def _box_masks(boxes: jax.Array, g: GridConfig):
  """Rows (K, nrow) and columns (K, ncol) inside boxes (K, 4) = x0, y0, x1, y1.

  Edges snap outwards to vertices, so a box at least 2 cells wide has a flat
  top of at least 3 x 3 vertices; a box with x0 > x1 (or y0 > y1) is empty.
  """
  c0 = jnp.floor((boxes[:, 0] + g.size_x / 2) / g.cell + 1e-4)
  c1 = jnp.ceil((boxes[:, 2] + g.size_x / 2) / g.cell - 1e-4)
  r0 = jnp.floor((boxes[:, 1] + g.size_y / 2) / g.cell + 1e-4)
  r1 = jnp.ceil((boxes[:, 3] + g.size_y / 2) / g.cell - 1e-4)
  c = jnp.arange(g.ncol, dtype=jnp.float32)[None, :]
  r = jnp.arange(g.nrow, dtype=jnp.float32)[None, :]
  cols = (c >= c0[:, None]) & (c <= c1[:, None]) & (boxes[:, 2:3] >= boxes[:, 0:1])
  rows = (r >= r0[:, None]) & (r <= r1[:, None]) & (boxes[:, 3:4] >= boxes[:, 1:2])
  return rows, cols


def _paint_boxes(h, boxes, tops, active, g: GridConfig):
  """H raised to ``tops`` (K,) inside the active boxes (max over overlaps).

  A loop over boxes keeps the memory at one grid (a batch of scenes under
  vmap would otherwise hold K grids each).
  """
  rows, cols = _box_masks(boxes, g)
  rows = rows & active[:, None]

  def body(k, h):
    inside = rows[k][:, None] & cols[k][None, :]
    return jnp.where(inside, jnp.maximum(h, tops[k]), h)

  return jax.lax.fori_loop(0, boxes.shape[0], body, h)


def _box_distance(p, boxes):
  """Distance (K,) from a point (2,) to boxes (K, 4) (0 inside)."""
  dx = jnp.maximum(jnp.maximum(boxes[:, 0] - p[0], p[0] - boxes[:, 2]), 0.0)
  dy = jnp.maximum(jnp.maximum(boxes[:, 1] - p[1], p[1] - boxes[:, 3]), 0.0)
  return jnp.hypot(dx, dy)


def _segment_distance(p, a, b):
  """Distance from points p (..., 2) to segments a -> b (broadcast)."""
  ab = b - a
  t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
  return jnp.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _closed_path_distance(p, waypoints):
  """Distance from a point (2,) to each closed polyline (N, K, 2): (N,)."""
  nxt = jnp.roll(waypoints, -1, axis=-2)
  return jnp.min(_segment_distance(p, waypoints, nxt), axis=-1)


def _polyline_nearest(points, g: GridConfig):
  """For every vertex: distance to an open polyline (P, 2), the nearest point
  on it (x, y) and its arc length. A loop over segments (memory: a few grids)."""
  x, y = _grid_xy(g)
  x = jnp.broadcast_to(x, g.shape)
  y = jnp.broadcast_to(y, g.shape)
  seg = jnp.linalg.norm(points[1:] - points[:-1], axis=-1)
  begin = jnp.concatenate([jnp.zeros((1,)), jnp.cumsum(seg)[:-1]])

  def body(i, carry):
    best, px, py, s = carry
    a, b = points[i], points[i + 1]
    ab = b - a
    t = jnp.clip(((x - a[0]) * ab[0] + (y - a[1]) * ab[1]) / jnp.maximum(ab @ ab, 1e-12),
                 0.0, 1.0)
    qx, qy = a[0] + t * ab[0], a[1] + t * ab[1]
    d = jnp.hypot(x - qx, y - qy)
    closer = d < best
    return (jnp.where(closer, d, best), jnp.where(closer, qx, px), jnp.where(closer, qy, py),
            jnp.where(closer, begin[i] + t * seg[i], s))

  inf = jnp.full(g.shape, jnp.inf, jnp.float32)
  zeros = jnp.zeros(g.shape, jnp.float32)
  return jax.lax.fori_loop(0, points.shape[0] - 1, body, (inf, zeros, zeros, zeros))


def _noise(key, sigma, g: GridConfig):
  """Smoothed noise centred on 0, span 1 (terrain's FFT smoothing)."""
  return terrain._smooth_noise01(key, jnp.float32(sigma), g) - 0.5


def _grid_edges(ny: int, nx: int) -> np.ndarray:
  """Edges (E, 2) of an ny x nx cell grid (row-major ids): along x, then along y."""
  ids = np.arange(ny * nx).reshape(ny, nx)
  along_x = np.stack([ids[:, :-1].ravel(), ids[:, 1:].ravel()], axis=1)
  along_y = np.stack([ids[:-1, :].ravel(), ids[1:, :].ravel()], axis=1)
  return np.concatenate([along_x, along_y]).reshape(-1, 2)


def _spanning_tree(key, ny: int, nx: int, extra: float) -> jax.Array:
  """Open edges (E,) bool: a random spanning tree of the cell grid (Prim on
  random edge weights: every cell reachable, one way between any two) plus
  each other edge with probability ``extra`` (loops)."""
  edges = _grid_edges(ny, nx)
  n = ny * nx
  k_w, k_root, k_extra = jax.random.split(key, 3)
  if len(edges) == 0:
    return jnp.zeros((0,), bool)
  a, b = jnp.asarray(edges[:, 0]), jnp.asarray(edges[:, 1])
  w = jax.random.uniform(k_w, (len(edges),))
  in_tree = jnp.zeros((n,), bool).at[jax.random.randint(k_root, (), 0, n)].set(True)

  def grow(_, carry):
    in_tree, open_ = carry
    frontier = in_tree[a] != in_tree[b]
    e = jnp.argmin(jnp.where(frontier, w, jnp.inf))
    return in_tree.at[a[e]].set(True).at[b[e]].set(True), open_.at[e].set(True)

  _, open_ = jax.lax.fori_loop(0, n - 1, grow, (in_tree, jnp.zeros((len(edges),), bool)))
  return open_ | jax.random.bernoulli(k_extra, extra, (len(edges),))


def _pick_pair(key, points, first, second, d0: Bounds):
  """Indices (i, j), i != j, of a ``first`` and a ``second`` point (masks):
  their distance in d0 if any pair allows it (uniformly among those), else
  the pair nearest to it."""
  n = points.shape[0]
  d = jnp.linalg.norm(points[:, None] - points[None, :], axis=-1)
  miss = jnp.maximum(d0.lo - d, 0.0) + jnp.maximum(d - d0.hi, 0.0)
  ok = first[:, None] & second[None, :] & ~jnp.eye(n, dtype=bool)
  score = jnp.where(ok, -miss + 1e-3 * jax.random.uniform(key, (n, n)), -jnp.inf)
  flat = jnp.argmax(score.reshape(-1))
  return flat // n, flat % n


def _inactive_people(cfg: SceneConfig) -> ObstaclePaths:
  n = cfg.people.slots
  return ObstaclePaths(waypoints=jnp.zeros((n, WAYPOINTS, 2), jnp.float32),
                       speed=jnp.zeros((n,), jnp.float32), offset=jnp.zeros((n,), jnp.float32),
                       active=jnp.zeros((n,), bool))


def _random_yaw(key):
  return jax.random.uniform(key, (), minval=-jnp.pi, maxval=jnp.pi)


# ----------------------------------------------------------------------------
# Maze


def _maze_shape(cfg: SceneConfig):
  """(pitch snapped to the grid, cells along x, cells along y): static."""
  g = cfg.grid
  m = cfg.maze
  pitch = max(2, round(m.cell / g.cell)) * g.cell
  hx, hy = cfg.terrain.usable_half_extent
  nx = int((2 * hx - m.wall_thickness) // pitch)
  ny = int((2 * hy - m.wall_thickness) // pitch)
  return pitch, max(nx, 2), max(ny, 2)


def maze(key, cfg: SceneConfig) -> _Scene:
  g = cfg.grid
  m = cfg.maze
  pitch, nx, ny = _maze_shape(cfg)
  k_tree, k_pick, k_yaw = jax.random.split(key, 3)
  open_ = _spanning_tree(k_tree, ny, nx, m.loop_fraction)
  n_along_x = ny * (nx - 1)
  # The maze's lower-left wall line on a vertex, so walls rasterise evenly.
  x0 = math.floor((-nx * pitch / 2 + g.size_x / 2) / g.cell) * g.cell - g.size_x / 2
  y0 = math.floor((-ny * pitch / 2 + g.size_y / 2) / g.cell) * g.cell - g.size_y / 2
  x, y = _grid_xy(g)
  u = (x - x0) / pitch
  v = (y - y0) / pitch
  half = m.wall_thickness / 2 / pitch + 1e-4
  col = jnp.clip(jnp.floor(u), 0, nx - 1).astype(jnp.int32)   # cell column of a vertex
  row = jnp.clip(jnp.floor(v), 0, ny - 1).astype(jnp.int32)
  in_x = (u >= -half) & (u <= nx + half)
  in_y = (v >= -half) & (v <= ny + half)
  # Wall lines x = x0 + j * pitch: closed at the border or where the tree
  # left the edge between cells (row, j - 1) and (row, j) shut.
  j = jnp.round(u).astype(jnp.int32)
  near_x = jnp.abs(u - j) <= half
  edge_x = jnp.clip(row * (nx - 1) + j - 1, 0, max(n_along_x - 1, 0))
  shut_x = (j <= 0) | (j >= nx) | ~open_[edge_x]
  i = jnp.round(v).astype(jnp.int32)
  near_y = jnp.abs(v - i) <= half
  edge_y = n_along_x + jnp.clip((i - 1) * nx + col, 0, max(len(open_) - n_along_x - 1, 0))
  shut_y = (i <= 0) | (i >= ny) | ~open_[edge_y]
  posts = near_x & near_y
  wall = ((near_x & shut_x) | (near_y & shut_y) | posts) & in_x & in_y
  h = jnp.where(wall, m.wall_height, 0.0).astype(jnp.float32)
  centres = jnp.stack(jnp.meshgrid(x0 + (jnp.arange(nx) + 0.5) * pitch,
                                   y0 + (jnp.arange(ny) + 0.5) * pitch), -1).reshape(-1, 2)
  every = jnp.ones((nx * ny,), bool)
  a, b = _pick_pair(k_pick, centres, every, every, cfg.terrain.d0)
  params = _pad([pitch, m.wall_thickness, m.wall_height, nx, ny])
  return _Scene(h, h, centres[a], centres[b], _random_yaw(k_yaw), params, _inactive_people(cfg))


# ----------------------------------------------------------------------------
# Mountain


def mountain(key, cfg: SceneConfig) -> _Scene:
  g = cfg.grid
  mt = cfg.mountain
  k_lay, k_und, k_rock, k_tex, k_w, k_side, k_yaw = jax.random.split(key, 7)
  lay = terrain.sample_layout(k_lay, cfg.terrain)       # start: the foot; target: the summit
  summit = lay.target
  sigma = mt.spread * lay.d0
  # A Gaussian's steepest grade is height / sigma * exp(-1/2): a short climb
  # gets a lower summit rather than an unwalkable slope.
  height = jnp.minimum(mt.height, mt.max_grade * sigma * math.exp(0.5))
  x, y = _grid_xy(g)
  r2 = (x - summit[0]) ** 2 + (y - summit[1]) ** 2
  hill = height * jnp.exp(-r2 / (2 * sigma ** 2))
  # Irregular flanks: large-scale relief, faded towards the summit so the
  # summit stays the top.
  fade = 1.0 - jnp.exp(-r2 / (2 * (0.5 * sigma) ** 2))
  base = hill + mt.undulation * _noise(k_und, 0.8, g) * fade
  # The zig-zag trail: corners alternately left and right of the fall line.
  n_corners = mt.switchbacks
  side = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
  a_corner = lay.d0 * jnp.arange(1, n_corners + 1) / (n_corners + 1)
  b_corner = side * mt.trail_swing * (-1.0) ** jnp.arange(n_corners)
  corners = lay.start + a_corner[:, None] * lay.u + b_corner[:, None] * lay.n
  points = jnp.concatenate([lay.start[None], corners, summit[None]])
  dist, px, py, s = _polyline_nearest(points, g)
  width = _uniform(k_w, mt.trail_width)
  on_trail = dist <= width / 2
  # The trail is benched: level across, at the hill's height on its centre line.
  trail = heightfield.height_at(g, base, px, py)
  rocks = mt.rock_relief * _noise(k_rock, 0.12, g)
  texture = mt.trail_relief * _noise(k_tex, 0.1, g)
  h = jnp.where(on_trail, trail + texture, base + rocks)
  clear = jnp.where(on_trail, trail, base)
  h = _level(cfg, h, lay.start, summit)
  clear = _level(cfg, clear, lay.start, summit)
  length = jnp.sum(jnp.linalg.norm(points[1:] - points[:-1], axis=-1))
  params = _pad([height, sigma, width, length, n_corners])
  return _Scene(h, clear, lay.start, summit, _random_yaw(k_yaw), params, _inactive_people(cfg))


# ----------------------------------------------------------------------------
# Offices
#
# A layout is built in a canonical frame (office_1: the corridor along x),
# then mirrored and, on a square usable area, transposed at random, so every
# orientation occurs. Boxes are (x0, y0, x1, y1).


class _Plan(NamedTuple):
  """An office layout in its canonical frame."""

  walls: jax.Array          # (W, 4)
  furniture: jax.Array      # (F, 4)
  tops: jax.Array           # (F,)
  furniture_active: jax.Array
  rooms: jax.Array          # (R, 4) room interiors
  room_active: jax.Array    # (R,)
  room_side: jax.Array      # (R,) office_1: +1 above the corridor, -1 below; office_2: 0
  doors: jax.Array          # (D, 2) door centres
  door_active: jax.Array    # (D,)
  door_width: jax.Array
  corridor: jax.Array       # (4,) office_1's corridor (office_2: zeros)


def _transform_points(p, flip, swap):
  p = p * flip
  return jnp.where(swap, p[..., ::-1], p)


def _transform_boxes(b, flip, swap):
  xs = jnp.where(flip[0] > 0, b[..., 0::2], -b[..., 2::-2])   # (x0, x1) -> (-x1, -x0)
  ys = jnp.where(flip[1] > 0, b[..., 1::2], -b[..., 3:0:-2])
  out = jnp.stack([xs[..., 0], ys[..., 0], xs[..., 1], ys[..., 1]], -1)
  return jnp.where(swap, out[..., jnp.array([1, 0, 3, 2])], out)


def _random_orientation(key, cfg: SceneConfig):
  hx, hy = cfg.terrain.usable_half_extent
  k_flip, k_swap = jax.random.split(key)
  flip = jnp.where(jax.random.bernoulli(k_flip, 0.5, (2,)), -1.0, 1.0)
  swap = jax.random.bernoulli(k_swap) if abs(hx - hy) < 1e-9 else jnp.bool_(False)
  return flip, swap


def _outer_walls(hx, hy, t):
  return jnp.array([[-hx, -hy, -hx + t, hy], [hx - t, -hy, hx, hy],
                    [-hx, -hy, hx, -hy + t], [-hx, hy - t, hx, hy]], jnp.float32)


def _room_furniture(key, room, cfg: SceneConfig, back):
  """Furniture boxes (5, 4) and tops (5,) of one room interior (x0, y0, x1, y1).

  ``back`` (traced) is the wall the desk stands against (0: -x, 1: +x,
  2: -y, 3: +y): a desk with a chair in front of it, a cabinet and a shelf
  against the walls beside it, and (half of the time) a meeting table off
  the room's middle. Boxes are clipped to the room.
  """
  o = cfg.office
  k_u, k_cab, k_table = jax.random.split(key, 3)
  x0, y0, x1, y1 = room[0], room[1], room[2], room[3]
  # The room's own frame: 'a' along the back wall, 'd' away from it.
  along_x = back >= 2
  a_lo, a_hi = jnp.where(along_x, x0, y0), jnp.where(along_x, x1, y1)
  d_lo, d_hi = jnp.where(along_x, y0, x0), jnp.where(along_x, y1, x1)
  toward = jnp.where((back == 1) | (back == 3), -1.0, 1.0)   # from the back wall inwards
  wall = jnp.where(toward > 0, d_lo, d_hi)
  length, depth = a_hi - a_lo, d_hi - d_lo

  def box(a0, a1, d0, d1):
    p, q = wall + toward * d0, wall + toward * d1
    lo_a, hi_a = jnp.minimum(a0, a1), jnp.maximum(a0, a1)
    lo_d, hi_d = jnp.minimum(p, q), jnp.maximum(p, q)
    return jnp.where(along_x, jnp.stack([lo_a, lo_d, hi_a, hi_d]),
                     jnp.stack([lo_d, lo_a, hi_d, hi_a]))

  u = jax.random.uniform(k_u, (8,))
  desk_half = jnp.minimum(0.5 + 0.3 * u[0], length / 2 - 0.2)
  desk_c = a_lo + desk_half + 0.1 + u[1] * jnp.maximum(length - 2 * desk_half - 0.2, 0.0)
  desk_depth = 0.6 + 0.2 * u[2]
  chair_c = desk_c + (u[3] - 0.5) * jnp.maximum(2 * desk_half - 0.5, 0.0)
  # Cabinet and shelf stand against the two side walls, beyond the desk.
  cab_half = 0.4 + 0.2 * u[4]
  cab_c = desk_depth + 0.2 + cab_half + u[5] * jnp.maximum(depth - 2.6 - 2 * cab_half, 0.0)
  cab_at_lo = u[6] < 0.5
  cab_a = jnp.where(cab_at_lo, a_lo, a_hi - 0.44)
  shelf_a = jnp.where(cab_at_lo, a_hi - 0.34, a_lo)
  table_a = (a_lo + a_hi) / 2 + (u[7] - 0.5) * 0.3 * length
  table_d = 0.55 * depth
  boxes = jnp.stack([
      box(desk_c - desk_half, desk_c + desk_half, 0.0, desk_depth),
      box(chair_c - 0.25, chair_c + 0.25, desk_depth + 0.15, desk_depth + 0.65),
      box(cab_a, cab_a + 0.44, cab_c - cab_half, cab_c + cab_half),
      box(shelf_a, shelf_a + 0.34, desk_depth + 0.3, desk_depth + 1.5),
      box(table_a - 0.6, table_a + 0.6, table_d - 0.4, table_d + 0.4)])
  inside = jnp.stack([jnp.maximum(boxes[:, 0], x0), jnp.maximum(boxes[:, 1], y0),
                      jnp.minimum(boxes[:, 2], x1), jnp.minimum(boxes[:, 3], y1)], -1)
  tops = jnp.stack([jnp.float32(o.desk_height), jnp.float32(o.chair_height),
                    _uniform(k_cab, o.cabinet_height), jnp.float32(o.cabinet_height.hi),
                    jnp.float32(o.desk_height)])
  present = jnp.array([True, True, True, True, False]) | (
      (jnp.arange(5) == 4) & jax.random.bernoulli(k_table))
  return inside, tops, present


def _furnish(key, cfg: SceneConfig, rooms, backs, room_active):
  keys = jax.random.split(key, rooms.shape[0])
  boxes, tops, present = jax.vmap(lambda k, r, b: _room_furniture(k, r, cfg, b))(
      keys, rooms, backs)
  active = present & room_active[:, None]
  return boxes.reshape(-1, 4), tops.reshape(-1), active.reshape(-1)


def _office_1_count(cfg: SceneConfig) -> int:
  """Room slots per side of the corridor (static)."""
  hx, _ = cfg.terrain.usable_half_extent
  return int(math.ceil(2 * hx / cfg.office.room_width.lo)) + 1


def _office_1_plan(key, cfg: SceneConfig) -> _Plan:
  """A corridor along x with rooms above and below, one door each."""
  o = cfg.office
  t = o.wall_thickness
  hx, hy = cfg.terrain.usable_half_extent
  m = _office_1_count(cfg)
  k_cw, k_yc, k_w, k_dw, k_door, k_furn = jax.random.split(key, 6)
  cw = _uniform(k_cw, o.corridor_width)
  min_depth = 2 * cfg.terrain.spawn_radius + 0.5 + 2 * t
  yc = jax.random.uniform(k_yc, (), minval=-1.0, maxval=1.0) * jnp.maximum(
      hy - cw / 2 - min_depth - 1.0, 0.0)
  c_lo, c_hi = yc - cw / 2, yc + cw / 2
  half_door = _uniform(k_dw, o.door_width) / 2
  walls, rooms, room_active, sides, doors = [_outer_walls(hx, hy, t)], [], [], [], []
  for side, k_side_w, k_side_door in zip((1.0, -1.0), jax.random.split(k_w),
                                         jax.random.split(k_door)):
    widths = _uniform(k_side_w, o.room_width, (m,))
    # Partition k at bounds[k]; it exists while the room after it is wide enough.
    bounds = -hx + jnp.concatenate([jnp.zeros((1,)), jnp.cumsum(widths)[:-1]])
    present = (bounds <= hx - o.room_width.lo).at[0].set(True)
    next_present = jnp.concatenate([present[1:], jnp.zeros((1,), bool)])
    next_bound = jnp.concatenate([bounds[1:], jnp.full((1,), hx)])
    x_lo = jnp.where(jnp.arange(m) == 0, -hx + t, bounds + t / 2)
    x_hi = jnp.where(next_present, next_bound - t / 2, hx - t)
    y_lo = c_hi + t if side > 0 else -hy + t
    y_hi = hy - t if side > 0 else c_lo - t
    rooms.append(jnp.stack([x_lo, jnp.full((m,), y_lo), x_hi, jnp.full((m,), y_hi)], -1))
    room_active.append(present)
    sides.append(jnp.full((m,), side))
    part_y0, part_y1 = (c_hi, hy) if side > 0 else (-hy, c_lo)
    part = jnp.stack([bounds - t / 2, jnp.full((m,), part_y0), bounds + t / 2,
                      jnp.full((m,), part_y1)], -1)
    # A missing partition becomes an empty box (x0 > x1).
    walls.append(jnp.where((present & (jnp.arange(m) > 0))[:, None], part,
                           jnp.array([1.0, 0.0, 0.0, 0.0])))
    # The corridor wall, opened at each room's door (rooms beyond the last
    # have their door past the end: empty boxes).
    u = jax.random.uniform(k_side_door, (m,))
    lo = x_lo + half_door + _DOOR_MARGIN
    hi = x_hi - half_door - _DOOR_MARGIN
    door_x = jnp.where(present, lo + u * jnp.maximum(hi - lo, 0.0), hx + 2 * half_door)
    wy0 = c_hi if side > 0 else c_lo - t
    starts = jnp.concatenate([jnp.full((1,), -hx), door_x + half_door])
    ends = jnp.minimum(jnp.concatenate([door_x - half_door, jnp.full((1,), hx)]), hx)
    walls.append(jnp.stack([starts, jnp.full((m + 1,), wy0), ends,
                            jnp.full((m + 1,), wy0 + t)], -1))
    doors.append(jnp.stack([door_x, jnp.full((m,), wy0 + t / 2)], -1))
  rooms = jnp.concatenate(rooms)
  room_active = jnp.concatenate(room_active)
  sides = jnp.concatenate(sides)
  # The desk stands against each room's outer (back) wall.
  furniture, tops, f_active = _furnish(k_furn, cfg, rooms, jnp.where(sides > 0, 3, 2),
                                       room_active)
  return _Plan(jnp.concatenate(walls), furniture, tops, f_active, rooms, room_active, sides,
               jnp.concatenate(doors), room_active, 2 * half_door, jnp.stack([-hx, c_lo, hx, c_hi]))


def _office_2_shape(cfg: SceneConfig) -> tuple[int, int]:
  """Rooms along x and y (static): the usable extent over the mean room width."""
  hx, hy = cfg.terrain.usable_half_extent
  pitch = (cfg.office.room_width.lo + cfg.office.room_width.hi) / 2
  return max(2, int(round(2 * hx / pitch))), max(2, int(round(2 * hy / pitch)))


def _office_2_plan(key, cfg: SceneConfig) -> _Plan:
  """A suite of rooms on a jittered grid, doors on a random spanning tree."""
  o = cfg.office
  t = o.wall_thickness
  hx, hy = cfg.terrain.usable_half_extent
  nx, ny = _office_2_shape(cfg)
  k_bx, k_by, k_tree, k_dw, k_door, k_furn, k_back = jax.random.split(key, 7)
  # Wall centre lines: the outer walls at the edge, the inner ones jittered
  # by up to 15% of the pitch.
  px, py = 2 * hx / nx, 2 * hy / ny
  jx = jax.random.uniform(k_bx, (nx - 1,), minval=-0.15, maxval=0.15) * px
  jy = jax.random.uniform(k_by, (ny - 1,), minval=-0.15, maxval=0.15) * py
  bx = jnp.concatenate([jnp.array([-hx + t / 2]), -hx + px * jnp.arange(1, nx) + jx,
                        jnp.array([hx - t / 2])])
  by = jnp.concatenate([jnp.array([-hy + t / 2]), -hy + py * jnp.arange(1, ny) + jy,
                        jnp.array([hy - t / 2])])
  open_ = _spanning_tree(k_tree, ny, nx, o.extra_doors)
  half_door = _uniform(k_dw, o.door_width) / 2
  u = jax.random.uniform(k_door, (open_.shape[0],))
  # One wall per pair of neighbouring rooms (edge), with a door if open.
  edges = _grid_edges(ny, nx)
  ra, ca = np.divmod(edges[:, 0], nx)
  rb, cb = np.divmod(edges[:, 1], nx)
  along_y = jnp.asarray(ra == rb)        # x-neighbours: the wall x = bx[cb] runs along y
  lo = jnp.where(along_y, by[ra], bx[ca])
  hi = jnp.where(along_y, by[np.minimum(ra + 1, ny)], bx[np.minimum(ca + 1, nx)])
  across = jnp.where(along_y, bx[cb], by[rb])
  room = (hi - lo - t) - 2 * (half_door + _DOOR_MARGIN)
  door = lo + t / 2 + half_door + _DOOR_MARGIN + u * jnp.maximum(room, 0.0)
  opening = jnp.where(open_, half_door, 0.0)
  c0, c1 = across - t / 2, across + t / 2
  walls = []
  for a0, a1 in ((lo - t / 2, door - opening), (door + opening, hi + t / 2)):
    walls.append(jnp.where(along_y[:, None], jnp.stack([c0, a0, c1, a1], -1),
                           jnp.stack([a0, c0, a1, c1], -1)))
  walls = [_outer_walls(hx, hy, t)] + walls
  doors = jnp.where(along_y[:, None], jnp.stack([across, door], -1),
                    jnp.stack([door, across], -1))
  rooms = jnp.stack([jnp.stack([bx[c] + t / 2, by[r] + t / 2, bx[c + 1] - t / 2,
                                by[r + 1] - t / 2]) for r in range(ny) for c in range(nx)])
  n = nx * ny
  room_active = jnp.ones((n,), bool)
  furniture, tops, f_active = _furnish(k_furn, cfg, rooms,
                                       jax.random.randint(k_back, (n,), 0, 4), room_active)
  return _Plan(jnp.concatenate(walls), furniture, tops, f_active, rooms, room_active,
               jnp.zeros((n,)), doors, open_, 2 * half_door, jnp.zeros((4,)))


def _room_spot(key, room):
  """A start/target spot near a room's centre (jittered up to 0.25 m)."""
  centre = (room[:2] + room[2:]) / 2
  half = jnp.maximum((room[2:] - room[:2]) / 2 - 0.6, 0.0)
  return centre + jnp.clip(jax.random.uniform(key, (2,), minval=-0.25, maxval=0.25), -half, half)


def _keep_clear(boxes, active, points, radii):
  """Deactivate the boxes within ``radii`` (M,) of any of ``points`` (M, 2)."""
  d = jax.vmap(lambda p: _box_distance(p, boxes))(points)       # (M, K)
  return active & jnp.all(d >= radii[:, None], axis=0)


def _people(key, cfg: SceneConfig, plan: _Plan, start, target) -> ObstaclePaths:
  """People on an office_1 plan (canonical frame): corridor walkers (there
  and back along a lane), door walkers (corridor <-> 1.2 m into a room) and
  room loops (a rectangle inside a room). A path closer than
  ``people.clearance`` to the start or the target is dropped."""
  p = cfg.people
  t = cfg.office.wall_thickness
  n = p.slots
  k_kind, k_u, k_room, k_speed, k_offset, k_dir = jax.random.split(key, 6)
  kind = jax.random.choice(k_kind, 3, (n,), p=jnp.asarray(_PEOPLE_KINDS))
  u = jax.random.uniform(k_u, (n, 3))
  c = plan.corridor
  yc, cw = (c[1] + c[3]) / 2, c[3] - c[1]
  length = c[2] - c[0]
  lane = yc + (2 * u[:, 0] - 1) * jnp.maximum(cw / 2 - 0.45, 0.0)
  reach = jnp.maximum(length / 2 - 1.6, 0.0)
  xa = c[0] + 0.6 + u[:, 1] * reach
  xb = c[2] - 0.6 - u[:, 2] * reach
  a = jnp.stack([xa, lane], -1)
  b = jnp.stack([xb, lane], -1)
  corridor = jnp.stack([a, b, b, a], 1)
  logits = jnp.where(plan.room_active, 0.0, -jnp.inf)
  room = jax.random.categorical(k_room, logits, shape=(n,))
  side = plan.room_side[room]
  r = plan.rooms[room]
  door = plan.doors[room]
  depth = r[:, 3] - r[:, 1]
  outside = jnp.stack([door[:, 0], door[:, 1] - side * (t / 2 + 0.5)], -1)
  inside = jnp.stack([door[:, 0], door[:, 1] + side * (t / 2 + jnp.minimum(1.2, depth - 0.6))],
                     -1)
  through_door = jnp.stack([outside, inside, inside, outside], 1)
  # Room loops: 0.7 m off the side walls, 0.8 m off the corridor wall, 1.7 m
  # off the back wall (the desk and chair); collapsed to a line if too small.
  y0 = jnp.where(side > 0, r[:, 1] + 0.8, jnp.minimum(r[:, 1] + 1.7, r[:, 3] - 0.8))
  y1 = jnp.where(side > 0, jnp.maximum(r[:, 3] - 1.7, r[:, 1] + 0.8), r[:, 3] - 0.8)
  x0, x1 = r[:, 0] + 0.7, jnp.maximum(r[:, 2] - 0.7, r[:, 0] + 0.7)
  loop = jnp.stack([jnp.stack([x0, y0], -1), jnp.stack([x1, y0], -1), jnp.stack([x1, y1], -1),
                    jnp.stack([x0, y1], -1)], 1)
  loop = jnp.where(jax.random.bernoulli(k_dir, 0.5, (n,))[:, None, None], loop[:, ::-1], loop)
  waypoints = jnp.where((kind == 0)[:, None, None], corridor,
                        jnp.where((kind == 1)[:, None, None], through_door, loop))
  clear = jnp.minimum(_closed_path_distance(start, waypoints),
                      _closed_path_distance(target, waypoints))
  active = (jnp.arange(n) < p.count) & (clear >= p.clearance)
  total = jnp.sum(jnp.linalg.norm(jnp.roll(waypoints, -1, 1) - waypoints, axis=-1), -1)
  speed = _uniform(k_speed, p.speed, (n,))
  offset = jax.random.uniform(k_offset, (n,)) * total
  return ObstaclePaths(waypoints.astype(jnp.float32), speed, offset, active)


def _path_samples(paths: ObstaclePaths, per_segment: int = 6):
  """Points along every active path (inactive ones far away): (N * K * s, 2)."""
  w = paths.waypoints
  f = (jnp.arange(per_segment) / per_segment)[None, None, :, None]
  pts = w[:, :, None] + f * (jnp.roll(w, -1, 1) - w)[:, :, None]
  pts = jnp.where(paths.active[:, None, None, None], pts, 1e6)
  return pts.reshape(-1, 2)


class _Office(NamedTuple):
  heights: jax.Array
  clear: jax.Array
  start: jax.Array
  target: jax.Array
  furniture: jax.Array   # count of furniture pieces built
  people: ObstaclePaths  # world frame


def _office(key, cfg: SceneConfig, plan: _Plan, opposite_sides: bool,
            with_people: bool) -> _Office:
  """Start and target in two rooms, furniture kept clear, people, the heights."""
  g = cfg.grid
  o = cfg.office
  k_pick, k_spot, k_people, k_orient = jax.random.split(key, 4)
  spots = jax.vmap(_room_spot)(jax.random.split(k_spot, plan.rooms.shape[0]), plan.rooms)
  first = second = plan.room_active
  if opposite_sides:
    # The robot has to cross the corridor: start above it, target below.
    first, second = first & (plan.room_side > 0), second & (plan.room_side < 0)
  i_start, i_target = _pick_pair(k_pick, spots, first, second, cfg.terrain.d0)
  start, target = spots[i_start], spots[i_target]
  people = _people(k_people, cfg, plan, start, target) if with_people else _inactive_people(cfg)
  # Furniture keeps clear of start, target, doors and the people's walkways.
  doors = jnp.where(plan.door_active[:, None], plan.doors, 1e6)
  walk = _path_samples(people)
  points = jnp.concatenate([start[None], target[None], doors, walk])
  radii = jnp.concatenate([jnp.full((2 + doors.shape[0],), o.furniture_clearance),
                           jnp.full((walk.shape[0],), 0.35)])
  f_active = _keep_clear(plan.furniture, plan.furniture_active, points, radii)
  flip, swap = _random_orientation(k_orient, cfg)
  walls = _transform_boxes(plan.walls, flip, swap)
  furniture = _transform_boxes(plan.furniture, flip, swap)
  floor = jnp.zeros(g.shape, jnp.float32)
  clear = _paint_boxes(floor, walls, jnp.full((walls.shape[0],), o.wall_height),
                       jnp.ones((walls.shape[0],), bool), g)
  heights = _paint_boxes(clear, furniture, plan.tops, f_active, g)
  people = people._replace(waypoints=_transform_points(people.waypoints, flip, swap))
  return _Office(heights, clear, _transform_points(start, flip, swap),
                 _transform_points(target, flip, swap), jnp.sum(f_active), people)


def office_1(key, cfg: SceneConfig) -> _Scene:
  k_plan, k_scene, k_yaw = jax.random.split(key, 3)
  plan = _office_1_plan(k_plan, cfg)
  o = _office(k_scene, cfg, plan, opposite_sides=False, with_people=False)
  params = _pad([jnp.sum(plan.room_active), plan.corridor[3] - plan.corridor[1],
                 plan.door_width, o.furniture, cfg.office.wall_height])
  return _Scene(o.heights, o.clear, o.start, o.target, _random_yaw(k_yaw), params, o.people)


def office_2(key, cfg: SceneConfig) -> _Scene:
  k_plan, k_scene, k_yaw = jax.random.split(key, 3)
  plan = _office_2_plan(k_plan, cfg)
  o = _office(k_scene, cfg, plan, opposite_sides=False, with_people=False)
  params = _pad([plan.rooms.shape[0], jnp.sum(plan.door_active), plan.door_width, o.furniture,
                 cfg.office.wall_height])
  return _Scene(o.heights, o.clear, o.start, o.target, _random_yaw(k_yaw), params, o.people)


def dynamic_env(key, cfg: SceneConfig) -> _Scene:
  k_plan, k_scene, k_yaw = jax.random.split(key, 3)
  plan = _office_1_plan(k_plan, cfg)
  o = _office(k_scene, cfg, plan, opposite_sides=True, with_people=True)
  active = o.people.active
  mean_speed = jnp.sum(jnp.where(active, o.people.speed, 0.0)) / jnp.maximum(jnp.sum(active), 1)
  params = _pad([jnp.sum(plan.room_active), plan.corridor[3] - plan.corridor[1], jnp.sum(active),
                 mean_speed, o.furniture])
  return _Scene(o.heights, o.clear, o.start, o.target, _random_yaw(k_yaw), params, o.people)


# ----------------------------------------------------------------------------
# Forest


def forest(key, cfg: SceneConfig) -> _Scene:
  g = cfg.grid
  tc = cfg.terrain
  f = cfg.forest
  k_lay, k_und, k_rough, k_pos, k_r, k_h, k_yaw = jax.random.split(key, 7)
  lay = terrain.sample_layout(k_lay, tc)
  ground = f.undulation * _noise(k_und, 1.0, g) + f.relief * _noise(k_rough, 0.12, g)
  ground = _level(cfg, ground, lay.start, lay.target)
  # Dart throwing: a candidate becomes a tree unless it is too close to the
  # start, the target or an earlier tree (passage between trunk surfaces).
  m = f.candidates
  hx, hy = tc.usable_half_extent
  pos = jax.random.uniform(k_pos, (m, 2), minval=-1.0, maxval=1.0) * jnp.array([hx, hy])
  row, col = heightfield.world_to_index(g, pos[:, 0], pos[:, 1])
  row = jnp.clip(jnp.round(row), 0, g.nrow - 1).astype(jnp.int32)   # centred on a vertex
  col = jnp.clip(jnp.round(col), 0, g.ncol - 1).astype(jnp.int32)
  pos = jnp.stack([-g.size_x / 2 + col * g.cell, -g.size_y / 2 + row * g.cell], -1)
  radius = _uniform(k_r, f.trunk_radius, (m,))
  tall = _uniform(k_h, f.tree_height, (m,))
  spawn_ok = ((jnp.linalg.norm(pos - lay.start, axis=-1) >= tc.keepout + radius)
              & (jnp.linalg.norm(pos - lay.target, axis=-1) >= tc.keepout + radius))

  def throw(i, accepted):
    gap = jnp.linalg.norm(pos - pos[i], axis=-1) - radius - radius[i]
    return accepted.at[i].set(spawn_ok[i] & ~jnp.any(accepted & (gap < f.passage)))

  trees = jax.lax.fori_loop(0, m, throw, jnp.zeros((m,), bool))
  # Without clutter: no tree within 0.8 m of the straight start-target line.
  near_line = _segment_distance(pos, lay.start, lay.target) - radius < 0.8
  thinned = trees & ~near_line
  # Trunks: discs of vertices around each centre, scattered (max) into H.
  w = int(math.ceil(f.trunk_radius.hi / g.cell))
  offs = jnp.arange(-w, w + 1)
  rr = row[:, None, None] + offs[None, :, None] + 0 * offs[None, None, :]
  cc = col[:, None, None] + 0 * offs[None, :, None] + offs[None, None, :]
  span = jnp.hypot(offs[:, None] * g.cell, offs[None, :] * g.cell)[None]
  ring = span <= radius[:, None, None] + 1e-4
  top = ground[row, col] + tall
  # Off-grid indices are sent past the end and dropped (negative ones would wrap).
  rr = jnp.where((rr >= 0) & (rr < g.nrow), rr, g.nrow)
  cc = jnp.where((cc >= 0) & (cc < g.ncol), cc, g.ncol)

  def plant(mask):
    vals = jnp.where(ring & mask[:, None, None], top[:, None, None], -jnp.inf)
    return ground.at[rr, cc].max(vals, mode="drop")

  mean_r = jnp.sum(jnp.where(trees, radius, 0.0)) / jnp.maximum(jnp.sum(trees), 1)
  params = _pad([jnp.sum(trees), mean_r, f.passage, f.relief, jnp.sum(trees & near_line)])
  return _Scene(plant(trees), plant(thinned), lay.start, lay.target, _random_yaw(k_yaw), params,
                _inactive_people(cfg))


# ----------------------------------------------------------------------------
# Cliff


def cliff(key, cfg: SceneConfig) -> _Scene:
  g = cfg.grid
  tc = cfg.terrain
  c = cfg.cliff
  k_lay, k_w, k_lat, k_lon, k_wave, k_floor, k_tex, k_yaw = jax.random.split(key, 8)
  lay = terrain.sample_layout(k_lay, tc)
  width = _uniform(k_w, c.width)
  # The centre curve: the straight line bent by random Fourier modes across
  # it and (weaker) along it, so it may double back; zero at both ends.
  tau = jnp.linspace(0.0, 1.0, _PATH_SAMPLES)
  modes = jnp.arange(1, c.bends + 1, dtype=jnp.float32)
  wave = jnp.sin(jnp.pi * modes[:, None] * tau[None, :])
  lateral = (jax.random.uniform(k_lat, (c.bends,), minval=-1, maxval=1) * c.swing / modes) @ wave
  along = lay.d0 * tau + (jax.random.uniform(k_lon, (c.bends,), minval=-1, maxval=1)
                          * 0.3 * c.swing / modes) @ wave
  points = lay.start + along[:, None] * lay.u + lateral[:, None] * lay.n
  hx, hy = tc.usable_half_extent
  lim = jnp.array([hx, hy]) - width / 2 - 0.05
  points = jnp.clip(points, -lim, lim)
  points = points.at[0].set(lay.start).at[-1].set(lay.target)
  dist, _, _, s = _polyline_nearest(points, g)
  length = jnp.sum(jnp.linalg.norm(points[1:] - points[:-1], axis=-1))
  # The path rises and falls (within +-undulation of the start level).
  k_l, k_p = jax.random.split(k_wave)
  wavelength = jax.random.uniform(k_l, (), minval=3.0, maxval=6.0)
  phase = jax.random.uniform(k_p, (), maxval=2 * jnp.pi)
  level = lambda s: c.undulation / 2 * (jnp.sin(2 * jnp.pi * s / wavelength + phase)  # noqa: E731
                                        - jnp.sin(phase))
  path = level(s) + 0.02 * _noise(k_tex, 0.1, g)
  # Level pads (the spawn patches) at both ends.
  pad = jnp.maximum(width / 2, tc.spawn_radius + 0.1)
  x, y = _grid_xy(g)
  at_start = jnp.hypot(x - lay.start[0], y - lay.start[1]) <= pad
  at_target = jnp.hypot(x - lay.target[0], y - lay.target[1]) <= pad
  path = jnp.where(at_start, 0.0, jnp.where(at_target, level(length), path))
  on_path = (dist <= width / 2) | at_start | at_target
  floor = -c.depth + 0.3 * _noise(k_floor, 0.25, g)
  h = jnp.where(on_path, path, floor).astype(jnp.float32)
  params = _pad([width, c.depth, length, c.undulation, c.swing])
  return _Scene(h, h, lay.start, lay.target, _random_yaw(k_yaw), params, _inactive_people(cfg))


# ----------------------------------------------------------------------------
# Continuous


def continuous(key, cfg: SceneConfig) -> _Scene:
  g = cfg.grid
  co = cfg.continuous
  k_lay, k1, k2, k3, k_yaw = jax.random.split(key, 5)
  lay = terrain.sample_layout(k_lay, cfg.terrain)
  n = (_noise(k1, co.sigma, g) + 0.25 * _noise(k2, co.sigma / 2.5, g)
       + 0.06 * _noise(k3, co.sigma / 6.0, g))
  n = (n - jnp.mean(n)) / jnp.maximum(jnp.max(n) - jnp.min(n), 1e-6)
  h = _level(cfg, co.amplitude * n, lay.start, lay.target)
  grad = jnp.hypot(jnp.diff(h, axis=1)[:-1], jnp.diff(h, axis=0)[:, :-1]) / g.cell
  slope = jnp.degrees(jnp.arctan(grad))
  params = _pad([co.amplitude, co.sigma, jnp.max(slope), jnp.mean(slope),
                 jnp.max(h) - jnp.min(h)])
  return _Scene(h, h, lay.start, lay.target, _random_yaw(k_yaw), params, _inactive_people(cfg))


_GENERATORS = {"maze": maze, "mountain": mountain, "office_1": office_1, "office_2": office_2,
               "dynamic_env": dynamic_env, "forest": forest, "cliff": cliff,
               "continuous": continuous}
assert set(_GENERATORS) == set(SCENES)


# ----------------------------------------------------------------------------
# Sampling


def _finish(key, sid, cfg: SceneConfig, scene: _Scene) -> SceneTask:
  """Feasibility stages (module doc), spawn heights, the task. ``sid`` may
  be traced: one compiled finish serves every scene."""
  tc = cfg.terrain
  g = tc.grid
  lay = _layout(scene.start, scene.target, scene.yaw)
  clip = lambda h: jnp.clip(h, g.z_min, g.z_max).astype(jnp.float32)  # noqa: E731
  heights, clear = clip(scene.heights), clip(scene.clear)
  stages = jnp.stack([heights, clear, terrain.repair_corridor(tc, clear, lay)])
  ok = jax.vmap(lambda h: terrain.path_check(tc, h, scene.start, scene.target))(stages)
  stage = jnp.where(jnp.any(ok), jnp.argmax(ok), 2)
  h = stages[stage]
  ground_s = heightfield.height_at(g, h, scene.start[0], scene.start[1])
  ground_t = heightfield.height_at(g, h, scene.target[0], scene.target[1])
  start = jnp.stack([scene.start[0], scene.start[1], ground_s + tc.target_height])
  target = jnp.stack([scene.target[0], scene.target[1], ground_t + tc.target_height])
  family = (SCENE_FAMILY_OFFSET + jnp.asarray(sid)).astype(jnp.int32)
  return SceneTask(family=family, difficulty=jnp.float32(1.0),
                   params=scene.params.at[-1].set(stage.astype(jnp.float32)), heights=h,
                   start=start.astype(jnp.float32), yaw=jnp.asarray(scene.yaw, jnp.float32),
                   target=target.astype(jnp.float32), d0=lay.d0.astype(jnp.float32),
                   bearing=lay.bearing.astype(jnp.float32), key=key, feasible=ok[stage],
                   repaired=stage > 0, obstacles=scene.obstacles)


def _check_cfg(cfg) -> None:
  if not isinstance(cfg, SceneConfig):
    raise _err("cfg", cfg, "a scenes.SceneConfig")


def _generate(key, name: str, cfg: SceneConfig) -> _Scene:
  # One key gives unrelated scenes: each generator draws from fold_in(key, id).
  return _GENERATORS[name](jax.random.fold_in(key, SCENE_ID[name]), cfg)


def _check_args(name, cfg, n=1) -> int:
  sid = scene_id(name)
  _check_cfg(cfg)
  if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
    raise _err("n", n, "integers in [1, inf)")
  return sid


def sample_scene(key: jax.Array, name: str, cfg: SceneConfig = SceneConfig()) -> SceneTask:
  """One scene task: a pure function of (key, name, cfg), jittable with name
  and cfg static (``sample_scene_jit``)."""
  sid = _check_args(name, cfg)
  return _finish(key, sid, cfg, _generate(key, name, cfg))


def scene_tasks(key: jax.Array, name: str, cfg: SceneConfig = SceneConfig(),
                n: int = 1) -> SceneTask:
  """``n`` tasks of one scene, one per key of ``split(key, n)`` (leading axis n)."""
  _check_args(name, cfg, n)
  return jax.vmap(lambda k: sample_scene(k, name, cfg))(jax.random.split(key, int(n)))


sample_scene_jit = jax.jit(sample_scene, static_argnames=("name", "cfg"))


@functools.partial(jax.jit, static_argnames=("name", "cfg", "n"))
def _generate_batch(key, name, cfg, n):
  keys = jax.random.split(key, n)
  return keys, jax.vmap(lambda k: _generate(k, name, cfg))(keys)


@functools.partial(jax.jit, static_argnames=("cfg",))
def _finish_batch(keys, sid, cfg, scenes):
  return jax.vmap(lambda k, s: _finish(k, sid, cfg, s))(keys, scenes)


def scene_tasks_jit(key: jax.Array, name: str, cfg: SceneConfig = SceneConfig(),
                    n: int = 1) -> SceneTask:
  """``scene_tasks`` as two compiled programs: each scene's generator, and the
  feasibility stages, shared by all scenes of a config and batch size (the
  scene id is traced), so 8 scenes compile the path check once."""
  sid = _check_args(name, cfg, n)
  keys, raw = _generate_batch(key, name, cfg, int(n))
  return _finish_batch(keys, jnp.int32(sid), cfg, raw)


def evaluation_scenes(key: jax.Array, cfg: SceneConfig = SceneConfig(), per_scene: int = 200,
                      names: Sequence[str] = SCENES) -> tuple[SceneTask, np.ndarray]:
  """(tasks, labels): ``per_scene`` tasks of each scene (keys ``fold_in(key,
  SCENE_ID[name])``), concatenated, for ``rollout.evaluate(..., tasks=,
  labels=)``."""
  names = list(names)
  for name in names:
    scene_id(name)
  parts = [scene_tasks_jit(jax.random.fold_in(key, SCENE_ID[n]), n, cfg, per_scene) for n in names]
  tasks = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)
  return tasks, np.repeat(np.array(names), per_scene)


# ----------------------------------------------------------------------------
# Preview


def _draw(ax, fig, cfg: SceneConfig, name: str, task: SceneTask, small: bool = False) -> None:
  from matplotlib.patches import Circle, Rectangle
  g = cfg.grid
  extent = (-g.size_x / 2, g.size_x / 2, -g.size_y / 2, g.size_y / 2)
  h = np.asarray(task.heights)
  im = ax.imshow(h, origin="lower", extent=extent, cmap="terrain",
                 vmin=min(h.min(), -0.05), vmax=max(h.max(), 0.05), interpolation="nearest")
  if not small:
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
  hx, hy = cfg.terrain.usable_half_extent
  ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, ls=":", lw=0.8, ec="k"))
  route = terrain.find_path_np(cfg.terrain, h, task.start[:2], task.target[:2])
  if route is not None:
    ax.plot(route[:, 0], route[:, 1], "-", color="magenta", lw=1.2)
  obs = jax.tree_util.tree_map(np.asarray, task.obstacles)
  now = np.asarray(obstacle_xy(task.obstacles, 0.0))
  for i in np.nonzero(obs.active)[0]:
    loop = np.concatenate([obs.waypoints[i], obs.waypoints[i][:1]])
    ax.plot(loop[:, 0], loop[:, 1], "--", color="orangered", lw=0.9)
    ax.add_patch(Circle(now[i], 0.25, color="orangered", alpha=0.8))
  sx, sy = np.asarray(task.start[:2])
  yaw = float(task.yaw)
  ax.plot(sx, sy, "o", ms=5, mfc="white", mec="k")
  ax.arrow(sx, sy, 0.7 * math.cos(yaw), 0.7 * math.sin(yaw), width=0.05, color="k",
           length_includes_head=True)
  ax.add_patch(Circle(np.asarray(task.target[:2]), cfg.terrain.success_radius, fill=False,
                      ec="red", lw=1.5))
  ax.plot(*np.asarray(task.target[:2]), "x", color="red", ms=6)
  stage = int(task.params[-1])
  flag = ("" if stage == 0 else [" ", " CLUTTER REMOVED", " CORRIDOR CARVED"][stage]) + (
      "" if bool(task.feasible) else " INFEASIBLE")
  title = f"{name} d0={float(task.d0):.1f} m{flag}"
  if not small:
    ptxt = " ".join(f"{n[:6]}={v:.2f}" for n, v in zip(PARAM_NAMES[name][:-1],
                                                       np.asarray(task.params)))
    title += f"\nh {h.min():.2f}..{h.max():.2f} m  {ptxt}"
  ax.set_title(title, fontsize=6.5 if not small else 8)
  ax.tick_params(labelsize=6)


def preview(out_dir: Optional[str], cfg: SceneConfig = SceneConfig(), seed: int = 0,
            names: Sequence[str] = SCENES, montage: Optional[str] = None) -> dict:
  """One PNG per scene in ``out_dir`` (``<name>.png``), and/or one montage
  image of all of them; returns name -> task (host arrays)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  tasks = {}
  for name in names:
    key = jax.random.fold_in(jax.random.PRNGKey(seed), SCENE_ID[name])
    tasks[name] = jax.device_get(jax.tree_util.tree_map(
        lambda x: x[0], scene_tasks_jit(key, name, cfg, 1)))
  if out_dir:
    os.makedirs(out_dir, exist_ok=True)
    for name, task in tasks.items():
      fig, ax = plt.subplots(figsize=(5.2, 4.6))
      _draw(ax, fig, cfg, name, task)
      fig.tight_layout()
      fig.savefig(os.path.join(out_dir, f"{name}.png"), dpi=110)
      plt.close(fig)
  if montage:
    cols = min(4, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.7 * rows), squeeze=False)
    for ax in axes.ravel()[len(tasks):]:
      ax.axis("off")
    for ax, (name, task) in zip(axes.ravel(), tasks.items()):
      _draw(ax, fig, cfg, name, task, small=True)
    fig.suptitle("mjx_loco held-out scenes: heights (m); o start + heading, x target, magenta "
                 "path, orange people", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(montage)), exist_ok=True)
    fig.savefig(montage, dpi=64)
    plt.close(fig)
  return tasks


def route_stats(cfg: SceneConfig, seed: int, names: Sequence[str], n: int) -> dict:
  """{scene: {mean, max, reachable}}: route / d0 over ``n`` tasks per scene
  (``evaluation_scenes``' keys for ``PRNGKey(seed)``)."""
  tasks, labels = evaluation_scenes(jax.random.PRNGKey(seed), cfg, n, names)
  ratio = route_lengths(cfg, tasks) / np.asarray(tasks.d0)
  out = {}
  for name in names:
    r = ratio[labels == name]
    ok = np.isfinite(r)
    out[name] = dict(mean=float(np.mean(r[ok])) if ok.any() else math.nan,
                     max=float(np.max(r[ok])) if ok.any() else math.nan,
                     reachable=float(np.mean(ok)))
  return out


def print_route_stats(cfg: SceneConfig, seed: int, names: Sequence[str], n: int) -> None:
  print(f"shortest walkable route / d0, {n} tasks per scene (seed {seed}):")
  for name, st in route_stats(cfg, seed, names, n).items():
    print(f"  {name:12s} mean {st['mean']:.2f}  max {st['max']:.2f}  "
          f"reachable {st['reachable']:.0%}")


def main(argv: Optional[Sequence[str]] = None) -> None:
  parser = argparse.ArgumentParser(
      prog="python -m mjx_loco.scenes",
      description="Held-out evaluation scenes: write one preview PNG per scene "
                  f"({', '.join(SCENES)}) and/or a montage of all of them.")
  parser.add_argument("--preview", metavar="OUT_DIR", default=None,
                      help="write OUT_DIR/<scene>.png for every scene")
  parser.add_argument("--montage", metavar="FILE.png", default=None,
                      help="write one image of all scenes here")
  parser.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
  parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES,
                      metavar="SCENE", help=f"scenes to show (default all: {SCENES})")
  parser.add_argument("--size", type=float, nargs=2, default=None, metavar=("X", "Y"),
                      help="grid extent in metres (default 12 12)")
  parser.add_argument("--cell", type=float, default=None, help="grid cell in metres (default 0.04)")
  parser.add_argument("--routes", type=int, default=None, metavar="N",
                      help="print, per scene, N tasks' shortest walkable route / d0 (what the "
                           "evaluation time limits allow for; seed --seed)")
  args = parser.parse_args(argv)
  if not args.preview and not args.montage and args.routes is None:
    parser.error("nothing to do: give --preview OUT_DIR, --montage FILE.png and/or --routes N")
  if args.routes is not None and args.routes < 1:
    parser.error(f"--routes={args.routes} is invalid: accepted range is [1, inf)")
  grid_kw = {}
  if args.size:
    grid_kw.update(size_x=args.size[0], size_y=args.size[1])
  if args.cell:
    grid_kw.update(cell=args.cell)
  try:
    cfg = SceneConfig(terrain=TerrainConfig(grid=GridConfig(**grid_kw)))
  except ValueError as e:
    parser.error(str(e))
  if args.routes is not None:
    print_route_stats(cfg, args.seed, args.scenes, args.routes)
  if not args.preview and not args.montage:
    return
  tasks = preview(args.preview, cfg, args.seed, args.scenes, args.montage)
  for name, task in tasks.items():
    print(f"{name:12s} stage={int(task.params[-1])} feasible={bool(task.feasible)} "
          f"d0={float(task.d0):.2f} m heights {float(task.heights.min()):.2f}.."
          f"{float(task.heights.max()):.2f} m")
  where = " and ".join(x for x in (args.preview, args.montage) if x)
  print(f"wrote {where}")


if __name__ == "__main__":
  main()
