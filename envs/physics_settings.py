"""Physics settings: dm_control's solver options ("dmc") or a faster MJX setting ("fast").

MJX with dm_control's Newton 100/50 iterations is latency-bound on a GPU (../shared/MJX.md). "fast" lowers the
solver iterations, per domain, to the cheapest measured values whose parity rows against dm_control equal those of
the more expensive settings to every digit shown by `scripts/benchmark_envs.py --parity` (docs/ENVIRONMENTS.md has
the tables). The line-search count matters most: MJX runs all `ls_iterations` line-search steps under vmap (a scan
of lax.cond), while the Newton loop can stop early. Quadruped under "fast" also drops its self-collisions, keeping
only body vs floor (envs/quadruped.py); jaco under "fast" lets only the hand and fingers touch the Duplo
(envs/jaco.py). eulerdamp stays on: it only matters with joint damping (walker, quadruped have some) and turning it
off cost parity for no measurable speed on CPU.

`Options` is the full description of a setting; `options(domain, settings)` looks one up and `apply_options`
writes it into an MjModel. Measurement scripts build candidate `Options` directly.
"""
import dataclasses

import mujoco

SETTINGS = ("dmc", "fast")
DEFAULT = "fast"


@dataclasses.dataclass(frozen=True)
class Options:
    iterations: int | None = None  # None: keep the model's (dm_control's) value
    ls_iterations: int | None = None
    eulerdamp: bool = True
    prune_contacts: bool = False  # quadruped only: floor contacts only (Playground PR #122)
    floor_geoms: str = "toes_torso"  # quadruped, when pruned: "toes_torso" or "body" (envs/quadruped.py)
    box_proxies: bool = False  # jaco only: the robot collides through boxes, not meshes (envs/jaco.py)
    duplo_contacts: str = "robot"  # jaco only: "robot" or "hand" (which robot meshes touch the Duplo)


_DMC = Options()
_FAST = {
    "walker": Options(iterations=8, ls_iterations=5),
    # quadruped (since 2026-12-21): floor contacts only, but for every body geom, and Newton 5/5. Before, only the
    # toes and the torso touched the floor (the legs sank through it) and 4 iterations left 100-step trajectories
    # off dm_control's, where 5 or more match it to every digit: docs/ENVIRONMENTS.md "Quadruped legs and the floor".
    "quadruped": Options(iterations=5, ls_iterations=5, prune_contacts=True, floor_geoms="body"),
    # jaco: only the hand and fingers collide with the Duplo (same contact parity, 1.65x faster on CPU at B=16;
    # docs/ENVIRONMENTS.md "Jaco in contact").
    "jaco": Options(iterations=4, ls_iterations=8, eulerdamp=False, duplo_contacts="hand"),
}


def validate(settings: str) -> str:
    if settings not in SETTINGS:
        raise ValueError(f"unknown physics settings {settings!r}; valid: {SETTINGS}")
    return settings


def options(domain: str, settings: str) -> Options:
    validate(settings)
    return _DMC if settings == "dmc" else _FAST[domain]


def apply_options(mj_model: mujoco.MjModel, opts: Options) -> mujoco.MjModel:
    """Writes the solver options into the model (in place; also returned). Contact pruning is the domain's job."""
    if opts.iterations is not None:
        mj_model.opt.iterations = opts.iterations
    if opts.ls_iterations is not None:
        mj_model.opt.ls_iterations = opts.ls_iterations
    if not opts.eulerdamp:
        mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return mj_model


def apply(mj_model: mujoco.MjModel, domain: str, settings: str) -> mujoco.MjModel:
    """Returns the model with the solver options of `settings` (in place; the model is also returned)."""
    return apply_options(mj_model, options(domain, settings))
