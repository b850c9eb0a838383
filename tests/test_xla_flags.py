"""The XLA flag the commands set for a shorter GPU compile: when it is added, when it is left alone, that
the commands add it before their first computation, and that XLA accepts it on a CPU."""

import contextlib
import os
import subprocess
import sys

import pytest

from darcjax import xla_flags


def test_added_to_empty_and_to_other_flags():
    env = {}
    assert xla_flags.apply(env) == "--xla_gpu_enable_triton_gemm=false"
    assert env["XLA_FLAGS"] == "--xla_gpu_enable_triton_gemm=false"
    env = {"XLA_FLAGS": "--xla_backend_optimization_level=0"}
    xla_flags.apply(env)
    assert env["XLA_FLAGS"] == "--xla_backend_optimization_level=0 --xla_gpu_enable_triton_gemm=false"
    # A second call adds nothing: the flag is there now.
    assert xla_flags.apply(env) is None
    assert env["XLA_FLAGS"].count("triton_gemm") == 1


@pytest.mark.parametrize("value", ["1", "on", "TRUE", " yes "])
def test_opt_out_leaves_xla_default(value):
    env = {"DARCJAX_TRITON_GEMM": value, "XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    assert xla_flags.apply(env) is None
    assert env == {"DARCJAX_TRITON_GEMM": value, "XLA_FLAGS": "--xla_dump_to=/tmp/x"}


@pytest.mark.parametrize(
    "flags",
    [
        "--xla_gpu_enable_triton_gemm=true",
        "--xla_dump_to=/tmp/x --xla_gpu_enable_triton_gemm=true",
        "--xla_gpu_enable_triton_gemm",
    ],
)
def test_user_setting_wins(flags):
    env = {"XLA_FLAGS": flags, "DARCJAX_TRITON_GEMM": "0"}
    assert xla_flags.apply(env) is None
    assert env["XLA_FLAGS"] == flags


def test_a_flag_that_only_begins_with_its_name_is_another_flag():
    env = {"XLA_FLAGS": "--xla_gpu_enable_triton_gemm_int4=true"}
    assert xla_flags.apply(env) == "--xla_gpu_enable_triton_gemm=false"
    assert env["XLA_FLAGS"] == "--xla_gpu_enable_triton_gemm_int4=true --xla_gpu_enable_triton_gemm=false"


def test_commands_set_it_while_parsing(monkeypatch, tmp_path):
    """train, evaluate, export and collect apply the flag right after parsing, before any computation: an error
    after that point (a run folder that does not exist) still leaves it in the environment."""
    from darcjax import collect, evaluate, export, train

    for main, argv in (
        (train.main, ["--resume", str(tmp_path / "none")]),
        (evaluate.main, ["--run", str(tmp_path / "none")]),
        (export.main, ["--run", str(tmp_path / "none"), "--out", str(tmp_path / "out")]),
        (
            collect.main,
            ["--config", str(tmp_path / "none.yaml"), "--transitions", "8", "--out", str(tmp_path / "d")],
        ),
    ):
        monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0")
        monkeypatch.delenv("DARCJAX_TRITON_GEMM", raising=False)
        with contextlib.suppress(SystemExit):
            main(argv)
        assert os.environ["XLA_FLAGS"].endswith("--xla_gpu_enable_triton_gemm=false"), main


def test_xla_accepts_the_flag_on_cpu():
    """XLA aborts a process on a flag it does not know; the commands must still start on a CPU."""
    env = {**os.environ, "XLA_FLAGS": "--xla_gpu_enable_triton_gemm=false", "JAX_PLATFORMS": "cpu"}
    code = "import jax.numpy as jnp; print(float((jnp.arange(4.0) @ jnp.arange(4.0))))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "14.0"
    bad = {**env, "XLA_FLAGS": "--xla_no_such_flag_darcjax=1"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=bad, timeout=120)
    assert r.returncode != 0  # so the check above would see a flag XLA dropped


def test_a_run_folder_records_the_flags_it_started_with(tmp_path, monkeypatch):
    import json

    from darcjax import config as cfglib
    from darcjax.run_folder import start_folder

    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_gpu_enable_triton_gemm=false")
    start_folder(tmp_path / "r", cfglib.load(cfglib.builtin_config_path("quick")), 2)
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    assert info["seeds"] == 2
    assert info["xla_flags"] == "--xla_backend_optimization_level=0 --xla_gpu_enable_triton_gemm=false"
