"""How far the quadruped's legs sink into the floor under our physics settings (CPU diagnostic).

`fast` physics keeps only the floor contacts (envs/quadruped.py, `prune_contacts`): of every body geom since
2026-12-21, of the four toes and the torso only before; dm_control has all 159 pairs (self-collisions too). This
rolls out random actions in the MJX env under each setting and in dm_control itself, and for every visited state
asks MuJoCo, with dm_control's full contact set, how deep each geom is below the floor. A leg that passes through
the floor is a different task (righting or pushing off is easier or harder), which is one candidate for scores that
differ from the paper's (docs/RESULTS.md).

    python scripts/quadruped_contact_check.py --envs 16 --steps 1000 --settings fast dmc "fast, toes and torso only"
"""
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts, as the other scripts (and tests/conftest.py) do
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

import envs  # noqa: E402
from envs import dmc_reference, physics_settings, quadruped  # noqa: E402
from envs.base import Env, batch_reset  # noqa: E402

_ALLOWED = ("torso", *quadruped._TOES)  # the geoms that touched the floor under `fast` before 2026-12-21


@dataclasses.dataclass
class Args:
    envs: int = 16  # episodes per source
    steps: int = 1000  # control steps per episode (quadruped: 1000)
    hold: int = 10  # each random action is held this many control steps (uniform in [-1, 1])
    settings: tuple[str, ...] = ("fast", "dmc")  # MJX physics settings (or _CANDIDATES names) to roll out
    seed: int = 0
    out: str | None = None  # optional .md file for the table


def random_actions(rng: np.random.Generator, n_envs: int, steps: int, action_size: int, hold: int) -> np.ndarray:
    """[steps, envs, action_size] uniform actions, each held for `hold` steps."""
    blocks = -(-steps // hold)
    a = rng.uniform(-1, 1, (blocks, n_envs, action_size)).astype(np.float32)
    return np.repeat(a, hold, axis=0)[:steps]


# Candidates beside the named settings: `fast` as it was before 2026-12-21, when only the toes and the torso
# touched the floor (today's `fast`: every body geom does).
_CANDIDATES = {
    "fast, toes and torso only": physics_settings.Options(iterations=4, ls_iterations=4, prune_contacts=True,
                                                          floor_geoms="toes_torso"),
}


def make_env(task: str, settings: str) -> Env:
    """A named physics setting (physics_settings.SETTINGS) or one of _CANDIDATES."""
    if settings in _CANDIDATES:
        spec, mjx_model = quadruped.build_from_options(_CANDIDATES[settings], settings)
        return Env(spec, task.split("_", 1)[1], mjx_model)
    return envs.make(task, settings=settings)


def mjx_rollout(task: str, settings: str, actions: np.ndarray, seed: int):
    """qpos [steps, envs, nq] and per-step rewards [steps, envs] of the MJX env."""
    env = make_env(task, settings)
    state = batch_reset(env, jax.random.key(seed), actions.shape[1])

    @jax.jit
    def run(state, actions):
        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.data.qpos, s.reward)
        return jax.lax.scan(body, state, actions)[1]

    qpos, reward = run(state, jnp.asarray(actions))
    return np.asarray(qpos, np.float64), np.asarray(reward)


def dmc_rollout(task: str, actions: np.ndarray, seed: int):
    """The same from dm_control (full contacts, its own solver), one env per column of `actions`."""
    qpos, reward = [], []
    for e in range(actions.shape[1]):
        ref = dmc_reference.Reference(task, seed=seed + e)
        ref.reset()
        q, r = [], []
        for a in actions[:, e]:
            r.append(ref.step(a)[1])
            q.append(ref.physics.data.qpos.copy())
        qpos.append(q)
        reward.append(r)
    return np.asarray(qpos).transpose(1, 0, 2), np.asarray(reward).T


def summarise(source: str, qpos: np.ndarray, reward: np.ndarray, seconds: float) -> dict:
    depth, self_depth = quadruped.contact_depths(qpos)
    others = np.max([d for n, d in depth.items() if n not in _ALLOWED], axis=0)  # [steps, envs]
    allowed = np.max([depth[n] for n in _ALLOWED], axis=0)
    worst = max((n for n in depth if n not in _ALLOWED), key=lambda n: depth[n].max())
    return {
        "source": source,
        "states": others.size,
        "legs >1 cm deep": f"{np.mean(others > 0.01):.1%}",
        "legs >5 cm deep": f"{np.mean(others > 0.05):.1%}",
        "legs max depth m": f"{others.max():.3f} ({worst})",
        "toes/torso max depth m": f"{allowed.max():.3f}",
        "self-overlap >1 cm": f"{np.mean(self_depth > 0.01):.1%}",
        "return per episode": f"{reward.sum(0).mean():.1f} ± {reward.sum(0).std(ddof=1) / np.sqrt(reward.shape[1]):.1f}",
        "s": f"{seconds:.0f}",
    }


def main(args: Args):
    task = "quadruped_jump"
    actions = random_actions(np.random.default_rng(args.seed), args.envs, args.steps,
                             quadruped.load_mj_model().nu, args.hold)
    rows = []
    for settings in args.settings:
        t0 = time.time()
        qpos, reward = mjx_rollout(task, settings, actions, args.seed)
        rows.append(summarise(f"MJX `{settings}`", qpos, reward, time.time() - t0))
        print(rows[-1], flush=True)
    t0 = time.time()
    qpos, reward = dmc_rollout(task, actions, args.seed)
    rows.append(summarise("dm_control", qpos, reward, time.time() - t0))
    tables.emit(tables.markdown(list(rows[0]), [[str(v) for v in r.values()] for r in rows]), args.out)

if __name__ == "__main__":
    main(tyro.cli(Args))
