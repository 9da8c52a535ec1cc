"""Training on the real environment, at toy size: runs, resumes, changes
terrains as episodes end, loads into the rollout API; bad settings fail early."""

import dataclasses
import json
import os

import jax
import numpy as np
import pytest

from mjx_loco import robot, rollout, terrain, train

STEPS_PER_IT = 4 * 8


def tiny_config(**kw):
  cfg = train.make_config("cpu", num_envs=4, num_timesteps=STEPS_PER_IT * 4, unroll_length=8,
                          num_minibatches=2, num_updates_per_batch=1, **kw)
  # short episodes, so tasks change within a few iterations
  env = dataclasses.replace(cfg.env, max_episode_steps=10)
  return dataclasses.replace(cfg, env=env, checkpoint_every=2, eval_envs_per_family=2)


CFG = tiny_config()


def _params(summary):
  return [np.asarray(x) for x in jax.tree_util.tree_leaves(summary["params"])]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("full"))
  return out, train.train(CFG, out, progress=False, evaluate=False)


def test_tiny_run_writes_metrics_curve_and_checkpoints(full_run):
  out, summary = full_run
  assert summary["iterations"] == 4 and summary["env_steps"] == 4 * STEPS_PER_IT
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert [l["iteration"] for l in lines] == [1, 2, 3, 4]
  assert all(np.isfinite(l["total_loss"]) for l in lines)
  assert sum(l["episodes"] for l in lines) > 0  # 10-step episodes ended
  assert os.path.getsize(os.path.join(out, "curve.png")) > 1000
  assert sorted(os.listdir(os.path.join(out, "checkpoints"))) == ["2", "4"]
  assert any(f.startswith("events") for f in os.listdir(os.path.join(out, "tensorboard")))


def test_metrics_log_what_the_actions_ask_the_tg_for(full_run):
  out, _ = full_run
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  first = lines[0]
  # the initial policy outputs ~0 (head scaled by 0.01) with the CPU noise:
  # its mean action is the open-loop trot (the env's action offset)
  assert first["policy_dist_mean_std"] == pytest.approx(train.CPU_NOISE_STD + 0.001, rel=0.05)
  assert first["tg_intensity"] == pytest.approx(0.3, abs=0.01)
  assert first["tg_walking_height"] == pytest.approx(0.32, abs=0.01)
  assert 0.0 <= first["residual_abs"] < 0.01
  # sampled, the residuals carry the noise: ~ E|N(0, 0.05)| x 0.35 rad
  assert 0.005 < first["residual_abs_sampled"] < 0.03
  assert first["tg_intensity_sampled"] == pytest.approx(0.3, abs=0.02)
  for l in lines:
    assert all(np.isfinite(l[k]) for k in ("tg_intensity", "tg_walking_height_sampled",
                                           "residual_abs_sampled"))
  assert "steer_abs" not in first  # the paper's TG: no steer entry


def test_killed_and_resumed_run_matches_uninterrupted(full_run, tmp_path):
  _, full = full_run
  out = str(tmp_path / "killed")
  first = train.train(CFG, out, progress=False, evaluate=False, stop_after=3)
  assert first["iterations"] == 3  # killed after its first checkpoint (iteration 2)
  resumed = train.train(CFG, out, resume=out, progress=False, evaluate=False)
  assert resumed["iterations"] == 4 and resumed["env_steps"] == full["env_steps"]
  for a, b in zip(_params(full), _params(resumed)):
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert [l["iteration"] for l in lines] == [1, 2, 3, 4]  # iteration 3 redone once


