"""DIAYN (url_benchmark agent/diayn.py, diayn.yaml); SPEC §5.7.

A discriminator q(z | s') over 16 one-hot skills; reward = log q(z | s') - log p(z), recomputed after the update.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, register
from urlb_jax.networks import MLP
from urlb_jax.types import Array, Batch, Params, PRNGKey


@dataclass(frozen=True)
class DIAYNConfig:
    skill_dim: int = 16
    update_skill_every_step: int = 50
    diayn_scale: float = 1.0
    hidden_dim: int = 1024
    lr: float = 1e-4
    # URLB quirk: fine-tuning keeps resampling random skills every 50 steps (no skill is selected). False is
    # the fix: each skill is tried for one episode, then the best on the task is kept (urlb_jax/skill_trials.py).
    finetune_random_skills: bool = True


class DIAYNState(NamedTuple):
    params: Params
    opt_state: optax.OptState


def one_hot_skill(key: PRNGKey, skill_dim: int) -> Array:
    """A uniform one-hot skill [skill_dim] (URLB init_meta)."""
    return jax.nn.one_hot(jax.random.randint(key, (), 0, skill_dim), skill_dim, dtype=jnp.float32)


@register("diayn", DIAYNConfig)
def make(obs_dim: int, action_dim: int, **hparams) -> Method:
    del action_dim
    cfg = make_config(DIAYNConfig, hparams)
    disc = MLP((cfg.hidden_dim, cfg.hidden_dim, cfg.skill_dim))  # skill_pred_net
    opt = optax.adam(cfg.lr)

    def init(key: PRNGKey) -> DIAYNState:
        params = disc.init(key, jnp.zeros((1, obs_dim)))["params"]
        return DIAYNState(params, opt.init(params))

    def log_q(params: Params, batch: Batch) -> Array:
        """log q(z | s') [B] of the batch skill; features of next_obs (raw states, or conv features)."""
        logp = jax.nn.log_softmax(disc.apply({"params": params}, batch.next_obs), axis=1)
        return jnp.take_along_axis(logp, jnp.argmax(batch.skill, axis=1)[:, None], axis=1)[:, 0]

    def update(mstate: DIAYNState, batch: Batch, key: PRNGKey):
        del key
        loss, grads = jax.value_and_grad(lambda p: -jnp.mean(log_q(p, batch)))(mstate.params)
        updates, opt_state = opt.update(grads, mstate.opt_state, mstate.params)
        return DIAYNState(optax.apply_updates(mstate.params, updates), opt_state), {"diayn_loss": loss}

    def reward(mstate: DIAYNState, batch: Batch, key: PRNGKey):
        del key
        r = (log_q(mstate.params, batch) - math.log(1.0 / cfg.skill_dim)) * cfg.diayn_scale
        return mstate, jax.lax.stop_gradient(r)

    def encoder_loss(mstate: DIAYNState, batch: Batch, key: PRNGKey):
        del key  # pixels: next_obs is encoded *with* gradients here (diayn.py:update)
        return -jnp.mean(log_q(mstate.params, batch))

    return Method(name="diayn", init=init, update=update, reward=reward, encoder_loss=encoder_loss,
                  skill_dim=cfg.skill_dim,
                  sample_skill=lambda key: one_hot_skill(key, cfg.skill_dim),
                  skill_every=cfg.update_skill_every_step,
                  finetune_skill_every=cfg.update_skill_every_step if cfg.finetune_random_skills else 0,
                  finetune_best_skill=not cfg.finetune_random_skills)
