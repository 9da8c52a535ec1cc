"""pytest set-up shared by tests/ and benchmarks/.

- CPU and headless EGL unless the caller chose otherwise.
- An opt-in persistent JAX compilation cache (``MJX_LOCO_JAX_CACHE=DIR``).
- Compiled code is released after every test module (see below).

MJX compiles slowly on CPU (about a minute per jitted env step), so compiled
functions are shared *within* a module through module fixtures and
``train.cached_run``.
"""

import gc
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import pytest  # noqa: E402

# Opt-in only: CI starts cold, so a persistent cache gains little there, and
# in-process sharing (module fixtures, train.cached_run) does the work.
from mjx_loco import jax_cache  # noqa: E402

jax_cache.enable_from_env()


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_code():
  """Drop every compiled executable when a test module ends.

  Each XLA:CPU executable holds its own memory mappings (about 3 for a tiny
  function, thousands for a training loop). A full suite in one process
  compiles hundreds of MJX functions and crossed Linux's default
  ``vm.max_map_count`` of 65,530:
  the next compile aborted the whole process (``Fatal Python error:
  Aborted`` in ``backend_compile_and_load``, benchmarks/test_bench_env.py,
  CI 2026-12-14; the same test passes alone). ``jax.clear_caches`` frees
  them even while the jitted functions live on (a later call recompiles).
  """
  yield
  jax.clear_caches()
  gc.collect()
