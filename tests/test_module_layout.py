"""The package's layering, read from the source with ``ast`` (nothing is imported): no module imports a
command module, and the deploy runtime imports nothing of JAX."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "darcjax"
COMMANDS = {
    "darcjax.train",
    "darcjax.evaluate",
    "darcjax.export",
    "darcjax.collect",
    "darcjax.compare",
    "darcjax.tabulate",
}
"""Modules run as ``python -m``; what they share lives in library modules."""
ENTRY_POINTS = {"darcjax.__main__"}
"""``python -m darcjax`` is ``python -m darcjax.train``."""


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path, name: str | None = None) -> set[str]:
    """Every module an ``import`` or ``from ... import`` anywhere in ``path`` (module ``name``, default from
    its place in the package) names, function bodies too; ``from pkg import name`` counts as ``pkg`` and
    ``pkg.name`` (the name may be a submodule)."""
    tree = ast.parse(path.read_text(), str(path))
    name = name or module_name(path)
    package = name.rsplit(".", 1)[0] if path.name != "__init__.py" else name
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_the_walk_finds_the_package():
    names = {module_name(p) for p in MODULES}
    assert names >= COMMANDS and "darcjax.run_folder" in names and "darcjax.evaluation" in names


def test_imported_sees_function_level_and_package_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text(
        "def g():\n    from darcjax import train\n    import darcjax.export as e\n    from . import collect\n"
    )
    assert {"darcjax.train", "darcjax.export", "darcjax.collect"} <= imported(f, "darcjax.m")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p))
def test_no_module_imports_a_command(path):
    name = module_name(path)
    if name in ENTRY_POINTS:
        return
    bad = sorted((imported(path) & COMMANDS) - {name})
    assert not bad, f"{name} imports the command module(s) {bad}: move what they share into a library module"


@pytest.mark.parametrize("path", sorted((PACKAGE / "deploy").rglob("*.py")), ids=lambda p: module_name(p))
def test_deploy_imports_nothing_of_jax(path):
    roots = {m.split(".")[0] for m in imported(path)}
    assert not roots & {"jax", "jaxlib", "flax", "optax", "orbax", "mujoco", "chex"}, module_name(path)
    outside = {m for m in imported(path) if m.startswith("darcjax") and not m.startswith("darcjax.deploy")}
    assert not outside - {"darcjax"}, f"{module_name(path)} imports {sorted(outside)}"


@pytest.mark.parametrize("name", ["darcjax.planner", "darcjax.demonstrations"])
def test_the_expert_does_not_import_the_learners_pools(name):
    path = PACKAGE.parent.joinpath(*name.split(".")).with_suffix(".py")
    assert "darcjax.algo.pools" not in imported(path), f"{name}: Transition comes from darcjax.types"
