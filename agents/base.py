"""The method protocol: how an intrinsic reward (and its skills) plugs into the DDPG backbone.

A method is a NamedTuple of pure functions (brax `make_losses` style), not a class hierarchy. The pipeline
calls, per gradient step in pre-training (URLB order, agent/icm.py:update):
    mstate, m1 = method.update(mstate, batch, key)      # the method's own networks (aux losses)
    mstate, r  = method.reward(mstate, batch, key)      # [B] intrinsic reward, after the update, no grads
    ddpg update on batch._replace(reward=r)
In fine-tuning the method is not updated and the reward is the extrinsic n-step reward.

Pixels: the pipeline augments and encodes the batch once per gradient step (URLB aug_and_encode), hands the
methods the 39200-D features, and steps the encoder with the gradient of `method.encoder_loss`.

Skills: `sample_skill(key) -> [skill_dim]`; the pipeline draws one at each episode start and, when
`skill_every > 0`, every `skill_every` agent steps (global step % skill_every == 0), in both phases unless
`finetune_skill_every` says otherwise. Skill-free methods have skill_dim 0.
"""
from __future__ import annotations

import dataclasses
import inspect
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from urlb_jax.types import Array, Batch, Metrics, PRNGKey

MethodState = Any


def no_skill(key: PRNGKey) -> Array:
    del key
    return jnp.zeros((0,), jnp.float32)


def no_update(mstate: MethodState, batch: Batch, key: PRNGKey) -> tuple[MethodState, Metrics]:
    del batch, key
    return mstate, {}


class EncoderView(NamedTuple):
    """The shared pixel encoder as a method sees it (pixels only)."""

    params: Any
    apply: Callable[[Any, Array], Array]  # (params, uint8 obs [B, C, H, W]) -> features [B, D]
    init: Callable[[PRNGKey], Any]  # a fresh, independent encoder's params


class Method(NamedTuple):
    name: str
    init: Callable[[PRNGKey], MethodState]
    update: Callable[[MethodState, Batch, PRNGKey], tuple[MethodState, Metrics]]
    reward: Callable[[MethodState, Batch, PRNGKey], tuple[MethodState, Array]]
    skill_dim: int = 0
    sample_skill: Callable[[PRNGKey], Array] = no_skill
    skill_every: int = 0  # pre-training resample period in agent steps (DIAYN 50, APS 5); 0: per episode
    finetune_skill_every: int = 0  # same in fine-tuning (DIAYN keeps 50: a URLB quirk)
    # Fine-tuning tries each one-hot skill for an episode, then keeps the best (urlb_jax/skill_trials.py):
    # the fix of DIAYN's and SMM's random fine-tuning skills. Needs finetune_skill_every = 0.
    finetune_best_skill: bool = False
    critic_dim: int = 1  # APS: sf_dim; the critic outputs psi and Q = <psi, skill>
    transfer_full_critic: bool = False  # ProtoRL's init_from copies the whole critic, others the trunk
    # APS fine-tuning: (mstate, obs [N, D], extrinsic reward [N], key) -> skill; None for other methods.
    regress_skill: Callable[[MethodState, Array, Array, PRNGKey], Array] | None = None
    # Which method state the fine-tune starts from: (pretrained, fresh) -> state. Default: pretrained.
    finetune_state: Callable[[MethodState, MethodState], MethodState] = lambda pre, fresh: pre
    # Pixels: the aux loss whose optimiser step also steps URLB's encoder_opt, as a function of the batch's
    # obs / next_obs *features* (with URLB's detaches inside); the pipeline differentiates it through the
    # conv encoder. (mstate, batch, key) -> scalar, the key the same as update's. None: the method cannot
    # train a pixel encoder (then it runs from states only).
    encoder_loss: Callable[[MethodState, Batch, PRNGKey], Array] | None = None
    # Pixels, for methods that update *before* the batch is encoded for the critic (URLB rnd.py, proto.py):
    # pixel_update(mstate, raw, aug, key, encoder) -> (mstate, metrics, encoder params after the method's own
    # optimiser, grads for one encoder_opt step or None); pixel_reward(mstate, raw, aug, key, encoder) ->
    # (mstate, [B] reward) with the updated encoder. raw / aug: the uint8 batch before / after the pipeline's
    # random shift. pixel_init(mstate, encoder, key) -> mstate adds what needs the encoder (target copies,
    # optimiser states over the encoder's parameters).
    pixel_update: Callable[..., tuple[MethodState, Metrics, Any, Any]] | None = None
    pixel_reward: Callable[..., tuple[MethodState, Array]] | None = None
    pixel_init: Callable[[MethodState, EncoderView, PRNGKey], MethodState] | None = None


# name -> factory(obs_dim, action_dim, **hyperparameters) -> Method
METHODS: dict[str, Callable[..., Method]] = {}
# name -> the frozen config dataclass a `**hparams` factory builds with make_config (its fields are the
# method's hyperparameters); factories with explicit keyword arguments need none
METHOD_CONFIGS: dict[str, type] = {}


def register(name: str, config: type | None = None):
    """`@register("icm", ICMConfig)`; a factory whose hyperparameters are its keyword arguments needs no config."""
    def deco(factory):
        METHODS[name] = factory
        if config is not None:
            METHOD_CONFIGS[name] = config
        return factory

    return deco


def method_hparam_names(name: str) -> tuple[str, ...] | None:
    """The hyperparameters a registered method accepts; None when its factory takes `**hparams` without a
    registered config, so they cannot be known before it is called."""
    import agents.methods  # noqa: F401  (fills METHODS)

    if name in METHOD_CONFIGS:
        return tuple(sorted(f.name for f in dataclasses.fields(METHOD_CONFIGS[name])))
    params = list(inspect.signature(METHODS[name]).parameters.values())[2:]  # after obs_dim, action_dim
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return tuple(sorted(p.name for p in params))


def make_config(cls, hparams: dict):
    """cls(**hparams) for a frozen config dataclass; an unknown key raises ValueError listing the valid ones."""
    valid = sorted(f.name for f in dataclasses.fields(cls))
    unknown = sorted(set(hparams) - set(valid))
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {unknown} for {cls.__name__}; valid: {', '.join(valid)}")
    return cls(**hparams)


def make_method(name: str, obs_dim: int, action_dim: int, **hparams) -> Method:
    """Build a registered method; unknown names list the valid ones."""
    import agents.methods  # noqa: F401  (fills METHODS)

    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(sorted(METHODS))}")
    valid = method_hparam_names(name)
    unknown = [] if valid is None else sorted(set(hparams) - set(valid))
    if unknown:
        accepts = f"valid: {', '.join(valid)}" if valid else "it takes no hyperparameters"
        raise ValueError(f"unknown hyperparameter(s) {unknown} for method {name!r}; {accepts}")
    return METHODS[name](obs_dim, action_dim, **hparams)


@register("none")
def make_none(obs_dim: int, action_dim: int) -> Method:
    """No intrinsic reward: the extrinsic reward is used even in 'pre-training' (from-scratch DDPG)."""
    del obs_dim, action_dim
    return Method(name="none", init=lambda key: {}, update=no_update,
                  reward=lambda mstate, batch, key: (mstate, batch.reward))


