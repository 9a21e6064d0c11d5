"""dm_control.utils.rewards.tolerance in JAX (the sigmoids URLB's tasks use: gaussian, linear).

Bounds, margin, sigmoid and value_at_margin are Python constants (validated here, as dm_control does);
`x` is an array and may be batched.
"""
import math

import jax.numpy as jnp

_SIGMOIDS = ("gaussian", "linear")


def _sigmoid(d, value_at_margin: float, sigmoid: str):
    """Maps the normalised distance d >= 0 outside the bounds to (0, 1]; equals value_at_margin at d = 1."""
    if sigmoid == "gaussian":
        scale = math.sqrt(-2.0 * math.log(value_at_margin))
        return jnp.exp(-0.5 * (d * scale) ** 2)
    if sigmoid == "linear":
        scale = 1.0 - value_at_margin
        scaled = d * scale
        return jnp.where(jnp.abs(scaled) < 1.0, 1.0 - scaled, 0.0)
    raise ValueError(f"unknown sigmoid {sigmoid!r}; valid: {_SIGMOIDS}")


def tolerance(x, bounds=(0.0, 0.0), margin=0.0, sigmoid="gaussian", value_at_margin=0.1):
    """1 inside [lo, hi]; outside, a sigmoid of the distance in units of `margin` (0 if margin == 0)."""
    lo, hi = bounds
    if lo > hi:
        raise ValueError(f"lower bound {lo} must be <= upper bound {hi}")
    if margin < 0:
        raise ValueError(f"margin must be non-negative, got {margin}")
    if sigmoid not in _SIGMOIDS:
        raise ValueError(f"unknown sigmoid {sigmoid!r}; valid: {_SIGMOIDS}")
    if sigmoid == "gaussian" and not 0 < value_at_margin < 1:
        raise ValueError("gaussian value_at_margin must be in (0, 1)")
    if sigmoid == "linear" and not 0 <= value_at_margin < 1:
        raise ValueError("linear value_at_margin must be in [0, 1)")
    x = jnp.asarray(x)
    in_bounds = (lo <= x) & (x <= hi)
    if margin == 0:
        return jnp.where(in_bounds, 1.0, 0.0)
    d = jnp.where(x < lo, lo - x, x - hi) / margin
    return jnp.where(in_bounds, 1.0, _sigmoid(d, value_at_margin, sigmoid))
