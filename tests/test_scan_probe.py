"""experiments/scan_probe.py: the scan swaps change only the scan, stay within
a family's block, leave a blind policy's actions alone and move a LiDAR
policy's; the probe hands each mode's policy to the evaluation and reports
its difference from 'own'; bad flags fail before anything loads."""

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from experiments import scan_probe
from mjx_loco import networks, rollout, train

OBS = {"lidar": (16 * 8,), "proprio": (35,), "target": (2,)}
ACTION = 16


def _obs(key, batch):
  ks = jax.random.split(key, 3)
  return {k: jax.random.uniform(kk, (batch,) + s) for kk, (k, s) in zip(ks, OBS.items())}


def echo_policy(params, obs, key, deterministic=False):
  """Returns the scan it is given (and the proprioception, to show it is untouched)."""
  del params, key, deterministic
  return jnp.concatenate([obs["lidar"], obs["proprio"]], axis=-1)


def test_swapped_takes_another_episodes_scan_within_each_family_block():
  obs = _obs(jax.random.PRNGKey(0), 6)    # two families of three episodes
  out = np.asarray(scan_probe.scan_swapped_policy(echo_policy, "swapped", 3)(None, obs, None))
  scan, proprio = np.asarray(obs["lidar"]), np.asarray(obs["proprio"])
  np.testing.assert_array_equal(out[:, 128:], proprio)
  for i, src in enumerate([2, 0, 1, 5, 3, 4]):   # a roll by one inside [0, 3) and [3, 6)
    np.testing.assert_array_equal(out[i, :128], scan[src])


def test_miss_is_every_ray_at_range_and_own_is_the_policy_itself():
  obs = _obs(jax.random.PRNGKey(1), 4)
  out = np.asarray(scan_probe.scan_swapped_policy(echo_policy, "miss", 2)(None, obs, None))
  np.testing.assert_array_equal(out[:, :128], 1.0)
  np.testing.assert_array_equal(out[:, 128:], np.asarray(obs["proprio"]))
  assert scan_probe.scan_swapped_policy(echo_policy, "own", 2) is echo_policy
  # one wrapper per (policy, mode, group): the evaluation compiles it once
  assert (scan_probe.scan_swapped_policy(echo_policy, "miss", 2)
          is scan_probe.scan_swapped_policy(echo_policy, "miss", 2))


@pytest.mark.parametrize("mode, group, text", [("blank", 2, "mode='blank'"),
                                               ("swapped", 0, "group=0")])
def test_bad_mode_or_group_raises(mode, group, text):
  with pytest.raises(ValueError, match="invalid") as e:
    scan_probe.scan_swapped_policy(echo_policy, mode, group)
  assert text in str(e.value)


def test_a_batch_of_partial_blocks_raises():
  wrapped = scan_probe.scan_swapped_policy(echo_policy, "swapped", 4)
  with pytest.raises(ValueError, match="group=4"):
    wrapped(None, _obs(jax.random.PRNGKey(2), 6), None)


@pytest.mark.parametrize("use_lidar", [False, True])
def test_blind_actions_ignore_the_swaps_and_lidar_actions_do_not(use_lidar):
  cfg = networks.NetworkConfig(use_lidar=use_lidar)
  nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize, cfg)
  params = (networks.init_normalizer(OBS), nets.policy_network.init(jax.random.PRNGKey(3)))
  policy = rollout.brax_policy(ppo_networks.make_inference_fn(nets))
  obs, key = _obs(jax.random.PRNGKey(4), 4), jax.random.PRNGKey(5)
  own = np.asarray(policy(params, obs, key, deterministic=True))
  for mode in ("swapped", "miss"):
    got = np.asarray(scan_probe.scan_swapped_policy(policy, mode, 2)(params, obs, key, True))
    if use_lidar:
      assert not np.allclose(got, own), mode
    else:
      np.testing.assert_array_equal(got, own)


