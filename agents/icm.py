"""ICM: forward-model prediction error as the intrinsic reward (url_benchmark agent/icm.py, icm.yaml).

The loss and reward take features: the raw obs for states, the conv features for pixels, where the forward
loss on obs features (next_obs detached) also trains the encoder (`encoder_loss`, URLB's encoder_opt step).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, register
from urlb_jax.networks import MLP
from urlb_jax.types import Array, Batch, Params


def l2_norm(x: Array) -> Array:
    """||x||_2 over the last axis, with gradient 0 at x = 0 (as torch.norm), where jnp.linalg.norm gives NaN."""
    sq = jnp.sum(jnp.square(x), axis=-1)
    pos = sq > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


@dataclasses.dataclass(frozen=True)
class ICMConfig:
    icm_scale: float = 1.0
    hidden_dim: int = 1024
    lr: float = 1e-4
    # URLB quirk: the code has 1 hidden layer per net; the paper table says 2 (True gives 2).
    paper_architecture: bool = False


class ICMNet(nn.Module):
    """forward f: (obs + A) -> hidden -> obs;  backward g: 2 obs -> hidden -> A, tanh. URLB weight_init."""

    obs_dim: int
    action_dim: int
    hidden_dim: int
    hidden_layers: int = 1

    def setup(self):
        hidden = (self.hidden_dim,) * self.hidden_layers
        self.forward_net = MLP(hidden + (self.obs_dim,))
        self.backward_net = MLP(hidden + (self.action_dim,))

    def __call__(self, obs: Array, action: Array, next_obs: Array) -> tuple[Array, Array]:
        """Returns (forward error [B], backward error [B]), L2 norms (agent/icm.py:ICM.forward)."""
        next_obs_hat = self.forward_net(jnp.concatenate([obs, action], axis=-1))
        action_hat = jnp.tanh(self.backward_net(jnp.concatenate([obs, next_obs], axis=-1)))
        return l2_norm(next_obs - next_obs_hat), l2_norm(action - action_hat)


class AuxState(NamedTuple):
    """An aux network's parameters and Adam state."""

    params: Params
    opt_state: optax.OptState


def adam_step(
    tx: optax.GradientTransformation, loss_fn, state: AuxState, *args
) -> tuple[AuxState, Array]:
    """One optimiser step of loss_fn(params, *args) -> scalar; returns (new state, loss before the step)."""
    loss, grads = jax.value_and_grad(loss_fn)(state.params, *args)
    updates, opt_state = tx.update(grads, state.opt_state, state.params)
    return AuxState(optax.apply_updates(state.params, updates), opt_state), loss


@register("icm", ICMConfig)
def make_icm(obs_dim: int, action_dim: int, **hparams) -> Method:
    cfg = make_config(ICMConfig, hparams)
    net = ICMNet(obs_dim, action_dim, cfg.hidden_dim, 2 if cfg.paper_architecture else 1)
    tx = optax.adam(cfg.lr)

    def init(key):
        params = net.init(
            key, jnp.zeros((1, obs_dim)), jnp.zeros((1, action_dim)), jnp.zeros((1, obs_dim))
        )
        return AuxState(params, tx.init(params))

    def features(batch: Batch):
        # States: features = obs. URLB encodes next_obs under no_grad.
        return batch.obs, jax.lax.stop_gradient(batch.next_obs)

    def loss_fn(params, obs, action, next_obs):
        fwd, bwd = net.apply(params, obs, action, next_obs)
        return jnp.mean(fwd) + jnp.mean(bwd)

    def update(mstate: AuxState, batch: Batch, key):
        del key
        obs, next_obs = features(batch)
        mstate, loss = adam_step(tx, loss_fn, mstate, obs, batch.action, next_obs)
        return mstate, {"icm_loss": loss}

    def reward(mstate: AuxState, batch: Batch, key):
        del key
        obs, next_obs = features(batch)
        fwd, _ = net.apply(jax.lax.stop_gradient(mstate.params), obs, batch.action, next_obs)
        return mstate, jnp.log(1.0 + cfg.icm_scale * fwd)  # agent/icm.py:compute_intr_reward

    def encoder_loss(mstate: AuxState, batch: Batch, key):
        del key
        obs, next_obs = features(batch)
        return loss_fn(mstate.params, obs, batch.action, next_obs)

    return Method(name="icm", init=init, update=update, reward=reward, encoder_loss=encoder_loss)
