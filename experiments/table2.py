"""Table II of Escontrela et al. 2020: single-terrain policies vs the
multi-task policy, zero-shot tcr on the 8 held-out scenes.

    python experiments/table2.py                      # GPU: 6 rows x 3 seeds, 200 episodes per scene
    python experiments/table2.py --smoke              # toy scale on CPU (minutes; not results)
    python experiments/table2.py --rows flat,multi --seeds 0 --minutes 8   # one device command's worth

Rows. The paper's Table II trains single-terrain policies on its five
training terrains: flat, rugged, holes, obstacles and stairs. Ours are the
families flat, rugged, holes, obstacles and stairs_up (``variant=
'single_family'``, ``families=(NAME,)``; stairs_up is our stairs family
that climbs; stairs_down, its mirror, is not a row), plus the multi-task
policy: ``variant='full'`` on the preset's default task mix (gpu: the
paper's mix of every family; cpu: the cpu preset's flat tasks only, so at
that preset the multi-task row is a flat-terrain policy too).

Row keys (--rows): flat, rugged, holes, obstacles, stairs_up, multi. The
multi row's runs are Table III's "full" runs (run directory ``full_seed<k>``
in the shared --runs-dir): trained once, used by both tables.

Everything else -- training, reuse and resume of run directories, the
evaluation on the held-out scenes, aggregation over seeds and the outputs
(table.md, heatmap.png, results.json) -- is ``experiments/tables.py``'s
(read its doc). GPU results: not produced yet.
"""

from __future__ import annotations

import os
import sys
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import tables  # noqa: E402

TABLE = "table2"
TITLE = "Table II: single-terrain vs multi-task policies, zero-shot tcr on held-out scenes"
# The paper's five training terrains, in our families.
PAPER_TERRAINS = ("flat", "rugged", "holes", "obstacles", "stairs_up")


def rows() -> dict:
  out = {f: tables.Row(f"{f} only", "single_family", (f,)) for f in PAPER_TERRAINS}
  out["multi"] = tables.Row("multi-task (ours)", "full")
  return out


def make_parser():
  return tables.make_parser("python experiments/table2.py", __doc__, tuple(rows()), TABLE)


def main(argv: Optional[Sequence[str]] = None) -> dict:
  argv = list(sys.argv[1:] if argv is None else argv)
  args = make_parser().parse_args(argv)
  exp = tables.config_from_args(args, TABLE, rows())
  return tables.run_experiment(exp, argv, verbose=not args.quiet, title=TITLE)


if __name__ == "__main__":
  main()
