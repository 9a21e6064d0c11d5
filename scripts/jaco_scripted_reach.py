"""A scripted reach in both simulators: is any jaco task harder in the MJX env than in dm_control?

The parity tests compare 20 random steps from reset poses, 0.2-0.4 m above the floor, where nothing touches. A
reach ends next to the floor and the brick. This script drives the pinch site to a point above each task's brick
with one closed-loop controller, in dm_control (its composer env, MuJoCo C, float64) and in the MJX env
(`envs.make`, float32, the `--settings` solver), from the same bank reset states (envs/assets/jaco_init_bank.npz),
and reports URLB's episode return (250 control steps, reward 1 within 5 cm of the brick's bottom centre) per task.
Each simulator runs the controller on its own state, so the two trajectories are alike only while the physics is.

Controller: damped least squares on the pinch site's 6-D Jacobian (MuJoCo C's mj_jacSite on the state's qpos):
the position error to the aim point (the brick's bottom centre + `--aim-height`), speed-capped, and the
orientation error to the start's (pointing down), mapped to the arm's 6 joint velocities, clipped to their
ctrlrange; fingers held (velocity 0). The aim follows the brick. `--aim-height 0.04` stops the fingertips above
the brick (reward ~1 without contact); 0.015 puts the fingers against the brick, which they push along the floor;
0 adds the floor. The return saturates while the pinch site is within 5 cm, so the brick's end position (how far
it was pushed, and how far apart the two simulators leave it) is the sensitive measure of contact.

    python scripts/jaco_scripted_reach.py --starts 8 --aim-height 0.04 0.015 0 --out docs/benchmarks_raw/F.md

`--model-changes` runs the same episodes in MuJoCo C (float64, no MJX) under dm_control's model and each change
the MJX model makes (scripts/jaco_model_changes.py, one at a time on top of the previous ones, and two alone), to
tell which change moves the brick differently; `--no-mjx` skips the MJX env (no compile: seconds per row).
"""
from __future__ import annotations

import argparse
import copy
import datetime
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax initialises its backend: jaco's joint chain on XLA:CPU

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from envs import jaco  # noqa: E402
from urlb_jax import tables  # noqa: E402

MAX_SPEED = 0.25  # m/s for the pinch site: slower than the joints' limits allow, so the clip rarely binds
POSITION_GAIN = 3.0  # 1/s
ORIENTATION_GAIN = 2.0  # 1/s
DAMPING = 0.02  # damped least squares, against the arm's singular poses


