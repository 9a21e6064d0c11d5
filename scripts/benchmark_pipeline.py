"""Pipeline throughput: pre-training frames/s with learning, for several seed counts and methods.

  python scripts/benchmark_pipeline.py --domain walker --seeds 1 10 100 --methods icm
  python scripts/benchmark_pipeline.py --seeds 10 --methods icm disagreement rnd apt proto smm diayn aps
  python scripts/benchmark_pipeline.py --obs-type pixels --methods none --seeds 10 --batch-size 256 --replay-capacity 100000

Each configuration compiles one pre-training chunk of E*L frames (one episode per env), runs it once
(compile + the first episode, which has no updates because no episode has finished yet), then times
`--timed-chunks` further chunks, during which E/2 updates run every vector step. frames/s counts the
frames of all seeds. The 2M-frame wall time is an extrapolation of the steady state, labelled as such.
Prints a markdown table last (and writes it to --out).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from agents.ddpg import DDPGConfig  # noqa: E402
from urlb_jax.config import PipelineConfig  # noqa: E402
from urlb_jax.pipeline import Pipeline, seed_keys  # noqa: E402


def bench(domain, method, num_seeds, num_envs, timed_chunks, hidden, batch, precision, physics,
          obs_type="states", replay_capacity=1_000_000):
    episode = {"walker": 1000, "quadruped": 1000, "jaco": 250}[domain]  # frames
    chunk = num_envs * episode
    ar = 2 if obs_type == "pixels" else 1  # URLB pixels: action repeat 2
    cfg = PipelineConfig(
        domain=domain, method=method, num_seeds=num_seeds, num_envs=num_envs, physics=physics,
        obs_type=obs_type, action_repeat=ar, replay_capacity=replay_capacity,
        pretrain_frames=2_000_000 // chunk * chunk, pretrain_chunk_frames=chunk,
        snapshots=(2_000_000 // chunk * chunk,), finetune_frames=chunk, eval_every_frames=chunk,
        ddpg=DDPGConfig(hidden_dim=hidden, batch_size=batch, matmul_precision=precision, action_repeat=ar),
    )
    pipe = Pipeline(cfg)
    t = time.perf_counter()
    ls = jax.jit(jax.vmap(pipe.init_pretrain))(seed_keys(cfg))
    jax.block_until_ready(ls)
    t_init = time.perf_counter() - t
    print(f"  {method} seeds={num_seeds} E={num_envs}: init+compile {t_init:.1f}s", flush=True)
    fn = jax.jit(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), donate_argnums=0)
    t = time.perf_counter()
    ls, m = fn(ls, jnp.int32(0))
    jax.block_until_ready(m)
    t_first = time.perf_counter() - t
    print(f"  first chunk (compile + {chunk} frames/seed, no updates yet) {t_first:.1f}s", flush=True)
    t = time.perf_counter()
    for c in range(1, 1 + timed_chunks):
        ls, m = fn(ls, jnp.int32(c))
    jax.block_until_ready(m)
    dt = (time.perf_counter() - t) / timed_chunks
    fps = chunk * num_seeds / dt
    return dict(domain=domain, method=method, seeds=num_seeds, envs=num_envs, init_s=t_init,
                first_chunk_s=t_first, chunk_s=dt, fps=fps, fps_per_seed=fps / num_seeds,
                updates=float(jnp.mean(m["num_updates"])), wall_2m_h=2_000_000 / (fps / num_seeds) / 3600)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="walker")
    p.add_argument("--methods", nargs="+", default=["icm"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 10, 100])
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--timed-chunks", type=int, default=1)
    p.add_argument("--hidden-dim", type=int, default=1024)
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--precision", default="default")
    p.add_argument("--physics", default="fast")
    p.add_argument("--obs-type", default="states", choices=["states", "pixels"],
                   help="pixels: action repeat 2; pass --batch-size 256 for the paper's pixel batch")
    p.add_argument("--replay-capacity", type=int, default=1_000_000,
                   help="transitions per seed (pixels: ~21 KB each, so lower it for many seeds)")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    rows = []
    for method in a.methods:
        for s in a.seeds:
            r = bench(a.domain, method, s, a.num_envs, a.timed_chunks, a.hidden_dim, a.batch_size,
                      a.precision, a.physics, a.obs_type, a.replay_capacity)
            print(r, flush=True)
            rows.append(r)
    lines = [f"device: {jax.devices()[0].device_kind}; {a.obs_type}; physics {a.physics}; E={a.num_envs}; "
             f"hidden {a.hidden_dim}; batch {a.batch_size}; precision {a.precision}",
             "", "| domain | method | seeds | init+compile s | first chunk (compile) s | steady chunk s | "
             "frames/s (all seeds) | frames/s per seed | updates/chunk | 2M frames wall h (extrapolated) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['domain']} | {r['method']} | {r['seeds']} | {r['init_s']:.1f} | "
                     f"{r['first_chunk_s']:.1f} | {r['chunk_s']:.2f} | {r['fps']:.0f} | "
                     f"{r['fps_per_seed']:.0f} | {r['updates']:.0f} | {r['wall_2m_h']:.2f} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        with open(a.out, "w") as f:
            f.write(table + "\n")


if __name__ == "__main__":
    main()
