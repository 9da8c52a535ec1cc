"""pytest set-up shared by tests/ and benchmarks/.

- CPU and headless EGL unless the caller chose otherwise.
- The persistent JAX compilation cache, on by default in ``.jax_cache/tests``
  (``MJX_LOCO_JAX_CACHE=DIR`` moves it, ``MJX_LOCO_JAX_CACHE=`` turns it off).
- Compiled code is released after every test module (see below).
- XLA's optimisation passes are off, and two cheaper XLA:CPU compile flags
  on, unless benchmarks are being timed (``--benchmark-enable``) or
  ``MJX_LOCO_TEST_OPTIMIZE=1`` (see below).

MJX compiles slowly on CPU (about a minute per jitted env step), so compiled
functions are shared *within* a module through module fixtures and
``train.cached_run``.
"""

import gc
import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import pytest  # noqa: E402

# The persistent compilation cache is on in tests: module fixtures and
# train.cached_run share compiled functions within a module, but
# _release_compiled_code (below) drops them when the module ends, and several
# modules compile the same tiny training step, rollout or evaluation. With
# the cache, later modules (and both xdist workers) load those executables
# from disk instead of recompiling them, even on CI's cold first run.
# MJX_LOCO_JAX_CACHE=DIR picks another directory; MJX_LOCO_JAX_CACHE= (empty)
# turns it off.
from mjx_loco import jax_cache  # noqa: E402

_ROOT = os.path.dirname(os.path.abspath(__file__))
os.environ.setdefault(jax_cache.ENV_VAR, os.path.join(_ROOT, ".jax_cache", "tests"))
CACHE_DIR = jax_cache.enable_from_env()

# What the cache did in this process, reported at the end of the session.
_CACHE_STATS = {"hits": 0, "misses": 0, "saved_s": 0.0}


def _count_cache_event(event, **_):
  if event == "/jax/compilation_cache/cache_hits":
    _CACHE_STATS["hits"] += 1
  elif event == "/jax/compilation_cache/cache_misses":
    _CACHE_STATS["misses"] += 1


def _count_cache_saving(event, duration_secs, **_):
  if event == "/jax/compilation_cache/compile_time_saved_sec":
    _CACHE_STATS["saved_s"] += float(duration_secs)


jax.monitoring.register_event_listener(_count_cache_event)
jax.monitoring.register_event_duration_secs_listener(_count_cache_saving)


# Why: on CI's 2 cold cores compiling is most of the suite's time, while
# most tests run tiny batches for a few steps. JAX's
# ``jax_disable_most_optimizations`` (XLA backend optimisation level 0, no
# expensive LLVM passes) compiles about a third faster: a cold
# tests/test_env.py::test_observation_keys_shapes_and_content took 210 s with
# MJX_LOCO_TEST_OPTIMIZE=1 and 149 s without; the suite's summed test
# durations (``--durations=0``, every module at level 0) fell from 5310 s to
# 3927 s (2026-12-20). It is part of the compile options, so the persistent
# cache keeps its executables apart from optimised ones.
# Two kinds of module keep XLA's full optimisation (``pytestmark =
# pytest.mark.xla_optimized``): those whose assertions depend on float
# rounding as users' optimised programs round (tests/test_lidar.py: the
# heightfield caster against mj_ray at grazing and vertex rays, where level
# 0's arithmetic flips a few dozen answers), and those that run long enough
# that slower code costs more than compiling saves (tests/test_terrain.py:
# 299 s -> 447 s of summed durations at level 0). Timed benchmarks
# (``--benchmark-enable``) and MJX_LOCO_TEST_OPTIMIZE=1 keep it everywhere.
# The environment variable reaches the subprocesses tests start (train CLI,
# isolated sizes).
OPTIMIZE_ENV_VAR = "MJX_LOCO_TEST_OPTIMIZE"
# The run's choice lives on pytest's config object, where tests read it too
# (``import conftest`` in a test can find benchmarks/conftest.py instead).
OPTIMIZE_ALL_ATTR = "mjx_loco_xla_optimize_all"


def _set_xla_optimisation(on: bool):
  jax.config.update("jax_disable_most_optimizations", not on)
  if on:
    os.environ.pop("JAX_DISABLE_MOST_OPTIMIZATIONS", None)
  else:
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"


# Why: two XLA:CPU flags that make the CPU compiler itself cheaper (the
# older loop emitters instead of the fusion emitters, and the default
# scheduler instead of the concurrency-optimised one). Compiling the tiny
# env's step took 13.1 / 16.2 s with them against 23.1 / 22.1 s without
# (benchmarks/compile_time.py --level0, benchmarks/results/xla_flags_2026-12-20/);
# a clean-clone .ci/run with them took 31 min 15 s of pytest and 60.9
# CPU-minutes at a2bfe0b (447 passed), against 36 min 32 s and 71.2 at
# aa05d03 without (2026-12-20, same machine; the machine is noisy, the
# CPU-minutes less so; benchmarks/RESULTS.md, "the CI suite's wall time").
# They are compile options, not semantics: every test passed with them,
# tests/test_lidar.py's rounding-exact checks included. Unlike the level-0
# switch they are read once per process, when XLA creates its CPU client, so
# they hold for the whole run (set here, before any test computes) and reach
# the subprocesses tests start through the environment. Runs that keep full
# optimisation (timed benchmarks, MJX_LOCO_TEST_OPTIMIZE=1) leave XLA_FLAGS
# as the user set it: what users' programs compile with.
TEST_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false",
                  "--xla_cpu_enable_concurrency_optimized_scheduler=false")
