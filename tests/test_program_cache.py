"""The traced programs kept on disk (darcjax.program_cache): a repeated run reads them back instead of
tracing, trains exactly as a run without them, and a damaged or foreign file is traced again."""

import csv
import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import program_cache, train
from darcjax.evaluation import make_evaluator, over_seeds
from darcjax.programs import compiled
from darcjax.trainer import make_trainer, seed_keys

QUICK = Path(__file__).parent.parent / "configs" / "quick.yaml"
TIMING = ("wall_s", "env_steps_per_s", "eval_wall_s")


def _rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def kept(tmp_path_factory, tiny_finished):
    """The program cache on in a folder of its own for this module's runs, and the count of programs traced
    (``traced``, a list the tests empty). ``tiny_finished``, the reference, is built before, without it."""
    assert program_cache.folder() is None
    folder = tmp_path_factory.mktemp("kept") / "programs"
    program_cache.use(folder)
    traced = []
    mp = pytest.MonkeyPatch()
    real = program_cache._export
    mp.setattr(program_cache, "_export", lambda *a: traced.append(1) or real(*a))
    yield folder, traced
    mp.undo()
    program_cache.use(None)
    train.RECENT.clear()


def _run(run_dir: Path, *overrides: str) -> None:
    train.RECENT.clear()  # a run must build its programs, not reuse this process's
    train.run(cfglib.load(QUICK, [*TINY, *overrides]), run_dir, progress=False, log=lambda *_: None)


def test_a_repeated_run_reads_its_programs_back_and_trains_as_a_run_without_them(
    kept, tmp_path, tiny_finished
):
    folder, traced = kept
    _run(tmp_path / "first")
    names = sorted(p.name.split("-")[0] for p in folder.iterdir())
    assert names == ["check", "chunk", "evaluate", "init", "warmup"] and len(traced) == 5
    _run(tmp_path / "second")
    assert len(traced) == 5  # nothing traced again
    # the same rows as the session's run of this config through jax.jit alone, bit for bit
    assert _rows(tmp_path / "first") == _rows(tmp_path / "second") == _rows(tiny_finished)


def test_a_damaged_or_foreign_program_file_is_traced_again(kept, tmp_path, tiny_finished):
    folder, traced = kept
    if not any(folder.glob("chunk-*")):  # run alone: write the programs first
        _run(tmp_path / "first")
    chunk = next(folder.glob("chunk-*"))
    chunk.write_bytes(b"not a program")
    init = next(folder.glob("init-*"))
    init.write_bytes(next(folder.glob("warmup-*")).read_bytes())  # a readable program for other inputs
    del traced[:]
    _run(tmp_path / "again")
    assert len(traced) == 2  # the chunk and init, written again
    assert _rows(tmp_path / "again") == _rows(tiny_finished)
    del traced[:]
    _run(tmp_path / "third")
    assert traced == []


def test_a_config_field_is_part_of_the_key(kept, tmp_path, tiny_finished):
    folder, traced = kept
    if not any(folder.glob("chunk-*")):
        _run(tmp_path / "first")
    del traced[:]
    # a field the programs do not read (the run's length) still names other programs: all five traced again
    _run(tmp_path / "longer", "train.total_env_steps=100")
    assert len(traced) == 5
    assert _rows(tmp_path / "longer")[: len(_rows(tiny_finished))] == _rows(tiny_finished)


def test_what_jax_export_refuses_and_an_edited_source_compile_as_before(
    kept, tmp_path, tiny_finished, monkeypatch
):
    folder, traced = kept

    def refuse(*a, **k):
        raise ValueError("a custom call export cannot promise")

    monkeypatch.setattr(program_cache.export, "export", refuse)
    _run(tmp_path / "refused", "train.keep_checkpoints=9")  # programs not in the folder yet
    assert _rows(tmp_path / "refused") == _rows(tiny_finished)
    monkeypatch.undo()
    monkeypatch.setattr(program_cache, "source_digest", lambda: "edited since import")
    files = sorted(folder.iterdir())
    del traced[:]
    _run(tmp_path / "edited", "train.keep_checkpoints=9")
    assert traced == [] and sorted(folder.iterdir()) == files  # nothing read, traced for the file or written


