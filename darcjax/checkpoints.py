"""Orbax checkpoints of a run: the last few full train states, and apart the best agent by evaluation.

Layout inside a run folder::

    checkpoints/<env_steps>/   full TrainState (pools left out when too big), the agent alone, meta.json,
                               and ``sha256.json``: the SHA-256 of every other file of the checkpoint
    best/<env_steps>/          the agent state with the best evaluation success so far, meta.json, sha256.json

The agent is stored on its own beside the full state so evaluation and export restore it without
knowing the shapes of the pools and environments.

Orbax writes each checkpoint into a temporary folder and renames it when complete, so a run killed mid-write
leaves the previous checkpoints intact and :meth:`Checkpoints.latest` never sees the partial one. The
checksums are written (through a rename) once orbax has finished, and every restore checks the files it
reads against them first: a byte changed, a file cut short or missing (a kill during orbax's deletion of an
old checkpoint, a bad disk) raises :class:`CheckpointError` naming the file, and
:meth:`Checkpoints.restore_newest` falls back to the previous checkpoint. A checkpoint without checksums
counts as damaged (killed between orbax's rename and the checksums), except in a run none of whose
checkpoints has any (written by a darcjax before checksums), which is read unchecked and said so.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

SUMS_FILE = "sha256.json"
"""Inside each checkpoint folder: ``{"format": SUMS_FORMAT, "files": {relative path: sha256 hex}}``."""
SUMS_FORMAT = "darcjax-checkpoint-sha256-1"
FULL_ITEMS = ("state", "agent", "meta")
BEST_ITEMS = ("agent", "meta")


class CheckpointError(ValueError):
    """A checkpoint that fails its checksums or cannot be read; the message names the folder and the file."""


def _to_saved(tree: Any) -> dict[str, Any]:
    """Flatten a pytree to ``{path: leaf}`` without empty leaves (orbax refuses zero-size arrays, and
    mjx.Data has several)."""
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(p): x for p, x in flat if getattr(x, "size", 1) > 0}


def _to_host(tree: Any) -> dict[str, Any]:
    """:func:`_to_saved` as host (NumPy) arrays, in one transfer. Orbax writes a train state of NumPy leaves in
    half to three quarters of the time it takes for device arrays (its cost is mostly per leaf, and a state
    has about 200; ``benchmarks/checkpoint_save.py``); a restore still returns device arrays shaped and
    placed as its template."""
    return jax.device_get(_to_saved(tree))


def _from_saved(saved: dict[str, Any], template: Any) -> Any:
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = [saved.get(jax.tree_util.keystr(p), x) for p, x in paths]
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sums_text(files: dict[str, str]) -> str:
    """The one serialisation of a checksum file, so that a changed byte in it is a mismatch too."""
    return json.dumps({"format": SUMS_FORMAT, "files": dict(sorted(files.items()))}, indent=1) + "\n"


def write_sums(folder: Path) -> None:
    """Record the SHA-256 of every file under ``folder`` in ``folder / SUMS_FILE`` (written, then renamed)."""
    files = {
        p.relative_to(folder).as_posix(): _sha256(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != SUMS_FILE
    }
    tmp = folder / (SUMS_FILE + ".tmp")
    tmp.write_text(_sums_text(files))
    os.replace(tmp, folder / SUMS_FILE)


def verify(folder: Path, items: Sequence[str]) -> None:
    """Check ``folder`` against its ``SUMS_FILE``: the file is the one darcjax wrote, byte for byte; every
    file it lists exists; every file under each of ``items`` is listed; and the files a restore of ``items``
    reads (those under each item's folder, and the checkpoint's own top-level files) have their recorded
    SHA-256 (the others are not read, so their bytes are not hashed). :class:`CheckpointError` on the first
    problem."""
    sums = folder / SUMS_FILE
    try:
        text = sums.read_text()
        recorded = json.loads(text)
        files = recorded["files"]
        ok = recorded.get("format") == SUMS_FORMAT and isinstance(files, dict) and text == _sums_text(files)
    except FileNotFoundError:
        raise CheckpointError(
            f"{folder} has no {SUMS_FILE} (the run stopped before it was written, or an old checkpoint being "
            "deleted lost it)"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError):
        ok = False
    if not ok:
        raise CheckpointError(f"{folder / SUMS_FILE} is damaged (not the checksum file darcjax wrote)")
    for name in files:  # all of them, also those not read: a name changed in the list is damage too
        if not (folder / name).is_file():
            raise CheckpointError(f"{folder / name} is missing (listed in {SUMS_FILE})")
    for item in items:
        if not any(f.startswith(item + "/") for f in files):
            raise CheckpointError(f"{folder}: {SUMS_FILE} lists no files of {item}/")
        unlisted = [p for p in sorted((folder / item).rglob("*")) if p.is_file()]
        unlisted = [p for p in unlisted if p.relative_to(folder).as_posix() not in files]
        if unlisted:
            raise CheckpointError(f"{unlisted[0]} is not listed in {SUMS_FILE} (damaged)")
    for name in (f for f in files if "/" not in f or f.split("/", 1)[0] in items):
        if _sha256(folder / name) != files[name]:
            raise CheckpointError(f"{folder / name} does not match its SHA-256 in {SUMS_FILE} (damaged)")


def fit(item_dir: Path, template: dict[str, Any]) -> None:
    """ValueError naming the first leaf of the flat ``template`` (path -> array or shape struct) that the
    orbax item in ``item_dir`` does not hold with that shape and dtype, or the first stored leaf the template
    lacks. Read from the item's metadata before any array: a restore that orbax abandons part-way leaves
    its reading threads to print tracebacks after the command's one-line error."""
    handler = ocp.StandardCheckpointHandler()
    try:
        stored = handler.metadata(item_dir).tree
    except Exception as e:  # noqa: BLE001 - orbax raises plain Exceptions on a bad metadata file
        raise CheckpointError(f"{item_dir} cannot be read ({type(e).__name__}: {str(e)[:200]})") from None
    finally:
        handler.close()
    for path, want in template.items():
        if path not in stored:
            raise ValueError(f"{path} is not in the checkpoint")
        have = stored[path]
        if tuple(have.shape) != tuple(want.shape) or have.dtype != want.dtype:
            hint = "" if have.dtype == want.dtype else " (JAX_ENABLE_X64 or a compute dtype set otherwise?)"
            raise ValueError(
                f"{path} is stored as {have.dtype}{list(have.shape)}, this config's is "
                f"{want.dtype}{list(want.shape)}{hint}"
            )
    extra = sorted(set(stored) - set(template))
    if extra:
        raise ValueError(f"the checkpoint holds {extra[0]}, which this config's state has not")