def test_terrains_change_per_env_as_episodes_end():
  run = train.cached_run(CFG)  # the compiled trainer of the other tests
  state, env_state = run.trainer.init(CFG.seed)
  keys = [np.asarray(env_state.info["task"].key)]
  for _ in range(3):
    state, env_state, _ = run.trainer.iteration(state, env_state)
    keys.append(np.asarray(env_state.info["task"].key))
  changed = [np.any(a != b, axis=-1) for a, b in zip(keys[:-1], keys[1:])]
  # 8 steps per iteration, 10-step episodes: within 3 iterations every env
  # finished once and got a new task, and not all envs switch at once
  assert np.all(np.any(np.stack(changed), axis=0))
  assert not np.all(np.stack(changed))
  # Checkpoints hold no terrain; it regenerates from the task keys, the same
  # values for the envs (tasks drawn from the pool) and for the pool slots.
  wrapper = run.train_env
  parts = wrapper.terrain_parts(env_state)
  cells = CFG.env.grid.nrow * CFG.env.grid.ncol
  stored = jax.tree_util.tree_leaves(train._checkpoint_tree(run, state, env_state))
  assert not [x.shape for x in stored if np.ndim(x) and x.shape[-1] >= cells]
  assert sum(x.nbytes for x in jax.tree_util.tree_leaves(parts)) > 20 * cells * 4
  stripped = wrapper.strip_terrains(env_state)
  assert all(np.size(x) == 0 for x in jax.tree_util.tree_leaves(wrapper.terrain_parts(stripped)))
  blank = wrapper.with_terrain_parts(stripped, jax.tree_util.tree_map(np.zeros_like, parts))
  back = train._restore_env_state(run, blank, env_state)
  for name, a in parts.items():
    for x, y in zip(jax.tree_util.tree_leaves(a),
                    jax.tree_util.tree_leaves(wrapper.terrain_parts(back)[name])):
      np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-6, err_msg=name)


def test_checkpoint_keeps_only_the_physics_state_of_each_env():
  """The env state a checkpoint holds keeps, of each env's mjx.Data, only
  what the next mjx.step reads; restored, the rest comes from the template
  (the run's fresh state) and the state fields are the saved ones. That
  stepping on from such a state gives the uninterrupted run's numbers is
  test_killed_and_resumed_run_matches_uninterrupted."""
  import dataclasses as dc
  run = train.cached_run(CFG)
  state, env_state = run.trainer.init(CFG.seed)
  template = env_state
  state, env_state, _ = run.trainer.iteration(state, run.trainer.init(CFG.seed)[1])
  wrapper = run.train_env
  kept = set(wrapper.PHYSICS_STATE_FIELDS)
  data = train._checkpoint_tree(run, state, env_state)["env"].pipeline_state
  full = env_state.pipeline_state
  for f in dc.fields(data):
    sizes = [np.size(x) for x in jax.tree_util.tree_leaves(getattr(data, f.name))]
    if f.name in kept:
      assert sizes == [np.size(x) for x in jax.tree_util.tree_leaves(getattr(full, f.name))]
    else:
      assert all(n == 0 for n in sizes), f.name
  stored = sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(data))
  whole = sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(full))
  assert stored < 0.1 * whole, (stored, whole)
  stripped = train._checkpoint_tree(run, state, env_state)["env"]
  back = train._restore_env_state(run, stripped, template).pipeline_state
  for f in kept & {f.name for f in dc.fields(data)}:
    for x, y in zip(jax.tree_util.tree_leaves(getattr(back, f)),
                    jax.tree_util.tree_leaves(getattr(full, f))):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f)
  assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure(full)


def test_checkpoint_loads_into_the_rollout_api(full_run):
  out, summary = full_run
  # the end of training exports the policy alone (normaliser + policy
  # parameters): small enough to commit, loaded without any env state
  policy_bytes = sum(os.path.getsize(os.path.join(d, f))
                     for d, _, fs in os.walk(os.path.join(out, "policy")) for f in fs)
  assert 0 < policy_bytes < 1_000_000, policy_bytes
  run, params = train.load_policy(out, CFG)
  res = rollout.evaluate(run.env, run.policy, params, jax.random.PRNGKey(0), envs_per_family=2,
                         max_steps=10, verbose=False)
  assert res.table["all"]["n"] == 2
  for a, b in zip(jax.tree_util.tree_leaves(params), _params(summary)):
    np.testing.assert_array_equal(np.asarray(a), b)


