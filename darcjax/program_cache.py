"""Traced programs kept on disk, so a repeated run skips tracing as well as compiling.

JAX's persistent compilation cache (:mod:`darcjax.compile_cache`) keys an entry on the lowered program, so
even a run whose programs are all in it first traces and lowers them: seconds of Python for the chunk (the
env step, the pools and the DARC update). This module keeps each program of a run as a :mod:`jax.export`
artifact instead, named by everything the program is built from, and runs it from there: a warm start
deserialises and lowers a thin call to it (a fraction of a second) and reads the executable back from the
compilation cache.

Everything a program is built from goes into its file name (:func:`program_key`): the caller's parts (the config
without ``train.seed``, which only the programs' key inputs carry (:func:`config_part`); for a run's
programs also the demonstrations' bytes and the seeds, for an evaluation the seeds and the perturbation),
the content of darcjax's source files, Python's and the tracing libraries' versions (jax and its plugins,
jaxlib, mujoco, mujoco-mjx, flax, optax, chex, numpy, scipy), every JAX setting, and the device platform,
kind and count. A file that does not load, or whose inputs are not the caller's, is traced and written
again. darcjax's source is read when this module is imported and again when a run compiles (:func:`common`):
if it changed in between (a file edited in a running notebook), the programs are traced afresh and nothing
is read or written. Only programs on one device use it (:mod:`darcjax.programs` decides for a run's,
:mod:`darcjax.evaluate` for its evaluation); the folder is on exactly when the compilation cache is
(``--no-compile-cache`` and ``DARCJAX_COMPILE_CACHE=0`` turn both off, ``DARCJAX_PROGRAM_CACHE=0`` this one
alone), and deleting it is always safe. Its files are pickles: like the compilation cache's executables,
they are trusted as the user's own.

A program is exported as a function of its inputs' flat leaves: the pytree structures of its inputs and
outputs (flax and optax containers, which :mod:`jax.export` does not serialise) are pickled beside it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import pickle
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
from jax import export

if TYPE_CHECKING:
    from darcjax.config import Config

_FOLDER: list[Path] = []
"""The folder in use (set by :func:`use` from :func:`darcjax.compile_cache.enable`), or empty: off."""

_VERSIONED = (
    "jax",
    "jaxlib",
    "jax-cuda12-plugin",
    "jax-cuda12-pjrt",
    "jax-cuda13-plugin",
    "jax-cuda13-pjrt",
    "mujoco",
    "mujoco-mjx",
    "flax",
    "optax",
    "chex",
    "numpy",
    "scipy",
)
FORMAT = 1
"""Bumped when the file layout changes (part of every key)."""


def use(folder: str | Path | None) -> None:
    """Keep programs in ``folder`` from now on in this process (None: stop)."""
    _FOLDER.clear()
    if folder is not None:
        _FOLDER.append(Path(folder))


def folder() -> Path | None:
    """The folder in use, or None when the program cache is off."""
    return _FOLDER[0] if _FOLDER else None


def config_part(config: Config) -> dict[str, Any]:
    """``config.to_dict()`` without ``train.seed``: no program reads it (it reaches them only through their
    key inputs, which tests/test_program_cache.py checks), so runs of several seeds share their programs."""
    part = config.to_dict()
    part["train"].pop("seed")
    return part


def source_digest() -> str:
    """SHA-256 of the content of darcjax's source files (their paths inside the package and their bytes)."""
    root = Path(__file__).parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


_SOURCE_AT_IMPORT = source_digest()


def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "-"


def common() -> dict | None:
    """What every program depends on besides its own parts (the source, the versions, the JAX settings, the
    device), taken once for a run's programs; None when darcjax's source changed since this module was
    imported (what is traced now may be neither version, so nothing is read or written)."""
    source = source_digest()
    if source != _SOURCE_AT_IMPORT:
        return None
    device = jax.devices()[0]
    return {
        "format": FORMAT,
        "source": source,
        "versions": {"python": sys.version, **{n: _version(n) for n in _VERSIONED}},
        "flags": {k: str(v) for k, v in sorted(jax.config.values.items())},
        "device": [device.platform, device.device_kind, jax.device_count()],
    }


def ready() -> tuple[Path, dict] | None:
    """(the folder, :func:`common`) when the program cache is on and darcjax's source is as imported; else
    None, and the caller compiles as it would without the cache."""
    where = folder()
    shared = common() if where is not None else None
    return None if shared is None else (where, shared)


def program_key(parts: Mapping[str, Any], shared: Mapping[str, Any]) -> str:
    """Hex digest naming a program: its ``parts`` (JSON-able) and what it shares with the others
    (:func:`common`)."""
    everything = {"parts": parts, **shared}
    return hashlib.sha256(json.dumps(everything, sort_keys=True, default=str).encode()).hexdigest()[:32]


def _shapes(out_tree: Any, avals: Any) -> Any:
    """The pytree ``out_tree`` of ``jax.ShapeDtypeStruct`` for a program's flat output ``avals``."""
    return jax.tree.unflatten(out_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in avals])


