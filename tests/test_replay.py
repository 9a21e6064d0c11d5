"""urlb_jax.replay against a numpy port of URLB's episode storage and replay_buffer.py:_sample."""

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from urlb_jax import replay

L, E, S, OBS, A, K, N, GAMMA = 7, 2, 6, 3, 2, 4, 3, 0.99


class URLBReference:
    """Episodes as URLB writes them (ReplayBufferStorage.add), FIFO eviction, and `_sample`."""

    def __init__(self, max_episodes):
        self.episodes = collections.deque(maxlen=max_episodes)  # oldest first, FIFO eviction

    def add_episode(self, obs, action, reward, discount, meta):
        # time steps 0..L, entry 0 = reset (action 0, reward 0, discount 1); float32 [T+1, ...]
        self.episodes.append(
            {
                "observation": np.asarray(obs, np.float32),
                "action": np.asarray(action, np.float32),
                "reward": np.asarray(reward, np.float32)[:, None],
                "discount": np.asarray(discount, np.float32)[:, None],
                "skill": np.asarray(meta, np.float32),
            }
        )

    @staticmethod
    def sample_at(episode, idx, nstep, gamma, skill_offset_fix=False):
        meta = episode["skill"][idx if skill_offset_fix else idx - 1]
        obs = episode["observation"][idx - 1]
        action = episode["action"][idx]
        next_obs = episode["observation"][idx + nstep - 1]
        reward = np.zeros_like(episode["reward"][idx])
        discount = np.ones_like(episode["discount"][idx])
        for i in range(nstep):
            step_reward = episode["reward"][idx + i]
            reward += discount * step_reward
            discount *= episode["discount"][idx + i] * gamma
        return obs, action, reward[0], discount[0], next_obs, meta


def _fill(num_rounds, rng, partial_steps=0):
    """Write num_rounds rounds of E episodes to both buffers, then `partial_steps` steps of an
    unfinished round (in the jax buffer only)."""
    buf = replay.init(S, L, (OBS,), A, K, E)
    ref = URLBReference(max_episodes=S - E)
    add_step = jax.jit(replay.add_step)
    for r in range(num_rounds + (partial_steps > 0)):
        steps = L if r < num_rounds else partial_steps
        obs = rng.normal(size=(L + 1, E, OBS)).astype(np.float32)
        act = np.zeros((L + 1, E, A), np.float32)
        act[1:] = rng.uniform(-1, 1, size=(L, E, A))
        rew = np.zeros((L + 1, E), np.float32)
        rew[1:] = rng.uniform(0, 1, size=(L, E))
        disc = np.ones((L + 1, E), np.float32)
        disc[1:] = rng.choice([0.0, 0.5, 1.0], size=(L, E), p=[0.2, 0.2, 0.6])
        meta = rng.normal(size=(L + 1, E, K)).astype(
            np.float32
        )  # a new meta every step: the off-by-one shows
        buf = replay.begin_episodes(buf, obs[0], meta[0])
        for t in range(1, steps + 1):
            buf = add_step(buf, jnp.int32(t), obs[t], act[t], rew[t], disc[t], meta[t])
        if r < num_rounds:
            buf = replay.end_episodes(buf)
            for e in range(E):
                ref.add_episode(obs[:, e], act[:, e], rew[:, e], disc[:, e], meta[:, e])
    return buf, ref


def _check_gather(buf, ref, skill_offset_fix=False):
    n_valid = int(buf.num_valid)
    assert n_valid == len(ref.episodes)
    slots, idxs, expect = [], [], []
    for k in range(n_valid):  # k-th most recent finished episode <-> slot cursor-1-k
        for idx in range(1, L - N + 2):
            slots.append((int(buf.cursor) - 1 - k) % S)
            idxs.append(idx)
            expect.append(
                URLBReference.sample_at(ref.episodes[-1 - k], idx, N, GAMMA, skill_offset_fix)
            )
    got = replay.gather(buf, jnp.array(slots), jnp.array(idxs), N, GAMMA, skill_offset_fix)
    for j, name in enumerate(("obs", "action", "reward", "discount", "next_obs", "skill")):
        want = np.stack([e[j] for e in expect])
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), want, rtol=1e-6, atol=1e-7, err_msg=name
        )
    assert got.reward.shape == got.discount.shape == (len(slots),)


