"""The PPO loop's mechanics on a toy env: learning, checkpoint resume, device split."""

import dataclasses
import json
import os
import subprocess
import sys

import jax
import numpy as np
import optax
import pytest
from brax.envs.wrappers import training as brax_wrappers

sys.path.insert(0, os.path.dirname(__file__))
from toy_env import PointNav  # noqa: E402

from mjx_loco import checkpoint, compat, networks, ppo  # noqa: E402

CFG = ppo.PPOConfig(num_envs=8, unroll_length=10, num_minibatches=2, num_updates_per_batch=2,
                    learning_rate=1e-3)
# Brax's own initialisation of the last layer (scale 1): the toy must learn in
# 40 tiny iterations; the x0.01 default (an initial policy near the action
# offset, for the robot) starts its mean too flat for that.
NET = networks.NetworkConfig(encoder_sizes=(8, 4), policy_sizes=(16,), value_sizes=(16,),
                             policy_head_init_scale=1.0)


def make_trainer(cfg=CFG):
  env = PointNav()
  wrapped = brax_wrappers.wrap(env, episode_length=30, action_repeat=1)
  return ppo.Trainer(wrapped, cfg, NET, env.observation_size, env.action_size,
                     extra_fields=("truncation", "episode_done", "episode_metrics"))


@pytest.fixture(scope="module")
def trainer():
  return make_trainer()


def _run(trainer, state, env_state, n):
  out = []
  for _ in range(n):
    state, env_state, m = trainer.iteration(state, env_state)
    out.append(jax.tree_util.tree_map(lambda x: float(np.asarray(x)[0]), m))
  return state, env_state, out


def test_training_improves_the_toy_return(trainer):
  state, env_state = trainer.init(seed=0)
  state, env_state, metrics = _run(trainer, state, env_state, 40)
  early = np.mean([m["reward_mean"] for m in metrics[:5]])
  late = np.mean([m["reward_mean"] for m in metrics[-5:]])
  assert late > early + 0.1, (early, late)
  assert ppo.env_steps_of(state) == 40 * CFG.steps_per_iteration
  assert all(np.isfinite(m["total_loss"]) for m in metrics)
  assert sum(m["episodes"] for m in metrics) > 0
  for m in metrics:  # means over minibatches of norms: the whole lies between
    p, v = m["grad_norm_policy"], m["grad_norm_value"]  # its larger part and their sum
    assert p > 0 and v > 0 and max(p, v) * (1 - 1e-5) <= m["grad_norm"] <= (p + v) * (1 + 1e-5)
    assert 0.0 <= m["grad_clipped"] <= 1.0


def test_action_statistics_report_the_mean_and_the_sampled_actions(trainer):
  state, env_state = trainer.init(seed=0)
  first = jax.tree_util.tree_map(lambda x: x[0], state)
  obs = jax.tree_util.tree_map(lambda x: x[0], env_state.obs)  # device 0's envs
  sampled = jax.numpy.full((obs["proprio"].shape[0], 2), 0.25)

  def summary(action):
    return {"x": jax.numpy.mean(action[..., 0])}

  stats = jax.pmap(lambda o, a: ppo.action_statistics(
      trainer.network, first.normalizer, first.params.policy, o, a, summary),
      axis_name=ppo.AXIS)(jax.tree_util.tree_map(lambda x: x[None], obs), sampled[None])
  stats = {k: float(v[0]) for k, v in stats.items()}
  assert sorted(stats) == ["x", "x_sampled"]
  logits = trainer.network.policy_network.apply(first.normalizer, first.params.policy, obs)
  loc = np.split(np.asarray(logits), 2, axis=-1)[0]
  # Brax's NormalTanhDistribution: its mode is tanh(loc)
  assert stats["x"] == pytest.approx(float(np.mean(np.tanh(loc[:, 0]))), rel=1e-5, abs=1e-7)
  assert abs(stats["x"]) > 1e-3  # the toy's head is not scaled down: a real mean, not 0
  assert stats["x_sampled"] == pytest.approx(0.25)


