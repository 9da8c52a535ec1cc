"""The brax/jax compatibility layer replicates like the removed jax function."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_loco import compat


def test_device_put_replicated_stacks_one_copy_per_device():
  tree = {"a": jnp.arange(3.0), "b": (jnp.ones((2, 2)), 5)}
  devices = jax.local_devices()
  out = compat.device_put_replicated(tree, devices)
  assert out["a"].shape == (len(devices), 3)
  np.testing.assert_array_equal(np.asarray(out["a"][0]), np.arange(3.0))
  assert out["b"][1].shape == (len(devices),)
  # usable by pmap, as brax uses it
  doubled = jax.pmap(lambda t: t["a"] * 2)(out)
  np.testing.assert_array_equal(np.asarray(doubled[0]), 2 * np.arange(3.0))


def test_install_makes_the_attribute_available():
  compat.install()
  assert callable(jax.device_put_replicated)
  assert compat.install() is False  # second call: already there
