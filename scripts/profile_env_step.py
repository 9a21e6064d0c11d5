"""Where a batched env step spends its device time: a jax profiler trace of the rollout of benchmark_envs.py.

For each batch size: compile `jit(scan of --steps batched env steps)`, time it (best of --repeats), then trace
one more call and sum the trace's device events by name (XLA kernels: fusions, scatters, custom calls, copies).
The table shows, per batch, each of the top kernels' total ms per control step and share of the device time, so
a kernel whose cost grows with the batch faster than the rest stands out. Written for jaco on the GPU, where
B = 160 costs 9x B = 16 per step (docs/BENCHMARKS.md, sixtieth session).

    python scripts/profile_env_step.py --domain jaco --batch-sizes 16 160 --steps 3 --out profile.md
"""
from __future__ import annotations

import argparse
import collections
import concurrent.futures
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchmark_envs  # noqa: E402  (sets the XLA flags before jax starts)

import jax  # noqa: E402

import envs  # noqa: E402
from envs import elliptic_hessian  # noqa: E402
from urlb_jax import tables  # noqa: E402


def _metadata(events, kind: str) -> dict:
    """{pid or (pid, tid): name} from the trace's process_name / thread_name metadata events."""
    key = (lambda e: e["pid"]) if kind == "process_name" else (lambda e: (e["pid"], e.get("tid")))
    return {key(e): e.get("args", {}).get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == kind}


def device_time_by_kernel(trace_path: str) -> tuple[dict[str, float], dict[str, float]]:
    """(summed duration in us of each complete event on the GPU's stream threads by event name, us per thread).
    Only stream threads count: the trace's derived "XLA Modules" / "XLA Ops" lines repeat the same time. Without
    a GPU process (a CPU run), every complete event counts: the smoke-test path."""
    with gzip.open(trace_path, "rt") as f:
        events = json.load(f)["traceEvents"]
    processes, threads = _metadata(events, "process_name"), _metadata(events, "thread_name")
    device_pids = {pid for pid, name in processes.items() if "/device:GPU" in name}
    streams = {t for t, name in threads.items() if t[0] in device_pids and "Stream" in name}
    totals: dict[str, float] = collections.defaultdict(float)
    per_thread: dict[str, float] = collections.defaultdict(float)
    for e in events:
        if e.get("ph") != "X":
            continue
        thread = (e.get("pid"), e.get("tid"))
        if device_pids and thread not in streams:
            continue
        totals[e["name"]] += float(e.get("dur", 0.0))
        per_thread[f"{processes.get(thread[0], thread[0])} / {threads.get(thread, thread[1])}"] += float(e.get("dur", 0))
    return dict(totals), dict(per_thread)


def trace_one_call(compiled, state, log_dir: str) -> str:
    """Run `compiled` once under the profiler; returns the path of its perfetto trace (.json.gz)."""
    with jax.profiler.trace(log_dir, create_perfetto_trace=True):
        jax.block_until_ready(compiled(state, jax.random.key(99)))
    paths = sorted(glob.glob(os.path.join(log_dir, "**", "*.trace.json.gz"), recursive=True), key=os.path.getmtime)
    if not paths:
        raise FileNotFoundError(f"no perfetto trace under {log_dir}")
    return paths[-1]


def _ms_per_step_cells(us_at: dict[int, float], per_batch: dict[int, dict[str, float]], steps: int) -> list[str]:
    """'ms per control step (share of the batch's device time)' for each batch, in order."""
    return [f"{us_at.get(b, 0.0) / 1e3 / steps:.3f} ({100 * us_at.get(b, 0.0) / (sum(per_batch[b].values()) or 1.0):.1f}%)"
            for b in sorted(per_batch)]


def kernel_table(per_batch: dict[int, dict[str, float]], steps: int, top: int) -> list[str]:
    """Markdown: the `top` kernels by device time at the largest batch, ms per control step at every batch."""
    batches = sorted(per_batch)
    largest = per_batch[batches[-1]]
    names = sorted(largest, key=largest.get, reverse=True)[:top]
    head = "| kernel | " + " | ".join(f"B={b} ms/step (share)" for b in batches) + " |"
    lines = [head, "|---|" + "---|" * len(batches)]
    for name in names:
        cells = _ms_per_step_cells({b: per_batch[b].get(name, 0.0) for b in batches}, per_batch, steps)
        lines.append(f"| `{name[:60]}` | " + " | ".join(cells) + " |")
    totals = [f"{sum(per_batch[b].values()) / 1e3 / steps:.3f}" for b in batches]
    lines.append("| all device events | " + " | ".join(totals) + " |")
    return lines


