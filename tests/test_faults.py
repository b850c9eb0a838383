"""Bad input, damaged files and corrupted checkpoints through the real commands: every refusal is exit status 2
with one line on stderr and leaves every file as it was; a damaged checkpoint is found by its checksums, a
resume falls back to the one before with one line, and evaluation and export refuse it."""

import hashlib
import importlib
import json
import os
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import train
from darcjax.checkpoints import SUMS_FILE, CheckpointError, Checkpoints
from darcjax.runlog import MetricsError, RunLog, read_metrics

ROOT = Path(__file__).parent.parent
QUICK = str(ROOT / "configs" / "quick.yaml")
DETERMINISTIC = ("wall_s", "eval_wall_s", "env_steps_per_s")


def tiny(*extra):
    return cfglib.load(QUICK, TINY + list(extra))


def quiet(*_):
    return None


@pytest.fixture
def finished(tiny_finished):
    """A finished tiny run: checkpoints at 84, 104, 124 and 144 env steps, a best one, eval.json."""
    return tiny_finished


def snapshot(root):
    """{relative path: sha256 of a file, or "dir"} of everything under ``root``."""
    return {
        p.relative_to(root).as_posix(): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(root).rglob("*"))
    }


def flip(path, offset=None):
    """Change one byte of ``path`` (the middle one by default)."""
    b = bytearray(path.read_bytes())
    i = len(b) // 2 if offset is None else offset
    b[i] ^= 0x5A
    path.write_bytes(bytes(b))


def _sets(*items):
    return [a for s in items for a in ("--set", s)]


# --- what each case does to a copy of the finished run (``run``) or to the working folder -----------------


def binary_config(tmp, run):
    (tmp / "binary.yaml").write_bytes(bytes(range(256)) * 4)


def bad_yaml(tmp, run):
    (tmp / "bad.yaml").write_text("env:\n  num_envs: 4\n   arena: open\n")


def a_file(tmp, run):
    (tmp / "file").write_text("not a folder")


def read_only_folder(tmp, run):
    (tmp / "ro").mkdir()
    (tmp / "ro").chmod(0o500)


def garbage_run_json(tmp, run):
    (run / "run.json").write_bytes(b"\x00\xff{{ garbage")


def garbage_metrics(tmp, run):
    (run / "metrics.csv").write_bytes(bytes(range(256)))


