"""CPU/GPU step time of the MJX jaco env: ms per control step (20 substeps), jit(vmap(step)), batch B.

    XLA_FLAGS=--xla_cpu_use_fusion_emitters=false python scripts/bench_jaco.py --settings dmc fast --batch 1 16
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
        step = jax.jit(jax.vmap(env.step))
        for b in args.batch:
            state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), b), jnp.arange(b) % 4)
            a = jax.random.uniform(jax.random.key(1), (b, env.action_size), minval=-1, maxval=1)
            t0 = time.time()
            state = jax.block_until_ready(step(state, a))
            compile_s = time.time() - t0
            t0 = time.time()
            for _ in range(args.steps):
                state = step(state, a)
            jax.block_until_ready(state)
            ms = (time.time() - t0) / args.steps * 1e3
            print(f"{settings} B={b}: {ms:.1f} ms/control step ({b / ms * 1e3:.0f} env-steps/s), "
                  f"first call {compile_s:.0f} s", flush=True)


if __name__ == "__main__":
    main()
