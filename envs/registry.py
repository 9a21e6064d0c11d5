"""Task registry: `make("walker_walk")` -> Env. Unknown names raise with the valid choices."""
from __future__ import annotations

import functools
import importlib

from envs import physics_settings
from envs.base import Env

DOMAINS = {
    "walker": ("stand", "walk", "run", "flip"),
    "quadruped": ("stand", "walk", "run", "jump"),
    "jaco": ("reach_top_left", "reach_top_right", "reach_bottom_left", "reach_bottom_right"),
}
TASKS = tuple(f"{d}_{t}" for d, ts in DOMAINS.items() for t in ts)
PRIMAL_TASKS = {"walker": "walker_stand", "quadruped": "quadruped_walk", "jaco": "jaco_reach_top_left"}
OBS_TYPES = ("states", "pixels")


def split_task(task: str) -> tuple[str, str]:
    """'quadruped_walk' -> ('quadruped', 'walk'); raises listing the valid tasks."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    domain, _, name = task.partition("_")
    return domain, name


@functools.lru_cache(maxsize=None)
def _build_domain(domain: str, settings: str):
    module = importlib.import_module(f"envs.{domain}")
    return module.build(settings)


def make(task: str, obs_type: str = "states", *, action_repeat: int = 1,
         settings: str = physics_settings.DEFAULT, **options) -> Env:
    """Build the MJX env of a URLB task.

    Args:
      task: one of TASKS, e.g. "walker_walk", "jaco_reach_top_left".
      obs_type: "states" (flat float32 vector) or "pixels" ((9, 84, 84) uint8 frame stack rendered on
        device by envs/render.py; walker and quadruped).
      action_repeat: control steps per agent step (1 for states in URLB, 2 for pixels).
      settings: physics settings, one of physics_settings.SETTINGS.
    """
    if options:
        raise ValueError(f"unknown env options {sorted(options)}; valid: obs_type, action_repeat, settings")
    domain, name = split_task(task)
    if obs_type not in OBS_TYPES:
        raise ValueError(f"unknown obs_type {obs_type!r}; valid: {OBS_TYPES}")
    physics_settings.validate(settings)
    spec, mjx_model = _build_domain(domain, settings)
    env = Env(spec, name, mjx_model, action_repeat=action_repeat, obs_type=obs_type)
    if obs_type == "pixels":
        from envs.pixels import PixelEnv  # 84x84 RGB, frame stack 3 (SPEC §2); URLB uses action_repeat=2

        return PixelEnv(env)
    return env
