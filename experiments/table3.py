"""Table III of Escontrela et al. 2020: the multi-task visual-locomotion
policy vs its ablations, zero-shot tcr on the 8 held-out scenes.

    python experiments/table3.py                      # GPU: 4 rows x 3 seeds, 200 episodes per scene
    python experiments/table3.py --smoke              # toy scale on CPU (minutes; not results)

Rows (--rows): full (multi-task visual locomotion: PMTG and LiDAR, the
preset's task mix), reactive (no PMTG: the policy outputs joint targets
around the standing pose), blind (no LiDAR input), sequential (multi-task
training one family at a time instead of a fresh random family per
episode). The full row's runs are Table II's multi-task runs (run
directory ``full_seed<k>`` in the shared --runs-dir).

Besides the tcr table, table.md reports the action smoothness of every row
-- the env's per-episode ``mean_abs_action_change``: the mean over steps and
the 12 joints of |a_t - a_{t-1}| in rad, a_t the joint targets after the TG
-- and, with both full and reactive rows, the PMTG-vs-reactive tcr
improvement 100 (tcr_full - tcr_reactive) / tcr_reactive per scene and its
range over the scenes (the paper: "PMTG 28%-218% better than reactive").

Everything else is ``experiments/tables.py``'s (read its doc). GPU results:
not produced yet.
"""

from __future__ import annotations

import os
import sys
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import tables  # noqa: E402

TABLE = "table3"
TITLE = "Table III: ablations of the multi-task visual-locomotion policy, zero-shot tcr"


def rows() -> dict:
  return {"full": tables.Row("full (PMTG + LiDAR, multi-task)", "full"),
          "reactive": tables.Row("no PMTG (reactive)", "reactive"),
          "blind": tables.Row("no LiDAR (blind)", "blind"),
          "sequential": tables.Row("sequential multi-task", "sequential")}


def _pct(v) -> str:
  return "undefined (reactive tcr 0)" if v is None else f"{v:+.0f}%"


def smoothness_markdown(exp, results) -> str:
  """Action smoothness per row and, with full and reactive, the PMTG gain."""
  rs = results["rows"]
  names = [v["name"] for v in rs.values()]
  smooth = [v["summary"]["mean_abs_action_change"] for v in rs.values()]
  out = ["## Action smoothness", "",
         "Mean over each episode's steps and the 12 joints of |a_t - a_{t-1}| (rad; a_t the "
         "joint targets), averaged like tcr (mean over seeds of per-seed means ± their std). "
         "Lower is smoother; bold: the smoothest of each column.", "",
         tables.markdown_table(names, smooth, digits=4, higher_is_better=False)]
  full, reactive = rs.get("full"), rs.get("reactive")
  if full is not None and reactive is not None:
    imp = tables.improvement_range(full["summary"]["tcr"], reactive["summary"]["tcr"])
    f_da = full["summary"]["mean_abs_action_change"]["mean"]["mean"]
    r_da = reactive["summary"]["mean_abs_action_change"]["mean"]["mean"]
    ratio = f_da / r_da if r_da > 0 else None
    lines = ["", "## PMTG vs reactive", "",
             "tcr improvement 100 (full - reactive) / reactive, per scene: " +
             ", ".join(f"{s} {_pct(imp['per_scene'][s])}" for s in tables.SCENES) + "; all "
             f"scenes pooled: {_pct(imp['mean_column'])}."]
    if imp["min"] is not None:
      lines.append(f"Range over the scenes where it is defined: {imp['min']:+.0f}% to "
                   f"{imp['max']:+.0f}% (the paper: +28% to +218%).")
    if ratio is not None:
      lines.append(f"Action change, full / reactive (all scenes): {ratio:.3f}.")
    out += lines
    results["pmtg_vs_reactive"] = dict(imp, action_change_ratio=ratio)
  return "\n".join(out)


def make_parser():
  return tables.make_parser("python experiments/table3.py", __doc__, tuple(rows()), TABLE)


def main(argv: Optional[Sequence[str]] = None) -> dict:
  argv = list(sys.argv[1:] if argv is None else argv)
  args = make_parser().parse_args(argv)
  exp = tables.config_from_args(args, TABLE, rows())
  return tables.run_experiment(exp, argv, verbose=not args.quiet, title=TITLE,
                               extra_markdown=smoothness_markdown)


if __name__ == "__main__":
  main()
