"""Batched MJX environments of URLB: walker, quadruped and jaco, from states (and pixels).

`make(task, obs_type="states", **options)` is the entry point; see `envs.registry`.
"""
from envs import elliptic_hessian
from envs.base import Env, EnvState  # noqa: F401
from envs.registry import TASKS, DOMAINS, make  # noqa: F401

elliptic_hessian.install()  # MJX's Newton/elliptic Hessian without its dense nefc x nefc matrix (jaco)