def test_bad_settings_raise_before_compiling(tmp_path):
  with pytest.raises(ValueError, match="preset"):
    train.make_config("tpu")
  with pytest.raises(ValueError, match="variant"):
    train.make_config("cpu", "nolegs")
  with pytest.raises(ValueError, match="families"):
    train.make_config("cpu", families=("lava",))
  with pytest.raises(ValueError, match="families"):
    train.make_config("cpu", "single_family")
  with pytest.raises(ValueError, match="num_envs"):
    train.make_config("cpu", num_envs=0)
  with pytest.raises(ValueError, match="num_minibatches"):
    train.make_config("cpu", num_envs=6, num_minibatches=4)
  with pytest.raises(ValueError, match="num_timesteps"):
    train.make_config("cpu", num_timesteps=1)
  with pytest.raises(ValueError, match="max_bearing_deg=200 is invalid"):
    train.make_config("cpu", max_bearing_deg=200)
  with pytest.raises(ValueError, match="steering=1.5 is invalid"):
    train.make_config("cpu", steering=1.5)
  with pytest.raises(ValueError, match="steering=0.5 is invalid for variant='reactive'"):
    train.make_config("cpu", "reactive", steering=0.5)
  with pytest.raises(ValueError, match="max_minutes"):
    train.train(CFG, str(tmp_path), max_minutes=0)
  with pytest.raises(ValueError, match="resume.*no checkpoint"):
    train.train(CFG, str(tmp_path), resume=str(tmp_path), progress=False)


def test_resume_with_another_config_is_refused(full_run):
  out, _ = full_run
  other = dataclasses.replace(CFG, seed=123)
  with pytest.raises(ValueError, match="another configuration"):
    train.train(other, out, resume=out, progress=False)


def test_cli_help_documents_every_flag(capsys):
  with pytest.raises(SystemExit):
    train.main(["--help"])
  text = capsys.readouterr().out
  for flag in ("--preset", "--variant", "--envs", "--steps", "--seed", "--families", "--out",
               "--resume", "--distributed", "--minutes", "--reward", "--no-eval-start",
               "--physics", "--no-background-compile", "--overwrite", "--discount",
               "--gae-lambda", "--entropy-cost", "--learning-rate", "--steering", "--max-bearing",
               "--symmetry-cost"):
    assert flag in text


def test_cli_passes_the_background_compile_and_overwrite_choices(monkeypatch):
  """``--no-background-compile`` and ``--overwrite`` reach ``train`` (the
  defaults: background compile on, no overwrite)."""
  seen = []
  monkeypatch.setattr(train, "train", lambda *a, **k: seen.append(
      (k["background_compile"], k["overwrite"])) or {"env_steps": 0, "out_dir": "x"})
  train.main(["--steps", "122880"])
  train.main(["--steps", "122880", "--no-background-compile"])
  train.main(["--steps", "122880", "--overwrite"])
  assert seen == [(True, False), (False, False), (True, True)]


@pytest.fixture
def main_configs(monkeypatch):
  """The TrainConfig each ``train.main`` call builds, in order; nothing is
  trained or compiled."""
  seen = []
  monkeypatch.setattr(train, "train", lambda cfg, *a, **k: seen.append(cfg) or {
      "env_steps": 0, "out_dir": "x"})
  return seen


def test_cli_ppo_flags_reach_the_config_or_raise(main_configs):
  """``--discount``, ``--gae-lambda``, ``--entropy-cost`` and ``--symmetry-cost`` set PPO's
  fields (and the recipe a resume checks); bad values raise before anything
  compiles."""
  seen = main_configs
  train.main(["--steps", "122880", "--discount", "0.995", "--gae-lambda", "0.9",
              "--entropy-cost", "0.01", "--symmetry-cost", "0.5"])
  ppo_cfg = seen[0].ppo
  assert (ppo_cfg.discounting, ppo_cfg.gae_lambda, ppo_cfg.entropy_cost) == (0.995, 0.9, 0.01)
  assert ppo_cfg.symmetry_cost == 0.5
  assert ("discounting", 0.995) in seen[0].recipe and ("symmetry_cost", 0.5) in seen[0].recipe
  for flag, value, field in (("--discount", "1.5", "discounting"),
                             ("--gae-lambda", "0", "gae_lambda"),
                             ("--entropy-cost", "-1", "entropy_cost"),
                             ("--symmetry-cost", "-0.5", "symmetry_cost")):
    with pytest.raises(ValueError, match=f"{field}=.* is invalid"):
      train.main(["--steps", "122880", flag, value])


