"""DrQ-v2's pixel pieces (url_benchmark agent/ddpg.py Encoder, RandomShiftsAug; SPEC §4.2, §4.4).

- `ConvEncoder`: x / 255 - 0.5, Conv(9 -> 32, 3x3, stride 2) -> ReLU -> 3 x [Conv(32 -> 32, 3x3) -> ReLU], no
  padding (84 -> 41 -> 39 -> 37 -> 35), flattened in C, H, W order: repr_dim = 32 * 35 * 35 = 39200. Convs use
  URLB's weight_init (orthogonal, gain sqrt(2), zero bias).
- `random_shift`: replicate-pad by 4 and crop back at an integer offset in {0..8}^2, drawn per sample and per
  axis, the same offset for all channels. URLB does this with a bilinear grid_sample whose sampling points fall
  exactly on pixel centres, i.e. an integer crop, so we crop directly (and keep uint8).
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from jax.custom_batching import custom_vmap

from urlb_jax.types import Array, Params, PRNGKey

conv_init = nn.initializers.orthogonal(math.sqrt(2.0))  # utils.weight_init: gain('relu')
CONV_IMPLS = ("auto", "lax", "lax_map", "patches")
CONV_DTYPES = ("float32", "bfloat16")


def check_conv_options(impl: str, dtype: str) -> None:
    """A clear error for an unknown conv implementation or dtype (DDPGConfig.conv_impl / conv_dtype)."""
    if impl not in CONV_IMPLS:
        raise ValueError(f"conv_impl {impl!r}: choose one of {CONV_IMPLS}")
    if dtype not in CONV_DTYPES:
        raise ValueError(f"conv_dtype {dtype!r}: choose one of {CONV_DTYPES}")


def resolve_conv_impl(impl: str, backend: str) -> str:
    """The conv form `impl` runs as on `backend` (jax.default_backend()): "auto" is "patches" on CPU, "lax_map"
    elsewhere; the others are themselves.

    Why: on XLA:CPU lax.conv's gradient inside a scan is ~25x slower than the patch form (`_conv_patches`). On an
    H200 (docs/BENCHMARKS.md, seventy-eighth session) DrQ-v2's gradient step with lax_map took 3.41-3.43 ms at one
    seed against lax's 3.39, and 41.98 ms at 10 vmapped seeds against lax's 68.29 (the same call); at 3 / 5 seeds
    13.03 / 21.46 ms, where lax took 22.74 / 35.30 on another H200 (fifty-eighth session): level alone, ~1.6x or more
    faster in a seed batch. The pixel scores in docs/RESULTS.md ran with lax (their
    stages name it); either form gives the same values up to float rounding (tests/test_pixels_agent.py)."""
    if impl != "auto":
        return impl
    return "patches" if backend == "cpu" else "lax_map"


def _conv_patches(x: Array, kernel: Array, stride: int) -> Array:
    """A VALID 3x3 conv as patch extraction + one matmul (x [B, H, W, C], kernel [3, 3, C, O], NHWC).

    Why: on XLA:CPU the gradient of lax.conv inside a loop body (our whole pipeline is a lax.scan) ran ~25x
    slower than outside one (encoder grad, batch 8: 33 ms alone, 890 ms per step inside a scan); this form
    ran 108 ms per step inside the scan. Accelerators keep lax.conv (cuDNN)."""
    patches = jax.lax.conv_general_dilated_patches(
        x, (3, 3), (stride, stride), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))  # features (C, kh, kw)
    return jnp.matmul(patches, jnp.transpose(kernel, (2, 0, 1, 3)).reshape(-1, kernel.shape[-1]),
                      preferred_element_type=jnp.float32)


def _conv_lax(x: Array, kernel: Array, stride: int) -> Array:
    """A VALID 3x3 conv by lax.conv (cuDNN on GPUs), NHWC / HWIO, float32 accumulation."""
    return jax.lax.conv_general_dilated(x, kernel, (stride, stride), "VALID",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"),
                                        preferred_element_type=jnp.float32)


def _one_call_per_member(fn):
    """`fn` with a vmap rule that runs it once per batch member (lax.map), unbatched args broadcast."""
    f = custom_vmap(fn)

    @f.def_vmap
    def rule(axis_size, in_batched, *args):
        args = [a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
                for a, batched in zip(args, in_batched)]
        out = jax.lax.map(lambda member_args: f(*member_args), tuple(args))
        return out, jax.tree.map(lambda _: True, out)

    return f


@functools.cache
def _conv_lax_map(stride: int):
    """lax.conv whose vmap (over seeds, or seed x task) runs one ungrouped conv per member, forward and backward.

    Why: vmapping lax.conv over its kernel makes XLA a grouped conv (feature_group_count = seeds). On an H100 a
    DrQ-v2 gradient step vmapped over 10 seeds took 81.8 ms against 3.79 ms for one seed (2.2x more per seed;
    docs/BENCHMARKS.md, seventy-fifth session), and a pixel update is mostly convs. Each member's conv here is the
    one-seed program's conv, so values match it. On an H200 the 10-seed step took 41.98 ms against lax's 68.29
    (level at one seed; seventy-eighth session), so "auto" picks it off CPU (`resolve_conv_impl`)."""
    forward = _one_call_per_member(lambda x, kernel: _conv_lax(x, kernel, stride))
    backward = _one_call_per_member(
        lambda x, kernel, g: jax.vjp(lambda x, kernel: _conv_lax(x, kernel, stride), x, kernel)[1](g))

    @jax.custom_vjp
    def conv(x, kernel):
        return forward(x, kernel)

    conv.defvjp(lambda x, kernel: (forward(x, kernel), (x, kernel)), lambda res, g: backward(*res, g))
    return conv


class Conv3x3(nn.Module):
    """nn.Conv(features, (3, 3), stride, VALID) with the same parameters (kernel [3, 3, C, O], bias [O])."""

    features: int
    stride: int
    # "lax", "lax_map" (lax, one conv per vmapped seed), "patches"; "auto": patches on CPU, else lax_map
    impl: str = "auto"
    # "bfloat16": inputs and kernel rounded to bfloat16, products summed in float32 (an opt-in speed option;
    # URLB's torch convs run in float32, or TF32 on GPUs that have it). Parameters stay float32.
    dtype: str = "float32"

    @nn.compact
    def __call__(self, x: Array) -> Array:
        kernel = self.param("kernel", conv_init, (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        if self.dtype == "bfloat16":
            x, kernel = x.astype(jnp.bfloat16), kernel.astype(jnp.bfloat16)
        impl = resolve_conv_impl(self.impl, jax.default_backend())
        if impl == "patches":
            y = _conv_patches(x, kernel, self.stride)
        elif impl == "lax_map":
            y = _conv_lax_map(self.stride)(x, kernel)
        else:
            y = _conv_lax(x, kernel, self.stride)
        return y + bias


class ConvEncoder(nn.Module):
    """uint8 (or float) obs [..., C, H, W] -> features [..., 32 * h * w] (39200 for 84x84)."""

    num_filters: int = 32
    impl: str = "auto"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: Array) -> Array:
        lead = obs.shape[:-3]
        x = obs.reshape((-1, *obs.shape[-3:])).astype(jnp.float32) / 255.0 - 0.5
        x = jnp.transpose(x, (0, 2, 3, 1))  # NCHW -> NHWC
        for i, stride in enumerate((2, 1, 1, 1)):
            x = nn.relu(Conv3x3(self.num_filters, stride, self.impl, self.dtype, name=f"conv{i}")(x))
        x = jnp.transpose(x, (0, 3, 1, 2))  # back to C, H, W so the flattening order is torch's
        return x.reshape((*lead, -1))


def repr_dim(obs_shape, num_filters: int = 32) -> int:
    """Feature size of `ConvEncoder` for obs [C, H, W] (39200 for 84x84)."""
    _, h, w = obs_shape
    size = lambda n: ((n - 3) // 2 + 1) - 6  # noqa: E731 (stride-2 conv, then three 3x3 convs)
    return num_filters * size(h) * size(w)


def random_shift(key: PRNGKey, obs: Array, pad: int = 4) -> Array:
    """RandomShiftsAug(pad): obs [B, C, H, W] -> [B, C, H, W], each sample shifted by its own integer offset."""
    B, C, H, W = obs.shape
    padded = jnp.pad(obs, ((0, 0), (0, 0), (pad, pad), (pad, pad)), mode="edge")  # replicate
    offsets = jax.random.randint(key, (B, 2), 0, 2 * pad + 1)  # (dx, dy): x shifts columns, y rows

    def crop(img, off):
        return jax.lax.dynamic_slice(img, (0, off[1], off[0]), (C, H, W))

    return jax.vmap(crop)(padded, offsets)


class EncoderState(NamedTuple):
    """The pixel encoder's parameters and its Adam state (URLB `encoder_opt`). Empty for states."""

    params: Params
    opt_state: optax.OptState


def make_encoder(obs_shape, lr: float = 1e-4, impl: str = "auto", dtype: str = "float32"):
    """(init(key) -> EncoderState, apply(params, obs) -> features, adam step(state, grads) -> state).

    impl, dtype: the convs' implementation and compute dtype (CONV_IMPLS, CONV_DTYPES; `Conv3x3`)."""
    check_conv_options(impl, dtype)
    net = ConvEncoder(impl=impl, dtype=dtype)
    tx = optax.adam(lr, b1=0.9, b2=0.999, eps=1e-8)

    def init(key: PRNGKey) -> EncoderState:
        params = net.init(key, jnp.zeros((1, *obs_shape), jnp.uint8))["params"]
        return EncoderState(params, tx.init(params))

    def apply(params: Params, obs: Array) -> Array:
        return net.apply({"params": params}, obs)

    def step(state: EncoderState, grads: Params) -> EncoderState:
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        return EncoderState(optax.apply_updates(state.params, updates), opt_state)

    return init, apply, step
