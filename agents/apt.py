"""APT: particle-based entropy (kNN) reward (url_benchmark agent/icm_apt.py, icm_apt.yaml, ind_apt.yaml).

"apt" = APT(ICM), the only runnable config at URLB HEAD: a trunk obs -> 512 (LayerNorm, tanh) trained by forward and
backward ICM losses in trunk space; reward = PBE(trunk(s)) with knn_rms False, k 12, avg, clip 0.

"apt_ind" = APT(Ind). URLB quirk (SPEC §5.4, §8.3): ind_apt.yaml cannot be instantiated at HEAD (no state_flag,
no icm_rep_dim). We follow the Oct-2021 code (commit 710c3eb, state_flag=True): rep = next_obs directly, knn_rms
True, k 12, avg, clip 1e-4. That code still trained an ICM on detached features, which for states affects nothing,
so no aux network is kept. (ind_apt.yaml also sets the backbone's feature_dim 1024 instead of 50: a DDPG config.)
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from agents.base import Method, make_config, no_update, register
from agents.icm import AuxState, adam_step, l2_norm
from agents.pbe import pbe_reward
from urlb_jax.networks import MLP, LayerNormTanh
from urlb_jax.running_stats import RMSState, rms_init
from urlb_jax.types import Array, Batch


@dataclasses.dataclass(frozen=True)
class APTConfig:  # icm_apt.yaml
    icm_scale: float = 1.0  # in the yaml, unused by the reward
    hidden_dim: int = 1024
    icm_rep_dim: int = 512
    lr: float = 1e-4
    knn_rms: bool = False
    knn_k: int = 12
    knn_avg: bool = True
    knn_clip: float = 0.0
    # URLB quirk: the k nearest neighbours include the point itself (False excludes it).
    pbe_include_self: bool = True


@dataclasses.dataclass(frozen=True)
class APTIndConfig:  # ind_apt.yaml (Oct-2021)
    knn_rms: bool = True
    knn_k: int = 12
    knn_avg: bool = True
    knn_clip: float = 1e-4
    pbe_include_self: bool = True


class APTICMNet(nn.Module):
    """trunk phi: obs -> rep (LN, tanh); forward (rep + A) -> hidden -> rep; backward 2 rep -> hidden -> A, tanh."""

    action_dim: int
    hidden_dim: int
    rep_dim: int

    def setup(self):
        self.trunk = LayerNormTanh(self.rep_dim)
        self.forward_net = MLP((self.hidden_dim, self.rep_dim))
        self.backward_net = MLP((self.hidden_dim, self.action_dim))

    def __call__(self, obs: Array, action: Array, next_obs: Array) -> tuple[Array, Array]:
        """(forward error [B], backward error [B]) in trunk space; the trunk gets gradients through both."""
        rep, next_rep = self.trunk(obs), self.trunk(next_obs)
        next_rep_hat = self.forward_net(jnp.concatenate([rep, action], axis=-1))
        action_hat = jnp.tanh(self.backward_net(jnp.concatenate([rep, next_rep], axis=-1)))
        return l2_norm(next_rep - next_rep_hat), l2_norm(action - action_hat)

    def rep(self, obs: Array) -> Array:
        return self.trunk(obs)


class APTState(NamedTuple):
    icm: AuxState
    rms: RMSState  # PBE's running mean of kNN distances (only moves when knn_rms)


@register("apt", APTConfig)
def make_apt(obs_dim: int, action_dim: int, **hparams) -> Method:
    cfg = make_config(APTConfig, hparams)
    net = APTICMNet(action_dim, cfg.hidden_dim, cfg.icm_rep_dim)
    tx = optax.adam(cfg.lr)

    def init(key):
        params = net.init(
            key, jnp.zeros((1, obs_dim)), jnp.zeros((1, action_dim)), jnp.zeros((1, obs_dim))
        )
        return APTState(AuxState(params, tx.init(params)), rms_init((1,)))

    def loss_fn(params, obs, action, next_obs):
        fwd, bwd = net.apply(params, obs, action, next_obs)
        return jnp.mean(fwd) + jnp.mean(bwd)

    def update(mstate: APTState, batch: Batch, key):
        del key
        # States: features = obs. URLB encodes next_obs under no_grad (the trunk still sees it with grad).
        next_obs = jax.lax.stop_gradient(batch.next_obs)
        icm, loss = adam_step(tx, loss_fn, mstate.icm, batch.obs, batch.action, next_obs)
        return mstate._replace(icm=icm), {"icm_loss": loss}

    def reward(mstate: APTState, batch: Batch, key):
        del key
        params = jax.lax.stop_gradient(mstate.icm.params)
        rep = net.apply(
            params, batch.obs, method=APTICMNet.rep
        )  # trunk(s), agent/icm_apt.py:compute_intr_reward
        rms, r = pbe_reward(
            mstate.rms, rep, cfg.knn_k, cfg.knn_avg, cfg.knn_rms, cfg.knn_clip, cfg.pbe_include_self
        )
        return mstate._replace(rms=rms), r

    def encoder_loss(mstate: APTState, batch: Batch, key):
        del key
        return loss_fn(mstate.icm.params, batch.obs, batch.action, jax.lax.stop_gradient(batch.next_obs))

    return Method(name="apt", init=init, update=update, reward=reward, encoder_loss=encoder_loss)


@register("apt_ind", APTIndConfig)
def make_apt_ind(obs_dim: int, action_dim: int, **hparams) -> Method:
    del obs_dim, action_dim
    cfg = make_config(APTIndConfig, hparams)

    def init(key):
        del key
        return rms_init((1,))

    def reward(rms: RMSState, batch: Batch, key):
        del key
        rep = jax.lax.stop_gradient(
            batch.next_obs
        )  # Oct-2021 icm_apt.py, state_flag: rep = next_obs
        return pbe_reward(
            rms, rep, cfg.knn_k, cfg.knn_avg, cfg.knn_rms, cfg.knn_clip, cfg.pbe_include_self
        )

    return Method(name="apt_ind", init=init, update=no_update, reward=reward)