def test_background_compile_off_starts_none(monkeypatch, tmp_path):
  """``train(background_compile=False)`` never starts the background
  compilation, True does; stopped at ``init`` (nothing compiles)."""
  from mjx_loco import ppo
  started = []

  class Stop(Exception):
    pass

  def stop(self, seed):
    raise Stop()
  monkeypatch.setattr(ppo.Trainer, "compile_in_background",
                      lambda self, seed=0: started.append(seed))
  monkeypatch.setattr(ppo.Trainer, "init", stop)
  for flag in (False, True):
    with pytest.raises(Stop):
      train.train(CFG, str(tmp_path / str(flag)), progress=False, background_compile=flag)
  assert started == [CFG.seed]


def test_config_rebuilds_from_its_recipe():
  from mjx_loco import checkpoint
  cfg = train.make_config("cpu", "single_family", num_envs=8, seed=3, families=("flat",),
                          checkpoint_every=5, learning_rate=2e-4, reward="paper")
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]  # as a checkpoint's meta holds it
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json())
  assert again.ppo.learning_rate == 2e-4 and again.checkpoint_every == 5
  assert again.env.reward == cfg.env.reward == train.reward_config("paper")


@pytest.mark.parametrize("variant,families,pool", [
    ("full", None, 16),                       # the preset's pool, unchanged
    ("blind", None, 16), ("reactive", None, 16), ("single_family", ("holes",), 16),
    ("curriculum", None, 20),                 # 10 levels x pool_refresh 2
    ("curriculum", ("obstacles",), 20),
    ("full", terrain.FAMILIES, 24),           # a chunk of 2 for each of 12 families
    ("sequential", terrain.FAMILIES, 16),     # one family at a time: 16 still fits
    ("curriculum", terrain.FAMILIES, 240),    # 12 families on each of 10 levels
])
def test_every_variant_builds_on_the_cpu_preset_with_a_fitted_pool(variant, families, pool):
  # The CPU preset's 16-task pool held one family on one level, so
  # --variant curriculum and a 12-family mix were refused by EnvConfig.
  cfg = train.make_config("cpu", variant, families=families)
  assert cfg.env.pool_size == pool
  assert cfg.env.with_pool_at_least(16) == cfg.env   # fitted: nothing left to grow
  # The GPU preset leaves the pool to the env's default, which sizes itself.
  assert train.make_config("gpu", variant, families=families).env.pool_size is None


def test_steering_gives_the_tg_a_steer_entry_and_rebuilds_from_the_recipe(main_configs):
  from mjx_loco import checkpoint, pmtg
  cfg = train.make_config("gpu", steering=0.5)
  assert cfg.env.pmtg.steering == 0.5 and pmtg.action_size(cfg.env.pmtg) == 17
  assert train.make_config("gpu").env.pmtg.steering == 0.0    # the paper's TG by default
  # runs written before the field existed keep their fingerprint (and load)
  assert "steering" not in train.make_config("gpu").to_json()["env"]["pmtg"]
  assert cfg.to_json()["env"]["pmtg"]["steering"] == 0.5
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json())
  seen = main_configs
  train.main(["--steps", "122880", "--steering", "0.25"])
  assert seen[0].env.pmtg.steering == 0.25 and ("steering", 0.25) in seen[0].recipe
  train.main(["--steps", "122880", "--max-bearing", "180"])
  assert seen[1].env.terrain.max_bearing == pytest.approx(np.pi)
  assert train.make_config("cpu").env.terrain.max_bearing == pytest.approx(np.pi / 3)


def test_random_initial_phase_reaches_the_env_and_the_recipe(main_configs):
  from mjx_loco import checkpoint
  assert not train.make_config("cpu").env.random_initial_phase      # phase 0 by default
  # runs written before the option existed keep their recipe (and fingerprint)
  assert "random_initial_phase" not in dict(train.make_config("cpu").recipe)
  cfg = train.make_config("cpu", random_initial_phase=True)
  assert cfg.env.random_initial_phase and ("random_initial_phase", True) in cfg.recipe
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json())
  with pytest.raises(ValueError, match="random_initial_phase=True is invalid for "
                                       "variant='reactive'"):
    train.make_config("cpu", "reactive", random_initial_phase=True)
  with pytest.raises(ValueError, match="random_initial_phase"):
    train.make_config("cpu", random_initial_phase="yes")
  seen = main_configs
  train.main(["--steps", "122880", "--random-initial-phase"])
  train.main(["--steps", "122880"])
  assert seen[0].env.random_initial_phase and not seen[1].env.random_initial_phase
  assert "random_initial_phase" not in dict(seen[1].recipe)


