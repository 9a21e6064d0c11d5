"""URLB's state-based DDPG backbone (url_benchmark agent/ddpg.py, ddpg.yaml), pure functions.

Actor and critic see concat(obs, skill). The critic has a shared `trunk` on
concat(obs, skill, action) and twin heads Q1/Q2 with `critic_dim` outputs; for critic_dim > 1
(APS CriticSF) Q = <psi, skill>. One `update` is URLB's: critic step, actor step against the
updated critic, soft target update.

Pixels (DrQ-v2, `pixels=True`): the state also holds the conv encoder (agents/encoder.py) and its Adam state;
`act` encodes the uint8 stack; actor and critic take the 39200-D features with the pixel architecture (trunk
width feature_dim 50, an extra actor layer, the action concatenated after the critic trunk). `update` works on
a batch whose obs / next_obs are already augmented and encoded (the pipeline does that once per gradient step,
as URLB's agents do); `update_with_obs_grad` also returns d critic_loss / d obs features, through which the
pipeline trains the encoder when the critic is meant to (SPEC §4.6).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from urlb_jax import distributions as dist
from urlb_jax.networks import MLP, LayerNormTanh, dense, tf32_emulated_dot_general
from urlb_jax.types import Array, Batch, Metrics, Params, PRNGKey


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """agent/ddpg.yaml defaults (SPEC §4.1)."""

    lr: float = 1e-4
    critic_target_tau: float = 0.01
    hidden_dim: int = 1024
    feature_dim: int = 50  # pixels only
    stddev_schedule: str | float = 0.2  # a constant, 'linear(a,b,T)' or 'step_linear(a,b1,T1,b2,T2)' (utils.schedule)
    stddev_clip: float = 0.3
    nstep: int = 3
    batch_size: int = 1024
    discount: float = 0.99
    update_every_steps: int = 2
    num_seed_frames: int = 4000
    action_repeat: int = 1
    init_critic: bool = True
    # URLB quirk: init_from leaves critic_target at its own random init; True copies the
    # transferred critic into it.
    sync_target_on_init: bool = False
    # URLB quirk (SPEC §4.6): unsupervised agents always feed the critic detached features, so only their aux
    # losses train the pixel encoder. True: the critic trains it in pre-training (update_encoder's intent).
    unsup_critic_trains_encoder: bool = False
    # "default", or a jax.default_matmul_precision value: "bfloat16", "tensorfloat32", "float32" (XLA's
    # DEFAULT, HIGH and HIGHEST precision; "bfloat16" is the same as "default", the backend's fastest; on an
    # H100/H200 "default" multiplies float32 in TF32), or "tf32-emulated": the actor's and critic's Linear layers
    # round their operands to TF32 on any backend (urlb_jax.networks.round_to_tf32), to check on CPU what TF32 does
    matmul_precision: str = "default"
    # pixels: how the encoder's 3x3 convs run. "lax" (lax.conv, cuDNN on GPU; under a vmap over seeds a grouped
    # conv), "lax_map" (lax.conv, one ungrouped conv per vmapped seed), "patches" (patch extraction and one
    # matmul; under a vmap over seeds a batched matmul) or "auto" (patches on CPU, lax_map elsewhere;
    # agents/encoder.py says why). Same parameters and outputs either way.
    conv_impl: str = "auto"
    # pixels: the encoder convs' compute dtype, "float32" or "bfloat16" (inputs and kernel rounded to bfloat16,
    # float32 sums; an opt-in speed option, not URLB's).
    conv_dtype: str = "float32"

    def __post_init__(self):
        precisions = ("default", "bfloat16", "tensorfloat32", "float32", "tf32-emulated")
        if self.matmul_precision not in precisions:
            raise ValueError(f"matmul_precision {self.matmul_precision!r}: choose one of {precisions}")
        from agents.encoder import check_conv_options

        check_conv_options(self.conv_impl, self.conv_dtype)

    @property
    def num_expl_steps(self) -> int:
        return self.num_seed_frames // self.action_repeat


class Actor(nn.Module):
    """trunk Linear -> LN -> Tanh (width hidden_dim for states, feature_dim for pixels), Linear -> ReLU,
    (pixels: Linear -> ReLU,) Linear, tanh."""

    action_dim: int
    hidden_dim: int
    trunk_dim: int | None = None  # None: hidden_dim (states)
    pixels: bool = False
    dot_general: Callable | None = None  # None: nn.Dense's lax.dot_general

    @nn.compact
    def __call__(self, obs):
        h = LayerNormTanh(self.trunk_dim or self.hidden_dim, self.dot_general, name="trunk")(obs)
        h = nn.relu(dense(self.hidden_dim, dot_general=self.dot_general)(h))
        if self.pixels:
            h = nn.relu(dense(self.hidden_dim, dot_general=self.dot_general)(h))
        return jnp.tanh(dense(self.action_dim, dot_general=self.dot_general)(h))


class Critic(nn.Module):
    """States: trunk on concat(obs, action) (the action enters before the trunk); each head is
    Linear -> ReLU -> Linear(critic_dim). Pixels: trunk on obs (width feature_dim), then concat the action;
    each head is Linear -> ReLU -> Linear -> ReLU -> Linear(critic_dim)."""

    hidden_dim: int
    critic_dim: int = 1
    trunk_dim: int | None = None
    pixels: bool = False
    dot_general: Callable | None = None

    @nn.compact
    def __call__(self, obs, action):
        if self.pixels:
            h = LayerNormTanh(self.trunk_dim, self.dot_general, name="trunk")(obs)
            h = jnp.concatenate([h, action], -1)
            heads = (self.hidden_dim, self.hidden_dim, self.critic_dim)
        else:
            h = LayerNormTanh(self.hidden_dim, self.dot_general, name="trunk")(jnp.concatenate([obs, action], -1))
            heads = (self.hidden_dim, self.critic_dim)
        return (MLP(heads, dot_general=self.dot_general, name="Q1")(h),
                MLP(heads, dot_general=self.dot_general, name="Q2")(h))


@struct.dataclass
class DDPGState:
    actor_params: Params
    actor_opt_state: optax.OptState
    critic_params: Params
    critic_opt_state: optax.OptState
    critic_target_params: Params
    num_updates: Array  # int32
    encoder: Any = None  # pixels: encoder.EncoderState (params, Adam state); states: None


class DDPG(NamedTuple):
    cfg: DDPGConfig
    init: Callable[[PRNGKey], DDPGState]
    act: Callable[..., Array]
    update: Callable[..., tuple[DDPGState, Metrics]]
    init_from: Callable[..., DDPGState]
    critic_loss: Callable[..., tuple[Array, Metrics]]
    actor_loss: Callable[..., tuple[Array, Metrics]]
    actor: Actor
    critic: Critic
    q_values: Callable[[Params, Array, Array, Array], tuple[Array, Array]]
    update_with_obs_grad: Callable[..., tuple[DDPGState, Metrics, Array]] = None
    encode: Callable[[DDPGState, Array], Array] = None  # obs -> features (identity for states)
    encoder_step: Callable[[Any, Params], Any] = None  # pixels: one encoder_opt step with these grads
    encoder_apply: Callable[[Params, Array], Array] = None  # pixels: (encoder params, obs) -> features
    pixels: bool = False


def make_ddpg(
    cfg: DDPGConfig, obs_dim: int, action_dim: int, skill_dim: int = 0, critic_dim: int = 1,
    obs_shape: tuple[int, ...] | None = None,
) -> DDPG:
    """DDPG functions for obs [.., obs_dim], skill [.., skill_dim], actions [.., action_dim].

    obs_shape (C, H, W) turns on pixels (DrQ-v2): obs_dim is then ignored and the features are the conv
    encoder's (repr_dim 39200 at 84x84).
    """
    if critic_dim > 1 and critic_dim != skill_dim:
        raise ValueError(
            f"critic_dim {critic_dim} > 1 needs skill_dim == critic_dim (APS), got {skill_dim}"
        )
    pixels = obs_shape is not None
    if pixels:
        from agents import encoder as encoder_lib

        enc_init, enc_apply, enc_step = encoder_lib.make_encoder(tuple(obs_shape), cfg.lr, cfg.conv_impl,
                                                                cfg.conv_dtype)
        obs_dim = encoder_lib.repr_dim(obs_shape)
    trunk_dim = cfg.feature_dim if pixels else None
    dot_general = tf32_emulated_dot_general if cfg.matmul_precision == "tf32-emulated" else None
    actor = Actor(action_dim, cfg.hidden_dim, trunk_dim, pixels, dot_general)
    critic = Critic(cfg.hidden_dim, critic_dim, trunk_dim, pixels, dot_general)
    tx = optax.adam(cfg.lr, b1=0.9, b2=0.999, eps=1e-8)  # torch.optim.Adam defaults
    stddev_fn = dist.make_schedule(cfg.stddev_schedule)
    in_dim = obs_dim + skill_dim

    def precision():
        if cfg.matmul_precision in ("default", "tf32-emulated"):
            return contextlib.nullcontext()
        return jax.default_matmul_precision(cfg.matmul_precision)

    def stddev_at(step):
        if step is None:
            if not dist.is_constant(cfg.stddev_schedule):
                raise ValueError(f"stddev schedule {cfg.stddev_schedule!r} needs the global step")
            step = 0
        return stddev_fn(jnp.asarray(step, jnp.float32))

    def inputs(obs, skill):
        return jnp.concatenate([obs, skill.astype(obs.dtype)], -1)

    def q_values(critic_params, x, action, skill):
        """(Q1, Q2) [..] for x = concat(obs, skill); APS: Q = <psi, skill> (aps.py CriticSF)."""
        q1, q2 = critic.apply({"params": critic_params}, x, action)
        if critic_dim == 1:
            return q1[..., 0], q2[..., 0]
        return jnp.sum(q1 * skill, -1), jnp.sum(q2 * skill, -1)

    def init(key: PRNGKey) -> DDPGState:
        k_actor, k_critic, k_enc = jax.random.split(key, 3)
        x = jnp.zeros((1, in_dim))
        actor_params = actor.init(k_actor, x)["params"]
        critic_params = critic.init(k_critic, x, jnp.zeros((1, action_dim)))["params"]
        return DDPGState(
            actor_params=actor_params,
            actor_opt_state=tx.init(actor_params),
            critic_params=critic_params,
            critic_opt_state=tx.init(critic_params),
            critic_target_params=jax.tree.map(jnp.copy, critic_params),
            num_updates=jnp.zeros((), jnp.int32),
            encoder=enc_init(k_enc) if pixels else None,
        )

    def encoder_apply(params: Params, obs: Array) -> Array:
        with precision():  # the pipeline's training path encodes through this, so the setting reaches it
            return enc_apply(params, obs)

    def encode(state: DDPGState, obs: Array) -> Array:
        if not pixels:
            return obs
        return encoder_apply(state.encoder.params, obs)

    def act(
        state: DDPGState,
        obs: Array,
        skill: Array,
        key: PRNGKey,
        step,
        eval_mode: bool,
        num_expl_steps: int | None = None,
    ) -> Array:
        """eval: mu. train: mu + N(0, stddev) (no noise clip), clamped to [-1+1e-6, 1-1e-6];
        U(-1, 1) while step < num_expl_steps (ddpg.py:act)."""
        with precision():
            mu = actor.apply({"params": state.actor_params}, inputs(encode(state, obs), skill))
        if eval_mode:
            return mu
        k_noise, k_unif = jax.random.split(key)
        action = dist.truncated_normal_sample(
            mu, stddev_fn(jnp.asarray(step, jnp.float32)), k_noise, clip=None
        )
        n_expl = cfg.num_expl_steps if num_expl_steps is None else num_expl_steps
        uniform = jax.random.uniform(k_unif, mu.shape, mu.dtype, -1.0, 1.0)
        return jnp.where(step < n_expl, uniform, action)

    def critic_loss(
        critic_params,
        target_params,
        actor_params,
        batch: Batch,
        key: PRNGKey,
        step=None,
        eps: Array | None = None,
    ) -> tuple[Array, Metrics]:
        """MSE(Q1, y) + MSE(Q2, y), y = r + discount * min(Q1', Q2')(s', a' ~ pi(s') clipped).

        ddpg.py:update_critic. `eps` [B, A] (standard normal) replaces the noise drawn from `key`.
        """
        with precision():
            x, next_x = inputs(batch.obs, batch.skill), inputs(batch.next_obs, batch.skill)
            next_mu = actor.apply({"params": actor_params}, next_x)
            next_action = dist.truncated_normal_sample(
                next_mu, stddev_at(step), key, cfg.stddev_clip, eps
            )
            tq1, tq2 = q_values(target_params, next_x, next_action, batch.skill)
            target_q = jax.lax.stop_gradient(batch.reward + batch.discount * jnp.minimum(tq1, tq2))
            q1, q2 = q_values(critic_params, x, batch.action, batch.skill)
        loss = jnp.mean((q1 - target_q) ** 2) + jnp.mean((q2 - target_q) ** 2)
        return loss, {
            "critic_target_q": target_q.mean(),
            "critic_q1": q1.mean(),
            "critic_q2": q2.mean(),
            "critic_loss": loss,
        }

    def actor_loss(
        actor_params, critic_params, batch: Batch, key: PRNGKey, step=None, eps: Array | None = None
    ) -> tuple[Array, Metrics]:
        """-mean(min(Q1, Q2)(s, a ~ pi(s) clipped)); ddpg.py:update_actor. Only the actor learns."""
        stddev = stddev_at(step)
        with precision():
            x = inputs(batch.obs, batch.skill)
            mu = actor.apply({"params": actor_params}, x)
            action = dist.truncated_normal_sample(mu, stddev, key, cfg.stddev_clip, eps)
            q1, q2 = q_values(jax.lax.stop_gradient(critic_params), x, action, batch.skill)
        loss = -jnp.mean(jnp.minimum(q1, q2))
        log_prob = dist.normal_log_prob(jax.lax.stop_gradient(action), mu, stddev).sum(-1)
        return loss, {
            "actor_loss": loss,
            "actor_logprob": log_prob.mean(),
            "actor_ent": dist.normal_entropy(mu, stddev).sum(-1).mean(),
        }

    def update_with_obs_grad(
        state: DDPGState, batch: Batch, key: PRNGKey, step=None
    ) -> tuple[DDPGState, Metrics, Array]:
        """`update`, also returning d critic_loss / d batch.obs [B, obs_dim] (for an encoder upstream)."""
        k_critic, k_actor = jax.random.split(key)

        def loss_of(critic_params, obs):
            return critic_loss(critic_params, state.critic_target_params, state.actor_params,
                               batch._replace(obs=obs), k_critic, step)

        (_, m_critic), (g_critic, g_obs) = jax.value_and_grad(loss_of, argnums=(0, 1), has_aux=True)(
            state.critic_params, batch.obs)
        # The actor sees detached features (ddpg.py:update_actor(obs.detach())).
        batch = jax.tree.map(jax.lax.stop_gradient, batch)
        upd, critic_opt_state = tx.update(g_critic, state.critic_opt_state, state.critic_params)
        critic_params = optax.apply_updates(state.critic_params, upd)

        (_, m_actor), g_actor = jax.value_and_grad(actor_loss, has_aux=True)(
            state.actor_params, critic_params, batch, k_actor, step
        )
        upd, actor_opt_state = tx.update(g_actor, state.actor_opt_state, state.actor_params)
        actor_params = optax.apply_updates(state.actor_params, upd)

        tau = cfg.critic_target_tau  # utils.soft_update_params
        target = jax.tree.map(
            lambda p, t: tau * p + (1 - tau) * t, critic_params, state.critic_target_params
        )
        new_state = DDPGState(
            actor_params=actor_params,
            actor_opt_state=actor_opt_state,
            critic_params=critic_params,
            critic_opt_state=critic_opt_state,
            critic_target_params=target,
            num_updates=state.num_updates + 1,
            encoder=state.encoder,
        )
        return new_state, {"batch_reward": batch.reward.mean(), **m_critic, **m_actor}, g_obs

    def update(
        state: DDPGState, batch: Batch, key: PRNGKey, step=None
    ) -> tuple[DDPGState, Metrics]:
        """One URLB gradient step: critic, actor on the updated critic, soft target update.

        `step` (the global agent step) is needed only for a non-constant stddev schedule. For pixels the
        batch holds features; the encoder is not touched here (the unused obs gradient is dead code to XLA).
        """
        new_state, metrics, _ = update_with_obs_grad(state, batch, key, step)
        return new_state, metrics

    def init_from(
        fresh: DDPGState, pretrained: DDPGState, transfer_full_critic: bool = False
    ) -> DDPGState:
        """ddpg.py:init_from: copy the actor and, if init_critic, the critic trunk (the whole
        critic for ProtoRL, proto.py:init_from). Optimiser states stay fresh; the target stays
        fresh unless sync_target_on_init."""
        critic_params = fresh.critic_params
        if cfg.init_critic:
            if transfer_full_critic:
                critic_params = pretrained.critic_params
            else:
                critic_params = {**fresh.critic_params, "trunk": pretrained.critic_params["trunk"]}
        # URLB quirk: critic_target keeps its construction-time copy of the fresh critic.
        target = critic_params if cfg.sync_target_on_init else fresh.critic_target_params
        # ddpg.py:init_from also hard-copies the encoder (its Adam state stays fresh).
        encoder = fresh.encoder
        if pixels:
            encoder = fresh.encoder._replace(params=pretrained.encoder.params)
        return fresh.replace(
            actor_params=pretrained.actor_params,
            critic_params=critic_params,
            critic_target_params=target,
            encoder=encoder,
        )

    return DDPG(
        cfg=cfg,
        init=init,
        act=act,
        update=update,
        init_from=init_from,
        critic_loss=critic_loss,
        actor_loss=actor_loss,
        actor=actor,
        critic=critic,
        q_values=q_values,
        update_with_obs_grad=update_with_obs_grad,
        encode=encode,
        encoder_step=enc_step if pixels else None,
        encoder_apply=encoder_apply if pixels else None,
        pixels=pixels,
    )
