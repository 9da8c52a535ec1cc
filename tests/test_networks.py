"""The paper's architecture: sizes, branch routing, blind variant, normaliser bypass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from mjx_loco import networks

OBS = {"lidar": (16 * 8,), "proprio": (16 + 3 + 12 + 2 + 2,), "target": (2,)}
ACTION = 16


def _obs(key, batch=3):
  ks = jax.random.split(key, 3)
  return {k: jax.random.uniform(kk, (batch,) + s) for kk, (k, s) in zip(ks, OBS.items())}


def _kernels(params, module):
  p = params["params"][module]
  return [p[f"hidden_{i}"]["kernel"].shape for i in range(len(p))]


@pytest.fixture(scope="module")
def nets():
  return networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize)


def test_parameter_shapes_match_the_paper(nets):
  key = jax.random.PRNGKey(0)
  pp = nets.policy_network.init(key)
  vp = nets.value_network.init(key)
  assert _kernels(pp, "lidar_encoder") == [(128, 32), (32, 16), (16, 4)]
  assert _kernels(pp, "proprio_encoder") == [(35, 32), (32, 16), (16, 4)]
  assert _kernels(pp, "head") == [(4 + 4 + 2, 256), (256, 128), (128, 2 * ACTION)]
  assert _kernels(vp, "head") == [(10, 512), (512, 256), (256, 1)]


def test_changing_only_the_scan_changes_only_lidar_features(nets):
  cfg = networks.NetworkConfig()
  params = nets.policy_network.init(jax.random.PRNGKey(1))
  obs = _obs(jax.random.PRNGKey(2))
  obs2 = dict(obs, lidar=1.0 - obs["lidar"])
  l1, p1 = networks.branch_features(cfg, OBS, params, obs)
  l2, p2 = networks.branch_features(cfg, OBS, params, obs2)
  np.testing.assert_array_equal(np.asarray(p1), np.asarray(p2))
  assert not np.allclose(np.asarray(l1), np.asarray(l2))
  norm = networks.init_normalizer(OBS)
  out1 = nets.policy_network.apply(norm, params, obs)
  out2 = nets.policy_network.apply(norm, params, obs2)
  assert out1.shape == (3, 2 * ACTION) and not np.allclose(out1, out2)


def test_blind_variant_ignores_the_scan():
  cfg = networks.NetworkConfig(use_lidar=False)
  nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize, cfg)
  params = nets.policy_network.init(jax.random.PRNGKey(1))
  assert "lidar_encoder" not in params["params"]
  obs = _obs(jax.random.PRNGKey(3))
  norm = networks.init_normalizer(OBS)
  a = nets.policy_network.apply(norm, params, obs)
  b = nets.policy_network.apply(norm, params, dict(obs, lidar=jnp.full_like(obs["lidar"], 7.0)))
  np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_lidar_bypasses_the_running_normaliser(nets):
  norm = networks.init_normalizer(OBS)
  assert set(norm.mean) == {"proprio", "target"}
  # statistics from data with a near-constant scan would divide it by ~0;
  # the scan is not in the statistics at all, so outputs stay finite.
  obs = _obs(jax.random.PRNGKey(4), batch=64)
  obs["lidar"] = jnp.ones_like(obs["lidar"])
  norm = running_statistics.update(norm, networks.normalized_subset(obs))
  params = nets.policy_network.init(jax.random.PRNGKey(5))
  out = nets.policy_network.apply(norm, params, dict(obs, lidar=obs["lidar"] - 1e-4))
  assert np.all(np.isfinite(np.asarray(out)))


def test_initial_noise_std_and_bad_config():
  nets = networks.make_ppo_networks(OBS, ACTION, config=networks.NetworkConfig(init_noise_std=0.5))
  params = nets.policy_network.init(jax.random.PRNGKey(0))
  out = nets.policy_network.apply(None, params, _obs(jax.random.PRNGKey(1)))
  scale = jax.nn.softplus(out[:, ACTION:]) + 0.001
  # the last layer's raw output is small at init: scale ~ init_noise_std
  assert abs(float(jnp.median(scale)) - 0.5) < 0.2
  with pytest.raises(ValueError, match="encoder_sizes"):
    networks.NetworkConfig(encoder_sizes=())
  with pytest.raises(ValueError, match="lidar"):
    networks.make_ppo_networks({"proprio": (3,), "target": (2,)}, 4)


def test_initial_policy_is_near_zero_with_uniform_std():
  # the scaled last layer: mean ~0 (the open-loop gait) and std ~init_noise_std
  # everywhere, whatever the observation
  cfg = networks.NetworkConfig(init_noise_std=0.3)
  nets = networks.make_ppo_networks(OBS, ACTION, config=cfg)
  params = nets.policy_network.init(jax.random.PRNGKey(0))
  out = nets.policy_network.apply(None, params, _obs(jax.random.PRNGKey(1), batch=64))
  loc, raw = out[:, :ACTION], out[:, ACTION:]
  assert float(jnp.max(jnp.abs(loc))) < 0.05
  scale = jax.nn.softplus(raw) + 0.001
  np.testing.assert_allclose(np.asarray(scale), 0.3, atol=0.02)
  unscaled = networks.make_ppo_networks(
      OBS, ACTION, config=networks.NetworkConfig(policy_head_init_scale=1.0))
  out1 = unscaled.policy_network.apply(None, unscaled.policy_network.init(jax.random.PRNGKey(0)),
                                       _obs(jax.random.PRNGKey(1), batch=64))
  assert float(jnp.max(jnp.abs(out1[:, :ACTION]))) > 10 * float(jnp.max(jnp.abs(loc)))
  with pytest.raises(ValueError, match="policy_head_init_scale"):
    networks.NetworkConfig(policy_head_init_scale=0.0)


def test_max_noise_std_bounds_the_std_everywhere_and_leaves_the_mean():
  # unscaled head (policy_head_init_scale 1): raw scales spread widely over
  # inputs, so some states ask for far more than the bound
  wide = dict(init_noise_std=0.3, policy_head_init_scale=1.0)
  free = networks.make_ppo_networks(OBS, ACTION, config=networks.NetworkConfig(**wide))
  capped = networks.make_ppo_networks(
      OBS, ACTION, config=networks.NetworkConfig(max_noise_std=0.3, **wide))
  params = free.policy_network.init(jax.random.PRNGKey(0))  # the same parameters for both
  obs = _obs(jax.random.PRNGKey(1), batch=64)
  out_free = free.policy_network.apply(None, params, obs)
  out_cap = capped.policy_network.apply(None, params, obs)
  dist = free.parametric_action_distribution
  std_free = np.asarray(dist.create_dist(out_free).scale)
  std_cap = np.asarray(capped.parametric_action_distribution.create_dist(out_cap).scale)
  assert std_free.max() > 0.35 and std_free.min() < 0.28  # both sides of the bound occur
  assert std_cap.max() <= 0.3 + 1e-6
  np.testing.assert_allclose(std_cap, np.minimum(std_free, 0.3), rtol=1e-5, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(out_cap[:, :ACTION]), np.asarray(out_free[:, :ACTION]))
  # an initial std above the bound starts at the bound
  low = networks.make_ppo_networks(
      OBS, ACTION, config=networks.NetworkConfig(init_noise_std=0.3, max_noise_std=0.05))
  p_low = low.policy_network.init(jax.random.PRNGKey(0))
  out_low = low.policy_network.apply(None, p_low, obs)
  np.testing.assert_allclose(np.asarray(low.parametric_action_distribution.create_dist(
      out_low).scale), 0.05, atol=1e-5)
  assert networks.NetworkConfig(max_noise_std=np.float32(0.5)).max_noise_std == 0.5
  for bad in (0.001, -0.1, float("inf"), float("nan"), "0.1", True):
    with pytest.raises(ValueError, match="max_noise_std=.* is invalid"):
      networks.NetworkConfig(max_noise_std=bad)


@pytest.mark.parametrize("activate_final", [True, False])
def test_linear_features_can_go_negative_and_relu_features_cannot(activate_final):
  # The paper's encoders end in ReLU: features >= 0, and a unit whose
  # pre-activation is negative for every input is dead. encoder_activate_final
  # False makes the last layer linear (both encoders, policy and value).
  cfg = networks.NetworkConfig(encoder_activate_final=activate_final)
  nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize, cfg)
  params = nets.policy_network.init(jax.random.PRNGKey(6))
  obs = _obs(jax.random.PRNGKey(7), batch=256)
  lidar, proprio = networks.branch_features(cfg, OBS, params, obs)
  for feats in (np.asarray(lidar), np.asarray(proprio)):
    assert feats.shape == (256, 4)
    assert (feats.min() >= 0) == activate_final
  if not activate_final:      # the same weights: the ReLU features are the linear ones, clipped
    relu_cfg = networks.NetworkConfig()
    relu_lidar, _ = networks.branch_features(relu_cfg, OBS, params, obs)
    np.testing.assert_allclose(np.asarray(relu_lidar), np.maximum(np.asarray(lidar), 0),
                               rtol=1e-6, atol=1e-6)
  value_params = nets.value_network.init(jax.random.PRNGKey(8))
  assert _kernels(value_params, "lidar_encoder") == [(128, 32), (32, 16), (16, 4)]
  norm = networks.init_normalizer(OBS)
  value = np.asarray(nets.value_network.apply(norm, value_params, obs))
  assert np.isfinite(value).all()
  # the value network's encoders follow the flag too: the same weights give
  # other values once the ReLU clips the (now negative) features
  relu_nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize)
  relu_value = np.asarray(relu_nets.value_network.apply(norm, value_params, obs))
  assert np.allclose(value, relu_value) == activate_final


def test_network_flags_must_be_bools():
  with pytest.raises(ValueError, match="encoder_activate_final=1 is invalid"):
    networks.NetworkConfig(encoder_activate_final=1)


def test_normalize_lidar_standardises_each_ray_with_a_std_floor():
  # Off (the default, the spec) the scan is not in the statistics;
  # on, each ray gets its own mean and std, the std held at the floor so a
  # near-constant ray is not divided by ~0.
  cfg = networks.NetworkConfig(normalize_lidar=True, lidar_std_floor=0.05)
  assert networks.normalized_keys() == networks.normalized_keys(networks.NetworkConfig())
  assert "lidar" in networks.normalized_keys(cfg)
  norm = networks.init_normalizer(OBS, cfg)
  assert set(norm.mean) == {"proprio", "target", "lidar"}
  obs = _obs(jax.random.PRNGKey(9), batch=512)
  n = OBS["lidar"][0]
  # rays 0..n/2-1 vary (std 0.3 of the range), the rest read a constant 1.0
  wide = 0.5 + 0.3 * jax.random.normal(jax.random.PRNGKey(10), (512, n // 2))
  obs["lidar"] = jnp.concatenate([wide, jnp.ones((512, n - n // 2))], axis=1)
  # and one proprioception entry nearly constant: its std must stay below the floor
  obs["proprio"] = obs["proprio"].at[:, 0].set(0.5 + 1e-3 * obs["proprio"][:, 1])
  norm = networks.update_normalizer(norm, obs, cfg)
  std = np.asarray(norm.std["lidar"])
  np.testing.assert_allclose(std[:n // 2], 0.3, rtol=0.15)
  np.testing.assert_allclose(std[n // 2:], 0.05, rtol=1e-6)      # floored, not ~0
  np.testing.assert_allclose(np.asarray(norm.mean["lidar"])[n // 2:], 1.0, rtol=1e-6)
  # the proprioception's statistics are Brax's own, unfloored
  plain = running_statistics.update(networks.init_normalizer(OBS, cfg),
                                    networks.normalized_subset(obs, cfg))
  np.testing.assert_array_equal(np.asarray(norm.std["proprio"]), np.asarray(plain.std["proprio"]))
  assert float(norm.std["proprio"][0]) < 1e-3                     # no floor outside the scan
  # the networks apply it: the policy sees the standardised scan
  nets = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize, cfg)
  params = nets.policy_network.init(jax.random.PRNGKey(11))
  standardised = dict(obs, lidar=(obs["lidar"] - norm.mean["lidar"]) / norm.std["lidar"])
  raw_net = networks.make_ppo_networks(OBS, ACTION, running_statistics.normalize)
  proprio_norm = running_statistics.update(networks.init_normalizer(OBS),
                                           networks.normalized_subset(obs))
  np.testing.assert_allclose(
      np.asarray(nets.policy_network.apply(norm, params, obs)),
      np.asarray(raw_net.policy_network.apply(proprio_norm, params, standardised)),
      rtol=1e-5, atol=1e-5)
  # a pillar on a constant ray reads (0.3 - 1) / 0.05 = -14 std, finite
  hit = dict(obs, lidar=obs["lidar"].at[:, -1].set(0.3))
  assert np.isfinite(np.asarray(nets.policy_network.apply(norm, params, hit))).all()


def test_normalize_lidar_settings_are_checked():
  with pytest.raises(ValueError, match="normalize_lidar=1 is invalid"):
    networks.NetworkConfig(normalize_lidar=1)
  for bad in (0.0, -0.1, 1.5, float("nan")):
    with pytest.raises(ValueError, match=f"lidar_std_floor={bad!r} is invalid: accepted range "
                                         r"is \(0, 1\]"):
      networks.NetworkConfig(normalize_lidar=True, lidar_std_floor=bad)
  assert networks.NetworkConfig(lidar_std_floor=1).lidar_std_floor == 1.0
  with pytest.raises(ValueError, match="normalize_lidar=True is invalid with use_lidar=False"):
    networks.NetworkConfig(normalize_lidar=True, use_lidar=False)
