"""CPU time of a batched MJX walker control step (B = 8, "fast" physics, 10 substeps), lying still vs moving.

A one-off measurement (BENCHMARKS.md, seventy-seventh session): run from the repository root with PYTHONPATH=.
"""
import time

import jax
import jax.numpy as jnp
from mujoco import mjx

import envs
from envs.base import batch_reset

env = envs.make("walker_walk")
m = env.mjx_model
B, SUBSTEPS, FRAMES = 8, 10, 300


@jax.jit
def rollout(data, actions):  # data [B], actions [FRAMES, B, nu]
    def frame(d, a):
        def substep(d, _):
            return jax.vmap(lambda di, ai: mjx.step(m, di.replace(ctrl=ai)))(d, a), None
        return jax.lax.scan(substep, d, None, length=SUBSTEPS)[0], None
    return jax.lax.scan(frame, data, actions)[0]


state = batch_reset(env, jax.random.PRNGKey(0), B)
zeros = jnp.zeros((FRAMES, B, m.nu))
moving = jax.random.uniform(jax.random.PRNGKey(1), (FRAMES, B, m.nu), minval=-1, maxval=1)
settled = jax.block_until_ready(rollout(state.data, zeros))  # the walker falls and lies still
for name, actions in (("lying, zero action", zeros), ("random actions from lying", moving)):
    times = []
    for _ in range(5):
        start = time.perf_counter()
        jax.block_until_ready(rollout(settled, actions).qpos)
        times.append(time.perf_counter() - start)
    print(f"{name}: best of 5 {min(times) * 1e3 / FRAMES:.2f} ms per control step (B = {B}, {FRAMES} steps a call)")
