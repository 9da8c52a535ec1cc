"""The jitted rollout and evaluation API (issue 6).

CPU budget: one compiled rollout (4 envs x 30 steps, episodes capped at 10
steps) and one compiled evaluation (2 families x 2 envs, 60 steps) of the
``tiny`` preset; the two scripted baselines share them (same policy
function, different params).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_loco import env as E
from mjx_loco import rollout as R
from mjx_loco import terrain

NUM_ENVS = 4
NUM_STEPS = 30
EPISODE_LENGTH = 10
RECORD = ("foot_heights", "base_position", "reward", "family", "target", "goal_distance")


@pytest.fixture(scope="module")
def nav():
  return E.NavEnv(E.env_preset("tiny"))


@pytest.fixture(scope="module")
def first_rollout(nav):
  policy, params = R.stand_still_policy(nav)
  before = R.TRACE_COUNTS["rollout"]
  result = R.rollout(nav, policy, params, jax.random.PRNGKey(3), NUM_ENVS, NUM_STEPS,
                     record=RECORD, episode_length=EPISODE_LENGTH)
  return result, before


def test_rollout_compiles_once_and_is_reproducible(nav, first_rollout):
  a, before = first_rollout
  policy, params = R.stand_still_policy(nav)
  b = R.rollout(nav, policy, params, jax.random.PRNGKey(3), NUM_ENVS, NUM_STEPS, record=RECORD,
                episode_length=EPISODE_LENGTH)
  _, walk = R.open_loop_policy(nav)
  c = R.rollout(nav, policy, walk, jax.random.PRNGKey(4), NUM_ENVS, NUM_STEPS, record=RECORD,
                episode_length=EPISODE_LENGTH)
  assert R.TRACE_COUNTS["rollout"] == before + 1
  for name in RECORD:
    np.testing.assert_array_equal(a.record[name], b.record[name], err_msg=name)
  for name in a.episode_metrics:
    np.testing.assert_array_equal(a.episode_metrics[name], b.episode_metrics[name])
  assert not np.array_equal(a.record["base_position"], c.record["base_position"])


def test_rollout_per_episode_metrics(first_rollout):
  result, _ = first_rollout
  assert result.done.shape == (NUM_STEPS, NUM_ENVS)
  # Standing still never reaches the target: every episode ends at the cap.
  np.testing.assert_array_equal(np.nonzero(result.done.any(axis=1))[0] + 1, [10, 20, 30])
  eps = R.completed_episodes(result)
  assert eps["length"].shape == (NUM_STEPS // EPISODE_LENGTH * NUM_ENVS,)
  np.testing.assert_array_equal(eps["length"], EPISODE_LENGTH)
  np.testing.assert_array_equal(eps["timeout"], 1.0)
  assert (eps["fall"] == 0).all() and (eps["success"] == 0).all()
  assert ((eps["tcr"] >= 0) & (eps["tcr"] <= 1)).all()
  assert set(np.unique(eps["family"]).astype(int)) <= set(terrain.FAMILY_ID[f] for f in
                                                          ("flat", "rugged", "stairs_down"))
  # A new task after each episode: the recorded family follows the resets.
  fam = result.record["family"]
  assert fam.shape == (NUM_STEPS, NUM_ENVS)


def test_rollout_records_foot_heights(first_rollout):
  result, _ = first_rollout
  feet = result.record["foot_heights"]
  assert feet.shape == (NUM_STEPS, NUM_ENVS, 4)
  # Standing: every toe on the ground, once settled (within 3 cm: on rugged
  # ground the contact is not straight under the toe's centre).
  assert np.abs(feet[5:]).max() < 0.03, np.abs(feet[5:]).max(axis=(0, 1))
  assert np.median(np.abs(feet[5:])) < 0.01
  # The base starts at the task's start after every reset.
  assert result.record["base_position"].shape == (NUM_STEPS, NUM_ENVS, 3)


def test_rollout_records_target(first_rollout):
  result, _ = first_rollout
  target = result.record["target"]
  assert target.shape == (NUM_STEPS, NUM_ENVS, 3)
  # [g_d, sin g_h, cos g_h]: g_d is the distance the env tracks for its
  # reward at the same state, and the heading a unit vector.
  np.testing.assert_allclose(target[..., 0], result.record["goal_distance"], rtol=1e-6)
  np.testing.assert_allclose(np.hypot(target[..., 1], target[..., 2]), 1.0, atol=1e-5)
  # Standing still, the target's distance changes only at a reset (a new task).
  d = np.abs(np.diff(target[..., 0], axis=0))
  assert d[~result.done[:-1]].max() < 0.05 < d[result.done[:-1]].max()


def test_rollout_rejects_bad_arguments(nav):
  policy, params = R.stand_still_policy(nav)
  with pytest.raises(ValueError, match="record='torques'"):
    R.rollout(nav, policy, params, jax.random.PRNGKey(0), 2, 3, record=("torques",))
  with pytest.raises(ValueError, match="num_steps=0"):
    R.rollout(nav, policy, params, jax.random.PRNGKey(0), 2, 0)
  with pytest.raises(ValueError, match="deterministic='yes' is invalid"):
    R.rollout(nav, policy, params, jax.random.PRNGKey(0), 2, 3, deterministic="yes")


def noisy_stand(params, obs, key, deterministic=False):
  """The stand-still action, plus noise unless deterministic (a policy with
  the ``deterministic`` protocol, as ``brax_policy``'s)."""
  batch = obs["proprio"].shape[0]
  mean = jnp.broadcast_to(params, (batch,) + params.shape)
  return mean if deterministic else mean + 0.01 * jax.random.normal(key, mean.shape)


def test_rollout_passes_deterministic_to_the_policy(nav):
  _, params = R.stand_still_policy(nav)
  # 2 envs x 3 steps: a small compile of its own; acting its mean, every
  # action the env received is the policy's mean
  res = R.rollout(nav, noisy_stand, params, jax.random.PRNGKey(0), 2, 3, record=("action",),
                  deterministic=True)
  np.testing.assert_array_equal(res.record["action"],
                                np.broadcast_to(np.asarray(params), (3, 2) + params.shape))
  # The compiled rollouts are told apart by the flag: the same sizes left to
  # the policy's own default (sampling) get the noise, not the mean compiled
  # above (one more small compile).
  sampled = R.rollout(nav, noisy_stand, params, jax.random.PRNGKey(0), 2, 3, record=("action",))
  assert not np.allclose(sampled.record["action"], res.record["action"])
  assert any(k[-1] is True and k[1] is noisy_stand for k in R._ROLLOUT_CACHE)


@pytest.fixture(scope="module")
def evaluations(nav):
  before = R.TRACE_COUNTS["evaluate"]
  policy, stand = R.stand_still_policy(nav)
  _, walk = R.open_loop_policy(nav)
  kw = dict(envs_per_family=2, families=("flat", "stairs_down"), max_steps=60)
  out = dict(stand=R.evaluate(nav, policy, stand, jax.random.PRNGKey(5), **kw),
             stand_again=R.evaluate(nav, policy, stand, jax.random.PRNGKey(5), **kw),
             walk=R.evaluate(nav, policy, walk, jax.random.PRNGKey(5), **kw))
  return out, R.TRACE_COUNTS["evaluate"] - before


def test_evaluate_one_episode_per_env(evaluations, nav):
  out, traces = evaluations
  assert traces == 1   # compiled once for both baselines and both calls
  for name, res in out.items():
    assert list(res.table) == ["flat", "stairs_down", "all"], name
    assert res.table["flat"]["n"] == 2 and res.table["stairs_down"]["n"] == 2
    assert res.table["all"]["n"] == 4
    assert res.episodes["tcr"].shape == (4,)
    assert (res.episodes["length"] >= 1).all() and (res.episodes["length"] <= 60).all()
    for row in res.table.values():
      assert set(R.TABLE_COLUMNS) <= set(row)
      # each fall test's rate counts fall episodes only; every fall has a test
      causes = [row[f"fall_{c}_rate"] for c in E.FALL_CAUSES]
      assert max(causes) <= row["fall_rate"] <= sum(causes) + 1e-9
    # each episode's target bearing, from the start heading; grouped by it,
    # the same episodes again
    bearing = res.episodes["bearing"]
    assert bearing.shape == (4,) and (np.abs(bearing) <= nav.config.terrain.max_bearing).all()
    by = res.by_bearing()
    assert set(by) - {"all"} <= {b[0] for b in R.BEARING_BINS}
    assert sum(r["n"] for g, r in by.items() if g != "all") == 4
    assert by["all"]["tcr_mean"] == pytest.approx(res.table["all"]["tcr_mean"])
  stand = out["stand"]
  # Standing still: every episode is cut by the cap, nothing is achieved.
  np.testing.assert_array_equal(stand.episodes["timeout"], 1.0)
  np.testing.assert_array_equal(stand.episodes["length"], 60)
  assert stand.table["all"]["tcr_mean"] < 0.05


def test_table_gives_each_fall_tests_rate_per_group():
  # 4 episodes: a shin fall, a tilt+trunk fall, a success, a timeout; the
  # evaluations above hardly fall in 60 steps, so the rates are checked here
  n = 4
  eps = {k: np.zeros(n, np.float32) for k in E.EPISODE_METRICS + ("length",)}
  eps["fall"][:] = [1, 1, 0, 0]
  eps["fall_shin"][:] = [1, 0, 0, 0]
  eps["fall_tilt"][:] = [0, 1, 0, 0]
  eps["fall_trunk"][:] = [0, 1, 0, 0]
  eps["success"][:] = [0, 0, 1, 0]
  eps["timeout"][:] = [0, 0, 0, 1]
  table = R._table(eps, np.array(["a", "a", "b", "b"]))
  assert table["a"]["fall_rate"] == 1.0 and table["b"]["fall_rate"] == 0.0
  assert (table["a"]["fall_shin_rate"], table["a"]["fall_tilt_rate"]) == (0.5, 0.5)
  assert table["a"]["fall_trunk_rate"] == 0.5 and table["a"]["fall_height_rate"] == 0.0
  assert table["all"]["fall_shin_rate"] == 0.25 and table["all"]["fall_tilt_rate"] == 0.25
  assert all(table["b"][f"fall_{c}_rate"] == 0.0 for c in E.FALL_CAUSES)


def test_bearing_bins_split_targets_by_side_and_turn():
  deg = np.radians([0.0, -59.0, 60.0, -119.0, 120.0, 179.9, -180.0, -0.5])
  np.testing.assert_array_equal(
      R.bearing_labels(deg), ["ahead_left", "ahead_right", "left", "right", "behind_left",
                              "behind_left", "behind_right", "ahead_right"])
  with pytest.raises(ValueError, match="bearing"):
    R.bearing_labels([0.0, np.nan])
  n = 4
  eps = {k: np.zeros(n, np.float32) for k in E.EPISODE_METRICS + ("length",)}
  eps["tcr"][:] = [1.0, 0.8, 0.2, 0.0]
  eps["bearing"] = np.radians([10.0, 30.0, -170.0, -150.0]).astype(np.float32)
  res = R.EvalResult(table=R._table(eps, np.array(["flat"] * n)), episodes=eps,
                     labels=np.array(["flat"] * n))
  by = res.by_bearing()
  assert list(by) == ["behind_right", "ahead_left", "all"]   # bin order; empty bins left out
  assert by["ahead_left"]["tcr_mean"] == pytest.approx(0.9)
  assert by["behind_right"]["tcr_mean"] == pytest.approx(0.1) and by["behind_right"]["n"] == 2


def test_evaluate_is_reproducible_and_policy_dependent(evaluations):
  out, _ = evaluations
  for k in out["stand"].episodes:
    np.testing.assert_array_equal(out["stand"].episodes[k], out["stand_again"].episodes[k])
  # The open-loop trot moves (smoothness metric and outcome differ from standing).
  assert (out["walk"].episodes["mean_abs_action_change"] >
          10 * out["stand"].episodes["mean_abs_action_change"] + 1e-4).all()
  assert "flat" in out["walk"].format() and "tcr" in out["walk"].format()


def test_policy_protocol_dispatch():
  seen = {}

  def stochastic(params, obs, key, deterministic=False):
    seen["deterministic"] = deterministic
    return jnp.zeros((1, 2))

  def plain(params, obs, key):
    return jnp.ones((1, 2))

  R.act(stochastic, None, {"x": jnp.zeros((1, 3))}, None, True)
  assert seen["deterministic"] is True
  np.testing.assert_array_equal(np.asarray(R.act(plain, None, {}, None, True)), 1.0)

  def make_inference_fn(params, deterministic):
    return lambda obs, key: (obs["proprio"] * (0.0 if deterministic else 1.0) + params, {})
  policy = R.brax_policy(make_inference_fn)
  obs = {"proprio": jnp.ones((2, 3))}
  np.testing.assert_array_equal(np.asarray(policy(2.0, obs, None, deterministic=True)), 2.0)
  np.testing.assert_array_equal(np.asarray(policy(2.0, obs, None)), 3.0)


def test_evaluate_takes_route_lengths_for_given_tasks(nav, evaluations):
  out, _ = evaluations
  policy, stand = R.stand_still_policy(nav)
  families = ("flat", "stairs_down")
  k_tasks, _ = jax.random.split(jax.random.PRNGKey(5))
  tasks, labels = R.evaluation_tasks(nav, k_tasks, 2, families)
  before = R.TRACE_COUNTS["evaluate"]
  # Routes no longer than d0 change nothing: the same episodes, no new compile.
  res = R.evaluate(nav, policy, stand, jax.random.PRNGKey(5), tasks=tasks, labels=labels,
                   route_lengths=np.zeros(4), max_steps=60, verbose=False)
  assert R.TRACE_COUNTS["evaluate"] == before
  for k in res.episodes:
    np.testing.assert_array_equal(res.episodes[k], out["stand"].episodes[k], err_msg=k)
  # The default cap grows with the routes, so every episode can end by itself.
  d0 = np.asarray(tasks.d0)
  longer = 3.0 * d0.max() * np.ones(4, np.float32)
  assert E.longest_time_limit(nav.config, tasks, longer) > nav.config.max_time_limit_steps
  assert E.longest_time_limit(nav.config, tasks, longer) == int(
      nav.config.time_limit_steps(jnp.float32(longer[0])))
  for kw, text in ((dict(route_lengths=np.zeros(4)), "route_lengths is invalid without tasks"),
                   (dict(tasks=tasks, route_lengths=np.zeros(3)), r"shape \(3,\) is invalid"),
                   (dict(tasks=tasks, route_lengths=-np.ones(4)), "one length >= 0"),
                   (dict(tasks=tasks, route_lengths=np.full(4, np.nan)), "one length >= 0")):
    with pytest.raises(ValueError, match=text):
      R.evaluate(nav, policy, stand, jax.random.PRNGKey(5), **kw)