def test_no_program_depends_on_train_seed_which_the_key_leaves_out():
    # The key omits train.seed (it reaches the programs only through their key inputs): the lowered
    # programs of two seeds must be the same text.
    texts = []
    for seed in (0, 7):
        cfg = cfglib.load(QUICK, [*TINY, f"train.seed={seed}"])
        fns = compiled(make_trainer(cfg))
        keys = seed_keys(seed, 1)
        state = jax.eval_shape(fns.init, keys)
        texts.append(
            [
                fns.init.lower(keys).as_text(),
                fns.warmup.lower(state).as_text(),
                fns.chunk.lower(state, 0).as_text(),
                fns.evaluate.lower(state.agent, keys, np.int32(0)).as_text(),
                # and the evaluation `python -m darcjax.evaluate` builds from a run's config
                over_seeds(make_evaluator(cfg).evaluate).lower(state.agent, keys, np.int32(0)).as_text(),
            ]
        )
    assert texts[0] == texts[1]


def test_the_key_names_the_parts_the_source_and_the_versions(monkeypatch):
    def key(parts):
        return program_cache.program_key(parts, program_cache.common())

    base = key({"program": "chunk", "config": {"a": 1}})
    assert base == key({"config": {"a": 1}, "program": "chunk"})
    assert base != key({"program": "chunk", "config": {"a": 2}})
    assert base != key({"program": "warmup", "config": {"a": 1}})
    monkeypatch.setattr(program_cache, "_SOURCE_AT_IMPORT", "edited")
    monkeypatch.setattr(program_cache, "source_digest", lambda: "edited")
    assert base != key({"program": "chunk", "config": {"a": 1}})
    monkeypatch.undo()
    monkeypatch.setattr(program_cache, "_version", lambda name: "9.9" if name == "jax" else "1")
    assert base != key({"program": "chunk", "config": {"a": 1}})
    monkeypatch.undo()
    monkeypatch.setattr(program_cache, "source_digest", lambda: "edited since import")
    assert program_cache.common() is None  # an edit since import: no key, the cache is not used


