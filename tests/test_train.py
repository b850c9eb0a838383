"""The training loop, the command line, checkpoints and faults, on tiny runs."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from _data_parallel import four_cpu_devices
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import train
from darcjax.runlog import read_metrics
from darcjax.train import run

ROOT = Path(__file__).parent.parent
DETERMINISTIC = ("wall_s", "eval_wall_s", "env_steps_per_s")


def tiny(*extra):
    return cfglib.load(ROOT / "configs" / "quick.yaml", TINY + list(extra))


def _rows(run_dir):
    return [{k: v for k, v in r.items() if k not in DETERMINISTIC} for r in read_metrics(run_dir)]


def _same_rows(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            np.testing.assert_allclose(ra[k], rb[k], rtol=1e-6, atol=1e-6, err_msg=k, equal_nan=True)


def _same_first_chunk(a, b):
    """Seed i of a program partitioned over devices equals the one-device run through the first chunk
    (warm-up and the first updates) to float32 precision. Later chunks are not compared: partitioned XLA
    programs may sum in another order, and last-bit differences eventually flip a discrete event (a turn-rate
    band, a collision) and the runs part. One program is bitwise reproducible (the resume test)."""
    assert len(a) == len(b)
    _same_rows(a[:1], b[:1])


@pytest.fixture
def reference_run(tiny_finished):
    """(run folder, None): the uninterrupted tiny run (``tiny()``) that the resumes must reproduce."""
    return tiny_finished, None


@pytest.mark.parametrize("algo", ["darc", "td3", "ddpg", "da_ddpg"])
def test_every_algorithm_runs_end_to_end(tmp_path, algo):
    shipped = {cfglib.load(p).agent.algo for p in (ROOT / "configs").glob("*.yaml")}
    assert algo in shipped
    r = run(tiny(f"agent.algo={algo}"), tmp_path / "r", progress=False, log=lambda *_: None)
    rows = read_metrics(tmp_path / "r")
    assert len(rows) == 4  # 80 env steps / (5 iterations x 4 envs)
    assert all(np.isfinite(row["critic_loss"]) for row in rows)
    ev = json.loads((tmp_path / "r" / "eval.json").read_text())
    assert ev["final"]["episodes"] == 4
    assert set(ev["final"]) >= {"success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl"}
    assert r.final["success_rate"] + r.final["collision_rate"] + r.final["timeout_rate"] == pytest.approx(1.0)
    assert (tmp_path / "r" / "config.yaml").is_file()
    assert any((tmp_path / "r" / "tb").iterdir())


def test_every_shipped_config_builds_a_trainer():
    import importlib.util

    from darcjax.trainer import make_trainer

    built = 0
    for p in sorted((ROOT / "configs").glob("*.yaml")):
        if cfglib.load(p).agent.algo == "ppo" and importlib.util.find_spec("brax") is None:
            continue  # the brax extra is not installed here; tests/test_ppo_train.py covers it with brax
        cfg = cfglib.load(
            p,
            [
                "pools.ordinary_capacity=100",
                "pools.excellent_capacity=10",
                "agent.batch_size=8",
                "env.num_envs=2",
                "env.mix_layouts=4",  # the general configs' banks, small
                "env.heldout_layouts=4",
                "train.eval_envs=2",
            ],
        )
        tr = make_trainer(cfg)
        assert tr.env.observation_size == 28
        built += 1
    assert built >= 12


def test_resume_reproduces_the_uninterrupted_run(tmp_path, reference_run):
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    partial = run(tiny(), d, progress=False, log=lambda *_: None, stop_after_chunks=2)
    assert partial.final == {}
    run(cfglib.load(d / "config.yaml"), d, resume=True, progress=False, log=lambda *_: None)
    _same_rows(_rows(ref_dir), _rows(d))
    a = json.loads((ref_dir / "eval.json").read_text())["final"]
    b = json.loads((d / "eval.json").read_text())["final"]
    assert a == b


def test_a_config_run_again_in_one_process_reuses_its_programs_and_gives_the_same_run(
    tmp_path, reference_run
):
    ref_dir, _ = reference_run
    train.RECENT.clear()
    said = {}
    for name in ("first", "again"):
        said[name] = lines = []
        result = run(tiny(), tmp_path / name, progress=False, log=lines.append)
        _same_rows(_rows(ref_dir), _rows(tmp_path / name))
        finals = [json.loads((d / "eval.json").read_text())["final"] for d in (ref_dir, tmp_path / name)]
        assert json.dumps(finals[0], sort_keys=True) == json.dumps(finals[1], sort_keys=True)
    assert any(line.startswith("compiled in") for line in said["first"])
    assert not any(line.startswith("compiled in") for line in said["again"])
    assert any("programs reused" in line for line in said["again"]) and result.compile_s == 0.0


def test_the_reuse_key_names_config_seeds_demonstrations_and_extra():
    from darcjax.programs import Recent

    base = Recent.key(tiny(), 1)
    assert Recent.key(tiny(), 1) == base
    demos = {"obs": np.zeros((3, 2), np.float32)}
    others = [
        Recent.key(tiny("train.seed=1"), 1),
        Recent.key(tiny(), 2),
        Recent.key(tiny(), 1, demos),
        Recent.key(tiny(), 1, {"obs": np.ones((3, 2), np.float32)}),
        Recent.key(tiny(), 1, extra=(("lidar_noise", 0.03),)),
    ]
    assert len({base, *others}) == 1 + len(others)
    assert Recent.key(tiny(), 1, demos) == Recent.key(tiny(), 1, {"obs": np.zeros((3, 2), np.float32)})
    recent = Recent(size=2)
    for i, key in enumerate(others[:3]):
        assert recent.put(key, i) == i
    assert recent.get(others[0]) is None and recent.get(others[1]) == 1 and recent.get(others[2]) == 2


def test_a_run_killed_between_checkpoints_resumes_on_the_uninterrupted_schedule(tmp_path):
    # Evaluations every 3 chunks, checkpoints every 2: the run is killed after chunk 3 (evaluated, a best
    # policy saved) before a checkpoint of it, so the resume starts from chunk 2, replays chunk 3 and must
    # evaluate at chunks 3 and 6 like the uninterrupted run, matching the best it already holds.
    sched = ("train.total_env_steps=120", "train.eval_every=60", "train.checkpoint_every=40")
    ref, d = tmp_path / "ref", tmp_path / "r"
    run(tiny(*sched), ref, progress=False, log=lambda *_: None)
    run(tiny(*sched), d, progress=False, log=lambda *_: None, stop_after_chunks=3)
    steps = sorted(int(p.name) for p in (d / "checkpoints").iterdir() if p.name.isdigit())
    shutil.rmtree(d / "checkpoints" / str(steps[-1]))  # the checkpoint the kill prevented
    assert [int(p.name) for p in (d / "best").iterdir() if p.name.isdigit()] == [steps[-1]]
    run(cfglib.load(d / "config.yaml"), d, resume=True, progress=False, log=lambda *_: None)
    evaluated = [r["env_steps"] for r in read_metrics(ref) if not np.isnan(r["eval_success_rate"])]
    assert evaluated == [steps[-1], steps[-1] + 60]
    _same_rows(_rows(ref), _rows(d))
    a, b = (json.loads((x / "eval.json").read_text()) for x in (ref, d))
    assert a["final"] == b["final"] and a["best"]["env_steps"] == b["best"]["env_steps"]


def test_ctrl_c_during_an_evaluation_keeps_the_chunk_out_and_the_resume_replays_it(
    tmp_path, reference_run, monkeypatch
):
    # Ctrl-C in the first evaluation (after chunk 2): the chunk is not committed, so the checkpoint is chunk
    # 1's and the resumed run replays chunk 2 with its evaluation, ending exactly as the reference.
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    real = train.evaluate_agent

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train, "evaluate_agent", interrupted)
    assert run(tiny(), d, progress=False, log=lambda *_: None).interrupted
    monkeypatch.setattr(train, "evaluate_agent", real)
    assert [r["env_steps"] for r in read_metrics(d)] == [r["env_steps"] for r in read_metrics(ref_dir)][:1]
    run(cfglib.load(d / "config.yaml"), d, resume=True, progress=False, log=lambda *_: None)
    _same_rows(_rows(ref_dir), _rows(d))


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_in_a_chunk_stops_after_it_once_or_at_once_twice(
    tmp_path, reference_run, monkeypatch, capfd, signals
):
    # A scheduler's SIGTERM while chunk 2 runs (here: as its rows are built; SIGTERM, not SIGINT, which a
    # test run in the background may have ignored from its start). Once: the chunk finishes, is committed
    # and checkpointed (step 64 + 2 x 20). Twice: the second raises there, so chunk 2 is not committed and
    # the checkpoint is chunk 1's. Either way the handlers are restored and the resume ends as the reference.
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    real, calls = train.stats_to_rows, []

    def rows_then_sigterm(stats):
        calls.append(1)
        if len(calls) == 2:
            for _ in range(signals):
                os.kill(os.getpid(), signal.SIGTERM)
        return real(stats)

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(train, "stats_to_rows", rows_then_sigterm)
    assert run(tiny("train.checkpoint_every=60"), d, progress=False, log=lambda *_: None).interrupted
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert "stopping after the chunk in flight" in capfd.readouterr().err  # said at the first signal
    monkeypatch.setattr(train, "stats_to_rows", real)
    saved = [int(p.name) for p in (d / "checkpoints").iterdir() if p.name.isdigit()]
    want = 64 + (2 if signals == 1 else 1) * 20
    assert max(saved) == want
    assert [r["env_steps"] for r in read_metrics(d)] == [84, 104][: 3 - signals]
    if signals == 1:  # (the resume of chunk 1's checkpoint is the evaluation test's above)
        run(cfglib.load(d / "config.yaml"), d, resume=True, progress=False, log=lambda *_: None)
        _same_rows(_rows(ref_dir), _rows(d))


def test_a_signal_ignored_from_the_start_stays_ignored_in_the_chunk_loop():
    # nohup or a shell's background job starts the process with SIGINT ignored: the loop leaves it so.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    term = signal.getsignal(signal.SIGTERM)
    try:
        with train._StopOnSignal() as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) == stop._handle
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is term
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_device_out_of_memory_is_a_clear_error_and_other_runtime_errors_are_not_hidden(
    tmp_path, monkeypatch, capsys, tiny_finished
):
    # What XLA raises when a GPU's memory is taken (by another process's preallocation, say).
    def oom(*a, **k):
        raise jax.errors.JaxRuntimeError(
            "RESOURCE_EXHAUSTED: Out of memory while trying to allocate 7 bytes."
        )

    monkeypatch.setattr(train, "run", oom)
    assert train._main(tiny(), tmp_path / "r", 1, False) == 1
    err = capsys.readouterr().err
    assert "ran out of memory (RESOURCE_EXHAUSTED: Out of memory while trying to allocate 7 bytes.)" in err
    assert "XLA_PYTHON_CLIENT_MEM_FRACTION" in err and f"--resume {tmp_path / 'r'}" in err
    # evaluate says the same of its own
    from darcjax import evaluate

    monkeypatch.setattr(evaluate, "_evaluate", oom)
    assert evaluate.main(["--run", str(tiny_finished)]) == 1
    assert "ran out of memory (RESOURCE_EXHAUSTED" in capsys.readouterr().err

    def other(*a, **k):
        raise jax.errors.JaxRuntimeError("INTERNAL: something else")

    monkeypatch.setattr(train, "run", other)
    with pytest.raises(jax.errors.JaxRuntimeError, match="INTERNAL"):
        train._main(tiny(), tmp_path / "r", 1, False)


def test_an_ignored_sigterm_stays_ignored_through_the_command(monkeypatch):
    seen = []
    monkeypatch.setattr(train, "_main", lambda *a: seen.append(signal.getsignal(signal.SIGTERM)) or 0)
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        assert train.main(["--config", str(ROOT / "configs/quick.yaml")]) == 0
        assert seen == [signal.SIG_IGN] and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_resume_without_pools_refills_them_and_keeps_the_step_count(tmp_path, reference_run):
    # Pools left out of the checkpoints (over checkpoint_pools_max_mb): the resume refills them with random
    # transitions, whose steps are not training steps. Rows and the final step follow the chunk count either
    # way; the state's own counter is what resuming the finished run (last check) evaluates and saves at.
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    cfg = tiny("train.checkpoint_pools_max_mb=0")
    run(cfg, d, progress=False, log=lambda *_: None, stop_after_chunks=2)
    notes = []
    run(cfg, d, resume=True, progress=False, log=notes.append)
    assert any("refilling" in n for n in notes)
    assert [r["env_steps"] for r in read_metrics(d)] == [r["env_steps"] for r in read_metrics(ref_dir)]
    want = json.loads((ref_dir / "eval.json").read_text())["final"]["env_steps"]
    assert json.loads((d / "eval.json").read_text())["final"]["env_steps"] == want
    # resuming the finished run refills the pools again and re-evaluates at the same step
    run(cfg, d, resume=True, progress=False, log=lambda *_: None)
    assert json.loads((d / "eval.json").read_text())["final"]["env_steps"] == want


def test_a_pool_smaller_than_the_run_is_pointed_out():
    # TINY: 16 warm-up iterations x 4 envs + 4 chunks x 5 iterations x 4 envs = 144 transitions per seed.
    # The note is part of what a run logs before it compiles (train._describe).
    from darcjax.trainer import make_trainer

    lines = []
    train._describe(make_trainer(tiny("pools.ordinary_capacity=143")), 1, lines.append)
    assert [x for x in lines if "144 transitions per seed" in x and "ordinary_capacity 143" in x]
    lines.clear()
    train._describe(make_trainer(tiny("pools.ordinary_capacity=144")), 1, lines.append)
    assert lines and not [x for x in lines if "overwritten" in x]


def test_a_learning_rate_decay_that_does_not_span_the_run_is_pointed_out():
    # TINY with 2 updates per iteration and 90 env steps: chunks of 5 iterations x 4 envs = 20 steps, so 5
    # whole chunks (not 90 / 4 = 22.5 iterations) and 5 x 5 x 2 = 50 updates per seed; each critic and actor
    # of DARC takes one optimiser step per update: read back from the optimisers' step counts after a run.
    from darcjax.trainer import agent_updates, make_train, make_trainer, seed_keys

    run = ["train.updates_per_iteration=2", "train.total_env_steps=90"]
    cfg = tiny(*run, "agent.lr_decay_updates=50")
    state, _ = jax.jit(make_train(cfg))(seed_keys(0, 1))
    counts = [
        int(leaf[0])
        for name in ("critic_opt", "actor_opt")
        for path, leaf in jax.tree_util.tree_leaves_with_path(getattr(state.agent, name))
        if jax.tree_util.keystr(path).endswith(".count")
    ]
    assert len(counts) == 8 and set(counts) == {50} == {agent_updates(cfg)}
    # A decay over the run is that count: the same run, to the last bit.
    over_run, _ = jax.jit(make_train(tiny(*run, "agent.lr_decay_updates=run")))(seed_keys(0, 1))
    assert all(
        np.array_equal(a, b) for a, b in zip(jax.tree.leaves(over_run), jax.tree.leaves(state), strict=True)
    )

    def notes(*extra):
        lines = []
        train._describe(make_trainer(tiny(*run, *extra)), 1, lines.append)
        return [x for x in lines if "lr_decay_updates" in x]

    assert (
        notes("agent.lr_decay_updates=50") == []
        and notes() == []
        and notes("agent.lr_decay_updates=run") == []
    )
    (short,) = notes("agent.lr_decay_updates=10", "agent.lr_final_fraction=0.1")
    assert "is 10 and the run makes 50 updates" in short
    assert "reach 0.1 x their start after 10 updates and stay there for the last 40" in short
    # 200 updates of decay to 0 over a run of 50: the rates end at 1 - 50 / 200 of their start
    (long,) = notes("agent.lr_decay_updates=200")
    assert (
        "end the run at 0.75 x their start, not at 0" in long and "agent.lr_decay_updates=50, or run," in long
    )
    # a "decay" to the start changes nothing; TD3's actors step every second update, so no count applies
    assert notes("agent.lr_decay_updates=10", "agent.lr_final_fraction=1.0") == []
    assert notes("agent.lr_decay_updates=10", "agent.algo=td3") == []


def test_an_infinite_threshold_is_not_a_fault(tmp_path):
    # P = 1 counts all stored experience as excellent: the threshold is -inf, a valid value, not a NaN stop.
    result = run(tiny("pools.excellent_quantile=1.0"), tmp_path / "r", progress=False, log=lambda *_: None)
    assert result.final["episodes"] == 4
    assert all(r["threshold"] == -np.inf for r in result.rows)


def test_resume_with_another_config_is_refused(tmp_path):
    d = tmp_path / "r"
    run(tiny(), d, progress=False, log=lambda *_: None, stop_after_chunks=1)
    with pytest.raises(train.ResumeError, match=r"agent.tau \(0.005 saved, 0.01 given\)"):
        run(tiny("agent.tau=0.01"), d, resume=True, progress=False, log=lambda *_: None)
    with pytest.raises(train.ResumeError, match="1 seed"):
        run(tiny(), d, seeds=2, resume=True, progress=False, log=lambda *_: None)


def test_resume_of_a_run_stopped_before_its_first_checkpoint_starts_it_over(tmp_path, reference_run):
    # A run that evaluated (rows in metrics.csv, a best policy, events) but wrote no checkpoint yet, as one
    # killed between its first evaluation and its first checkpoint leaves it.
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    run(tiny(), d, progress=False, log=lambda *_: None, stop_after_chunks=2)
    shutil.rmtree(d / "checkpoints")
    assert read_metrics(d) and any((d / "best").iterdir())
    assert train.main(["--resume", str(d)]) == 0
    _same_rows(_rows(ref_dir), _rows(d))
    a = json.loads((ref_dir / "eval.json").read_text())
    b = json.loads((d / "eval.json").read_text())
    assert a["final"] == b["final"] and a["best"]["env_steps"] == b["best"]["env_steps"]


def test_ctrl_c_before_training_exits_130_with_one_line(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train, "run", interrupted)
    d = tmp_path / "r"
    assert train.main(["--config", str(ROOT / "configs/quick.yaml"), "--out", str(d)]) == 130
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--resume {d}" in err and "Traceback" not in err


def test_sigterm_is_handled_as_ctrl_c_and_the_handler_is_restored(tmp_path, monkeypatch, capsys):
    # A scheduler's SIGTERM during set-up exits 130 with the resume hint, as Ctrl-C does.
    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this returns
        raise AssertionError("SIGTERM was not turned into an interrupt")

    monkeypatch.setattr(train, "run", terminated)
    before = signal.getsignal(signal.SIGTERM)
    d = tmp_path / "r"
    assert train.main(["--config", str(ROOT / "configs/quick.yaml"), "--out", str(d)]) == 130
    assert f"--resume {d}" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) is before


def test_multi_seed_equals_separate_runs(tmp_path, reference_run):
    ref_dir, _ = reference_run
    run(tiny(), tmp_path / "two", seeds=2, progress=False, log=lambda *_: None)
    run(tiny("train.seed=1"), tmp_path / "one", progress=False, log=lambda *_: None)
    rows = _rows(tmp_path / "two")
    _same_rows([r for r in rows if r["seed"] == 0], _rows(ref_dir))
    _same_rows([r for r in rows if r["seed"] == 1], _rows(tmp_path / "one"))
    assert not np.allclose(
        [r["critic_loss"] for r in rows if r["seed"] == 0], [r["critic_loss"] for r in rows if r["seed"] == 1]
    )


def test_per_environment_exploration_noise_reaches_the_training_actions(tmp_path, reference_run):
    ref_dir, _ = reference_run
    run(tiny("agent.exploration_noise_max=0.8"), tmp_path / "wide", progress=False, log=lambda *_: None)
    wide, ref = _rows(tmp_path / "wide"), _rows(ref_dir)
    assert len(wide) == len(ref)
    # the warm-up's random steps are the same; the noisier training actions change the rewards after them
    assert not np.allclose([r["reward_mean"] for r in wide], [r["reward_mean"] for r in ref])
    assert all(np.isfinite(r["critic_loss"]) for r in wide)


def _cli(args, env=None, **kw):
    return subprocess.run(
        [sys.executable, "-m", "darcjax.train", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        cwd=kw.get("cwd"),
        timeout=kw.get("timeout", 600),
    )


def _sets(*extra):
    return [a for s in TINY + list(extra) for a in ("--set", s)]


def test_four_cpu_devices_give_the_per_seed_results_of_separate_runs(tmp_path, reference_run):
    ref_dir, _ = reference_run
    flags = four_cpu_devices()
    p = _cli(
        [
            "--config",
            str(ROOT / "configs/quick.yaml"),
            *_sets(),
            "--seeds",
            "4",
            "--out",
            str(tmp_path / "r"),
        ],
        env=flags,
    )
    assert p.returncode == 0, p.stderr
    assert "x4" in p.stdout
    rows = _rows(tmp_path / "r")
    for seed in range(4):
        assert [r["env_steps"] for r in rows if r["seed"] == seed] == [r["env_steps"] for r in _rows(ref_dir)]
    _same_first_chunk([r for r in rows if r["seed"] == 0], _rows(ref_dir))


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--set", "env.num_env=3"], "env.num_env: unknown key"),
        (["--set", "env.num_envs=many"], "env.num_envs: Input should be a valid integer"),
        (["--config", "missing.yaml"], "config file not found: missing.yaml"),
        (["--seeds", "0"], "--seeds must be at least 1"),
        (["--resume", "nowhere"], "not a run folder"),
        # refused while the run is set up (demonstrations, layouts), before its folder would be made
        (
            ["--config", str(ROOT / "configs/peemef_darc.yaml"), "--set", "reward.goal_reward=300"],
            "recorded for a different setting",
        ),
        (["--config", str(ROOT / "configs/corridor_3m.yaml"), "--set", "env.goal_clearance=1.6"], "layout"),
        (["--seeds", "200", "--set", "pools.max_memory_gb=0.01"], "pools.max_memory_gb"),
    ],
)
def test_bad_input_is_one_line_status_2_and_writes_nothing(tmp_path, monkeypatch, capfd, args, pattern):
    # The command's main in this process (argparse's refusals exit through SystemExit), run in an empty folder.
    monkeypatch.chdir(tmp_path)
    rc, err = _main_here(args, capfd)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0], err
    assert list(tmp_path.iterdir()) == []


def _main_here(args, capfd):
    """(exit status, stderr) of ``python -m darcjax.train ARGS`` run as ``train.main`` in this process."""
    capfd.readouterr()
    try:
        rc = train.main(args)
    except SystemExit as e:
        rc = e.code
    return rc, capfd.readouterr().err


def test_existing_run_folder_without_resume_is_refused(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "keep.txt").write_text("x")
    p = _cli(["--out", str(tmp_path / "r")], timeout=120)
    assert p.returncode == 2 and "already exists" in p.stderr
    assert [f.name for f in (tmp_path / "r").iterdir()] == ["keep.txt"]


def test_non_finite_stops_with_a_clear_message(tmp_path, capfd):
    d = tmp_path / "r"
    args = [
        "--config",
        str(ROOT / "configs/quick.yaml"),
        *_sets("agent.critic_lr=1e30", "agent.actor_lr=1e30"),
    ]
    rc, err = _main_here([*args, "--out", str(d)], capfd)
    assert rc == 3, err
    assert "non-finite" in err and "env step" in err and "start a new run" in err
    assert not (d / "eval.json").exists()


def test_sigterm_mid_training_saves_a_checkpoint_then_resume_finishes(tmp_path, reference_run):
    ref_dir, _ = reference_run
    d = tmp_path / "r"
    cmd = [sys.executable, "-m", "darcjax.train", "--config", str(ROOT / "configs/quick.yaml")]
    cmd += [
        *_sets("train.total_env_steps=400", "train.eval_every=0", "train.checkpoint_every=200"),
        "--out",
        str(d),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and not (d / "metrics.csv").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # after the first chunk, before the first scheduled checkpoint at 200
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "interrupted: saving a checkpoint" in out + err
    saved = sorted(int(p.name) for p in (d / "checkpoints").glob("*") if p.name.isdigit())
    assert saved and saved[-1] < 400
    assert train.main(["--resume", str(d)]) == 0  # the resume in this process: only the folder carries over
    steps = [r["env_steps"] for r in read_metrics(d)]
    assert steps == sorted(steps) and len(set(steps)) == len(steps) and steps[-1] >= 400


def test_make_train_compiles_a_whole_run():
    from darcjax.trainer import make_train, seed_keys

    cfg = tiny()
    state, stats = jax.jit(make_train(cfg, seeds=2))(seed_keys(0, 2))
    assert stats.critic_loss.shape == (2, 4)
    assert np.all(np.asarray(state.env_steps) == 64 + 80)


def test_evaluation_rounds_join_episodes_and_keep_one_rounds_traces():
    from darcjax.train import compiled, evaluate_agent
    from darcjax.trainer import make_trainer, seed_keys

    tr = make_trainer(tiny("train.eval_envs=3"))
    fns = compiled(tr)
    agent = fns.init(seed_keys(0, 2)).agent
    out = evaluate_agent(tr, fns.evaluate, agent, seed_keys(5, 2), episodes=7)  # 3 rounds of 3, cut to 7
    assert out.success.shape == (2, 7) and out.shortest_path.shape == (2, 7)
    assert out.trajectory.shape == (2, 41, 3, 2)  # max_steps 40 + 1, first round's 3 traces
    assert np.all(out.success | out.collision | out.timeout)  # every episode ended one way


def test_evaluate_cli_writes_the_protocol_json_and_a_plot(tmp_path, reference_run, capsys):
    from darcjax.evaluate import main as evaluate_main

    ref_dir, _ = reference_run
    out, png = tmp_path / "e.json", tmp_path / "t.png"
    args = [
        "--run",
        str(ref_dir),
        "--arena",
        "open",
        "--episodes",
        "6",
        "--json",
        str(out),
        "--plot",
        str(png),
    ]
    assert evaluate_main(args) == 0
    res = json.loads(out.read_text())
    assert {"success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl", "episodes"} <= set(
        res
    )
    assert res["episodes"] == 6 and res["arena"] == "open"
    assert res["success_rate"] + res["collision_rate"] + res["timeout_rate"] == pytest.approx(1.0)
    assert png.stat().st_size > 5000
    assert "success_rate" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        evaluate_main(["--run", str(tmp_path / "nowhere")])
    assert e.value.code == 2


def test_resume_from_a_checkpoint_of_another_shape_is_refused_clearly(tmp_path):
    d = tmp_path / "r"
    run(tiny(), d, progress=False, log=lambda *_: None, stop_after_chunks=1)
    # the same folder, but its config now asks for wider networks than the checkpoint holds
    text = (d / "config.yaml").read_text()
    assert "- 16" in text
    (d / "config.yaml").write_text(text.replace("- 16", "- 24"))
    p = _cli(["--resume", str(d)])
    assert p.returncode == 2, p.stderr
    # one line naming the first leaf that differs, found before orbax reads an array (a restore orbax
    # abandons part-way leaves its threads printing "Event loop is closed" tracebacks after the line)
    errors = [line for line in p.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith("python -m darcjax.train: error: "), p.stderr
    assert "Traceback" not in p.stderr and "Event loop is closed" not in p.stderr, p.stderr
    assert "is stored as float32[1, 16], this config's is float32[1, 24]" in p.stderr, p.stderr
    assert "compiled in" not in p.stdout  # refused from the checkpoint's metadata, before the compile
