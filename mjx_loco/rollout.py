"""Jitted batch rollouts and evaluation of any policy on the navigation env.

A POLICY is any function ``policy(params, obs, key) -> action`` on a batch:
``obs`` is the env's observation dict with a leading env axis, ``action`` is
``(num_envs, env.action_size)``. A policy that takes a ``deterministic``
keyword gets ``evaluate``'s flag (``brax_policy`` adapts Brax's
``make_inference_fn``: deterministic = the Gaussian's mean, the paper's
evaluation). Scripted baselines: ``stand_still_policy(env)`` and
``open_loop_policy(env)`` (the open-loop PMTG trot, blind to the target)
return ``(policy, params)`` pairs of one ``constant_policy``, so they share
one compiled rollout / evaluation. Compiled functions are cached by the
env's config, the policy OBJECT and the sizes: pass the same policy object
to reuse them.

``rollout(env, policy, params, key, num_envs, num_steps, record=...)``
  Training-style: ``env.wrap_for_training`` (a fresh task per finished
  episode), ``num_steps`` policy steps, ONE compiled function (cached per
  env config, policy, sizes and record list; ``TRACE_COUNTS['rollout']``
  counts its traces). Per-episode metrics always: ``result.done`` and
  ``result.episode_metrics`` are (num_steps, num_envs), valid where done
  (``completed_episodes(result)`` extracts them). Per-step records only on
  request (memory): names from ``RECORDABLE``, each (num_steps, num_envs,
  ...), taken at the state the step's action was chosen in (after any reset),
  plus ``reward``/``done`` of the step. ``'foot_heights'`` (toe bottoms above
  the terrain, FR, FL, RR, RL) is what the paper's Figs. 5-6 plot.

``evaluate(env, policy, params, key, envs_per_family=..., ...)``
  Exactly ONE episode per environment, no auto-reset (so short failures are
  not over-counted): ``envs_per_family`` fresh tasks of each family (or the
  caller's ``tasks`` with ``labels``, e.g. held-out scenes), run until every
  episode has ended (a ``lax.while_loop``: compiled once, stops early). tcr
  and success mean +- std per family; returns an ``EvalResult`` (``.table``:
  one row dict per family plus ``'all'``; ``.episodes``: per-env arrays) and
  prints the table.
"""

from __future__ import annotations

import collections
import dataclasses
import inspect
import math
from typing import Any, Callable, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import robot, terrain
from mjx_loco.env import (EPISODE_METRICS, FALL_CAUSES, NavEnv, longest_time_limit,
                          wrap_for_training)

Policy = Callable[..., jax.Array]

# 'target' is the observation's [g_d, sin g_h, cos g_h] alone: what a study of
# the robot's heading needs, without the whole observation's memory (its
# scan: ~130 MB for 48 envs x 1200 steps).
RECORDABLE = ("reward", "done", "action", "obs", "target", "base_position", "base_rpy",
              "foot_heights", "foot_positions", "joint_angles", "goal_distance", "family")

# Traces of the compiled functions, by name (a test reads them: compile once).
TRACE_COUNTS: collections.Counter = collections.Counter()

_ROLLOUT_CACHE: dict = {}
_EVAL_CACHE: dict = {}


# ----------------------------------------------------------------------------
# Policies


def _accepts_deterministic(policy: Policy) -> bool:
  try:
    return "deterministic" in inspect.signature(policy).parameters
  except (TypeError, ValueError):
    return False


def act(policy: Policy, params, obs, key, deterministic: Optional[bool]):
  """One batch of actions; ``deterministic`` goes only to a policy that takes it
  (None: the policy's own default)."""
  if deterministic is not None and _accepts_deterministic(policy):
    return policy(params, obs, key, deterministic=deterministic)
  return policy(params, obs, key)


def _batch_size(obs) -> int:
  return jax.tree_util.tree_leaves(obs)[0].shape[0]


def constant_policy(params, obs, key):
  """The scripted baselines' policy: ``params`` IS the action, for every env."""
  del key
  params = jnp.asarray(params, jnp.float32)
  return jnp.broadcast_to(params, (_batch_size(obs),) + params.shape[-1:])