def garbled_metrics_row(tmp, run):
    lines = (run / "metrics.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[3] = "12abc"
    lines[2] = ",".join(cells)
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")


def empty_metrics(tmp, run):
    (run / "metrics.csv").write_text("")


def header_only_metrics(tmp, run):
    (run / "metrics.csv").write_text((run / "metrics.csv").read_text().splitlines()[0] + "\n")


def truncated_metrics(tmp, run):
    text = (run / "metrics.csv").read_text()
    (run / "metrics.csv").write_text(text[: len(text) - 40])


def binary_run_config(tmp, run):
    (run / "config.yaml").write_bytes(bytes(range(256)))


def every_checkpoint_truncated(tmp, run):
    for step in (run / "checkpoints").iterdir():
        biggest = max((p for p in step.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
        biggest.write_bytes(biggest.read_bytes()[:100])


def garbled_best(tmp, run):
    (best,) = (run / "best").iterdir()
    data = max((best / "agent").rglob("*"), key=lambda p: p.stat().st_size if p.is_file() else 0)
    b = bytearray(data.read_bytes())
    b[1000:1256] = bytes(256)  # 256 garbled bytes
    data.write_bytes(bytes(b))


def half_deleted_84(tmp, run):
    # A kill during orbax's deletion of the oldest checkpoint: it is listed, half its files are gone.
    files = sorted(p for p in (run / "checkpoints" / "84").rglob("*") if p.is_file())
    for p in files[::2]:
        p.unlink()


def truncated_checkpoint_meta(tmp, run):
    p = run / "checkpoints" / "144" / "_CHECKPOINT_METADATA"
    p.write_bytes(p.read_bytes()[:20])
    m = run / "checkpoints" / "144" / "meta" / "metadata"
    m.write_bytes(m.read_bytes()[:30])


def no_checkpoint(tmp, run):
    for name in ("checkpoints", "best", "tb", "metrics.csv", "eval.json"):
        p = run / name
        shutil.rmtree(p) if p.is_dir() else p.unlink()


def nothing(tmp, run):
    return None


def metrics_folder(tmp, run):
    (tmp / "m").mkdir()
    shutil.copy(run / "metrics.csv", tmp / "m" / "metrics.csv")


# (command, arguments, what is done first, what the one line says); {run}: the damaged copy, {tmp}: its folder
CASES = [
    # train: config files and values
    ("train", ["--config", "{tmp}/binary.yaml"], binary_config, "not a text file"),
    ("train", ["--config", "{tmp}/bad.yaml"], bad_yaml, "bad.yaml is not valid YAML: line 3, column 9"),
    ("train", ["--config", "missing.yaml"], nothing, "config file not found: missing.yaml"),
    (
        "train",
        _sets("reward.goal_reward=.nan"),
        nothing,
        "reward.goal_reward: Input should be a finite number",
    ),
    (
        "train",
        _sets("reward.collision_penalty=-.inf"),
        nothing,
        "reward.collision_penalty: Input should be a finite",
    ),
    ("train", _sets("agent.tau=.nan"), nothing, "agent.tau: Input should be a finite number"),
    ("train", _sets("env.num_envs=true"), nothing, "env.num_envs: needs a number, not true or false"),
    ("train", _sets("train.total_env_steps=3000000000"), nothing, "int32 step counter"),
    ("train", _sets("env.num_env=3"), nothing, "env.num_env: unknown key"),
    ("train", _sets("env.num_envs=many"), nothing, "env.num_envs: Input should be a valid integer"),
    ("train", ["--seeds", "0"], nothing, "--seeds must be at least 1"),
    # train: where the run would go
    ("train", ["--out", "{tmp}/file/run"], a_file, "file is not a folder"),
    ("train", ["--out", "/proc/darcjax-run"], nothing, "cannot create anything in /proc"),
    ("train", ["--out", "{tmp}/ro/run"], read_only_folder, "--out"),
    ("train", ["--out", "{run}"], nothing, "already exists"),
    # train: refused while the run is set up, before its folder would be made
    ("train", _sets("env.num_envs=10000000", "train.chunk_iterations=1"), nothing, "2 train states"),
    ("train", _sets("train.eval_envs=100000000"), nothing, "evaluation environments (100,000,000 per seed)"),
    ("train", _sets("train.eval_episodes=100000000"), nothing, "evaluation round(s)"),
    ("train", ["--seeds", "200", *_sets("pools.max_memory_gb=0.01")], nothing, "pools.max_memory_gb"),
    (
        "train",
        ["--config", str(ROOT / "configs/peemef_darc.yaml"), *_sets("reward.goal_reward=300")],
        nothing,
        "recorded for a different setting",
    ),
    (
        "train",
        ["--config", str(ROOT / "configs/corridor_3m.yaml"), *_sets("env.goal_clearance=1.6")],
        nothing,
        "layout",
    ),
    # train --resume of a damaged run folder
    ("train", ["--resume", "{tmp}/nowhere"], nothing, "not a run folder"),
    ("train", ["--resume", "{run}"], garbage_run_json, "run.json is not the JSON object darcjax wrote"),
    ("train", ["--resume", "{run}"], binary_run_config, "config.yaml is not a text file"),
    ("train", ["--resume", "{run}"], garbage_metrics, "metrics.csv"),
    ("train", ["--resume", "{run}"], garbled_metrics_row, "line 3, column"),
    ("train", ["--resume", "{run}"], every_checkpoint_truncated, "every checkpoint in"),
    # evaluate
    ("evaluate", ["--run", "{tmp}/nowhere"], nothing, "not a run folder"),
    ("evaluate", ["--run", "{run}", "--episodes", "0"], nothing, "--episodes must be at least 1"),
    ("evaluate", ["--run", "{run}", "--checkpoint", "soon"], nothing, "--checkpoint must be"),
    ("evaluate", ["--run", "{run}", "--checkpoint", "12345"], nothing, "no checkpoint at env step 12345"),
    ("evaluate", ["--run", "{run}"], garbage_run_json, "run.json is not"),
    ("evaluate", ["--run", "{run}"], binary_run_config, "config.yaml is not a text file"),
    ("evaluate", ["--run", "{run}"], garbled_best, "does not match its SHA-256"),
    ("evaluate", ["--run", "{run}", "--checkpoint", "84"], half_deleted_84, SUMS_FILE),
    ("evaluate", ["--run", "{run}", "--checkpoint", "last"], truncated_checkpoint_meta, "SHA-256"),
    ("evaluate", ["--run", "{run}"], no_checkpoint, "no checkpoint"),
    ("evaluate", ["--run", "{run}", "--episodes", "100000000"], nothing, "evaluation round(s)"),
    ("evaluate", ["--run", "{run}", "--json", "{tmp}/file/e.json"], a_file, "--json"),
    ("evaluate", ["--run", "{run}", "--json", "{tmp}"], nothing, "is a folder"),
    ("evaluate", ["--run", "{run}", "--plot", "{tmp}/t.xyz"], nothing, "writes no .xyz images"),
    # export
    ("export", ["--run", "{run}", "--out", "{tmp}/e"], garbled_best, "does not match its SHA-256"),
    ("export", ["--run", "{run}", "--out", "{tmp}/e", "--checkpoint", "84"], half_deleted_84, SUMS_FILE),
    ("export", ["--run", "{run}", "--out", "{tmp}/file"], a_file, "is not a folder"),
    ("export", ["--run", "{run}", "--out", "{tmp}/e"], no_checkpoint, "no checkpoint"),
    ("export", ["--run", "{run}", "--out", "{tmp}/e", "--seed", "3"], nothing, "the run has 1 seed"),
    ("export", ["--run", "{tmp}/nowhere", "--out", "{tmp}/e"], nothing, "not a run folder"),
    # collect
    (
        "collect",
        ["--config", "{tmp}/binary.yaml", "--transitions", "5", "--out", "{tmp}/d.npz"],
        binary_config,
        "not a text file",
    ),
    (
        "collect",
        ["--config", QUICK, "--transitions", "5", "--out", "{tmp}/file/d.npz"],
        a_file,
        "is not a folder",
    ),
    (
        "collect",
        ["--config", QUICK, "--transitions", "0", "--out", "{tmp}/d.npz"],
        nothing,
        "--transitions must be",
    ),
    (
        "collect",
        ["--config", QUICK, *_sets("reward.speed_gain=.inf"), "--transitions", "5", "--out", "{tmp}/d.npz"],
        nothing,
        "finite",
    ),
    # compare
    ("compare", ["{run}", "--threshold", "nan"], nothing, "--threshold must be a finite number"),
    ("compare", ["{run}", "--threshold", "inf"], nothing, "--threshold must be a finite number"),
    ("compare", ["{run}"], empty_metrics, "metrics.csv is empty"),
    ("compare", ["{run}"], header_only_metrics, "no rows yet"),
    ("compare", ["{run}"], truncated_metrics, "cut short"),
    ("compare", ["{run}"], garbage_metrics, "metrics.csv"),
    ("compare", ["{run}"], garbled_metrics_row, "'12abc' is not a number"),
    ("compare", ["{run}", "--json", "{tmp}/file/t.json"], a_file, "--json"),
    ("compare", ["{run}", "--plot", "{tmp}/curves.xyz"], nothing, "writes no .xyz"),
    ("compare", ["{tmp}/m", "{tmp}/m"], metrics_folder, "share a label"),
    ("compare", ["{tmp}/nowhere"], nothing, "no metrics.csv"),
    ("compare", ["{run}", "--key", "no_such_column"], nothing, "no column 'no_such_column'"),
]


def _id(case):
    cmd, args, prepare, _ = case
    return f"{cmd}-{prepare.__name__}-{'_'.join(a.strip('-{}/') for a in args)[:50]}"


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_bad_input_exits_2_with_one_line_and_touches_nothing(case, finished, tmp_path, monkeypatch, capfd):
    cmd, args, prepare, says = case
    if prepare is read_only_folder and os.geteuid() == 0:
        pytest.skip("root may write into a folder of mode 0500 (the /proc case covers an unwritable place)")
    work = tmp_path / "work"
    work.mkdir()
    run = Path(shutil.copytree(finished, work / "run"))
    prepare(work, run)
    monkeypatch.chdir(work)  # a default run folder (runs/...) would appear here
    before = snapshot(work)
    argv = [a.replace("{run}", str(run)).replace("{tmp}", str(work)) for a in args]
    capfd.readouterr()
    try:
        code = importlib.import_module(f"darcjax.{cmd}").main(argv)
    except SystemExit as e:
        code = e.code
    err = capfd.readouterr().err.strip()
    if (work / "ro").exists():
        (work / "ro").chmod(0o700)
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and says in lines[0], err
    assert "Traceback" not in err
    assert snapshot(work) == before


# --- checkpoint integrity ---------------------------------------------------------------------------------


def _template(cfg):
    """An abstract full checkpoint tree of a one-seed run of ``cfg`` (what a resume restores into)."""
    from darcjax.trainer import make_trainer, seed_keys

    fns = train.compiled(make_trainer(cfg))
    state = jax.eval_shape(fns.init, seed_keys(0, 1))
    return train._checkpoint_tree(state, True)


def test_changing_any_byte_of_a_checkpoint_is_found_at_restore(finished, tmp_path):
    d = Path(shutil.copytree(finished, tmp_path / "run"))
    template = _template(cfglib.load(d / "config.yaml"))
    ck = Checkpoints(d, 10)
    tree, meta = ck.restore(template, 144)  # intact: restores
    assert meta["env_steps"] == 144 and int(np.asarray(tree["env_steps"])[0]) == 144
    folder = d / "checkpoints" / "144"
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    assert len(files) > 20 and any(p.name == SUMS_FILE for p in files)
    rng = np.random.default_rng(0)

    def refused(path, how):
        try:
            ck.restore(template, 144)
        except CheckpointError:
            return
        pytest.fail(f"{path.relative_to(folder)} {how}: restored without a word")

    for path in files:
        original = path.read_bytes()
        flip(path, int(rng.integers(len(original))))
        refused(path, "with a byte changed")
        path.write_bytes(original[: len(original) // 2])
        refused(path, "cut short")
        path.unlink()
        refused(path, "deleted")
        path.write_bytes(original)
    # The checksum file itself, at every 7th byte: any change there is a refusal too (a digest, a name, the
    # layout), whichever restore reads it.
    sums = folder / SUMS_FILE
    original = sums.read_bytes()
    for i in range(0, len(original), 7):
        flip(sums, i)
        refused(sums, f"with byte {i} changed")
        sums.write_bytes(original)
    ck.restore(template, 144)  # every file back as it was: restores again
    ck.close()


def test_the_best_agent_is_checked_before_evaluation_or_export(finished, tmp_path):
    from darcjax.evaluate import load_checkpoint
    from darcjax.export import export_run

    d = Path(shutil.copytree(finished, tmp_path / "run"))
    assert load_checkpoint(d, "best", quiet)[4] == "best"
    garbled_best(tmp_path, d)
    with pytest.raises(CheckpointError, match="does not match its SHA-256"):
        load_checkpoint(d, "best", quiet)
    with pytest.raises(CheckpointError):
        export_run(d, tmp_path / "e")
    assert not (tmp_path / "e").exists()
    assert load_checkpoint(d, "last", quiet)[4] == "last"  # the others are intact


def _rows(run_dir):
    return [{k: v for k, v in r.items() if k not in DETERMINISTIC} for r in read_metrics(run_dir)]


def _same_rows(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            np.testing.assert_allclose(ra[k], rb[k], rtol=1e-6, atol=1e-6, err_msg=k, equal_nan=True)


def test_resume_falls_back_past_a_damaged_checkpoint_with_one_line(finished, tmp_path, capfd):
    d = tmp_path / "r"
    train.run(tiny(), d, progress=False, log=quiet, stop_after_chunks=2)  # checkpoints 84 and 104
    assert sorted(int(p.name) for p in (d / "checkpoints").iterdir()) == [84, 104]
    data = [p for p in (d / "checkpoints" / "104" / "state").rglob("*") if p.is_file()]
    flip(max(data, key=lambda p: p.stat().st_size))
    capfd.readouterr()
    assert train.main(["--resume", str(d)]) == 0
    out = capfd.readouterr().out
    notes = [line for line in out.splitlines() if "failed its check" in line]
    assert len(notes) == 1 and "checkpoint 104" in notes[0] and "resuming from checkpoint 84" in notes[0]
    assert "resumed" in out and "at 84 env steps" in out
    _same_rows(_rows(finished), _rows(d))  # the replay from 84 is the uninterrupted run
    a, b = (json.loads((x / "eval.json").read_text())["final"] for x in (finished, d))
    assert a == b


def test_a_damaged_best_is_dropped_on_resume_and_saved_again(finished, tmp_path, capfd):
    d = tmp_path / "r"
    train.run(tiny(), d, progress=False, log=quiet, stop_after_chunks=2)  # evaluated at 104: a best there
    garbled_best(tmp_path, d)
    capfd.readouterr()
    assert train.main(["--resume", str(d)]) == 0
    out = capfd.readouterr().out
    assert len([line for line in out.splitlines() if "best checkpoint failed the check" in line]) == 1
    best = json.loads((d / "eval.json").read_text())["best"]
    assert best is not None and best["env_steps"] == 144  # the next evaluation after the resume
    Checkpoints(d, 10, read_only=True).meta(best=True)  # the new best passes its checks


def test_a_checkpoint_without_checksums_counts_as_damaged_unless_none_has_any(finished, tmp_path):
    d = Path(shutil.copytree(finished, tmp_path / "run"))
    template = _template(cfglib.load(d / "config.yaml"))
    (d / "checkpoints" / "144" / SUMS_FILE).unlink()  # killed between orbax's rename and the checksums
    ck = Checkpoints(d, 10)
    with pytest.raises(CheckpointError, match=f"has no {SUMS_FILE}"):
        ck.restore(template, 144)
    notes = []
    _, _, step = ck.restore_newest(lambda m: template, notes.append)
    assert step == 124 and len(notes) == 1 and not (d / "checkpoints" / "144").exists()
    for p in (d / "checkpoints").glob(f"*/{SUMS_FILE}"):  # a run written before checksums
        p.unlink()
    ck = Checkpoints(d, 10)
    notes.clear()
    ck.restore(template, 124, log=notes.append)
    assert len(notes) == 1 and "read unchecked" in notes[0]


def test_read_commands_write_nothing(finished, tmp_path, capfd):
    from darcjax import evaluate, export

    d = Path(shutil.copytree(finished, tmp_path / "run"))
    before = snapshot(d)
    assert evaluate.main(["--run", str(d), "--episodes", "4", "--checkpoint", "last"]) == 0
    assert export.main(["--run", str(d), "--out", str(tmp_path / "e")]) == 0
    assert snapshot(d) == before
    no_checkpoint(tmp_path, d)
    before = snapshot(d)
    with pytest.raises(SystemExit):
        evaluate.main(["--run", str(d)])
    assert snapshot(d) == before and not (d / "best").exists() and not (d / "checkpoints").exists()


def test_outputs_into_missing_folders_are_created(finished, tmp_path):
    from darcjax import compare, evaluate

    assert (
        evaluate.main(["--run", str(finished), "--episodes", "4", "--json", str(tmp_path / "a/b/e.json")])
        == 0
    )
    assert json.loads((tmp_path / "a/b/e.json").read_text())["episodes"] == 4
    assert (
        compare.main(
            [str(finished), "--json", str(tmp_path / "c/t.json"), "--plot", str(tmp_path / "d/t.png")]
        )
        == 0
    )
    assert (tmp_path / "c/t.json").is_file() and (tmp_path / "d/t.png").stat().st_size > 1000


# --- metrics.csv ---------------------------------------------------------------------------------------------


def test_metrics_deleted_mid_run_get_their_header_back_and_truncate(tmp_path):
    log = RunLog(tmp_path, tensorboard=False)
    log.write([{"env_steps": 10, "seed": 0, "x": 1.0}])
    (tmp_path / "metrics.csv").unlink()
    log.write([{"env_steps": 20, "seed": 0, "x": 2.0}, {"env_steps": 30, "seed": 0, "x": 3.0}])
    assert read_metrics(tmp_path) == [
        {"env_steps": 20.0, "seed": 0.0, "x": 2.0},
        {"env_steps": 30.0, "seed": 0.0, "x": 3.0},
    ]
    log.truncate(20)
    assert [r["env_steps"] for r in read_metrics(tmp_path)] == [20.0]


def test_a_last_line_cut_short_is_dropped_by_a_resume_and_refused_by_readers(tmp_path):
    log = RunLog(tmp_path, tensorboard=False)
    log.write([{"env_steps": s, "seed": 0, "x": s / 10} for s in (10, 20, 30)])
    text = (tmp_path / "metrics.csv").read_text()
    (tmp_path / "metrics.csv").write_text(text[:-6])  # "30,0,3.0\n" cut to "30,"
    with pytest.raises(MetricsError, match="line 4 has 2 of the header's 3 fields"):
        read_metrics(tmp_path)
    RunLog(tmp_path, tensorboard=False).truncate(100)
    assert [r["env_steps"] for r in read_metrics(tmp_path)] == [10.0, 20.0]


def test_resume_after_metrics_csv_was_deleted(finished, tmp_path):
    d = tmp_path / "r"
    train.run(tiny(), d, progress=False, log=quiet, stop_after_chunks=2)
    (d / "metrics.csv").unlink()
    train.run(cfglib.load(d / "config.yaml"), d, resume=True, progress=False, log=quiet)
    want = [r["env_steps"] for r in read_metrics(finished)]
    assert [r["env_steps"] for r in read_metrics(d)] == want[2:]  # the rows since the checkpoint


# --- real kills, then a resume ---------------------------------------------------------------------------------

KILLS = [  # (where, at its n-th occurrence): see tests/_killpoint.py
    ("compile", 1),
    ("chunk", 3),
    ("log", 3),
    ("evaluation", 1),
    ("checkpoint", 3),  # checkpoints/84, best/104, then checkpoints/104 killed before its rename
    ("checksums", 3),  # the same, killed after the rename, before sha256.json
    ("cleanup", 1),  # orbax deleting checkpoints/84 when 124 is saved (keep 2)
]


@pytest.mark.slow
@pytest.mark.parametrize(("point", "n"), KILLS, ids=[p for p, _ in KILLS])
def test_a_kill_then_resume_ends_as_the_uninterrupted_run(point, n, finished, tmp_path, capfd):
    import subprocess
    import sys

    from darcjax.checkpoints import FULL_ITEMS, verify

    d = tmp_path / "r"
    args = ["--config", QUICK, *_sets(*TINY, "train.keep_checkpoints=2"), "--out", str(d)]
    killed = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "_killpoint.py"), point, str(n), "--", *args],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert killed.returncode == -9, killed.stderr[-2000:]
    # The resume runs in this process (the command's main, as `python -m darcjax.train --resume` runs it):
    # what it reads is only what the killed process left on disk.
    assert train.main(["--resume", str(d)]) == 0, capfd.readouterr().err[-2000:]
    _same_rows(_rows(finished), _rows(d))
    a, b = (json.loads((x / "eval.json").read_text()) for x in (finished, d))
    assert a["final"] == b["final"] and a["best"]["env_steps"] == b["best"]["env_steps"]
    steps = sorted(int(p.name) for p in (d / "checkpoints").iterdir() if p.name.isdigit())
    assert steps[-1] == 144
    for s in steps:  # what the resume left behind is intact
        verify(d / "checkpoints" / str(s), FULL_ITEMS)


def test_evaluate_shows_progress_over_its_rounds(finished, capfd):
    from darcjax import evaluate

    capfd.readouterr()
    assert evaluate.main(["--run", str(finished), "--episodes", "12"]) == 0  # 3 rounds of train.eval_envs 4
    err = capfd.readouterr().err
    assert "/12.0 [" in err and "episode/s" in err, err  # a bar over the 12 episodes
