"""Rewrite a wheel without some of its folders, for the device tool's 64 MiB.

The device tool carries the working tree and ``.whl/`` together, 64 MiB at
most (counted in disk blocks). On 2026-12-21 the tracked tree took 32 MiB
and the training phases' wheels 34 MiB: over (``git ls-files -z | xargs -0
du -ck | tail -1``, ``du -sk .whl``). Of mujoco 3.17.0's 26.7 MB
wheel, 15.8 MB is ``mujoco/experimental/`` (the Studio GUI, Dear ImGui and
ImPlot), which neither mujoco.mjx, brax nor mjx_loco imports; without it
the wheel is 10.9 MB.

    python benchmarks/slim_wheel.py WHEEL OUT_WHEEL [--drop mujoco/experimental/]

Playground 0.2.0's 8.0 MB wheel holds the same 1.6 MB ``rocky_texture.png``
four times, for Go1, G1, T1 and the Berkeley humanoid; the peer phases use
Go1 alone, so the other three can go (``PLAYGROUND_DROP``; 3.2 MB left).

A ``--drop`` entry ending in '/' is a folder, any other a file (the whole
member name). The RECORD keeps every entry but the dropped ones (pip
rewrites it on install anyway), so ``pip install --no-deps OUT_WHEEL``
installs the rest unchanged. An entry that matches nothing is an error: a
renamed folder or file must not pass silently.
"""

from __future__ import annotations

import argparse
import sys
import zipfile

DEFAULT_DROP = ("mujoco/experimental/",)
PLAYGROUND_DROP = tuple(f"mujoco_playground/_src/locomotion/{robot}/xmls/assets/rocky_texture.png"
                        for robot in ("g1", "t1", "berkeley_humanoid"))


def _matches(entry: str, name: str) -> bool:
  return name.startswith(entry) if entry.endswith("/") else name == entry


def slim_wheel(src: str, dst: str, drop: tuple = DEFAULT_DROP) -> dict:
  """Copy the wheel ``src`` to ``dst`` without the members ``drop`` names
  (folders ending in '/', or whole member names); returns {"kept": n,
  "dropped": n, "dropped_bytes": compressed bytes}."""
  if not drop or any(not isinstance(p, str) or not p.strip("/") for p in drop):
    raise ValueError(f"drop={drop!r} is invalid: accepted are folders ending in '/' or "
                     "member names, none empty")
  if src == dst:
    raise ValueError(f"dst={dst!r} is invalid: accepted is a path other than src")
  hits = dict.fromkeys(drop, 0)
  kept = dropped = dropped_bytes = 0
  with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
    for info in zin.infolist():
      prefix = next((p for p in drop if _matches(p, info.filename)), None)
      if prefix is not None:
        hits[prefix] += 1
        dropped += 1
        dropped_bytes += info.compress_size
        continue
      data = zin.read(info)
      if info.filename.endswith(".dist-info/RECORD"):
        lines = [l for l in data.decode().splitlines()
                 if not any(_matches(p, l.split(",")[0]) for p in drop)]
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
                 help=f"a folder (ending in '/') or a member to leave out (repeatable; "
                      f"default {', '.join(DEFAULT_DROP)})")
  p.add_argument("--playground", action="store_true",
                 help="leave out Playground's three copies of rocky_texture.png that the Go1 "
                      "envs do not read (PLAYGROUND_DROP) instead of the default")
  args = p.parse_args(argv)
  try:
    drop = tuple(args.drop or ()) + (PLAYGROUND_DROP if args.playground else ())
    out = slim_wheel(args.wheel, args.out, drop or DEFAULT_DROP)
  except ValueError as e:
    print(e, file=sys.stderr)
    return 2
  print(f"{args.out}: kept {out['kept']} members, dropped {out['dropped']} "
        f"({out['dropped_bytes'] / 1e6:.1f} MB compressed)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
