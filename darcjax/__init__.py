"""darcjax: PEEMEF-DARC mapless navigation trained end to end in JAX and MuJoCo MJX."""

import sys as _sys

__version__ = "0.1.0"

if "-m" in getattr(_sys, "orig_argv", ()):
    # `python -m darcjax.COMMAND` with a mismatched mujoco / mujoco-mjx pair: one line and exit 2, not a
    # traceback. Imported only then, so that `import darcjax.deploy` on a robot loads nothing else.
    from darcjax.versions import exit_if_command_on_bad_pair

    exit_if_command_on_bad_pair()
