"""The reference pipeline: PEEMEF-DARC run the way the paper's released ROS/PyTorch code runs.

One environment instance stepped from a Python loop (darcjax's own ``NavEnv``, ``reset`` and ``step`` each
``jax.jit``-ted, observations through NumPy into torch), a NumPy dual replay pool, and the DARC update in
PyTorch, with darcjax's networks and hyper-parameters read from a darcjax config. Evaluation copies the torch
weights into a darcjax agent state and runs darcjax's own greedy evaluator, so both pipelines are scored by
the same code on the same tasks.

- :mod:`benchmarks.reference.pools`: the NumPy ordinary + excellent pools;
- :mod:`benchmarks.reference.darc`: the torch DARC agent (networks, cross update, acting rule);
- :mod:`benchmarks.reference.bridge`: torch weights <-> darcjax ``AgentState``;
- :mod:`benchmarks.reference.train`: the loop, ``python -m benchmarks.reference.train``.

It is a baseline to measure darcjax against, not part of the darcjax package.
"""
