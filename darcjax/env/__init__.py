"""Mapless TurtleBot3 navigation in MuJoCo MJX: ``make(arena, env, reward, **overrides) -> NavEnv``.

See :mod:`darcjax.env.navigation` for the start bank and the auto-reset, :mod:`darcjax.env.layouts` for
the arenas.
"""

import contextlib
import io

from darcjax.versions import check_installed

# A mismatched mujoco / mujoco-mjx pair fails inside MJX with an AttributeError; say so in one line first.
check_installed()

# darcjax uses MJX's JAX backend only. At import, mujoco-mjx prints on stdout that its optional Warp backend
# is missing; kept out, so stdout stays machine-readable (benchmark JSON lines) and errors stay one line.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401, E402

from darcjax.env.layouts import ARENAS as LAYOUTS  # noqa: E402
from darcjax.env.layouts import Layout, LayoutError  # noqa: E402
from darcjax.env.navigation import EnvState, EpisodeMetrics, NavEnv, StartBank, make  # noqa: E402

ARENAS = (*LAYOUTS, "random", "mix", "heldout", "validation")
"""Names accepted by :func:`make`: the named layouts, ``random``, and the procedural banks ``mix``,
``heldout`` and ``validation`` (:mod:`darcjax.env.families`)."""

__all__ = ["ARENAS", "EnvState", "EpisodeMetrics", "Layout", "LayoutError", "NavEnv", "StartBank", "make"]
