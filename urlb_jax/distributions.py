"""DrQ-v2's policy noise and stddev schedule (url_benchmark utils.py: TruncatedNormal, schedule)."""

from __future__ import annotations

import re
from collections.abc import Callable

import jax
import jax.numpy as jnp

from urlb_jax.types import Array, PRNGKey

CLAMP_EPS = 1e-6  # utils.TruncatedNormal(low=-1, high=1, eps=1e-6)


def straight_through_clamp(
    x: Array, low: float = -1.0 + CLAMP_EPS, high: float = 1.0 - CLAMP_EPS
) -> Array:
    """Forward: clamp(x); backward: identity (utils.TruncatedNormal._clamp)."""
    return x - jax.lax.stop_gradient(x - jnp.clip(x, low, high))


def truncated_normal_sample(
    mu: Array,
    stddev: Array | float,
    key: PRNGKey | None = None,
    clip: float | None = None,
    eps: Array | None = None,
) -> Array:
    """x = mu + clamp(stddev * eps, -clip, clip), then a straight-through clamp to +-(1 - 1e-6).

    `eps` (standard normal, shape of mu) may be given to make the sample deterministic; else it
    is drawn from `key`. `clip=None` is the acting case (no noise clip).
    """
    if eps is None:
        eps = jax.random.normal(key, mu.shape, mu.dtype)
    noise = stddev * eps
    if clip is not None:
        noise = jnp.clip(noise, -clip, clip)
    return straight_through_clamp(mu + noise)


def normal_log_prob(x: Array, mu: Array, stddev: Array | float) -> Array:
    """Per-dimension log N(x; mu, stddev) (torch Normal.log_prob; TruncatedNormal keeps it)."""
    var = stddev**2
    return -((x - mu) ** 2) / (2 * var) - jnp.log(stddev) - 0.5 * jnp.log(2 * jnp.pi)


def normal_entropy(mu: Array, stddev: Array | float) -> Array:
    """Per-dimension entropy of N(mu, stddev), broadcast to mu's shape."""
    return jnp.broadcast_to(0.5 + 0.5 * jnp.log(2 * jnp.pi) + jnp.log(stddev), mu.shape)


def make_schedule(spec: str | float) -> Callable[[Array], Array]:
    """utils.schedule as a jittable fn of the (traced) global step: a constant, 'linear(a,b,T)' or
    'step_linear(a,b1,T1,b2,T2)'."""
    try:
        value = float(spec)
        return lambda step: jnp.float32(value)
    except ValueError:
        pass
    m = re.fullmatch(r"\s*linear\((.+),(.+),(.+)\)\s*", str(spec))
    if m:
        init, final, duration = (float(g) for g in m.groups())

        def linear(step):
            mix = jnp.clip(step / duration, 0.0, 1.0)
            return ((1.0 - mix) * init + mix * final).astype(jnp.float32)

        return linear
    m = re.fullmatch(r"\s*step_linear\((.+),(.+),(.+),(.+),(.+)\)\s*", str(spec))
    if m:
        init, final1, duration1, final2, duration2 = (float(g) for g in m.groups())

        def step_linear(step):
            mix1 = jnp.clip(step / duration1, 0.0, 1.0)
            mix2 = jnp.clip((step - duration1) / duration2, 0.0, 1.0)
            first = (1.0 - mix1) * init + mix1 * final1
            second = (1.0 - mix2) * final1 + mix2 * final2
            return jnp.where(step <= duration1, first, second).astype(jnp.float32)

        return step_linear
    raise NotImplementedError(f"unknown stddev schedule {spec!r}")


def is_constant(spec: str | float) -> bool:
    try:
        float(spec)
        return True
    except ValueError:
        return False
