"""envs/render.py and envs/pixels.py against MuJoCo's own renderer (stored references, no GL needed).

References: scripts/make_render_refs.py (mujoco.Renderer, 84x84, URLB cameras) on dm_control states.
"""
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import registry
from envs.base import auto_reset_step
from envs.pixels import PixelEnv
from envs.render import make_renderer

ASSETS = pathlib.Path(__file__).resolve().parents[1] / "envs" / "assets"
IOU_MIN = {"walker": 0.9, "quadruped": 0.9, "jaco": 0.8}
COLOUR_ERR_MAX = {"walker": 12.0, "quadruped": 12.0, "jaco": 12.0}  # mean |ours - MuJoCo| per channel, 0..255


@functools.cache
def _rendered(domain):
    env = registry.make(registry.PRIMAL_TASKS[domain])
    refs = dict(np.load(ASSETS / f"render_refs_{domain}.npz"))
    render = make_renderer(env.mj_model, int(refs["camera"]))

    def one(qpos, qvel, act):
        data = env.reset_from(qpos, qvel, act if act.shape[-1] else None).data
        return render.with_segmentation(env.mjx_model, data)

    f = jax.jit(jax.vmap(one))
    args = [jnp.asarray(refs[k], jnp.float32) for k in ("qpos", "qvel", "act")]
    rgb, seg = f(*args)
    rgb2, seg2 = f(*args)
    return env, refs, np.asarray(rgb), np.asarray(seg), np.asarray(rgb2), np.asarray(seg2)


def _agent_mask(seg, bodyid):
    return (seg >= 0) & (bodyid[np.maximum(seg, 0)] > 0)


@pytest.mark.parametrize("domain", ["walker", "quadruped"])
def test_matches_mujoco(domain):
    _, refs, rgb, seg, _, _ = _rendered(domain)
    bodyid = refs["geom_bodyid"]
    ious, errs = [], []
    for i in range(len(rgb)):
        ours, theirs = _agent_mask(seg[i], bodyid), _agent_mask(refs["seg"][i], bodyid)
        ious.append((ours & theirs).sum() / (ours | theirs).sum())
        errs.append(np.abs(rgb[i].astype(np.float64) - refs["rgb"][i]).mean())
    print(f"{domain}: agent IoU per state {np.round(ious, 3)} (min {min(ious):.3f}); "
          f"mean colour error {np.mean(errs):.2f}/255 (per state {np.round(errs, 1)})")
    assert min(ious) >= IOU_MIN[domain]
    assert np.mean(errs) <= COLOUR_ERR_MAX[domain]
    # the background (skybox) and floor geoms agree with MuJoCo's segmentation almost everywhere
    assert np.mean((seg < 0) == (refs["seg"] < 0)) > 0.97


@pytest.mark.parametrize("domain", ["walker", "quadruped"])
def test_deterministic_finite_shapes(domain):
    env, refs, rgb, seg, rgb2, seg2 = _rendered(domain)
    assert rgb.shape == (len(refs["qpos"]), 84, 84, 3) and rgb.dtype == np.uint8
    assert seg.shape == (len(refs["qpos"]), 84, 84) and seg.dtype == np.int32
    assert seg.min() >= -1 and seg.max() < env.mj_model.ngeom
    np.testing.assert_array_equal(rgb, rgb2)
    np.testing.assert_array_equal(seg, seg2)
    assert rgb.std() > 10  # not a blank image