def test_probe_evaluates_each_mode_on_the_same_tasks_and_reports_deltas(monkeypatch):
  # the evaluation is replaced by one that runs the policy it is handed on
  # a fixed batch and scores tcr as the mean scan it acted on: so the
  # numbers come from the wrapped policies themselves
  run = types.SimpleNamespace(policy=echo_policy, env="env", cfg=types.SimpleNamespace(seed=7))
  monkeypatch.setattr(train, "load_policy", lambda run_dir: (run, "params"))
  obs = _obs(jax.random.PRNGKey(6), 4)
  obs["lidar"] = obs["lidar"].at[:2].set(0.2).at[2:].set(jnp.array([0.1, 0.5])[:, None])
  keys = []

  def fake_evaluate(env, policy, params, key, envs_per_family, families, deterministic,
                    max_steps, verbose):
    assert env == "env" and params == "params" and deterministic and envs_per_family == 2
    keys.append(np.asarray(key))
    seen = np.asarray(policy(params, obs, key))[:, :128].mean(axis=1)
    table = {fam: dict(n=2, tcr_mean=float(seen[2 * i:2 * i + 2].mean()), success_mean=0.5,
                       fall_rate=float(seen[2 * i])) for i, fam in enumerate(families)}
    return types.SimpleNamespace(table=table)

  monkeypatch.setattr(rollout, "evaluate", fake_evaluate)
  seen = []
  rows = scan_probe.probe("run", ["flat", "obstacles"], 2, feature_steps=0,
                          on_mode=lambda r: seen.append((sorted(r), sorted(r.get("delta", {})))))
  assert set(rows) == {"own", "swapped", "miss", "delta"}
  # after each mode, what is done so far (a cut-off run keeps it)
  assert seen == [(["own"], []), (["delta", "own", "swapped"], ["swapped"]),
                  (["delta", "miss", "own", "swapped"], ["miss", "swapped"])]
  np.testing.assert_array_equal(keys[0], np.asarray(jax.random.PRNGKey(8)))
  assert all((k == keys[0]).all() for k in keys)     # the same tasks for every mode
  assert rows["own"]["table"]["obstacles"]["tcr_mean"] == pytest.approx(0.3)
  # swapped within obstacles' block: the mean is the same, the first episode's scan is 0.5
  assert rows["delta"]["swapped"]["obstacles"]["fall_rate"] == pytest.approx(0.4)
  assert rows["delta"]["swapped"]["flat"]["tcr_mean"] == pytest.approx(0.0)
  assert rows["delta"]["miss"]["flat"]["tcr_mean"] == pytest.approx(0.8)
  assert rows["delta"]["miss"]["obstacles"]["success_mean"] == 0.0


@pytest.mark.parametrize("use_lidar, dead", [(True, False), (True, True), (False, False)])
def test_feature_activity_finds_a_dead_lidar_encoder(use_lidar, dead, monkeypatch):
  # the rollout is replaced by recorded observations; the features come from
  # the real network on them, through the run's normaliser
  cfg = networks.NetworkConfig(use_lidar=use_lidar)
  nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize, cfg)
  policy_params = nets.policy_network.init(jax.random.PRNGKey(9))
  if dead:   # the last LiDAR layer's biases far below any pre-activation: every feature 0
    enc = policy_params["params"]["lidar_encoder"]
    enc["hidden_2"]["bias"] = enc["hidden_2"]["bias"] - 1e3
  obs = _obs(jax.random.PRNGKey(10), 6 * 5)
  recorded = {k: np.asarray(v).reshape((6, 5) + v.shape[1:]) for k, v in obs.items()}

  def fake_rollout(env, policy, params, key, num_envs, num_steps, record):
    assert (num_envs, num_steps, record) == (5, 6, ("obs",)) and policy is echo_policy
    return types.SimpleNamespace(record={"obs": recorded})

  monkeypatch.setattr(rollout, "rollout", fake_rollout)
  run = types.SimpleNamespace(cfg=types.SimpleNamespace(net=cfg), policy=echo_policy)
  env = types.SimpleNamespace(observation_size=OBS)
  norm = networks.init_normalizer(OBS)
  got = scan_probe.feature_activity(run, env, (norm, policy_params), None, 5, 6)
  assert got["samples"] == 30
  std = np.asarray(obs["lidar"]).std(0)          # the raw scan's spread, ray by ray
  assert got["scan"]["rays"] == OBS["lidar"][0]
  assert got["scan"]["ray_std_median"] == pytest.approx(np.median(std), abs=1e-5)
  assert got["scan"]["ray_std_max"] == pytest.approx(std.max(), abs=1e-5)
  lidar, proprio = networks.branch_features(cfg, OBS, policy_params, obs)
  np.testing.assert_allclose(got["proprio"]["std"], np.asarray(proprio).std(0), atol=1e-4)
  if not use_lidar:
    assert "lidar" not in got
    return
  active = np.asarray(got["lidar"]["active_fraction"])
  np.testing.assert_allclose(active, (np.asarray(lidar) > 0).mean(0), atol=1e-4)
  assert (active == 0).all() == dead and (np.asarray(got["lidar"]["std"]) == 0).all() == dead