class Controller:
    """qpos [nq] (+ the aim height) -> URLB action [9] in [-1, 1], from dm_control's MjModel kinematics."""

    def __init__(self, aim_height: float):
        self.m = jaco.load_dm_control_model()
        self.d = mujoco.MjData(self.m)
        self.aim_height = aim_height
        self.pinch = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, jaco.PINCH_SITE)
        self.duplo = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, jaco.DUPLO_BODY)
        joints = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in jaco.ARM_JOINTS]
        self.arm_dofs = np.asarray([self.m.jnt_dofadr[j] for j in joints])
        self.low, self.high = self.m.actuator_ctrlrange[:, 0], self.m.actuator_ctrlrange[:, 1]

    def kinematics(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> pinch position [3], pinch rotation [3, 3], brick bottom centre [3]."""
        self.d.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)
        return (self.d.site_xpos[self.pinch].copy(), self.d.site_xmat[self.pinch].reshape(3, 3).copy(),
                self.d.xpos[self.duplo].copy())

    def action(self, qpos: np.ndarray, rot_goal: np.ndarray) -> np.ndarray:
        pos, rot, brick = self.kinematics(qpos)
        err_p = brick + np.array([0.0, 0.0, self.aim_height]) - pos
        v = POSITION_GAIN * err_p
        speed = np.linalg.norm(v)
        v *= min(1.0, MAX_SPEED / max(speed, 1e-9))
        err_r = 0.5 * sum(np.cross(rot[:, i], rot_goal[:, i]) for i in range(3))
        jacp, jacr = np.zeros((3, self.m.nv)), np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.d, jacp, jacr, self.pinch)
        jac = np.concatenate([jacp, jacr])[:, self.arm_dofs]  # [6, 6]
        twist = np.concatenate([v, ORIENTATION_GAIN * err_r])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + DAMPING ** 2 * np.eye(6), twist)
        ctrl = np.zeros(self.m.nu)
        ctrl[:6] = np.clip(dq, self.low[:6], self.high[:6])  # the arm's velocity actuators; fingers held
        return 2.0 * (ctrl - self.low) / (self.high - self.low) - 1.0  # URLB's action_scale, inverted


def dm_control_episode(task: str, qpos: np.ndarray, qvel: np.ndarray,
                       ctl: Controller) -> tuple[float, float, np.ndarray]:
    """-> (episode return, final pinch-to-brick distance, final brick position [3]) in dm_control's composer env
    from this state."""
    env = jaco.make_dm_control_env(task, seed=0)
    env.reset()
    physics = env.physics
    physics.data.qpos[:], physics.data.qvel[:] = qpos, qvel
    physics.forward()
    rot_goal = ctl.kinematics(qpos)[1]
    spec = env.action_spec()
    total, steps = 0.0, 0
    while steps < jaco.EPISODE_FRAMES:
        a = ctl.action(physics.data.qpos.copy(), rot_goal)
        ts = env.step(spec.minimum + (spec.maximum - spec.minimum) * (a + 1) / 2)
        total += float(ts.reward)
        steps += 1
        if ts.last():
            break
    pos, _, brick = ctl.kinematics(physics.data.qpos.copy())
    return total, float(np.linalg.norm(pos - brick)), brick


def mjx_episodes(env, qpos: np.ndarray, qvel: np.ndarray, task_ids: np.ndarray, ctl: Controller, step_fn,
                 reset_fn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same, batched in the MJX env: -> returns [B], final distances [B], final brick positions [B, 3]."""
    state = reset_fn(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), jnp.asarray(task_ids))
    rot_goal = [ctl.kinematics(q)[1] for q in qpos]
    total = np.zeros(len(qpos))
    for _ in range(env.episode_length):
        q = np.asarray(state.data.qpos, np.float64)
        actions = np.stack([ctl.action(q[i], rot_goal[i]) for i in range(len(q))])
        state = step_fn(state, jnp.asarray(actions, jnp.float32))
        total += np.asarray(state.reward)
    pos, _, brick = map(np.asarray, zip(*[ctl.kinematics(qi) for qi in np.asarray(state.data.qpos, np.float64)]))
    return total, np.linalg.norm(pos - brick, axis=-1), brick


def c_episode(m: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, ctl: Controller) -> np.ndarray:
    """The episode in MuJoCo C under model m (20 substeps of mj_step per control step) -> final brick position."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)  # as dm_control's reset_context
    rot_goal = ctl.kinematics(qpos)[1]
    for _ in range(jaco.EPISODE_FRAMES):
        d.ctrl[:] = jaco.ctrl_from_action(m, ctl.action(d.qpos.copy(), rot_goal))
        mujoco.mj_step(m, d, nstep=jaco.N_SUBSTEPS)
    return ctl.kinematics(d.qpos.copy())[2]


def model_change_models() -> dict[str, mujoco.MjModel]:
    """jaco_model_changes.py's cumulative rows, then noslip off alone and the 32-vertex hulls alone."""
    import importlib.util
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "jaco_model_changes.py")
    spec = importlib.util.spec_from_file_location("jaco_model_changes", path)
    changes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(changes)
    models = changes.cumulative_models()
    noslip_off = copy.deepcopy(models["dm_control model"])
    noslip_off.opt.noslip_iterations = 0
    models["(alone) noslip_iterations 5 -> 0"] = noslip_off
    models["(alone) maxhullvert 32 on all meshes"] = jaco.load_dm_control_model(maxhullvert=jaco.MAXHULLVERT)
    return models


