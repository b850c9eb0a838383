"""Orbax checkpoints of a run: the last few full train states, and apart the best agent by evaluation.

Layout inside a run folder::

    checkpoints/<env_steps>/   full TrainState (pools left out when too big), the agent alone, meta.json
    best/<env_steps>/          the agent state with the best evaluation success so far, meta.json

The agent is stored on its own beside the full state so evaluation and export restore it without
knowing the shapes of the pools and environments.

Orbax writes each checkpoint into a temporary folder and renames it when complete, so a run killed mid-write
leaves the previous checkpoints intact and :meth:`Checkpoints.latest` never sees the partial one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


def _to_saved(tree: Any) -> dict[str, Any]:
    """Flatten a pytree to ``{path: leaf}`` without empty leaves (orbax refuses zero-size arrays, and
    mjx.Data has several)."""
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(p): x for p, x in flat if getattr(x, "size", 1) > 0}


def _from_saved(saved: dict[str, Any], template: Any) -> Any:
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = [saved.get(jax.tree_util.keystr(p), x) for p, x in paths]
    return jax.tree_util.tree_unflatten(treedef, leaves)


class Checkpoints:
    """The run folder's two checkpoint managers."""

    def __init__(self, run_dir: str | Path, keep: int) -> None:
        run_dir = Path(run_dir).absolute()
        opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self._last = ocp.CheckpointManager(run_dir / "checkpoints", options=opts)
        best = ocp.CheckpointManagerOptions(max_to_keep=1, create=True, enable_async_checkpointing=False)
        self._best = ocp.CheckpointManager(run_dir / "best", options=best)

    def save(self, step: int, state: dict, meta: dict) -> None:
        """Save a full train state (a dict pytree with an ``agent`` entry) at ``step`` env steps."""
        args = ocp.args.Composite(
            state=ocp.args.StandardSave(_to_saved(state)),
            agent=ocp.args.StandardSave(_to_saved(state["agent"])),
            meta=ocp.args.JsonSave(meta),
        )
        self._last.save(step, args=args)
        self._last.wait_until_finished()

    def save_best(self, step: int, agent_state: Any, meta: dict) -> None:
        """Keep ``agent_state`` as the best agent (replacing the previous one, and one already at ``step``)."""
        if step in self._best.all_steps():  # a resumed run re-evaluating a step an earlier attempt saved
            self._best.delete(step)
        args = ocp.args.Composite(
            agent=ocp.args.StandardSave(_to_saved(agent_state)), meta=ocp.args.JsonSave(meta)
        )
        self._best.save(step, args=args, force=True)
        self._best.wait_until_finished()

    def latest(self) -> int | None:
        return self._last.latest_step()

    def best(self) -> int | None:
        return self._best.latest_step()

    def steps(self) -> list[int]:
        return list(self._last.all_steps())

    def meta(self, step: int | None = None, best: bool = False) -> dict:
        mgr = self._best if best else self._last
        step = mgr.latest_step() if step is None else step
        return mgr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]

    def restore(self, template: Any, step: int | None = None) -> tuple[Any, dict]:
        """Restore the full state saved at ``step`` (default the latest) shaped like ``template``."""
        return self._restore(self._last, "state", template, step)

    def restore_agent(self, template: Any, step: int | None = None, best: bool = False) -> tuple[Any, dict]:
        """Restore only the agent state of a full (or the best) checkpoint, shaped like ``template``."""
        return self._restore(self._best if best else self._last, "agent", template, step)

    @staticmethod
    def _restore(mgr: ocp.CheckpointManager, item: str, template: Any, step: int | None) -> tuple[Any, dict]:
        step = mgr.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {mgr.directory}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _to_saved(template))
        args = {item: ocp.args.StandardRestore(abstract), "meta": ocp.args.JsonRestore()}
        out = mgr.restore(step, args=ocp.args.Composite(**args))
        return _from_saved(out[item], template), out["meta"]

    def close(self) -> None:
        self._last.close()
        self._best.close()
