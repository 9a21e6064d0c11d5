"""Episode-major replay ring buffer with URLB's n-step sampling (url_benchmark replay_buffer.py).

One slot holds one episode of one env, laid out like URLB's episode file: L+1 entries, entry 0
the reset step (reset obs, action 0, reward 0, discount 1, reset meta), entry j >= 1 the step
taken by action j together with the meta that chose it. The E envs of a seed write in lockstep
into the E consecutive slots starting at `cursor`; those in-progress slots are never sampled
(URLB samples finished episodes only) unless `include_running` asks for their written steps (below).
Finished episodes are evicted FIFO.

Sampling (replay_buffer.py:_sample): an episode uniformly among the finished slots (not
length-weighted; all episodes have length L here anyway), idx ~ U{1, ..., L-n+1}, then
    obs = o[idx-1], action = a[idx], next_obs = o[idx+n-1],
    skill = meta[idx-1]  (URLB quirk: off by one; skill_offset_fix=True gives meta[idx]),
    reward, discount: `reward += discount * r[idx+i]; discount *= d[idx+i] * gamma`, i < n.
URLB's 4 loader workers (each with a quarter of the capacity) and their fetch lag are not
reproduced: we sample uniformly from the most recent finished episodes, which has the same
statistics (SPEC §6.4).

`include_running=True` (PipelineConfig.sample_running_episodes; not URLB): also sample the in-progress
episodes' transitions whose n steps are all written (idx + n - 1 <= `written`), uniformly over all
sampleable transitions. Why: with E envs in lockstep an episode takes L vector steps = L*E/2 updates to
finish, so under URLB's rule the newest sampleable data is that old (8,000 updates at E = 16, against
500 at URLB's E = 1), and learning advances in steps of E*L frames (docs/RESULTS.md, walker).

Memory per seed for 1M sampleable float32-state transitions, `memory_bytes(...)` with E = 1 and
no skill (L = 1000 and S = 1000 + E slots; jaco L = 250 and S = 4000 + E):
    walker    (obs 24, action 6):  ~128 MB
    quadruped (obs 78, action 12): ~369 MB
    jaco      (obs 55, action 9):  ~265 MB
A skill adds 4 * skill_dim bytes per transition (DIAYN 16: +64 MB, APS 10: +40 MB, SMM 4:
+16 MB). Storing each obs once (next_obs = o[idx+n-1]) halves a transition buffer's obs memory.

Pixels (`frame_stack=k`): each entry stores only the newest uint8 frame [C/k, H, W] of the env's stacked
obs, and `gather` rebuilds the stack of entry j from frames max(j-k+1, 0) .. j, which is exactly URLB's
FrameStack (the reset frame repeated at the start of an episode). At 84x84 that is 21,168 bytes per
transition instead of 63,504: 1M transitions ~21.2 GB per seed, 100k ~2.1 GB (`memory_bytes`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from urlb_jax.types import Array, Batch, PRNGKey


@struct.dataclass
class ReplayState:
    obs: Array  # [S, L+1, *obs_shape]; entry 0 = reset obs
    action: Array  # [S, L+1, A]; entry 0 = 0
    reward: Array  # [S, L+1]; entry 0 = 0
    discount: Array  # [S, L+1]; entry 0 = 1
    skill: Array  # [S, L+1, skill_dim]; entry j >= 1: the meta that chose action j; 0: reset meta
    cursor: Array  # int32, first slot of the E in-progress episodes (a multiple of E)
    num_valid: Array  # int32, finished slots that can be sampled, <= S - E
    written: Array  # int32, entries 1..written of the E in-progress slots hold this episode's steps
    num_envs: int = struct.field(pytree_node=False, default=1)
    frame_stack: int = struct.field(pytree_node=False, default=1)  # >1: obs holds single frames

    @property
    def num_slots(self) -> int:
        return self.reward.shape[0]

    @property
    def episode_len(self) -> int:
        return self.reward.shape[1] - 1


def init(
    num_slots: int,
    episode_len: int,
    obs_shape,
    action_dim: int,
    skill_dim: int,
    num_envs: int,
    obs_dtype=jnp.float32,
    frame_stack: int = 1,
) -> ReplayState:
    """An empty buffer of `num_slots` episodes of `episode_len` agent steps from `num_envs` envs.

    num_slots must be a multiple of num_envs and at least 2 * num_envs (E slots are in progress).
    frame_stack k > 1: obs_shape is the stacked (k*C, H, W) and only the newest C channels are stored.
    """
    if num_envs < 1 or num_slots % num_envs != 0:
        raise ValueError(
            f"num_slots ({num_slots}) must be a positive multiple of num_envs ({num_envs})"
        )
    if num_slots < 2 * num_envs:
        raise ValueError(
            f"num_slots ({num_slots}) must be >= 2 * num_envs ({num_envs}): E slots are in progress"
        )
    obs_shape = (int(obs_shape),) if np.ndim(obs_shape) == 0 else tuple(int(d) for d in obs_shape)
    if frame_stack > 1:
        if len(obs_shape) != 3 or obs_shape[0] % frame_stack:
            raise ValueError(f"frame_stack {frame_stack} needs obs (k*C, H, W), got {obs_shape}")
        obs_shape = (obs_shape[0] // frame_stack, *obs_shape[1:])
    S, T = num_slots, episode_len + 1
    return ReplayState(
        obs=jnp.zeros((S, T, *obs_shape), obs_dtype),
        action=jnp.zeros((S, T, action_dim), jnp.float32),
        reward=jnp.zeros((S, T), jnp.float32),
        discount=jnp.ones((S, T), jnp.float32),
        skill=jnp.zeros((S, T, skill_dim), jnp.float32),
        cursor=jnp.zeros((), jnp.int32),
        num_valid=jnp.zeros((), jnp.int32),
        written=jnp.zeros((), jnp.int32),
        num_envs=num_envs,
        frame_stack=frame_stack,
    )


def _newest_frame(buf: ReplayState, obs: Array) -> Array:
    """[E, k*C, H, W] stacked obs -> [E, C, H, W] newest frame (frame_stack > 1); obs unchanged otherwise."""
    if buf.frame_stack == 1:
        return obs
    return obs[:, -buf.obs.shape[2]:]


def _stacked_obs(buf: ReplayState, slot: Array, idx: Array) -> Array:
    """obs of entries (slot [B], idx [B]); frame_stack k > 1: concat of frames max(idx-k+1, 0) .. idx."""
    if buf.frame_stack == 1:
        return buf.obs[slot, idx]
    k = buf.frame_stack
    frames = [buf.obs[slot, jnp.maximum(idx - (k - 1 - i), 0)] for i in range(k)]  # oldest -> newest
    return jnp.concatenate(frames, axis=1)


def _write(arr: Array, t, value: Array, cursor) -> Array:
    """arr[cursor:cursor+E, t] = value ([E, ...]) with an O(E) dynamic_update_slice."""
    value = jnp.asarray(value, arr.dtype)[:, None]  # [E, 1, ...]
    zeros = (jnp.zeros((), jnp.int32),) * (arr.ndim - 2)
    return jax.lax.dynamic_update_slice(arr, value, (cursor, jnp.asarray(t, jnp.int32), *zeros))


def begin_episodes(buf: ReplayState, obs: Array, skill: Array) -> ReplayState:
    """Write entry 0 (reset obs [E, ...], reset meta [E, skill_dim]) of the E current slots."""
    E, c = buf.num_envs, buf.cursor
    return buf.replace(
        obs=_write(buf.obs, 0, _newest_frame(buf, obs), c),
        action=_write(buf.action, 0, jnp.zeros((E, buf.action.shape[-1])), c),
        reward=_write(buf.reward, 0, jnp.zeros((E,)), c),
        discount=_write(buf.discount, 0, jnp.ones((E,)), c),
        skill=_write(buf.skill, 0, skill, c),
        written=jnp.zeros((), jnp.int32),
    )


def add_step(
    buf: ReplayState, t, obs: Array, action: Array, reward: Array, discount: Array, skill: Array
) -> ReplayState:
    """Write entry t in 1..L of the E current slots: the obs after action t, action t, its
    reward and discount, and the meta [E, skill_dim] that chose action t."""
    c = buf.cursor
    return buf.replace(
        obs=_write(buf.obs, t, _newest_frame(buf, obs), c),
        action=_write(buf.action, t, action, c),
        reward=_write(buf.reward, t, reward, c),
        discount=_write(buf.discount, t, discount, c),
        skill=_write(buf.skill, t, skill, c),
        written=jnp.asarray(t, jnp.int32),
    )


def end_episodes(buf: ReplayState) -> ReplayState:
    """Mark the E current episodes finished (sampleable); move on to the next E slots (FIFO)."""
    E, S = buf.num_envs, buf.num_slots
    return buf.replace(num_valid=jnp.minimum(buf.num_valid + E, S - E), cursor=(buf.cursor + E) % S)


def gather(
    buf: ReplayState,
    slot: Array,
    idx: Array,
    nstep: int,
    discount: float,
    skill_offset_fix: bool = False,
) -> Batch:
    """The n-step transitions at (slot [B], idx [B]) exactly as replay_buffer.py:_sample builds."""
    obs = _stacked_obs(buf, slot, idx - 1)
    action = buf.action[slot, idx]
    next_obs = _stacked_obs(buf, slot, idx + nstep - 1)
    # URLB quirk: the meta of step idx-1 (the previous action's); fixed: the one that chose a[idx]
    skill = buf.skill[slot, idx if skill_offset_fix else idx - 1]
    steps = idx[:, None] + jnp.arange(nstep)  # [B, n]
    rewards = buf.reward[slot[:, None], steps]
    discounts = buf.discount[slot[:, None], steps]
    ret = jnp.zeros(slot.shape, jnp.float32)
    disc = jnp.ones(slot.shape, jnp.float32)
    for i in range(nstep):  # same op order as URLB
        ret = ret + disc * rewards[:, i]
        disc = disc * (discounts[:, i] * discount)
    return Batch(obs=obs, action=action, reward=ret, discount=disc, next_obs=next_obs, skill=skill)


def sample_indices(
    buf: ReplayState, key: PRNGKey, batch_size: int, nstep: int, include_running: bool = False
) -> tuple[Array, Array]:
    """(slot [B], idx [B]): slot uniform among the num_valid finished slots before cursor (mod S),
    idx ~ U{1..L-n+1}. include_running: uniform over the finished slots' transitions and the E
    in-progress slots' complete ones (idx <= written - n + 1) together.

    With nothing sampleable the slots are meaningless; the pipeline samples only after the seed frames.
    """
    if include_running:
        return _sample_indices_with_running(buf, key, batch_size, nstep)
    k_slot, k_idx = jax.random.split(key)
    S, L = buf.num_slots, buf.episode_len
    back = jax.random.randint(k_slot, (batch_size,), 0, jnp.maximum(buf.num_valid, 1))
    slot = (buf.cursor - 1 - back) % S
    idx = jax.random.randint(k_idx, (batch_size,), 1, L - nstep + 2)
    return slot.astype(jnp.int32), idx.astype(jnp.int32)


def _sample_indices_with_running(buf: ReplayState, key: PRNGKey, batch_size: int, nstep: int):
    """One flat index u over [finished transitions | running transitions], then (slot, idx) of u."""
    S, L, E = buf.num_slots, buf.episode_len, buf.num_envs
    per_finished = L - nstep + 1
    per_running = jnp.maximum(buf.written - nstep + 1, 0)  # complete n-step windows so far
    n_finished = buf.num_valid * per_finished
    total = n_finished + E * per_running
    u = jax.random.randint(key, (batch_size,), 0, jnp.maximum(total, 1))
    finished = u < n_finished
    slot_f = (buf.cursor - 1 - u // per_finished) % S
    idx_f = u % per_finished + 1
    v = jnp.maximum(u - n_finished, 0)
    m = jnp.maximum(per_running, 1)
    slot_r = buf.cursor + v // m  # the E in-progress slots are cursor .. cursor+E-1 (no wrap: S % E == 0)
    idx_r = v % m + 1
    slot = jnp.where(finished, slot_f, slot_r)
    idx = jnp.where(finished, idx_f, idx_r)
    return slot.astype(jnp.int32), idx.astype(jnp.int32)


def sampleable(buf: ReplayState, nstep: int, include_running: bool = False) -> Array:
    """bool: whether anything can be sampled yet."""
    ok = buf.num_valid > 0
    return ok | (buf.written >= nstep) if include_running else ok


def sampleable_after(steps, episode_len: int, nstep: int, include_running: bool = False):
    """`sampleable` as a function of the step count alone: for a buffer that started empty and has had
    `steps` vector steps written (begin_episodes, add_step t = 1..L, end_episodes after t = L), whether
    anything can be sampled. The pipeline gates its updates on this instead of the buffer, because `steps`
    is the same for every seed: under vmap a predicate read from the (batched) buffer would turn the
    update's lax.cond into a select that computes the updates and throws them away."""
    done = steps >= episode_len  # an episode has finished: num_valid > 0
    return done | (steps % episode_len >= nstep) if include_running else done


