"""MJX walker lying still vs moving ("fast" physics: Newton at most 8 iterations, line search 5; B = 8 envs): the
CPU time of a batched control step (10 substeps), then the Newton loop's iteration count per substep.

MJX's solver keeps its iteration count in a local context (not in Data), so the second part wraps the solver
module's jax.lax.while_loop to pass the final count to the host through jax.debug.callback (after the timing, which
runs unwrapped). A one-off measurement (BENCHMARKS.md, seventy-seventh session); from the repository root:
PYTHONPATH=. python docs/benchmarks_raw/2026-12-25/cpu/walker_lying_vs_moving.py
"""
import time
import types

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import solver

import envs
from envs.base import batch_reset

env = envs.make("walker_walk")
m = env.mjx_model
opt = env.mj_model.opt
B, SUBSTEPS, FRAMES = 8, 10, 300
print("iterations", opt.iterations, "ls", opt.ls_iterations, "tolerance", opt.tolerance)


def make_rollout():  # a new jit each call, so the counting run retraces through the wrapped solver
    @jax.jit
    def rollout(data, actions):  # data [B], actions [frames, B, nu]
        def frame(d, a):
            def substep(d, _):
                return jax.vmap(lambda di, ai: mjx.step(m, di.replace(ctrl=ai)))(d, a), None
            return jax.lax.scan(substep, d, None, length=SUBSTEPS)[0], None
        return jax.lax.scan(frame, data, actions)[0]
    return rollout


rollout = make_rollout()
state = batch_reset(env, jax.random.PRNGKey(0), B)
zeros = jnp.zeros((FRAMES, B, m.nu))
moving = jax.random.uniform(jax.random.PRNGKey(1), (FRAMES, B, m.nu), minval=-1, maxval=1)
settled = jax.block_until_ready(rollout(state.data, zeros))  # the walker falls, then lies still
cases = (("lying, zero action", zeros), ("random actions from lying", moving))
for name, actions in cases:
    times = []
    for _ in range(5):
        start = time.perf_counter()
        jax.block_until_ready(rollout(settled, actions).qpos)
        times.append(time.perf_counter() - start)
    print(f"{name}: best of 5 {min(times) * 1e3 / FRAMES:.2f} ms per control step ({FRAMES} steps a call)")

RECORDED = []
_while_loop = jax.lax.while_loop


def recording_while_loop(cond, body, init):
    out = _while_loop(cond, body, init)
    if hasattr(out, "solver_niter"):  # the Newton loop's context
        jax.debug.callback(lambda n: RECORDED.append(np.asarray(n)), out.solver_niter)
    return out


lax_proxy = types.SimpleNamespace(**{k: getattr(jax.lax, k) for k in dir(jax.lax) if not k.startswith("__")})
lax_proxy.while_loop = recording_while_loop
jax_proxy = types.SimpleNamespace(**{k: getattr(jax, k) for k in dir(jax) if not k.startswith("__")})
jax_proxy.lax = lax_proxy
solver.jax = jax_proxy  # only the solver module sees the wrapper
counting_rollout = make_rollout()
for name, actions in cases:
    RECORDED.clear()
    jax.block_until_ready(counting_rollout(settled, actions[:100]).qpos)
    jax.effects_barrier()
    n = np.stack(RECORDED).reshape(-1, B)  # [100 * SUBSTEPS, B]: under vmap the callback runs once a lane
    print(f"{name}: substeps {n.shape[0]}, Newton iterations per env mean {n.mean():.2f}, "
          f"max over the {B} envs (the vmapped loop's trip count) mean {n.max(axis=1).mean():.2f}, "
          f"share at the cap {np.mean(n.max(axis=1) >= opt.iterations):.2f}")
