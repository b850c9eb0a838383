"""The persistent compilation cache: where it goes, how it is turned off, and that a second process reads it."""

import argparse
import importlib
import os
import subprocess
import sys

import pytest

from darcjax import compile_cache

PROGRAM = """
import sys, time, jax, jax.numpy as jnp
from darcjax import compile_cache
folder = compile_cache.configure(compile_cache_args)
def f(x):
    for _ in range(30):
        x = jnp.sin(x) @ x
    return x
jax.jit(f).lower(jnp.ones((64, 64))).compile()
print(folder)
"""


def _run(env_extra, flag=False):
    env = {k: v for k, v in os.environ.items() if k != "DARCJAX_COMPILE_CACHE"} | env_extra
    code = f"import argparse\ncompile_cache_args = argparse.Namespace(no_compile_cache={flag})\n" + PROGRAM
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1]


def test_default_folder_is_the_user_cache(tmp_path, monkeypatch):
    monkeypatch.delenv("DARCJAX_COMPILE_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compile_cache.resolve() == tmp_path / "darcjax" / "jax"
    assert compile_cache.resolve(disabled=True) is None
    for off in ("0", "off", "False", "no"):
        monkeypatch.setenv("DARCJAX_COMPILE_CACHE", off)
        assert compile_cache.resolve() is None
    monkeypatch.setenv("DARCJAX_COMPILE_CACHE", str(tmp_path / "elsewhere"))
    assert compile_cache.resolve() == tmp_path / "elsewhere"


def test_a_second_process_reads_what_the_first_wrote(tmp_path):
    folder = tmp_path / "cache"
    assert _run({"DARCJAX_COMPILE_CACHE": str(folder)}) == str(folder)
    entries = sorted(p.name for p in folder.iterdir())
    assert entries, "the first compile wrote nothing"
    # The same program again: nothing new is written (it was read back), so the entries are unchanged.
    _run({"DARCJAX_COMPILE_CACHE": str(folder)})
    assert sorted(p.name for p in folder.iterdir()) == entries


def test_flag_and_variable_turn_it_off(tmp_path):
    assert _run({"XDG_CACHE_HOME": str(tmp_path)}, flag=True) == "None"
    assert _run({"XDG_CACHE_HOME": str(tmp_path), "DARCJAX_COMPILE_CACHE": "0"}) == "None"
    assert not (tmp_path / "darcjax").exists()


def test_unwritable_folder_leaves_the_cache_off_with_a_note(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DARCJAX_COMPILE_CACHE", str(blocker / "cache"))
    assert compile_cache.configure(argparse.Namespace(no_compile_cache=False)) is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("note: compilation cache off")


@pytest.mark.parametrize("command", ["train", "evaluate", "export", "collect"])
def test_every_compiling_command_has_the_flag(command, capsys):
    module = importlib.import_module(f"darcjax.{command}")
    with pytest.raises(SystemExit) as e:
        module.main(["--help"])
    assert e.value.code == 0 and "--no-compile-cache" in capsys.readouterr().out