def test_an_iteration_without_action_metrics_logs_none_and_brax_logs_the_std(trainer):
  state, env_state = trainer.init(seed=0)
  _, _, m = trainer.iteration(state, env_state)
  assert not any(k.endswith("_sampled") for k in m)
  # the constant schedule logs the rate it used
  assert float(np.asarray(m["learning_rate"])[0]) == pytest.approx(CFG.learning_rate)
  # the policy's std, which the action statistics leave to Brax's loss
  assert float(np.asarray(m["policy_dist_mean_std"])[0]) == pytest.approx(
      NET.init_noise_std + 0.001, rel=0.1)


def test_max_noise_std_holds_the_std_through_training():
  # a strong entropy bonus pushes the std up; the bound holds it (Brax's
  # loss reports the batch's largest std each minibatch)
  cfg = dataclasses.replace(CFG, entropy_cost=0.3)
  env = PointNav()

  def train(max_noise_std):
    net = dataclasses.replace(NET, init_noise_std=0.2, max_noise_std=max_noise_std)
    t = ppo.Trainer(brax_wrappers.wrap(env, episode_length=30, action_repeat=1), cfg, net,
                    env.observation_size, env.action_size, extra_fields=("truncation",))
    state, env_state = t.init(seed=0)
    return _run(t, state, env_state, 12)[2]

  free, capped = train(None), train(0.3)
  assert free[-1]["policy_dist_max_std"] > 0.35  # unbounded, the bonus widens it past 0.3
  assert 0.15 < capped[0]["policy_dist_mean_std"] < 0.3
  assert all(m["policy_dist_max_std"] <= 0.3 + 1e-5 for m in capped)
  assert capped[-1]["policy_dist_max_std"] > 0.3 - 1e-3  # pushed up against the bound


def test_gradient_metrics_split_the_norm_and_flag_the_clip():
  from brax.training.agents.ppo import losses as ppo_losses
  grads = ppo_losses.PPONetworkParams(policy={"w": np.array([3.0, 0.0])},
                                      value={"w": np.array([[4.0]])})
  m = jax.tree_util.tree_map(float, ppo.gradient_metrics(grads, max_grad_norm=1.0))
  assert m == {"grad_norm": 5.0, "grad_norm_policy": 3.0, "grad_norm_value": 4.0,
               "grad_clipped": 1.0}
  assert float(ppo.gradient_metrics(grads, max_grad_norm=5.0)["grad_clipped"]) == 0.0


def test_the_step_count_passes_int32_and_uint32(trainer):
  """The state's env-step count is 64-bit (two uint32 halves): started just
  below 2**32, one iteration carries into the high half instead of wrapping
  (an int32 counter went negative after 2**31 steps)."""
  from brax.training import types as brax_types
  state, env_state = trainer.init(seed=1)
  below = 2**32 - CFG.steps_per_iteration // 2
  lo = np.full(np.shape(state.env_steps.lo), below, np.uint32)
  state = state.replace(env_steps=brax_types.UInt64(hi=np.zeros_like(lo), lo=lo))
  assert ppo.env_steps_of(state) == below > 2**31
  state, _, _ = _run(trainer, state, env_state, 1)
  assert ppo.env_steps_of(state) == below + CFG.steps_per_iteration > 2**32


