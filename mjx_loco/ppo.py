"""PPO training loop built from Brax's pieces, with an outer loop we own.

Brax's ``ppo.train`` hides its loop and restores only parameters and the
normaliser. This module keeps Brax's math -- its networks
(``mjx_loco.networks``), ``compute_ppo_loss`` (PPO clipped loss with GAE),
``acting.generate_unroll``, ``gradients.loss_and_pgrad`` and
``running_statistics`` -- and owns the outer loop, so that:

* one iteration (unroll + normaliser update + SGD epochs) is one pmapped,
  jitted function over all local devices (data parallel, grads pmean-ed);
* the whole training state (parameters, normaliser, optimiser state, step,
  RNG, environment state) is a pytree a checkpoint can hold and resume;
* the environment's own auto-reset (a fresh task per finished episode) runs
  inside the unroll.

Layout of the per-iteration batch: every device holds ``num_envs / devices``
environments; an iteration unrolls each of them for ``unroll_length`` policy
steps and splits the (envs x time) batch by environment into
``num_minibatches`` minibatches, for ``num_updates_per_batch`` epochs.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import warnings
import weakref
from typing import Any, Callable, Mapping, Optional, Tuple

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import acting, gradients
from brax.training import types as brax_types
from brax.training.acme import running_statistics
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer

from mjx_loco import compat, networks
from mjx_loco.config_numbers import store_python_numbers

AXIS = "devices"
LR_SCHEDULES = ("none", "adaptive_kl")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """PPO hyper-parameters, sized for 100 Hz control by default."""

  num_envs: int = 8
  unroll_length: int = 20
  num_minibatches: int = 4
  num_updates_per_batch: int = 4
  learning_rate: float = 3e-4
  entropy_cost: float = 1e-3
  discounting: float = 0.99  # 100 Hz: a 1 s horizon is 0.99^100 = 0.37
  gae_lambda: float = 0.95
  clipping_epsilon: float = 0.2
  reward_scaling: float = 1.0
  max_grad_norm: float = 1.0
  normalize_advantage: bool = True
  vf_loss_coefficient: float = 0.5
  # Weight of the mirror symmetry loss on the policy mean (``symmetry``
  # module; Yu et al. 2018). 0: off, PPO's loss alone (Brax's).
  symmetry_cost: float = 0.0
  # Learning-rate schedule: "none" (constant ``learning_rate``) or
  # "adaptive_kl" (Brax's ``ppo.optimizer.adaptive_kl_learning_rate``, the
  # rsl_rl / legged_gym rule: each minibatch, the rate is divided by 1.5
  # where the KL from the acting policy exceeds 2 x ``desired_kl`` and
  # multiplied by 1.5 where it is under half of it, within [min, max]).
  # Why: with a constant rate, a CPU run four times the preset's length
  # peaked and then fell into falls, on flat ground too, as its KL per
  # minibatch climbed from 0.03 to 0.05, and its trot faded (intensity 0.31
  # -> 0.20). With adaptive KL two seeds ended at tcr 0.442 and 0.849
  # against 0.694 and 0.742: no effect shown either way
  # (experiments/results/long_cpu_runs_2026-12-21).
  learning_rate_schedule: str = "none"
  desired_kl: float = 0.01
  min_learning_rate: float = 1e-5
  max_learning_rate: float = 1e-2

  def __post_init__(self):
    # A sweep's numpy numbers are stored as Python ones and bools are refused
    # (config_numbers), so the JSON recipe and fingerprint do not depend on
    # where a value came from.
    store_python_numbers(self)
    for name in ("num_envs", "unroll_length", "num_minibatches", "num_updates_per_batch"):
      v = getattr(self, name)
      if not (isinstance(v, int) and v >= 1):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is [1, inf)")
    if self.num_envs % self.num_minibatches:
      raise ValueError(f"num_minibatches={self.num_minibatches} is invalid: it must divide "
                       f"num_envs={self.num_envs} (minibatches split the environments)")
    for name in ("discounting", "gae_lambda"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is (0, 1]")
    for name in ("learning_rate", "clipping_epsilon", "reward_scaling", "max_grad_norm"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is (0, inf)")
    for name in ("entropy_cost", "symmetry_cost"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is [0, inf)")
    if self.learning_rate_schedule not in LR_SCHEDULES:
      raise ValueError(f"learning_rate_schedule={self.learning_rate_schedule!r} is invalid: "
                       f"accepted values are {LR_SCHEDULES}")
    for name in ("desired_kl", "min_learning_rate", "max_learning_rate"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={v!r} is invalid: accepted range is (0, inf)")
    if self.learning_rate_schedule == "adaptive_kl" and not (
        self.min_learning_rate <= self.learning_rate <= self.max_learning_rate):
      raise ValueError(f"learning_rate={self.learning_rate!r} is invalid with the adaptive "
                       f"schedule's bounds: accepted range is [min_learning_rate="
                       f"{self.min_learning_rate!r}, max_learning_rate={self.max_learning_rate!r}]")

  @property
  def steps_per_iteration(self) -> int:
    return self.num_envs * self.unroll_length


@flax.struct.dataclass
class TrainingState:
  params: ppo_losses.PPONetworkParams
  normalizer: running_statistics.RunningStatisticsState
  optimizer_state: optax.OptState
  # Environment steps so far, as two uint32 halves (brax's UInt64, as the
  # normaliser's count): an int32 wraps after 2**31 steps, about two hours
  # at the GPU preset's 300k steps/s. Read it with ``env_steps_of``.
  env_steps: brax_types.UInt64
  key: jax.Array


def env_steps_of(state: TrainingState) -> int:
  """The environment steps a training state has counted, as a Python int
  (of a replicated state: its first copy)."""
  return int(jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(-1)[0], state.env_steps))


def make_optimizer(cfg: PPOConfig):
  """Clip by global norm, then Adam; with the adaptive schedule Adam's rate
  is a hyper-parameter in the optimiser state (checkpointed with it), as in
  Brax's ``ppo.train``."""
  if cfg.learning_rate_schedule == "adaptive_kl":
    adam = optax.inject_hyperparams(optax.adam)(learning_rate=cfg.learning_rate)
  else:
    adam = optax.adam(cfg.learning_rate)
  return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), adam)


