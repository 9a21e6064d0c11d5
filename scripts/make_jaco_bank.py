"""Bank of dm_control jaco reset states, sampled on device by envs/jaco.py.

dm_control's MTReach reset (random grasp, TCP IK with rejection sampling, Duplo placement and physics settling)
runs on the CPU; its end state (post settle; dm_control 1.0.52 resets the time, so 250-step episodes) is what
`Env.reset_from` reproduces. For task k the composer env is built with `random_state = seed + k` and reset
`--per-task` times in a row (each reset is an independent draw of the reset distribution).

    python scripts/make_jaco_bank.py --per-task 256      # ~2-4 min on 2 CPU cores -> envs/assets/jaco_init_bank.npz
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from envs import jaco  # noqa: E402


def make_bank(per_task: int, seed: int = 0) -> dict[str, np.ndarray]:
    from importlib.metadata import version
    qpos, qvel, act = [], [], []
    for k, task in enumerate(jaco.TASKS):
        env = jaco.make_dm_control_env(task, seed=seed + k)
        q, v, a = [], [], []
        for _ in range(per_task):
            env.reset()
            d = env.physics.data
            assert d.time == 0.0, "expected dm_control >= 1.0.22 (time reset after settling)"
            q.append(d.qpos.copy())
            v.append(d.qvel.copy())
            a.append(d.act.copy())
        qpos.append(q)
        qvel.append(v)
        act.append(a)
    return dict(
        qpos=np.asarray(qpos, np.float32),  # [4, N, 16]
        qvel=np.asarray(qvel, np.float32),  # [4, N, 15]
        act=np.asarray(act, np.float32).reshape(len(jaco.TASKS), per_task, -1),  # [4, N, 0]
        tasks=np.asarray(jaco.TASKS),
        seed=np.asarray(seed),
        dm_control_version=np.asarray(version("dm_control")),
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--per-task", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=jaco.BANK_PATH)
    args = parser.parse_args()
    t0 = time.time()
    bank = make_bank(args.per_task, args.seed)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    np.savez_compressed(args.out, **bank)
    print(f"wrote {args.out}: {args.per_task} states x {len(jaco.TASKS)} tasks, "
          f"{os.path.getsize(args.out) / 1024:.0f} KiB, {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
