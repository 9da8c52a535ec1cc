"""Policies Modulating Trajectory Generators (PMTG) and the reactive baseline.

The paper's locomotion component (Escontrela et al. 2020, after Iscen et al.
2018): the policy outputs trajectory-generator (TG) parameters and a residual,
and the joint targets are ``a_t = mu_tg + mu_fb``. Its ablation, the reactive
policy, outputs joint targets around the standing pose directly. Both are
selected by ``PMTGConfig.action_mode`` and both clip targets to the joint
limits. Equations: ``shared/reference/FACTS.md`` section 2.

THE ENVIRONMENT'S ENTRY POINTS (once per policy step, jit/vmap-able):

    tg_state = initial_tg_state()                        # at reset
    targets, tg_state, tg_obs = action_to_targets(config, action, tg_state, dt)
    data = robot.physics_step(mx, data, hfield, targets, physics)

with ``dt = physics.control_dt``, ``action`` of ``action_size(config)`` dims
and ``tg_obs`` of ``tg_observation_size(config)`` dims (the paper's s_TG).

Action layout (``action_mode='pmtg'``, 16 dims)::

    [0] frequency            Hz, in frequency_range
    [1] intensity            in intensity_range (scales stride and foot lift)
    [2] walking_height       rad of leg extension, in walking_height_range
    [3] swing_stance_ratio   swing speed / stance speed, in swing_stance_ratio_range
    [4:16] residuals         rad, +-residual_scale, joint order FR, FL, RR, RL
                             x (abduction, hip, knee)
    [16] steer               in [-1, 1], only with ``steering > 0`` (17 dims)

``action_mode='reactive'`` (12 dims): targets = STANDING_POSE + reactive_scale
* squash(action), same joint order.

Squashing (``PMTGConfig.squash``): each action entry u is first mapped into
[-1, 1] by ``s = tanh(u)`` (``'tanh'``: for unbounded policy outputs, a zero
output gives the middle of every range) or ``s = clip(u, -1, 1)`` (``'clip'``:
for policies whose outputs are already bounded, e.g. Brax PPO's default
``NormalTanhDistribution``, which applies tanh itself -- a second tanh would
leave the ends of every range out of reach). Then a TG parameter in
[lo, hi] is ``lo + (hi - lo) * (s + 1) / 2`` and a residual is
``residual_scale * s``.

The trajectory generator (bullet3's ``tg_simple.py`` / ``controller_simple.py``):

* One phase integrator phi in [0, 2 pi). Stance is phi < pi, swing phi >= pi.
  Time runs uniformly through the cycle fraction tau in [0, 1); stance takes
  the first ``r / (r + 1)`` of it, so phi advances by
  ``2 pi f dt (r + 1) / (2 r)`` in stance and ``2 pi f dt (r + 1) / 2`` in swing
  (r = swing_stance_ratio). A leg with gait offset o is at cycle fraction
  tau + o (offsets are fractions of the cycle *time*, as in tg_simple).
* Per leg, in (swing, extend) leg space:
  ``swing = I (center_swing + swing_amplitude cos phi)``,
  ``extend = h + I A(phi) sin phi``, ``A = lift_amplitude`` in swing and
  ``stance_amplitude`` in stance. sin phi < 0 in swing, so the leg shortens.
* Steering (``PMTGConfig.steering = k > 0``, not in the paper's TG): the
  swing of the right legs is scaled by ``1 + k * steer`` and of the left legs
  by ``1 - k * steer``. The longer strides of one side yaw the trunk towards
  the other side, so steer > 0 turns left (counter-clockwise, towards a
  positive target heading g_h) and steer < 0 turns right. Zero steer is the
  paper's TG exactly. Why it exists: without it the TG walks only straight,
  and a turn must come from phase-locked residuals. A policy trained on the
  GPU preset learned such a turn to the left only. On flat ground it reached
  the targets to its left and behind it (by a left half turn), and missed
  nearly all the targets to its right, even those ahead
  (experiments/results/gpu_fast_2026-12-20_0a2ce1f/README.md). One symmetric
  entry makes both turns the two signs of one output.
* The observed phase (``tg_observation``) is the integrator's, i.e. the
  phase of FL, whose offset is 0 in every gait. The TG leaves abduction at 0;
  only the residuals move it.
* Laikago mapping (SDK convention, measured on our model): ``abduction = 0``,
  ``hip = pi/4 - swing - extend/2``, ``knee = -pi/2 + extend``. With this
  mapping ``swing`` is exactly the angle of the hip-to-toe line from vertical
  (positive = foot forward) and the hip-to-toe distance is
  ``2 L cos(pi/4 - extend/2)`` (L = 0.25 m thigh = calf), see ``foot_in_hip_frame``.

Open loop, ``OPEN_LOOP_PARAMS`` (trot, f = 3 Hz, I = 0.3, h = 0.32, r = 3)
walk the MJX Laikago ~4.5 m in 10 s on flat ground (tests/test_pmtg.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import robot
from mjx_loco.config_numbers import store_python_numbers

TWO_PI = 2.0 * math.pi
LINK_LENGTH = 0.25  # thigh = calf length, FACTS.md section 3

ACTION_MODES = ("pmtg", "reactive")
SQUASHES = ("tanh", "clip")
TG_PARAM_NAMES = ("frequency", "intensity", "walking_height", "swing_stance_ratio")
NUM_TG_PARAMS = len(TG_PARAM_NAMES)

# Gait offsets as published (fraction of a cycle, legs FL, RL, FR, RR) ...
_PUBLISHED_LEG_ORDER = ("FL", "RL", "FR", "RR")
_PUBLISHED_OFFSETS = {
    "walk": (0.0, 0.25, 0.5, 0.75),
    "trot": (0.0, 0.5, 0.5, 0.0),
    "pace": (0.0, 0.0, 0.5, 0.5),
    "bound": (0.0, 0.5, 0.0, 0.5),
}
# ... re-indexed into our leg order FR, FL, RR, RL by name, not by position.
GAIT_OFFSETS = {
    gait: tuple(offsets[_PUBLISHED_LEG_ORDER.index(leg)] for leg in robot.LEGS)
    for gait, offsets in _PUBLISHED_OFFSETS.items()
}
GAITS = tuple(GAIT_OFFSETS)


def _check_range(name: str, value, lower: float = -math.inf, upper: float = math.inf,
                 lower_open: bool = False) -> None:
  """A (lo, hi) pair of finite floats with lower <= lo <= hi <= upper."""
  ok = (isinstance(value, tuple) and len(value) == 2
        and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value))
  if ok:
    lo, hi = value
    ok = lo <= hi and (lo > lower if lower_open else lo >= lower) and hi <= upper
  if not ok:
    bracket = "(" if lower_open else "["
    raise ValueError(
        f"{name}={value!r} is invalid: accepted is a tuple (lo, hi) of finite "
        f"floats with lo <= hi inside {bracket}{lower}, {upper}]")


def _check_scalar(name: str, value, lower: float = -math.inf, upper: float = math.inf) -> None:
  if not (isinstance(value, (int, float)) and math.isfinite(value) and lower <= value <= upper):
    raise ValueError(f"{name}={value!r} is invalid: accepted range is [{lower}, {upper}]")


@dataclasses.dataclass(frozen=True)
class PMTGConfig:
  """Static configuration of the locomotion action space (hashable: jit-static).

  Attributes:
    action_mode: ``'pmtg'`` (TG parameters + residuals) or ``'reactive'``
      (joint targets around the standing pose; the paper's ablation).
    gait: leg phase offsets, one of ``GAITS``.
    squash: how an action entry is mapped into [-1, 1] (module doc).
    frequency_range: gait frequency f in Hz (FACTS: [2, 4]).
    intensity_range: I, scales stride and lift (FACTS: [0, 1]).
    walking_height_range: leg extension h at rest, rad. 0.32 is the standing
      pose's leg length (0.405 m hip-to-toe); the default range is centred
      there so a zero policy output keeps the standing height.
    swing_stance_ratio_range: r = swing speed / stance speed; stance lasts
      r / (r + 1) of a cycle. tg_simple's bounds are [0.2, 5].
    residual_scale: residual bound in rad (FACTS: 0.35).
    reactive_scale: reactive action bound around the standing pose, rad.
      The default 1.0 lets the reactive policy reach most of the range the
      TG + residual can (TG swing of +-0.5 rad plus residuals).
    steering: k in [0, 1], the stride difference between the sides at full
      steer as a fraction of the stride (module doc); 0 (default, the
      paper's TG): no steer entry in the action.
    swing_amplitude, lift_amplitude, stance_amplitude, center_swing: the
      TG's leg-trajectory shape (bullet3 controller_simple defaults: 0.5,
      0.9, -0.02, 0). lift_amplitude is the swing height at I = 1, in rad
      of leg extension.
  """

  action_mode: str = "pmtg"
  gait: str = "trot"
  squash: str = "tanh"
  frequency_range: tuple = (2.0, 4.0)
  intensity_range: tuple = (0.0, 1.0)
  walking_height_range: tuple = (0.02, 0.62)
  swing_stance_ratio_range: tuple = (0.5, 4.0)
  residual_scale: float = 0.35
  reactive_scale: float = 1.0
  steering: float = 0.0
  swing_amplitude: float = 0.5
  lift_amplitude: float = 0.9
  stance_amplitude: float = -0.02
  center_swing: float = 0.0

  def __post_init__(self):
    store_python_numbers(self)
    if self.action_mode not in ACTION_MODES:
      raise ValueError(f"action_mode={self.action_mode!r} is invalid: accepted values are {ACTION_MODES}")
    if self.gait not in GAITS:
      raise ValueError(f"gait={self.gait!r} is invalid: accepted values are {GAITS}")
    if self.squash not in SQUASHES:
      raise ValueError(f"squash={self.squash!r} is invalid: accepted values are {SQUASHES}")
    # Frequency must be positive: the phase only runs forwards.
    _check_range("frequency_range", self.frequency_range, 0.0, 50.0, lower_open=True)
    _check_range("intensity_range", self.intensity_range, 0.0, 2.0)
    # Extension beyond ~0.96 rad is past the knee's upper limit (-35 deg).
    _check_range("walking_height_range", self.walking_height_range, -1.2, 0.96)
    _check_range("swing_stance_ratio_range", self.swing_stance_ratio_range, 0.0, 20.0,
                 lower_open=True)
    _check_scalar("residual_scale", self.residual_scale, 0.0, math.pi)
    _check_scalar("reactive_scale", self.reactive_scale, 0.0, math.pi)
    _check_scalar("steering", self.steering, 0.0, 1.0)
    _check_scalar("swing_amplitude", self.swing_amplitude, 0.0, 1.5)
    _check_scalar("lift_amplitude", self.lift_amplitude, 0.0, 2.0)
    _check_scalar("stance_amplitude", self.stance_amplitude, -1.0, 1.0)
    _check_scalar("center_swing", self.center_swing, -1.0, 1.0)

  def param_range(self, name: str) -> tuple:
    return getattr(self, f"{name}_range")

  @property
  def leg_offsets(self) -> np.ndarray:
    """Gait offsets in our leg order FR, FL, RR, RL, fractions of a cycle."""
    return np.asarray(GAIT_OFFSETS[self.gait], np.float32)


class TGParams(NamedTuple):
  """TG parameters; each field a float array of the same (batch) shape.
  ``steer`` may be None: straight ahead (None is no pytree leaf, so a
  4-field batch still vmaps)."""

  frequency: jax.Array
  intensity: jax.Array
  walking_height: jax.Array
  swing_stance_ratio: jax.Array
  steer: Optional[jax.Array] = None


class TGState(NamedTuple):
  """The TG's state: the main integrator's phase in [0, 2 pi), batch shape."""

  phase: jax.Array


def initial_tg_state(phase=0.0) -> TGState:
  """TG state at reset; pass an array of phases for a batch (or random starts)."""
  return TGState(phase=jnp.mod(jnp.asarray(phase, jnp.float32), TWO_PI))


def make_tg_params(config: PMTGConfig = PMTGConfig(), *, frequency: float, intensity: float,
                   walking_height: float, swing_stance_ratio: float,
                   steer: Optional[float] = None) -> TGParams:
  """Fixed (host-side) TG parameters, checked against the config's ranges.

  Raises ValueError naming the field for a value outside its range (e.g. a
  negative frequency). Inside jit, ranges are guaranteed by squashing instead.
  """
  values = dict(frequency=frequency, intensity=intensity, walking_height=walking_height,
                swing_stance_ratio=swing_stance_ratio)
  for name, value in values.items():
    lo, hi = config.param_range(name)
    arr = np.asarray(value, np.float64)
    if not (np.all(np.isfinite(arr)) and np.all(arr >= lo) and np.all(arr <= hi)):
      raise ValueError(f"{name}={value!r} is invalid: accepted range is [{lo}, {hi}] "
                       f"(PMTGConfig.{name}_range)")
  if steer is not None:   # None: straight ahead (the field stays None)
    arr = np.asarray(steer, np.float64)
    if not (np.all(np.isfinite(arr)) and np.all(np.abs(arr) <= 1.0)):
      raise ValueError(f"steer={steer!r} is invalid: accepted range is [-1, 1]")
    steer = jnp.asarray(steer, jnp.float32)
  return TGParams(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()}, steer=steer)


# ----------------------------------------------------------------------------
# Phase integration


def stance_fraction(swing_stance_ratio: jax.Array) -> jax.Array:
  """Fraction of the cycle time spent in stance: r / (r + 1)."""
  return swing_stance_ratio / (swing_stance_ratio + 1.0)


def phase_to_cycle_fraction(phase: jax.Array, swing_stance_ratio: jax.Array) -> jax.Array:
  """phi in [0, 2 pi) -> tau in [0, 1): piecewise linear, stance first."""
  beta = stance_fraction(swing_stance_ratio)
  in_stance = phase < math.pi
  return jnp.where(in_stance, beta * phase / math.pi,
                   beta + (1.0 - beta) * (phase - math.pi) / math.pi)


def cycle_fraction_to_phase(tau: jax.Array, swing_stance_ratio: jax.Array) -> jax.Array:
  """tau in [0, 1) -> phi in [0, 2 pi): the inverse of phase_to_cycle_fraction."""
  beta = stance_fraction(swing_stance_ratio)
  in_stance = tau < beta
  # Both branches are evaluated by where; keep the unused divisor non-zero.
  stance_phase = math.pi * tau / jnp.maximum(beta, 1e-6)
  swing_phase = math.pi + math.pi * (tau - beta) / jnp.maximum(1.0 - beta, 1e-6)
  return jnp.where(in_stance, stance_phase, swing_phase)


def advance_phase(phase: jax.Array, frequency: jax.Array, swing_stance_ratio: jax.Array,
                  dt: float) -> jax.Array:
  """One integrator step: cycle time advances by f dt, wrapping at one cycle.

  Equivalent to bullet3's piecewise integration (stance rate
  2 pi f (r+1)/(2r), swing rate 2 pi f (r+1)/2), including steps that cross
  the stance/swing boundary.
  """
  tau = phase_to_cycle_fraction(phase, swing_stance_ratio)
  tau = jnp.mod(tau + frequency * dt, 1.0)
  return jnp.mod(cycle_fraction_to_phase(tau, swing_stance_ratio), TWO_PI)


def leg_phases(phase: jax.Array, swing_stance_ratio: jax.Array,
               config: PMTGConfig = PMTGConfig()) -> jax.Array:
  """Phase of each leg (batch..., 4), order FR, FL, RR, RL.

  Offsets are fractions of cycle time, added in tau space so that every leg
  spends the same r / (r + 1) of the cycle in stance.
  """
  tau = phase_to_cycle_fraction(phase, swing_stance_ratio)[..., None]
  tau_legs = jnp.mod(tau + jnp.asarray(config.leg_offsets), 1.0)
  return cycle_fraction_to_phase(tau_legs, jnp.asarray(swing_stance_ratio)[..., None])


# ----------------------------------------------------------------------------
# Leg trajectory and the Laikago mapping


# +1 for the right legs, -1 for the left, in our leg order FR, FL, RR, RL.
LEG_SIDE = np.array([1.0 if leg.endswith("R") else -1.0 for leg in robot.LEGS], np.float32)


def swing_extend(leg_phase: jax.Array, intensity: jax.Array, walking_height: jax.Array,
                 config: PMTGConfig = PMTGConfig(),
                 steer=None) -> tuple[jax.Array, jax.Array]:
  """(swing, extend) for legs at ``leg_phase``; intensity/height/steer broadcast.

  ``steer`` scales each side's swing by ``1 +- config.steering * steer``
  (module doc); lift and stance shape are the same on both sides."""
  intensity = jnp.asarray(intensity)[..., None]
  walking_height = jnp.asarray(walking_height)[..., None]
  steer = 0.0 if steer is None else steer
  side_scale = 1.0 + config.steering * jnp.asarray(steer, jnp.float32)[..., None] * LEG_SIDE
  swing = intensity * side_scale * (config.center_swing
                                    + config.swing_amplitude * jnp.cos(leg_phase))
  in_swing = leg_phase >= math.pi
  amplitude = jnp.where(in_swing, config.lift_amplitude, config.stance_amplitude)
  extend = walking_height + intensity * amplitude * jnp.sin(leg_phase)
  return swing, extend


def leg_space_to_joints(swing: jax.Array, extend: jax.Array) -> jax.Array:
  """(batch..., 4) swing/extend -> (batch..., 12) joint angles, SDK convention."""
  abduction = jnp.zeros_like(swing)
  hip = math.pi / 4 - swing - 0.5 * extend
  knee = -math.pi / 2 + extend
  per_leg = jnp.stack([abduction, hip, knee], axis=-1)  # (..., 4, 3)
  return per_leg.reshape(per_leg.shape[:-2] + (robot.NUM_JOINTS,))


def tg_step(params: TGParams, state: TGState, dt: float,
            config: PMTGConfig = PMTGConfig()) -> tuple[jax.Array, TGState]:
  """Advance the TG by ``dt`` and return (joint targets (..., 12), new state).

  Pure; ``config`` is static. Targets are computed at the new phase (as in
  bullet3's get_actions) and clipped to the joint limits. ``params`` must lie
  in the config's ranges: ``action_to_targets`` and ``make_tg_params``
  guarantee it.
  """
  phase = advance_phase(state.phase, params.frequency, params.swing_stance_ratio, dt)
  phases = leg_phases(phase, params.swing_stance_ratio, config)
  swing, extend = swing_extend(phases, params.intensity, params.walking_height, config,
                               params.steer)
  targets = robot.clip_targets(leg_space_to_joints(swing, extend))
  return targets, TGState(phase=phase)


def tg_neutral_pose(walking_height=0.32) -> jax.Array:
  """Joint targets of the TG at zero intensity (feet under the hips).

  Not exactly robot.STANDING_POSE (hip 0.625 vs 0.67 at h = 0.32: the
  standing pose's feet are 1.8 cm behind the hips). An environment that
  resets into this pose avoids the few seconds of rocking that the step
  from STANDING_POSE to the TG's neutral leg causes at low intensity.
  """
  h = jnp.asarray(walking_height, jnp.float32)
  zeros = jnp.zeros(h.shape + (4,), jnp.float32)
  return robot.clip_targets(leg_space_to_joints(zeros, zeros + h[..., None]))


def tg_observation(state: TGState) -> jax.Array:
  """The paper's s_TG: [(cos phi + 1) / 2, (sin phi + 1) / 2], shape (..., 2)."""
  return jnp.stack([(jnp.cos(state.phase) + 1.0) / 2.0,
                    (jnp.sin(state.phase) + 1.0) / 2.0], axis=-1)


def foot_in_hip_frame(joints: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Sagittal forward kinematics: toe (x, z) relative to the hip-pitch axis.

  ``joints`` (..., 12) -> x, z each (..., 4). x forward, z up (negative below
  the hip). Planar: ignores abduction and the 0.037 m thigh offset, which do
  not change the sagittal coordinates at zero abduction.
  """
  per_leg = joints.reshape(joints.shape[:-1] + (4, 3))
  hip, knee = per_leg[..., 1], per_leg[..., 2]
  x = -LINK_LENGTH * (jnp.sin(hip) + jnp.sin(hip + knee))
  z = -LINK_LENGTH * (jnp.cos(hip) + jnp.cos(hip + knee))
  return x, z


# ----------------------------------------------------------------------------
# Policy-facing interface


def num_steer_entries(config: PMTGConfig) -> int:
  """1 where the action ends with a steer entry (PMTG with steering > 0), else 0."""
  return int(config.action_mode == "pmtg" and config.steering > 0)


def action_size(config: PMTGConfig) -> int:
  if config.action_mode != "pmtg":
    return robot.NUM_JOINTS
  return NUM_TG_PARAMS + robot.NUM_JOINTS + num_steer_entries(config)


def tg_observation_size(config: PMTGConfig) -> int:
  """2 for PMTG; 0 for the reactive baseline, which has no TG to observe."""
  return 2 if config.action_mode == "pmtg" else 0


def squash(config: PMTGConfig, action: jax.Array) -> jax.Array:
  """Policy output -> [-1, 1] (module doc: 'tanh' or 'clip')."""
  if config.squash == "tanh":
    return jnp.tanh(action)
  return jnp.clip(action, -1.0, 1.0)


def _unit_to_range(s: jax.Array, lo: float, hi: float) -> jax.Array:
  return lo + (hi - lo) * (s + 1.0) * 0.5


def decode_tg_params(config: PMTGConfig, action: jax.Array) -> TGParams:
  """The TG parameters of a PMTG action (..., action_size), each inside its
  range; the steer (in [-1, 1]) from the last entry with steering, else 0."""
  s = squash(config, action[..., :NUM_TG_PARAMS])
  steer = (squash(config, action[..., -1]) if num_steer_entries(config)
           else jnp.zeros(action.shape[:-1], jnp.float32))
  return TGParams(*(_unit_to_range(s[..., i], *config.param_range(name))
                    for i, name in enumerate(TG_PARAM_NAMES)), steer=steer)


def decode_residuals(config: PMTGConfig, action: jax.Array) -> jax.Array:
  """The residual joint offsets (..., 12) of a PMTG action, rad, within
  +-residual_scale (joint order FR, FL, RR, RL x (abduction, hip, knee))."""
  return config.residual_scale * squash(
      config, action[..., NUM_TG_PARAMS:NUM_TG_PARAMS + robot.NUM_JOINTS])


def action_summary(config: PMTGConfig, action: jax.Array) -> dict:
  """Batch means of what PMTG actions (..., action_size, env side: the
  policy's action plus the env's offset) ask for: ``tg_intensity``,
  ``tg_walking_height`` and ``residual_abs`` (mean |residual|, rad), plus
  ``steer_abs`` (mean |steer|) with steering. Jit-compatible: the training
  loop logs it each iteration for the policy's mean and sampled actions.

  Why these: a policy can drop the TG's gait (intensity towards 0) and walk
  on residuals, or stand and let its exploration noise move it; the GPU
  runs of 2026-12-20/21 did both (experiments/action_stats.py), and only the
  end of training was seen."""
  if config.action_mode != "pmtg":
    raise ValueError(f"action_mode={config.action_mode!r} is invalid for action_summary: "
                     "accepted is 'pmtg' (a reactive action has no TG to decode)")
  tg = decode_tg_params(config, action)
  out = {"tg_intensity": jnp.mean(tg.intensity),
         "tg_walking_height": jnp.mean(tg.walking_height),
         "residual_abs": jnp.mean(jnp.abs(decode_residuals(config, action)))}
  if num_steer_entries(config):
    out["steer_abs"] = jnp.mean(jnp.abs(tg.steer))
  return out


def encode_tg_params(config: PMTGConfig, params: TGParams) -> jax.Array:
  """The inverse of decode_tg_params: pre-squash action entries (..., 4).

  For open-loop rollouts through the policy interface and for initialising a
  policy's output bias at a known gait. Values at a range end map to the
  largest finite pre-image (|s| = 1 - 1e-6 for tanh).
  """
  entries = []
  for name in TG_PARAM_NAMES:
    lo, hi = config.param_range(name)
    value = jnp.asarray(getattr(params, name), jnp.float32)
    s = jnp.where(hi > lo, 2.0 * (value - lo) / max(hi - lo, 1e-12) - 1.0, 0.0)
    s = jnp.clip(s, -1.0 + 1e-6, 1.0 - 1e-6)
    entries.append(jnp.arctanh(s) if config.squash == "tanh" else s)
  return jnp.stack(entries, axis=-1)


def tg_action(config: PMTGConfig, params: TGParams, residuals=None) -> jax.Array:
  """The whole PMTG action (..., action_size) that runs the TG at ``params``
  with these residuals (rad; default 0), steer included with steering: what
  a policy outputs for an open-loop gait (``decode_tg_params`` inverts it)."""
  tg = encode_tg_params(config, params)
  batch = tg.shape[:-1]
  res = (jnp.zeros(batch + (robot.NUM_JOINTS,), jnp.float32) if residuals is None else
         jnp.asarray(residuals, jnp.float32) / max(config.residual_scale, 1e-12))
  res = jnp.clip(res, -1.0 + 1e-6, 1.0 - 1e-6)
  parts = [tg, jnp.arctanh(res) if config.squash == "tanh" else res]
  if num_steer_entries(config):
    steer = 0.0 if params.steer is None else params.steer
    st = jnp.clip(jnp.broadcast_to(jnp.asarray(steer, jnp.float32), batch),
                  -1.0 + 1e-6, 1.0 - 1e-6)[..., None]
    parts.append(jnp.arctanh(st) if config.squash == "tanh" else st)
  return jnp.concatenate(parts, axis=-1)


def action_to_targets(config: PMTGConfig, action: jax.Array, tg_state: TGState,
                      dt: float) -> tuple[jax.Array, TGState, jax.Array]:
  """THE per-policy-step call of the environment.

  (action (..., action_size), tg_state, dt = control_dt) ->
  (joint targets (..., 12) inside the joint limits, new tg_state,
  TG observation (..., tg_observation_size) of the new state).

  PMTG: targets = clip(TG(params) + residual_scale * squash(residuals)).
  Reactive: targets = clip(STANDING_POSE + reactive_scale * squash(action));
  the TG state passes through unchanged and the observation is empty.
  """
  if action.shape[-1] != action_size(config):
    raise ValueError(f"action.shape={action.shape} is invalid: the last axis must be "
                     f"{action_size(config)} for action_mode={config.action_mode!r}")
  if config.action_mode == "reactive":
    targets = jnp.asarray(robot.STANDING_POSE) + config.reactive_scale * squash(config, action)
    empty_obs = jnp.zeros(action.shape[:-1] + (0,), jnp.float32)
    return robot.clip_targets(targets), tg_state, empty_obs
  params = decode_tg_params(config, action)
  tg_targets, new_state = tg_step(params, tg_state, dt, config)
  targets = robot.clip_targets(tg_targets + decode_residuals(config, action))
  return targets, new_state, tg_observation(new_state)


# ----------------------------------------------------------------------------
# Default open-loop gait (walks the MJX Laikago; tests/test_pmtg.py measures it)

# A trot with a short, fast swing: stance is r/(r+1) = 75% of a 3 Hz cycle, so
# both diagonal pairs share the load around each touchdown. Chosen from
# sweeps in MuJoCo C (10 s, flat ground; f 1-4.5 Hz, I 0.1-0.6, h -0.2-0.6,
# r 0.5-4; trot and walk): its whole neighbourhood (f 2.5-3, I 0.25-0.35,
# h 0.25-0.4, r 2.5-3.5) walks 2-5 m with < 10 deg tilt in both physics
# presets. A symmetric trot (r = 1) mostly walks backwards or falls (the
# swing feet drag), and the walk gait (a crawl) covers < 1 m at I = 0.2 and
# mostly tips over at I >= 0.4 (the CoM sits on the support diagonal).
OPEN_LOOP_CONFIG = PMTGConfig(gait="trot")
OPEN_LOOP_PARAMS = dict(frequency=3.0, intensity=0.3, walking_height=0.32,
                        swing_stance_ratio=3.0)


# ----------------------------------------------------------------------------
# Plot: joint targets and foot heights over two cycles for each gait


def tg_rollout(config: PMTGConfig, params: TGParams, num_steps: int, dt: float,
               phase0: float = 0.0) -> tuple[jax.Array, jax.Array]:
  """Open-loop TG trajectory: (targets (T, 12), main phase (T,)) via lax.scan."""
  def body(state, _):
    targets, state = tg_step(params, state, dt, config)
    return state, (targets, state.phase)
  _, (targets, phases) = jax.lax.scan(body, initial_tg_state(phase0), None, length=num_steps)
  return targets, phases


def plot_gaits(path: str, params: TGParams, gaits=GAITS, cycles: float = 2.0,
               dt: float = 0.01, base: Optional[PMTGConfig] = None) -> None:
  """One column per gait: hip/knee targets and foot lift (sagittal FK)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  base = base or PMTGConfig()
  num_steps = int(round(cycles / float(params.frequency) / dt))
  t = np.arange(1, num_steps + 1) * dt
  # Legs that move together overlap exactly: width and dash keep both visible.
  styles = dict(FR=dict(color="tab:red", ls="-", lw=3.2),
                FL=dict(color="tab:blue", ls="--", lw=2.4),
                RR=dict(color="tab:orange", ls="-", lw=1.4),
                RL=dict(color="black", ls=":", lw=1.6))
  fig, axes = plt.subplots(3, len(gaits), figsize=(4.2 * len(gaits), 8.5), sharex=True,
                           squeeze=False)
  for col, gait in enumerate(gaits):
    config = dataclasses.replace(base, gait=gait)
    targets, _ = tg_rollout(config, params, num_steps, dt)
    targets = np.asarray(targets)
    _, z = foot_in_hip_frame(jnp.asarray(targets))
    z = np.asarray(z)
    lift = z - z.min(axis=0, keepdims=True)  # above the lowest point of each toe's path
    for leg_i, leg in enumerate(robot.LEGS):
      axes[0, col].plot(t, targets[:, 3 * leg_i + 1], label=leg, **styles[leg])
      axes[1, col].plot(t, targets[:, 3 * leg_i + 2], label=leg, **styles[leg])
      axes[2, col].plot(t, 100 * lift[:, leg_i], label=leg, **styles[leg])
    axes[0, col].set_title(f"{gait} (offsets FR,FL,RR,RL = {GAIT_OFFSETS[gait]})", fontsize=9)
    axes[2, col].set_xlabel("time [s]")
  axes[0, 0].set_ylabel("hip target [rad]")
  axes[1, 0].set_ylabel("knee target [rad]")
  axes[2, 0].set_ylabel("toe height above its lowest point [cm]\n(sagittal FK of the targets)")
  axes[0, 0].legend(fontsize=8, ncol=4, loc="upper right")
  fig.suptitle(
      f"PMTG open loop: f={float(params.frequency):g} Hz, I={float(params.intensity):g}, "
      f"h={float(params.walking_height):g} rad, r={float(params.swing_stance_ratio):g} "
      f"(stance {float(stance_fraction(params.swing_stance_ratio)):.0%} of a cycle), dt={dt:g} s")
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(argv=None) -> None:
  p = argparse.ArgumentParser(
      prog="python -m mjx_loco.pmtg",
      description="Plot PMTG joint-target and foot-height traces for each gait.")
  p.add_argument("--plot", required=True, metavar="PNG", help="output image path")
  p.add_argument("--gaits", nargs="+", default=list(GAITS), choices=GAITS,
                 help="gaits to plot, one column each (default: all)")
  d = OPEN_LOOP_PARAMS
  p.add_argument("--frequency", type=float, default=d["frequency"], help="gait frequency, Hz")
  p.add_argument("--intensity", type=float, default=d["intensity"],
                 help="intensity I (stride and lift scale)")
  p.add_argument("--walking-height", type=float, default=d["walking_height"],
                 help="walking height h, rad of leg extension")
  p.add_argument("--swing-stance-ratio", type=float, default=d["swing_stance_ratio"],
                 help="swing speed / stance speed r (stance lasts r/(r+1) of a cycle)")
  p.add_argument("--cycles", type=float, default=2.0, help="gait cycles to plot")
  p.add_argument("--dt", type=float, default=0.01, help="TG step (policy control dt), s")
  args = p.parse_args(argv)
  config = PMTGConfig()
  params = make_tg_params(config, frequency=args.frequency, intensity=args.intensity,
                          walking_height=args.walking_height,
                          swing_stance_ratio=args.swing_stance_ratio)
  plot_gaits(args.plot, params, tuple(args.gaits), args.cycles, args.dt, config)
  print(f"wrote {args.plot}")


if __name__ == "__main__":
  main()
