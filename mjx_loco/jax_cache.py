"""The persistent JAX compilation cache (``MJX_LOCO_JAX_CACHE=DIR``).

MJX compiles slowly (about a minute per jitted env step on CPU); with the
variable set, ``python -m mjx_loco.train`` keeps compiled executables in DIR
across processes (e.g. from one ``--resume`` device command to the next on
the same machine). Off by default for the library (a user's first run gains
nothing from an empty cache); the test suite's conftest.py turns it on in
``.jax_cache/tests`` unless the variable is set (empty: off).
"""

from __future__ import annotations

import os
from typing import Optional

import jax

ENV_VAR = "MJX_LOCO_JAX_CACHE"


def enable_from_env() -> Optional[str]:
  """Point JAX's persistent cache at ``$MJX_LOCO_JAX_CACHE``; the directory, or None if unset."""
  directory = os.environ.get(ENV_VAR)
  if directory:
    jax.config.update("jax_compilation_cache_dir", directory)
    # cache every compile that takes a second or more, whatever its size
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return directory or None
