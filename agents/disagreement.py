"""Disagreement: variance of an ensemble of forward models (url_benchmark agent/disagreement.py).

URLB quirk: the ensemble skips utils.weight_init, so its Linears keep PyTorch's default init. The 5 models are one
vmapped flax module (stacked params [M, ...]), all trained on the same batch.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, register
from agents.icm import AuxState, adam_step, l2_norm
from urlb_jax.networks import dense
from urlb_jax.types import Array, Batch


@dataclasses.dataclass(frozen=True)
class DisagreementConfig:
    hidden_dim: int = 1024
    lr: float = 1e-4
    n_models: int = 5  # hard-coded in URLB
    # URLB quirk: the code has 1 hidden layer per model; the paper table says 2 (True gives 2).
    paper_architecture: bool = False


class ForwardModel(nn.Module):
    """(obs + A) -> hidden -> obs with PyTorch's default Linear init."""

    in_dim: int
    hidden_dim: int
    out_dim: int
    hidden_layers: int = 1

    @nn.compact
    def __call__(self, x: Array) -> Array:
        fan_in = self.in_dim
        for _ in range(self.hidden_layers):
            x = nn.relu(dense(self.hidden_dim, torch_init=True, fan_in=fan_in)(x))
            fan_in = self.hidden_dim
        return dense(self.out_dim, torch_init=True, fan_in=fan_in)(x)


@register("disagreement", DisagreementConfig)
def make_disagreement(obs_dim: int, action_dim: int, **hparams) -> Method:
    cfg = make_config(DisagreementConfig, hparams)
    model = ForwardModel(
        obs_dim + action_dim, cfg.hidden_dim, obs_dim, 2 if cfg.paper_architecture else 1
    )
    tx = optax.adam(cfg.lr)

    def init(key):
        keys = jax.random.split(key, cfg.n_models)
        params = jax.vmap(model.init, in_axes=(0, None))(keys, jnp.zeros((1, obs_dim + action_dim)))
        return AuxState(params, tx.init(params))

    def predict(params, obs, action) -> Array:
        """[M, B, obs_dim] predictions of next_obs."""
        x = jnp.concatenate([obs, action], axis=-1)
        return jax.vmap(model.apply, in_axes=(0, None))(params, x)

    def loss_fn(params, obs, action, next_obs):
        return jnp.mean(
            l2_norm(next_obs[None] - predict(params, obs, action))
        )  # mean over (model, batch)

    def update(mstate: AuxState, batch: Batch, key):
        del key
        # States: features = obs. URLB encodes next_obs under no_grad.
        next_obs = jax.lax.stop_gradient(batch.next_obs)
        mstate, loss = adam_step(tx, loss_fn, mstate, batch.obs, batch.action, next_obs)
        return mstate, {"disagreement_loss": loss}

    def reward(mstate: AuxState, batch: Batch, key):
        del key
        preds = predict(jax.lax.stop_gradient(mstate.params), batch.obs, batch.action)
        # agent/disagreement.py:get_disagreement: torch.var (unbiased) over models, mean over dims.
        return mstate, jnp.mean(jnp.var(preds, axis=0, ddof=1), axis=-1)

    def encoder_loss(mstate: AuxState, batch: Batch, key):
        del key
        return loss_fn(mstate.params, batch.obs, batch.action, jax.lax.stop_gradient(batch.next_obs))

    return Method(name="disagreement", init=init, update=update, reward=reward,
                  encoder_loss=encoder_loss)
