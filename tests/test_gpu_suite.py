"""The GPU benchmark script runs end to end at toy size on CPU (CI smoke test)."""

import json
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))

import gpu_suite  # noqa: E402


def test_gpu_suite_quick_physics(tmp_path):
  out = tmp_path / "suite.json"
  # two of the four rows (each compiles its own physics): the preset swap
  # and the extra shin geoms; the others are config values of the same code
  report = gpu_suite.main(["--quick", "--sections", "physics", "--sizes", "2", "--physics",
                           "fast,paper+shin_collision", "--out", str(out)])
  rows = report["physics"]
  assert {r["label"] for r in rows} == {"fast", "paper+shin_collision"}
  for r in rows:
    assert r["finite"] and r["physics_steps_per_s"] > 0 and r["num_envs"] == 2
  assert json.loads(out.read_text())["physics"] == rows


def test_sizes_reach_the_env_section(monkeypatch):
  """``--sizes`` is passed to the env section; without it the section keeps its own default."""
  import types
  seen = []
  fake = types.ModuleType("gpu_env")
  fake.run = lambda report, quick, sizes=None: seen.append(sizes)
  monkeypatch.setitem(sys.modules, "gpu_env", fake)
  gpu_suite.main(["--quick", "--sections", "env", "--sizes", "3,5"])
  gpu_suite.main(["--quick", "--sections", "env"])
  assert seen == [[3, 5], None]


def test_gpu_env_rejects_unknown_variants():
  import gpu_env
  from mjx_loco import env as E
  with pytest.raises(ValueError, match="variants"):
    gpu_env.measure(E.env_preset("tiny"), 2, 1, 10, variants=("plain", "fast"))
  with pytest.raises(ValueError, match="variants"):
    gpu_env.measure(E.env_preset("tiny"), 2, 1, 10, variants=())
  with pytest.raises(ValueError, match="variants"):  # run: before any size is tried
    gpu_env.run({}, True, sizes=[2], variants=("resets", "fast"))


def test_compile_time_rejects_unknown_pieces():
  import compile_time
  with pytest.raises(ValueError, match="pieces"):
    compile_time.measure("tiny", 2, pieces=("reset", "train"))
