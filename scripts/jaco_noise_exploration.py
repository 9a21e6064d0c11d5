"""Exploration under action noise: does the hand come as near the brick in the MJX env as in dm_control, per task?

A jaco score counts how many seeds find the brick within 100k frames (docs/RESULTS.md, reach bottom right), and
the reward is near-sparse (0.1^(((d - 0.05)/0.05)^2): 0.1 at 10 cm, 1e-4 at 15 cm). Before the actor learns
anything, what it sees depends on how near zero-mean action noise carries the pinch site to the brick. This script
runs that: from the same bank reset states (envs/assets/jaco_init_bank.npz), the same action sequences in
dm_control (its composer env, MuJoCo C, float64) and in the MJX env (`envs.make`, float32, the `--settings`
solver), for 250 control steps, and reports per task the episode return, the nearest pinch-to-brick distance of the
episode and the steps within 10 cm, with a Welch t statistic of the two simulators' means. Policies (`--policy`):
`gauss` is URLB's DDPG acting noise around an actor that outputs 0 (N(0, `--noise-std`), default 0.2, its
stddev_schedule; clipped to [-1, 1]); `uniform` is URLB's first 4000 frames (uniform in [-1, 1]); `actor` is the
DDPG actor at its random init (agents/ddpg.py; start i of every task acts with init i, in both simulators) plus
the `gauss` noise: what the learner does after its seed frames, before its first updates move it.

    python scripts/jaco_noise_exploration.py --starts 16 --policy gauss uniform actor --out docs/benchmarks_raw/F.md

The two simulators start alike and step alike away from contact (tests/test_envs_jaco.py), but 250 noisy steps
into the floor and the brick let them drift apart, so the comparison is of distributions over starts, not of
paired episodes (the paired gap is printed too).
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax initialises its backend: jaco's joint chain on XLA:CPU

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from envs import jaco  # noqa: E402
from urlb_jax import tables  # noqa: E402

POLICIES = ("gauss", "uniform", "actor")
NEAR_M = 0.10  # "near": reward 0.1 at this distance


def noise_actions(policy: str, noise_std: float, n: int, steps: int, nu: int, seed: int) -> np.ndarray:
    """-> actions [n, steps, nu] in [-1, 1], one sequence per episode, shared by both simulators."""
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; valid: {', '.join(POLICIES)}")
    rng = np.random.default_rng(seed)
    if policy == "uniform":
        return rng.uniform(-1.0, 1.0, (n, steps, nu))
    noise = rng.normal(0.0, noise_std, (n, steps, nu))
    return noise if policy == "actor" else np.clip(noise, -1.0, 1.0)  # actor: added to its mean, then clipped


def initial_actors(actor_ids: np.ndarray, obs_dim: int, action_dim: int, seed: int):
    """actor_ids [B] (start b acts with actor actor_ids[b]: the same ids on every task, so the tasks are compared
    under the same actors) -> (mean_one(b, obs [obs_dim]) -> action [action_dim], mean_all(obs [B, obs_dim]) ->
    [B, action_dim]), of DDPG actors at their random init (agents/ddpg.py)."""
    from agents import ddpg

    agent = ddpg.make_ddpg(ddpg.DDPGConfig(), obs_dim, action_dim)
    keys = jax.random.split(jax.random.key(seed), int(actor_ids.max()) + 1)[jnp.asarray(actor_ids)]
    states = jax.vmap(agent.init)(keys)
    no_skill = jnp.zeros((0,), jnp.float32)

    def mean(state, obs):
        return agent.act(state, obs, no_skill, jax.random.key(0), 0, eval_mode=True)

    mean_all, one = jax.jit(jax.vmap(mean)), jax.jit(mean)
    per_start = [jax.tree.map(lambda x, b=b: x[b], states) for b in range(len(actor_ids))]  # sliced once
    return (lambda b, obs: np.asarray(one(per_start[b], jnp.asarray(obs))),
            lambda obs: np.asarray(mean_all(states, jnp.asarray(obs))))


class Distance:
    """qpos [nq] -> pinch site to the brick's bottom centre (the reward's distance), from dm_control's model."""

    def __init__(self):
        self.m = jaco.load_dm_control_model()
        self.d = mujoco.MjData(self.m)
        self.pinch = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, jaco.PINCH_SITE)
        self.duplo = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, jaco.DUPLO_BODY)

    def __call__(self, qpos: np.ndarray) -> float:
        self.d.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.d)
        return float(np.linalg.norm(self.d.site_xpos[self.pinch] - self.d.xpos[self.duplo]))


