"""experiments/action_stats.py: the TG parameters a policy's actions decode to."""

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import action_stats, tables
from mjx_loco import pmtg, rollout, train

PC = pmtg.PMTGConfig(steering=0.5)
TROT = pmtg.make_tg_params(PC, **pmtg.OPEN_LOOP_PARAMS)
OFFSET = np.asarray(pmtg.tg_action(PC, TROT), np.float32)


def _actions(params, residuals=None, n=6):
  """Policy-side actions (env-side minus the offset) for ``params``, n copies."""
  full = np.asarray(pmtg.tg_action(PC, params, residuals), np.float32)
  return np.broadcast_to(full - OFFSET, (n,) + full.shape[-1:])


def test_decoded_stats_read_back_the_tg_parameters_and_residuals():
  # the policy outputting 0 IS the open-loop trot (the env adds the offset)
  got = action_stats.decoded_stats(PC, np.zeros((4, 3, OFFSET.size)), OFFSET)
  for name, value in pmtg.OPEN_LOOP_PARAMS.items():
    assert got[name]["mean"] == pytest.approx(value, abs=1e-3) and got[name]["std"] < 1e-4
  assert got["steer"]["mean"] == pytest.approx(0.0, abs=1e-4)
  assert got["residual_abs_mean_rad"] == pytest.approx(0.0, abs=1e-4)
  # a slower, weaker gait turning right, with residuals of +-0.1 rad
  slow = pmtg.make_tg_params(PC, frequency=2.5, intensity=0.1, walking_height=0.3,
                             swing_stance_ratio=2.0, steer=-0.8)
  residuals = np.tile([0.1, -0.1], 6)
  half = np.concatenate([_actions(slow, residuals), np.zeros((6, OFFSET.size))])
  got = action_stats.decoded_stats(PC, half, OFFSET)
  assert got["frequency"]["mean"] == pytest.approx((2.5 + 3.0) / 2, abs=1e-3)
  assert got["frequency"]["std"] == pytest.approx(0.25, abs=1e-3)
  assert got["frequency"]["p05"] == pytest.approx(2.5, abs=1e-3)
  assert got["frequency"]["p95"] == pytest.approx(3.0, abs=1e-3)
  assert got["steer"]["mean"] == pytest.approx(-0.4, abs=1e-3)
  assert got["residual_abs_mean_rad"] == pytest.approx(0.05, abs=1e-4)
  # without the steer entry there is no steer to report
  plain = pmtg.PMTGConfig()
  assert "steer" not in action_stats.decoded_stats(plain, np.zeros((2, 16)), np.zeros(16))


@pytest.fixture
def fake_run(monkeypatch):
  """A PMTG run whose rollout hands back, per mode, what its policy acts."""
  seen = []

  def policy(params, obs, key, deterministic=False):
    seen.append(deterministic)
    return jnp.zeros((2, OFFSET.size)) + (0.0 if deterministic else 0.3)

  env = types.SimpleNamespace(config=types.SimpleNamespace(pmtg=PC), action_offset=OFFSET)
  run = types.SimpleNamespace(cfg=types.SimpleNamespace(seed=0), policy=policy, env=env)
  monkeypatch.setattr(train, "load_policy", lambda run_dir: (run, None))
  monkeypatch.setattr(tables, "run_env_at", lambda run, physics: run.env)

  def fake_rollout(env, pol, params, key, num_envs, num_steps, record, deterministic):
    assert record == ("action",) and pol is policy  # the run's own policy object
    a = np.asarray(pol(params, None, key, deterministic=deterministic))
    return types.SimpleNamespace(record={"action": np.broadcast_to(a, (num_steps,) + a.shape)})

  monkeypatch.setattr(rollout, "rollout", fake_rollout)
  return run, seen


def test_measure_runs_the_mean_and_the_sampled_policy(fake_run, tmp_path):
  _, seen = fake_run
  got = action_stats.main([str(tmp_path), "--envs", "2", "--steps", "3",
                           "--out", str(tmp_path / "a.json")])
  assert seen == [True, False]                  # mean first, then sampled
  assert got["mean"]["frequency"]["mean"] == pytest.approx(3.0, abs=1e-3)
  shifted = action_stats.decoded_stats(PC, np.full((1, OFFSET.size), 0.3), OFFSET)
  for name in list(pmtg.TG_PARAM_NAMES) + ["steer"]:     # the sampled actions, decoded
    assert got["sampled"][name]["mean"] == pytest.approx(shifted[name]["mean"], abs=1e-4)
  assert got["sampled"]["frequency"]["mean"] != pytest.approx(3.0, abs=1e-2)
  assert got["mean"]["samples"] == 6 and got["open_loop"]["frequency"] == 3.0
  written = json.loads((tmp_path / "a.json").read_text())
  assert written["result"]["sampled"]["steer"] == got["sampled"]["steer"]


def test_a_reactive_run_is_refused(fake_run, tmp_path):
  run, _ = fake_run
  run.env.config = types.SimpleNamespace(pmtg=pmtg.PMTGConfig(action_mode="reactive"))
  with pytest.raises(ValueError, match="accepted are PMTG runs"):
    action_stats.measure(str(tmp_path), 2, 3)


@pytest.mark.parametrize("argv, text", [
    (["/nonexistent/run"], "run_dir='/nonexistent/run'"),
    ([".", "--envs", "0"], "envs=0"),
    ([".", "--steps", "0"], "steps=0"),
])
def test_bad_flags_raise_before_anything_loads(argv, text):
  with pytest.raises(ValueError, match="invalid") as e:
    action_stats.main(argv)
  assert text in str(e.value)
