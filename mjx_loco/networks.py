"""The paper's visual-locomotion architecture as a Brax PPO network factory.

    obs['lidar']   --> MLP(32, 16, 4), ReLU --\
    obs['proprio'] --> MLP(32, 16, 4), ReLU ---+--> concat(+ obs['target']) --> head
                                               /
    policy head: MLP(256, 128) -> Gaussian parameters (Brax NormalTanhDistribution)
    value  head: MLP(512, 256) -> V(s)  (own encoders; optionally obs['privileged'])

Policy and value networks have separate parameters (as in Brax PPO). The
blind variant (``use_lidar=False``) has no LiDAR encoder at all and never
reads ``obs['lidar']``: the paper's no-LiDAR ablation.

**Normalisation.** Brax's running observation normaliser is applied only to
``NORMALIZED_KEYS`` (proprioception, target and privileged inputs). The
LiDAR scan bypasses it: it is already in [0, 1], and many of its rays read
near-constant max range, whose tiny running std would blow them up. The
training loop initialises and updates the normaliser on
``normalized_subset(obs, config)`` only (``update_normalizer``); the
networks apply it to that subset.

``NetworkConfig.normalize_lidar`` (off by default; not the paper's) puts the
scan through the running normaliser too, each ray with its own mean and a
std held at ``lidar_std_floor`` or above, so near-constant rays are not
blown up. Why: under Adam a branch learns at a speed set by its inputs'
scale, and the raw scan varies little against the standardised
proprioception's 1: along the CPU obstacle runs' rollouts the median ray's
std was 0.002-0.027 of the range and 30-50% of the rays always missed
(experiments/scan_probe.py's "scan" block;
experiments/results/normalize_lidar_obstacles_cpu_2026-12-21). There the
LiDAR features, 6 and 15 times less variable than the proprioception's
without it (linear_features_obstacles_cpu_2026-12-21), varied about as
much with it, and the policies came to depend on their scan.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
from brax.training import distribution
from brax.training import networks as brax_networks
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from flax import linen

from mjx_loco.config_numbers import store_python_numbers

LIDAR_KEY = "lidar"
PROPRIO_KEY = "proprio"
TARGET_KEY = "target"
PRIVILEGED_KEY = "privileged"
NORMALIZED_KEYS = (PROPRIO_KEY, TARGET_KEY, PRIVILEGED_KEY)
# The floor NormalTanhDistribution adds to softplus(raw scale) (Brax's default).
MIN_STD = 0.001


def _sizes(name, value):
  if not (isinstance(value, tuple) and value and all(isinstance(v, int) and v > 0 for v in value)):
    raise ValueError(f"{name}={value!r} is invalid: accepted is a non-empty tuple of positive ints")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
  """Layer sizes (the paper's by default) and variants."""

  encoder_sizes: tuple = (32, 16, 4)
  policy_sizes: tuple = (256, 128)
  value_sizes: tuple = (512, 256)
  use_lidar: bool = True
  critic_privileged: bool = False  # value net also reads obs['privileged']
  init_noise_std: float = 1.0
  # The policy head's last layer starts scaled by this: the initial policy
  # then outputs ~0 (with the env's open-loop-gait action offset: the TG's
  # trot) with a state-independent std of init_noise_std, instead of
  # random state-dependent residuals of up to +-0.7 that topple the robot
  # (Andrychowicz et al. 2021, "What matters in on-policy RL": 0.01).
  policy_head_init_scale: float = 0.01
  # ReLU on the encoders' last layer too (the paper: "ReLU for all layers").
  # Its 4 features can then all sit at 0 for every real scan: one of the
  # CPU preset's obstacle runs has a dead LiDAR encoder (every feature 0
  # on every step: experiments/scan_probe.py on
  # experiments/results/lidar_blind_obstacles_cpu_2026-12-21/full4x_seed1).
  # False: a linear last layer, whose features cannot die (on CPU it did
  # not make the policies read the scan either:
  # experiments/results/linear_features_obstacles_cpu_2026-12-21).
  encoder_activate_final: bool = True
  # The scan through the running normaliser (module doc); off: the paper's
  # [0, 1] ranges as they are. lidar_std_floor is in units of max_range:
  # 0.05 is 0.5 m at 10 m, 25 times the sensor's 2 cm range noise, so a
  # ray that nearly always misses and once hits a pillar 3 m away reads
  # -14 std ((0.3 - 1) / 0.05), not thousands.
  normalize_lidar: bool = False
  lidar_std_floor: float = 0.05
  # Upper bound on the policy's std before tanh; None: Brax's unbounded
  # softplus. Why: on the GPU preset PPO widened its noise from 0.10 to
  # 0.43-0.44 in 10 minutes (two runs, experiments/results/
  # gpu_recipe_nosym_2026-12-21_a684242), and its sampled actions came to
  # walk where its mean ones (the evaluated policy) do not. Bounded, the
  # mean action must do the walking. Applied to the raw scale before
  # Brax's softplus (monotone, so min there is min on the std); at the
  # bound the scale's gradient is 0, as with any clip.
  max_noise_std: Optional[float] = None

  def __post_init__(self):
    store_python_numbers(self)
    for name in ("use_lidar", "critic_privileged", "encoder_activate_final", "normalize_lidar"):
      if not isinstance(getattr(self, name), bool):
        raise ValueError(f"{name}={getattr(self, name)!r} is invalid: accepted values are "
                         "True or False")
    _sizes("encoder_sizes", self.encoder_sizes)
    _sizes("policy_sizes", self.policy_sizes)
    _sizes("value_sizes", self.value_sizes)
    if not self.init_noise_std > 0:
      raise ValueError(f"init_noise_std={self.init_noise_std!r} is invalid: accepted range is (0, inf)")
    if not self.policy_head_init_scale > 0:
      raise ValueError(f"policy_head_init_scale={self.policy_head_init_scale!r} is invalid: "
                       "accepted range is (0, inf)")
    if not (isinstance(self.lidar_std_floor, (int, float)) and 0.0 < self.lidar_std_floor <= 1.0):
      raise ValueError(f"lidar_std_floor={self.lidar_std_floor!r} is invalid: accepted range "
                       "is (0, 1] (units of the LiDAR's max range)")
    object.__setattr__(self, "lidar_std_floor", float(self.lidar_std_floor))
    if self.max_noise_std is not None:
      if not (isinstance(self.max_noise_std, (int, float)) and not isinstance(
          self.max_noise_std, bool) and MIN_STD < self.max_noise_std < math.inf):
        raise ValueError(f"max_noise_std={self.max_noise_std!r} is invalid: accepted is None or "
                         f"a number in ({MIN_STD}, inf) (Brax's std floor is {MIN_STD})")
      object.__setattr__(self, "max_noise_std", float(self.max_noise_std))
    if self.normalize_lidar and not self.use_lidar:
      raise ValueError("normalize_lidar=True is invalid with use_lidar=False: accepted is "
                       "False for the blind variant (it has no scan to normalise)")


def normalized_keys(config: Optional[NetworkConfig] = None) -> tuple:
  """The observation keys that go through the running normaliser."""
  lidar = config is not None and config.use_lidar and config.normalize_lidar
  return NORMALIZED_KEYS + ((LIDAR_KEY,) if lidar else ())


def normalized_subset(obs: Mapping[str, jax.Array],
                      config: Optional[NetworkConfig] = None) -> dict:
  """The observation entries that go through the running normaliser."""
  return {k: obs[k] for k in normalized_keys(config) if k in obs}


def update_normalizer(state: running_statistics.RunningStatisticsState, obs,
                      config: Optional[NetworkConfig] = None, pmap_axis_name=None):
  """Brax's running-statistics update on ``normalized_subset(obs, config)``,
  the scan's std then held at ``config.lidar_std_floor`` or above."""
  state = running_statistics.update(state, normalized_subset(obs, config),
                                    pmap_axis_name=pmap_axis_name)
  if LIDAR_KEY not in state.std:
    return state
  std = dict(state.std)
  std[LIDAR_KEY] = jnp.maximum(std[LIDAR_KEY], config.lidar_std_floor)
  return state.replace(std=std)


class VisualLocomotionNet(linen.Module):
  """Two encoders, concatenation with the target, an MLP head."""

  output_size: int
  encoder_sizes: Sequence[int]
  head_sizes: Sequence[int]
  use_lidar: bool
  use_privileged: bool = False
  encoder_activate_final: bool = True

  @linen.compact
  def __call__(self, obs, return_features: bool = False):
    """Head output; with ``return_features``, (lidar features or None, proprio features)."""
    enc = lambda name: brax_networks.MLP(layer_sizes=list(self.encoder_sizes),
                                         activation=linen.relu,
                                         activate_final=self.encoder_activate_final, name=name)
    parts = []
    lidar_feat = None
    if self.use_lidar:
      lidar_feat = enc("lidar_encoder")(obs[LIDAR_KEY])
      parts.append(lidar_feat)
    proprio_feat = enc("proprio_encoder")(obs[PROPRIO_KEY])
    parts += [proprio_feat, obs[TARGET_KEY]]
    if self.use_privileged:
      parts.append(obs[PRIVILEGED_KEY])
    if return_features:
      return lidar_feat, proprio_feat
    x = jnp.concatenate(parts, axis=-1)
    return brax_networks.MLP(layer_sizes=list(self.head_sizes) + [self.output_size],
                             activation=linen.relu, name="head")(x)


def _preprocess(obs, processor_params, preprocess_observations_fn, config):
  obs = dict(obs)
  obs.update(preprocess_observations_fn(normalized_subset(obs, config), processor_params))
  return obs


def _inverse_softplus(y: float) -> float:
  """x with softplus(x) = y > 0 (in float32, as the initial shift always was)."""
  return float(jnp.log(jnp.expm1(jnp.asarray(y))))


def _scale_last_layer(params, scale):
  """``params`` with the head's last Dense kernel and bias multiplied by ``scale``."""
  head = params["params"]["head"]
  last = f"hidden_{len(head) - 1}"
  layer = {k: v * scale for k, v in head[last].items()}
  return {**params, "params": {**params["params"], "head": {**head, last: layer}}}


def _feedforward(module: VisualLocomotionNet, observation_size, preprocess_observations_fn,
                 config: NetworkConfig, param_transform=None, last_layer_scale=1.0):
  dummy = {k: jnp.zeros((1,) + tuple(v)) for k, v in observation_size.items()}

  def init(key):
    params = module.init(key, dummy)
    return params if last_layer_scale == 1.0 else _scale_last_layer(params, last_layer_scale)

  def apply(processor_params, params, obs):
    obs = _preprocess(obs, processor_params, preprocess_observations_fn, config)
    out = module.apply(params, obs)
    return out if param_transform is None else param_transform(out)

  return brax_networks.FeedForwardNetwork(init=init, apply=apply)


def make_ppo_networks(observation_size: Mapping[str, tuple], action_size: int,
                      preprocess_observations_fn=brax_networks.types.identity_observation_preprocessor,
                      config: NetworkConfig = NetworkConfig()) -> ppo_networks.PPONetworks:
  """Brax ``PPONetworks`` with the paper's architecture (a ``network_factory``)."""
  for key in (PROPRIO_KEY, TARGET_KEY) + ((LIDAR_KEY,) if config.use_lidar else ()):
    if key not in observation_size:
      raise ValueError(f"observation_size lacks {key!r}: it has {sorted(observation_size)}")
  dist = distribution.NormalTanhDistribution(event_size=action_size, min_std=MIN_STD)
  policy = VisualLocomotionNet(output_size=dist.param_size, encoder_sizes=config.encoder_sizes,
                               head_sizes=config.policy_sizes, use_lidar=config.use_lidar,
                               encoder_activate_final=config.encoder_activate_final)
  value = VisualLocomotionNet(output_size=1, encoder_sizes=config.encoder_sizes,
                              head_sizes=config.value_sizes, use_lidar=config.use_lidar,
                              use_privileged=config.critic_privileged,
                              encoder_activate_final=config.encoder_activate_final)
  # Initial exploration noise: NormalTanhDistribution's scale is
  # softplus(raw) + MIN_STD; shift the raw scale so softplus gives init_noise_std.
  shift = _inverse_softplus(config.init_noise_std)
  raw_cap = (None if config.max_noise_std is None
             else _inverse_softplus(config.max_noise_std - MIN_STD))

  def policy_params_transform(out):
    loc, raw_scale = jnp.split(out, 2, axis=-1)
    raw_scale = raw_scale + shift
    if raw_cap is not None:
      raw_scale = jnp.minimum(raw_scale, raw_cap)
    return jnp.concatenate([loc, raw_scale], axis=-1)

  return ppo_networks.PPONetworks(
      policy_network=_feedforward(policy, observation_size, preprocess_observations_fn, config,
                                  policy_params_transform, config.policy_head_init_scale),
      value_network=_feedforward(value, observation_size, preprocess_observations_fn, config,
                                 lambda v: jnp.squeeze(v, axis=-1)),
      parametric_action_distribution=dist)


def init_normalizer(observation_size: Mapping[str, tuple],
                    config: Optional[NetworkConfig] = None):
  """Running statistics over the normalised subset of the observation."""
  return running_statistics.init_state(
      {k: jax.ShapeDtypeStruct(tuple(v), jnp.float32)
       for k, v in normalized_subset(observation_size, config).items()})


def branch_features(config: NetworkConfig, observation_size, params, obs):
  """Encoder outputs of the policy network (for tests and inspection)."""
  module = VisualLocomotionNet(output_size=1, encoder_sizes=config.encoder_sizes,
                               head_sizes=config.policy_sizes, use_lidar=config.use_lidar,
                               encoder_activate_final=config.encoder_activate_final)
  return module.apply(params, obs, return_features=True)
