"""The terrain grid: one static heightfield geometry shared by every module.

Every environment carries its own terrain as an array ``H`` of heights in
metres, shape ``(nrow, ncol)``; ``H[r, c]`` is the vertex at

    x = -size_x / 2 + c * cell,    y = -size_y / 2 + r * cell

(row index = y, column index = x, exactly MuJoCo's ``hfield_data`` layout,
``data[r * ncol + c]``). The grid is centred on the world origin.

MuJoCo reads normalised elevations in [0, 1]: the heightfield geom sits at
``z = z_min`` and its elevation range is ``z_max - z_min``, so

    data = (H - z_min) / (z_max - z_min),     H = z_min + data * (z_max - z_min).

Flat ground is ``H = 0``; holes and gaps go below it down to ``z_min``.
Values outside [0, 1] silently break MuJoCo's bounds and ``mj_ray``, so
``encode`` clips, and the terrain config refuses heights outside the range.

Each cell (r, c) is split by MuJoCo into two triangles along the diagonal from
vertex (r, c) to vertex (r + 1, c + 1); ``height_at`` reproduces that exactly,
so fall detection, knee tests and task heights agree with the physics.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco.config_numbers import store_python_numbers


def _positive(name: str, value: float) -> None:
  real = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
  if not (real and math.isfinite(value) and value > 0):
    raise ValueError(f"{name}={value!r} is invalid: accepted range is (0, inf)")


@dataclasses.dataclass(frozen=True)
class GridConfig:
  """Static geometry of every environment's heightfield.

  Attributes:
    size_x: extent along x in metres (columns).
    size_y: extent along y in metres (rows).
    cell: vertex spacing in metres, the same along x and y.
    z_min: lowest representable height (bottom of holes, gaps and drops).
    z_max: highest representable height.
    base: thickness of MuJoCo's solid base below ``z_min`` (hfield size[3]).
  """

  size_x: float = 12.0
  size_y: float = 12.0
  cell: float = 0.04
  z_min: float = -1.0
  z_max: float = 2.0
  base: float = 0.2

  def __post_init__(self):
    store_python_numbers(self)   # numpy scalars -> Python floats (hash, repr, math)
    _positive("size_x", self.size_x)
    _positive("size_y", self.size_y)
    _positive("cell", self.cell)
    _positive("base", self.base)
    for name, size in (("size_x", self.size_x), ("size_y", self.size_y)):
      n = size / self.cell
      if abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"{name}={size!r} is invalid: it must be a whole multiple of "
            f"cell={self.cell!r} (accepted: k * cell for integer k >= 1)")
    if self.ncol < 2:
      raise ValueError(f"ncol={self.ncol} is invalid: accepted range is [2, inf)")
    if self.nrow < 2:
      raise ValueError(f"nrow={self.nrow} is invalid: accepted range is [2, inf)")
    if not (math.isfinite(self.z_min) and math.isfinite(self.z_max)):
      raise ValueError(f"z_min={self.z_min!r}, z_max={self.z_max!r} must be finite")
    if not self.z_min < 0.0 < self.z_max:
      raise ValueError(
          f"z_min={self.z_min!r}, z_max={self.z_max!r} are invalid: accepted "
          "range is z_min < 0 < z_max (flat ground is at z = 0)")

  @classmethod
  def from_shape(cls, nrow: int, ncol: int, cell: float, **kw) -> "GridConfig":
    """A grid with the given vertex counts (nrow along y, ncol along x)."""
    for name, n in (("nrow", nrow), ("ncol", ncol)):
      if not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"{name}={n!r} is invalid: accepted range is [2, inf)")
    _positive("cell", cell)   # before the sizes it sets, so the error names cell
    return cls(size_x=(ncol - 1) * cell, size_y=(nrow - 1) * cell, cell=cell, **kw)

  @property
  def ncol(self) -> int:
    return int(round(self.size_x / self.cell)) + 1

  @property
  def nrow(self) -> int:
    return int(round(self.size_y / self.cell)) + 1

  @property
  def shape(self) -> tuple[int, int]:
    return (self.nrow, self.ncol)

  @property
  def z_range(self) -> float:
    return self.z_max - self.z_min

  @property
  def mujoco_size(self) -> tuple[float, float, float, float]:
    """MuJoCo hfield ``size``: (radius_x, radius_y, elevation_z, base_z)."""
    return (self.size_x / 2, self.size_y / 2, self.z_range, self.base)

  @property
  def geom_pos(self) -> tuple[float, float, float]:
    """Where the heightfield geom sits so that data 0 means ``z_min``."""
    return (0.0, 0.0, self.z_min)

  def x_coords(self) -> np.ndarray:
    return -self.size_x / 2 + self.cell * np.arange(self.ncol)

  def y_coords(self) -> np.ndarray:
    return -self.size_y / 2 + self.cell * np.arange(self.nrow)

  def flat(self) -> jax.Array:
    return jnp.zeros(self.shape, jnp.float32)


def encode(grid: GridConfig, heights: jax.Array) -> jax.Array:
  """Heights in metres ``(..., nrow, ncol)`` -> flattened MuJoCo data in [0, 1]."""
  data = (heights - grid.z_min) / grid.z_range
  data = jnp.clip(data, 0.0, 1.0)
  return data.reshape(data.shape[:-2] + (grid.nrow * grid.ncol,)).astype(jnp.float32)


def decode(grid: GridConfig, data: jax.Array) -> jax.Array:
  """Flattened MuJoCo data ``(..., nrow * ncol)`` -> heights in metres."""
  h = grid.z_min + data * grid.z_range
  return h.reshape(data.shape[:-1] + grid.shape)


def height_at(grid: GridConfig, heights: jax.Array, x: jax.Array,
              y: jax.Array) -> jax.Array:
  """Terrain height under (x, y) on MuJoCo's triangulation.

  Points outside the grid read the nearest edge cell, extrapolated flat; the
  environment's border band ends an episode long before that matters.
  """
  nrow, ncol = grid.shape
  u = (x + grid.size_x / 2) / grid.cell
  v = (y + grid.size_y / 2) / grid.cell
  u = jnp.clip(u, 0.0, ncol - 1.0)
  v = jnp.clip(v, 0.0, nrow - 1.0)
  c = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, ncol - 2)
  r = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, nrow - 2)
  fu = u - c
  fv = v - r
  h00 = heights[r, c]
  h10 = heights[r, c + 1]      # +x
  h01 = heights[r + 1, c]      # +y
  h11 = heights[r + 1, c + 1]
  # MuJoCo's diagonal runs from (r, c) to (r + 1, c + 1).
  upper = h00 + fu * (h11 - h01) + fv * (h01 - h00)   # fv >= fu
  lower = h00 + fu * (h10 - h00) + fv * (h11 - h10)   # fu > fv
  return jnp.where(fv >= fu, upper, lower)


def world_to_index(grid: GridConfig, x, y):
  """Fractional (row, col) of a world point; integers land on vertices."""
  return ((y + grid.size_y / 2) / grid.cell, (x + grid.size_x / 2) / grid.cell)
