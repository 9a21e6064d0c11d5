"""URLB's running mean/variance (url_benchmark utils.RMS) as a pytree.

Starts at M = 0, S = 1, n = 1e-4. For a batch x of size b (statistics over axis 0):
    delta = mean(x) - M;  M <- M + delta*b/(n+b)
    S <- (S*n + var_unbiased(x)*b + delta^2*n*b/(n+b)) / (n+b);  n <- n + b
"""
from typing import NamedTuple

import jax.numpy as jnp

from urlb_jax.types import Array


class RMSState(NamedTuple):
    mean: Array  # [*shape]
    var: Array  # [*shape]
    count: Array  # [] float32


def rms_init(shape=(1,), epsilon: float = 1e-4) -> RMSState:
    return RMSState(jnp.zeros(shape, jnp.float32), jnp.ones(shape, jnp.float32),
                    jnp.asarray(epsilon, jnp.float32))


def rms_update(state: RMSState, x: Array) -> RMSState:
    """Folds the batch x [b, *shape] into the statistics; returns the new state (read .mean / .var)."""
    b = x.shape[0]
    n = state.count
    delta = jnp.mean(x, axis=0) - state.mean
    new_mean = state.mean + delta * b / (n + b)
    var_x = jnp.var(x, axis=0, ddof=1)  # torch.var is unbiased
    new_var = (state.var * n + var_x * b + jnp.square(delta) * n * b / (n + b)) / (n + b)
    return RMSState(new_mean, new_var, n + b)
