"""Actor and critic networks (algorithm.md section 3, paper Fig. 6).

Both are flax linen modules used through explicit parameter pytrees, so several copies (two actors, targets,
several seeds under ``vmap``) are plain data. Layers are named ``hidden_<k>`` and ``out`` so a parameter
pytree can be read layer by layer (the NumPy reference test and the exporters rely on these names).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": jax.nn.relu,
    "tanh": jnp.tanh,
    "elu": jax.nn.elu,
    "gelu": jax.nn.gelu,
    "silu": jax.nn.silu,
}


DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}
"""``agent.compute_dtype`` names -> the dtype the layers compute in (parameters stay float32)."""


class Actor(nn.Module):
    """Deterministic policy: obs (..., obs_size) -> action (..., action_size) in [-1, 1] (tanh head).

    ``dtype``: what the layers compute in; the parameters are float32 and the output is cast to float32."""

    hidden: Sequence[int]
    action_size: int
    activation: str = "relu"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        dt = DTYPES[self.dtype]
        x = obs
        for k, width in enumerate(self.hidden):
            x = act(nn.Dense(width, dtype=dt, name=f"hidden_{k}")(x))
        return jnp.tanh(nn.Dense(self.action_size, dtype=dt, name="out")(x)).astype(jnp.float32)


class Critic(nn.Module):
    """Q(s, a): obs (..., obs_size), action (..., action_size) -> (...,).

    ``hidden[0]`` sees the state alone; the action is concatenated to its output before ``hidden[1]``.
    ``dtype`` as for :class:`Actor`.
    """

    hidden: Sequence[int]
    activation: str = "relu"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        dt = DTYPES[self.dtype]
        x = act(nn.Dense(self.hidden[0], dtype=dt, name="hidden_0")(obs))
        x = jnp.concatenate([x, action.astype(x.dtype)], axis=-1)
        for k, width in enumerate(self.hidden[1:], start=1):
            x = act(nn.Dense(width, dtype=dt, name=f"hidden_{k}")(x))
        return nn.Dense(1, dtype=dt, name="out")(x)[..., 0].astype(jnp.float32)
