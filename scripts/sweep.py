"""A whole URLB sweep (methods x domains, all seeds of a run batched), resumable.

  python scripts/sweep.py --out runs                                   # 8 methods x 3 domains, 10 seeds
  python scripts/sweep.py --methods icm rnd --domains walker --num-seeds 10 --checkpoint-every-chunks 1
  python scripts/sweep.py --preset smoke --methods icm --domains walker --dry-run
  srun python scripts/sweep.py --out /shared/runs                      # several hosts: docs/DISTRIBUTED.md

Runs go one after another, each (method, domain) a single batched run whose seeds (and seed x task
fine-tunes) are spread over every device of every joined process (urlb_jax/distributed.py). A run is
finished when each of its fine-tune results.csv has the final frame for every seed x task; finished runs
are skipped, pre-training is skipped when all its snapshots are on disk, and the rest resumes from the
drivers' checkpoints (with --checkpoint-every-chunks > 0). `--part k/n` takes every n-th run, for n
independent jobs. Every other flag is a PipelineConfig field (see scripts/pretrain.py --help).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

from urlb_jax import distributed  # noqa: E402

METHODS = ("icm", "disagreement", "rnd", "apt", "proto", "smm", "diayn", "aps")
DOMAINS = ("walker", "quadruped", "jaco")


def finetune_finished(cfg, out_root, snapshot_frames: int) -> bool:
    """True when the fine-tune's results.csv (finetune_<frames>[_<tasks>]/) has the final frame for every
    seed x task."""
    from urlb_jax import checkpoint

    path = checkpoint.run_dir(out_root, cfg) / checkpoint.finetune_name(cfg, snapshot_frames) / "results.csv"
    if not path.exists():
        return False
    with open(path) as f:
        done = {(r["task"], int(r["seed"])) for r in csv.DictReader(f)
                if int(r["frame"]) == cfg.finetune_frames}
    want = {(t, cfg.seed + s) for t in cfg.tasks for s in range(cfg.num_seeds)}
    return want <= done


def plan_run(cfg, out_root) -> dict:
    """What is left of one (method, domain) run: {'pretrain': bool, 'finetune': [snapshot frames]}."""
    from urlb_jax import checkpoint

    snaps = (0,) if cfg.method == "none" else cfg.snapshots_to_finetune
    todo = [f for f in snaps if not finetune_finished(cfg, out_root, f)]
    have = set(checkpoint.available_snapshots(checkpoint.run_dir(out_root, cfg)))
    return {"pretrain": any(f and f not in have for f in todo), "finetune": todo}


def sweep_configs(base, methods, domains, part=(0, 1)) -> list:
    cfgs = [dataclasses.replace(base, method=m, domain=d) for d in domains for m in methods]
    k, n = part
    return cfgs[k::n]


def run_sweep(cfgs, out_root, progress=True, dry_run=False, log=print) -> list[tuple[str, dict]]:
    """Runs what is left of every config, in order; returns [(name, plan before running)]."""
    from urlb_jax import run

    done = []
    for cfg in cfgs:
        name = f"{cfg.domain}/{cfg.method}"
        todo = plan_run(cfg, out_root)
        done.append((name, todo))
        if not todo["finetune"]:
            log(f"[sweep] {name}: finished, skipped")
            continue
        log(f"[sweep] {name}: pretrain={'yes' if todo['pretrain'] else 'on disk'}, "
            f"finetune snapshots {todo['finetune']}")
        if dry_run:
            continue
        t0 = time.perf_counter()
        snapshots = run.run_pretrain(cfg, out_root, progress=progress) if todo["pretrain"] else {}
        for frames in todo["finetune"]:
            run.run_finetune(cfg, out_root, frames, snapshots.get(frames), progress=progress)
        log(f"[sweep] {name}: done in {time.perf_counter() - t0:.0f}s")
    return done


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    dist_kwargs, argv = distributed.split_cli(argv)
    distributed.initialize(**dist_kwargs)  # before anything touches the devices

    from urlb_jax import cli

    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--methods", nargs="+", default=list(METHODS))
    p.add_argument("--domains", nargs="+", default=list(DOMAINS))
    p.add_argument("--with-scratch", action="store_true", help="also the random-init baseline")
    p.add_argument("--part", default="0/1", help="k/n: this job runs every n-th run from the k-th")
    p.add_argument("--dry-run", action="store_true", help="print what is left, run nothing")
    known, rest = p.parse_known_args(argv)
    base, args = cli.parse(__doc__, rest)
    k, n = (int(x) for x in known.part.split("/"))
    methods = list(known.methods) + (["none"] if known.with_scratch else [])
    cfgs = sweep_configs(base, methods, known.domains, (k, n))
    import jax

    log = print if jax.process_index() == 0 else (lambda *a, **kw: None)
    log(f"[sweep] {len(cfgs)} runs on {jax.device_count()} device(s), {jax.process_count()} process(es)")
    run_sweep(cfgs, args.out, progress=not args.no_progress and jax.process_index() == 0,
              dry_run=known.dry_run, log=log)
    log(f"[sweep] outputs under {Path(args.out).absolute()}")


if __name__ == "__main__":
    main()
