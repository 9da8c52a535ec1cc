"""Sum what a ``JAX_LOG_COMPILES=1`` log says JAX spent compiling and tracing.

    JAX_LOG_COMPILES=1 python -m pytest -p no:logging -s TEST > run.log 2>&1
    python benchmarks/compile_log.py run.log [more.log ...] [--json out.json]

JAX logs one line per finished step ("Finished tracing F for jit in S sec",
"Finished XLA compilation of F in S sec"). This script sums them per log:
XLA compile seconds (and the largest programs), tracing seconds, and the
pytest wall time if the log has pytest's summary line. Why: on CI's 2 cores
compiling is most of the suite's time, and these sums say where it goes
without a profiler. The sums count what JAX timed: loads from the persistent
cache and runs of compiled code are not in them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from typing import Optional, Sequence

_COMPILE = re.compile(r"Finished XLA compilation of (.+?) in ([0-9.eE+-]+) sec")
_TRACE = re.compile(r"Finished tracing (.+?) in ([0-9.eE+-]+) sec")
_PYTEST = re.compile(r"=+ .*? in ([0-9.]+)s(?: \(|\s*=)")


def summarise(text: str, largest: int = 5) -> dict:
  """Compile and trace sums of one log's text (see the module doc)."""
  compiles = [(m.group(1), float(m.group(2))) for m in _COMPILE.finditer(text)]
  traces = [float(m.group(2)) for m in _TRACE.finditer(text)]
  walls = [float(m.group(1)) for m in _PYTEST.finditer(text)]
  top = sorted(compiles, key=lambda c: -c[1])[:largest]
  return {
      "compiles": len(compiles),
      "compile_s": round(sum(s for _, s in compiles), 1),
      "largest_compiles": [{"name": n, "s": round(s, 1)} for n, s in top],
      "traces": len(traces),
      "trace_s": round(sum(traces), 1),
      "pytest_wall_s": walls[-1] if walls else None,
  }


def main(argv: Optional[Sequence[str]] = None) -> dict:
  p = argparse.ArgumentParser(prog="python benchmarks/compile_log.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("logs", nargs="+", help="logs written with JAX_LOG_COMPILES=1")
  p.add_argument("--largest", type=int, default=5,
                 help="how many of the longest compiles to list (default 5)")
  p.add_argument("--json", default=None, help="write the sums here as JSON")
  args = p.parse_args(argv)
  if args.largest < 0:
    raise ValueError(f"largest={args.largest!r} is invalid: accepted range is [0, inf)")
  report = {}
  for path in args.logs:
    with open(path, errors="replace") as f:
      s = summarise(f.read(), args.largest)
    if s["compiles"] == 0 and s["traces"] == 0:
      raise ValueError(f"log={path!r} is invalid: it has no 'Finished XLA compilation' or "
                       "'Finished tracing' line (was JAX_LOG_COMPILES=1 set, and pytest's "
                       "logging capture off with -p no:logging -s?)")
    report[path] = s
    top = ", ".join(f"{c['name']} {c['s']:.1f} s" for c in s["largest_compiles"])
    wall = "" if s["pytest_wall_s"] is None else f", pytest {s['pytest_wall_s']:.1f} s"
    print(f"{path}: {s['compiles']} compiles {s['compile_s']:.1f} s, {s['traces']} traces "
          f"{s['trace_s']:.1f} s{wall}; largest: {top}")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(report, f, indent=1)
  return report


if __name__ == "__main__":
  sys.exit(0 if main() else 1)
