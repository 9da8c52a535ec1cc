"""experiments/run_summary.py: the figures RESULTS.md quotes from a run's metrics."""

import os

import pytest

from experiments import run_summary

GPU_RUN = os.path.join(os.path.dirname(os.path.dirname(__file__)),
                       "experiments", "results", "gpu_fast_2026-12-14")


def _line(it, steps, wall, sps, eps=0.0, tcr=None, fall=None, success=None):
  return {"iteration": it, "env_steps": steps, "wall_s": wall, "steps_per_s": sps,
          "episodes": eps, "episode/tcr": tcr, "episode/fall": fall, "episode/success": success}


def test_rates_and_episode_weighted_ends():
  lines = [_line(1, 100, 10.0, 1.0), _line(2, 200, 11.0, 100.0, 1, 0.2, 1.0, 0.0),
           _line(3, 300, 13.0, 50.0, 3, 0.6, 0.0, 1.0)]
  s = run_summary.summarize(lines, window=2)
  assert (s["iterations"], s["env_steps"], s["first_iteration_wall_s"]) == (3, 300, 10.0)
  assert (s["steps_per_s_median"], s["steps_per_s_min"], s["steps_per_s_max"]) == (75.0, 50.0, 100.0)
  assert s["steps_per_s_after_first"] == pytest.approx(200 / 3.0, abs=0.1)
  assert s["first_2"] == {"tcr": 0.2, "fall": 1.0, "success": 0.0, "episodes": 1}
  assert s["last_2"]["tcr"] == pytest.approx(0.5) and s["last_2"]["episodes"] == 4


def test_committed_gpu_run_gives_the_quoted_figures():
  s = run_summary.main([GPU_RUN])
  assert (s["iterations"], s["env_steps"]) == (335, 27_443_200)
  assert round(s["steps_per_s_median"]) == 298_245
  assert round(s["steps_per_s_after_first"]) == 259_054
  assert s["first_30"]["tcr"] == pytest.approx(0.039, abs=6e-4)
  assert s["last_30"]["tcr"] == pytest.approx(0.238, abs=6e-4)
  assert s["last_30"]["fall"] == pytest.approx(0.69, abs=6e-3)


def test_bad_input_raises():
  with pytest.raises(ValueError, match="lines"):
    run_summary.summarize([])
  with pytest.raises(ValueError, match="window"):
    run_summary.summarize([_line(1, 1, 1.0, 1.0)], window=0)
  with pytest.raises(ValueError, match="run_dir"):
    run_summary.main(["/nonexistent"])