def stand_still_policy(env: NavEnv) -> tuple[Policy, jax.Array]:
  """(policy, params) holding the reset pose (PMTG at zero intensity;
  reactive: STANDING_POSE). The same compiled rollout/evaluation serves every
  scripted baseline: only ``params`` differ."""
  return constant_policy, jnp.asarray(env.stand_action())


def open_loop_policy(env: NavEnv) -> tuple[Policy, jax.Array]:
  """(policy, params) of the open-loop PMTG trot (``pmtg.OPEN_LOOP_PARAMS``,
  zero residuals): walks straight ahead, blind to the target."""
  return constant_policy, jnp.asarray(env.open_loop_action())


def brax_policy(make_inference_fn: Callable) -> Policy:
  """Adapt Brax's ``make_inference_fn(params, deterministic)`` (PPO) to the
  policy protocol; ``params`` are Brax's (normalizer, policy[, value]) tuple."""
  def policy(params, obs, key, deterministic: bool = False):
    action, _ = make_inference_fn(params, deterministic)(obs, key)
    return action
  return policy


# ----------------------------------------------------------------------------
# Rollout


class RolloutResult(NamedTuple):
  """Per-step episode bookkeeping (valid where ``done``) and optional records."""

  done: np.ndarray              # (num_steps, num_envs)
  episode_metrics: dict         # name -> (num_steps, num_envs)
  record: dict                  # name -> (num_steps, num_envs, ...)
  final_state: Any              # the wrapped env's state after the last step


def _records(nav: NavEnv, state, action, nstate, names) -> dict:
  out = {}
  data = state.pipeline_state
  for name in names:
    if name == "reward":
      out[name] = nstate.reward
    elif name == "done":
      out[name] = nstate.done
    elif name == "action":
      out[name] = action
    elif name == "obs":
      out[name] = state.obs
    elif name == "target":
      out[name] = state.obs["target"]
    elif name == "base_position":
      out[name] = data.qpos[:, :3]
    elif name == "base_rpy":
      from mjx_loco.env import _rpy
      out[name] = jnp.stack(jax.vmap(lambda q: _rpy(q[3:7])[:3])(data.qpos), axis=-1)
    elif name == "foot_heights":
      out[name] = nav.foot_heights(state)
    elif name == "foot_positions":
      out[name] = jax.vmap(robot.foot_positions)(data)
    elif name == "joint_angles":
      out[name] = data.qpos[:, 7:7 + robot.NUM_JOINTS]
    elif name == "goal_distance":
      out[name] = state.info["prev_goal_dist"]
    elif name == "family":
      out[name] = state.info["task"].family
  return out


def _check_record(record) -> tuple:
  record = tuple(record or ())
  for name in record:
    if name not in RECORDABLE:
      raise ValueError(f"record={name!r} is invalid: accepted values are {RECORDABLE}")
  return record


def _make_rollout(env: NavEnv, policy: Policy, num_envs: int, num_steps: int, record: tuple,
                  episode_length: Optional[int], deterministic: Optional[bool]):
  wrapped = wrap_for_training(env, episode_length)

  def run(params, key):
    TRACE_COUNTS["rollout"] += 1
    k_reset, k_act = jax.random.split(key)
    state = wrapped.reset(jax.random.split(k_reset, num_envs))

    def body(state, k):
      action = act(policy, params, state.obs, k, deterministic)
      nstate = wrapped.step(state, action)
      out = dict(done=nstate.done, episode_metrics=nstate.info["episode_metrics"],
                 record=_records(env, state, action, nstate, record))
      return nstate, out

    final, out = jax.lax.scan(body, state, jax.random.split(k_act, num_steps))
    return final, out

  return jax.jit(run)


