"""How much of jaco's MJX compile time is the robot's collision code: XLA compile of one vmapped `mjx.step`
(B=16) with the `fast` model, and with the robot's collision meshes switched off (the Duplo keeps its floor pairs).

    python scripts/jaco_compile_split.py            # 2026-12-16, 2-core CPU: 33.0 s vs 14.8 s (docs/ENVIRONMENTS.md)
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax's first computation (XLA:CPU's deep-chain flag)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from mujoco import mjx  # noqa: E402

from envs import jaco, physics_settings  # noqa: E402


def fast_model():
    opts = physics_settings.options("jaco", "fast")
    mj = jaco.load_dm_control_model(maxhullvert=jaco.MAXHULLVERT)
    return physics_settings.apply_options(jaco.mjx_model_from_dm_control(mj, duplo_contacts=opts.duplo_contacts), opts)


def without_robot_contacts(mj):
    mj = copy.deepcopy(mj)
    for g in jaco.robot_collision_meshes(mj):
        mj.geom_contype[g] = mj.geom_conaffinity[g] = 0
    return mj


def compile_seconds(mj, batch: int) -> float:
    m = mjx.put_model(mj)
    batched = jax.tree.map(lambda x: jnp.stack([x] * batch), mjx.make_data(m))
    lowered = jax.jit(jax.vmap(lambda d: mjx.step(m, d))).lower(batched)
    t0 = time.perf_counter()
    lowered.compile()
    return time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=16)
    a = p.parse_args()
    fast = fast_model()
    print(f"| model | contact pairs | compile s (B={a.batch}, {jax.default_backend()}) |\n|---|---|---|")
    for name, mj in (("fast", fast), ("fast, robot contacts off", without_robot_contacts(fast))):
        print(f"| {name} | {len(jaco.collision_pairs(mj))} | {compile_seconds(mj, a.batch):.1f} |", flush=True)


if __name__ == "__main__":
    main()
