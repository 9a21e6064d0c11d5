"""Newton iterations per physics substep of MJX walker ("fast": 8 / ls 5), lying still vs moving, B = 8 envs.

MJX's solver keeps its iteration count in a local context (not in Data); this wraps the solver module's
jax.lax.while_loop to pass the final count to the host through jax.debug.callback. A one-off measurement
(BENCHMARKS.md, seventy-seventh session): run from the repository root with PYTHONPATH=.
"""
import types

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import solver

import envs
from envs.base import batch_reset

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

env = envs.make("walker_walk")
m = env.mjx_model
B, SUBSTEPS, FRAMES = 8, 10, 100
opt = env.mj_model.opt
print("iterations", opt.iterations, "ls", opt.ls_iterations, "tolerance", opt.tolerance)


@jax.jit
def rollout(data, actions):  # data [B], actions [frames, B, nu]
    def frame(d, a):
        def substep(d, _):
            return jax.vmap(lambda di, ai: mjx.step(m, di.replace(ctrl=ai)))(d, a), None
        return jax.lax.scan(substep, d, None, length=SUBSTEPS)[0], None
    return jax.lax.scan(frame, data, actions)[0]


state = batch_reset(env, jax.random.PRNGKey(0), B)
settled = jax.block_until_ready(rollout(state.data, jnp.zeros((300, B, m.nu))))  # falls, then lies still
moving = jax.random.uniform(jax.random.PRNGKey(1), (FRAMES, B, m.nu), minval=-1, maxval=1)
for name, actions in (("lying, zero action", jnp.zeros((FRAMES, B, m.nu))), ("random actions from lying", moving)):
    RECORDED.clear()
    jax.block_until_ready(rollout(settled, actions).qpos)
    jax.effects_barrier()
    n = np.stack(RECORDED).reshape(-1, B)  # [FRAMES * SUBSTEPS, B]: under vmap the callback runs once a lane
    print(f"{name}: substeps {n.shape[0]}, Newton iterations per env mean {n.mean():.2f}, "
          f"max over the 8 envs (the vmapped loop's trip count) mean {n.max(axis=1).mean():.2f}, "
          f"share at the cap {np.mean(n.max(axis=1) >= opt.iterations):.2f}")