def _assert_net_flag_keeps_every_variant(flag: dict, **net_change):
  """make_config(**flag) changes only ``net_change`` in the networks' config,
  and leaves every variant's own env change in place."""
  for variant, families in (("sequential", None), ("single_family", ("holes",)),
                            ("curriculum", None), ("reactive", None)):
    plain = train.make_config("cpu", variant, families=families)
    cfg = train.make_config("cpu", variant, families=families, **flag)
    assert cfg.env == plain.env, variant
    assert cfg.net == dataclasses.replace(plain.net, **net_change) != plain.net, variant


def test_linear_features_reach_both_networks_and_the_recipe(main_configs):
  from mjx_loco import checkpoint
  base = train.make_config("cpu")
  assert base.net.encoder_activate_final                # the paper's ReLU on every layer
  # runs written before the option existed keep their recipe and fingerprint
  assert "linear_features" not in dict(base.recipe)
  assert "encoder_activate_final" not in base.to_json()["net"]
  for variant in ("full", "blind"):
    cfg = train.make_config("cpu", variant, linear_features=True)
    assert not cfg.net.encoder_activate_final and ("linear_features", True) in cfg.recipe
    recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
    again = train.make_config(**{k: v for k, v in recipe})
    assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
        cfg.to_json()) != checkpoint.config_fingerprint(base.to_json())
  # the flag leaves every variant's own change in place (it once cut the
  # variant chain: sequential, single_family and curriculum were dropped)
  _assert_net_flag_keeps_every_variant({"linear_features": True}, encoder_activate_final=False)
  with pytest.raises(ValueError, match="families=None is invalid for variant='single_family'"):
    train.make_config("cpu", "single_family", linear_features=True)
  with pytest.raises(ValueError, match="linear_features='yes' is invalid"):
    train.make_config("cpu", linear_features="yes")
  seen = main_configs
  train.main(["--steps", "122880", "--linear-features"])
  train.main(["--steps", "122880"])
  assert not seen[0].net.encoder_activate_final and seen[1].net.encoder_activate_final


def test_normalize_lidar_reaches_the_networks_and_the_recipe_only_when_given(main_configs):
  from mjx_loco import checkpoint
  base = train.make_config("cpu")
  assert not base.net.normalize_lidar                   # the spec: the scan bypasses it
  assert "normalize_lidar" not in dict(base.recipe)
  assert not {"normalize_lidar", "lidar_std_floor"} & set(base.to_json()["net"])
  cfg = train.make_config("cpu", normalize_lidar=True)
  assert cfg.net.normalize_lidar and ("normalize_lidar", True) in cfg.recipe
  assert dataclasses.replace(cfg.net, normalize_lidar=False) == base.net
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json()) != checkpoint.config_fingerprint(base.to_json())
  _assert_net_flag_keeps_every_variant({"normalize_lidar": True}, normalize_lidar=True)
  with pytest.raises(ValueError, match="normalize_lidar=True is invalid for variant='blind'"):
    train.make_config("cpu", "blind", normalize_lidar=True)
  assert not train.make_config("cpu", "blind", normalize_lidar=False).net.normalize_lidar
  with pytest.raises(ValueError, match="normalize_lidar='yes' is invalid"):
    train.make_config("cpu", normalize_lidar="yes")
  seen = main_configs
  train.main(["--steps", "122880", "--normalize-lidar"])
  train.main(["--steps", "122880"])
  assert seen[0].net.normalize_lidar and not seen[1].net.normalize_lidar


