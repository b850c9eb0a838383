"""Run a script of ``benchmarks/`` as a user would: a fresh interpreter, from the repository root."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_script(script: str, *args: str) -> list[str]:
    """``python benchmarks/SCRIPT ARGS...``; asserts it exits 0 and returns its stdout's lines."""
    r = subprocess.run(
        [sys.executable, f"benchmarks/{script}", *args], capture_output=True, text=True, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()
