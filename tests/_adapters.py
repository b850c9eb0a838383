"""The setting the adapter tests share: a narrow corridor, short episodes and a small bank, driven with fixed
actions that end some episodes on a wall (terminated) and others at the step limit (truncated)."""

from __future__ import annotations

import numpy as np

FIELDS = dict(max_steps=60, start_variants=8, goal_candidates=16)
"""Env field overrides of the ``corridor_2m`` arena the tests build."""
N = 8
STEPS = 150


def actions(t: int, n: int = N) -> np.ndarray:
    """Fixed actions (n, 2) float32 at step t: forward at full speed, each env with its own gentle turn that
    flips sign."""
    w = 0.15 * np.sin(0.05 * t + np.arange(n))
    return np.stack([np.ones(n), w], axis=1).astype(np.float32)
