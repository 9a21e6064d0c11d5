"""Fine-tune saved snapshots (or from scratch) on the domain's tasks with the extrinsic reward.

  python scripts/finetune.py --domain walker --method icm --snapshot 100000 --out runs
  python scripts/finetune.py --domain walker --method none --snapshot 0       # DDPG from scratch
The snapshot is read from <out>/<obs_type>/<domain>/<method>/snapshots/<frames>; a missing one or one
whose config does not match raises with what differs.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)
from urlb_jax import cli, run  # noqa: E402


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    snapshot = 0
    if "--snapshot" in argv:
        i = argv.index("--snapshot")
        snapshot = int(argv[i + 1])
        del argv[i:i + 2]
    cfg, args = cli.parse(__doc__ + "\n  --snapshot FRAMES (0 = from scratch)", argv)
    try:
        rows = run.run_finetune(cfg, args.out, snapshot, progress=not args.no_progress,
                                deadline=cli.deadline(args))
    except run.TimeLimitReached as err:
        cli.stopped_for_time(err)
    last = max(r["frame"] for r in rows)
    for r in rows:
        if r["frame"] == last:
            print(f"{r['domain']}_{r['task']} {r['method']}@{r['pretrain_frames']} seed {r['seed']}: "
                  f"{r['episode_reward']:.1f}")
    return rows


if __name__ == "__main__":
    main()
