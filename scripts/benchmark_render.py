"""Renderer throughput: frames/s of jit(vmap(render)) per domain and batch size (URLB camera, 84x84).

    python scripts/benchmark_render.py                                  # walker, quadruped, jaco; B = 1, 64, 1024
    python scripts/benchmark_render.py --domains walker --batches 1 64 --no-shadows

States come from the env's own reset distribution (vmapped), rendering only is timed (after compilation,
median of --repeats timed calls, block_until_ready).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco.mjx as mjx  # noqa: E402
import numpy as np  # noqa: E402

from envs import registry  # noqa: E402
from envs.pixels import CAMERAS  # noqa: E402
from envs.render import make_renderer  # noqa: E402


def posed_data(env, key, batch: int):
    """`batch` mjx.Data at reset poses with only what the renderer reads (kinematics, subtree com, cameras).

    A full reset also runs collision detection and the constraint solver, whose GPU compile alone took ~7 min
    for jaco (docs/BENCHMARKS.md); the frames do not depend on it."""
    m = env.mjx_model

    def one(k):
        qpos, _, _ = env.spec.init_physics(k, jnp.int32(env.task_id))
        d = mjx.make_data(m).replace(qpos=qpos)
        return mjx.camlight(m, mjx.com_pos(m, mjx.kinematics(m, d)))

    return jax.jit(jax.vmap(one))(jax.random.split(key, batch))  # one compile, not op by op


def bench(domain: str, batches, repeats: int, on_row=None, **options):
    env = registry.make(registry.PRIMAL_TASKS[domain])
    render = make_renderer(env.mj_model, CAMERAS[domain], 84, 84, **options)
    fn = jax.jit(jax.vmap(lambda d: render(env.mjx_model, d)))
    rows = []
    for b in batches:
        data = posed_data(env, jax.random.key(0), b)
        t0 = time.perf_counter()
        compiled = fn.lower(data).compile()
        compiled(data).block_until_ready()
        compile_s = time.perf_counter() - t0
        temp_mb = tables.xla_temp_mb(compiled)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            compiled(data).block_until_ready()
            times.append(time.perf_counter() - t0)
        t = float(np.median(times))
        print(f"{domain:10s} B={b:5d}  {t * 1e3:9.2f} ms/batch  {b / t:10.0f} frames/s  "
              f"(compile {compile_s:.1f} s, XLA temp {temp_mb:.0f} MB, {len(render.scene.geoms)} geoms, "
              f"{jax.devices()[0].platform})", flush=True)
        rows.append(f"| {domain} | {b} | {compile_s:.1f} | {t * 1e3:.2f} | {b / t:,.0f} | {temp_mb:,.0f} |")
        if on_row:
            on_row(rows)
    return rows


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--domains", nargs="+", default=["walker", "quadruped", "jaco"])
    p.add_argument("--batches", nargs="+", type=int, default=[1, 64, 1024])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-shadows", action="store_true")
    p.add_argument("--reflections", action="store_true",
                   help="also trace floor reflections (off in the pixel env, envs/pixels.py; on before 2026-12-15)")
    p.add_argument("--out", default=None, help="also write the markdown table to this file")
    a = p.parse_args()
    lines = [f"device: {jax.devices()[0].device_kind}; 84x84; shadows {not a.no_shadows}; "
             f"reflections {a.reflections}", "",
             "| domain | batch | compile s | ms/batch | frames/s | XLA temp MB |", "|---|---|---|---|---|---|"]
    for domain in a.domains:
        # The table is saved after every row, so a run cut by a time limit keeps the rows it finished.
        save_partial = lambda rows, done=list(lines): tables.save("\n".join(done + rows), a.out)  # noqa: E731
        lines += bench(domain, a.batches, a.repeats, on_row=save_partial, shadows=not a.no_shadows,
                       reflections=a.reflections)
    table = "\n".join(lines)
    tables.emit(table, a.out)


if __name__ == "__main__":
    main()
