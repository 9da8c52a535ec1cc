"""experiments/plot_runs.py: several runs' spans in one figure."""

import json
import os

import pytest

from experiments import plot_runs


def _write_run(path, intensities, falls):
  os.makedirs(path)
  with open(os.path.join(path, "metrics.jsonl"), "w") as f:
    for i, (intensity, fall) in enumerate(zip(intensities, falls), start=1):
      line = {"iteration": i, "env_steps": 100 * i, "wall_s": float(i), "steps_per_s": 10.0,
              "episodes": 2.0, "episode/tcr": 0.5, "episode/fall": fall,
              "episode/success": 0.0}
      if intensity is not None:
        line.update(tg_intensity=intensity, residual_abs=0.01 * i)
      f.write(json.dumps(line) + "\n")


def test_each_run_gets_its_spans_and_the_figure_is_written(tmp_path):
  a, b = str(tmp_path / "a"), str(tmp_path / "b")
  _write_run(a, (0.3, 0.3, 0.2, 0.1), (0.0, 1.0, 0.5, 0.5))
  _write_run(b, (None,) * 4, (0.0,) * 4)  # a run from before the action statistics
  out = str(tmp_path / "runs.png")
  data = plot_runs.main([a, b, "--bins", "200", "--out", out, "--labels", "kept,older"])
  assert os.path.getsize(out) > 1000
  assert data["kept"]["tg_intensity"] == [(200, 0.3), (400, 0.15)]
  assert data["kept"]["fall"] == [(200, 0.5), (400, 0.5)]
  assert data["older"]["tg_intensity"] == [] and len(data["older"]["tcr"]) == 2
  assert list(plot_runs.main([a, "--out", out]).keys()) == ["a"]  # labels: directory names
  with pytest.raises(ValueError, match="labels=\\['x'\\] is invalid"):
    plot_runs.plot([a, b], 200, out, labels=["x"])
