"""Scaling of pipeline frames/s over devices: the seed batch sharded over the first k devices.

  python scripts/benchmark_scaling.py --devices 1 2 4 8 --seeds-per-device 10          # weak scaling
  python scripts/benchmark_scaling.py --devices 1 2 4 8 --total-seeds 16               # strong scaling
  XLA_FLAGS=--xla_force_host_platform_device_count=4 python scripts/benchmark_scaling.py \
      --devices 1 2 4 --seeds-per-device 1 --hidden-dim 32 --batch-size 32 --num-envs 2  # CPU check

For each k, the learner batch is laid out by urlb_jax.distributed.Layout over jax.devices()[:k] exactly
as the drivers do (padding a total that k does not divide), one pre-training chunk of E*L frames is
compiled and run (the first episode: no updates yet), then `--timed-chunks` chunks with E/2 updates per
vector step are timed. frames/s counts real seeds only. The compiled chunk is checked for collectives
(there should be none: learners are independent). Prints a markdown table (and writes it to --out).
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from agents.ddpg import DDPGConfig  # noqa: E402
from urlb_jax import distributed  # noqa: E402
from urlb_jax.config import PipelineConfig  # noqa: E402
from urlb_jax.pipeline import Pipeline, seed_keys  # noqa: E402

COLLECTIVES = re.compile(r"\b(all-reduce|all-gather|all-to-all|collective-permute|reduce-scatter)\b")


def bench(k, num_seeds, a):
    episode = {"walker": 1000, "quadruped": 1000, "jaco": 250}[a.domain]
    chunk = a.num_envs * episode
    total = 2_000_000 // chunk * chunk
    cfg = PipelineConfig(
        domain=a.domain, method=a.method, num_seeds=num_seeds, num_envs=a.num_envs,
        physics=a.physics, pretrain_frames=total, pretrain_chunk_frames=chunk, snapshots=(total,),
        ddpg=DDPGConfig(hidden_dim=a.hidden_dim, batch_size=a.batch_size),
        method_hparams=(("hidden_dim", a.hidden_dim),) if a.method != "none" else (),
    )
    layout = distributed.Layout.create(num_seeds, devices=jax.devices()[:k], log=False)
    pipe = Pipeline(cfg)
    t = time.perf_counter()
    ls = jax.jit(jax.vmap(pipe.init_pretrain))(layout.place(seed_keys(cfg)))
    jax.block_until_ready(ls)
    t_init = time.perf_counter() - t
    fn = jax.jit(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), donate_argnums=0)
    hlo = fn.lower(ls, jnp.int32(0)).compile().as_text()
    n_coll = len(COLLECTIVES.findall(hlo))
    t = time.perf_counter()
    ls, m = fn(ls, jnp.int32(0))
    jax.block_until_ready(m)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    for c in range(1, 1 + a.timed_chunks):
        ls, m = fn(ls, jnp.int32(c))
    jax.block_until_ready(m)
    dt = (time.perf_counter() - t) / a.timed_chunks
    fps = chunk * num_seeds / dt
    return dict(devices=k, seeds=num_seeds, padded=layout.num_padded, init_s=t_init,
                first_chunk_s=t_first, chunk_s=dt, fps=fps, collectives=n_coll,
                updates=float(layout.host(m)["num_updates"].mean()))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--devices", nargs="+", type=int, default=[1, 2, 4, 8])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seeds-per-device", type=int, default=10)
    g.add_argument("--total-seeds", type=int, default=None)
    p.add_argument("--domain", default="walker")
    p.add_argument("--method", default="icm")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--timed-chunks", type=int, default=1)
    p.add_argument("--hidden-dim", type=int, default=1024)
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--physics", default="fast")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    have = jax.device_count()
    rows = []
    for k in a.devices:
        if k > have:
            print(f"skipping {k} devices: only {have} available", flush=True)
            continue
        seeds = a.total_seeds or a.seeds_per_device * k
        r = bench(k, seeds, a)
        print(r, flush=True)
        rows.append(r)
    base = rows[0]["fps"] / rows[0]["devices"] if rows else 1.0
    lines = [f"device: {jax.devices()[0].device_kind} x{have}; {a.domain}/{a.method}; E={a.num_envs}; "
             f"hidden {a.hidden_dim}, batch {a.batch_size}; physics {a.physics}", "",
             "| devices | seeds (padded) | chunk s | frames/s | speed-up | efficiency | collectives |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        speed = r["fps"] / rows[0]["fps"]
        eff = r["fps"] / (base * r["devices"])
        lines.append(f"| {r['devices']} | {r['seeds']} ({r['padded']}) | {r['chunk_s']:.1f} | "
                     f"{r['fps']:,.0f} | {speed:.2f}x | {eff:.0%} | {r['collectives']} |")
    text = "\n".join(lines)
    tables.emit(text, a.out)


if __name__ == "__main__":
    main()