class _Manager:
    """One orbax manager (``checkpoints/`` or ``best/``) and the checks around it."""

    def __init__(self, root: Path, keep: int | None, items: tuple[str, ...], read_only: bool) -> None:
        self.root = root
        self.items = items
        self._noted_legacy = False
        # lightweight_initialize: nothing is read from the step folders at start (a damaged one must reach
        # verify(), not fail here). A read-only manager creates, deletes and cleans up nothing.
        if read_only:
            opts = ocp.CheckpointManagerOptions(
                read_only=True, create=False, save_interval_steps=0, lightweight_initialize=True
            )
        else:
            opts = ocp.CheckpointManagerOptions(
                max_to_keep=keep, create=True, enable_async_checkpointing=False, lightweight_initialize=True
            )
        absl = logging.getLogger("absl")
        level = absl.level
        absl.setLevel(logging.ERROR)  # orbax warns that a read-only manager is read-only
        try:
            self.mgr = ocp.CheckpointManager(root, options=opts)
        finally:
            absl.setLevel(level)

    def steps(self) -> list[int]:
        return sorted(self.mgr.all_steps())

    def folder(self, step: int) -> Path:
        return self.root / str(step)

    def _legacy(self) -> bool:
        """True when no checkpoint here has checksums: a run written by a darcjax before them."""
        return not any((self.folder(s) / SUMS_FILE).is_file() for s in self.steps())

    def check(self, step: int, items: Sequence[str], log: Callable[[str], None]) -> None:
        if self._legacy():
            if not self._noted_legacy:
                log(f"note: {self.root} has no checksums (written by an older darcjax): read unchecked")
                self._noted_legacy = True
            return
        verify(self.folder(step), items)

    def save(self, step: int, args: ocp.args.Composite, force: bool = False) -> None:
        self.mgr.save(step, args=args, force=force)
        self.mgr.wait_until_finished()
        write_sums(self.folder(step))

    def restore(
        self,
        step: int,
        args: dict[str, Any],
        log: Callable[[str], None],
        check: Sequence[str] = (),
        shapes: dict[str, dict[str, Any]] | None = None,
    ) -> dict[str, Any]:
        """Restore of ``args`` (item name -> orbax restore args) at ``step``, after checking the files of
        those items and of ``check``, and that the leaves stored of each item of ``shapes`` are those of its
        flat template (:func:`fit`)."""
        self.check(step, tuple(dict.fromkeys([*args, *check])), log)
        for item, template in (shapes or {}).items():
            fit(self.folder(step) / item, template)
        try:
            return self.mgr.restore(step, args=ocp.args.Composite(**args))
        except (ValueError, TypeError, KeyError):  # shapes or structure differ from the template
            raise
        except Exception as e:  # noqa: BLE001 - orbax and tensorstore raise plain Exceptions on bad bytes
            raise CheckpointError(
                f"{self.folder(step)} cannot be read ({type(e).__name__}: {str(e).splitlines()[0][:200]})"
            ) from None

    def remove(self, step: int) -> None:
        shutil.rmtree(self.folder(step), ignore_errors=True)
        self.mgr.reload()


