"""Walker and quadruped vs dm_control: observations, rewards, short trajectories and reset distributions (CPU).

One env per domain and settings (module fixtures), so each jitted function compiles once; the task is data
(`task_id`), so every task runs through the same compiled functions.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs
from envs import dmc_reference, quadruped
from envs.quadruped import make_height_fn

TASKS = [t for t in envs.TASKS if t.split("_")[0] in ("walker", "quadruped")]
SEEDS = (0, 1)
STEPS = 20
# "dmc" settings: MJX runs float32, MuJoCo float64; a falling walker/quadruped under random actions amplifies
# the rounding (chaos), so the bound is loose after 20 steps and tight after 1 (measured: docs/ENVIRONMENTS.md).
ATOL_1, ATOL_5, ATOL_20, REWARD_ATOL = 1e-4, 0.05, 3.0, 0.02


@pytest.fixture(scope="module")
def references():
    """dm_control rollouts of every task x seed under the same random actions."""
    refs = {}
    for task in TASKS:
        n_act = 6 if task.startswith("walker") else 12
        actions = np.random.default_rng(1).uniform(-1, 1, (len(SEEDS), STEPS, n_act)).astype(np.float32)
        refs[task] = actions, [dmc_reference.rollout(task, s, actions[i]) for i, s in enumerate(SEEDS)]
    return refs


# dm_control's own solver settings compile ~2 min more on CPU: outside the default CI run (-m slow runs them)
@pytest.fixture(scope="module", params=[pytest.param("dmc", marks=pytest.mark.slow), "fast"])
def results(request, references):
    """Per settings and domain: one jitted call over every (task, seed) episode of that domain:
    reset_from's obs and reward, then 20 steps' obs and rewards. Returns {task: (ours, dm_control)}."""
    out = {"settings": request.param, "env": {}}
    for domain in ("walker", "quadruped"):
        env = envs.make(envs.registry.PRIMAL_TASKS[domain], settings=request.param)
        out["env"][domain] = env

        def episode(qpos, qvel, act, task_id, actions, env=env):
            state = env.reset_from(qpos, qvel, act, task_id=task_id)

            def body(state, a):
                state = env.step(state, a)
                return state, (state.obs, state.reward)

            _, (obs, reward) = jax.lax.scan(body, state, actions)
            return state.obs, env._reward(state.data, state.task_id), obs, reward

        tasks = [t for t in TASKS if t.startswith(domain)]
        rolls = [r for t in tasks for r in references[t][1]]
        qpos, qvel, act = (np.stack([r[0][j] for r in rolls]).astype(np.float32) for j in range(3))
        task_id = np.repeat([env.tasks.index(t.split("_", 1)[1]) for t in tasks], len(SEEDS)).astype(np.int32)
        actions = np.concatenate([references[t][0] for t in tasks])
        ours = jax.device_get(jax.jit(jax.vmap(episode))(qpos, qvel, act, task_id, actions))
        for i, t in enumerate(tasks):
            sl = slice(i * len(SEEDS), (i + 1) * len(SEEDS))
            out[t] = tuple(np.asarray(x[sl]) for x in ours), references[t][1]
    return out


@pytest.mark.parametrize("task", TASKS)
def test_reset_from_matches_dm_control(task, results):
    (obs0, reward0, _, _), rolls = results[task]
    np.testing.assert_allclose(obs0, np.stack([r[2][0] for r in rolls]), atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(reward0, [r[1] for r in rolls], atol=1e-5)


@pytest.mark.parametrize("task", TASKS)
def test_trajectory_close_to_dm_control(task, results):
    settings = results["settings"]
    (_, _, obs, reward), rolls = results[task]
    err = np.abs(obs - np.stack([r[2][1:] for r in rolls])).max(-1)  # [seed, step]
    rerr = np.abs(reward - np.stack([r[3] for r in rolls])).max()
    print(f"{task} {settings}: obs err 1/5/20 steps {err[:, 0].max():.2g} {err[:, 4].max():.2g} "
          f"{err[:, -1].max():.2g}, reward err {rerr:.2g}")
    assert np.all(np.isfinite(obs))
    if settings == "dmc":
        assert err[:, 0].max() < ATOL_1
        assert err[:, 4].max() < ATOL_5
        assert err.max() < ATOL_20
        assert rerr < REWARD_ATOL
    else:  # the default ("fast") setting: see docs/ENVIRONMENTS.md for the measured errors
        assert err[:, 0].max() < 1e-2
        assert err.max() < 10.0
        assert rerr < 0.2


def _dmc_resets(task, n):
    ref = dmc_reference.Reference(task, seed=123)
    return np.stack([ref.reset()[0] for _ in range(n)])


def test_walker_reset_distribution():
    env = envs.make("walker_stand")
    qpos = np.asarray(jax.jit(jax.vmap(lambda k: env.reset(k).data.qpos))(jax.random.split(jax.random.key(0), 2000)))
    ref = _dmc_resets("walker_stand", 300)
    np.testing.assert_array_equal(qpos[:, :2], 0.0)  # rootz, rootx are not randomised
    lo = np.where(env.mj_model.jnt_limited, env.mj_model.jnt_range[:, 0], -np.pi)
    hi = np.where(env.mj_model.jnt_limited, env.mj_model.jnt_range[:, 1], np.pi)
    assert np.all(qpos[:, 2:] >= lo[2:]) and np.all(qpos[:, 2:] <= hi[2:])
    assert np.all(ref[:, 2:] >= lo[2:]) and np.all(ref[:, 2:] <= hi[2:])
    # uniform on each range: means agree within ~4 standard errors of the dm_control sample
    se = (hi[2:] - lo[2:]) / np.sqrt(12 * len(ref))
    np.testing.assert_array_less(np.abs(qpos[:, 2:].mean(0) - ref[:, 2:].mean(0)), 4 * se)
    np.testing.assert_allclose(qpos[:, 2:].std(0), (hi[2:] - lo[2:]) / np.sqrt(12), rtol=0.05)


def test_quadruped_reset_distribution():
    env = envs.make("quadruped_walk")
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 2000))
    qpos, obs = np.asarray(states.data.qpos), np.asarray(states.obs)
    ref = _dmc_resets("quadruped_walk", 300)
    np.testing.assert_array_equal(qpos[:, :2], 0.0)
    np.testing.assert_array_equal(qpos[:, 7:], 0.0)
    np.testing.assert_allclose(np.linalg.norm(qpos[:, 3:7], axis=1), 1.0, atol=1e-5)
    upright = obs[:, 47]  # torso xmat zz: uniform on [-1, 1] for a uniform rotation
    assert abs(upright.mean()) < 0.05 and abs(upright.var() - 1 / 3) < 0.03
    # initial height: same distribution as dm_control's (two-sample KS) and on its 0.01 grid
    z, z_ref = qpos[:, 2], ref[:, 2]
    assert np.allclose(np.round(z / 0.01) * 0.01, z, atol=1e-5)
    grid = np.sort(np.concatenate([z, z_ref]))
    ks = np.abs(np.searchsorted(np.sort(z), grid, "right") / len(z)
                - np.searchsorted(np.sort(z_ref), grid, "right") / len(z_ref)).max()
    assert ks < 1.63 * np.sqrt((len(z) + len(z_ref)) / (len(z) * len(z_ref)))  # alpha = 0.01
    assert abs(z.mean() - z_ref.mean()) < 0.02
    # dm_control's full contact set: no contact at the reset height, a contact 0.01 lower (when above 0)
    model = dmc_reference.Reference("quadruped_walk", seed=0).physics.model.ptr
    data = mujoco.MjData(model)
    for q in qpos[:50].astype(np.float64):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        assert data.ncon == 0
        if q[2] > 0.005:
            data.qpos[2] = q[2] - 0.01
            mujoco.mj_forward(model, data)
            assert data.ncon > 0


def test_quadruped_height_search_is_dm_controls():
    """The analytic height equals dm_control's `_find_non_contacting_height` for its own orientations."""
    ref = dmc_reference.Reference("quadruped_walk", seed=7)
    qpos = np.stack([ref.reset()[0] for _ in range(100)])
    height_np = make_height_fn(ref.physics.model.ptr, np)
    np.testing.assert_array_equal([height_np(q[3:7]) for q in qpos], qpos[:, 2])
    height_jnp = jax.jit(jax.vmap(make_height_fn(ref.physics.model.ptr, jnp)))
    np.testing.assert_allclose(height_jnp(jnp.asarray(qpos[:, 3:7], jnp.float32)), qpos[:, 2], atol=1e-6)