def test_normalize_lidar_gives_the_scan_running_statistics_in_the_loop(trainer):
  # The toy's 'lidar' is the distance to the target repeated 4 times (std
  # ~0.5 over a run). Off by default: no statistics for it at all.
  state, env_state = trainer.init(seed=5)
  assert "lidar" not in state.normalizer.mean
  for floor in (0.05, 1.0):
    net = dataclasses.replace(NET, normalize_lidar=True, lidar_std_floor=floor)
    env = PointNav()
    t = ppo.Trainer(brax_wrappers.wrap(env, episode_length=30, action_repeat=1), CFG, net,
                    env.observation_size, env.action_size,
                    extra_fields=("truncation", "episode_done", "episode_metrics"))
    state, env_state = t.init(seed=5)
    state, env_state, metrics = _run(t, state, env_state, 3)
    norm = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], state.normalizer)
    mean, std = norm.mean["lidar"], norm.std["lidar"]
    assert mean.shape == (4,) and np.ptp(mean) < 1e-5 and 0.2 < mean[0] < 2.0, mean
    count = float(norm.count.to_numpy())
    assert count == 3 * CFG.steps_per_iteration
    raw = np.sqrt(norm.summed_variance["lidar"] / count)    # Brax's own std, unfloored
    np.testing.assert_allclose(std, np.maximum(raw, floor), rtol=1e-6)
    assert (raw[0] < floor) == (floor == 1.0), (raw, floor)       # the floor acts only at 1.0
    assert all(np.isfinite(m["total_loss"]) for m in metrics)


def test_resume_from_checkpoint_matches_uninterrupted_run(trainer, tmp_path):
  state, env_state = trainer.init(seed=3)
  s_full, e_full, _ = _run(trainer, state, env_state, 4)
  full = jax.tree_util.tree_map(np.asarray, s_full.params)

  state, env_state = trainer.init(seed=3)
  state, env_state, _ = _run(trainer, state, env_state, 2)
  tree = {"train": state, "env": env_state}
  checkpoint.save(str(tmp_path), 2, tree, {"iteration": 2})
  del state, env_state
  like = {"train": trainer.init(seed=99)[0], "env": trainer.init(seed=99)[1]}
  restored, meta = checkpoint.load(str(tmp_path), like)
  assert meta["iteration"] == 2
  restored = trainer.as_pmapped(compat.shard(restored, jax.local_devices()))
  s_res, _, _ = _run(trainer, restored["train"], restored["env"], 2)
  jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6),
                         full, jax.tree_util.tree_map(np.asarray, s_res.params))


def test_iteration_compiled_in_the_background_is_the_one_that_runs(trainer):
  """``compile_in_background`` compiles the iteration beside the reset; the
  iterations then compile nothing and give the numbers of the jitted path
  (the module's trainer, which compiles on its first call)."""
  compiles = []

  def listener(event, duration, **kwargs):
    if event == "/jax/core/compile/backend_compile_duration":
      compiles.append(kwargs.get("fun_name"))

  jax.monitoring.register_event_duration_secs_listener(listener)
  try:
    aot = make_trainer()
    aot.compile_in_background(seed=5)
    state, env_state = aot.init(seed=5)
    aot._compiling.result()
    assert compiles  # the background thread's compilation (and init's)
    compiles.clear()
    s_aot, _, m_aot = _run(aot, state, env_state, 2)
    assert compiles == [] and aot._compiled_iteration is not None
    state, env_state = trainer.init(seed=5)
    compiles.clear()
    s_jit, _, m_jit = _run(trainer, state, env_state, 2)
  finally:
    jax.monitoring.unregister_event_duration_listener(listener)
  assert m_aot == m_jit
  jax.tree_util.tree_map(np.testing.assert_array_equal,
                         jax.tree_util.tree_map(np.asarray, s_aot),
                         jax.tree_util.tree_map(np.asarray, s_jit))
  aot.release_compiled()
  assert aot._compiled_iteration is None and aot._compiling is None


def test_a_failed_background_compilation_falls_back_to_the_jitted_path(trainer, monkeypatch):
  fallback = make_trainer()
  fallback._pmapped_iteration = trainer._pmapped_iteration  # compiled by the tests above

  def broken(seed):
    raise RuntimeError("no specs today")

  monkeypatch.setattr(fallback, "input_specs", broken)
  fallback.compile_in_background(seed=5)
  state, env_state = fallback.init(seed=5)
  with pytest.warns(RuntimeWarning, match="no specs today"):
    _, _, metrics = _run(fallback, state, env_state, 1)
  assert fallback._compiled_iteration is None and np.isfinite(metrics[0]["total_loss"])
  fallback.compile_in_background(seed=5)  # failing again, never consumed:
  fallback.release_compiled()  # the suite's per-module release does not raise
  assert fallback._compiling is None


