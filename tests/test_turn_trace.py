"""experiments/turn_trace.py: each environment's first episode, which way
it turned and how it ended; bad flags fail before anything loads."""

import json
import math
import os

import numpy as np
import pytest

from experiments import turn_trace

RUN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "experiments", "results", "cpu_default_2026-12-14b")


def _metrics(steps, envs, **final):
  """Episode metrics (steps, envs), zero but for {name: [(step, env), ...]}."""
  names = turn_trace.OUTCOMES + ("tcr", "fall_tilt", "fall_shin")
  out = {k: np.zeros((steps, envs)) for k in names}
  for name, cells in final.items():
    for t, e in cells:
      out[name][t, e] = 1.0
  return out


def test_first_episode_turn_side_outcome_and_tail():
  steps, envs = 8, 3
  done = np.zeros((steps, envs), bool)
  done[4, 0] = True   # env 0: a fall on step 4, then a second episode (ignored)
  done[6, 0] = True
  done[2, 1] = True   # env 1: a success on step 2
  # env 2 never ends: unfinished
  heading = np.zeros((steps, envs))
  yaw = np.zeros((steps, envs))
  roll = np.zeros((steps, envs))
  # env 0 starts with its target 90 deg to the right and turns LEFT (the long
  # way) through the +-pi wrap of the yaw, reaching |g_h| <= 30 deg on step 3
  heading[:, 0] = np.radians([-90, -120, -150, 20, 10, 0, 0, 0])
  yaw[:, 0] = np.radians([170, -170, -150, -120, -120, 0, 0, 0])
  roll[:, 0] = np.radians([0, 0, 0, 10, -70, 5, 5, 5])     # -70 at the fall, then a new episode
  # env 1: target 40 deg to the left, turns left 20 deg and is aligned at once
  heading[:, 1] = np.radians([40, 25, 20, 0, 0, 0, 0, 0])
  yaw[:, 1] = np.radians([0, 10, 20, 20, 20, 20, 20, 20])
  # env 2: target to the right, never turns
  heading[:, 2] = np.radians(-60)
  metrics = _metrics(steps, envs, fall=[(4, 0)], fall_tilt=[(4, 0)], success=[(2, 1)])
  rows = turn_trace.first_episodes(done, heading, yaw, roll, np.zeros_like(roll), metrics, 30.0)
  r0, r1, r2 = rows
  assert r0["heading0_deg"] == -90.0 and r0["turned_deg"] == pytest.approx(70.0)
  assert r0["short_way"] is False and r0["aligned_step"] == 3
  assert (r0["length"], r0["outcome"], r0["fall_tests"]) == (5, "fall", ["tilt"])
  assert r0["roll_deg"] == pytest.approx(70.0)   # the episode's own tail, not the next one's
  # mean |yaw rate| over the episode: 20, 20, 30, 0 deg per step at 100 Hz
  assert r0["yaw_rate_deg_s"] == pytest.approx(100 * 70 / 4)
  slow = turn_trace.first_episodes(done, heading, yaw, roll, np.zeros_like(roll), metrics, 30.0,
                                   policy_dt=0.02)[0]   # a 50 Hz policy: half the rate
  assert slow["yaw_rate_deg_s"] == pytest.approx(50 * 70 / 4)
  assert r1["short_way"] is True and r1["aligned_step"] == 1 and r1["turned_deg"] == 10.0
  assert (r1["length"], r1["outcome"]) == (3, "success")
  assert (r2["outcome"], r2["aligned_step"], r2["length"]) == ("unfinished", None, steps)
  assert r2["turned_deg"] == 0.0 and r2["short_way"] is False   # never turned: not the short way
  # a target inside the aligned cone from the start needs no turn
  ahead = turn_trace.first_episodes(done[:, 1:2], np.full((steps, 1), np.radians(-20.0)),
                                    yaw[:, 1:2], roll[:, 1:2], roll[:, 1:2],
                                    {k: v[:, 1:2] for k, v in metrics.items()}, 30.0)[0]
  assert ahead["aligned_step"] == 0 and ahead["short_way"] is None
  groups = turn_trace.group(rows + [ahead])
  assert groups["target_right_turned_long_way"] == dict(n=2, fall=1, success=0)
  assert groups["target_left_turned_short_way"] == dict(n=1, fall=0, success=1)
  assert groups["target_right_ahead"] == dict(n=1, fall=0, success=1)
  assert sum(g["n"] for g in groups.values()) == envs + 1
  b = turn_trace.bands(rows + [ahead])
  assert sum(v["n"] for v in b.values()) == envs + 1
  # env 0 (-90 deg: beyond) and env 2 (-60: within) start to the right
  assert (b["right_beyond_90"]["n"], b["right_beyond_90"]["fall"]) == (1, 1)
  assert b["right_beyond_90"]["fall_roll_deg"] == [pytest.approx(70.0)] * 2
  assert b["right_beyond_90"]["max_roll_no_fall_deg"] is None
  assert b["right_within_90"]["n"] == 2 and b["right_within_90"]["unfinished"] == 1
  assert b["right_within_90"]["success"] == 1 and b["right_within_90"]["faced"] == 1
  assert b["left_within_90"]["faced"] == 1 and b["left_within_90"]["fall_roll_deg"] is None
  assert b["left_within_90"]["yaw_rate_deg_s"]["median"] == pytest.approx(r1["yaw_rate_deg_s"])
  assert b["left_beyond_90"] == dict(b["left_beyond_90"], n=0, yaw_rate_deg_s=None)


