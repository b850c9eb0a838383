"""JAX's persistent compilation cache, on by default for every darcjax command.

XLA compiles darcjax's training program in tens of seconds on a GPU; the same program (same config, shapes,
device and versions) compiled again is read back from the cache folder in a fraction of that. The commands
call :func:`configure` with their ``--no-compile-cache`` flag; from Python (a notebook), call :func:`enable`.

Where: ``$DARCJAX_COMPILE_CACHE`` if set to a folder, else ``$XDG_CACHE_HOME/darcjax/jax`` (default
``~/.cache/darcjax/jax``). ``DARCJAX_COMPILE_CACHE=0`` (or ``off``, ``false``, ``no``) turns it off, as does
``--no-compile-cache``. Entries are keyed by JAX on the program, the device and the versions, so a stale entry is
never used; deleting the folder is always safe.

Beside it, ``FOLDER-programs`` keeps the traced programs themselves (:mod:`darcjax.program_cache`), so a
repeated run skips tracing too; it is on whenever the compilation cache is, and ``DARCJAX_PROGRAM_CACHE=0``
turns it off alone.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jax

from darcjax import program_cache

ENV_VAR = "DARCJAX_COMPILE_CACHE"
PROGRAMS_ENV_VAR = "DARCJAX_PROGRAM_CACHE"
_OFF = {"0", "off", "false", "no"}


def default_dir() -> Path:
    """The user cache folder for compiled programs."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "darcjax" / "jax"


def programs_dir(folder: Path) -> Path:
    """Where the traced programs go beside a compilation cache folder (:mod:`darcjax.program_cache`):
    ``FOLDER-programs`` (``/programs`` for the file system's root)."""
    folder = folder.resolve()
    return folder.with_name(folder.name + "-programs") if folder.name else folder / "programs"


def resolve(disabled: bool = False) -> Path | None:
    """The cache folder the environment and the flag ask for, or None when the cache is off."""
    value = os.environ.get(ENV_VAR, "").strip()
    if disabled or value.lower() in _OFF:
        return None
    return Path(value).expanduser() if value else default_dir()


def enable(path: str | Path | None = None) -> Path:
    """Turn the persistent cache on in this process, in ``path`` (default :func:`default_dir`), for every
    program however short its compile (the small ones add up at start-up), and the program cache beside it
    (:func:`programs_dir`) unless ``DARCJAX_PROGRAM_CACHE`` is off. Returns the folder."""
    folder = Path(path).expanduser() if path is not None else default_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    off = os.environ.get(PROGRAMS_ENV_VAR, "").strip().lower() in _OFF
    program_cache.use(None if off else programs_dir(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


def add_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-compile-cache`` to a command."""
    parser.add_argument(
        "--no-compile-cache",
        action="store_true",
        help=f"do not read or write the persistent compilation cache (also: {ENV_VAR}=0; "
        f"{ENV_VAR}=FOLDER moves it; default {default_dir()})",
    )


def configure(args: argparse.Namespace) -> Path | None:
    """Apply a parsed command line's choice; returns the folder in use, or None. A folder that cannot be
    created leaves the cache off, with a one-line note (a read-only home must not stop a run)."""
    folder = resolve(getattr(args, "no_compile_cache", False))
    if folder is None:
        program_cache.use(None)
        return None
    try:
        return enable(folder)
    except OSError as e:
        print(f"note: compilation cache off ({folder}: {e.strerror})", file=sys.stderr)
        program_cache.use(None)
        return None