def test_adaptive_kl_schedule_moves_the_rate_with_the_kl_and_keeps_it_in_the_state(tmp_path):
  env = PointNav()

  def run(desired_kl, n=3, min_learning_rate=1e-7):
    cfg = dataclasses.replace(CFG, learning_rate_schedule="adaptive_kl", desired_kl=desired_kl,
                              min_learning_rate=min_learning_rate, max_learning_rate=1e-2)
    t = ppo.Trainer(brax_wrappers.wrap(env, episode_length=30, action_repeat=1), cfg, NET,
                    env.observation_size, env.action_size, extra_fields=("truncation",))
    state, env_state = t.init(seed=0)
    state, _, metrics = _run(t, state, env_state, n)
    return cfg, state, metrics

  # 4 minibatch updates per iteration (2 minibatches x 2 epochs), each /1.5
  # while the KL exceeds twice a tiny target; the logged rate is the one
  # each minibatch used (means over the iteration's minibatches)
  cfg, state, m = run(1e-9)
  expected = [np.mean([1e-3 / 1.5 ** k for k in range(4 * i + 1, 4 * i + 5)]) for i in range(3)]
  np.testing.assert_allclose([x["learning_rate"] for x in m], expected, rtol=1e-4)
  opt_state = jax.tree_util.tree_map(lambda x: x[0], state).optimizer_state
  rate = ppo.learning_rate_of(cfg, opt_state)
  assert rate == pytest.approx(1e-3 / 1.5 ** 12, rel=1e-4)
  # found by name, not by the injected Adam's place in the chain
  assert ppo.learning_rate_of(cfg, (opt_state[::-1], optax.EmptyState())) == rate
  # the rate lives in the optimiser state, so a checkpoint carries it
  path = str(tmp_path / "ckpt")
  checkpoint.save(path, 3, {"train": state}, {"iteration": 3})
  restored, _ = checkpoint.load(path, {"train": state})
  assert ppo.learning_rate_of(cfg, jax.tree_util.tree_map(
      lambda x: np.asarray(x)[0], restored["train"]).optimizer_state) == pytest.approx(rate)
  # a KL far under half the target raises it; the bounds hold it
  _, _, m = run(10.0, n=2)
  assert m[1]["learning_rate"] > m[0]["learning_rate"] > 1e-3
  cfg, state, _ = run(1e-9, min_learning_rate=2e-4)
  assert ppo.learning_rate_of(cfg, jax.tree_util.tree_map(
      lambda x: x[0], state).optimizer_state) == pytest.approx(2e-4, rel=1e-5)
  # the constant schedule logs its rate too, and keeps Adam's plain state
  assert ppo.learning_rate_of(CFG, None) == CFG.learning_rate