def sample(
    buf: ReplayState,
    key: PRNGKey,
    batch_size: int,
    nstep: int,
    discount: float,
    skill_offset_fix: bool = False,
    include_running: bool = False,
) -> Batch:
    """B n-step transitions (replay_buffer.py:_sample); reward and discount are [B]. O(B) cost."""
    slot, idx = sample_indices(buf, key, batch_size, nstep, include_running)
    return gather(buf, slot, idx, nstep, discount, skill_offset_fix)


def slots_for(num_transitions: int, episode_len: int, num_envs: int) -> int:
    """Slots for `num_transitions` sampleable transitions plus E in-progress (a multiple of E)."""
    episodes = math.ceil(num_transitions / episode_len)
    return (math.ceil(episodes / num_envs) + 1) * num_envs


def memory_bytes(
    num_transitions: int,
    episode_len: int,
    obs_shape,
    action_dim: int,
    skill_dim: int = 0,
    num_envs: int = 1,
    obs_itemsize: int = 4,
    frame_stack: int = 1,
) -> int:
    """Bytes of a buffer holding `num_transitions` sampleable transitions (per seed)."""
    S = slots_for(num_transitions, episode_len, num_envs)
    obs_size = int(np.prod(obs_shape)) // frame_stack
    per_entry = obs_size * obs_itemsize + 4 * (action_dim + 2 + skill_dim)
    return S * (episode_len + 1) * per_entry