def by_family(totals: dict[str, float]) -> dict[str, tuple[int, float]]:
    """{kernel name without its numeric suffix: (distinct kernels, summed us)}: e.g. the many
    `loop_dynamic_update_slice_fusion_N` of one pattern as one row."""
    families: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])
    for name, us in totals.items():
        family = families[re.sub(r"[._]\d+$", "", name)]
        family[0] += 1
        family[1] += us
    return {k: (n, us) for k, (n, us) in families.items()}


def family_table(per_batch: dict[int, dict[str, float]], steps: int, top: int) -> list[str]:
    """Markdown: kernel families by device time at the largest batch, with their kernel counts."""
    batches = sorted(per_batch)
    fams = {b: by_family(per_batch[b]) for b in batches}
    largest = fams[batches[-1]]
    names = sorted(largest, key=lambda k: largest[k][1], reverse=True)[:top]
    lines = ["| kernel family | kernels | " + " | ".join(f"B={b} ms/step (share)" for b in batches) + " |",
             "|---|---|" + "---|" * len(batches)]
    for name in names:
        cells = _ms_per_step_cells({b: fams[b].get(name, (0, 0.0))[1] for b in batches}, per_batch, steps)
        lines.append(f"| `{name[:60]}` | {largest[name][0]} | " + " | ".join(cells) + " |")
    return lines


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", default="jaco", choices=sorted(envs.DOMAINS))
    p.add_argument("--settings", default="fast")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[16, 160])
    p.add_argument("--steps", type=int, default=3, help="control steps per traced call")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--top", type=int, default=25, help="kernels in the table")
    p.add_argument("--hessian", choices=elliptic_hessian.HESSIANS, default="blocks",
                   help="jaco's Newton Hessian: envs/elliptic_hessian.py's (default) or MJX's dense one")
    p.add_argument("--out", default=None, help="also write the markdown tables to this file")
    p.add_argument("--trace-dir", default=None, help="keep the profiler traces here (default: a temporary folder)")
    args = p.parse_args()
    elliptic_hessian.use(args.hessian)
    trace_dir = args.trace_dir or tempfile.mkdtemp(prefix="profile_env_step_")
    env = envs.make(envs.registry.PRIMAL_TASKS[args.domain], settings=args.settings)
    jobs = [(args.domain, args.settings, env, b) for b in args.batch_sizes]
    with concurrent.futures.ThreadPoolExecutor(len(jobs)) as pool:  # XLA compiles outside the GIL
        built = list(pool.map(lambda j: benchmark_envs._compile_job(j, args.steps), jobs))
    per_batch, speed_rows, thread_lines = {}, [], []
    for batch, (compiled, state, compile_s) in zip(args.batch_sizes, built):
        ms = benchmark_envs._time_rollout(compiled, state, args.steps, args.repeats)
        trace = trace_one_call(compiled, state, os.path.join(trace_dir, f"trace_b{batch}"))
        per_batch[batch], per_thread = device_time_by_kernel(trace)
        speed_rows.append(f"| {batch} | {compile_s:.1f} | {ms:.3f} | {len(per_batch[batch])} |")
        thread_lines += [f"<!-- B={batch} {name}: {us / 1e3:.1f} ms -->" for name, us in sorted(per_thread.items())
                         if us > 0.01 * sum(per_thread.values())]
        print(f"{args.domain} B={batch}: compile {compile_s:.1f}s, {ms:.3f} ms/step, trace {trace}", flush=True)
    lines = [f"<!-- {time.strftime('%Y-%m-%d')} {jax.devices()[0].device_kind}: python scripts/profile_env_step.py "
             f"--domain {args.domain} --settings {args.settings} --batch-sizes "
             f"{' '.join(map(str, args.batch_sizes))} --steps {args.steps} --hessian {args.hessian} -->",
             f"<!-- the {len(jobs)} rollouts compiled at once; threads counted (over 1% of the time): -->",
             *thread_lines,
             "| batch | compile s | ms/step (timed, no profiler) | distinct kernels |", "|---|---|---|---|",
             *speed_rows, "", *family_table(per_batch, args.steps, args.top), "",
             *kernel_table(per_batch, args.steps, args.top)]
    tables.emit("\n".join(lines), args.out)


if __name__ == "__main__":
    main()