def test_max_noise_std_reaches_the_networks_and_the_recipe_only_when_given(main_configs):
  from mjx_loco import checkpoint
  base = train.make_config("cpu")
  assert base.net.max_noise_std is None and "max_noise_std" not in dict(base.recipe)
  assert "max_noise_std" not in base.to_json()["net"]  # older runs keep their fingerprint
  cfg = train.make_config("gpu", max_noise_std=0.1)
  assert cfg.net.max_noise_std == 0.1 and ("max_noise_std", 0.1) in cfg.recipe
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json()) != checkpoint.config_fingerprint(train.make_config("gpu").to_json())
  _assert_net_flag_keeps_every_variant({"max_noise_std": 0.2}, max_noise_std=0.2)
  for bad in (0.001, 0.0, -1.0, float("inf"), float("nan")):
    with pytest.raises(ValueError, match=r"max_noise_std=.* is invalid: accepted is None or a "
                                         r"number in \(0.001, inf\)"):
      train.make_config("cpu", max_noise_std=bad)
  seen = main_configs
  train.main(["--steps", "122880", "--max-noise-std", "0.08"])
  train.main(["--steps", "122880"])
  assert seen[0].net.max_noise_std == 0.08 and seen[1].net.max_noise_std is None


def test_lr_schedule_flags_reach_ppo_and_the_recipe_only_when_given(main_configs):
  from mjx_loco import checkpoint
  base = train.make_config("cpu")
  assert base.ppo.learning_rate_schedule == "none"
  assert not {"learning_rate_schedule", "desired_kl"} & set(base.to_json()["ppo"])  # old runs
  train.main(["--steps", "122880", "--lr-schedule", "adaptive_kl", "--desired-kl", "0.02"])
  train.main(["--steps", "122880"])
  cfg = main_configs[0]
  assert cfg.ppo.learning_rate_schedule == "adaptive_kl" and cfg.ppo.desired_kl == 0.02
  assert ("learning_rate_schedule", "adaptive_kl") in cfg.recipe
  assert main_configs[1].ppo.learning_rate_schedule == "none"
  assert "learning_rate_schedule" not in dict(main_configs[1].recipe)
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json()) != checkpoint.config_fingerprint(base.to_json())
  with pytest.raises(ValueError, match=r"desired_kl=0.0 is invalid"):
    train.main(["--steps", "122880", "--lr-schedule", "adaptive_kl", "--desired-kl", "0"])
  with pytest.raises(SystemExit):  # argparse's choices
    train.main(["--steps", "122880", "--lr-schedule", "cosine"])


@pytest.mark.parametrize("flag, field, value, default, bad", [
    ("--reward-scaling", "reward_scaling", 0.01, 1.0, ("0",)),
    ("--max-grad-norm", "max_grad_norm", 100.0, 1.0, ("0", "-1", "inf", "nan")),
])
def test_ppo_scale_flags_reach_ppo_and_the_recipe_only_when_given(main_configs, flag, field,
                                                                 value, default, bad):
  train.main(["--steps", "122880", flag, str(value)])
  train.main(["--steps", "122880"])
  assert getattr(main_configs[0].ppo, field) == value and (field, value) in main_configs[0].recipe
  assert getattr(main_configs[1].ppo, field) == default
  assert field not in dict(main_configs[1].recipe)
  for v in bad:
    with pytest.raises(ValueError, match=rf"{field}=.* is invalid: accepted range is \(0, inf\)"):
      train.main(["--steps", "122880", flag, v])


def test_reward_choice():
  """The shaped reward is each preset's default; ``paper`` is progress alone."""
  for preset in train.PRESETS:
    shaped = train.make_config(preset).env.reward
    assert shaped.fall == train.SHAPED_FALL_PENALTY and shaped.success == train.SHAPED_SUCCESS_BONUS
    paper = train.make_config(preset, reward="paper").env.reward
    assert (paper.progress, paper.fall, paper.success) == (1.0, 0.0, 0.0)
  with pytest.raises(ValueError, match="reward='sparse' is invalid"):
    train.make_config("cpu", reward="sparse")


