"""URLB's pixel observations: dm_control's pixels wrapper + FrameStack(3) over an `Env` (SPEC §2, §3).

`PixelEnv(env)` renders the domain's URLB camera at 84x84 with envs/render.py once per agent step, after the
wrapped env's action-repeat loop, and at reset. The observation is the last 3 frames, HWC -> CHW, stacked
oldest -> newest along channels: (9, 84, 84) uint8; at reset the first frame is repeated 3 times. The stack
itself is the carried state (`state.obs`); the wrapped env's state vector travels in `state.info["state_obs"]`
so the inner `step` sees the state it produced. Action repeat (2 for URLB pixels) is the wrapped env's option.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import Env, EnvState
from envs.render import make_renderer

Array = jax.Array

CAMERAS = {"walker": 0, "quadruped": 2, "jaco": "front_close"}  # SPEC §2
FRAME_STACK = 3
SIZE = 84


class PixelEnv:
    """An `Env` with frame-stacked camera observations; same reset / step / reset_from API."""

    def __init__(self, env: Env, camera: str | int | None = None, height: int = SIZE, width: int = SIZE,
                 frame_stack: int = FRAME_STACK, **render_options):
        self.env = env
        self.camera = CAMERAS[env.domain] if camera is None else camera
        self.frame_stack = frame_stack
        self.renderer = make_renderer(env.mj_model, self.camera, height, width, **render_options)
        self.obs_type = "pixels"
        self.observation_shape = (3 * frame_stack, height, width)
        self.observation_size = 3 * frame_stack * height * width

    def __getattr__(self, name):  # name, domain, task, action_size, episode_length, mjx_model, ...
        return getattr(self.env, name)

    def __repr__(self):
        return f"PixelEnv({self.env!r}, camera={self.camera!r})"

    def render(self, data) -> Array:
        """One frame, CHW uint8 [3, H, W]."""
        return jnp.transpose(self.renderer(self.env.mjx_model, data), (2, 0, 1))

    def _wrap_reset(self, state: EnvState) -> EnvState:
        frame = self.render(state.data)
        info = {**state.info, "state_obs": state.obs}
        return state.replace(obs=jnp.tile(frame, (self.frame_stack, 1, 1)), info=info)

    def reset_from(self, qpos, qvel, act=None, task_id=None, key=None) -> EnvState:
        return self._wrap_reset(self.env.reset_from(qpos, qvel, act, task_id=task_id, key=key))

    def reset(self, key: Array, task_id=None) -> EnvState:
        return self._wrap_reset(self.env.reset(key, task_id))

    def step(self, state: EnvState, action: Array) -> EnvState:
        info = dict(state.info)
        inner = self.env.step(state.replace(obs=info.pop("state_obs"), info=info), action)
        frame = self.render(inner.data)
        stack = jnp.concatenate([state.obs[3:], frame], 0)  # drop the oldest frame
        return inner.replace(obs=stack, info={**inner.info, "state_obs": inner.obs})


def make_pixel_env(env: Env, **options) -> PixelEnv:
    """`envs.make(task, obs_type="pixels", action_repeat=2)` is meant to return this."""
    return PixelEnv(env, **options)