class FlatProgram:
    """An executable over flat leaves, called with the program's own pytrees: ``program(*args)`` returns what
    the traced function returned. ``out_info``: its outputs' pytree of ``jax.ShapeDtypeStruct``."""

    def __init__(self, executable: Any, in_tree: Any, out_tree: Any, out_avals: Any) -> None:
        self.executable, self.in_tree, self.out_tree = executable, in_tree, out_tree
        self.out_info = _shapes(out_tree, out_avals)

    def __call__(self, *args: Any) -> Any:
        leaves, tree = jax.tree.flatten(args)
        if tree != self.in_tree:
            raise TypeError(
                f"arguments of another structure than the program's: {tree} against {self.in_tree}"
            )
        return jax.tree.unflatten(self.out_tree, self.executable(*leaves))


class PlainProgram:
    """A program compiled without the cache (:func:`compile_program`'s fallback), with ``out_info`` too."""

    def __init__(self, executable: Any, out_info: Any) -> None:
        self.executable, self.out_info = executable, out_info

    def __call__(self, *args: Any) -> Any:
        return self.executable(*args)


def _avals(leaves: list) -> list[tuple]:
    """(shape, dtype name) of each input leaf: arrays, typed keys, ``jax.ShapeDtypeStruct`` or Python scalars."""
    return [
        (tuple(x.shape), str(x.dtype)) if hasattr(x, "dtype") else ((), str(jax.numpy.asarray(x).dtype))
        for x in leaves
    ]


def _load(path: Path, in_tree: Any, leaves: list) -> tuple[export.Exported, Any] | None:
    """(exported, out_tree) from ``path``, or None: missing, unreadable, or for other inputs."""
    try:
        with open(path, "rb") as f:
            stored = pickle.load(f)
        exp = export.deserialize(bytearray(stored["exported"]))
        if stored["in_tree"] != in_tree:
            return None
        if [(tuple(a.shape), str(a.dtype)) for a in exp.in_avals] != _avals(leaves):
            return None
        return exp, stored["out_tree"]
    except Exception:  # noqa: BLE001 - any damage means: trace it again
        return None


def _export(fn: Callable, in_tree: Any, leaves: list) -> tuple[export.Exported, Any]:
    """Trace and lower ``fn`` as a function of its inputs' flat leaves; returns it and its output structure."""
    out_tree: list = []

    def flat(*xs: Any) -> list:
        out, tree = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, xs)))
        out_tree.append(tree)
        return out

    exp = export.export(jax.jit(flat))(*leaves)
    return exp, out_tree[0]


def _save(path: Path, exp: export.Exported, in_tree: Any, out_tree: Any) -> None:
    """Write atomically (another process may read or write the same program); a folder that cannot be
    written leaves the program unsaved, not the run stopped."""
    try:
        data = pickle.dumps({"exported": bytes(exp.serialize()), "in_tree": in_tree, "out_tree": out_tree})
    except Exception:  # noqa: BLE001 - a structure pickle cannot write: the program runs, unsaved
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would keep a shared cache's other users out
        os.replace(tmp, path)
    except OSError:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def compile_program(
    where: Path,
    name: str,
    fn: Callable,
    args: tuple,
    parts: Mapping[str, Any],
    shared: Mapping[str, Any],
    check: Callable[[Any], None] | None = None,
) -> FlatProgram | PlainProgram:
    """``fn`` (jitted) compiled for ``args`` (arrays or ``jax.ShapeDtypeStruct``), from the file of
    ``name``, ``parts`` and ``shared`` (:func:`common`) in ``where`` when it has one for these inputs, else
    traced and written there. ``check``, if given, is called with the outputs' pytree of
    ``jax.ShapeDtypeStruct`` before the compile: what it raises stops the call before XLA's minutes."""

    def checked(info: Any) -> None:
        if check is not None:
            check(info)

    leaves, in_tree = jax.tree.flatten(args)
    path = where / f"{name}-{program_key({'program': name, **parts}, shared)}.jaxexport"
    loaded = _load(path, in_tree, leaves)
    if loaded is not None:
        try:
            exp, out_tree = loaded
            lowered = jax.jit(exp.call).lower(*leaves)
            info = _shapes(out_tree, exp.out_avals)
        except Exception:  # noqa: BLE001 - a file that loads but does not lower or fit: traced and written again
            loaded = None
    if loaded is not None:
        checked(info)
        try:
            return FlatProgram(lowered.compile(), in_tree, out_tree, exp.out_avals)
        except Exception:  # noqa: BLE001 - a file that lowers but does not compile: traced and written again
            pass
    try:
        exp, out_tree = _export(fn, in_tree, leaves)
        lowered = jax.jit(exp.call).lower(*leaves)
    except Exception:  # noqa: BLE001 - what jax.export refuses (a custom call it cannot promise) runs as before
        exp = None
    if exp is None:
        plain = fn.lower(*args)
        checked(plain.out_info)
        return PlainProgram(plain.compile(), plain.out_info)
    _save(path, exp, in_tree, out_tree)
    checked(_shapes(out_tree, exp.out_avals))
    return FlatProgram(lowered.compile(), in_tree, out_tree, exp.out_avals)


__all__ = [
    "FlatProgram",
    "PlainProgram",
    "common",
    "compile_program",
    "config_part",
    "folder",
    "program_key",
    "ready",
    "source_digest",
    "use",
]