@pytest.mark.parametrize(
    "num_rounds", [1, 2, 5]
)  # 5 rounds = 10 episodes > 6 slots: cursor wraps, FIFO eviction
@pytest.mark.parametrize("skill_offset_fix", [False, True])
def test_gather_matches_urlb(num_rounds, skill_offset_fix):
    buf, ref = _fill(num_rounds, np.random.default_rng(num_rounds), partial_steps=3)
    assert int(buf.cursor) == (num_rounds * E) % S
    assert int(buf.num_valid) == min(num_rounds * E, S - E)
    _check_gather(buf, ref, skill_offset_fix)


def test_entry_zero_and_layout():
    buf, ref = _fill(1, np.random.default_rng(0))
    for e in range(E):
        ep = ref.episodes[e]
        np.testing.assert_array_equal(buf.obs[e], ep["observation"])
        np.testing.assert_array_equal(buf.action[e, 0], 0.0)
        assert float(buf.reward[e, 0]) == 0.0 and float(buf.discount[e, 0]) == 1.0
        np.testing.assert_array_equal(buf.skill[e], ep["skill"])


def test_sample_uniform_and_never_in_progress():
    buf, _ = _fill(4, np.random.default_rng(1), partial_steps=4)  # 8 episodes into 6 slots, wrapped
    c, nv = int(buf.cursor), int(buf.num_valid)
    valid = {(c - 1 - k) % S for k in range(nv)}
    in_progress = {(c + e) % S for e in range(E)}
    assert valid.isdisjoint(in_progress) and len(valid) == S - E
    n = 40_000
    slot, idx = jax.jit(replay.sample_indices, static_argnums=(2, 3))(buf, jax.random.key(0), n, N)
    slot, idx = np.asarray(slot), np.asarray(idx)
    assert set(slot.tolist()) == valid
    counts = np.bincount(slot, minlength=S)[sorted(valid)]
    np.testing.assert_allclose(counts / n, 1 / nv, atol=5 * np.sqrt(1 / nv / n))
    assert idx.min() == 1 and idx.max() == L - N + 1
    idx_counts = np.bincount(idx, minlength=L - N + 2)[1:]
    np.testing.assert_allclose(
        idx_counts / n, 1 / (L - N + 1), atol=5 * np.sqrt(1 / (L - N + 1) / n)
    )
    # sample is gather at those indices
    b = replay.sample(buf, jax.random.key(0), n, N, GAMMA)
    g = replay.gather(buf, jnp.asarray(slot), jnp.asarray(idx), N, GAMMA)
    jax.tree.map(np.testing.assert_array_equal, b, g)


def test_first_round_only_finished_slots():
    buf, _ = _fill(
        1, np.random.default_rng(2), partial_steps=L
    )  # second round fully written but not ended
    slot, _ = replay.sample_indices(buf, jax.random.key(1), 2000, N)
    assert set(np.asarray(slot).tolist()) == set(range(E))


def test_sample_vmapped_over_seeds():
    bufs = [_fill(2, np.random.default_rng(s))[0] for s in (3, 4)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *bufs)
    keys = jax.random.split(jax.random.key(5), 2)
    out = jax.jit(jax.vmap(lambda b, k: replay.sample(b, k, 16, N, GAMMA)))(stacked, keys)
    for s in range(2):
        alone = replay.sample(bufs[s], keys[s], 16, N, GAMMA)
        jax.tree.map(lambda a, b, s=s: np.testing.assert_allclose(a[s], b, rtol=1e-6), out, alone)


def test_add_step_is_slice_update():
    buf = replay.init(S, L, (OBS,), A, K, E)
    args = (jnp.zeros((E, OBS)), jnp.zeros((E, A)), jnp.zeros(E), jnp.ones(E), jnp.zeros((E, K)))
    text = str(jax.make_jaxpr(replay.add_step)(buf, jnp.int32(1), *args))
    assert "dynamic_update_slice" in text and "scatter" not in text


def test_init_validates():
    with pytest.raises(ValueError, match="multiple of num_envs"):
        replay.init(7, L, (OBS,), A, K, 2)
    buf = replay.init(8, L, 5, A, 0, 4, obs_dtype=jnp.uint8)
    assert (
        buf.obs.shape == (8, L + 1, 5)
        and buf.obs.dtype == jnp.uint8
        and buf.skill.shape == (8, L + 1, 0)
    )


