"""SMM (url_benchmark agent/smm.py, smm.yaml); SPEC §5.6.

A VAE on x = [s, z] estimates h(s | z) by its reconstruction error and a discriminator d(z | s) gives h(z | s);
reward = h_s_z + log(z_dim) + h_z_s on the current obs s_t, from the forward passes of the update itself
(pre-update parameters). p*(s) is ignored.

The protocol computes the reward in a separate call after `update`, so `update` keeps the pre-update
parameters and its VAE noise key in the state and `reward` replays the same forward passes on the same batch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, register
from agents.diayn import one_hot_skill
from urlb_jax.networks import MLP, dense
from urlb_jax.types import Array, Batch, Params, PRNGKey


@dataclass(frozen=True)
class SMMConfig:
    z_dim: int = 4
    sp_lr: float = 1e-3  # discriminator Adam
    vae_lr: float = 1e-2
    vae_beta: float = 0.5
    state_ent_coef: float = 1.0
    latent_ent_coef: float = 1.0
    latent_cond_ent_coef: float = 1.0
    hidden_dim: int = 1024  # discriminator
    vae_hidden_dim: int = 150
    code_dim: int = 128
    # URLB quirk: the code adds +CE = -log d(z|s); True uses the paper's +log d(z|s).
    paper_disc_sign: bool = False
    # URLB quirk: update_meta's best-z routine is inverted and never reached, so z is a uniform one-hot per
    # episode in both phases. False is the fix: fine-tuning tries each z for an episode, then keeps the best
    # (urlb_jax/skill_trials.py).
    random_z_per_episode: bool = True


class VAE(nn.Module):
    """url_benchmark agent/smm.py:VAE: enc (x -> h -> h; mu, logvar heads) and dec (code -> h -> h -> x)."""

    out_dim: int
    hidden_dim: int
    code_dim: int

    @nn.compact
    def __call__(self, x: Array, eps: Array):
        h = nn.relu(MLP((self.hidden_dim, self.hidden_dim), name="enc")(x))
        mu = dense(self.code_dim, name="enc_mu")(h)
        logvar = dense(self.code_dim, name="enc_logvar")(h)
        code = eps * jnp.exp(0.5 * logvar) + mu
        x_hat = MLP((self.hidden_dim, self.hidden_dim, self.out_dim), name="dec")(code)
        return x_hat, mu, logvar


class SMMState(NamedTuple):
    vae: Params
    disc: Params
    vae_opt: optax.OptState
    disc_opt: optax.OptState
    # the forward passes of the last update, replayed by `reward`
    prev_vae: Params
    prev_disc: Params
    eps_key: PRNGKey


@register("smm", SMMConfig)
def make(obs_dim: int, action_dim: int, **hparams) -> Method:
    del action_dim
    cfg = make_config(SMMConfig, hparams)
    vae = VAE(obs_dim + cfg.z_dim, cfg.vae_hidden_dim, cfg.code_dim)
    disc = MLP((cfg.hidden_dim, cfg.hidden_dim, cfg.z_dim))  # z_pred_net
    vae_opt, disc_opt = optax.adam(cfg.vae_lr), optax.adam(cfg.sp_lr)

    def init(key: PRNGKey) -> SMMState:
        k_vae, k_disc, k_eps = jax.random.split(key, 3)
        p_vae = vae.init(k_vae, jnp.zeros((1, obs_dim + cfg.z_dim)), jnp.zeros((1, cfg.code_dim)))["params"]
        p_disc = disc.init(k_disc, jnp.zeros((1, obs_dim)))["params"]
        return SMMState(p_vae, p_disc, vae_opt.init(p_vae), disc_opt.init(p_disc), p_vae, p_disc, k_eps)

    def vae_loss(params: Params, x: Array, key: PRNGKey):
        """Returns (loss, h_s_z [B]): beta * KL + mean squared error; h_s_z = per-sample summed error."""
        eps = jax.random.normal(key, (x.shape[0], cfg.code_dim))
        x_hat, mu, logvar = vae.apply({"params": params}, x, eps)
        kle = jnp.mean(-0.5 * jnp.sum(1.0 + logvar - jnp.square(mu) - jnp.exp(logvar), axis=1))
        err = jnp.square(x - x_hat)
        return cfg.vae_beta * kle + jnp.mean(err), jnp.sum(err, axis=1)

    def disc_loss(params: Params, obs: Array, z: Array):
        """Returns (loss, h_z_s [B]): the per-sample cross-entropy of argmax z."""
        logp = jax.nn.log_softmax(disc.apply({"params": params}, obs), axis=1)
        ce = -jnp.take_along_axis(logp, jnp.argmax(z, axis=1)[:, None], axis=1)[:, 0]
        return jnp.mean(ce), ce

    def update(mstate: SMMState, batch: Batch, key: PRNGKey):
        obs = batch.obs  # features of the current obs s_t (raw states, or conv features)
        x = jnp.concatenate([obs, batch.skill], axis=1)
        (l_vae, _), g_vae = jax.value_and_grad(vae_loss, has_aux=True)(mstate.vae, x, key)
        (l_disc, _), g_disc = jax.value_and_grad(disc_loss, has_aux=True)(mstate.disc, obs, batch.skill)
        u_vae, o_vae = vae_opt.update(g_vae, mstate.vae_opt, mstate.vae)
        u_disc, o_disc = disc_opt.update(g_disc, mstate.disc_opt, mstate.disc)
        new = SMMState(optax.apply_updates(mstate.vae, u_vae), optax.apply_updates(mstate.disc, u_disc),
                       o_vae, o_disc, mstate.vae, mstate.disc, key)
        return new, {"loss_vae": l_vae, "loss_pred": l_disc}

    def reward(mstate: SMMState, batch: Batch, key: PRNGKey):
        del key  # the VAE noise is the update's (mstate.eps_key)
        x = jnp.concatenate([batch.obs, batch.skill], axis=1)
        _, h_s_z = vae_loss(mstate.prev_vae, x, mstate.eps_key)
        _, h_z_s = disc_loss(mstate.prev_disc, batch.obs, batch.skill)
        sign = -1.0 if cfg.paper_disc_sign else 1.0
        r = (cfg.state_ent_coef * h_s_z + cfg.latent_ent_coef * math.log(cfg.z_dim)
             + sign * cfg.latent_cond_ent_coef * h_z_s)
        return mstate, jax.lax.stop_gradient(r)

    # URLB quirk: update_meta's best-z routine is inverted and unreachable, so z is a uniform one-hot per episode
    # in both phases (skill_every = finetune_skill_every = 0).
    def encoder_loss(mstate: SMMState, batch: Batch, key: PRNGKey):
        # vae_opt and encoder_opt step together (smm.py:update_vae); the discriminator sees detached features.
        return vae_loss(mstate.vae, jnp.concatenate([batch.obs, batch.skill], axis=1), key)[0]

    return Method(name="smm", init=init, update=update, reward=reward, encoder_loss=encoder_loss,
                  skill_dim=cfg.z_dim,
                  sample_skill=lambda key: one_hot_skill(key, cfg.z_dim),
                  finetune_best_skill=not cfg.random_z_per_episode)
