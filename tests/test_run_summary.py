"""experiments/run_summary.py: the figures RESULTS.md quotes from a run's metrics."""

import os

import pytest

from experiments import run_summary

GPU_RUN = os.path.join(os.path.dirname(os.path.dirname(__file__)),
                       "experiments", "results", "gpu_fast_2026-12-14")
RESUMED_GPU_RUN = os.path.join(os.path.dirname(GPU_RUN), "gpu_fast_2026-12-20_0a2ce1f")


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


def test_a_resumed_run_adds_up_its_calls():
  # call 1: iterations 1-3; call 2 (--resume) restarts the loop clock at 4
  lines = [_line(1, 100, 10.0, 1.0), _line(2, 200, 11.0, 100.0), _line(3, 300, 12.0, 100.0),
           _line(4, 400, 2.0, 2.0), _line(5, 500, 2.5, 200.0)]
  lines[0]["first_iteration_includes_compile_s"] = 20.0
  lines[3]["first_iteration_includes_compile_s"] = 5.0
  s = run_summary.summarize(lines, window=2)
  assert [c["iterations"] for c in s["calls"]] == [[1, 3], [4, 5]]
  assert s["loop_wall_s"] == pytest.approx(14.5)
  # the compiling first iteration of each call is left out of the rates
  assert (s["steps_per_s_min"], s["steps_per_s_max"]) == (100.0, 200.0)
  assert s["steps_per_s_after_first"] == pytest.approx(300 / 2.5)
  assert [c["first_iteration_includes_compile_s"] for c in s["calls"]] == [20.0, 5.0]
  assert s["calls"][1]["steps_per_s_after_first"] == pytest.approx(200.0)
  # without the compile field, the clock going back still marks the call
  for l in lines:
    l.pop("first_iteration_includes_compile_s", None)
  assert [len(c) for c in run_summary.split_calls(lines)] == [3, 2]
  assert "calls" not in run_summary.summarize(lines[:3])


def test_committed_resumed_gpu_run_gives_the_quoted_figures():
  s = run_summary.main([RESUMED_GPU_RUN])
  assert (s["iterations"], s["env_steps"]) == (1708, 139_919_360)
  assert [c["iterations"] for c in s["calls"]] == [[1, 897], [898, 1708]]
  assert s["loop_wall_s"] == pytest.approx(600.33)
  assert round(s["steps_per_s_median"]) == 308_899
  assert round(s["steps_per_s_after_first"]) == 270_336
  assert s["last_30"]["tcr"] == pytest.approx(0.499, abs=6e-4)


def test_bins_give_the_rates_per_span_of_env_steps():
  lines = [_line(1, 100, 10.0, 1.0), _line(2, 200, 11.0, 100.0, 1, 0.2, 1.0, 0.0),
           _line(3, 300, 13.0, 50.0, 3, 0.6, 0.0, 1.0), _line(4, 650, 14.0, 70.0, 2, 0.9, 0.0, 1.0)]
  bins = run_summary.by_env_steps(lines, 250)
  assert [b["env_steps"] for b in bins] == [[0, 250], [250, 500], [500, 750]]
  assert [b["iterations"] for b in bins] == [[1, 2], [3, 3], [4, 4]]
  # the compiling first iteration (1.0 steps/s) is not in the median
  assert bins[0]["tcr"] == 0.2 and bins[0]["episodes"] == 1 and bins[0]["steps_per_s_median"] == 100.0
  assert (bins[1]["tcr"], bins[1]["fall"], bins[1]["success"]) == (0.6, 0.0, 1.0)
  # a span whose iterations finished no episode has no rates
  assert run_summary.by_env_steps(lines[:1], 250)[0]["tcr"] is None
  assert run_summary.by_env_steps(lines[:1], 250)[0]["steps_per_s_median"] is None
  # a resumed call's first iteration is left out too
  resumed = lines[:3] + [dict(_line(4, 400, 2.0, 3.0), first_iteration_includes_compile_s=5.0),
                         _line(5, 450, 2.5, 90.0)]
  assert run_summary.by_env_steps(resumed, 250)[1]["steps_per_s_median"] == 70.0
  s = run_summary.main([RESUMED_GPU_RUN, "--bins", "10000000"])
  assert len(s["bins"]) == 14 and s["bins"][0]["env_steps"] == [0, 10_000_000]
  assert sum(b["episodes"] for b in s["bins"]) == sum(
      l.get("episodes") or 0 for l in run_summary.read_metrics(RESUMED_GPU_RUN))
  with pytest.raises(ValueError, match="bin_steps=0"):
    run_summary.by_env_steps(lines, 0)
  # an iteration that ends on a span's last step belongs to that span: the
  # CPU preset's 256-step iterations end on every 20,480-step boundary, and
  # the final one must not open a span of its own past the run's end
  edge = [_line(1, 250, 10.0, 1.0), _line(2, 500, 11.0, 100.0, 1, 0.4, 0.0, 0.0),
          _line(3, 750, 12.0, 100.0, 1, 0.8, 0.0, 1.0)]
  ebins = run_summary.by_env_steps(edge, 250)
  assert [b["iterations"] for b in ebins] == [[1, 1], [2, 2], [3, 3]]
  assert ebins[-1]["env_steps"] == [500, 750] and ebins[-1]["tcr"] == 0.8
  # lines without the gradient metrics (older runs) give none; with them,
  # each span holds their mean over its iterations
  assert "grad_norm" not in bins[0]
  graded = [dict(l, grad_norm=g, grad_clipped=c) for l, g, c in zip(lines, (2.0, 4.0, 9.0, 1.0),
                                                                      (1.0, 0.0, 1.0, 0.5))]
  gbins = run_summary.by_env_steps(graded, 250)
  assert [b["grad_norm"] for b in gbins] == [3.0, 9.0, 1.0]
  assert [b["grad_clipped"] for b in gbins] == [0.5, 1.0, 0.5] and "grad_norm_value" not in gbins[0]
  # the action statistics and the policy's std, likewise
  acted = [dict(l, tg_intensity=i, policy_dist_mean_std=0.1 * k)
           for k, (l, i) in enumerate(zip(lines, (0.3, 0.1, 0.2, 0.05)), start=1)]
  abins = run_summary.by_env_steps(acted, 250)
  assert [b["tg_intensity"] for b in abins] == [0.2, 0.2, 0.05]
  assert [b["policy_dist_mean_std"] for b in abins] == [0.15, 0.3, 0.4]
  assert "tg_intensity_sampled" not in abins[0] and "tg_intensity" not in bins[0]
  # the episodes' difficulty (a curriculum's level), episode-weighted, where logged
  assert "difficulty" not in bins[1]
  leveled = [dict(l, **{"episode/difficulty": d}) for l, d in zip(lines, (None, 0.0, 0.4, 1.0))]
  dbins = run_summary.by_env_steps(leveled, 250)
  assert [b["difficulty"] for b in dbins] == [0.0, 0.4, 1.0]
  assert run_summary.by_env_steps(lines[:1] + leveled[1:2], 1000)[0]["difficulty"] == 0.0


def test_bad_input_raises():
  with pytest.raises(ValueError, match="lines"):
    run_summary.summarize([])
  with pytest.raises(ValueError, match="window"):
    run_summary.summarize([_line(1, 1, 1.0, 1.0)], window=0)
  with pytest.raises(ValueError, match="run_dir"):
    run_summary.main(["/nonexistent"])