def learning_rate_of(cfg: PPOConfig, optimizer_state) -> float:
  """The learning rate the next minibatch uses (of one, unreplicated, state)."""
  if cfg.learning_rate_schedule == "adaptive_kl":
    # found by name wherever the chain holds the injected Adam (optax
    # raises if no leaf, or several, is named so)
    rate = optax.tree_utils.tree_get(optimizer_state, "learning_rate")
    return float(np.asarray(rate).reshape(-1)[0])
  return cfg.learning_rate


class Trainer:
  """Compiled pieces of PPO for one environment and one config.

  ``env`` is a *wrapped* batched training env (its reset takes a batch of
  keys, and its states carry ``info['truncation']``). ``mirror``: the pair
  (observation mirror, action mirror) of the task's left-right symmetry
  (``symmetry.observation_mirror(env)``, ``functools.partial(
  symmetry.mirror_action, pmtg_config)``), needed by ``cfg.symmetry_cost > 0``.
  ``action_metrics``: a jittable map from a batch of the policy's actions
  to a dict of scalar means (e.g. ``pmtg.action_summary`` of the env-side
  action); given, each iteration logs it for the policy's mean actions and,
  with ``_sampled`` appended to each name, for the actions the unroll took
  (``action_statistics``). (The policy's std is in Brax's loss metrics
  already: ``policy_dist_mean_std``.)
  """

  def __init__(self, env, cfg: PPOConfig, net_cfg: networks.NetworkConfig,
               observation_size: Mapping[str, tuple], action_size: int,
               extra_fields: Tuple[str, ...] = ("truncation",),
               mirror: Optional[Tuple[Callable, Callable]] = None,
               action_metrics: Optional[Callable[[jax.Array], Mapping[str, jax.Array]]] = None):
    compat.install()
    if cfg.symmetry_cost > 0 and mirror is None:
      raise ValueError(f"symmetry_cost={cfg.symmetry_cost!r} is invalid without a mirror: "
                       "accepted is 0, or pass mirror=(observation mirror, action mirror)")
    self.env, self.cfg, self.net_cfg = env, cfg, net_cfg
    self.devices = jax.local_devices()
    self.num_devices = len(self.devices)
    # Several processes (jax.distributed, one per host): num_envs counts every
    # process's environments, and each process steps its share.
    self.num_processes, self.process_index = jax.process_count(), jax.process_index()
    all_devices = self.num_devices * self.num_processes
    if cfg.num_envs % all_devices:
      raise ValueError(f"num_envs={cfg.num_envs} is invalid: it must be a multiple of the "
                       f"{all_devices} devices ({self.num_processes} process(es) x "
                       f"{self.num_devices} local)")
    if (cfg.num_envs // all_devices) % cfg.num_minibatches:
      raise ValueError(f"num_minibatches={cfg.num_minibatches} is invalid: it must divide the "
                       f"{cfg.num_envs // all_devices} environments per device")
    self.observation_size = observation_size
    self.extra_fields = tuple(extra_fields)
    self.action_metrics = action_metrics
    self.network = networks.make_ppo_networks(observation_size, action_size,
                                              running_statistics.normalize, net_cfg)
    self.make_policy = ppo_networks.make_inference_fn(self.network)
    self.optimizer = make_optimizer(cfg)
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss, ppo_network=self.network, entropy_cost=cfg.entropy_cost,
        discounting=cfg.discounting, reward_scaling=cfg.reward_scaling,
        gae_lambda=cfg.gae_lambda, clipping_epsilon=cfg.clipping_epsilon,
        normalize_advantage=cfg.normalize_advantage, vf_coefficient=cfg.vf_loss_coefficient)
    if cfg.symmetry_cost > 0:
      loss_fn = functools.partial(_with_symmetry_loss, loss_fn, self.network.policy_network,
                                  cfg.symmetry_cost, *mirror)
    self._loss_and_grad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=AXIS, has_aux=True)
    self._pmapped_iteration = jax.pmap(self._iteration, axis_name=AXIS, donate_argnums=(0, 1))
    self.reset = jax.pmap(env.reset, axis_name=AXIS)
    self._identity = jax.pmap(lambda tree: tree, axis_name=AXIS)
    # The iteration compiled ahead of its first call (compile_in_background),
    # or the Future of that compilation; None: the jitted path compiles it.
    self._compiled_iteration: Optional[Any] = None
    self._compiling: Optional[concurrent.futures.Future] = None
    _TRAINERS.add(self)

  def as_pmapped(self, tree):
    """The same values with the sharding a pmap output has. Inputs placed
    otherwise (device_put_replicated, a restored checkpoint) would compile
    the iteration again once its own outputs come back in."""
    return self._identity(tree)

  def iteration(self, state, env_state):
    """One pmapped iteration. Weak types are stripped on the way in and out
    (as Brax does): a weakly typed leaf in a fresh state would otherwise
    compile the iteration a second time on its second call."""
    state, env_state = strip_weak_types((state, env_state))
    if self._compiling is not None:
      future, self._compiling = self._compiling, None
      try:
        self._compiled_iteration = future.result()
      except Exception as e:  # an optimisation only: the jitted path still works
        warnings.warn(f"the iteration's background compilation failed ({type(e).__name__}: "
                      f"{e}); compiling it on this call instead", RuntimeWarning)
    run = self._compiled_iteration or self._pmapped_iteration
    state, env_state, metrics = run(state, env_state)
    return (*strip_weak_types((state, env_state)), metrics)

  def compile_in_background(self, seed: int = 0) -> None:
    """Start compiling the iteration in a background thread (once per trainer).

    The first iteration of a run otherwise compiles on its own call, after
    the reset (the task pool's terrains, compiled and generated) and any
    evaluation before training, which compile too: XLA compiles each in
    turn. Started before them, the iteration's compilation (from the shapes
    of ``init(seed)``'s outputs, traced in that thread without running
    anything) overlaps them, and ``iteration`` then calls the compiled
    executable: the same program, the same numbers. ``train.train`` calls
    this for single-process runs unless ``background_compile=False``
    (``--no-background-compile``); multi-host runs keep the jitted path."""
    if self._compiling is None and self._compiled_iteration is None:
      self._compiling = _BACKGROUND.submit(
          lambda: self._pmapped_iteration.lower(*self.input_specs(seed)).compile())

  def input_specs(self, seed: int = 0):
    """Shapes and dtypes (weak types stripped) of ``init(seed)``'s outputs,
    as ``iteration`` takes them; traced, nothing runs or compiles."""
    state, env_keys = jax.eval_shape(lambda: self._initial(seed))
    state = jax.tree_util.tree_map(
        lambda s: jax.ShapeDtypeStruct((self.num_devices,) + s.shape, s.dtype), state)
    env_state = jax.eval_shape(self.reset, env_keys)
    return jax.tree_util.tree_map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype),
                                  (state, env_state))

  def release_compiled(self) -> None:
    """Drop the ahead-of-time executable (the next iteration compiles again)."""
    if self._compiling is not None:
      # wait for it (nothing compiles on after the drop); a failure it would
      # have warned about at the next iteration is dropped with it
      concurrent.futures.wait([self._compiling])
      self._compiling = None
    self._compiled_iteration = None

  # -- state ------------------------------------------------------------------

  def _initial(self, seed: int):
    """The training state of ``seed`` (one copy) and the env keys, split by device."""
    key = jax.random.PRNGKey(seed)
    key_policy, key_value, key_env, key_train = jax.random.split(key, 4)
    params = ppo_losses.PPONetworkParams(
        policy=self.network.policy_network.init(key_policy),
        value=self.network.value_network.init(key_value))
    state = TrainingState(params=params,
                          normalizer=networks.init_normalizer(self.observation_size, self.net_cfg),
                          optimizer_state=self.optimizer.init(params),
                          env_steps=brax_types.UInt64(hi=0, lo=0),
                          key=key_train)
    # Every device of every process gets its own slice of one split: a run
    # over P processes x D devices steps the environments that one process
    # with P x D devices would (the training state is replicated everywhere).
    env_keys = jax.random.split(key_env, self.cfg.num_envs).reshape(
        (self.num_processes * self.num_devices, -1, 2))
    first = self.process_index * self.num_devices
    return state, env_keys[first:first + self.num_devices]

  def init(self, seed: int):
    """Replicated training state and sharded env state for ``seed``."""
    state, env_keys = self._initial(seed)
    # Replicated, the training key included: action noise is drawn per
    # environment from (key, global env index), so results do not depend on
    # how the environments are split over devices.
    state = compat.device_put_replicated(state, self.devices)
    env_state = self.reset(env_keys)
    return self.as_pmapped(strip_weak_types(state)), env_state

  def policy_params(self, state: TrainingState):
    """(normaliser, policy params) of device 0: what inference needs."""
    first = jax.tree_util.tree_map(lambda x: x[0], state)
    return (first.normalizer, first.params.policy)

  # -- one iteration ------------------------------------------------------------

  @staticmethod
  def _per_env_policy(batch_policy):
    """Brax's policy, with each environment's noise keyed by its global index."""
    def policy(obs, key):
      n = jax.tree_util.tree_leaves(obs)[0].shape[0]
      ids = jax.lax.axis_index(AXIS) * n + jnp.arange(n)
      keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, ids)
      return jax.vmap(batch_policy)(obs, keys)
    return policy

  def _iteration(self, state: TrainingState, env_state, _unused=None):
    cfg = self.cfg
    key, key_unroll, key_sgd = jax.random.split(state.key, 3)
    policy = self._per_env_policy(self.make_policy((state.normalizer, state.params.policy)))
    env_state, data = acting.generate_unroll(self.env, env_state, policy, key_unroll,
                                             cfg.unroll_length, extra_fields=self.extra_fields)
    # (time, envs, ...) -> (envs, time, ...): Brax's loss wants [B, T]
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)
    normalizer = networks.update_normalizer(state.normalizer, data.observation, self.net_cfg,
                                            pmap_axis_name=AXIS)
    # on a slice of the batch, with the parameters and normaliser that acted
    action_stats = {}
    if self.action_metrics is not None:
      first = jax.tree_util.tree_map(lambda x: x[:ACTION_STATS_ENVS], data)
      action_stats = action_statistics(self.network, state.normalizer, state.params.policy,
                                       first.observation, first.action, self.action_metrics)

    def minibatch(carry, batch):
      opt_state, params, k = carry
      k, k_loss = jax.random.split(k)
      (_, metrics), grads = self._loss_and_grad(params, normalizer, batch, k_loss)
      if cfg.learning_rate_schedule == "adaptive_kl":
        kl = jax.lax.pmean(metrics["kl_mean"], AXIS)
        opt_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
            opt_state, kl, cfg.desired_kl, min_learning_rate=cfg.min_learning_rate,
            max_learning_rate=cfg.max_learning_rate)
      else:
        lr = jnp.asarray(cfg.learning_rate, jnp.float32)
      metrics = dict(metrics, learning_rate=lr)
      updates, opt_state = self.optimizer.update(grads, opt_state, params)
      return (opt_state, optax.apply_updates(params, updates), k), dict(
          metrics, **gradient_metrics(grads, cfg.max_grad_norm))

    def epoch(carry, _):
      opt_state, params, k = carry
      k, k_perm, k_grad = jax.random.split(k, 3)
      n = cfg.num_minibatches
      shuffled = jax.tree_util.tree_map(
          lambda x: jax.random.permutation(k_perm, x).reshape((n, -1) + x.shape[1:]), data)
      (opt_state, params, _), metrics = jax.lax.scan(minibatch, (opt_state, params, k_grad),
                                                      shuffled)
      return (opt_state, params, k), metrics

    (opt_state, params, _), metrics = jax.lax.scan(
        epoch, (state.optimizer_state, state.params, key_sgd), None,
        length=cfg.num_updates_per_batch)
    metrics = jax.tree_util.tree_map(jnp.mean, metrics)
    metrics["reward_mean"] = jax.lax.pmean(jnp.mean(data.reward), AXIS)
    metrics.update(action_stats)
    metrics.update(episode_summary(data.extras["state_extras"]))
    new_state = TrainingState(params=params, normalizer=normalizer, optimizer_state=opt_state,
                              env_steps=state.env_steps + cfg.steps_per_iteration, key=key)
    return new_state, env_state, metrics


