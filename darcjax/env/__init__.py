"""Mapless TurtleBot3 navigation in MuJoCo MJX: ``make(arena, env, reward, **overrides) -> NavEnv``.

See :mod:`darcjax.env.navigation` for the start bank and the auto-reset, :mod:`darcjax.env.layouts` for
the arenas.
"""

from darcjax.env.layouts import ARENAS as LAYOUTS
from darcjax.env.layouts import Layout, LayoutError
from darcjax.env.navigation import EnvState, EpisodeMetrics, NavEnv, StartBank, make

ARENAS = (*LAYOUTS, "random")
"""Names accepted by :func:`make`."""

__all__ = ["ARENAS", "EnvState", "EpisodeMetrics", "Layout", "LayoutError", "NavEnv", "StartBank", "make"]
