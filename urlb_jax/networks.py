"""Flax building blocks with URLB's initialisation (url_benchmark utils.weight_init).

URLB inits every Linear with orthogonal weights (gain 1) and zero bias, every Conv with orthogonal gain
sqrt(2); Disagreement skips weight_init and keeps PyTorch's default (`torch_linear_init`).
"""
import functools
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


def round_to_tf32(x: jax.Array) -> jax.Array:
    """float32 -> the nearest TF32 value (10 of 23 mantissa bits kept, ties to even), still stored as float32.

    NVIDIA tensor cores multiply float32 GEMM inputs in this format when TF32 is on (XLA's default precision on
    Ampere and later; PyTorch 1.7-1.11's default too). Infinities and NaNs are not special-cased (not expected here).
    """
    bits = jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.uint32)
    dropped = 13  # 23 - 10 mantissa bits
    half_ulp_minus_one = jnp.uint32((1 << (dropped - 1)) - 1)
    lowest_kept_bit = (bits >> dropped) & jnp.uint32(1)
    rounded = (bits + half_ulp_minus_one + lowest_kept_bit) & jnp.uint32(~((1 << dropped) - 1) & 0xFFFFFFFF)
    return jax.lax.bitcast_convert_type(rounded, jnp.float32)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def _tf32_dot(lhs, rhs, dimension_numbers):
    return jax.lax.dot_general(round_to_tf32(lhs), round_to_tf32(rhs), dimension_numbers)


def _tf32_dot_fwd(lhs, rhs, dimension_numbers):
    return _tf32_dot(lhs, rhs, dimension_numbers), (lhs, rhs)


def _tf32_dot_bwd(dimension_numbers, residuals, cotangent):
    # A GPU's backward GEMMs run in TF32 as well: both of each one's operands rounded, float32 sums.
    lhs, rhs = residuals
    _, vjp = jax.vjp(lambda a, b: jax.lax.dot_general(a, b, dimension_numbers),
                     round_to_tf32(lhs), round_to_tf32(rhs))
    return vjp(round_to_tf32(cotangent))


_tf32_dot.defvjp(_tf32_dot_fwd, _tf32_dot_bwd)


def tf32_emulated_dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None, **_):
    """A dot_general for nn.Dense that multiplies as TF32 tensor cores do, on any backend (float32 sums).

    For checking on CPU whether the GPU's default TF32 matmuls change results (DDPGConfig.matmul_precision
    "tf32-emulated"); `precision` is ignored: the rounding is the point.
    """
    del precision, preferred_element_type
    return _tf32_dot(lhs, rhs, dimension_numbers)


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
    dot_general: Callable | None = None  # None: lax.dot_general (nn.Dense's own)

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.features):
            x = dense(f, dot_general=self.dot_general)(x)
            if i < len(self.features) - 1 or self.activate_final:
                x = self.activation(x)
        return x


class LayerNormTanh(nn.Module):
    """URLB's trunk: Linear -> LayerNorm(eps 1e-5) -> Tanh."""

    features: int
    dot_general: Callable | None = None

    @nn.compact
    def __call__(self, x):
        x = dense(self.features, dot_general=self.dot_general)(x)
        return jnp.tanh(nn.LayerNorm(epsilon=1e-5)(x))