XLA_FLAGS_ATTR = "mjx_loco_test_xla_flags"


def _add_test_xla_flags() -> tuple:
  """Append TEST_XLA_FLAGS to XLA_FLAGS (a flag the user set wins); the ones added."""
  from jax._src import xla_bridge
  if xla_bridge.backends_are_initialized():
    raise pytest.UsageError("conftest.py: XLA's backend started before pytest_configure, so "
                            "TEST_XLA_FLAGS would not apply (something computed at import)")
  current = os.environ.get("XLA_FLAGS", "")
  named = {token.split("=")[0] for token in current.split()}
  added = tuple(f for f in TEST_XLA_FLAGS if f.split("=")[0] not in named)
  if added:
    os.environ["XLA_FLAGS"] = " ".join((current,) + added).strip()
  return added


def pytest_configure(config):
  config.addinivalue_line(
      "markers", "xla_optimized: this module compiles with XLA's full optimisation (its "
      "assertions depend on optimised rounding, or it runs long enough to need fast code)")
  timed = bool(config.getoption("benchmark_enable", default=False))
  optimize_all = timed or os.environ.get(OPTIMIZE_ENV_VAR, "") not in ("", "0")
  setattr(config, OPTIMIZE_ALL_ATTR, optimize_all)
  setattr(config, XLA_FLAGS_ATTR, () if optimize_all else _add_test_xla_flags())
  _set_xla_optimisation(optimize_all)


def pytest_report_header(config):
  level = ("on everywhere" if getattr(config, OPTIMIZE_ALL_ATTR) else
           "off except in modules marked xla_optimized")
  flags = " ".join(getattr(config, XLA_FLAGS_ATTR)) or "none added"
  return [f"XLA optimisation passes: {level} ({OPTIMIZE_ENV_VAR}=1 or --benchmark-enable: on)",
          f"XLA:CPU compile flags for tests: {flags}"]


@pytest.fixture
def no_training(monkeypatch):
  """``mjx_loco.train.train`` and ``train.load_policy`` refuse to run: for
  tests that show a script fails (or answers) before training or loading."""
  from mjx_loco import train

  def refuse(*a, **k):
    raise AssertionError("a policy was trained or loaded where the test forbids it")
  monkeypatch.setattr(train, "train", refuse)
  monkeypatch.setattr(train, "load_policy", refuse)


@pytest.fixture(autouse=True, scope="module")
def _xla_optimisation(request):
  """Per module: XLA's full optimisation where marked (or everywhere), else
  level 0. Compiled code is dropped between modules (below), so no
  executable crosses from one setting to the other."""
  optimize_all = getattr(request.config, OPTIMIZE_ALL_ATTR)
  _set_xla_optimisation(optimize_all or request.node.get_closest_marker("xla_optimized") is not None)
  yield
  _set_xla_optimisation(optimize_all)


def pytest_sessionfinish(session):
  # An xdist worker hands its counts to the controller (pytest_testnodedown);
  # xdist's own sessionfinish wrapper sends workeroutput after this runs.
  if hasattr(session.config, "workeroutput"):
    session.config.workeroutput["jax_cache_stats"] = dict(_CACHE_STATS)


_WORKER_STATS = []  # the controller's copy of each finished worker's counts


@pytest.hookimpl(optionalhook=True)  # an xdist hook: absent without xdist
def pytest_testnodedown(node, error):
  stats = getattr(node, "workeroutput", {}).get("jax_cache_stats")
  if stats:
    _WORKER_STATS.append(stats)


def pytest_terminal_summary(terminalreporter):
  if not CACHE_DIR:
    return
  stats = _WORKER_STATS or [_CACHE_STATS]  # xdist workers, else this process
  hits = sum(s["hits"] for s in stats)
  misses = sum(s["misses"] for s in stats)
  saved = sum(s["saved_s"] for s in stats)
  terminalreporter.write_line(
      f"JAX persistent compilation cache ({CACHE_DIR}): {hits} executables loaded, "
      f"{misses} compiled and written, {saved:.0f} s of compilation saved")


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
  ppo = sys.modules.get("mjx_loco.ppo")
  if ppo is not None:  # the trainers' ahead-of-time executables, which clear_caches keeps
    ppo.release_compiled()
  jax.clear_caches()
  gc.collect()
