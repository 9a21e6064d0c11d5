"""Particle-based entropy reward (url_benchmark utils.PBE), used by APT and APS.

URLB quirks kept (SPEC §8.11): the k nearest neighbours include the point itself (distance 0), and
`knn_rms` divides by the running *mean* of the distances, not their standard deviation.
"""
import jax
import jax.numpy as jnp

from urlb_jax.running_stats import RMSState, rms_update
from urlb_jax.types import Array


def pairwise_distances(x: Array) -> Array:
    """[B, D] -> [B, B] Euclidean distances (diagonal 0)."""
    sq = jnp.sum(jnp.square(x[:, None, :] - x[None, :, :]), axis=-1)
    return jnp.sqrt(jnp.maximum(sq, 0.0))


def pbe_reward(rms: RMSState, rep: Array, knn_k: int, knn_avg: bool, knn_rms: bool,
               knn_clip: float, include_self: bool = True) -> tuple[RMSState, Array]:
    """Returns (rms, reward [B]) = log(1 + kNN distance term) over the batch `rep` [B, D].

    include_self=False is the fix of the self-distance quirk (the neighbours then exclude the point).
    The RMS is updated only when knn_rms (as URLB, where the update sits inside the conditional).
    """
    b = rep.shape[0]
    dist = pairwise_distances(rep)
    if not include_self:
        dist = dist + jnp.where(jnp.eye(b, dtype=bool), jnp.inf, 0.0)
    neg_topk, _ = jax.lax.top_k(-dist, knn_k)
    knn = -neg_topk  # [B, k] ascending
    x = knn.reshape(-1, 1) if knn_avg else knn[:, -1:]  # [B*k, 1] or [B, 1]
    if knn_rms:
        rms = rms_update(rms, x)
        x = x / rms.mean
    if knn_clip >= 0.0:
        x = jnp.maximum(x - knn_clip, 0.0)
    if knn_avg:
        x = x.reshape(b, knn_k).mean(axis=1, keepdims=True)
    return rms, jnp.log(1.0 + x)[:, 0]