def rollout(env: NavEnv, policy: Policy, params, key: jax.Array, num_envs: int, num_steps: int,
            record: Sequence[str] = (), episode_length: Optional[int] = None,
            deterministic: Optional[bool] = None) -> RolloutResult:
  """``num_steps`` policy steps of ``num_envs`` environments with fresh-task
  auto-reset (module doc). ``episode_length`` caps episodes (as in training).
  ``deterministic``: None (the policy's own default: a Brax policy samples,
  as in training) or passed to a policy that takes it (True: its mean)."""
  if not isinstance(env, NavEnv):
    raise ValueError(f"env={env!r} is invalid: accepted values are env.NavEnv instances")
  for name, v in (("num_envs", num_envs), ("num_steps", num_steps)):
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
      raise ValueError(f"{name}={v!r} is invalid: accepted range is integers in [1, inf)")
  record = _check_record(record)
  if deterministic is not None and not isinstance(deterministic, bool):
    raise ValueError(f"deterministic={deterministic!r} is invalid: accepted values are None, "
                     "True or False")
  cache_key = (env.config, policy, int(num_envs), int(num_steps), record, episode_length,
               deterministic)
  if cache_key not in _ROLLOUT_CACHE:
    _ROLLOUT_CACHE[cache_key] = _make_rollout(env, policy, int(num_envs), int(num_steps), record,
                                              episode_length, deterministic)
  final, out = _ROLLOUT_CACHE[cache_key](params, key)
  out = jax.device_get(out)
  return RolloutResult(done=np.asarray(out["done"]) > 0,
                       episode_metrics={k: np.asarray(v) for k, v in out["episode_metrics"].items()},
                       record={k: jax.tree_util.tree_map(np.asarray, v)
                               for k, v in out["record"].items()},
                       final_state=final)


def completed_episodes(result: RolloutResult) -> dict:
  """Every episode that ended during the rollout: name -> 1-D array."""
  return {k: v[result.done] for k, v in result.episode_metrics.items()}


# ----------------------------------------------------------------------------
# Evaluation


# fall_<cause>_rate: the share of episodes that ended in a fall with that
# test firing (env.FALL_CAUSES; not exclusive, so they may sum past fall_rate).
TABLE_COLUMNS = ("n", "tcr_mean", "tcr_std", "success_mean", "success_std", "fall_rate",
                 "timeout_rate", "out_of_bounds_rate", "nonfinite", "length_mean",
                 "mean_abs_action_change") + tuple(f"fall_{c}_rate" for c in FALL_CAUSES)


# The target's bearing from the start heading (counter-clockwise positive:
# left), in six bins of 60 degrees: ahead means walk on, left/right a
# quarter turn, behind a half turn. The sign matters: a policy may have
# learned to turn one way only.
BEARING_BINS = (("behind_right", -math.inf, -2 * math.pi / 3),
                ("right", -2 * math.pi / 3, -math.pi / 3),
                ("ahead_right", -math.pi / 3, 0.0),
                ("ahead_left", 0.0, math.pi / 3),
                ("left", math.pi / 3, 2 * math.pi / 3),
                ("behind_left", 2 * math.pi / 3, math.inf))


def bearing_labels(bearing) -> np.ndarray:
  """The ``BEARING_BINS`` name of each bearing (rad, in [-pi, pi]); raises on NaN."""
  b = np.asarray(bearing, np.float64)
  if not np.all(np.isfinite(b)):
    raise ValueError("bearing is invalid: accepted are finite angles (rad), got a NaN or inf")
  names = np.array([name for name, _, _ in BEARING_BINS])
  edges = np.array([hi for _, _, hi in BEARING_BINS[:-1]])
  return names[np.searchsorted(edges, b, side="right")]


@dataclasses.dataclass
class EvalResult:
  """``table``: group -> row (``TABLE_COLUMNS``); ``episodes``: per env."""

  table: dict
  episodes: dict
  labels: np.ndarray

  def by_bearing(self) -> dict:
    """The table again, grouped by where the target lay from the start
    heading (``BEARING_BINS``, in that order) instead of by family: whether
    the policy turns both ways, towards targets beside and behind it (a group
    no episode falls in is left out)."""
    labels = bearing_labels(self.episodes["bearing"])
    order = [name for name, _, _ in BEARING_BINS if name in set(labels.tolist())]
    table = _table(self.episodes, labels)
    return {g: table[g] for g in order + ["all"]}

  def format(self) -> str:
    head = f"{'group':<16}" + "".join(f"{c:>14}" for c in ("n", "tcr", "success", "fall",
                                                           "timeout", "length", "|da| rad"))
    lines = [head, "-" * len(head)]
    for group, r in self.table.items():
      lines.append(
          f"{group:<16}{r['n']:>14d}{r['tcr_mean']:>8.3f} +-{r['tcr_std']:<4.2f}"
          f"{r['success_mean']:>8.3f} +-{r['success_std']:<4.2f}{r['fall_rate']:>14.3f}"
          f"{r['timeout_rate']:>14.3f}{r['length_mean']:>14.1f}{r['mean_abs_action_change']:>14.4f}")
    return "\n".join(lines)


