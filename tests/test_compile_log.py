"""benchmarks/compile_log.py sums JAX's own compile-log lines (the format is
JAX's, so the test compiles something with the logging on)."""

import json
import logging
import os
import sys

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))

import compile_log  # noqa: E402


def test_sums_what_jax_logs_for_a_fresh_compile(caplog, tmp_path):
  @jax.jit
  def f(x):
    return jnp.sin(x) * 3.0 + 1.0

  jax.config.update("jax_log_compiles", True)
  try:
    with caplog.at_level(logging.DEBUG):
      f(jnp.arange(7.0)).block_until_ready()
  finally:
    jax.config.update("jax_log_compiles", False)
  log = tmp_path / "run.log"
  log.write_text("\n".join(r.getMessage() for r in caplog.records)
                 + "\n===== 1 passed in 12.50s =====\n")
  out = tmp_path / "sums.json"
  report = compile_log.main([str(log), "--largest", "10", "--json", str(out)])
  s = report[str(log)]
  assert s["compiles"] >= 1 and s["traces"] >= 1
  assert s["compile_s"] >= 0 and s["trace_s"] >= 0
  names = [c["name"] for c in s["largest_compiles"]]
  assert "jit(f)" in names and len(names) == min(10, s["compiles"])
  assert s["pytest_wall_s"] == 12.5
  assert json.loads(out.read_text()) == report


def test_a_log_without_compile_lines_is_refused(tmp_path):
  log = tmp_path / "empty.log"
  log.write_text("nothing compiled here\n")
  with pytest.raises(ValueError, match="has no 'Finished XLA compilation'"):
    compile_log.main([str(log)])
  with pytest.raises(ValueError, match="largest=-1 is invalid"):
    compile_log.main([str(log), "--largest", "-1"])
