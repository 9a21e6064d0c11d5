"""What the jaco MJX model changes cost where they matter: in contact (MuJoCo C, float64, no MJX).

The 20-step parity test starts from dm_control's reset poses, where nothing touches. This script finds states in
which the robot touches the floor or the Duplo under dm_control's own model, then takes one control step
(20 substeps, the same ctrl) from each such state in every candidate model, and reports the error of the next
state against dm_control's. A model that drops the robot's contacts altogether gives the scale of the contact
effect: a change whose error is far below it keeps the contact, one near it loses it.

States: the bank's reset states (envs/assets/jaco_init_bank.npz), then random URLB actions in [-1, 1] held for
`--hold` control steps (longer holds drive the arm further, into the floor and the brick), for `--episodes`
episodes of 250 control steps; every contact state is kept, up to `--max-states`.

    python scripts/jaco_contact_parity.py --episodes 40 --out docs/benchmarks_raw/jaco_contact_parity.md
"""
from __future__ import annotations

import argparse
import copy
import datetime
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from envs import jaco  # noqa: E402
from urlb_jax import tables  # noqa: E402


def _robot_contacts(m: mujoco.MjModel, d: mujoco.MjData) -> set[str]:
    """What the robot penetrates now: a subset of {"floor", "Duplo"} (dm_control also has self-contacts)."""
    touched = set()
    for c in d.contact[: d.ncon]:
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or "" for g in (c.geom1, c.geom2)]
        robot = [n.startswith("jaco_arm/") for n in names]
        if robot[0] != robot[1] and c.dist < 0:
            touched.add("Duplo" if jaco.DUPLO_BODY in names else "floor")
    return touched


def contact_states(ref: mujoco.MjModel, episodes: int, hold: int, max_states: int, seed: int):
    """(qpos, qvel, ctrl, touched) of reference states in which a robot geom penetrates the floor or the Duplo."""
    bank = jaco.load_bank()
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(ref)
    states = []
    for ep in range(episodes):
        task, i = ep % len(jaco.TASKS), rng.integers(bank["qpos"].shape[1])
        mujoco.mj_resetData(ref, d)
        d.qpos[:], d.qvel[:] = bank["qpos"][task, i], bank["qvel"][task, i]
        mujoco.mj_forward(ref, d)
        for t in range(jaco.EPISODE_FRAMES):
            if t % hold == 0:
                action = rng.uniform(-1, 1, ref.nu)
            ctrl = jaco.ctrl_from_action(ref, action)
            touched = _robot_contacts(ref, d)
            if touched:
                states.append((d.qpos.copy(), d.qvel.copy(), ctrl.copy(), touched))
                if len(states) >= max_states:
                    return states
            d.ctrl[:] = ctrl
            mujoco.mj_step(ref, d, nstep=jaco.N_SUBSTEPS)
    return states


def one_step(m: mujoco.MjModel, qpos, qvel, ctrl) -> tuple[np.ndarray, np.ndarray]:
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    d.ctrl[:] = ctrl
    mujoco.mj_step(m, d, nstep=jaco.N_SUBSTEPS)
    return d.qpos.copy(), d.qvel.copy()


def candidate_models() -> dict[str, mujoco.MjModel]:
    mesh = jaco.mjx_model_from_dm_control(jaco.load_dm_control_model(jaco.MAXHULLVERT))
    hand = jaco.mjx_model_from_dm_control(jaco.load_dm_control_model(jaco.MAXHULLVERT), duplo_contacts="hand")
    boxes = jaco.mjx_model_from_dm_control(jaco.load_dm_control_model(jaco.MAXHULLVERT, box_proxies=True))
    no_contact = copy.deepcopy(mesh)
    for g in jaco.robot_collision_meshes(no_contact):
        no_contact.geom_contype[g] = no_contact.geom_conaffinity[g] = 0
    return {"MJX model, 32-vertex mesh hulls": mesh, "... with only the hand against the Duplo": hand,
            "MJX model, box proxies": boxes,
            "scale: robot contacts off": no_contact}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--hold", type=int, default=25, help="control steps each random action is held")
    p.add_argument("--max-states", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    ref = jaco.load_dm_control_model()
    states = contact_states(ref, a.episodes, a.hold, a.max_states, a.seed)
    if not states:
        raise SystemExit("no contact state found; raise --episodes or --hold")
    n_duplo = sum("Duplo" in s[3] for s in states)
    states = [s[:3] for s in states]
    ref_next = [one_step(ref, *s) for s in states]
    lines = [f"<!-- {datetime.date.today()}: python scripts/jaco_contact_parity.py {' '.join(sys.argv[1:])} -->",
             f"{len(states)} contact states (a robot geom penetrating the floor or the Duplo in dm_control's model; "
             f"the Duplo in {n_duplo}), one control step each; max (mean over states) abs error of the next state "
             "against dm_control's model:", "",
             "| model | arm qpos rad | finger qpos rad | Duplo pos m | arm qvel rad/s | Duplo qvel |",
             "|---|---|---|---|---|---|"]
    for name, m in candidate_models().items():
        nxt = [one_step(m, *s) for s in states]
        err_q = np.abs(np.stack([n[0] for n in nxt]) - np.stack([r[0] for r in ref_next]))
        err_v = np.abs(np.stack([n[1] for n in nxt]) - np.stack([r[1] for r in ref_next]))
        cell = lambda e: f"{e.max():.2g} ({e.max(-1).mean():.2g})"  # noqa: E731
        # The hinges' qvel share their qpos indices; the Duplo's 6 dofs follow them.
        lines.append(f"| {name} | {cell(err_q[:, jaco.QPOS_ARM])} | {cell(err_q[:, jaco.QPOS_FINGERS])} "
                     f"| {cell(err_q[:, jaco.QPOS_DUPLO_POS])} | {cell(err_v[:, jaco.QPOS_ARM])} "
                     f"| {cell(err_v[:, 9:])} |")
        print(lines[-1], flush=True)
    tables.emit("\n".join(lines), a.out)


if __name__ == "__main__":
    main()