def test_pixel_env_frame_stack_across_resets():
    """URLB FrameStack: reset repeats the first frame 3x; each step drops the oldest frame; an
    auto-reset starts a fresh stack. Batched with jit(vmap)."""
    env = PixelEnv(registry.make("walker_walk", action_repeat=2))
    assert env.observation_shape == (9, 84, 84) and env.action_repeat == 2
    keys = jax.random.split(jax.random.key(0), 2)
    state = jax.jit(jax.vmap(env.reset))(keys)
    assert state.obs.shape == (2, 9, 84, 84) and state.obs.dtype == jnp.uint8
    obs0 = np.asarray(state.obs)
    for k in (0, 1):
        np.testing.assert_array_equal(obs0[k, 0:3], obs0[k, 3:6])
        np.testing.assert_array_equal(obs0[k, 0:3], obs0[k, 6:9])
    # the newest frame is the renderer's image of the state's data (HWC -> CHW)
    frame = make_renderer(env.mj_model, 0)(env.mjx_model, jax.tree.map(lambda x: x[0], state.data))
    diff = np.abs(obs0[0, 6:9].astype(int) - np.transpose(np.asarray(frame), (2, 0, 1)))
    assert diff.max() <= 2 and np.mean(diff > 0) < 0.01  # vmapped vs single: float rounding only
    # env 0 is one agent step from its time limit, env 1 is mid-episode
    state = state.replace(step=jnp.asarray([env.episode_frames - 2, 0], jnp.int32))
    step = jax.jit(jax.vmap(functools.partial(auto_reset_step, env)))
    actions = jnp.ones((2, env.action_size))
    nxt, stepped = step(state, actions)
    new, last = np.asarray(nxt.obs), np.asarray(stepped.obs)
    assert bool(stepped.done[0]) and not bool(stepped.done[1])
    for k in (0, 1):  # the stepped obs shifts the stack by one frame
        np.testing.assert_array_equal(last[k, 0:6], obs0[k, 3:9])
        assert not np.array_equal(last[k, 6:9], obs0[k, 6:9])
    np.testing.assert_array_equal(new[0, 0:3], new[0, 3:6])  # fresh stack after the auto-reset
    np.testing.assert_array_equal(new[0, 0:3], new[0, 6:9])
    assert int(nxt.step[0]) == 0
    np.testing.assert_array_equal(new[1], last[1])
    assert nxt.info["state_obs"].shape == (2, 24)
    nxt2, _ = step(nxt, actions)  # the stack keeps rolling from the auto-reset state
    np.testing.assert_array_equal(np.asarray(nxt2.obs)[0, 0:6], new[0, 3:9])


@functools.cache
def _rendered_jaco():
    """Jaco: the MJX model's kinematics by MuJoCo on the CPU (mj_forward, then mjx.put_data), so only the
    renderer compiles here (jaco's MJX physics takes minutes to compile on CPU)."""
    from mujoco import mjx

    from envs import jaco

    refs = dict(np.load(ASSETS / "render_refs_jaco.npz"))
    mj_model, data = jaco.render_model_and_kinematics(refs["qpos"])
    render = make_renderer(mj_model, int(refs["camera"]))
    m = mjx.put_model(mj_model)
    rgb, seg = jax.jit(jax.vmap(render.with_segmentation, in_axes=(None, 0)))(m, data)
    return refs, np.asarray(rgb), np.asarray(seg)


def test_jaco_matches_mujoco():
    """The arm's meshes are drawn as convex hulls of 48 of their hull vertices (envs/render.py)."""
    refs, rgb, seg = _rendered_jaco()
    agent = refs["agent_geoms"]
    ious, errs = [], []
    for i in range(len(rgb)):
        ours, theirs = (seg[i] >= 0) & agent[np.maximum(seg[i], 0)], (refs["seg"][i] >= 0) & agent[
            np.maximum(refs["seg"][i], 0)]
        ious.append((ours & theirs).sum() / max((ours | theirs).sum(), 1))
        errs.append(np.abs(rgb[i].astype(np.float64) - refs["rgb"][i]).mean())
    print(f"jaco: arm IoU per state {np.round(ious, 3)} (min {min(ious):.3f}); "
          f"mean colour error {np.mean(errs):.2f}/255 (per state {np.round(errs, 1)})")
    assert min(ious) >= IOU_MIN["jaco"]
    assert np.mean(errs) <= COLOUR_ERR_MAX["jaco"]


def test_hull_blocks_match_one_pass():
    """The face-block scan of `_hull_t` (bounded memory) gives the entry distances of all faces at once,
    also when the block size leaves padding faces."""
    from envs.render import _INF, _hull_t, hull_planes

    rng = np.random.default_rng(0)
    hulls = [hull_planes(rng.normal(size=(60, 3)) * s) for s in (0.5, 1.0, 2.0)]
    F = max(len(h) for h in hulls)
    planes = np.tile(np.asarray([0, 0, 0, -1], np.float32), (3, F, 1))
    for i, h in enumerate(hulls):
        planes[i, :len(h)] = h
    o = jnp.asarray(rng.normal(size=(500, 3, 3)) * 4, jnp.float32)  # ray origins in each hull's frame
    d = jnp.asarray(rng.normal(size=(500, 3, 3)), jnp.float32)
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    one_pass = _hull_t(o, d, jnp.asarray(planes), faces_per_step=F)
    for k in (1, 7, 23):
        np.testing.assert_array_equal(_hull_t(o, d, jnp.asarray(planes), faces_per_step=k), one_pass)
    hit = one_pass < _INF / 2
    assert 0.05 < float(hit.mean()) < 0.95  # the rays both hit and miss