def test_quadruped_legs_do_not_sink_into_the_floor(results):
    """Under every setting the thighs, shins and feet stand on the floor, as in dm_control (the `fast` pruning
    before 2026-12-21 let only toes and torso touch it, and the legs sank up to 0.34 m under random actions)."""
    env = results["env"]["quadruped"]
    rng = np.random.default_rng(0)
    actions = np.repeat(rng.uniform(-1, 1, (10, 4, env.action_size)), 10, axis=0).astype(np.float32)  # held 10

    def step(state, action):
        state = jax.vmap(env.step)(state, action)
        return state, state.data.qpos

    @jax.jit
    def rollout(key, actions):  # actions [steps, envs, nu] -> qpos [steps, envs, nq]
        state = jax.vmap(env.reset)(jax.random.split(key, actions.shape[1]))
        return jax.lax.scan(step, state, actions)[1]

    qpos = np.asarray(rollout(jax.random.key(0), jnp.asarray(actions)))[::2].reshape(-1, env.mj_model.nq)
    floor_depth, _ = quadruped.contact_depths(qpos)  # per geom, under dm_control's full contact set
    depth = np.max([d for name, d in floor_depth.items() if name.startswith(("thigh", "shin", "foot"))], axis=0)
    print(f"{results['settings']}: leg depth max {depth.max():.3f} m, >1 cm in {np.mean(depth > 0.01):.1%}")
    # dm_control itself: 0.022 m at most, >1 cm in 0.5% of 16,000 states (scripts/quadruped_contact_check.py)
    assert depth.max() < 0.05 and np.mean(depth > 0.01) < 0.05


