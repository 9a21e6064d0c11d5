"""Shared pytree types (brax `types.py` style)."""
from typing import Any, NamedTuple

import jax

Array = jax.Array
PRNGKey = jax.Array
Params = Any
Metrics = dict[str, Array]


class Batch(NamedTuple):
    """An n-step sample from the replay (URLB replay_buffer.py:_sample), leading axis [B].

    obs = o[idx-1]; action = a[idx]; reward = sum_i gamma^i r[idx+i] (discounts multiplied in);
    discount = gamma^n prod_i d[idx+i]; next_obs = o[idx+n-1]; skill = meta[idx-1] (URLB's off-by-one).
    `reward` is the extrinsic n-step return; pre-training replaces it with the intrinsic reward.
    """

    obs: Array  # [B, obs_dim]
    action: Array  # [B, A]
    reward: Array  # [B]
    discount: Array  # [B]
    next_obs: Array  # [B, obs_dim]
    skill: Array  # [B, skill_dim] (skill_dim may be 0)
