"""Does a resumed fine-tune, in a new process, load its compiled functions from the persistent cache?

The GPU's jaco resumes (2026-12-23) spent ~2 min more in their first chunk than a steady chunk, after the
sharding fix that made the CPU resume write no new cache entry (docs/BENCHMARKS.md, sixty-second session).
This runs the CPU experiment of docs/benchmarks_raw/2026-12-23/cpu/ on whatever backend it finds:
a smoke walker fine-tune stopped after block 1 (checkpoint there), then resumed in a new process with
jax's cache-miss explanations and compile log on; it prints each phase's wall time, the cache entries the
resume wrote, the persistent-cache misses jax logged, and the compiles (or cache loads) over 1 s in each.

    python scripts/gpu/resume_cache_check.py [--domain walker] [--workdir /tmp/resume_cache_check]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

PHASE = """
import sys
from urlb_jax import xla_flags
xla_flags.set_defaults()  # before jax's first computation; on CPU, jaco compiles for ages without it
from urlb_jax import config, run
cfg = config.smoke(domain=sys.argv[1], method="none", num_seeds=2, checkpoint_every_chunks=1,
                   finetune_tasks=(config.DOMAINS[sys.argv[1]][0],))
run.run_finetune(cfg, sys.argv[2], 0, progress=False, stop_after_blocks=1 if sys.argv[3] == "first" else None)
"""


COMPILE = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.]+) sec")  # a cache load is logged so too


def run_phase(phase: str, domain: str, work: Path, env: dict) -> tuple[float, list[str], list[str]]:
    """(wall seconds, the log lines about the persistent cache, the compiles or loads over 1 s) of one process."""
    t = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", PHASE, domain, str(work / "runs"), phase],
                          env=env, capture_output=True, text=True)
    wall = time.monotonic() - t
    log = proc.stdout + proc.stderr
    (work / f"{phase}.log").write_text(log)
    if proc.returncode != 0:
        sys.exit(f"{phase} failed (rc {proc.returncode}):\n{log[-3000:]}")
    misses = [ln for ln in log.splitlines() if "PERSISTENT COMPILATION CACHE MISS" in ln
              or "Not writing persistent cache entry" in ln]
    slow = [f"{m[1]} {float(m[2]):.1f} s" for m in COMPILE.finditer(log) if float(m[2]) > 1]
    return wall, misses, slow


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="walker")
    parser.add_argument("--workdir", default="/tmp/resume_cache_check")
    parser.add_argument("--out", default=None, help="also write the report to this file")
    args = parser.parse_args()
    work = Path(args.workdir)
    shutil.rmtree(work, ignore_errors=True)
    cache = work / "cache"
    cache.mkdir(parents=True)
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES="none",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_EXPLAIN_CACHE_MISSES="1", JAX_LOG_COMPILES="1")
    first_s, _, first_slow = run_phase("first", args.domain, work, env)
    before = set(os.listdir(cache))
    second_s, misses, second_slow = run_phase("second", args.domain, work, env)
    new = sorted(set(os.listdir(cache)) - before)
    report = [f"{'phase':<8} {'wall s':>7}", f"{'first':<8} {first_s:7.1f}", f"{'resume':<8} {second_s:7.1f}",
              f"cache entries: {len(before)} after the first process; the resume wrote {len(new)}",
              *(f"  new: {name[:60]}" for name in new),
              f"persistent-cache misses logged by the resume: {len(misses)}",
              *(f"  {line[:200]}" for line in misses),
              f"compiles or cache loads over 1 s, first process: {', '.join(first_slow) or 'none'}",
              f"compiles or cache loads over 1 s, resume: {', '.join(second_slow) or 'none'}"]
    print("\n".join(report))
    if args.out:
        Path(args.out).write_text("\n".join(report) + "\n")


if __name__ == "__main__":
    main()