class Checkpoints:
    """The run folder's two checkpoint managers. ``read_only``: what evaluation and export open; it creates,
    deletes and writes nothing (not even the empty ``checkpoints/`` and ``best/`` folders)."""

    def __init__(self, run_dir: str | Path, keep: int, read_only: bool = False) -> None:
        run_dir = Path(run_dir).absolute()
        self._last = _Manager(run_dir / "checkpoints", keep, FULL_ITEMS, read_only)
        self._best = _Manager(run_dir / "best", 1, BEST_ITEMS, read_only)

    def save(self, step: int, state: dict, meta: dict) -> None:
        """Save a full train state (a dict pytree with an ``agent`` entry) at ``step`` env steps."""
        args = ocp.args.Composite(
            state=ocp.args.StandardSave(_to_host(state)),
            agent=ocp.args.StandardSave(_to_host(state["agent"])),
            meta=ocp.args.JsonSave(meta),
        )
        self._last.save(step, args)

    def save_best(self, step: int, agent_state: Any, meta: dict) -> None:
        """Keep ``agent_state`` as the best agent (replacing the previous one, and one already at ``step``)."""
        if step in self._best.steps():  # a resumed run re-evaluating a step an earlier attempt saved
            self._best.mgr.delete(step)
        args = ocp.args.Composite(
            agent=ocp.args.StandardSave(_to_host(agent_state)), meta=ocp.args.JsonSave(meta)
        )
        self._best.save(step, args, force=True)

    def check_fits(self, template: Any, step: int, log: Callable[[str], None] = print) -> None:
        """ValueError (:func:`fit`) when the full checkpoint at ``step`` does not hold ``template``'s leaves
        with their shapes and dtypes, reading no array: what a resume can refuse before it compiles. Its
        checksums are checked only then (:class:`CheckpointError`: damage, not a mismatch), as the restore
        checks them anyway and a checkpoint with its pools can hold gigabytes."""
        try:
            fit(self.folder(step) / "state", _to_saved(template))
        except (ValueError, CheckpointError):
            self._last.check(step, FULL_ITEMS, log)
            raise

    def latest(self) -> int | None:
        steps = self._last.steps()
        return steps[-1] if steps else None

    def best(self) -> int | None:
        steps = self._best.steps()
        return steps[-1] if steps else None

    def steps(self) -> list[int]:
        return self._last.steps()

    def folder(self, step: int, best: bool = False) -> Path:
        return (self._best if best else self._last).folder(step)

    def meta(self, step: int | None = None, best: bool = False, log: Callable[[str], None] = print) -> dict:
        """The verified meta of a checkpoint (default the latest); :class:`CheckpointError` if damaged."""
        mgr = self._best if best else self._last
        step = self._step(mgr, step)
        return mgr.restore(step, {"meta": ocp.args.JsonRestore()}, log)["meta"]

    def restore(
        self, template: Any, step: int | None = None, log: Callable[[str], None] = print
    ) -> tuple[Any, dict]:
        """Restore the full state saved at ``step`` (default the latest) shaped like ``template``, after
        checking its checksums (:class:`CheckpointError`); orbax's ValueError, TypeError or KeyError mean
        the template does not fit."""
        # Every item is checked, the agent's copy too: the whole checkpoint is what a resume relies on.
        return self._restore(self._last, "state", template, step, log, check=FULL_ITEMS)

    def restore_agent(
        self,
        template: Any,
        step: int | None = None,
        best: bool = False,
        log: Callable[[str], None] = print,
    ) -> tuple[Any, dict]:
        """Restore only the agent state of a full (or the best) checkpoint, shaped like ``template``; checked
        as :meth:`restore`."""
        return self._restore(self._best if best else self._last, "agent", template, step, log)

    def restore_newest(
        self, template: Callable[[dict], Any], log: Callable[[str], None] = print
    ) -> tuple[Any, dict, int]:
        """The newest full checkpoint that passes its checks: ``(tree, meta, step)``, ``tree`` shaped like
        ``template(meta)``. Newer damaged checkpoints are removed (a resumed run saves at their steps again)
        and one line of ``log`` says which and why. :class:`CheckpointError` when none is intact,
        FileNotFoundError when there is none."""
        steps = self._last.steps()
        if not steps:
            raise FileNotFoundError(f"no checkpoint in {self._last.root}")
        damaged: list[tuple[int, str]] = []
        for step in reversed(steps):
            try:
                meta = self.meta(step, log=log)
                tree, meta = self.restore(template(meta), step, log)
            except CheckpointError as e:
                damaged.append((step, str(e)))
                continue
            if damaged:
                for s, _ in damaged:
                    self._last.remove(s)
                names = ", ".join(str(s) for s, _ in damaged)
                log(
                    f"note: checkpoint {names} failed its check ({damaged[0][1]}); removed, resuming from "
                    f"checkpoint {step}"
                )
            return tree, meta, step
        raise CheckpointError(f"every checkpoint in {self._last.root} is damaged (newest: {damaged[0][1]})")

    def best_meta(self, log: Callable[[str], None] = print) -> dict | None:
        """The best checkpoint's verified meta for a resumed run, or None without one. A damaged best
        checkpoint is removed with one line of ``log`` (the resumed run keeps the next best it evaluates)."""
        step = self.best()
        if step is None:
            return None
        try:  # the agent's files too: it is what evaluation and export will load
            return self._best.restore(step, {"meta": ocp.args.JsonRestore()}, log, check=BEST_ITEMS)["meta"]
        except CheckpointError as e:
            self._best.remove(step)
            log(f"note: the best checkpoint failed the check ({e}): removed")
            return None

    @staticmethod
    def _step(mgr: _Manager, step: int | None) -> int:
        steps = mgr.steps()
        if step is None:
            if not steps:
                raise FileNotFoundError(f"no checkpoint in {mgr.root}")
            return steps[-1]
        if step not in steps:
            raise FileNotFoundError(f"no checkpoint at env step {step} in {mgr.root}; it has {steps}")
        return step

    @classmethod
    def _restore(
        cls,
        mgr: _Manager,
        item: str,
        template: Any,
        step: int | None,
        log: Callable[[str], None],
        check: Sequence[str] = (),
    ) -> tuple[Any, dict]:
        step = cls._step(mgr, step)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _to_saved(template))
        args = {item: ocp.args.StandardRestore(abstract), "meta": ocp.args.JsonRestore()}
        out = mgr.restore(step, args, log, check, shapes={item: abstract})
        return _from_saved(out[item], template), out["meta"]

    def close(self) -> None:
        self._last.mgr.close()
        self._best.mgr.close()
