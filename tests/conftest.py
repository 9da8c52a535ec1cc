"""Shared test set-up: shared models, an opt-in persistent JAX compilation cache.

MJX compiles slowly on CPU (about a minute per jitted env step), so compiled
functions are shared across tests through module fixtures and
``train.cached_run``. JAX's persistent cache is opt-in (see below).
"""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

# Opt-in only (MJX_LOCO_JAX_CACHE=DIR): writing a large executable to the
# persistent cache aborted the CI process (jax compilation_cache
# put_executable_and_time, 2026-12-14), and CI starts cold, so it gains
# little there; in-process sharing (fixtures, train.cached_run) does the work.
_CACHE = os.environ.get("MJX_LOCO_JAX_CACHE")
if _CACHE:
  jax.config.update("jax_compilation_cache_dir", _CACHE)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