def _table(episodes: dict, labels: np.ndarray) -> dict:
  def row(mask):
    e = {k: v[mask] for k, v in episodes.items()}
    return dict(n=int(mask.sum()), tcr_mean=float(e["tcr"].mean()), tcr_std=float(e["tcr"].std()),
                success_mean=float(e["success"].mean()), success_std=float(e["success"].std()),
                fall_rate=float(e["fall"].mean()), timeout_rate=float(e["timeout"].mean()),
                out_of_bounds_rate=float(e["out_of_bounds"].mean()),
                nonfinite=int(e["nonfinite"].sum()), length_mean=float(e["length"].mean()),
                mean_abs_action_change=float(e["mean_abs_action_change"].mean()),
                **{f"fall_{c}_rate": float(e[f"fall_{c}"].mean()) for c in FALL_CAUSES})
  table = {}
  for group in dict.fromkeys(labels.tolist()):
    table[group] = row(labels == group)
  table["all"] = row(np.ones(labels.shape, bool))
  return table


def _make_eval(env: NavEnv, policy: Policy, num_envs: int, max_steps: int,
               deterministic: bool):
  def run(params, key, tasks, route_length):
    TRACE_COUNTS["evaluate"] += 1
    k_reset, k_act = jax.random.split(key)
    state = env.reset_from_tasks(tasks, jax.random.split(k_reset, num_envs),
                                 route_length=route_length)
    names = EPISODE_METRICS
    latched = {k: jnp.zeros((num_envs,)) for k in names + ("length",)}
    finished = jnp.zeros((num_envs,), bool)

    def cond(carry):
      _, _, finished, t, _ = carry
      return (t < max_steps) & ~jnp.all(finished)

    def body(carry):
      state, latched, finished, t, key = carry
      key, k = jax.random.split(key)
      action = act(policy, params, state.obs, k, deterministic)
      nstate = env.step_batch(state, action, max_steps)
      new = (nstate.done > 0) & ~finished
      values = dict(nstate.metrics, length=nstate.info["steps"].astype(jnp.float32))
      latched = {k: jnp.where(new, values[k], latched[k]) for k in latched}
      return nstate, latched, finished | new, t + 1, key

    _, latched, finished, steps, _ = jax.lax.while_loop(
        cond, body, (state, latched, finished, jnp.int32(0), k_act))
    return latched, finished, steps

  return jax.jit(run)


def evaluation_tasks(env: NavEnv, key: jax.Array, envs_per_family: int,
                     families: Optional[Sequence[str]] = None, difficulty=None):
  """``envs_per_family`` tasks of each family (default: those with a weight),
  each family generated by its own function; returns (tasks, labels)."""
  tc = env.config.terrain
  names = list(families) if families is not None else [terrain.FAMILIES[f]
                                                       for f in tc.active_families]
  for name in names:
    if name not in terrain.FAMILY_ID:
      raise ValueError(f"families: {name!r} is invalid: accepted values are {terrain.FAMILIES}")
  d = tc.difficulty if difficulty is None else float(difficulty)

  @jax.jit
  def gen(key):
    parts = [terrain.sample_tasks(jax.random.fold_in(key, terrain.FAMILY_ID[n]), tc,
                                  envs_per_family, d, family=terrain.FAMILY_ID[n])
             for n in names]
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)

  labels = np.repeat(np.array(names), envs_per_family)
  return gen(key), labels


