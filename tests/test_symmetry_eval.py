"""experiments/symmetry_eval.py: a trained policy's distance from mirror
symmetric, on the states it visits; bad flags fail before anything loads."""

import json
import os

import pytest

from experiments import symmetry_eval

RUN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "experiments", "results", "cpu_default_2026-12-14b")


@pytest.mark.parametrize("argv, text", [
    ([RUN_DIR, "--envs", "0"], "envs=0"),
    ([RUN_DIR, "--steps", "-1"], "steps=-1"),
])
def test_bad_flags_raise_before_anything_loads(argv, text, no_training):
  with pytest.raises(ValueError, match="invalid") as e:
    symmetry_eval.main(argv)
  assert text in str(e.value)


def test_a_policy_trained_without_the_loss_is_measurably_asymmetric(tmp_path):
  out = tmp_path / "s.json"
  assert symmetry_eval.main([RUN_DIR, "--envs", "2", "--steps", "25", "--out", str(out)]) == 0
  report = json.loads(out.read_text())
  assert report["script"]["revision"]
  (row,) = report["runs"]
  assert row["symmetry_cost"] == 0.0 and row["states"] == 50
  assert set(row["error_by_part"]) == {"tg_params", "residuals"}   # no steer entry
  assert row["error"] == pytest.approx(sum(row["error_by_part"].values()), rel=1e-9)
  # trained without the loss, the policy is not its own mirror image
  assert row["error"] > 1e-4 and 0.0 < row["action_rms"] < 2.0
