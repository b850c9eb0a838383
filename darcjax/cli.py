"""What darcjax's commands share on the command line: bad input is one line on stderr and exit status 2
(before anything touches the disk), config fields are overridden by repeated
``--set section.field=value``, and output paths are checked before the work that fills them begins."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import NoReturn


def out_of_memory(err: BaseException) -> str | None:
    """What to say of a device out-of-memory error (XLA's ``RESOURCE_EXHAUSTED``) instead of its trace: the
    error's first line and what to change. None for any other error."""
    text = str(err).strip()
    if "RESOURCE_EXHAUSTED" not in text:
        return None
    return (
        f"the device ran out of memory ({text.splitlines()[0][:300]}). JAX preallocates 75% of a GPU's "
        "memory in each process: runs side by side on one card need a share each "
        "(XLA_PYTHON_CLIENT_MEM_FRACTION=0.3 for three); otherwise fewer seeds, environments, episodes or "
        "pool rows (pools.ordinary_capacity)"
    )


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``PROG: error: MESSAGE``, and exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def add_overrides(parser: argparse.ArgumentParser, help: str = "override a config field") -> None:
    """Add ``--set SECTION.FIELD=VALUE`` (repeatable; values parsed as YAML by ``config.load``)."""
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help=help)


def _creatable(folder: Path) -> str | None:
    """Why nothing can be created under ``folder`` (or its missing parents), or None if it can."""
    existing = folder.absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"{existing} is not a folder"
    try:  # the one reliable test (permissions, read-only or pseudo file systems, root): try, and leave nothing
        os.rmdir(tempfile.mkdtemp(dir=existing, prefix=".darcjax-probe-"))
    except OSError as e:
        return f"cannot create anything in {existing} ({e.strerror or e})"
    return None


def output_file_problem(path: str | Path) -> str | None:
    """Why a file cannot be written at ``path`` (its missing folders created first), or None if it can."""
    path = Path(path)
    if path.is_dir():
        return f"{path} is a folder"
    if path.exists() and not os.access(path, os.W_OK):
        return f"{path} is not writable"
    why = _creatable(path.parent)
    return None if why is None else f"{path}: {why}"


def plot_file_problem(path: str | Path) -> str | None:
    """:func:`output_file_problem`, and an image format matplotlib cannot write (by the file's suffix)."""
    suffix = Path(path).suffix.lstrip(".").lower()
    if suffix:
        from matplotlib.figure import Figure

        formats = Figure().canvas.get_supported_filetypes()
        if suffix not in formats:
            return f"{path}: matplotlib writes no .{suffix} images (it writes {', '.join(sorted(formats))})"
    return output_file_problem(path)


def folder_problem(path: str | Path) -> str | None:
    """Why files cannot be written into the folder ``path`` (created with its parents if missing), or None."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        return f"{path} is not a folder"
    if path.is_dir():
        return None if os.access(path, os.W_OK | os.X_OK) else f"{path} is not writable"
    why = _creatable(path.parent)
    return None if why is None else f"{path}: {why}"


def new_folder_problem(path: str | Path) -> str | None:
    """Why a new folder cannot be created at ``path`` (with its missing parents), or None if it can."""
    path = Path(path)
    if path.exists():
        return f"{path} already exists"
    why = _creatable(path.parent)
    return None if why is None else f"{path}: {why}"


def write_output(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path``, creating its missing folders (checked by :func:`output_file_problem`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