def test_bad_settings_raise_before_compiling():
  with pytest.raises(ValueError, match="learning_rate_schedule='cosine' is invalid"):
    ppo.PPOConfig(learning_rate_schedule="cosine")
  for name in ("desired_kl", "min_learning_rate", "max_learning_rate"):
    with pytest.raises(ValueError, match=rf"{name}=0 is invalid: accepted range is \(0, inf\)"):
      ppo.PPOConfig(**{name: 0})
  with pytest.raises(ValueError, match="learning_rate=0.1 is invalid with the adaptive"):
    ppo.PPOConfig(learning_rate=0.1, learning_rate_schedule="adaptive_kl")
  assert ppo.PPOConfig(learning_rate=0.1).learning_rate == 0.1  # no bounds without it
  with pytest.raises(ValueError, match="num_minibatches"):
    ppo.PPOConfig(num_envs=6, num_minibatches=4)
  with pytest.raises(ValueError, match="num_envs"):
    ppo.PPOConfig(num_envs=0)
  with pytest.raises(ValueError, match="discounting"):
    ppo.PPOConfig(discounting=1.5)
  for bad in (0.0, -1.0, float("inf"), float("nan")):
    with pytest.raises(ValueError, match=r"reward_scaling=.* accepted range is \(0, inf\)"):
      ppo.PPOConfig(reward_scaling=bad)
  with pytest.raises(ValueError, match="max_grad_norm=inf"):
    ppo.PPOConfig(max_grad_norm=float("inf"))
  for bad in (float("inf"), float("nan"), -1e-3):
    with pytest.raises(ValueError, match=r"symmetry_cost=.* accepted range is \[0, inf\)"):
      ppo.PPOConfig(symmetry_cost=bad)
  with pytest.raises(ValueError, match="gae_lambda='0.9' is invalid"):
    ppo.PPOConfig(gae_lambda="0.9")
  # True is an int to Python, never a number of envs or a learning rate.
  for name in ("num_envs", "learning_rate", "max_grad_norm"):
    with pytest.raises(ValueError, match=f"{name}=True is invalid: a number is expected"):
      ppo.PPOConfig(**{name: True})


def test_numpy_numbers_are_stored_as_python_numbers():
  # A sweep's np.float32 learning rate is accepted, and the config holds a
  # Python float, so its JSON recipe reads the same whatever made the value.
  cfg = ppo.PPOConfig(num_envs=np.int64(8), learning_rate=np.float32(1e-3),
                      max_grad_norm=np.float64(10.0), normalize_advantage=np.bool_(False))
  assert type(cfg.num_envs) is int and cfg.num_envs == 8
  assert type(cfg.learning_rate) is float and cfg.learning_rate == pytest.approx(1e-3)
  assert type(cfg.max_grad_norm) is float and type(cfg.normalize_advantage) is bool
  assert cfg.normalize_advantage is False
  assert json.loads(json.dumps(dataclasses.asdict(cfg)))["learning_rate"] == cfg.learning_rate
  with pytest.raises(ValueError, match="learning_rate=0.0 is invalid"):
    ppo.PPOConfig(learning_rate=np.float32(0.0))


SPLIT = r"""
import os, sys, json
import jax, numpy as np
sys.path.insert(0, %r)
import test_ppo as T
from mjx_loco import ppo
cfg = ppo.PPOConfig(num_envs=4, unroll_length=8, num_minibatches=1, num_updates_per_batch=1,
                    normalize_advantage=False)
tr = T.make_trainer(cfg)
s, e = tr.init(seed=5)
for _ in range(3):
    s, e, m = tr.iteration(s, e)
leaves = [np.asarray(x)[0].ravel() for x in jax.tree_util.tree_leaves(s.params)]
print(json.dumps({"devices": len(jax.local_devices()), "p": np.concatenate(leaves)[:200].tolist()}))
"""


def _split_run(devices):
  env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
             JAX_PLATFORMS="cpu")
  out = subprocess.run([sys.executable, "-c", SPLIT % os.path.dirname(__file__)], env=env,
                       capture_output=True, text=True, timeout=600)
  assert out.returncode == 0, out.stderr[-3000:]
  import json
  return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def two_device_run():
  return _split_run(2)


def test_two_device_split_matches_one_device(two_device_run):
  one, two = _split_run(1), two_device_run
  assert one["devices"] == 1 and two["devices"] == 2
  np.testing.assert_allclose(one["p"], two["p"], rtol=1e-4, atol=1e-5)


def test_two_processes_match_two_local_devices(two_device_run):
  """jax.distributed over two processes of one device each (CPU collectives
  through gloo, as two hosts would run): each process steps its share of the
  environments, and the parameters equal the one-process two-device run."""
  from gloo import run_processes
  runs = run_processes(SPLIT % os.path.dirname(__file__))
  assert [r["devices"] for r in runs] == [1, 1]
  for r in runs:   # the state stays replicated across the processes
    np.testing.assert_allclose(r["p"], two_device_run["p"], rtol=1e-4, atol=1e-5)
