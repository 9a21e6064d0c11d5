"""Env speed (and parity) benchmark.

Speed (default): for each domain x settings x batch size, the compile time of `jit(vmap(env.step))` scanned over
`--steps` control steps, and its steady-state time (best of `--repeats`, block_until_ready).

    python scripts/benchmark_envs.py                                   # GPU defaults: batches 1 16 256 4096
    python scripts/benchmark_envs.py --batch-sizes 1 16 --out cpu.md   # CPU

Parity (`--parity`): candidate physics options vs dm_control from dm_control's own reset states (every task of
the domain x `--seeds` seeds, the same uniform random actions): max |obs error| after 1, 5 and `--steps` control
steps (mean and max over episodes), max |reward error| over all steps, and ms per control step of the batch.

    python scripts/benchmark_envs.py --parity --domains walker --seeds 5 --steps 20
"""
from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from envs import elliptic_hessian, physics_settings  # noqa: E402
from envs.base import Env  # noqa: E402

O = physics_settings.Options
CANDIDATES = {
    "walker": {
        "dmc (Newton 100/50)": O(),
        "10/20": O(10, 20),
        "10/10": O(10, 10),
        "10/5": O(10, 5),
        "10/3": O(10, 3),
        "8/5": O(8, 5),
        "6/5": O(6, 5),
        "6/3": O(6, 3),
        "4/8": O(4, 8),
        "2/5": O(2, 5),
        "2/5, no eulerdamp": O(2, 5, eulerdamp=False),
    },
    "quadruped": {
        "dmc (Newton 100/50, 159 pairs)": O(),
        "10/20, 159 pairs": O(10, 20),
        "4/8, 159 pairs": O(4, 8),
        # "pruned": only toes + torso touch the floor (`fast` before 2026-12-21; the legs sink through it)
        "10/20, pruned": O(10, 20, prune_contacts=True),
        "4/8, pruned": O(4, 8, prune_contacts=True),
        "4/4, pruned": O(4, 4, prune_contacts=True),
        "4/2, pruned": O(4, 2, prune_contacts=True),
        "4/4, body vs floor": O(4, 4, prune_contacts=True, floor_geoms="body"),  # 19 pairs (fifty-first session)
        "5/5, body vs floor": O(5, 5, prune_contacts=True, floor_geoms="body"),
        "8/5, body vs floor": O(8, 5, prune_contacts=True, floor_geoms="body"),
    },
    "jaco": {  # speed only (--only); contact parity: scripts/jaco_contact_parity.py
        "4/8, all robot-Duplo pairs": O(4, 8, eulerdamp=False),  # `fast` before 2026-12-15 (sixth session)
        "4/8, box proxies": O(4, 8, eulerdamp=False, box_proxies=True),
    },
}


HESSIAN_LABELS = {"blocks": "", "dense": ", MJX dense Hessian"}  # --hessian: after the settings name


def _env_available(task: str) -> bool:
    try:
        envs.make(task)
        return True
    except Exception:  # noqa: BLE001 (jaco is optional here)
        return False


def _speed_envs(domain, settings_list, candidates):
    """(label, env) pairs: the named settings, then the CANDIDATES whose name contains one of `candidates`."""
    task = envs.registry.PRIMAL_TASKS[domain]
    pairs = [(s, envs.make(task, settings=s)) for s in settings_list]
    if candidates:
        module = __import__(f"envs.{domain}", fromlist=["build_from_options"])
        for name, opts in CANDIDATES.get(domain, {}).items():
            if any(c in name for c in candidates):
                spec, mjx_model = module.build_from_options(opts, name)
                pairs.append((name, Env(spec, envs.DOMAINS[domain][0], mjx_model)))
    return pairs


def _rollout_fn(env, steps):
    """jit(scan of `steps` batched env steps under uniform random actions) -> (state, summed reward)."""
    @jax.jit
    def run(state, key):
        def body(state, k):
            a = jax.random.uniform(k, (state.obs.shape[0], env.action_size), minval=-1, maxval=1)
            state = jax.vmap(env.step)(state, a)
            return state, state.reward
        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, rewards.sum()
    return run