def gradient_metrics(grads, max_grad_norm: float) -> dict:
  """The minibatch gradient's global norm before clipping, its policy and
  value parts, and 1.0 where ``clip_by_global_norm`` scaled it down.

  Why log them: one clip covers both networks, so where the value loss's
  gradient is large (a fall penalty the critic did not foresee) the policy's
  share of the step shrinks with it."""
  policy, value = optax.global_norm(grads.policy), optax.global_norm(grads.value)
  norm = jnp.hypot(policy, value)  # the two networks are the whole tree
  return {"grad_norm": norm, "grad_norm_policy": policy, "grad_norm_value": value,
          "grad_clipped": (norm > max_grad_norm).astype(jnp.float32)}


# Environments per device whose unroll steps feed ``action_statistics`` (all
# of them below this): at 4096 envs x 20 steps, 256 x 20 samples estimate
# the batch means well, for 1/16 of a policy forward pass over the batch.
ACTION_STATS_ENVS = 256


def action_statistics(network: ppo_networks.PPONetworks, normalizer_params, policy_params,
                      observation, action, action_metrics) -> dict:
  """What the policy did in an unroll, averaged over the batch (and devices):
  ``action_metrics`` (Trainer doc) of the policy's mean actions (the
  deterministic policy's) and, as ``<name>_sampled``, of ``action``, the
  actions the unroll sampled. Why: a policy can learn to walk on its noise,
  so that its sampled actions progress and its mean ones do not (the GPU
  run of 2026-12-21 at dd4bf13); the two sets side by side show it while it
  happens. Call inside the pmapped iteration (the means are pmean-ed)."""
  dist = network.parametric_action_distribution
  logits = network.policy_network.apply(normalizer_params, policy_params, observation)
  out = dict(action_metrics(dist.mode(logits)))
  out.update({f"{k}_sampled": v for k, v in action_metrics(action).items()})
  return {k: jax.lax.pmean(v, AXIS) for k, v in out.items()}


