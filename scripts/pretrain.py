"""Reward-free pre-training of many seeds at once, with snapshots; optionally fine-tunes them after.

  python scripts/pretrain.py --preset smoke                 # tiny CPU run of the whole pipeline
  python scripts/pretrain.py --preset smoke-pixels          # the same from 84x84 pixels (a few CPU minutes)
  python scripts/pretrain.py --domain walker --method icm --num-seeds 10 --out runs
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)
from urlb_jax import cli, run  # noqa: E402


def main(argv=None):
    extra = [a for a in (argv if argv is not None else sys.argv[1:]) if a == "--then-finetune"]
    argv = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--then-finetune"]
    cfg, args = cli.parse(__doc__ + "\n  --then-finetune: fine-tune the snapshots afterwards.", argv)
    try:
        return _run(cfg, args, pipeline=bool(extra) or args.preset.startswith("smoke"))
    except run.TimeLimitReached as err:
        cli.stopped_for_time(err)


def _run(cfg, args, pipeline: bool):
    deadline = cli.deadline(args)
    if pipeline:
        rows = run.run_pipeline(cfg, args.out, progress=not args.no_progress, deadline=deadline)
        last = max(r["frame"] for r in rows)
        for r in rows:
            if r["frame"] == last:
                print(f"{r['domain']}_{r['task']} {r['method']}@{r['pretrain_frames']} seed {r['seed']}: "
                      f"{r['episode_reward']:.1f}")
    else:
        run.run_pretrain(cfg, args.out, progress=not args.no_progress, deadline=deadline)
    print(f"outputs in {os.path.join(args.out, cfg.obs_type, cfg.domain, cfg.method)}")
    return cfg


if __name__ == "__main__":
    main()