def test_reward_weights_set_terms_over_the_reward_choice(main_configs):
  """``reward_weights`` / ``--reward-weight NAME=VALUE``: RewardConfig fields
  over the ``reward`` choice, in the recipe (a resume rebuilds them) only when
  given; bad names, pairs and values raise before anything compiles."""
  from mjx_loco import checkpoint
  base = train.make_config("gpu")
  assert "reward_weights" not in dict(base.recipe)
  cfg = train.make_config("gpu", reward_weights={"orientation": 1, "fall": 500.0})
  r = cfg.env.reward
  assert (r.orientation, r.fall, r.success) == (1.0, 500.0, train.SHAPED_SUCCESS_BONUS)
  assert ("reward_weights", (("fall", 500.0), ("orientation", 1.0))) in cfg.recipe
  paper = train.make_config("cpu", reward="paper", reward_weights=[("alive", 0.1)]).env.reward
  assert (paper.alive, paper.fall) == (0.1, 0.0)
  recipe = json.loads(json.dumps(cfg.to_json()))["recipe"]
  again = train.make_config(**{k: v for k, v in recipe})
  assert again.env.reward == cfg.env.reward
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      cfg.to_json()) != checkpoint.config_fingerprint(base.to_json())
  for bad, match in (({"tilt": 1.0}, r"'tilt' is no reward term; accepted names are \('progress'"),
                     ([("fall", 1.0), ("fall", 2.0)], "'fall' is given twice"),
                     ({"fall": "big"}, "the weight of 'fall' must be a number"),
                     ([("fall",)], r"accepted is None, a mapping or \(name, value\) pairs"),
                     (3, r"accepted is None, a mapping or \(name, value\) pairs")):
    with pytest.raises(ValueError, match=r"reward_weights=.* is invalid: " + match):
      train.make_config("cpu", reward_weights=bad)
  with pytest.raises(ValueError, match=r"reward\.orientation=inf is invalid"):
    train.make_config("cpu", reward_weights={"orientation": float("inf")})
  seen = main_configs
  train.main(["--steps", "122880", "--reward-weight", "orientation=2",
              "--reward-weight", "action_rate=1e-4"])
  train.main(["--steps", "122880"])
  assert (seen[0].env.reward.orientation, seen[0].env.reward.action_rate) == (2.0, 1e-4)
  assert seen[1].env.reward == train.make_config("cpu").env.reward
  for text in ("orientation", "=1", "orientation=x"):
    with pytest.raises(ValueError, match=r"--reward-weight=.* is invalid: accepted is NAME=VALUE"):
      train.main(["--steps", "122880", "--reward-weight", text])


def test_physics_choice_trains_fast_and_evaluates_at_1khz():
  """``physics``: the training physics; given, evaluation runs at the paper's
  1 kHz in an env of the same tasks, observation and action."""
  from mjx_loco import checkpoint
  assert train.make_config("cpu").env.physics.physics_dt == 0.002       # the preset's own
  assert train.make_config("gpu").env.physics.physics_dt == 0.001
  assert "eval_physics" not in train.make_config("cpu").to_json()       # old fingerprints hold
  gpu_fast = train.make_config("gpu", physics="fast")
  assert (gpu_fast.env.physics.physics_dt, gpu_fast.env.physics.action_repeat) == (0.002, 5)
  assert gpu_fast.eval_physics == "paper"
  again = train.make_config(**dict(json.loads(json.dumps(gpu_fast.to_json()))["recipe"]))
  assert checkpoint.config_fingerprint(again.to_json()) == checkpoint.config_fingerprint(
      gpu_fast.to_json())
  run = train.Run(train.make_config("cpu", physics="fast", num_envs=4, unroll_length=8,
                                    num_minibatches=2))
  ev = run.eval_env
  assert ev is not run.env and ev.config.physics == robot.physics_preset("paper")
  assert run.env.config.physics == robot.physics_preset("fast")
  assert ev.observation_size == run.env.observation_size and ev.action_size == run.env.action_size
  assert ev.config.terrain == run.env.config.terrain
  plain = train.Run(dataclasses.replace(run.cfg, eval_physics=None), like=run)
  assert plain.eval_env is plain.env
  with pytest.raises(ValueError, match="physics='slow' is invalid"):
    train.make_config("cpu", physics="slow")
  with pytest.raises(ValueError, match="eval_physics"):
    dataclasses.replace(CFG, eval_physics="slow")


def test_hand_made_config_needs_cfg_to_load(full_run):
  out, _ = full_run  # CFG = make_config(...) then edited: its recipe does not rebuild it
  with pytest.raises(ValueError, match="another configuration"):
    train.load_policy(out)


