"""Several training runs side by side, by span of env steps, in one figure.

    python experiments/plot_runs.py RUN_DIR [RUN_DIR ...] --bins 61440 --out runs.png

For each run (a directory with ``metrics.jsonl``) the spans of
``run_summary.by_env_steps``: the training episodes' tcr and fall rate
(episode-weighted), and, where the metrics hold them, the TG intensity its
mean actions ask for and the mean |residual| (``ppo.action_statistics``).
One line per run, labelled by its directory's name (``--labels`` to
rename). Why: one run's ``curve.png`` shows its own iterations; whether a
setting keeps the trot or delays a collapse shows only beside another run.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import run_summary  # noqa: E402

PANELS = (("tcr", "training episodes' tcr"), ("fall", "training episodes' fall rate"),
          ("tg_intensity", "TG intensity (mean action)"),
          ("residual_abs", "mean |residual|, rad (mean action)"))


def series(run_dir: str, bin_steps: int) -> dict:
  """{panel key: [(span end in env steps, value), ...]} of one run; a key the
  metrics do not hold gets an empty list."""
  bins = run_summary.by_env_steps(run_summary.read_metrics(run_dir), bin_steps)
  return {key: [(b["env_steps"][1], b[key]) for b in bins if b.get(key) is not None]
          for key, _ in PANELS}


def plot(run_dirs: Sequence[str], bin_steps: int, out: str,
         labels: Optional[Sequence[str]] = None) -> dict:
  """Writes the figure to ``out``; returns {label: series}."""
  if labels is not None and len(labels) != len(run_dirs):
    raise ValueError(f"labels={list(labels)!r} is invalid: accepted is one label per run "
                     f"({len(run_dirs)})")
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  labels = list(labels) if labels is not None else [os.path.basename(os.path.normpath(d))
                                                    for d in run_dirs]
  data = {label: series(d, bin_steps) for label, d in zip(labels, run_dirs)}
  fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.4))
  for ax, (key, title) in zip(axes, PANELS):
    for label, s in data.items():
      if s[key]:
        ax.plot(*zip(*s[key]), marker="o", ms=3, lw=1.5, label=label)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("env steps")
    ax.grid(alpha=0.3)
  axes[0].legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(out, dpi=80)
  plt.close(fig)
  return data


def main(argv: Optional[Sequence[str]] = None) -> dict:
  p = argparse.ArgumentParser(prog="python experiments/plot_runs.py", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dirs", nargs="+", help="training runs' output directories")
  p.add_argument("--bins", type=int, default=61440,
                 help="span of env steps per point (default 61440: 240 iterations of the "
                      "CPU preset)")
  p.add_argument("--labels", default=None, help="comma-separated labels, one per run")
  p.add_argument("--out", default="runs.png", help="the figure's path (PNG)")
  args = p.parse_args(argv)
  labels = args.labels.split(",") if args.labels else None
  data = plot(args.run_dirs, args.bins, args.out, labels)
  spans = ", ".join(f"{label} ({len(s['tcr'])} spans)" for label, s in data.items())
  print(f"wrote {args.out}: {spans}")
  return data


if __name__ == "__main__":
  main()
