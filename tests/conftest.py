"""Test-wide settings: a persistent XLA compilation cache shared by the test processes (and the command-line
runs they start), so identical programs compile once per test session, and a start-bank cache of their own
(never the user's ``~/.cache/darcjax``)."""

import os
import tempfile
from pathlib import Path

import jax

CACHE = Path(os.environ.get("DARCJAX_TEST_JAX_CACHE", Path(tempfile.gettempdir()) / "darcjax-test-jax-cache"))
CACHE.mkdir(parents=True, exist_ok=True)
os.environ["JAX_COMPILATION_CACHE_DIR"] = str(CACHE)
BANKS = Path(
    os.environ.get("DARCJAX_TEST_BANK_CACHE", Path(tempfile.gettempdir()) / "darcjax-test-bank-cache")
)
os.environ["DARCJAX_CACHE_DIR"] = str(BANKS)
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
jax.config.update("jax_compilation_cache_dir", str(CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
