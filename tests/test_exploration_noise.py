"""experiments/exploration_noise.py: the untrained-PPO noise policy and its flags
(cheap: no environment is built; the script's measurement is an evaluate call)."""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import exploration_noise  # noqa: E402

OBS = {"proprio": jnp.zeros((4096, 7))}


def test_noise_policy_is_tanh_of_zero_mean_gaussian_per_entry():
  std = jnp.asarray([0.0, 0.05, 0.2, 1.0])
  a = np.asarray(exploration_noise.noisy_policy(std, OBS, jax.random.PRNGKey(0)))
  assert a.shape == (4096, 4)
  assert np.all(a[:, 0] == 0.0)                      # std 0: exactly the open-loop trot
  assert np.all(np.abs(a) < 1.0)
  np.testing.assert_allclose(a[:, 1].std(), 0.05, rtol=0.05)   # tanh ~ identity when small
  np.testing.assert_allclose(a[:, 2].std(), np.tanh(0.2 * np.random.default_rng(0)
                                                    .standard_normal(200_000)).std(), rtol=0.05)
  assert abs(float(a.mean())) < 0.02
  b = np.asarray(exploration_noise.noisy_policy(std, OBS, jax.random.PRNGKey(1)))
  assert not np.allclose(a[:, 1:], b[:, 1:])          # a fresh draw per key (per step)


@pytest.mark.parametrize("argv,field", [(["--stds", "0.1,-0.2"], "stds"), (["--stds", ""], "stds"),
                                        (["--stds", "0.1,abc"], "stds"),
                                        (["--envs", "0"], "envs")])
def test_bad_flags_raise_before_any_environment(argv, field):
  with pytest.raises(ValueError, match=field):
    exploration_noise.main(argv)
