"""Quadruped parity vs dm_control over a long horizon, per observation group, for physics candidates (CPU).

`scripts/benchmark_envs.py --parity` reports the max error over the whole observation after 1, 5 and N steps;
its 20 steps from dm_control's reset are mostly a fall, so they hardly test contacts. This steps every task x seed
from dm_control's reset state for `--steps` control steps under uniform random actions and splits the error at the
last step by observation group (hinge qpos and qvel, velocimeter, imu, force/torque, ...), so a candidate that
separates solver iterations from contact pruning can be read off directly (docs/ENVIRONMENTS.md).

    python scripts/quadruped_parity_groups.py --steps 100 --only "dmc" "4/4" "5/5"
"""
import dataclasses
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts, as the other scripts (and tests/conftest.py) do
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

import envs  # noqa: E402
from envs import dmc_reference, quadruped  # noqa: E402
from envs.base import Env  # noqa: E402
from envs.physics_settings import Options  # noqa: E402

_BODY = dict(prune_contacts=True, floor_geoms="body")
CANDIDATES = {
    "dmc (100/50, 159 pairs)": Options(),
    "4/4, 159 pairs": Options(4, 4),
    "100/50, body vs floor": Options(**_BODY),
    "4/4, body vs floor": Options(4, 4, **_BODY),
    "4/4, toes+torso": Options(4, 4, prune_contacts=True),
    "4/20, body vs floor": Options(4, 20, **_BODY),
    "5/5, body vs floor": Options(5, 5, **_BODY),
    "6/5, body vs floor": Options(6, 5, **_BODY),
    "8/5, body vs floor": Options(8, 5, **_BODY),
    "10/3, body vs floor": Options(10, 3, **_BODY),
    "10/5, body vs floor": Options(10, 5, **_BODY),
    "20/10, body vs floor": Options(20, 10, **_BODY),
    "50/20, body vs floor": Options(50, 20, **_BODY),
}
# Slices of quadruped's 78-D observation (envs/quadruped.py `observe`).
GROUPS = {"hinge qpos": slice(0, 16), "hinge qvel": slice(16, 32), "act": slice(32, 44),
          "velocimeter": slice(44, 47), "upright": slice(47, 48), "imu": slice(48, 54),
          "force/torque": slice(54, 78)}


@dataclasses.dataclass
class Args:
    steps: int = 100
    seeds: int = 2  # dm_control seeds per task
    only: tuple[str, ...] = ()  # candidates whose name contains one of these (all when empty)
    out: str | None = None  # optional .md file for the table


def references(steps: int, seeds: int):
    """dm_control's reset states, obs [B, steps, 78] and rewards [B, steps] under shared random actions."""
    tasks = envs.DOMAINS["quadruped"]
    actions = np.random.default_rng(0).uniform(-1, 1, (len(tasks) * seeds, steps, 12)).astype(np.float32)
    refs = [dmc_reference.rollout(f"quadruped_{t}", s, actions[i * seeds + s])
            for i, t in enumerate(tasks) for s in range(seeds)]
    start = tuple(np.stack([r[0][j] for r in refs]).astype(np.float32) for j in range(3))
    task_ids = np.repeat(np.arange(len(tasks)), seeds).astype(np.int32)
    return start, task_ids, actions, np.stack([r[2] for r in refs])[:, 1:], np.stack([r[3] for r in refs])


def rollout(opts: Options, name: str, start, task_ids, actions):
    spec, mjx_model = quadruped.build_from_options(opts, name)
    env = Env(spec, envs.DOMAINS["quadruped"][0], mjx_model)

    @jax.jit
    def run(qpos, qvel, act, task_ids, actions):  # actions [B, T, 12] -> obs [B, T, 78], rewards [B, T]
        state = jax.vmap(env.reset_from)(qpos, qvel, act, task_ids)

        def body(state, a):
            state = jax.vmap(env.step)(state, a)
            return state, (state.obs, state.reward)

        _, (obs, rew) = jax.lax.scan(body, state, jnp.swapaxes(actions, 0, 1))
        return jnp.swapaxes(obs, 0, 1), jnp.swapaxes(rew, 0, 1)

    return jax.device_get(run(*start, task_ids, actions))


def main(args: Args):
    start, task_ids, actions, ref_obs, ref_rew = references(args.steps, args.seeds)
    header = ["candidate", *(f"{g} err @{args.steps} (mean/max)" for g in GROUPS), "reward err max"]
    rows = []
    for name, opts in CANDIDATES.items():
        if args.only and not any(o in name for o in args.only):
            continue
        obs, rew = rollout(opts, name, start, task_ids, actions)
        err = np.abs(obs - ref_obs)[:, -1]  # [B, 78] at the last step
        cells = [f"{err[:, s].max(-1).mean():.2g} / {err[:, s].max():.2g}" for s in GROUPS.values()]
        rows.append([name, *cells, f"{np.abs(rew - ref_rew).max():.2g}"])
        print(rows[-1], flush=True)
    tables.emit(tables.markdown(header, rows), args.out)

if __name__ == "__main__":
    main(tyro.cli(Args))
