"""The mujoco / mujoco-mjx pair guard: the pairing rule, and what a user with a mismatched pair sees."""

import subprocess
import sys
from importlib import metadata

import pytest

from darcjax import versions


@pytest.mark.parametrize(
    ("mujoco", "mjx", "ok"),
    [
        ("4.1.0", "4.1.0", True),
        ("4.1.3", "4.1.0", True),  # patch releases of one line mix
        ("4.1.0", "3.17.0", False),  # the pair pip resolved on 2026-12-16
        ("4.0.1", "3.17.0", True),  # the last pair of the old numbering
        ("4.0.1", "4.1.0", False),
        ("4.2.0", "4.1.0", False),
        ("3.17.0", "3.17.0", False),
        ("4.1.0.dev0", "4.1.0", True),
        ("garbage", "4.1.0", False),
    ],
)
def test_pairing_rule(mujoco, mjx, ok):
    assert versions.pair_matches(mujoco, mjx) is ok
    assert (versions.problem(mujoco, mjx) is None) is ok


def test_problem_names_both_versions_and_a_fix():
    msg = versions.problem("4.1.0", "3.17.0")
    assert "mujoco 4.1.0" in msg and "mujoco-mjx 3.17.0" in msg and "pip install" in msg
    assert "\n" not in msg
    assert "mujoco-mjx not installed" in versions.problem("4.1.0", None)


def test_declared_pair_is_one_release_line():
    # darcjax's own bounds must allow only matching pairs: both packages bounded to the same line.
    reqs = versions.declared_requirements()
    assert sorted(r.split("<")[0].split(">")[0] for r in reqs) == ["mujoco", "mujoco-mjx"]
    bounds = {r.split("<")[0].split(">")[0]: r[len(r.split("<")[0].split(">")[0]) :] for r in reqs}
    assert bounds["mujoco"] == bounds["mujoco-mjx"]
    assert "<" in bounds["mujoco"]


def test_installed_pair_passes():
    versions.check_installed()
    assert versions.pair_matches(metadata.version("mujoco"), metadata.version("mujoco-mjx"))


@pytest.fixture
def fake_old_mjx(tmp_path):
    """A site folder whose dist-info makes ``mujoco-mjx`` read as 3.17.0 (found before the real one)."""
    info = tmp_path / "mujoco_mjx-3.17.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mujoco-mjx\nVersion: 3.17.0\n")
    return tmp_path


def _run(args, site):
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), *sys.path])}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("command", ["train", "evaluate", "export", "collect", "compare"])
def test_command_on_mismatched_pair_is_one_line_exit_2(command, fake_old_mjx, tmp_path):
    out = tmp_path / "run"
    r = _run(["-m", f"darcjax.{command}", "--out", str(out)], fake_old_mjx)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"python -m darcjax.{command}: error: ")
    assert f"mujoco {metadata.version('mujoco')}" in lines[0] and "mujoco-mjx 3.17.0" in lines[0]
    assert 'pip install "mujoco' in lines[0]
    assert not out.exists()


def test_import_on_mismatched_pair_raises(fake_old_mjx):
    r = _run(["-c", "import darcjax.env"], fake_old_mjx)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1].startswith("darcjax.versions.MujocoVersionError: ")
    assert "mujoco.mjx" not in r.stderr  # raised before MJX is imported