def test_time_budget_ends_the_run_early_and_resume_finishes_it(full_run, tmp_path):
  _, full = full_run
  # the same config in one process: one Run (env + compiled trainer) serves
  # every train/resume/load call
  assert train.cached_run(CFG) is train.cached_run(CFG)
  out = str(tmp_path / "budget")
  # a budget spent by the first iteration: it ends there as if complete
  first = train.train(CFG, out, progress=False, evaluate=False, max_minutes=1e-6)
  assert first["iterations"] == 1 and "stopped_early" in first
  assert os.listdir(os.path.join(out, "checkpoints")) == ["1"]
  assert os.path.isdir(os.path.join(out, "policy"))
  assert "stopped_early" in json.load(open(os.path.join(out, "eval.json")))
  resumed = train.train(CFG, out, resume=out, progress=False, evaluate=False)
  assert resumed["iterations"] == 4 and "stopped_early" not in resumed
  for a, b in zip(_params(full), _params(resumed)):
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_no_eval_start_skips_only_the_first_evaluation(tmp_path, monkeypatch, full_run):
  calls = []
  monkeypatch.setattr(train, "evaluate_policy", lambda *a, **k: calls.append(a) or {})
  train.train(CFG, str(tmp_path / "a"), progress=False, evaluate_start=False, stop_after=1)
  assert calls == []
  train.train(CFG, str(tmp_path / "b"), progress=False, stop_after=1)
  assert len(calls) == 1   # before training; stopped after 1 iteration: no final one


def test_new_run_into_a_run_directory_is_refused_or_replaces_it(full_run, tmp_path, monkeypatch):
  """Orbax skips a save whose step is not newer than the directory's newest:
  a second run into the same directory would keep the first run's policy
  beside its own metrics. It is refused before anything compiles, and
  ``overwrite=True`` replaces the old run."""
  out, _ = full_run
  monkeypatch.setattr(train, "cached_run", lambda cfg: pytest.fail("compiled before refusing"))
  with pytest.raises(ValueError, match=r"out_dir=.*already holds a run \(checkpoints, policy"):
    train.train(CFG, out, progress=False, evaluate=False)
  monkeypatch.undo()
  path = str(tmp_path / "again")
  # one iteration each (a budget spent at once), policy exported at step 1 both times
  first = train.train(CFG, path, progress=False, evaluate=False, max_minutes=1e-6)
  other = dataclasses.replace(CFG, seed=7)
  second = train.train(other, path, progress=False, evaluate=False, max_minutes=1e-6,
                       overwrite=True)
  assert any(not np.array_equal(a, b) for a, b in zip(_params(first), _params(second)))
  _, loaded = train.load_policy(path, other)
  for a, b in zip(jax.tree_util.tree_leaves(loaded), _params(second)):
    np.testing.assert_array_equal(np.asarray(a), b)
  lines = [json.loads(l) for l in open(os.path.join(path, "metrics.jsonl"))]
  assert [l["iteration"] for l in lines] == [1]
  assert len(os.listdir(os.path.join(path, "tensorboard"))) == 1   # the old events are gone


def test_resume_keeps_the_evaluation_before_training(full_run, tmp_path, monkeypatch):
  """A run stopped by its time budget and resumed: the resumed call's
  eval.json still holds the first call's evaluation before training."""
  calls = []
  monkeypatch.setattr(train, "evaluate_policy",
                      lambda *a, **k: calls.append(len(calls)) or {"call": len(calls) - 1})
  out = str(tmp_path / "evals")
  train.train(CFG, out, progress=False, max_minutes=1e-6)
  assert json.load(open(os.path.join(out, "eval.json")))["eval_start"] == {"call": 0}
  train.train(CFG, out, resume=out, progress=False)
  saved = json.load(open(os.path.join(out, "eval.json")))
  assert saved["eval_start"] == {"call": 0} and saved["eval_end"] == {"call": 2}
  assert saved["iterations"] == 4


def test_resume_on_another_device_count_is_refused():
  now = jax.device_count()
  train.check_devices({"devices": now}, "run")
  train.check_devices({}, "run")   # checkpoints written before the count was saved
  with pytest.raises(ValueError, match=f"resume='run' is invalid: .* {now + 1} devices and {now}"):
    train.check_devices({"devices": now + 1}, "run")

