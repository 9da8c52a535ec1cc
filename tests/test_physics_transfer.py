"""experiments/physics_transfer.py: one trained run evaluated at two physics
rates, same tasks; bad flags fail before anything compiles."""

import json
import os

import numpy as np
import pytest

from experiments import physics_transfer

RUN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "experiments", "results", "cpu_default_2026-12-14b")


@pytest.mark.parametrize("argv, text", [
    (["--physics", "warp"], "physics='warp'"),
    (["--physics", "fast,fast"], "physics='fast,fast'"),
    (["--envs-per-family", "0"], "envs_per_family=0"),
    (["--preset", "cpu"], "exactly one of a run directory and --preset"),
])
def test_bad_flags_raise_before_anything_runs(argv, text, no_training):
  with pytest.raises(ValueError, match="invalid") as e:
    physics_transfer.main([RUN_DIR] + argv)
  assert text in str(e.value)


def test_two_rates_in_one_report(tmp_path):
  """Both rates evaluated and labelled; only the first is the run's own.
  (That the own row reproduces the run's eval.json is shown by the full
  command in README, too long for a test.)"""
  out = tmp_path / "t.json"
  report = physics_transfer.main([RUN_DIR, "--physics", "fast,paper", "--envs-per-family", "2",
                                  "--max-steps", "30", "--no-baseline", "--out", str(out)])
  rows = report["rows"]
  assert rows["fast"]["own"] and not rows["paper"]["own"]   # the CPU run trained at 500 Hz
  assert rows["fast"]["physics"]["physics_dt"] == 0.002
  assert rows["paper"]["physics"]["physics_dt"] == 0.001
  assert rows["paper"]["physics"]["action_repeat"] == 10
  assert rows["fast"]["wall_s"] > 0 and rows["paper"]["wall_s"] > 0
  for r in rows.values():
    assert r["policy"]["all"]["n"] == 2 and "open_loop_tg" not in r
    assert np.isfinite(r["policy"]["all"]["tcr_mean"])
    # the same episodes by target bearing: every episode in one bin
    by = r["policy_by_bearing"]
    assert by["all"]["n"] == 2 and sum(v["n"] for g, v in by.items() if g != "all") == 2
  on_disk = json.loads(out.read_text())
  assert on_disk["stamp"]["revision"] and on_disk["rows"].keys() == rows.keys()


def test_preset_mode_runs_the_tg_alone(no_training):
  # no_training: no run is loaded in --preset mode
  with pytest.raises(ValueError, match="preset='tpu' is invalid"):
    physics_transfer.main(["--preset", "tpu"])
  with pytest.raises(ValueError, match="exactly one"):
    physics_transfer.main([])
  report = physics_transfer.main(["--preset", "cpu", "--physics", "fast", "--envs-per-family",
                                  "1", "--max-steps", "5"])
  row = report["rows"]["fast"]
  assert row["own"] and "policy" not in row and row["open_loop_tg"]["all"]["n"] == 1
  assert row["open_loop_tg_by_bearing"]["all"]["n"] == 1


def test_stochastic_samples_the_policy_on_the_same_tasks(monkeypatch, tmp_path):
  """--stochastic reaches rollout.evaluate as deterministic=False for the
  policy (the TG keeps its own call), with the same key and episode count,
  and the report says so. The evaluation is faked: a real sampled one would
  be one more compile; the flag's effect on the policy is Brax's own."""
  from mjx_loco import rollout
  calls = []

  class Fake:
    table = {"all": {"tcr_mean": 0.5, "tcr_std": 0.1, "success_mean": 0.0, "fall_rate": 0.0,
                     "n": 2, **{f"fall_{c}_rate": 0.0 for c in rollout.FALL_CAUSES}}}

    def by_bearing(self):
      return {"all": dict(self.table["all"])}

  def fake_evaluate(env, policy, params, key, envs_per_family=16, deterministic=True, **kw):
    calls.append(dict(key=tuple(int(k) for k in key), n=envs_per_family,
                      deterministic=deterministic))
    return Fake()

  monkeypatch.setattr(rollout, "evaluate", fake_evaluate)
  report = physics_transfer.main([RUN_DIR, "--physics", "fast", "--envs-per-family", "2",
                                  "--stochastic", "--out", str(tmp_path / "s.json")])
  policy_call, tg_call = calls
  assert policy_call["deterministic"] is False and tg_call["deterministic"] is True
  assert policy_call["key"] == tg_call["key"] and policy_call["n"] == tg_call["n"] == 2
  assert report["rows"]["fast"]["policy_actions"] == "sampled"
  assert "--stochastic" in json.loads((tmp_path / "s.json").read_text())["stamp"]["argv"]
  with pytest.raises(ValueError, match="stochastic=True is invalid with --preset"):
    physics_transfer.main(["--preset", "cpu", "--stochastic"])