def _compile_job(job, steps):
    """Lower and compile one (env, batch) rollout; returns (compiled, initial state, compile seconds)."""
    domain, settings, env, batch = job
    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch))
    compiled = _rollout_fn(env, steps).lower(state, jax.random.key(1)).compile()
    jax.block_until_ready(state)
    return compiled, state, time.perf_counter() - t0


def _time_rollout(compiled, state, steps, repeats):
    """Steady-state ms per control step: best of `repeats` after one warm-up call."""
    jax.block_until_ready(compiled(state, jax.random.key(1)))
    best = float("inf")
    for r in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(state, jax.random.key(2 + r)))
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / steps


def _speed_table(rows, compile_workers):
    lines = [f"<!-- compile s: reset + rollout, {compile_workers} compiling at a time -->",
             "| domain | settings | batch | compile s | ms/step | env-steps/s | XLA temp MB |",
             "|---|---|---|---|---|---|---|"]
    return lines + [f"| {d} | {s} | {b} | {c:.1f} | {m:.3f} | {n:,.0f} | {t:,.0f} |" for d, s, b, c, m, n, t in rows]


def speed(domains, settings_list, batch_sizes, steps, repeats, candidates=None, compile_workers=1, on_rows=None,
          rows=None, label=""):
    """One group per (domain, settings), in order: compile the group's batch sizes, `compile_workers` at a time
    (XLA compiles outside the GIL, so on a many-core host this overlaps the compiles; each one's reported seconds
    then include the contention), then time them one after another, so that no timing shares the device or the
    host with a compile. `on_rows(lines)` runs after each row (the script saves the table there, so a run cut
    by a time limit keeps the rows it finished). `rows` (appended to) and `label` (after each settings name)
    let several calls share one table."""
    rows = [] if rows is None else rows
    for domain in domains:
        for settings, env in _speed_envs(domain, settings_list, candidates):
            jobs = [(domain, settings, env, b) for b in batch_sizes]
            t_group = time.perf_counter()
            with concurrent.futures.ThreadPoolExecutor(max(1, compile_workers)) as pool:
                built = list(pool.map(lambda j: _compile_job(j, steps), jobs))
            print(f"{domain} {settings}: compiled {len(jobs)} rollouts in {time.perf_counter() - t_group:.1f}s "
                  f"wall ({compile_workers} at a time)", flush=True)
            for batch, (compiled, state, compile_s) in zip(batch_sizes, built):
                temp_mb = tables.xla_temp_mb(compiled)  # per-env memory: does a large batch outgrow the device?
                ms = _time_rollout(compiled, state, steps, repeats)
                rows.append((domain, settings + label, batch, compile_s, ms, batch / (ms / 1e3), temp_mb))
                print(f"{domain} {settings} B={batch}: compile {compile_s:.1f}s, {ms:.3f} ms/step, "
                      f"XLA temp {temp_mb:,.0f} MB", flush=True)
                if on_rows:
                    on_rows(_speed_table(rows, compile_workers))
    return _speed_table(rows, compile_workers)