def test_scan_variation_counts_quiet_and_missing_rays():
  scans = np.ones((100, 4))
  scans[:, 0] = np.linspace(0.0, 1.0, 100)          # a wide ray
  scans[:, 1] = 0.2 + 0.005 * (np.arange(100) % 2)  # std 0.0025: a ground ray's jitter
  scans[::2, 2] = 0.8                               # std 0.1: hits something half the time
  got = scan_probe.scan_variation(scans)
  assert got["rays"] == 4 and got["fraction_always_miss"] == 0.25
  assert got["fraction_std_below_0.01"] == 0.5 and got["fraction_std_below_0.05"] == 0.5
  assert got["ray_std_max"] == pytest.approx(scans[:, 0].std(), abs=1e-5)
  assert got["ray_std_median"] == pytest.approx(np.median(scans.std(0)), abs=1e-5)


@pytest.mark.parametrize("argv, text", [
    (["/nonexistent/run"], "run_dir='/nonexistent/run'"),
    ([".", "--families", "lava"], "families='lava'"),
    ([".", "--envs-per-family", "1"], "envs_per_family=1"),
    ([".", "--modes", "own,blank"], "modes='own,blank'"),
    ([".", "--modes", "own,own"], "modes='own,own'"),
    ([".", "--feature-steps", "-1"], "feature_steps=-1"),
    ([".", "--feature-envs", "0"], "feature_envs=0"),
])
def test_bad_flags_raise_before_anything_loads(argv, text, no_training):
  with pytest.raises(ValueError, match="invalid") as e:
    scan_probe.main(argv)
  assert text in str(e.value)


def test_the_cli_reports_and_writes_features_with_the_scan_variation(tmp_path, monkeypatch,
                                                                    capsys):
  # probe() is faked (no env): main's per-mode report must print and write
  # the features block, whose "scan" entry has no per-feature lists (it once
  # crashed main after the last mode, before the features were written).
  table = {"flat": {"n": 2, "tcr_mean": 0.5, "success_mean": 0.0, "fall_rate": 0.0}}
  feats = {"scan": scan_probe.scan_variation(np.random.default_rng(0).random((10, 4))),
           "lidar": {"active_fraction": [1.0], "mean": [0.1], "std": [0.2]},
           "proprio": {"active_fraction": [1.0], "mean": [0.3], "std": [0.4]}, "samples": 10}

  def fake_probe(run_dir, families, envs_per_family, modes, max_steps, physics, on_mode,
                 feature_envs, feature_steps):
    rows = {"own": {"table": table, "wall_s": 1.0}}
    on_mode(rows)
    rows["features"] = feats
    on_mode(rows)
    return rows

  monkeypatch.setattr(scan_probe, "probe", fake_probe)
  out = tmp_path / "p.json"
  scan_probe.main([str(tmp_path), "--families", "flat", "--modes", "own", "--out", str(out)])
  printed = capsys.readouterr().out
  assert "scan ray std: rays 4" in printed and "lidar features: active [1.0]" in printed
  written = json.loads(out.read_text())
  assert written["rows"]["features"]["scan"]["rays"] == 4
  assert written["rows"]["own"]["table"]["flat"]["tcr_mean"] == 0.5
