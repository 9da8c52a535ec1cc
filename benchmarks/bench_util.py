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


def own_peak(before, after):
  """A measurement's own peak: ``after`` where it raised the process-wide
  peak above ``before`` (the value read when it began), else None (an
  earlier, bigger measurement set the peak)."""
  if not after or (before is not None and after <= before):
    return None
  return after


def write_report(report: dict, path) -> None:
  """Write a benchmark report as indented JSON (nothing when ``path`` is None)."""
  if path:
    import json
    with open(path, "w") as f:
      json.dump(report, f, indent=1)
