"""Small pieces the GPU benchmark scripts share."""

from __future__ import annotations

import jax


def peak_bytes():
  """Peak device memory in use so far (``memory_stats()['peak_bytes_in_use']``),
  or None where the backend does not report it (CPU)."""
  try:
    stats = jax.devices()[0].memory_stats() or {}
  except Exception:  # CPU backends may not report
    stats = {}
  return stats.get("peak_bytes_in_use")
