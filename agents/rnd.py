"""RND: prediction error against a frozen random network (url_benchmark agent/rnd.py, rnd.yaml).

Input normalisation is BatchNorm1d(affine=False) in training mode, which URLB never leaves: every call normalises
with the batch's own mean and biased variance (eps 1e-5), so BatchNorm's running statistics are never read and are
not kept here. Then clamp to [-clip_val, clip_val]. Loss and reward use s (obs), not s'.

Pixels (`pixel_update` / `pixel_reward`): the RND module takes the raw uint8 batch, applies its *own*
RandomShiftsAug (a fresh draw at each call), BatchNorm2d over the 9 channels, clamps, and feeds the result to
the predictor [the shared agent encoder -> MLP] and the target [an independently initialised encoder -> MLP],
both encoders applying their /255 - 0.5 on top of the normalised values (as URLB does). rnd_opt holds the
shared encoder's parameters too and encoder_opt also steps them with the same gradients, so the encoder gets
two Adam steps per update (URLB quirk, reproduced).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from agents.base import EncoderView, Method, make_config, register
from agents.encoder import random_shift
from urlb_jax.networks import MLP
from urlb_jax.running_stats import RMSState, rms_init, rms_update
from urlb_jax.types import Array, Batch, Params


@dataclasses.dataclass(frozen=True)
class RNDConfig:
    rnd_rep_dim: int = 512
    rnd_scale: float = 1.0
    hidden_dim: int = 1024
    lr: float = 1e-4
    clip_val: float = 5.0  # hard-coded in URLB
    bn_eps: float = 1e-5  # torch BatchNorm default


class RNDState(NamedTuple):
    predictor: Params
    target: Params  # frozen
    opt_state: optax.OptState
    rms: RMSState  # running stats of the prediction error
    target_encoder: Params = None  # pixels: the target's own (frozen) encoder


def batch_normalize(x: Array, eps: float) -> Array:
    """BatchNorm1d(affine=False) in training mode over axis 0 ([B, D])."""
    mean = jnp.mean(x, axis=0)
    var = jnp.var(x, axis=0)  # biased, as torch normalises with
    return (x - mean) / jnp.sqrt(var + eps)


@register("rnd", RNDConfig)
def make_rnd(obs_dim: int, action_dim: int, **hparams) -> Method:
    del action_dim
    cfg = make_config(RNDConfig, hparams)
    net = MLP((cfg.hidden_dim, cfg.hidden_dim, cfg.rnd_rep_dim))  # predictor and target: same arch
    tx = optax.adam(cfg.lr)  # rnd_opt; the target has requires_grad False

    def init(key):
        k_pred, k_targ = jax.random.split(key)  # independent inits
        x = jnp.zeros((1, obs_dim))
        predictor = net.init(k_pred, x)
        return RNDState(predictor, net.init(k_targ, x), tx.init(predictor), rms_init((1,)))

    def prediction_error(predictor, target, obs) -> Array:
        """[B] mean over rep dims of (target - pred)^2 (agent/rnd.py:RND.forward)."""
        x = jnp.clip(batch_normalize(obs, cfg.bn_eps), -cfg.clip_val, cfg.clip_val)
        t = jax.lax.stop_gradient(net.apply(target, x))
        return jnp.mean(jnp.square(t - net.apply(predictor, x)), axis=-1)

    def loss_fn(predictor, target, obs):
        return jnp.mean(prediction_error(predictor, target, obs))

    def update(mstate: RNDState, batch: Batch, key):
        del key
        # States: URLB feeds the raw obs (before aug/encode) to the RND module.
        loss, grads = jax.value_and_grad(loss_fn)(mstate.predictor, mstate.target, batch.obs)
        updates, opt_state = tx.update(grads, mstate.opt_state, mstate.predictor)
        predictor = optax.apply_updates(mstate.predictor, updates)
        return mstate._replace(predictor=predictor, opt_state=opt_state), {"rnd_loss": loss}

    def reward(mstate: RNDState, batch: Batch, key):
        del key
        e = prediction_error(
            jax.lax.stop_gradient(mstate.predictor), mstate.target, batch.obs
        )  # [B]
        rms = rms_update(mstate.rms, e[:, None])
        # agent/rnd.py:compute_intr_reward: divide by the running std, no mean subtraction.
        r = cfg.rnd_scale * e / (jnp.sqrt(rms.var[0]) + 1e-8)
        return mstate._replace(rms=rms), r

    def pixel_inputs(raw_obs: Array, key) -> Array:
        """RND.forward's input: own aug, BatchNorm2d(affine=False, batch statistics) over channels, clamp."""
        x = random_shift(key, raw_obs).astype(jnp.float32)
        mean = jnp.mean(x, axis=(0, 2, 3), keepdims=True)
        var = jnp.var(x, axis=(0, 2, 3), keepdims=True)
        return jnp.clip((x - mean) / jnp.sqrt(var + cfg.bn_eps), -cfg.clip_val, cfg.clip_val)

    def pixel_error(params, mstate: RNDState, enc: EncoderView, x: Array) -> Array:
        pred = net.apply(params["predictor"], enc.apply(params["encoder"], x))
        targ = jax.lax.stop_gradient(net.apply(mstate.target, enc.apply(mstate.target_encoder, x)))
        return jnp.mean(jnp.square(targ - pred), axis=-1)

    def pixel_init(mstate: RNDState, enc: EncoderView, key):
        params = {"predictor": mstate.predictor, "encoder": enc.params}
        return mstate._replace(target_encoder=enc.init(key), opt_state=tx.init(params))

    def pixel_update(mstate: RNDState, raw: Batch, aug: Batch, key, enc: EncoderView):
        del aug  # RND augments the raw batch itself
        params = {"predictor": mstate.predictor, "encoder": enc.params}
        x = pixel_inputs(raw.obs, key)
        loss, grads = jax.value_and_grad(lambda p: jnp.mean(pixel_error(p, mstate, enc, x)))(params)
        updates, opt_state = tx.update(grads, mstate.opt_state, params)
        params = optax.apply_updates(params, updates)
        # URLB quirk: encoder_opt then steps the encoder again with the same gradients
        return (mstate._replace(predictor=params["predictor"], opt_state=opt_state), {"rnd_loss": loss},
                params["encoder"], grads["encoder"])

    def pixel_reward(mstate: RNDState, raw: Batch, aug: Batch, key, enc: EncoderView):
        del aug
        params = {"predictor": mstate.predictor, "encoder": enc.params}
        e = jax.lax.stop_gradient(pixel_error(params, mstate, enc, pixel_inputs(raw.obs, key)))
        rms = rms_update(mstate.rms, e[:, None])
        return mstate._replace(rms=rms), cfg.rnd_scale * e / (jnp.sqrt(rms.var[0]) + 1e-8)

    return Method(name="rnd", init=init, update=update, reward=reward, pixel_update=pixel_update,
                  pixel_reward=pixel_reward, pixel_init=pixel_init)
