"""Pipeline throughput: pre-training frames/s with learning, for several seed counts and methods.

  python scripts/benchmark_pipeline.py --domain walker --seeds 1 10 100 --methods icm
  python scripts/benchmark_pipeline.py --seeds 10 --methods icm disagreement rnd apt proto smm diayn aps
  python scripts/benchmark_pipeline.py --obs-type pixels --methods none --seeds 1 4 --num-envs 8 --batch-size 256 \
      --replay-capacity 20000 --conv-impl lax patches

Every configuration's init and pre-training chunk (E*L frames, one episode per env) are compiled ahead of time
first, `--compile-workers` at a time; then each configuration runs alone: init, the first chunk (updates only after the
seed frames, and none at all under URLB's replay rule, `sample_running_episodes=False`, since no episode has
finished yet), then `--untimed-chunks` chunks (default 0), then `--timed-chunks` further chunks, during which E/2
updates run every vector step. At E=1 a chunk is one 1,000-frame episode, inside URLB's 4,000 seed frames until the
fifth, so pass `--untimed-chunks 3` to time chunks with updates (the table's updates/chunk says). frames/s counts the
frames of all seeds. The 2M-frame wall time is an extrapolation of the steady state, labelled as such.
Prints a markdown table last (and writes it to --out).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from agents.ddpg import DDPGConfig  # noqa: E402
from agents.encoder import CONV_IMPLS  # noqa: E402
from urlb_jax.config import PipelineConfig  # noqa: E402
from urlb_jax.pipeline import Pipeline, seed_keys  # noqa: E402


def _config(domain, method, num_seeds, num_envs, hidden, batch, precision, physics, obs_type, replay_capacity,
            conv_impl="auto"):
    episode = {"walker": 1000, "quadruped": 1000, "jaco": 250}[domain]  # frames
    chunk = num_envs * episode
    ar = 2 if obs_type == "pixels" else 1  # URLB pixels: action repeat 2
    return PipelineConfig(
        domain=domain, method=method, num_seeds=num_seeds, num_envs=num_envs, physics=physics,
        obs_type=obs_type, action_repeat=ar, replay_capacity=replay_capacity,
        pretrain_frames=2_000_000 // chunk * chunk, pretrain_chunk_frames=chunk,
        snapshots=(2_000_000 // chunk * chunk,), finetune_frames=chunk, eval_every_frames=chunk,
        ddpg=DDPGConfig(hidden_dim=hidden, batch_size=batch, matmul_precision=precision, action_repeat=ar,
                        conv_impl=conv_impl),
    )


def build(cfg):
    """AOT-compile the vmapped init and pre-training chunk of one configuration (no device work yet)."""
    t = time.perf_counter()
    pipe = Pipeline(cfg)
    keys = seed_keys(cfg)
    init = jax.jit(jax.vmap(pipe.init_pretrain)).lower(keys).compile()
    ls_shape = jax.eval_shape(jax.vmap(pipe.init_pretrain), keys)
    chunk = jax.jit(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), donate_argnums=0)
    chunk = chunk.lower(ls_shape, jnp.int32(0)).compile()
    return cfg, keys, init, chunk, time.perf_counter() - t


def measure(built, timed_chunks, untimed_chunks=0):
    cfg, keys, init, chunk_fn, compile_s = built
    chunk = cfg.pretrain_chunk_frames
    t = time.perf_counter()
    ls = jax.block_until_ready(init(keys))
    t_init = time.perf_counter() - t
    # Memory, printed before the chunks run so that a run that runs out of it still says how much it held.
    state_gb = sum(getattr(x, "nbytes", 0) for x in jax.tree.leaves(ls)) / 1e9
    temp_gb = tables.xla_temp_mb(chunk_fn) / 1e3
    print(f"  {cfg.method} seeds={cfg.num_seeds}: learner state {state_gb:.2f} GB (replay included), "
          f"chunk XLA temp {temp_gb:.2f} GB", flush=True)
    t = time.perf_counter()
    ls, m = chunk_fn(ls, jnp.int32(0))
    jax.block_until_ready(m)
    t_first = time.perf_counter() - t
    print(f"  {cfg.method} seeds={cfg.num_seeds} E={cfg.num_envs}: compile {compile_s:.1f}s, init {t_init:.1f}s, "
          f"first chunk ({chunk} frames/seed, updates after the seed frames) {t_first:.1f}s", flush=True)
    for c in range(1, 1 + untimed_chunks):  # e.g. the rest of the seed frames at E=1
        ls, m = chunk_fn(ls, jnp.int32(c))
    jax.block_until_ready(ls)
    t = time.perf_counter()
    for c in range(1 + untimed_chunks, 1 + untimed_chunks + timed_chunks):
        ls, m = chunk_fn(ls, jnp.int32(c))
    jax.block_until_ready(m)
    # --timed-chunks 0 (a short device call): the first chunk alone; the steady-state columns are nan.
    dt = (time.perf_counter() - t) / timed_chunks if timed_chunks else float("nan")
    fps = chunk * cfg.num_seeds / dt
    return dict(domain=cfg.domain, method=cfg.method, conv=cfg.ddpg.conv_impl, seeds=cfg.num_seeds,
                envs=cfg.num_envs, compile_s=compile_s, temp_gb=temp_gb, state_gb=state_gb, init_s=t_init,
                first_chunk_s=t_first, chunk_s=dt, fps=fps,
                fps_per_seed=fps / cfg.num_seeds, updates=float(jnp.mean(m["num_updates"])),
                wall_2m_h=2_000_000 / (fps / cfg.num_seeds) / 3600)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="walker")
    p.add_argument("--methods", nargs="+", default=["icm"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 10, 100])
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--timed-chunks", type=int, default=1,
                   help="steady chunks to time after the first and the untimed ones; 0 times the first chunk alone")
    p.add_argument("--untimed-chunks", type=int, default=0,
                   help="chunks to run untimed between the first and the timed ones")
    p.add_argument("--hidden-dim", type=int, default=1024)
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--precision", default="default")
    p.add_argument("--physics", default="fast")
    p.add_argument("--obs-type", default="states", choices=["states", "pixels"],
                   help="pixels: action repeat 2; pass --batch-size 256 for the paper's pixel batch")
    p.add_argument("--replay-capacity", type=int, default=1_000_000,
                   help="transitions per seed (pixels: ~21 KB each, so lower it for many seeds)")
    p.add_argument("--conv-impl", nargs="+", default=["auto"], choices=list(CONV_IMPLS),
                   help="pixels: the encoder convs' implementation(s) to time (DDPGConfig.conv_impl)")
    p.add_argument("--compile-workers", type=int, default=1,
                   help="compile this many configurations at once (threads; XLA compiles outside the GIL) "
                        "before timing any; each one's compile seconds then include the contention")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    for name in ("timed_chunks", "untimed_chunks"):
        if getattr(a, name) < 0:
            p.error(f"--{name.replace('_', '-')} must be 0 or more, got {getattr(a, name)}")
    cfgs = [_config(a.domain, method, s, a.num_envs, a.hidden_dim, a.batch_size, a.precision, a.physics,
                    a.obs_type, a.replay_capacity, conv) for method in a.methods for s in a.seeds
            for conv in a.conv_impl]
    t = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max(1, a.compile_workers)) as pool:
        built = list(pool.map(build, cfgs))
    print(f"compiled {len(cfgs)} configurations in {time.perf_counter() - t:.1f}s wall "
          f"({a.compile_workers} at a time)", flush=True)
    rows = []
    for b in built:  # one at a time: no two timings share the device
        r = measure(b, a.timed_chunks, a.untimed_chunks)
        print(r, flush=True)
        rows.append(r)
        tables.save(_table(rows, a), a.out)  # after every row, so a stage killed by its time limit keeps them
    tables.emit(_table(rows, a), a.out)


def _table(rows, a) -> str:
    header = ["domain", "method", "conv", "seeds", "compile s (init + chunk)", "init s", "first chunk s (no updates)",
              "steady chunk s", "frames/s (all seeds)", "frames/s per seed", "updates/chunk",
              "2M frames wall h (extrapolated)", "learner state GB", "chunk XLA temp GB"]
    cells = [[r["domain"], r["method"], r["conv"], str(r["seeds"]), f"{r['compile_s']:.1f}", f"{r['init_s']:.1f}",
              f"{r['first_chunk_s']:.1f}", f"{r['chunk_s']:.2f}", f"{r['fps']:.0f}", f"{r['fps_per_seed']:.0f}",
              f"{r['updates']:.0f}", f"{r['wall_2m_h']:.2f}", f"{r['state_gb']:.2f}", f"{r['temp_gb']:.2f}"]
             for r in rows]
    preamble = (f"device: {jax.devices()[0].device_kind}; {a.obs_type}; physics {a.physics}; E={a.num_envs}; "
                f"hidden {a.hidden_dim}; batch {a.batch_size}; precision {a.precision}; "
                f"{a.compile_workers} compiling at a time; {a.untimed_chunks} untimed chunks before the timed"
                + (f"; XLA_FLAGS={os.environ['XLA_FLAGS']}" if os.environ.get("XLA_FLAGS") else ""))
    return tables.markdown(header, cells, preamble)


if __name__ == "__main__":
    main()
