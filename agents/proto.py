"""ProtoRL (url_benchmark agent/proto.py, proto.yaml); SPEC §5.5.

Prototypes C [K, P] are learnt with a SwAV-style loss (Sinkhorn-Knopp targets on next_obs). The reward is the
distance of z = normalize(predictor(s')) to its topk-th nearest neighbour in a queue of prototype candidates.

Pixels (`pixel_update` / `pixel_reward`): proto.py augments obs and next_obs without gradients, then
proto_opt = Adam(encoder + predictor + projector + protos) steps the shared encoder through the online branch;
the target branch encodes next_obs with encoder_target (a copy of the initial encoder, soft-updated with
tau 0.05 like predictor_target); the reward encodes next_obs with the updated encoder. encoder_opt is not used.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from agents.base import EncoderView, Method, make_config, register
from urlb_jax.networks import MLP, dense, orthogonal_init
from urlb_jax.types import Array, Batch, Params, PRNGKey


@dataclass(frozen=True)
class ProtoConfig:
    pred_dim: int = 128
    proj_dim: int = 512
    num_protos: int = 512
    tau: float = 0.1  # softmax temperature of the proto loss
    topk: int = 3
    queue_size: int = 2048
    encoder_target_tau: float = 0.05  # soft update of encoder_target and predictor_target
    lr: float = 1e-4  # proto_opt (encoder + predictor + projector + protos)
    # URLB quirk (fixed at HEAD bb98f0c): False reproduces the paper-era bug where queue_ptr never advances.
    queue_ptr_fix: bool = True
    # URLB quirk: the candidates' softmax over the batch has no temperature. True divides the scores by `tau`,
    # as the proto loss does.
    candidate_softmax_tau: bool = False


class ProtoState(NamedTuple):
    params: Params  # {"predictor", "projector", "protos" [K, P]}
    predictor_target: Params
    opt_state: optax.OptState
    queue: Array  # [queue_size, P]
    queue_ptr: Array  # [] int32
    encoder_target: Params = None  # pixels: soft-updated copy of the shared encoder


def l2_normalize(x: Array, axis: int = -1) -> Array:
    """torch F.normalize: x / max(||x||, 1e-12)."""
    return x / jnp.maximum(jnp.linalg.norm(x, axis=axis, keepdims=True), 1e-12)


def sinkhorn_knopp(scores: Array, n_iters: int = 3) -> Array:
    """url_benchmark agent/proto.py:sinkhorn_knopp. scores [B, K] -> assignments [B, K], rows sum to 1."""
    q = jnp.exp(scores - jnp.max(scores)).T  # [K, B]
    q = q / jnp.sum(q)
    k, b = q.shape
    for _ in range(n_iters):
        q = q * ((1.0 / k) / jnp.sum(q, axis=1))[:, None]
        q = q * ((1.0 / b) / jnp.sum(q, axis=0))[None, :]
    q = q / jnp.sum(q, axis=0, keepdims=True)
    return q.T


@register("proto", ProtoConfig)
def make(obs_dim: int, action_dim: int, **hparams) -> Method:
    del action_dim
    cfg = make_config(ProtoConfig, hparams)
    if cfg.queue_size < cfg.num_protos:
        raise ValueError("queue_size must be >= num_protos")
    predictor = dense(cfg.pred_dim)
    projector = MLP((cfg.proj_dim, cfg.pred_dim))
    opt = optax.adam(cfg.lr)

    def init(key: PRNGKey) -> ProtoState:
        k_pred, k_proj, k_protos = jax.random.split(key, 3)
        params = {
            "predictor": predictor.init(k_pred, jnp.zeros((1, obs_dim)))["params"],
            "projector": projector.init(k_proj, jnp.zeros((1, cfg.pred_dim)))["params"],
            # torch Linear(P -> K, bias=False).weight, orthogonal init
            "protos": orthogonal_init(k_protos, (cfg.num_protos, cfg.pred_dim)),
        }
        return ProtoState(params, params["predictor"], opt.init(params),
                          jnp.zeros((cfg.queue_size, cfg.pred_dim)), jnp.zeros((), jnp.int32))

    def normalize_protos(params: Params) -> Params:
        # URLB normalises the prototype rows in place before each loss and each reward
        return {**params, "protos": l2_normalize(params["protos"], axis=1)}

    def proto_loss(params: Params, target: Params, obs: Array, next_obs: Array) -> Array:
        c = params["protos"]
        s = predictor.apply({"params": params["predictor"]}, obs)  # obs features (states: the obs)
        s = l2_normalize(projector.apply({"params": params["projector"]}, s))
        log_p = jax.nn.log_softmax(s @ c.T / cfg.tau, axis=1)  # [B, K]
        t = l2_normalize(predictor.apply({"params": target}, next_obs))
        q = jax.lax.stop_gradient(sinkhorn_knopp(t @ c.T / cfg.tau))
        return -jnp.mean(jnp.sum(q * log_p, axis=1))

    def update(mstate: ProtoState, batch: Batch, key: PRNGKey):
        del key
        params = normalize_protos(mstate.params)
        loss, grads = jax.value_and_grad(proto_loss)(params, mstate.predictor_target,
                                                     batch.obs, batch.next_obs)
        updates, opt_state = opt.update(grads, mstate.opt_state, params)
        params = optax.apply_updates(params, updates)
        # URLB soft-updates predictor_target after the DDPG step; it is next read by the next proto loss
        target = optax.incremental_update(params["predictor"], mstate.predictor_target,
                                          cfg.encoder_target_tau)
        return mstate._replace(params=params, predictor_target=target, opt_state=opt_state), {
            "repr_loss": loss}

    def reward(mstate: ProtoState, batch: Batch, key: PRNGKey):
        """url_benchmark agent/proto.py:compute_intr_reward, on next_obs. `key` samples the candidates."""
        params = normalize_protos(mstate.params)
        z = l2_normalize(predictor.apply({"params": params["predictor"]}, batch.next_obs))  # [B, P]
        scores = (z @ params["protos"].T).T  # [K, B]
        if cfg.candidate_softmax_tau:  # the fix; URLB quirk otherwise: no temperature
            scores = scores / cfg.tau
        # one candidate per prototype, drawn from a softmax over the batch
        candidates = jax.random.categorical(key, scores, axis=1)  # [K]
        queue = jax.lax.dynamic_update_slice(mstate.queue, z[candidates], (mstate.queue_ptr, 0))
        ptr = mstate.queue_ptr
        if cfg.queue_ptr_fix:
            ptr = (ptr + cfg.num_protos) % cfg.queue_size
        dist = jnp.sqrt(jnp.sum(jnp.square(z[:, None, :] - queue[None, :, :]), axis=-1))  # [B, Q]
        neg_topk, _ = jax.lax.top_k(-dist, cfg.topk)
        r = -neg_topk[:, -1]
        r = jax.lax.stop_gradient(r)
        return mstate._replace(params=params, queue=queue, queue_ptr=ptr), r

    def pixel_init(mstate: ProtoState, enc: EncoderView, key):
        del key
        return mstate._replace(encoder_target=jax.tree.map(jnp.copy, enc.params),
                               opt_state=opt.init({**mstate.params, "encoder": enc.params}))

    def pixel_update(mstate: ProtoState, raw: Batch, aug: Batch, key, enc: EncoderView):
        del raw, key
        params = {**normalize_protos(mstate.params), "encoder": enc.params}
        next_t = jax.lax.stop_gradient(enc.apply(mstate.encoder_target, aug.next_obs))

        def loss_fn(p):
            rest = {k: v for k, v in p.items() if k != "encoder"}
            return proto_loss(rest, mstate.predictor_target, enc.apply(p["encoder"], aug.obs), next_t)

        loss, grads = jax.value_and_grad(loss_fn)(params)
        updates, opt_state = opt.update(grads, mstate.opt_state, params)
        params = optax.apply_updates(params, updates)
        encoder = params.pop("encoder")
        tau = cfg.encoder_target_tau  # proto.py soft-updates both targets at the end of update()
        mstate = mstate._replace(
            params=params, opt_state=opt_state,
            predictor_target=optax.incremental_update(params["predictor"], mstate.predictor_target, tau),
            encoder_target=optax.incremental_update(encoder, mstate.encoder_target, tau))
        return mstate, {"repr_loss": loss}, encoder, None  # no encoder_opt step

    def pixel_reward(mstate: ProtoState, raw: Batch, aug: Batch, key, enc: EncoderView):
        del raw
        return reward(mstate, aug._replace(next_obs=enc.apply(enc.params, aug.next_obs)), key)

    return Method(name="proto", init=init, update=update, reward=reward,
                  transfer_full_critic=True, pixel_update=pixel_update, pixel_reward=pixel_reward,
                  pixel_init=pixel_init)
