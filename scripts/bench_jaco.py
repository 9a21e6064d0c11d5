"""CPU/GPU step time of the MJX jaco env: ms per control step (20 substeps), jit(vmap(step)), batch B.

    XLA_FLAGS=--xla_cpu_use_fusion_emitters=false python scripts/bench_jaco.py --settings fast dmc --batch 16 1
"""
import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
import envs  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--settings", nargs="+", default=["dmc", "fast"])
    p.add_argument("--batch", nargs="+", type=int, default=[1, 16])
    p.add_argument("--steps", type=int, default=10)
    args = p.parse_args()
    for settings in args.settings:
        env = envs.make("jaco_reach_top_left", settings=settings)
        for b in args.batch:
            # One compiled function per (settings, B): reset + `steps` control steps in a scan. A reset is a
            # single mj_forward, < 5% of one control step (20 substeps), so this is ~ the step time.
            def rollout(keys, task_ids, actions):
                state = jax.vmap(env.reset)(keys, task_ids)
                state, _ = jax.lax.scan(lambda s, a: (jax.vmap(env.step)(s, a), None), state, actions)
                return state.obs

            f = jax.jit(rollout)
            keys = jax.random.split(jax.random.key(0), b)
            task_ids = jnp.arange(b) % 4
            actions = jax.random.uniform(jax.random.key(1), (args.steps, b, env.action_size), minval=-1, maxval=1)
            t0 = time.time()
            jax.block_until_ready(f(keys, task_ids, actions))
            compile_s = time.time() - t0
            t0 = time.time()
            jax.block_until_ready(f(keys, task_ids, actions))
            ms = (time.time() - t0) / args.steps * 1e3
            print(f"{settings} B={b}: {ms:.1f} ms/control step ({b / ms * 1e3:.0f} env-steps/s), "
                  f"first call {compile_s:.0f} s", flush=True)

if __name__ == "__main__":
    main()
