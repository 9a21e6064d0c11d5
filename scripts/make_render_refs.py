"""Reference images from MuJoCo's own OpenGL renderer, for tests/test_render.py (CI has no GL).

For a few dm_control states per domain (resets, then some steps of uniform random actions) this stores the
physics state (qpos, qvel, act), MuJoCo's 84x84 RGB image of the URLB camera and its segmentation (geom id
per pixel, -1 where no geom) in envs/assets/render_refs_<domain>.npz.

    MUJOCO_GL=egl python scripts/make_render_refs.py            # or MUJOCO_GL=osmesa (apt-get install libosmesa6)
    python scripts/make_render_refs.py --images                  # docs/images/render_<domain>.png (no GL needed)
    MUJOCO_GL=egl python scripts/make_render_refs.py --compare   # stored refs vs the installed MuJoCo's renderer

--images renders the stored states with envs/render.py and writes MuJoCo (top row) vs ours (bottom row).
--compare renders the stored states again with the installed MuJoCo and prints how far its images and segmentation
are from the stored ones, so that a MuJoCo upgrade shows whether the references (and the tests' bounds) still hold.
"""
from __future__ import annotations

import argparse
import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from dm_control import suite

ASSETS = pathlib.Path(__file__).resolve().parents[1] / "envs" / "assets"
CAMERAS = {"walker": 0, "quadruped": 2, "jaco": 0}  # SPEC §2 (jaco: front_close, its only camera)
TASKS = {"walker": "walk", "quadruped": "walk", "jaco": "reach_top_left"}
# (seed, random steps before the snapshot): fresh resets and states after falling / walking around.
STATES = ((0, 0), (1, 0), (2, 30), (3, 60), (4, 120), (5, 200))


def render_pair(physics, camera: int, height: int, width: int):
    """MuJoCo's RGB image and geom-id segmentation (-1 = background / non-geom) for one camera."""
    model, data = physics.model.ptr, physics.data.ptr
    with mujoco.Renderer(model, height, width) as r:
        r.update_scene(data, camera=camera)
        rgb = r.render().copy()
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=camera)
        seg = r.render().copy()
    objid, objtype = seg[..., 0], seg[..., 1]
    geom = np.where(objtype == int(mujoco.mjtObj.mjOBJ_GEOM), objid, -1).astype(np.int32)
    return rgb, geom


def make_refs(domain: str, height: int = 84, width: int = 84) -> dict[str, np.ndarray]:
    out = {k: [] for k in ("qpos", "qvel", "act", "rgb", "seg")}
    for seed, n_steps in STATES:
        env = _dm_control_env(domain, seed)
        env.reset()
        rng = np.random.RandomState(seed)
        spec = env.action_spec()
        for _ in range(n_steps):
            env.step(rng.uniform(spec.minimum, spec.maximum))
        physics = env.physics
        rgb, seg = render_pair(physics, CAMERAS[domain], height, width)
        out["qpos"].append(physics.data.qpos.copy())
        out["qvel"].append(physics.data.qvel.copy())
        out["act"].append(physics.data.act.copy())
        out["rgb"].append(rgb)
        out["seg"].append(seg)
    refs = {k: np.stack(v) for k, v in out.items()}
    refs["camera"] = np.asarray(CAMERAS[domain])
    refs["geom_bodyid"] = physics.model.geom_bodyid.copy()
    m = physics.model.ptr
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    # the agent's geoms: the robot's (jaco: the arm and hand, not the Duplo prop); others: every body but world
    refs["agent_geoms"] = np.asarray([n.startswith("jaco_arm/") if domain == "jaco" else m.geom_bodyid[g] > 0
                                      for g, n in enumerate(names)])
    return refs


def _dm_control_env(domain: str, seed: int):
    if domain == "jaco":
        from envs import jaco

        return jaco.make_dm_control_env(TASKS[domain], seed=seed)
    return suite.load(domain, TASKS[domain], task_kwargs={"random": seed})


def compare_with_installed(domain: str) -> dict[str, int | float]:
    """Stored reference vs the installed MuJoCo's render of the same stored states (same camera, 84x84)."""
    refs = np.load(ASSETS / f"render_refs_{domain}.npz")
    env = _dm_control_env(domain, seed=0)  # kept alive: jaco's physics is a weak reference of its env
    physics = env.physics
    rgb_err, seg_agree, identical = [], [], 0
    for qpos, qvel, act, rgb_ref, seg_ref in zip(*(refs[k] for k in ("qpos", "qvel", "act", "rgb", "seg"))):
        with physics.reset_context():  # ends with mj_forward, as the refs' states were rendered
            physics.data.qpos[:], physics.data.qvel[:], physics.data.act[:] = qpos, qvel, act
        rgb, seg = render_pair(physics, int(refs["camera"]), *rgb_ref.shape[:2])
        rgb_err.append(np.abs(rgb.astype(np.int16) - rgb_ref).mean())
        seg_agree.append((seg == seg_ref).mean())
        identical += int(np.array_equal(rgb, rgb_ref) and np.array_equal(seg, seg_ref))
    return dict(states=len(rgb_err), identical=identical, max_mean_rgb_err=float(max(rgb_err)),
                min_seg_agreement=float(min(seg_agree)))


def save_side_by_side(domain: str, scale: int = 3):
    from urlb_jax import xla_flags

    xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)
    import jax
    import jax.numpy as jnp
    from PIL import Image

    from envs import registry
    from envs.render import make_renderer

    refs = np.load(ASSETS / f"render_refs_{domain}.npz")
    if domain == "jaco":  # kinematics by MuJoCo on the CPU (jaco's MJX compile takes minutes there)
        from mujoco import mjx

        from envs import jaco

        mj_model, data = jaco.render_model_and_kinematics(refs["qpos"])
        render = make_renderer(mj_model, int(refs["camera"]))
        ours = np.asarray(jax.jit(jax.vmap(render, in_axes=(None, 0)))(mjx.put_model(mj_model), data))
    else:
        env = registry.make(registry.PRIMAL_TASKS[domain])
        render = make_renderer(env.mj_model, int(refs["camera"]))

        def one(qpos, qvel, act):
            return render(env.mjx_model, env.reset_from(qpos, qvel, act if act.shape[-1] else None).data)

        args = [jnp.asarray(refs[k], jnp.float32) for k in ("qpos", "qvel", "act")]
        ours = np.asarray(jax.jit(jax.vmap(one))(*args))
    im = np.concatenate([np.concatenate(list(refs["rgb"]), 1), np.concatenate(list(ours), 1)], 0)
    path = ASSETS.parents[1] / "docs" / "images" / f"render_{domain}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(im).resize((im.shape[1] * scale, im.shape[0] * scale), Image.NEAREST).save(path)
    print(path)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--domains", nargs="+", default=list(CAMERAS))
    parser.add_argument("--images", action="store_true", help="write the docs' side-by-side PNGs instead")
    parser.add_argument("--compare", action="store_true",
                        help="print stored refs vs the installed MuJoCo's render of the same states; write nothing")
    args = parser.parse_args()
    if args.compare:
        print(f"MuJoCo {mujoco.__version__}: stored refs vs a fresh render of the same states")
    for domain in args.domains:
        if args.compare:
            print(domain, compare_with_installed(domain))
            continue
        if args.images:
            save_side_by_side(domain)
            continue
        refs = make_refs(domain)
        path = ASSETS / f"render_refs_{domain}.npz"
        np.savez_compressed(path, **refs)
        print(f"{path}: {len(refs['rgb'])} states, {path.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
