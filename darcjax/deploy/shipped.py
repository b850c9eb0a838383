"""Policies shipped inside the package (``darcjax/policies/<name>/``), loadable by name without training.

A shipped policy is an export folder as ``python -m darcjax.export`` writes it (``policy.json``,
``policy.safetensors``, ``policy.onnx``), with the run's ``config.yaml``, ``metrics.csv`` and held-out table
beside it. :func:`shipped_names` lists what an install holds (``general``: trained on the layout mix, its
README.md gives its held-out table).
"""

from __future__ import annotations

from pathlib import Path

SHIPPED_DIR = Path(__file__).resolve().parents[1] / "policies"


def shipped_names() -> list[str]:
    """Names of the shipped policies (folders of ``darcjax/policies`` holding a ``policy.json``), sorted."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "policy.json").is_file())


def resolve(path: str | Path) -> Path:
    """``path`` itself where it exists; else the shipped policy of that name; else ``path`` unchanged (the
    caller reports it missing)."""
    p = Path(path)
    if p.exists() or p.parent != Path("."):
        return p
    if str(path) in shipped_names():
        return SHIPPED_DIR / str(path)
    return p
