"""``python tests/_killpoint.py POINT N -- ARGS``: ``python -m darcjax.train ARGS`` that SIGKILLs itself at the
N-th time it reaches POINT (the fault tests; a real kill, nothing is flushed or cleaned up):

- ``compile``: an XLA compilation (the run folder exists, no checkpoint yet);
- ``chunk``: a chunk computed, before its rows are logged;
- ``log``: half-way through writing a chunk's rows to metrics.csv (a line cut short);
- ``evaluation``: an evaluation begun;
- ``checkpoint``: orbax's checkpoint written, before its rename into place;
- ``checksums``: a checkpoint renamed into place, before its sha256.json;
- ``cleanup``: orbax half-way through deleting an old checkpoint (``train.keep_checkpoints`` exceeded).
"""

import os
import signal
import sys

POINTS = ("compile", "chunk", "log", "evaluation", "checkpoint", "checksums", "cleanup")


def main() -> None:
    point, n, sep, *args = sys.argv[1:]
    assert point in POINTS and sep == "--", sys.argv
    n = int(n)
    seen = [0]

    def reached() -> None:
        seen[0] += 1
        if seen[0] >= n:
            os.kill(os.getpid(), signal.SIGKILL)

    def before(owner, name):
        original = getattr(owner, name)

        def wrapped(*a, **k):
            reached()
            return original(*a, **k)

        setattr(owner, name, wrapped)

    import jax

    from darcjax import checkpoints, runlog, train

    if point == "compile":
        before(jax.stages.Lowered, "compile")
    elif point == "chunk":
        before(train, "stats_to_rows")
    elif point == "evaluation":
        before(train, "evaluate_agent")
    elif point == "checksums":
        before(checkpoints, "write_sums")
    elif point == "log":
        write = runlog.RunLog.write

        def half_then_kill(self, rows):
            if seen[0] + 1 >= n and self.path.exists():
                text = self.path.read_text()
                write(self, rows)
                grown = self.path.read_text()
                self.path.write_text(grown[: len(text) + (len(grown) - len(text)) // 2])
            reached()
            return write(self, rows)

        runlog.RunLog.write = half_then_kill
    elif point == "checkpoint":
        from orbax.checkpoint._src.path import atomicity

        finalize = atomicity.AtomicRenameTemporaryPath.finalize

        async def kill_before_rename(self, *a, **k):
            if self._final_path.parent.name in ("checkpoints", "best"):  # a step folder, not an item in it
                reached()
            return await finalize(self, *a, **k)

        atomicity.AtomicRenameTemporaryPath.finalize = kill_before_rename
    elif point == "cleanup":
        from orbax.checkpoint._src.path import deleter

        delete = deleter.StandardCheckpointDeleter._delete_step_permanently

        def half_deleted(self, step, target):
            if seen[0] + 1 >= n:
                for root, _, names in os.walk(str(target)):
                    for name in sorted(names)[::2]:
                        os.unlink(os.path.join(root, name))
                reached()
            seen[0] += 1
            return delete(self, step, target)

        deleter.StandardCheckpointDeleter._delete_step_permanently = half_deleted
    sys.exit(train.main(args))


if __name__ == "__main__":
    main()