def model_change_rows(aim: float, qpos: np.ndarray, qvel: np.ndarray, task_ids: np.ndarray) -> list[list[str]]:
    ctl = Controller(aim)
    brick0 = np.stack([ctl.kinematics(q)[2] for q in qpos])
    ends = {name: np.stack([c_episode(m, q, v, ctl) for q, v in zip(qpos, qvel)])
            for name, m in model_change_models().items()}
    rows = []
    for name, end in ends.items():
        pushed = np.linalg.norm(end - brick0, axis=-1) * 100
        gap = np.linalg.norm(end - ends["dm_control model"], axis=-1) * 100
        per_task = " / ".join(f"{pushed[task_ids == t].mean():.1f}" for t in range(len(jaco.TASKS)))
        rows.append([f"{aim:.3f}", name, per_task, f"{pushed.mean():.1f}", f"{gap.mean():.1f}", f"{gap.max():.1f}"])
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--starts", type=int, default=8, help="bank reset states per task (the first N)")
    p.add_argument("--aim-height", type=float, nargs="+", default=[0.04, 0.015, 0.0],
                   help="aim point's height above the brick's bottom centre, m (reward 1 within 0.05)")
    p.add_argument("--settings", default="fast", help="MJX solver settings (envs/physics_settings.py)")
    p.add_argument("--model-changes", action="store_true",
                   help="also run dm_control's model and each MJX model change in MuJoCo C (table 2)")
    p.add_argument("--no-mjx", action="store_true", help="skip the MJX env (table 1)")
    p.add_argument("--out", default=None, help="also write the tables here (markdown)")
    a = p.parse_args()

    bank = jaco.load_bank()
    n = a.starts
    if not 1 <= n <= bank["qpos"].shape[1]:
        raise SystemExit(f"--starts must be in 1..{bank['qpos'].shape[1]} (the bank's states per task)")
    qpos, qvel, task_ids = jaco.bank_starts(bank, n)

    about = (f"{n} bank starts per task, 250 control steps; {datetime.date.today()}, MuJoCo {mujoco.__version__}, "
             f"jax {jax.__version__} ({jax.devices()[0].platform}).")
    text = []
    if not a.no_mjx:
        text.append(tables.markdown(
            ["aim height m", "task", "dm_control return", "MJX return", "max |return gap| of a start",
             "dm_control final dist cm (median)", "MJX final dist cm (median)", "dm_control brick pushed cm (mean)",
             "MJX brick pushed cm (mean)", "max brick end gap cm"],
            mjx_rows(a.aim_height, a.settings, qpos, qvel, task_ids),
            preamble=f"Scripted reach, dm_control against the MJX env (settings `{a.settings}`); {about}"))
    if a.model_changes:
        rows = [r for aim in a.aim_height for r in model_change_rows(aim, qpos, qvel, task_ids)]
        text.append(tables.markdown(
            ["aim height m", "model (MuJoCo C)", "brick pushed cm, mean per task (TL / TR / BL / BR)",
             "brick pushed cm, mean", "brick end gap to dm_control cm, mean", "max"], rows,
            preamble=f"Scripted reach in MuJoCo C, dm_control's model and the MJX model's changes; {about}"))
    if not text:
        raise SystemExit("nothing to run: --no-mjx without --model-changes")
    tables.emit("\n\n".join(text), a.out)


def mjx_rows(aims: list[float], settings: str, qpos: np.ndarray, qvel: np.ndarray,
             task_ids: np.ndarray) -> list[list[str]]:
    """Table 1: per aim and task, dm_control's composer env against the MJX env from the same starts."""
    env = envs.make("jaco_reach_top_left", settings=settings)
    reset_fn, step_fn, compile_s = jaco.jit_bank_rollout(env, qpos, qvel, task_ids)
    print(f"compile (B={len(qpos)}) {compile_s:.0f} s", flush=True)
    se = lambda x: x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")  # noqa: E731
    rows = []
    for aim in aims:
        ctl = Controller(aim)
        t0 = time.time()
        dm = [dm_control_episode(jaco.TASKS[t], q, v, ctl) for q, v, t in zip(qpos, qvel, task_ids)]
        dm_ret, dm_dist, dm_brick = map(np.asarray, zip(*dm))
        t_dm = time.time() - t0
        t0 = time.time()
        mjx_ret, mjx_dist, mjx_brick = mjx_episodes(env, qpos, qvel, task_ids, ctl, step_fn, reset_fn)
        brick0 = np.stack([ctl.kinematics(q)[2] for q in qpos])
        dm_moved, mjx_moved = (np.linalg.norm(b - brick0, axis=-1) * 100 for b in (dm_brick, mjx_brick))
        brick_gap = np.linalg.norm(mjx_brick - dm_brick, axis=-1) * 100
        print(f"aim {aim}: dm_control {t_dm:.0f} s, MJX {time.time() - t0:.0f} s (B={len(qpos)})", flush=True)
        for t, task in enumerate(jaco.TASKS):
            i = task_ids == t
            rows.append([f"{aim:.3f}", task, f"{dm_ret[i].mean():.1f} ± {se(dm_ret[i]):.1f}",
                         f"{mjx_ret[i].mean():.1f} ± {se(mjx_ret[i]):.1f}",
                         f"{np.abs(mjx_ret[i] - dm_ret[i]).max():.3f}",
                         f"{np.median(dm_dist[i]) * 100:.1f}", f"{np.median(mjx_dist[i]) * 100:.1f}",
                         f"{dm_moved[i].mean():.1f}", f"{mjx_moved[i].mean():.1f}", f"{brick_gap[i].max():.1f}"])
    return rows


if __name__ == "__main__":
    main()
