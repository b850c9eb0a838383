"""The MuJoCo pair darcjax runs on: ``mujoco`` and ``mujoco-mjx`` must come from one release line.

mujoco-mjx 3.17 declares ``mujoco>=3.17`` with no upper bound, so pip happily pairs it with mujoco 4.1, where
``mjx.put_model`` then fails deep inside MJX (``MjModel`` has no ``geom_solmix``). From 4.1 on the two packages
share their release number. :func:`check_installed` finds a mismatched pair before MJX is imported and says,
in one line, which versions it found and the pip command that installs the pair darcjax declares.

This module imports neither mujoco nor JAX, so the check is cheap and runs before either loads.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

PAIRED = ("mujoco", "mujoco-mjx")


class MujocoVersionError(ImportError):
    """The installed mujoco and mujoco-mjx do not belong together (or one is missing); one-line message."""


def _release(version: str) -> tuple[int, int] | None:
    m = re.match(r"(\d+)\.(\d+)", version)
    return (int(m.group(1)), int(m.group(2))) if m else None


def pair_matches(mujoco: str, mjx: str) -> bool:
    """Whether mujoco ``mujoco`` and mujoco-mjx ``mjx`` (version strings) work together: the same
    major.minor from 4.1 on; mujoco-mjx 3.17 (the last of its own numbering) with mujoco 4.0 only."""
    a, b = _release(mujoco), _release(mjx)
    if a is None or b is None:
        return False
    if b == (3, 17):
        return a == (4, 0)
    return a == b and b >= (4, 1)


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def declared_requirements() -> list[str]:
    """darcjax's own requirement strings for the pair (from its installed metadata, else from the
    ``pyproject.toml`` of a source checkout); empty when neither can be read."""
    try:
        reqs = metadata.requires("darcjax") or []
    except metadata.PackageNotFoundError:
        reqs = []
        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        if pyproject.is_file():
            import tomllib

            reqs = tomllib.loads(pyproject.read_text()).get("project", {}).get("dependencies", [])
    out = []
    for r in reqs:
        name = re.match(r"[A-Za-z0-9_.-]+", r)
        if name and name.group(0).lower().replace("_", "-") in PAIRED and "extra ==" not in r:
            out.append(r.split(";")[0].replace(" ", ""))
    return out


def fix_command() -> str:
    """The pip command that installs the pair darcjax declares."""
    reqs = declared_requirements()
    if len(reqs) != len(PAIRED):
        return "pip install --force-reinstall -e . (from the darcjax source folder)"
    return "pip install " + " ".join(f'"{r}"' for r in reqs)


def problem(mujoco: str | None, mjx: str | None) -> str | None:
    """The one-line complaint about the versions found (None for a package that is missing), or None when
    they work together."""
    if mujoco is not None and mjx is not None and pair_matches(mujoco, mjx):
        return None
    found = ", ".join(
        f"{n} {v if v is not None else 'not installed'}" for n, v in zip(PAIRED, (mujoco, mjx), strict=True)
    )
    return (
        f"darcjax needs mujoco and mujoco-mjx from one release line, found {found}; fix with: {fix_command()}"
    )


def check_installed() -> None:
    """Raise :class:`MujocoVersionError` if the installed mujoco / mujoco-mjx pair does not work together."""
    msg = problem(_installed("mujoco") or _installed("mujoco-core"), _installed("mujoco-mjx"))
    if msg is not None:
        raise MujocoVersionError(msg)


def exit_if_command_on_bad_pair() -> None:
    """For ``python -m darcjax.COMMAND``: a mismatched pair ends the command with its one-line message on
    stderr and exit status 2, before anything is imported that would fail with a traceback. Anything else
    (a notebook, a script) gets the :class:`MujocoVersionError` when it imports :mod:`darcjax.env`."""
    argv = getattr(sys, "orig_argv", [])
    if "-m" not in argv:
        return
    target = argv[argv.index("-m") + 1] if argv.index("-m") + 1 < len(argv) else ""
    if target != "darcjax" and not target.startswith("darcjax."):
        return
    try:
        check_installed()
    except MujocoVersionError as e:
        print(f"python -m {target}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
