"""Benchmark set-up (the shared part is the repository root's conftest.py)."""


def pytest_collection_modifyitems(config, items):
  """With benchmarks disabled (the default: CI's smoke run), keep only the
  first size of each parametrised benchmark: each size is another MJX
  compile, and a smoke test only needs to show the benchmark runs."""
  disabled = (config.getoption("benchmark_disable", default=False)
              and not config.getoption("benchmark_enable", default=False))
  if not disabled:
    return
  seen, keep, drop = set(), [], []
  for item in items:
    if "benchmarks" not in str(item.fspath) or not hasattr(item, "callspec"):
      keep.append(item)
      continue
    name = (str(item.fspath), item.originalname)
    (drop if name in seen else keep).append(item)
    seen.add(name)
  if drop:
    config.hook.pytest_deselected(items=drop)
    items[:] = keep
