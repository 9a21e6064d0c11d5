"""What each jaco MJX model change costs away from contact: 20-step rollouts in MuJoCo C (float64, no MJX).

The table of docs/ENVIRONMENTS.md ("MJX model"): the changes of `jaco.mjx_model_from_dm_control` and the physics
settings, applied one after another to dm_control's compiled model. Every model is stepped from the same starts
(the bank's dm_control reset states, `--resets` per task) under the same uniform random URLB actions for `--steps`
control steps (20 substeps each); each cell is the max abs error over all starts and steps against dm_control's
own model. The last column is MuJoCo C's wall time per control step (one thread, this machine).
Contact is where these changes matter, and reset poses rarely touch anything: scripts/jaco_contact_parity.py
measures that case.

    python scripts/jaco_model_changes.py --out docs/benchmarks_raw/jaco_model_changes.md
"""
from __future__ import annotations

import argparse
import copy
import datetime
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from envs import jaco, physics_settings  # noqa: E402
from urlb_jax import tables  # noqa: E402


def cumulative_models() -> dict[str, mujoco.MjModel]:
    """dm_control's model, then each change of the MJX model on top of the previous ones (row name -> model)."""
    ref = jaco.load_dm_control_model()
    rings_off = copy.deepcopy(ref)
    for g in jaco.ring_geoms(rings_off):
        rings_off.geom_contype[g] = rings_off.geom_conaffinity[g] = 0
    no_noslip = copy.deepcopy(rings_off)
    no_noslip.opt.noslip_iterations = 0
    hulls = jaco.load_dm_control_model(maxhullvert=jaco.MAXHULLVERT)
    fast = physics_settings.options("jaco", "fast")
    return {
        "dm_control model": ref,
        "1. 6 ring cylinders: contype = conaffinity = 0": rings_off,
        "2. noslip_iterations 5 -> 0": no_noslip,
        "3. no arm/hand self-collision": jaco.mjx_model_from_dm_control(ref),  # 1-3 together
        "4. maxhullvert 32 on all meshes": jaco.mjx_model_from_dm_control(hulls),
        "(alternative) pyramidal cone": jaco.mjx_model_from_dm_control(hulls, cone="pyramidal"),
        "(settings fast, all robot-Duplo pairs) Newton 4/8, eulerdamp off": physics_settings.apply_options(
            jaco.mjx_model_from_dm_control(hulls), physics_settings.Options(
                fast.iterations, fast.ls_iterations, eulerdamp=fast.eulerdamp)),
        "(settings fast) + only the hand and fingers against the Duplo": physics_settings.apply_options(
            jaco.mjx_model_from_dm_control(hulls, duplo_contacts=fast.duplo_contacts), fast),
    }


def starts(resets_per_task: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(qpos, qvel) of the first `resets_per_task` bank states of each task (dm_control's reset states)."""
    bank = jaco.load_bank()
    return [(bank["qpos"][t, i].astype(np.float64), bank["qvel"][t, i].astype(np.float64))
            for t in range(len(jaco.TASKS)) for i in range(resets_per_task)]


def rollout(m: mujoco.MjModel, qpos, qvel, ctrls: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
    """States after each control step under `ctrls` [steps, nu]: {"qpos", "qvel", "pinch"} [steps, ...], and the
    wall seconds per control step."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)  # as dm_control's reset_context
    pinch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, jaco.PINCH_SITE)
    out = {"qpos": [], "qvel": [], "pinch": []}
    t0 = time.perf_counter()
    for ctrl in ctrls:
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, nstep=jaco.N_SUBSTEPS)
        out["qpos"].append(d.qpos.copy())
        out["qvel"].append(d.qvel.copy())
        out["pinch"].append(d.site_xpos[pinch].copy())
    seconds = (time.perf_counter() - t0) / len(ctrls)
    return {k: np.stack(v) for k, v in out.items()}, seconds


def errors(models: dict[str, mujoco.MjModel], start_states, steps: int, seed: int) -> dict[str, dict[str, float]]:
    """Row name -> {column: max abs error against the first model, "ms": C ms per control step}."""
    ref = next(iter(models.values()))
    rng = np.random.default_rng(seed)
    ctrls = jaco.ctrl_from_action(ref, rng.uniform(-1, 1, (len(start_states), steps, ref.nu)))
    ref_runs = [rollout(ref, *s, c)[0] for s, c in zip(start_states, ctrls)]
    rows = {}
    for name, m in models.items():
        runs = [rollout(m, *s, c) for s, c in zip(start_states, ctrls)]
        err = lambda key, cols=slice(None): max(  # noqa: E731
            float(np.abs(r[key][:, cols] - ref_r[key][:, cols]).max()) for (r, _), ref_r in zip(runs, ref_runs))
        rows[name] = {"arm qpos": err("qpos", jaco.QPOS_ARM), "finger qpos": err("qpos", jaco.QPOS_FINGERS),
                      "Duplo qpos": err("qpos", jaco.QPOS_DUPLO), "qvel": err("qvel"), "pinch pos": err("pinch"),
                      "ms": 1e3 * float(np.mean([s for _, s in runs]))}
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--resets", type=int, default=5, help="bank reset states per task")
    p.add_argument("--steps", type=int, default=20, help="control steps per rollout")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    start_states = starts(a.resets)
    rows = errors(cumulative_models(), start_states, a.steps, a.seed)
    cols = ["arm qpos", "finger qpos", "Duplo qpos", "qvel", "pinch pos"]
    lines = [f"<!-- {datetime.date.today()}: python scripts/jaco_model_changes.py {' '.join(sys.argv[1:])}; "
             f"MuJoCo {mujoco.__version__} -->",
             f"{len(start_states)} starts ({a.resets} bank reset states per task), {a.steps} control steps of uniform "
             "random actions; max abs error over all starts and steps against dm_control's model:", "",
             "| change (cumulative) | " + " | ".join(cols) + " | C ms/ctrl step |",
             "|---" * (len(cols) + 2) + "|"]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{r[c]:.2g}" for c in cols) + f" | {r['ms']:.2f} |")
    tables.emit("\n".join(lines), a.out)


if __name__ == "__main__":
    main()
