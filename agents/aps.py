"""APS (url_benchmark agent/aps.py, aps.yaml); SPEC §5.8.

Successor features phi(s') [sf_dim] trained to align with the task w; reward = PBE(phi) + w . phi/|phi|. The
DDPG critic outputs psi [sf_dim] and Q = <psi, w> (critic_dim = sf_dim). Fine-tuning regresses w on the
extrinsic reward (`regress_skill`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, register
from agents.pbe import pbe_reward
from agents.proto import l2_normalize
from urlb_jax.networks import MLP
from urlb_jax.running_stats import RMSState, rms_init
from urlb_jax.types import Array, Batch, Params, PRNGKey


@dataclass(frozen=True)
class APSConfig:
    sf_dim: int = 10
    update_task_every_step: int = 5
    knn_rms: bool = True
    knn_k: int = 12
    knn_avg: bool = True
    knn_clip: float = 0.0001
    hidden_dim: int = 1024
    lr: float = 1e-4
    # URLB quirk: lstsq(r, phi) solves r w ~ phi (w ∝ sum_i r_i phi_i); False solves phi w ~ r.
    reversed_lstsq: bool = True
    # URLB quirk: init_from does not copy the SF net, so fine-tuning regresses on random features.
    transfer_sf: bool = False


class APSState(NamedTuple):
    params: Params
    opt_state: optax.OptState
    rms: RMSState


def sample_task(key: PRNGKey, sf_dim: int) -> Array:
    """w = normalize(randn(sf_dim)) (URLB init_meta)."""
    w = jax.random.normal(key, (sf_dim,))
    return w / jnp.linalg.norm(w)


def solve_task(phi: Array, r: Array, reversed_lstsq: bool) -> Array:
    """url_benchmark agent/aps.py:regress_meta. phi [N, S] (normalised), r [N] -> unit w [S].

    A zero solution (e.g. all r = 0) gives w = 0 instead of URLB's NaN.
    """
    if reversed_lstsq:
        # URLB quirk: torch.linalg.lstsq(r[:, None], phi) = (r.r)^-1 r^T phi, a [1, S] row
        w = r @ phi / jnp.maximum(jnp.sum(jnp.square(r)), 1e-12)
    else:
        w = jnp.linalg.lstsq(phi, r)[0]
    return l2_normalize(w)


@register("aps", APSConfig)
def make(obs_dim: int, action_dim: int, **hparams) -> Method:
    del action_dim
    cfg = make_config(APSConfig, hparams)
    sf_net = MLP((cfg.hidden_dim, cfg.hidden_dim, cfg.sf_dim))  # state_feat_net
    opt = optax.adam(cfg.lr)

    def init(key: PRNGKey) -> APSState:
        params = sf_net.init(key, jnp.zeros((1, obs_dim)))["params"]
        return APSState(params, opt.init(params), rms_init((1,)))

    def phi(params: Params, obs: Array) -> Array:
        return sf_net.apply({"params": params}, obs)  # obs features; un-normalised

    def loss_fn(params, batch: Batch):
        return -jnp.mean(jnp.sum(batch.skill * l2_normalize(phi(params, batch.next_obs)), axis=1))

    def update(mstate: APSState, batch: Batch, key: PRNGKey):
        del key
        loss, grads = jax.value_and_grad(loss_fn)(mstate.params, batch)
        updates, opt_state = opt.update(grads, mstate.opt_state, mstate.params)
        return mstate._replace(params=optax.apply_updates(mstate.params, updates),
                               opt_state=opt_state), {"aps_loss": loss}

    def reward(mstate: APSState, batch: Batch, key: PRNGKey):
        del key
        rep = phi(mstate.params, batch.next_obs)  # [B, S]
        rms, r_ent = pbe_reward(mstate.rms, rep, cfg.knn_k, cfg.knn_avg, cfg.knn_rms, cfg.knn_clip)
        # URLB divides by the plain norm (no eps) here
        r_sf = jnp.sum(batch.skill * rep / jnp.linalg.norm(rep, axis=1, keepdims=True), axis=1)
        return mstate._replace(rms=rms), jax.lax.stop_gradient(r_ent + r_sf)

    def regress_skill(mstate: APSState, obs: Array, extr_reward: Array, key: PRNGKey) -> Array:
        """obs [N, D] (N >= lstsq_batch_size 4096, drawn by the pipeline), n-step extrinsic reward [N] -> w."""
        del key
        rep = l2_normalize(phi(mstate.params, obs))
        return jax.lax.stop_gradient(solve_task(rep, extr_reward, cfg.reversed_lstsq))

    def encoder_loss(mstate: APSState, batch: Batch, key: PRNGKey):
        del key  # aps_opt and encoder_opt step together; next_obs is encoded with gradients (aps.py:update)
        return loss_fn(mstate.params, batch)

    return Method(name="aps", init=init, update=update, reward=reward, encoder_loss=encoder_loss,
                  skill_dim=cfg.sf_dim,
                  sample_skill=lambda key: sample_task(key, cfg.sf_dim),
                  skill_every=cfg.update_task_every_step,
                  finetune_skill_every=cfg.update_task_every_step, critic_dim=cfg.sf_dim,
                  regress_skill=regress_skill,
                  finetune_state=(lambda pre, fresh: pre) if cfg.transfer_sf else (lambda pre, fresh: fresh))
