"""Flax building blocks with URLB's initialisation (url_benchmark utils.weight_init).

URLB inits every Linear with orthogonal weights (gain 1) and zero bias, every Conv with orthogonal gain
sqrt(2); Disagreement skips weight_init and keeps PyTorch's default (`torch_linear_init`).
"""
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

orthogonal_init = nn.initializers.orthogonal(1.0)
zeros_init = nn.initializers.zeros
# PyTorch nn.Linear default: kaiming_uniform(a=sqrt(5)) == U(-1/sqrt(fan_in), 1/sqrt(fan_in)); the bias has
# the same bound.
torch_kernel_init = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")


def torch_bias_init(fan_in: int):
    bound = 1.0 / jnp.sqrt(fan_in)

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


def dense(features: int, torch_init: bool = False, fan_in: int | None = None, **kw) -> nn.Dense:
    """A Linear layer with URLB's weight_init (or PyTorch's default when torch_init)."""
    if torch_init:
        if fan_in is None:
            raise ValueError("torch_init needs fan_in for the bias bound")
        return nn.Dense(features, kernel_init=torch_kernel_init, bias_init=torch_bias_init(fan_in), **kw)
    return nn.Dense(features, kernel_init=orthogonal_init, bias_init=zeros_init, **kw)


class MLP(nn.Module):
    """Linear -> act -> ... -> Linear (no activation after the last layer unless activate_final)."""

    features: Sequence[int]
    activation: Callable = nn.relu
    activate_final: bool = False

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.features):
            x = dense(f)(x)
            if i < len(self.features) - 1 or self.activate_final:
                x = self.activation(x)
        return x


class LayerNormTanh(nn.Module):
    """URLB's trunk: Linear -> LayerNorm(eps 1e-5) -> Tanh."""

    features: int

    @nn.compact
    def __call__(self, x):
        x = dense(self.features)(x)
        return jnp.tanh(nn.LayerNorm(epsilon=1e-5)(x))