def test_the_commands_keep_programs_beside_the_compilation_cache_and_the_switch_turns_both_off(
    tmp_path, monkeypatch
):
    import argparse

    from darcjax import compile_cache

    before, jax_dir = program_cache.folder(), jax.config.jax_compilation_cache_dir
    sizes = (
        jax.config.jax_persistent_cache_min_compile_time_secs,
        jax.config.jax_persistent_cache_min_entry_size_bytes,
    )
    try:
        compile_cache.enable(tmp_path / "jax")
        assert program_cache.folder() == tmp_path / "jax-programs"
        assert compile_cache.configure(argparse.Namespace(no_compile_cache=True)) is None
        assert program_cache.folder() is None
        monkeypatch.setenv("DARCJAX_PROGRAM_CACHE", "0")  # the program cache alone off
        compile_cache.enable(tmp_path / "jax")
        assert program_cache.folder() is None and jax.config.jax_compilation_cache_dir == str(
            tmp_path / "jax"
        )
    finally:
        program_cache.use(before)
        jax.config.update("jax_compilation_cache_dir", jax_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", sizes[0])
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", sizes[1])


def test_evaluate_reads_its_program_back_and_scores_as_without_it(kept, tiny_finished, tmp_path):
    from darcjax import evaluate, memory

    folder, traced = kept
    program_cache.use(None)
    evaluate.EVALUATORS.clear()
    plain, _, _ = evaluate.evaluate_run(tiny_finished, episodes=12, log=lambda *_: None)
    program_cache.use(folder)
    runs = []
    for _ in range(2):
        evaluate.EVALUATORS.clear()  # as a new command would: the program built again, from the folder
        del traced[:]
        runs.append(evaluate.evaluate_run(tiny_finished, episodes=12, log=lambda *_: None)[0])
        runs[-1]["traced"] = len(traced)
    assert [r.pop("traced") for r in runs] == [1, 0]  # written by the first, read back by the second
    assert len(list(folder.glob("evaluation-*"))) == 1
    same = [json.dumps(r, sort_keys=True) for r in (*runs, plain)]  # as text: NaN equals NaN
    assert same[0] == same[1] == same[2] and np.isfinite(plain["mean_return"])
    # a perturbation is another program: traced and kept beside the first, and it scores otherwise
    evaluate.EVALUATORS.clear()
    del traced[:]
    late, _, _ = evaluate.evaluate_run(
        tiny_finished, episodes=12, log=lambda *_: None, perturb={"latency": 1}
    )
    assert len(traced) == 1 and len(list(folder.glob("evaluation-*"))) == 2
    assert late["mean_return"] != plain["mean_return"]
    # a run that differs only in train.seed evaluates through the same program (its keys are fixed): read
    # back, not traced, and it scores the same agent the same
    other = tmp_path / "seed7"
    shutil.copytree(tiny_finished, other)
    saved = yaml.safe_load((other / "config.yaml").read_text())
    saved["train"]["seed"] = 7
    (other / "config.yaml").write_text(yaml.safe_dump(saved))
    evaluate.EVALUATORS.clear()
    del traced[:]
    seven, _, _ = evaluate.evaluate_run(other, episodes=12, log=lambda *_: None)
    assert traced == [] and len(list(folder.glob("evaluation-*"))) == 2
    assert json.dumps(seven, sort_keys=True) == json.dumps(plain, sort_keys=True)
    # the memory check reads the program's output shapes: the same bytes as tracing the evaluation
    cfg, seeds, agent, _, _ = evaluate.load_checkpoint(tiny_finished, log=lambda *_: None)
    # restored into abstract shapes, still device arrays (what load_agent's callers get)
    assert all(isinstance(x, jax.Array) for x in jax.tree.leaves(agent))
    evaluate.EVALUATORS.clear()
    evaluate.evaluate_run(tiny_finished, episodes=12, log=lambda *_: None)  # the unperturbed one, read back
    ((ev, program),) = evaluate.EVALUATORS._built.values()
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    envs = ev.config.train.eval_envs
    assert isinstance(program, program_cache.FlatProgram)
    assert memory.evaluation_need(ev.eval_env, program, agent, keys, envs, 12) == memory.evaluation_need(
        ev.eval_env, evaluate.over_seeds(ev.evaluate), agent, keys, envs, 12
    )

    def untraceable(*_: object) -> None:
        raise AssertionError("traced although its output shapes were given")

    # given the shapes (as the cache path's check is), the evaluation is not traced to learn them
    assert memory.evaluation_need(
        ev.eval_env, untraceable, agent, keys, envs, 12, program.out_info
    ) == memory.evaluation_need(ev.eval_env, program, agent, keys, envs, 12)
    evaluate.EVALUATORS.clear()


def test_an_evaluation_too_large_for_memory_is_refused_before_its_compile(kept, tiny_finished, monkeypatch):
    from darcjax import evaluate, memory
    from darcjax.config import ConfigError

    folder, traced = kept
    compiles = []
    real = jax.stages.Lowered.compile
    monkeypatch.setattr(
        jax.stages.Lowered, "compile", lambda self, *a, **k: compiles.append(1) or real(self, *a, **k)
    )
    monkeypatch.setattr(memory, "host_memory", lambda: 1000)  # a machine of 1 kB: nothing fits

    def refused() -> None:
        evaluate.EVALUATORS.clear()
        with pytest.raises(ConfigError, match="lower --episodes"):
            evaluate.evaluate_run(tiny_finished, episodes=12, log=lambda *_: None, perturb={"latency": 2})
        assert not evaluate.EVALUATORS._built  # nothing refused is kept for the next call

    shapes = []  # what each check was handed: the lowered program's output shapes, or None
    need = memory.evaluation_need
    monkeypatch.setattr(memory, "evaluation_need", lambda *a: shapes.append(a[6]) or need(*a))
    before = len(list(folder.glob("evaluation-*")))
    del traced[:]
    refused()  # traced into the folder, refused before its compile
    refused()  # read back from the folder, refused again
    assert traced == [1] and len(list(folder.glob("evaluation-*"))) == before + 1
    assert len(shapes) == 2 and all(s is not None for s in shapes)  # no second trace to learn the shapes
    monkeypatch.setattr(program_cache, "_export", lambda *a: 1 / 0)  # a program jax.export refuses ...
    monkeypatch.setattr(program_cache, "_load", lambda *a: None)
    refused()  # ... is checked before its compile too
    before_off = program_cache.folder()
    program_cache.use(None)  # and with the program cache off, on a trace before the first call
    try:
        refused()
    finally:
        program_cache.use(before_off)
    assert compiles == []
    monkeypatch.undo()
    late, _, _ = evaluate.evaluate_run(
        tiny_finished, episodes=12, log=lambda *_: None, perturb={"latency": 2}
    )
    assert np.isfinite(late["mean_return"])
    evaluate.EVALUATORS.clear()