def test_memory_bytes():
    assert 120e6 < replay.memory_bytes(10**6, 1000, 24, 6) < 135e6  # walker
    assert replay.slots_for(10**6, 1000, 4) == 1004


def test_running_episodes_sampled_only_where_their_n_steps_are_written():
    """include_running (not URLB): uniform over finished transitions and the in-progress slots' complete
    n-step windows; those windows read only entries already written (same data as once finished)."""
    partial = 5  # 5 of L=7 steps written: windows idx 1..3 (idx + N - 1 <= 5)
    buf, _ = _fill(4, np.random.default_rng(1), partial_steps=partial)  # wrapped ring, as above
    done, _ = _fill(5, np.random.default_rng(1))  # the same data, the 5th round ended
    c, nv = int(buf.cursor), int(buf.num_valid)
    assert int(buf.written) == partial
    finished = {(c - 1 - k) % S: L - N + 1 for k in range(nv)}
    running = {(c + e) % S: partial - N + 1 for e in range(E)}
    allowed = {(s, i) for d in (finished, running) for s, m in d.items() for i in range(1, m + 1)}
    n = 60_000
    sample = jax.jit(replay.sample_indices, static_argnums=(2, 3, 4))
    slot, idx = (np.asarray(x) for x in sample(buf, jax.random.key(3), n, N, True))
    pairs = collections.Counter(zip(slot.tolist(), idx.tolist()))
    assert set(pairs) == allowed  # every complete window, nothing else
    p = 1 / len(allowed)
    freq = np.array([pairs[a] for a in sorted(allowed)]) / n
    np.testing.assert_allclose(freq, p, atol=5 * np.sqrt(p / n))
    run_slot = np.array([s for s in running for _ in range(partial - N + 1)])
    run_idx = np.array([i for _ in running for i in range(1, partial - N + 2)])
    got = replay.gather(buf, jnp.asarray(run_slot), jnp.asarray(run_idx), N, GAMMA)
    want = replay.gather(done, jnp.asarray(run_slot), jnp.asarray(run_idx), N, GAMMA)
    jax.tree.map(np.testing.assert_array_equal, got, want)


def test_running_episodes_before_the_first_finished_one():
    buf, _ = _fill(0, np.random.default_rng(4), partial_steps=N - 1)
    assert not bool(replay.sampleable(buf, N, include_running=True))
    buf, _ = _fill(0, np.random.default_rng(4), partial_steps=N)
    assert bool(replay.sampleable(buf, N, include_running=True))
    assert not bool(replay.sampleable(buf, N))  # URLB's rule: finished episodes only
    slot, idx = replay.sample_indices(buf, jax.random.key(0), 500, N, include_running=True)
    assert set(np.asarray(slot).tolist()) == set(range(E)) and set(np.asarray(idx).tolist()) == {1}
    # a new episode starts with nothing written
    assert int(replay.begin_episodes(buf, jnp.zeros((E, OBS)), jnp.zeros((E, K))).written) == 0


@pytest.mark.parametrize("include_running", [False, True])
def test_sampleable_after_matches_the_buffer_at_every_step(include_running):
    """The pipeline's update gate (a function of the step count, so it stays a lax.cond under vmap)
    equals `sampleable` of a buffer written the pipeline's way, step by step over wrap-arounds."""
    buf = replay.init(S, L, (OBS,), A, K, E)
    buf = replay.begin_episodes(buf, jnp.zeros((E, OBS)), jnp.zeros((E, K)))
    add_step = jax.jit(replay.add_step)
    zeros = (jnp.zeros((E, OBS)), jnp.zeros((E, A)), jnp.zeros((E,)), jnp.ones((E,)), jnp.zeros((E, K)))
    steps = 0
    assert bool(replay.sampleable(buf, N, include_running)) == bool(
        replay.sampleable_after(steps, L, N, include_running))
    for _ in range(3 * L + 2):
        buf = add_step(buf, jnp.int32(steps % L + 1), *zeros)
        if steps % L == L - 1:
            buf = replay.end_episodes(buf)
            buf = replay.begin_episodes(buf, zeros[0], zeros[4])
        steps += 1
        assert bool(replay.sampleable(buf, N, include_running)) == bool(
            replay.sampleable_after(steps, L, N, include_running)), steps