def test_quadruped_100_steps_stay_on_dm_controls_trajectory(results):
    """After 100 steps in contact, hinge angles still match dm_control's (Newton 4 iterations, `fast` before
    2026-12-21, were 0.024 rad off here; 5 or more match dm_control's own settings to 5e-6:
    docs/ENVIRONMENTS.md "Quadruped legs and the floor")."""
    env = results["env"]["quadruped"]
    steps = 100
    actions = np.random.default_rng(0).uniform(-1, 1, (4, steps, env.action_size)).astype(np.float32)
    refs = [dmc_reference.rollout(t, seed, actions[i]) for i, (t, seed) in
            enumerate([("quadruped_walk", 0), ("quadruped_walk", 1), ("quadruped_jump", 0), ("quadruped_jump", 1)])]
    start = [np.stack([r[0][j] for r in refs]).astype(np.float32) for j in range(3)]

    def step(state, action):
        state = jax.vmap(env.step)(state, action)
        return state, state.obs

    @jax.jit
    def rollout(qpos, qvel, act, actions):  # actions [B, T, nu] -> obs [B, T, 78]
        state = jax.vmap(env.reset_from)(qpos, qvel, act)
        return jnp.swapaxes(jax.lax.scan(step, state, jnp.swapaxes(actions, 0, 1))[1], 0, 1)

    obs = np.asarray(rollout(*start, actions))
    hinge_err = np.abs(obs[:, -1, :16] - np.stack([r[2][-1, :16] for r in refs])).max()
    print(f"{results['settings']}: hinge qpos error after {steps} steps {hinge_err:.2g} rad")
    # Under the project's XLA flags (tests/conftest.py): 5/5 gives 7.2e-6, 4/4 0.011. Without them one of these
    # episodes drifts to 3e-3 whatever the iteration count (float32 rounding, measured 2026-12-21).
    assert hinge_err < 1e-3
