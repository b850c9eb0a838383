"""darcjax: PEEMEF-DARC mapless navigation trained end to end in JAX and MuJoCo MJX."""

from darcjax.versions import exit_if_command_on_bad_pair

__version__ = "0.1.0"

# `python -m darcjax.COMMAND` with a mismatched mujoco / mujoco-mjx pair: one line and exit 2, not a traceback.
exit_if_command_on_bad_pair()
