"""The Env contract on walker (fast to compile): errors, batching, action clipping, NaN, time limit, auto-reset."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.base import auto_reset_step

B = 4


@pytest.fixture(scope="module")
def env():
    return envs.make("walker_walk", action_repeat=50)  # 20 agent steps per 1000-frame episode


@pytest.fixture(scope="module")
def auto(env):
    """jit(vmap(auto_reset_step)): one compile of the step (and the reset inside it) for every test here."""
    return jax.jit(jax.vmap(lambda s, a: auto_reset_step(env, s, a)))


@pytest.fixture(scope="module")
def batched(env, auto):
    """(reset, step): the step is auto_reset_step's `stepped` (env.step itself), so it shares auto's compile."""
    return jax.jit(jax.vmap(env.reset)), lambda s, a: auto(s, a)[1]


@pytest.mark.parametrize("kwargs, match", [
    (dict(task="walker_moonwalk"), "walker_stand"),
    (dict(task="cheetah_run"), "quadruped_walk"),
    (dict(task="walker_walk", obs_type="rgb"), "states"),
    (dict(task="walker_walk", settings="slow"), "dmc"),
    (dict(task="walker_walk", frame_stack=3), "action_repeat"),
    (dict(task="walker_walk", action_repeat=7), "divide"),
])
def test_make_rejects_unknown_choices(kwargs, match):
    with pytest.raises(ValueError, match=match):
        envs.make(**kwargs)


def test_batched_reset_step_shapes_and_ranges(env, batched):
    reset, step = batched
    quad = envs.make("quadruped_walk")
    assert (env.observation_shape, env.action_size) == ((24,), 6)
    assert (quad.observation_shape, quad.action_size) == ((78,), 12)
    state = reset(jax.random.split(jax.random.key(0), B))
    assert state.obs.shape == (B, 24) and state.obs.dtype == jnp.float32
    for i in range(3):
        a = jax.random.uniform(jax.random.key(i), (B, 6), minval=-1, maxval=1)
        state = step(state, a)
        assert np.all(np.isfinite(state.obs)) and state.obs.shape == (B, 24)
        assert np.all((state.reward >= 0) & (state.reward <= env.action_repeat))  # sum of 50 rewards in [0, 1]
        assert np.all(state.step == (i + 1) * env.action_repeat)
        assert np.all(state.discount == 1.0) and not np.any(state.done)


def test_out_of_range_actions_are_clipped(env, batched):
    reset, step = batched
    state = reset(jax.random.split(jax.random.key(1), B))
    a = 3.0 * jax.random.normal(jax.random.key(2), (B, 6))
    wild, clipped = step(state, a), step(state, jnp.clip(a, -1, 1))
    np.testing.assert_array_equal(wild.obs, clipped.obs)
    np.testing.assert_array_equal(wild.reward, clipped.reward)


def test_nan_action_ends_only_that_episode(env, batched):
    reset, step = batched
    state = reset(jax.random.split(jax.random.key(3), B))
    a = jax.random.uniform(jax.random.key(4), (B, 6), minval=-1, maxval=1)
    ref = step(state, a)
    out = step(state, a.at[1, 2].set(jnp.nan))
    assert bool(out.done[1]) and float(out.reward[1]) == 0.0 and float(out.discount[1]) == 0.0
    assert np.all(np.isfinite(out.obs)) and np.all(np.isfinite(out.data.qpos))
    np.testing.assert_array_equal(out.obs[1], state.obs[1])  # the last finite state is kept
    others = np.array([0, 2, 3])
    np.testing.assert_array_equal(out.obs[others], ref.obs[others])
    np.testing.assert_array_equal(out.reward[others], ref.reward[others])
    assert not np.any(out.done[others]) and np.all(out.discount[others] == 1.0)
    again = step(out, a)  # stepping a finished episode is a no-op with reward 0
    assert float(again.reward[1]) == 0.0 and bool(again.done[1])
    np.testing.assert_array_equal(again.obs[1], out.obs[1])


def test_time_limit_and_auto_reset(env, batched, auto):
    reset, _ = batched
    state = reset(jax.random.split(jax.random.key(5), B))
    a = jnp.zeros((B, 6))
    for i in range(env.episode_length):  # 20 agent steps x 50 frames = 1000 frames
        assert not np.any(state.done)
        state, stepped = auto(state, a)
    assert env.episode_length * env.action_repeat == env.episode_frames == 1000
    assert np.all(stepped.done) and np.all(stepped.step == 1000) and np.all(stepped.discount == 1.0)
    # the next state is a fresh episode from the env's key: step 0, not done, a reset observation
    assert np.all(state.step == 0) and not np.any(state.done)
    fresh = reset(jax.random.split(jax.random.key(5), B))
    assert not np.allclose(state.obs, fresh.obs)  # a new draw, not the first episode again
    np.testing.assert_array_equal(state.obs[:, 15:], 0.0)  # qvel = 0 at reset
    np.testing.assert_allclose(state.data.qpos[:, :2], 0.0)
