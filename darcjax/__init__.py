"""darcjax: PEEMEF-DARC mapless navigation trained end to end in JAX and MuJoCo MJX."""

__version__ = "0.1.0"
