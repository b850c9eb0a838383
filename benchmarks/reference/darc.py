"""DARC in PyTorch (algorithm.md section 3), the way the paper's released code trains it.

Two actors, two critics, a target copy of each, one Adam optimiser per network. One :meth:`Darc.update` is
the cross update: (critic 1, actor 1) on minibatch 0 and a soft update of pair 1's targets, then (critic 2,
actor 2) on minibatch 1 with the targets as they are after pair 1's soft update. For each half:

- a'_k = clip(pi'_k(s') + eps, -1, 1) with the same eps = clip(N(0, target_noise), -clip, clip) for both
  target actors; m_k = min(Q'_1(s', a'_k), Q'_2(s', a'_k)); V = nu min(m_1, m_2) + (1 - nu) max(m_1, m_2);
  y = r + gamma (1 - terminal) V, no gradient;
- critic i: mean((Q_i - y)^2) + lambda mean((Q_i - Q_j)^2), Q_j a constant;
- actor i, after its critic's step: -mean(Q_i(s, pi_i(s)));
- targets of pair i: theta' <- tau theta + (1 - tau) theta'.

Acting: a_1 = pi_1(s), a_2 = pi_2(s), a_1 if Q_1(s, a_1) >= Q_2(s, a_2) else a_2, plus N(0, exploration_noise)
clipped to [-1, 1] while exploring. The networks are darcjax's (the runtime modules of
:mod:`darcjax.deploy.modules`, layer for layer darcjax.algo.networks), initialised as flax's ``Dense``
defaults: LeCun-normal kernels (truncated at two standard deviations) and zero biases.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from darcjax.config import AgentConfig
from darcjax.deploy.modules import Actor, Critic

# flax's lecun_normal draws from a normal truncated at +-2 and rescales it to unit variance by this factor.
_TRUNCATED_STD = 0.87962566103423978


def lecun_init_(module: torch.nn.Module, generator: torch.Generator) -> None:
    """flax ``Dense`` defaults in place: kernel ~ truncated normal with variance 1 / fan_in, bias 0."""
    for layer in module.modules():
        if isinstance(layer, torch.nn.Linear):
            std = (1.0 / layer.in_features) ** 0.5 / _TRUNCATED_STD
            with torch.no_grad():
                torch.nn.init.trunc_normal_(layer.weight, 0.0, std, -2 * std, 2 * std, generator=generator)
                layer.bias.zero_()


def unsupported(cfg: AgentConfig) -> list[str]:
    """The learner fields set to something this pipeline does not implement (darcjax's departures from the
    paper): refused, not ignored."""
    off = {
        "agent.exploration_noise_max": cfg.exploration_noise_max is not None,
        "agent.lr_decay_updates": cfg.lr_decay_updates != 0,
        "agent.action_penalty": cfg.action_penalty != 0.0,
        "agent.compute_dtype": cfg.compute_dtype != "float32",
    }
    return [k for k, on in off.items() if on]


class Darc:
    """The DARC learner as torch modules; ``device`` 'cpu' or 'cuda'."""

    def __init__(
        self, cfg: AgentConfig, obs_size: int, action_size: int, device: str = "cpu", seed: int = 0
    ) -> None:
        if cfg.algo != "darc":
            raise ValueError(f"the reference pipeline implements DARC only (agent.algo is {cfg.algo!r})")
        if off := unsupported(cfg):
            raise ValueError(f"the reference pipeline implements the paper's DARC, without {', '.join(off)}")
        self.cfg = cfg
        self.device = torch.device(device)
        self.action_size = action_size
        init_gen = torch.Generator().manual_seed(seed)
        hidden_a, hidden_c, act = tuple(cfg.actor_hidden), tuple(cfg.critic_hidden), cfg.activation
        self.actors = [Actor(obs_size, hidden_a, action_size, act) for _ in range(2)]
        self.critics = [Critic(obs_size, hidden_c, action_size, act) for _ in range(2)]
        for net in (*self.actors, *self.critics):
            lecun_init_(net, init_gen)
            net.to(self.device)
        self.target_actors = [copy.deepcopy(a) for a in self.actors]
        self.target_critics = [copy.deepcopy(c) for c in self.critics]
        for net in (*self.target_actors, *self.target_critics):
            net.requires_grad_(False)
        self.actor_opt = [torch.optim.Adam(a.parameters(), lr=cfg.actor_lr) for a in self.actors]
        self.critic_opt = [torch.optim.Adam(c.parameters(), lr=cfg.critic_lr) for c in self.critics]
        self.noise_gen = torch.Generator(device=self.device).manual_seed(seed + 1)
        self.updates = 0

    # ---- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Acting rule on obs (obs_size,) or (N, obs_size) float32 -> action of the same leading shape.

        ``rng`` given: exploration noise N(0, exploration_noise), clipped to [-1, 1]; None: greedy.
        """
        o = torch.tensor(obs, dtype=torch.float32, device=self.device)  # a copy: JAX's arrays are read-only
        a1, a2 = self.actors[0](o), self.actors[1](o)
        better = self.critics[1](o, a2) > self.critics[0](o, a1)  # ties go to actor 1
        action = torch.where(better[..., None], a2, a1).cpu().numpy()
        if rng is None:
            return action
        noise = self.cfg.exploration_noise * rng.standard_normal(action.shape).astype(np.float32)
        return np.clip(action + noise, -1.0, 1.0)

    # ---- learning

    def to_tensors(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """A NumPy batch (pools.FIELDS) as float32 tensors on the learner's device."""
        return {k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in batch.items()}

    def sample_noise(self, batch_size: int) -> torch.Tensor:
        """Target-smoothing noise (2, batch_size, action_size): row i smooths the target of half i."""
        c = self.cfg
        eps = c.target_noise * torch.randn(
            (2, batch_size, self.action_size), generator=self.noise_gen, device=self.device
        )
        return eps.clamp(-c.target_noise_clip, c.target_noise_clip)

    def update(
        self,
        minibatches: tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]],
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """One cross update on two minibatches (dicts of tensors, see :meth:`to_tensors`).

        ``noise`` (2, batch, action_size) is the target-smoothing noise (drawn when None). Returns the halves'
        mean critic_loss, actor_loss, q_value and critic_disagreement (mean |Q_1 - Q_2|) as 0-d tensors,
        each measured before its critic's step, and, under ``trace``, each half's y (batch,).
        """
        if noise is None:
            noise = self.sample_noise(minibatches[0]["reward"].shape[0])
        halves = [self._half(minibatches[i], noise[i], i) for i in (0, 1)]
        self.updates += 1
        out = {k: 0.5 * (halves[0][k] + halves[1][k]) for k in halves[0] if k != "y"}
        out["y"] = (halves[0]["y"], halves[1]["y"])
        return out

    def _half(self, mb: dict[str, torch.Tensor], eps: torch.Tensor, i: int) -> dict[str, torch.Tensor]:
        c, j = self.cfg, 1 - i
        s, a, s2 = mb["obs"], mb["action"], mb["next_obs"]
        with torch.no_grad():
            m = []
            for target_actor in self.target_actors:
                a2 = (target_actor(s2) + eps).clamp(-1.0, 1.0)
                m.append(torch.minimum(self.target_critics[0](s2, a2), self.target_critics[1](s2, a2)))
            v = c.q_weight * torch.minimum(m[0], m[1]) + (1.0 - c.q_weight) * torch.maximum(m[0], m[1])
            y = mb["reward"] + c.gamma * (1.0 - mb["terminal"]) * v
            q_j = self.critics[j](s, a)
        critic, actor = self.critics[i], self.actors[i]
        q_i = critic(s, a)
        critic_loss = ((q_i - y) ** 2).mean() + c.critic_regularization * ((q_i - q_j) ** 2).mean()
        self.critic_opt[i].zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt[i].step()
        actor_loss = -critic(s, actor(s)).mean()
        self.actor_opt[i].zero_grad(set_to_none=True)
        actor_loss.backward()  # also fills the critic's grads; its next zero_grad clears them
        self.actor_opt[i].step()
        with torch.no_grad():
            for target, online in ((self.target_actors[i], actor), (self.target_critics[i], critic)):
                for t, o in zip(target.parameters(), online.parameters(), strict=True):
                    t.mul_(1.0 - c.tau).add_(o, alpha=c.tau)
        q_i = q_i.detach()
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "q_value": q_i.mean(),
            "critic_disagreement": (q_i - q_j).abs().mean(),
            "y": y,
        }
