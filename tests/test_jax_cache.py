"""The opt-in persistent compilation cache is set from MJX_LOCO_JAX_CACHE only."""

from mjx_loco import jax_cache


def test_cache_follows_the_environment_variable(monkeypatch, tmp_path):
  updates = {}
  monkeypatch.setattr(jax_cache.jax.config, "update", lambda k, v: updates.__setitem__(k, v))
  monkeypatch.delenv(jax_cache.ENV_VAR, raising=False)
  assert jax_cache.enable_from_env() is None and updates == {}
  monkeypatch.setenv(jax_cache.ENV_VAR, str(tmp_path))
  assert jax_cache.enable_from_env() == str(tmp_path)
  assert updates["jax_compilation_cache_dir"] == str(tmp_path)
  assert updates["jax_persistent_cache_min_entry_size_bytes"] == 0