def mirror_means(policy_network, normalizer_params, policy_params, obs, mirror_obs, mirror_act):
  """(mu(s), M_a(mu(M_s(s)))): the policy's mean action (before tanh) in each
  state, and the mirror of its mean action in the mirrored state. The two
  are equal for a mirror-symmetric policy."""
  logits = policy_network.apply(normalizer_params, policy_params, obs)
  mirrored = policy_network.apply(normalizer_params, policy_params, mirror_obs(obs))
  half = logits.shape[-1] // 2  # NormalTanhDistribution: (loc, scale) halves
  return logits[..., :half], mirror_act(mirrored[..., :half])


def symmetry_error(policy_network, normalizer_params, policy_params, obs, mirror_obs,
                   mirror_act) -> jax.Array:
  """Mean over the batch of |mu(s) - M_a(mu(M_s(s)))|^2 (summed over the
  action entries): how far the policy mean (before tanh) is from mirror
  symmetric on these observations. 0 for a symmetric policy."""
  mu, mu_mirror = mirror_means(policy_network, normalizer_params, policy_params, obs,
                               mirror_obs, mirror_act)
  return jnp.mean(jnp.sum(jnp.square(mu - mu_mirror), axis=-1))


def _with_symmetry_loss(ppo_loss, policy_network, cost, mirror_obs, mirror_act, params,
                        normalizer_params, data, rng):
  """PPO's loss plus ``cost`` x ``symmetry_error`` on the batch's
  observations (gradients through both the state and its mirror, as Yu et
  al. 2018's mirror symmetry loss)."""
  loss, metrics = ppo_loss(params, normalizer_params, data, rng)
  error = symmetry_error(policy_network, normalizer_params, params.policy, data.observation,
                         mirror_obs, mirror_act)
  loss = loss + cost * error
  return loss, {**metrics, "total_loss": loss, "symmetry_error": error}


