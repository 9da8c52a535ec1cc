"""The persistent compilation cache: set from MJX_LOCO_JAX_CACHE, on in the test suite."""

import os

import jax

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


def test_the_suite_runs_with_the_cache_on_unless_turned_off():
  # conftest.py turns the cache on (.jax_cache/tests) unless the variable is
  # set; set but empty means off.
  directory = os.environ.get(jax_cache.ENV_VAR)
  assert directory is not None  # conftest set a default
  if directory:
    assert jax.config.jax_compilation_cache_dir == directory
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 1.0


def test_unmarked_modules_compile_without_xla_optimisation(request):
  """Root conftest.py: level 0 here (unless the whole run keeps full
  optimisation), for this process and the subprocesses tests start."""
  off = not request.config.mjx_loco_xla_optimize_all
  assert jax.config.values["jax_disable_most_optimizations"] is off
  assert (os.environ.get("JAX_DISABLE_MOST_OPTIMIZATIONS") == "1") is off


def test_the_run_keeps_full_optimisation_when_asked(request):
  """The run-wide choice follows --benchmark-enable and the variable."""
  asked = (request.config.getoption("benchmark_enable") or
           os.environ.get("MJX_LOCO_TEST_OPTIMIZE", "") not in ("", "0"))
  assert request.config.mjx_loco_xla_optimize_all is bool(asked)


def test_the_cheaper_xla_cpu_flags_hold_unless_the_run_is_optimised(request):
  """Root conftest.py: the run's XLA_FLAGS carry TEST_XLA_FLAGS (reaching
  the subprocesses tests start), except in runs that keep full
  optimisation, which compile as users' programs do."""
  flags = os.environ.get("XLA_FLAGS", "").split()
  wanted = ("--xla_cpu_use_fusion_emitters=false",
            "--xla_cpu_enable_concurrency_optimized_scheduler=false")
  if request.config.mjx_loco_xla_optimize_all:
    assert request.config.mjx_loco_test_xla_flags == ()
  else:
    for f in wanted:
      assert any(x.split("=")[0] == f.split("=")[0] for x in flags), (f, flags)
