"""The tests marked ``xla_default`` (episodes compared bit for bit with files recorded at XLA's default
backend optimisation) in a child pytest at that level; the rest of the suite compiles at level 0
(tests/conftest.py says why)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.xdist_group("xla_default")
def test_the_recorded_episodes_hold_at_xlas_default_optimisation(tmp_path):
    env = {
        **os.environ,
        "DARCJAX_TEST_XLA_DEFAULT": "1",
        "XLA_FLAGS": os.environ["DARCJAX_TEST_XLA_FLAGS"],  # the flags the suite was started with
        # start banks built at level 0 hold other bits: the child builds its own
        "DARCJAX_TEST_BANK_CACHE": str(tmp_path / "banks"),
    }
    # only the modules that mark tests (collecting the whole suite again costs its imports)
    files = [
        str(f)
        for f in sorted((ROOT / "tests").glob("test_*.py"))
        if f.name != Path(__file__).name and "mark.xla_default" in f.read_text()
    ]
    p = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "xla_default", *files],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    # every marked test ran (none deselected or skipped away): 4 default-config cases, the mocap and the
    # randomisation recordings
    assert re.search(r"\b6 passed\b", p.stdout) and "skipped" not in p.stdout, p.stdout[-2000:]
