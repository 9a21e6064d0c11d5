"""A new intrinsic reward in a few lines: the worked example of docs/PIPELINE.md.

Novelty of s_{t+3} as its whitened distance to the running mean of visited states. There is no network
to train, so `update` is `no_update`; the running statistics are the method state.
Run it: python scripts/pretrain.py --preset smoke --import agents.example_novelty --method novelty
"""
import jax.numpy as jnp

from agents.base import Method, no_update, register
from urlb_jax.running_stats import rms_init, rms_update


@register("novelty")
def make_novelty(obs_dim: int, action_dim: int, scale: float = 1.0) -> Method:
    def init(key):
        return rms_init((obs_dim,))  # per-dimension running mean / variance of next_obs

    def reward(rms, batch, key):
        rms = rms_update(rms, batch.next_obs)  # [B, D] -> updated statistics
        z = (batch.next_obs - rms.mean) / jnp.sqrt(rms.var + 1e-8)
        return rms, scale * jnp.log1p(jnp.sqrt(jnp.sum(z * z, axis=-1)))  # [B]

    return Method(name="novelty", init=init, update=no_update, reward=reward)
