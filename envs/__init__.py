"""Batched MJX environments of URLB: walker, quadruped and jaco, from states (and pixels).

`make(task, obs_type="states", **options)` is the entry point; see `envs.registry`.
"""
from envs.base import Env, EnvState  # noqa: F401
from envs.registry import TASKS, DOMAINS, make  # noqa: F401