def episode_stats(rewards: np.ndarray, dists: np.ndarray) -> tuple[float, float, int]:
    """rewards [T], dists [T] (after each step) -> (return, nearest distance m, steps within NEAR_M)."""
    return float(rewards.sum()), float(dists.min()), int((dists < NEAR_M).sum())


def dm_control_episode(task: str, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray, dist: Distance,
                       actor=None, obs0: np.ndarray | None = None) -> tuple[float, float, int]:
    """actions [T, nu]: the actions, or with actor (obs [obs_dim] -> mean [nu]) the noise added to its mean;
    obs0: the start's observation (the MJX env's: dm_control's reset_context gives none for a set state)."""
    env = jaco.make_dm_control_env(task, seed=0)
    env.reset()
    physics = env.physics
    physics.data.qpos[:], physics.data.qvel[:] = qpos, qvel
    physics.forward()
    spec = env.action_spec()  # the composer env takes the actuators' ctrlrange; URLB's wrapper scales [-1, 1]
    rewards, dists, obs = [], [], obs0
    for a in actions:
        if actor is not None:
            a = np.clip(actor(obs) + a, -1.0, 1.0)
        ts = env.step(spec.minimum + (spec.maximum - spec.minimum) * (a + 1) / 2)
        obs = jaco.flat_observation(ts.observation)
        rewards.append(float(ts.reward))
        dists.append(dist(physics.data.qpos.copy()))
        if ts.last():
            break
    return episode_stats(np.asarray(rewards), np.asarray(dists))


def mjx_episodes(env, step_fn, reset_fn, qpos, qvel, task_ids, actions, dist: Distance,
                 actors=None) -> list[tuple]:
    """The same, batched in the MJX env: actions [B, T, nu] (with actors, obs [B, obs_dim] -> means [B, nu], the
    noise) -> B (return, nearest distance, steps near)."""
    state = reset_fn(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), jnp.asarray(task_ids))
    rewards, dists = [], []
    for t in range(actions.shape[1]):
        a = actions[:, t] if actors is None else np.clip(actors(state.obs) + actions[:, t], -1.0, 1.0)
        state = step_fn(state, jnp.asarray(a, jnp.float32))
        rewards.append(np.asarray(state.reward))
        dists.append([dist(q) for q in np.asarray(state.data.qpos, np.float64)])
    rewards, dists = np.asarray(rewards).T, np.asarray(dists).T  # [B, T]
    return [episode_stats(r, d) for r, d in zip(rewards, dists)]


def run_policy(policy: str, noise_std: float, seed: int, env, step_fn, reset_fn, qpos, qvel, task_ids,
               dist: Distance) -> tuple[tuple[np.ndarray, np.ndarray], tuple[float, float]]:
    """Both simulators from starts qpos [B, nq], qvel [B, nv] of tasks task_ids [B] under one policy ->
    ((dm_control [B, 3], MJX [B, 3]) of (return, nearest distance m, steps near), their wall times s)."""
    actions = noise_actions(policy, noise_std, len(qpos), jaco.EPISODE_FRAMES, env.action_size, seed)
    one = every = None
    obs0 = [None] * len(qpos)
    if policy == "actor":
        index_in_task = np.array([np.sum(task_ids[:b] == task_ids[b]) for b in range(len(task_ids))])
        one, every = initial_actors(index_in_task, env.observation_size, env.action_size, seed)
        obs0 = np.asarray(reset_fn(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32),
                                   jnp.asarray(task_ids)).obs)
    t0 = time.time()
    dm = np.asarray([dm_control_episode(jaco.TASKS[t], q, v, acts, dist,
                                        None if one is None else (lambda o, i=i: one(i, o)), obs0[i])
                     for i, (q, v, t, acts) in enumerate(zip(qpos, qvel, task_ids, actions))])
    t_dm = time.time() - t0
    t0 = time.time()
    mx = np.asarray(mjx_episodes(env, step_fn, reset_fn, qpos, qvel, task_ids, actions, dist, every))
    return (dm, mx), (t_dm, time.time() - t0)