def parity(domains, seeds, steps, only=None):
    from envs import dmc_reference

    lines = ["| domain | options | obs err 1 step (mean/max) | 5 steps | "
             f"{steps} steps | reward err max | ms/step (B) |", "|---|---|---|---|---|---|---|"]
    for domain in domains:
        module = __import__(f"envs.{domain}", fromlist=["build_from_options"])
        tasks = envs.DOMAINS[domain]
        rng = np.random.default_rng(0)
        n_act = {"walker": 6, "quadruped": 12}[domain]
        acts = rng.uniform(-1, 1, (len(tasks) * seeds, steps, n_act)).astype(np.float32)
        refs = [dmc_reference.rollout(f"{domain}_{t}", s, acts[i * seeds + s])
                for i, t in enumerate(tasks) for s in range(seeds)]
        qpos, qvel, act = (np.stack([r[0][j] for r in refs]).astype(np.float32) for j in range(3))
        ref_obs = np.stack([r[2] for r in refs])  # [B, T+1, D]
        ref_rew = np.stack([r[3] for r in refs])  # [B, T]
        task_ids = np.repeat(np.arange(len(tasks)), seeds).astype(np.int32)
        for name, opts in CANDIDATES[domain].items():
            if only and not any(o in name for o in only):
                continue
            spec, mjx_model = module.build_from_options(opts, name)
            env = Env(spec, tasks[0], mjx_model)

            @jax.jit
            def run(qpos, qvel, act, task_ids, actions):
                state = jax.vmap(env.reset_from)(qpos, qvel, act, task_ids)

                def body(state, a):
                    state = jax.vmap(env.step)(state, a)
                    return state, (state.obs, state.reward)

                _, (obs, rew) = jax.lax.scan(body, state, jnp.swapaxes(actions, 0, 1))
                return state.obs, jnp.swapaxes(obs, 0, 1), jnp.swapaxes(rew, 0, 1)

            args = (qpos, qvel, act, task_ids, acts)
            jax.block_until_ready(run(*args))
            t0 = time.perf_counter()
            obs0, obs, rew = jax.block_until_ready(run(*args))
            ms = 1e3 * (time.perf_counter() - t0) / steps
            err = np.abs(np.concatenate([np.asarray(obs0)[:, None], np.asarray(obs)], 1) - ref_obs).max(-1)
            rerr = np.abs(np.asarray(rew) - ref_rew).max()
            cell = lambda t: f"{err[:, t].mean():.2g} / {err[:, t].max():.2g}"  # noqa: E731
            lines.append(f"| {domain} | {name} | {cell(1)} | {cell(5)} | {cell(steps)} | {rerr:.2g} | "
                         f"{ms:.2f} ({len(task_ids)}) |")
            print(lines[-1], flush=True)
    return lines


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domains", nargs="+", default=None)
    p.add_argument("--settings", nargs="+", default=["dmc", physics_settings.DEFAULT])
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 16, 256, 4096])
    p.add_argument("--steps", type=int, default=None, help="control steps per measurement (speed 100, parity 20)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--parity", action="store_true")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--only", nargs="+", default=None,
                   help="parity: candidates whose name contains one of these; speed: also time these candidates")
    p.add_argument("--compile-workers", type=int, default=1,
                   help="speed: compile this many configurations at once (threads) before timing any")
    p.add_argument("--hessian", choices=(*elliptic_hessian.HESSIANS, "both"), default="blocks",
                   help="speed: the Newton Hessian under elliptic cones (jaco): envs/elliptic_hessian.py's "
                        "(blocks, the default), MJX's own (dense), or both, one after the other")
    p.add_argument("--out", default=None, help="also write the markdown table to this file")
    args = p.parse_args()
    device = jax.devices()[0]
    header = [f"<!-- {datetime.date.today()} {device.platform} {device.device_kind}: "
              f"python scripts/benchmark_envs.py {' '.join(os.sys.argv[1:])} -->"]
    if os.environ.get("XLA_FLAGS"):  # the flags change what is timed (e.g. envs_cmdbuf's command buffers)
        header.append(f"<!-- XLA_FLAGS={os.environ['XLA_FLAGS']} -->")
    if args.parity:
        lines = parity(args.domains or ["walker", "quadruped"], args.seeds, args.steps or 20, args.only)
    else:
        domains = args.domains or (["walker", "quadruped"] + (["jaco"] if _env_available("jaco_reach_top_left")
                                                              else []))
        rows = []
        for hessian in (["blocks", "dense"] if args.hessian == "both" else [args.hessian]):
            elliptic_hessian.use(hessian)  # before tracing: the solver looks its gradient function up when traced
            lines = speed(domains, args.settings, args.batch_sizes, args.steps or 100, args.repeats, args.only,
                          args.compile_workers, rows=rows, label=HESSIAN_LABELS[hessian],
                          on_rows=lambda lines: tables.save("\n".join(header + lines), args.out))
        elliptic_hessian.use("blocks")
    text = "\n".join(header + lines)
    tables.emit(text, args.out)


if __name__ == "__main__":
    main()
