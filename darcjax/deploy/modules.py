"""The exported policy as torch modules: actors, critics and the acting rule, plus the action mapping.

The layers mirror darcjax.algo.networks (flax ``hidden_<k>`` / ``out`` Dense layers); weights come in
torch layout, so ``Linear(x) = x W^T + b`` with ``W = kernel^T``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from darcjax.deploy.spec import ActionSpec, NetworkSpec


def activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """The torch function matching darcjax.algo.networks.ACTIVATIONS[name]."""
    return {
        "relu": torch.relu,
        "tanh": torch.tanh,
        "elu": nn.functional.elu,
        # jax.nn.gelu defaults to the tanh approximation.
        "gelu": lambda x: nn.functional.gelu(x, approximate="tanh"),
        "silu": nn.functional.silu,
    }[name]


class Actor(nn.Module):
    """obs (N, obs_size) -> action (N, action_size) in [-1, 1] (tanh head)."""

    def __init__(self, obs_size: int, hidden: tuple[int, ...], action_size: int, act: str) -> None:
        super().__init__()
        sizes = (obs_size, *hidden)
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        self.out = nn.Linear(sizes[-1], action_size)
        self.act = activation(act)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        for layer in self.hidden:
            x = self.act(layer(x))
        return torch.tanh(self.out(x))


class Critic(nn.Module):
    """Q(s, a): obs (N, obs_size), action (N, action_size) -> (N,). The action joins after layer 0."""

    def __init__(self, obs_size: int, hidden: tuple[int, ...], action_size: int, act: str) -> None:
        super().__init__()
        ins = (obs_size, hidden[0] + action_size, *hidden[1:-1])
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(ins, hidden, strict=True))
        self.out = nn.Linear(hidden[-1], 1)
        self.act = activation(act)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = self.act(self.hidden[0](obs))
        x = torch.cat([x, action], dim=-1)
        for layer in self.hidden[1:]:
            x = self.act(layer(x))
        return self.out(x)[..., 0]


class PolicyModule(nn.Module):
    """The acting rule without noise, and the action -> (v, w) mapping.

    ``forward(obs)``: obs (N, obs_size) float32 -> (action (N, 2) raw in [-1, 1], command (N, 2) (v m/s,
    w rad/s) from the mapping alone (no wheel envelope, no acceleration limit: see
    :class:`darcjax.deploy.CommandLimiter`), actor (N,) int64 index of the actor whose action was taken).
    Actor i proposes pi_i(s), critic ``judges[i]`` scores it, the highest score wins and ties go to the lower
    index, exactly as darcjax.algo.common.make_act.
    """

    def __init__(self, net: NetworkSpec, action: ActionSpec) -> None:
        super().__init__()
        self.actors = nn.ModuleList(
            Actor(net.obs_size, net.actor_hidden, net.action_size, net.activation) for _ in range(net.actors)
        )
        self.critics = nn.ModuleList(
            Critic(net.obs_size, net.critic_hidden, net.action_size, net.activation)
            for _ in range(net.critics)
        )
        self.judges = tuple(net.judges)
        self.v_max = float(action.v_max)
        self.w_max = float(action.w_max)
        self.fixed_v = None if action.fixed_linear_velocity is None else float(action.fixed_linear_velocity)

    def choose(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action (N, 2), actor index (N,) int64) of the acting rule."""
        proposals = [actor(obs) for actor in self.actors]
        action = proposals[0]
        choice = torch.zeros(obs.shape[:-1], dtype=torch.int64, device=obs.device)
        if len(proposals) > 1:
            best = self.critics[self.judges[0]](obs, proposals[0])
            for i in range(1, len(proposals)):
                score = self.critics[self.judges[i]](obs, proposals[i])
                better = score > best
                action = torch.where(better[..., None], proposals[i], action)
                choice = torch.where(better, torch.full_like(choice, i), choice)
                best = torch.where(better, score, best)
        return action, choice

    def command(self, action: torch.Tensor) -> torch.Tensor:
        """Raw action (N, 2) -> (v m/s, w rad/s) (N, 2), as darcjax.env.robot.action_to_command."""
        a = torch.clamp(action, -1.0, 1.0)
        v = (
            0.5 * (a[..., 0] + 1.0) * self.v_max
            if self.fixed_v is None
            else torch.full_like(a[..., 0], self.fixed_v)
        )
        return torch.stack([v, a[..., 1] * self.w_max], dim=-1)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        action, choice = self.choose(obs)
        return action, self.command(action), choice