def evaluate(env: NavEnv, policy: Policy, params, key: jax.Array, envs_per_family: int = 16,
             families: Optional[Sequence[str]] = None, difficulty: Optional[float] = None,
             tasks: Optional[terrain.Task] = None, labels: Optional[Sequence[str]] = None,
             deterministic: bool = True, max_steps: Optional[int] = None,
             route_lengths=None, verbose: bool = True) -> EvalResult:
  """Exactly one episode per environment (module doc).

  Args:
    env: the (unwrapped) environment.
    policy, params: the policy protocol (module doc).
    key: evaluation key (tasks, LiDAR noise, stochastic actions).
    envs_per_family: environments (episodes) per family.
    families: family names (default: every family with a weight).
    difficulty: task difficulty (default: the terrain config's).
    tasks, labels: evaluate these tasks instead (e.g. held-out scenes), one
      environment each, grouped by ``labels`` in the table.
    deterministic: passed to policies that take it (mean action).
    max_steps: cap on the episode length (default: the longest time limit
      any task of the config can get, or of these tasks and route lengths,
      so every episode ends by itself).
    route_lengths: optional (num_envs,) metres, with ``tasks``: each time
      limit allows for max(d_0, route length) (``env.reset_from_tasks``;
      ``scenes.route_lengths`` for winding scenes).
    verbose: print the table.
  """
  if not isinstance(env, NavEnv):
    raise ValueError(f"env={env!r} is invalid: accepted values are env.NavEnv instances")
  k_tasks, k_run = jax.random.split(key)
  given_tasks = tasks
  if tasks is None:
    if not isinstance(envs_per_family, (int, np.integer)) or envs_per_family < 1:
      raise ValueError(f"envs_per_family={envs_per_family!r} is invalid: accepted range is "
                       "integers in [1, inf)")
    tasks, labels = evaluation_tasks(env, k_tasks, int(envs_per_family), families, difficulty)
  else:
    n = tasks.family.shape[0]
    labels = (np.array([terrain.FAMILIES[int(f)] for f in np.asarray(tasks.family)])
              if labels is None else np.asarray(labels))
    if labels.shape != (n,):
      raise ValueError(f"labels of shape {labels.shape} are invalid: accepted is one label per "
                       f"task, shape ({n},)")
  num_envs = int(tasks.family.shape[0])
  if route_lengths is not None:
    if given_tasks is None:
      raise ValueError("route_lengths is invalid without tasks: accepted is one route length "
                       "per given task")
    route_lengths = np.asarray(route_lengths, np.float32)
    if route_lengths.shape != (num_envs,) or not np.all(route_lengths >= 0):  # NaN too
      raise ValueError(f"route_lengths of shape {route_lengths.shape} is invalid: accepted is "
                       f"one length >= 0 (or inf) per task, shape ({num_envs},)")
  if max_steps is not None:
    cap = int(max_steps)
  else:
    cap = env.config.max_time_limit_steps
    if route_lengths is not None:
      cap = max(cap, longest_time_limit(env.config, tasks, route_lengths))
  if cap < 1:
    raise ValueError(f"max_steps={max_steps!r} is invalid: accepted range is integers in [1, inf)")
  cache_key = (env.config, policy, num_envs, cap, bool(deterministic))
  if cache_key not in _EVAL_CACHE:
    _EVAL_CACHE[cache_key] = _make_eval(env, policy, num_envs, cap, bool(deterministic))
  route = (jnp.asarray(route_lengths) if route_lengths is not None
           else jnp.full((num_envs,), jnp.inf, jnp.float32))
  latched, finished, _ = jax.device_get(_EVAL_CACHE[cache_key](params, k_run, tasks, route))
  if not np.asarray(finished).all():
    raise RuntimeError("evaluate: some episodes did not end within max_steps (bug: the step "
                       "cap truncates every episode)")
  episodes = {k: np.asarray(v) for k, v in latched.items()}
  # the task's target bearing (rad, from the start heading) and d_0 (m),
  # host side (the compiled evaluation is unchanged): ``EvalResult.by_bearing``
  episodes["bearing"] = np.asarray(jax.device_get(tasks.bearing), np.float32)
  episodes["d0"] = np.asarray(jax.device_get(tasks.d0), np.float32)
  result = EvalResult(table=_table(episodes, labels), episodes=episodes, labels=labels)
  if verbose:
    print(result.format())
  return result
