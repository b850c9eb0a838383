"""Test-wide settings: a persistent XLA compilation cache shared by the test processes and the command-line
runs they start (through ``DARCJAX_COMPILE_CACHE``), so identical programs compile once per test session; a
start-bank cache of their own (never the user's ``~/.cache/darcjax``); and one finished tiny run per test
process that the train, faults, export and data-parallel tests read (none writes into it: they copy it
first)."""

import os
import tempfile
from pathlib import Path

# XLA's backend (LLVM) optimisation off for the suite's programs, set before JAX starts its backend: compiling
# them is most of the suite's time (the whole suite from an empty cache on a 2-core CPU: 2,745 s at XLA's
# default level, 1,630 s at level 0), while the few learning checks run somewhat slower. Results differ from
# the default level's in the last bits only, so the tests that compare with episodes recorded at the default
# level (marked ``xla_default``) run in a child process at that level instead (tests/test_recorded_episodes.py);
# the command-line runs the tests start inherit the setting, so they compile what the test process compiles.
XLA_DEFAULT = os.environ.get("DARCJAX_TEST_XLA_DEFAULT") == "1"
"""True in that child: the suite runs at XLA's default backend optimisation."""
os.environ.setdefault("DARCJAX_TEST_XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
if not XLA_DEFAULT:
    os.environ["XLA_FLAGS"] = (
        f"{os.environ['DARCJAX_TEST_XLA_FLAGS']} --xla_backend_optimization_level=0".strip()
    )

import jax  # noqa: E402
import pytest  # noqa: E402

from darcjax import xla_flags  # noqa: E402

# The commands' XLA flags in this process too (before its first computation), so that the programs it
# compiles and those of the command-line runs it starts share cache entries (XLA_FLAGS is in their key).
xla_flags.apply()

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


@pytest.fixture(autouse=True)
def _program_cache_as_found():
    """A command's ``main`` called in the test process turns the program cache on (``compile_cache.configure``);
    the tests after it must not inherit that (a monkeypatched trainer would get a program traced without
    the patch), so each test leaves it as it found it."""
    from darcjax import program_cache

    before = program_cache.folder()
    yield
    program_cache.use(before)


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


def pytest_collection_modifyitems(config: pytest.Config, items: list) -> None:
    for item in items:
        # A module's tests run on one pytest-xdist worker (``--dist loadgroup`` in pyproject.toml) unless
        # marked otherwise: they mostly build the same programs, and two workers that start one at the same
        # time (xdist hands out neighbouring tests in turn) both compile it into a still empty cache. It
        # also builds each module fixture once (the 4-device child, the mixed-layout run, the CLI export).
        if not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
    if XLA_DEFAULT:
        return
    marked = [i for i in items if i.get_closest_marker("xla_default")]
    if any(i.path.name == "test_recorded_episodes.py" for i in items):
        # it runs them in a child at XLA's default level
        config.hook.pytest_deselected(items=marked)
        items[:] = [i for i in items if not i.get_closest_marker("xla_default")]
        return
    why = "compares with episodes recorded at XLA's default level: run tests/test_recorded_episodes.py"
    for item in marked:  # selected without their runner: say so rather than fail at level 0
        item.add_marker(pytest.mark.skip(reason=f"{why} (or set DARCJAX_TEST_XLA_DEFAULT=1)"))
