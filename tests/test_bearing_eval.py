"""experiments/bearing_eval.py: a trained run's episodes by target bearing;
bad flags fail before anything loads."""

import json
import os

import numpy as np
import pytest

from experiments import bearing_eval

RUN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "experiments", "results", "cpu_default_2026-12-14b")


@pytest.mark.parametrize("argv, text", [
    ([RUN_DIR, "--families", "lava"], "families='lava'"),
    ([RUN_DIR, "--envs-per-family", "0"], "envs_per_family=0"),
    (["/nonexistent/run"], "run_dir='/nonexistent/run'"),
])
def test_bad_flags_raise_before_anything_loads(argv, text, no_training):
  with pytest.raises(ValueError, match="invalid") as e:
    bearing_eval.main(argv)
  assert text in str(e.value)


def test_episodes_carry_their_tasks_bearing_and_group_by_it(tmp_path):
  # 2 episodes of 30 steps at the run's physics: the evaluation program
  # tests/test_physics_transfer.py::test_two_rates_in_one_report compiles for
  # its "fast" row, so whichever module runs second loads it from the
  # persistent compilation cache
  out = tmp_path / "b.json"
  report = bearing_eval.main([RUN_DIR, "--envs-per-family", "2", "--max-steps", "30",
                              "--no-baseline", "--out", str(out)])
  row = report["rows"]["policy"]
  assert "open_loop_tg" not in report["rows"]
  eps = row["episodes"]
  assert len(eps) == 2 and all(e["family"] == "flat" for e in eps)
  assert all(e["d0"] > 0 for e in eps)   # the task's d_0, from the evaluation itself
  # the CPU preset draws targets within +-60 degrees of the start heading
  bearings = np.array([e["bearing_deg"] for e in eps])
  assert np.all(np.abs(bearings) <= 60.0)
  by = row["by_bearing"]
  assert set(by) - {"all"} <= {"ahead_left", "ahead_right"}
  assert sum(r["n"] for g, r in by.items() if g != "all") == 2
  for g, r in by.items():
    if g != "all":
      left = g.endswith("left")
      mine = [e["tcr"] for e in eps if (e["bearing_deg"] >= 0) == left]
      assert r["tcr_mean"] == pytest.approx(np.mean(mine), abs=1e-6)
  assert json.loads(out.read_text())["stamp"]["revision"]
