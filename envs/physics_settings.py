"""Physics settings: dm_control's solver options ("dmc") or a faster MJX setting ("fast").

MJX with dm_control's Newton 100/50 iterations is latency-bound on a GPU (../shared/MJX.md). "fast" lowers
the solver iterations and disables eulerdamp (Playground's recipe); each domain may add model changes of its
own under "fast" (e.g. quadruped's contact pruning, in envs/quadruped.py). The parity error and speed of
each setting are measured in tests/ and scripts/benchmark_envs.py and recorded in docs/ENVIRONMENTS.md.
"""
import mujoco

SETTINGS = ("dmc", "fast")
DEFAULT = "fast"

# (iterations, ls_iterations) under "fast", per domain (../shared/MJX.md measurements).
_FAST_ITERATIONS = {"walker": (2, 5), "quadruped": (4, 8), "jaco": (4, 8)}


def validate(settings: str) -> str:
    if settings not in SETTINGS:
        raise ValueError(f"unknown physics settings {settings!r}; valid: {SETTINGS}")
    return settings


def apply(mj_model: mujoco.MjModel, domain: str, settings: str) -> mujoco.MjModel:
    """Returns the model with the solver options of `settings` (in place; the model is also returned)."""
    validate(settings)
    if settings == "fast":
        iterations, ls_iterations = _FAST_ITERATIONS[domain]
        mj_model.opt.iterations = iterations
        mj_model.opt.ls_iterations = ls_iterations
        mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return mj_model