@pytest.mark.parametrize("argv, text", [
    ([RUN_DIR, "--family", "lava"], "family='lava'"),
    ([RUN_DIR, "--envs", "0"], "envs=0"),
    ([RUN_DIR, "--steps", "0"], "steps=0"),
    ([RUN_DIR, "--aligned-deg", "180"], "aligned_deg=180.0"),
    ([RUN_DIR, "--scan", "blank"], "scan='blank'"),
    (["/nonexistent/run"], "run_dir='/nonexistent/run'"),
])
def test_bad_flags_raise_before_anything_loads(argv, text, no_training):
  with pytest.raises(ValueError, match="invalid") as e:
    turn_trace.main(argv)
  assert text in str(e.value)


def test_help_documents_every_flag(capsys):
  with pytest.raises(SystemExit):
    turn_trace.main(["--help"])
  out = capsys.readouterr().out
  for flag in ("run_dir", "--family", "--envs", "--steps", "--physics", "--aligned-deg", "--out",
               "--scan", "miss", "stepping_stones", "short_way"):
    assert flag in out, flag


def test_a_committed_run_traced(tmp_path):
  # 2 environments x 12 steps of the committed CPU run on flat ground (a
  # rollout of its own: about a minute's compile on 2 cores)
  out = tmp_path / "t.json"
  report = turn_trace.main([RUN_DIR, "--envs", "2", "--steps", "12", "--out", str(out)])
  rows = report["episodes"]
  assert [r["env"] for r in rows] == [0, 1]
  for r in rows:
    # the CPU preset's targets lie within +-60 deg of the start heading
    assert abs(r["heading0_deg"]) <= 60.0 + 1e-3
    assert 1 <= r["length"] <= 12 and r["outcome"] in turn_trace.OUTCOMES + ("unfinished", "other")
    assert math.isfinite(r["turned_deg"]) and r["roll_deg"] >= 0.0
  assert sum(g["n"] for g in report["groups"].values()) == 2
  assert sum(b["n"] for b in report["bands"].values()) == 2
  assert json.loads(out.read_text())["stamp"]["revision"]


def test_scan_modes_reach_the_policy(monkeypatch):
  """``--scan miss``: the rollout's policy is the run's policy shown every ray
  at the maximum range (checked on the committed run's own network, no
  rollout compiled: ``rollout.rollout`` is intercepted)."""
  import jax
  import jax.numpy as jnp
  from mjx_loco import rollout, train

  class Stop(Exception):
    pass

  seen = {}

  def intercept(env, policy, params, key, envs, steps, **kw):
    seen.update(env=env, policy=policy, params=params, envs=envs, record=kw["record"])
    raise Stop

  monkeypatch.setattr(rollout, "rollout", intercept)
  with pytest.raises(Stop):
    turn_trace.measure(RUN_DIR, "flat", 2, 5, scan="miss")
  assert seen["envs"] == 2 and seen["record"] == ("target", "base_rpy")
  run, _ = train.load_policy(RUN_DIR)
  sizes = seen["env"].observation_size
  obs = {k: jax.random.uniform(jax.random.PRNGKey(i), (2,) + shape)
         for i, (k, shape) in enumerate(sorted(sizes.items()))}
  key = jax.random.PRNGKey(0)
  got = seen["policy"](seen["params"], obs, key, deterministic=True)
  want = run.policy(seen["params"], dict(obs, lidar=jnp.ones_like(obs["lidar"])), key,
                    deterministic=True)
  np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
  own = run.policy(seen["params"], obs, key, deterministic=True)
  assert not np.allclose(own, want)   # this network reads the scan: the check can fail
  with pytest.raises(Stop):
    turn_trace.measure(RUN_DIR, "flat", 2, 5)   # default: its own scan
  np.testing.assert_allclose(seen["policy"](seen["params"], obs, key, deterministic=True), own,
                             rtol=1e-6, atol=1e-6)
