"""XLA flags darcjax's commands set for a shorter GPU compile.

On a GPU, XLA may generate each matrix product of the training program with Triton and autotunes those
kernels while compiling. For darcjax's small networks that is about half the cold compile: on one H100,
in one job, ``corridor_3m_fast.yaml``'s "compiled in" falls from 32.2 s to 16.4 s with Triton's GEMMs off,
while the loop steps 5% slower (128k against 135k env steps/s; docs/benchmarks.md, "Compilation"). For
runs of minutes that trade favours the shorter compile, so ``python -m darcjax.train``, ``evaluate``, ``export`` and ``collect`` call :func:`apply`
before their first computation. CPUs ignore the flag.

``DARCJAX_TRITON_GEMM=1`` (or ``on``, ``true``, ``yes``) leaves XLA's default, and so does an
``XLA_FLAGS`` that already sets ``--xla_gpu_enable_triton_gemm``: the user's choice wins. XLA reads its
flags once, when JAX first initialises a device, so from Python (a notebook) call :func:`apply` before the
first computation, or set ``XLA_FLAGS`` before starting Python.
"""

from __future__ import annotations

import os
import re
from collections.abc import MutableMapping

ENV_VAR = "DARCJAX_TRITON_GEMM"
FLAG = "--xla_gpu_enable_triton_gemm"
_ON = {"1", "on", "true", "yes"}
# The flag itself, not flags that begin with its name (``--xla_gpu_enable_triton_gemm_int4``).
_NAMED = re.compile(rf"(?:^|\s){re.escape(FLAG)}(?:=|\s|$)")


def apply(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Add ``--xla_gpu_enable_triton_gemm=false`` to ``environ["XLA_FLAGS"]`` (default ``os.environ``)
    unless :data:`ENV_VAR` asks for Triton or ``XLA_FLAGS`` already names the flag. Returns the flag
    added, or None when it left ``XLA_FLAGS`` alone."""
    env = os.environ if environ is None else environ
    if env.get(ENV_VAR, "").strip().lower() in _ON:
        return None
    current = env.get("XLA_FLAGS", "")
    if _NAMED.search(current):
        return None
    added = f"{FLAG}=false"
    env["XLA_FLAGS"] = f"{current} {added}".strip()
    return added
