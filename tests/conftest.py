"""Test-wide settings: a persistent XLA compilation cache shared by the test processes and the command-line
runs they start (through ``DARCJAX_COMPILE_CACHE``), so identical programs compile once per test session; a
start-bank cache of their own (never the user's ``~/.cache/darcjax``); and one finished tiny run per test
process that the train, faults, export and data-parallel tests read (none writes into it: they copy it
first)."""

import os
import tempfile
from pathlib import Path

import jax
import pytest

CACHE = Path(os.environ.get("DARCJAX_TEST_JAX_CACHE", Path(tempfile.gettempdir()) / "darcjax-test-jax-cache"))
CACHE.mkdir(parents=True, exist_ok=True)
os.environ["JAX_COMPILATION_CACHE_DIR"] = str(CACHE)
# The command-line runs the tests start read and write the same folder (not the user's compile cache): a
# program compiled in the test process is read back by a command that builds it again.
os.environ["DARCJAX_COMPILE_CACHE"] = str(CACHE)
BANKS = Path(
    os.environ.get("DARCJAX_TEST_BANK_CACHE", Path(tempfile.gettempdir()) / "darcjax-test-bank-cache")
)
os.environ["DARCJAX_CACHE_DIR"] = str(BANKS)
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
jax.config.update("jax_compilation_cache_dir", str(CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@pytest.fixture(scope="session")
def tiny_finished(tmp_path_factory) -> Path:
    """A finished run of ``configs/quick.yaml`` with ``_tiny.TINY``: checkpoints at 84, 104, 124 and 144 env
    steps, a best one, eval.json. Read-only: a test that changes a run changes its own copy."""
    from _tiny import TINY

    from darcjax import config as cfglib
    from darcjax.train import run

    d = tmp_path_factory.mktemp("tiny_finished") / "run"
    cfg = cfglib.load(Path(__file__).parent.parent / "configs" / "quick.yaml", TINY)
    run(cfg, d, progress=False, log=lambda *_: None)
    return d


SHARED_FIXTURES = ("four_devices", "general_run", "exported")
"""Module fixtures that take half a minute or more (a 4-device child process, a mixed-layout training run, an
export through the command line): the tests that use one run on one pytest-xdist worker (``--dist
loadgroup`` in pyproject.toml), so it is built once, not once per worker."""


def pytest_collection_modifyitems(items: list) -> None:
    for item in items:
        for name in SHARED_FIXTURES:
            if name in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(name))
                break
