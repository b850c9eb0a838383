"""Torch weights <-> darcjax's ``AgentState``, so darcjax's evaluator can score the reference's networks.

The torch modules (:mod:`darcjax.deploy.modules`) name their layers ``hidden.<k>`` and ``out``, the names
darcjax.export gives a flax network's ``hidden_<k>`` / ``out`` Dense layers in torch layout (weight = kernel
transposed); :func:`darcjax.export.to_tensors` and :func:`darcjax.export.from_tensors` convert between them.
Adam states are not carried across: an ``AgentState`` built here acts and evaluates, it is not a state to
continue darcjax training from.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import torch

from benchmarks.reference.darc import Darc
from darcjax.algo.common import AgentState, Params
from darcjax.export import from_tensors, to_tensors

_PREFIX = "net"


def flax_params(module: torch.nn.Module) -> Params:
    """A torch actor or critic -> the flax parameter tree ``{"params": {"hidden_k": ..., "out": ...}}``."""
    tensors = {f"{_PREFIX}.{k}": v.detach().cpu().numpy() for k, v in module.state_dict().items()}
    return from_tensors(_PREFIX, tensors)


def load_flax_params(module: torch.nn.Module, params: Params) -> None:
    """Copy a flax parameter tree into a torch actor or critic of the same sizes, in place."""
    device = next(module.parameters()).device
    tensors = to_tensors(_PREFIX, params)
    state = {k[len(_PREFIX) + 1 :]: torch.from_numpy(np.array(v)).to(device) for k, v in tensors.items()}
    module.load_state_dict(state, strict=True)


def agent_state(darc: Darc, targets: bool = True) -> AgentState:
    """The reference's networks as a darcjax DARC ``AgentState`` (no optimiser states; without ``targets``
    the target tuples are empty, which is all the acting rule and the evaluator read)."""

    def trees(mods: list[torch.nn.Module]) -> tuple[Params, ...]:
        return tuple(flax_params(m) for m in mods)

    return AgentState(
        actors=trees(darc.actors),
        critics=trees(darc.critics),
        target_actors=trees(darc.target_actors) if targets else (),
        target_critics=trees(darc.target_critics) if targets else (),
        actor_opt=(),
        critic_opt=(),
        step=jnp.int32(darc.updates),
    )


def load_agent_state(darc: Darc, state: AgentState) -> None:
    """Copy a darcjax DARC ``AgentState``'s networks (and its targets, where it has them) into ``darc``."""
    pairs = [(darc.actors, state.actors), (darc.critics, state.critics)]
    if state.target_actors:
        pairs += [(darc.target_actors, state.target_actors), (darc.target_critics, state.target_critics)]
    for mods, trees in pairs:
        if len(mods) != len(trees):
            raise ValueError(f"{len(trees)} networks in the state for {len(mods)} torch modules")
        for m, p in zip(mods, trees, strict=True):
            load_flax_params(m, p)
