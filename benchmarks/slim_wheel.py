"""Rewrite a wheel without some of its folders, for the device tool's 64 MiB.

The device tool carries the working tree and ``.whl/`` together, 64 MiB at
most (counted in disk blocks). On 2026-12-21 the tracked tree took 32 MiB
and the training phases' wheels 34 MiB: over. Of mujoco 3.17.0's 26.7 MB
wheel, 15.8 MB is ``mujoco/experimental/`` (the Studio GUI, Dear ImGui and
ImPlot), which neither mujoco.mjx, brax nor mjx_loco imports; without it
the wheel is 10.9 MB.

    python benchmarks/slim_wheel.py WHEEL OUT_WHEEL [--drop mujoco/experimental/]

The RECORD keeps every entry but the dropped ones (pip rewrites it on
install anyway), so ``pip install --no-deps OUT_WHEEL`` installs the rest
unchanged. A ``--drop`` prefix that matches nothing is an error: a renamed
folder must not pass silently.
"""

from __future__ import annotations

import argparse
import sys
import zipfile

DEFAULT_DROP = ("mujoco/experimental/",)


def slim_wheel(src: str, dst: str, drop: tuple = DEFAULT_DROP) -> dict:
  """Copy the wheel ``src`` to ``dst`` without the members under ``drop``;
  returns {"kept": n, "dropped": n, "dropped_bytes": compressed bytes}."""
  if not drop or any(not p or not p.endswith("/") for p in drop):
    raise ValueError(f"drop={drop!r} is invalid: accepted are folder prefixes ending in '/'")
  if src == dst:
    raise ValueError(f"dst={dst!r} is invalid: accepted is a path other than src")
  hits = dict.fromkeys(drop, 0)
  kept = dropped = dropped_bytes = 0
  with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
    for info in zin.infolist():
      prefix = next((p for p in drop if info.filename.startswith(p)), None)
      if prefix is not None:
        hits[prefix] += 1
        dropped += 1
        dropped_bytes += info.compress_size
        continue
      data = zin.read(info)
      if info.filename.endswith(".dist-info/RECORD"):
        lines = [l for l in data.decode().splitlines() if not l.startswith(tuple(drop))]
        data = ("\n".join(lines) + "\n").encode()
      zout.writestr(info, data)
      kept += 1
  missing = [p for p, n in hits.items() if n == 0]
  if missing:
    raise ValueError(f"drop={missing!r} is invalid: no member of {src} lies under it")
  return {"kept": kept, "dropped": dropped, "dropped_bytes": dropped_bytes}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("wheel", help="the wheel to read")
  p.add_argument("out", help="the slimmed wheel to write (same file name, another folder)")
  p.add_argument("--drop", action="append", default=None,
                 help=f"a folder prefix to leave out, ending in '/' (repeatable; default "
                      f"{', '.join(DEFAULT_DROP)})")
  args = p.parse_args(argv)
  try:
    out = slim_wheel(args.wheel, args.out, tuple(args.drop or DEFAULT_DROP))
  except ValueError as e:
    print(e, file=sys.stderr)
    return 2
  print(f"{args.out}: kept {out['kept']} members, dropped {out['dropped']} "
        f"({out['dropped_bytes'] / 1e6:.1f} MB compressed)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