# One worker: the ahead-of-time compilations of iterations run one at a
# time, beside the main thread's own compilations and device work.
_BACKGROUND = concurrent.futures.ThreadPoolExecutor(max_workers=1,
                                                     thread_name_prefix="ppo-compile")
_TRAINERS: "weakref.WeakSet[Trainer]" = weakref.WeakSet()


def release_compiled() -> None:
  """Drop every trainer's ahead-of-time executable. ``jax.clear_caches``
  frees what jit compiled, not these: a process that compiles many trainers
  (the test suite) calls this too."""
  for trainer in list(_TRAINERS):
    trainer.release_compiled()


def strip_weak_types(tree):
  def strip(x):
    return x.astype(x.dtype) if getattr(x, "weak_type", False) else x
  return jax.tree_util.tree_map(strip, tree)


def episode_summary(extras: Mapping[str, Any]) -> dict:
  """Sums over the episodes that ended during the unroll, across devices.

  Reads ``episode_done`` and the ``episode_metrics`` dict of final episode
  values (as the environment's wrapper records them) when present; returns
  ``episodes`` (count) and ``episode/<name>`` (sum), so the host divides once.
  """
  if "episode_done" not in extras or "episode_metrics" not in extras:
    return {}
  done = extras["episode_done"].astype(jnp.float32)
  out = {"episodes": jax.lax.psum(jnp.sum(done), AXIS)}
  for name, value in extras["episode_metrics"].items():
    out[f"episode/{name}"] = jax.lax.psum(jnp.sum(value * done), AXIS)
  return out