def welch_t(a: np.ndarray, b: np.ndarray) -> float:
    """(mean b - mean a) / its standard error; nan when both samples are constant."""
    se = np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    return float((b.mean() - a.mean()) / se) if se > 0 else float("nan")


def rows_for(policy: str, dm: np.ndarray, mx: np.ndarray, task_ids: np.ndarray) -> list[list[str]]:
    """dm, mx [B, 3] (return, nearest m, steps near) -> a table row per task."""
    se = lambda x: x.std(ddof=1) / np.sqrt(len(x))  # noqa: E731
    rows = []
    for t, task in enumerate(jaco.TASKS):
        i = task_ids == t
        cells = [policy, task]
        for k, scale in ((0, 1.0), (1, 100.0), (2, 1.0)):  # nearest distance in cm
            a, b = dm[i, k] * scale, mx[i, k] * scale
            cells += [f"{a.mean():.2f} ± {se(a):.2f}", f"{b.mean():.2f} ± {se(b):.2f}", f"{welch_t(a, b):+.1f}"]
        cells.append(f"{np.abs(mx[i, 1] - dm[i, 1]).max() * 100:.1f}")
        rows.append(cells)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--starts", type=int, default=16, help="bank reset states per task (the first N)")
    p.add_argument("--policy", nargs="+", default=list(POLICIES), help=f"action noise: {', '.join(POLICIES)}")
    p.add_argument("--noise-std", type=float, default=0.2, help="gauss policy's std (URLB's DDPG: 0.2)")
    p.add_argument("--settings", default="fast", help="MJX solver settings (envs/physics_settings.py)")
    p.add_argument("--seed", type=int, default=0, help="the action sequences' seed")
    p.add_argument("--out", default=None, help="also write the table here (markdown)")
    a = p.parse_args()

    bank = jaco.load_bank()
    n = a.starts
    if not 2 <= n <= bank["qpos"].shape[1]:
        raise SystemExit(f"--starts must be in 2..{bank['qpos'].shape[1]} (the bank's states per task; 2 for an s.e.)")
    bad = [x for x in a.policy if x not in POLICIES]
    if bad:
        raise SystemExit(f"unknown --policy {', '.join(bad)}; valid: {', '.join(POLICIES)}")
    qpos, qvel, task_ids = jaco.bank_starts(bank, n)

    env = envs.make("jaco_reach_top_left", settings=a.settings)
    reset_fn, step_fn, compile_s = jaco.jit_bank_rollout(env, qpos, qvel, task_ids)
    print(f"compile (B={len(qpos)}) {compile_s:.0f} s", flush=True)

    dist = Distance()
    rows = []
    for policy in a.policy:
        (dm, mx), (t_dm, t_mjx) = run_policy(policy, a.noise_std, a.seed, env, step_fn, reset_fn, qpos, qvel,
                                             task_ids, dist)
        print(f"{policy}: dm_control {t_dm:.0f} s, MJX {t_mjx:.0f} s (B={len(qpos)})", flush=True)
        rows += rows_for(policy, dm, mx, task_ids)

    noise = f"gauss std {a.noise_std}" if {"gauss", "actor"} & set(a.policy) else "uniform"
    about = (f"{n} bank starts per task, 250 control steps of the same action noise in both ({noise}, seed "
             f"{a.seed}), MJX settings `{a.settings}`; mean ± s.e. over starts, t = (MJX − dm_control) / s.e.; "
             f"{datetime.date.today()}, MuJoCo {mujoco.__version__}, jax {jax.__version__} "
             f"({jax.devices()[0].platform}).")
    header = ["policy", "task", "dm_control return", "MJX return", "t", "dm_control nearest cm", "MJX nearest cm",
              "t", f"dm_control steps < {NEAR_M * 100:.0f} cm", f"MJX steps < {NEAR_M * 100:.0f} cm", "t",
              "max paired nearest gap cm"]
    tables.emit(tables.markdown(header, rows, preamble=f"Exploration under action noise; {about}"), a.out)


if __name__ == "__main__":
    main()
