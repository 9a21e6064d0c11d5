"""DrQ-v2 gradient-step time from pixels, without the environment: where a pixel pipeline's time goes.

    python scripts/benchmark_pixel_update.py                                   # none; 1 and 10 seeds; lax, patches
    python scripts/benchmark_pixel_update.py --methods none icm --seeds 10 --conv-impl lax --conv-dtype bfloat16

Times `Pipeline._gradient_step` (sample a batch of 256 from the frame-stacked uint8 replay, random shift, encode
obs and next_obs, the method's update and reward, the critic/actor/encoder steps: exactly what the pipeline runs
per update), vmapped over seeds and scanned `--steps` times inside one jit, on a replay filled with random frames
(the time does not depend on the pixel values). The replay holds `--replay-episodes` finished walker episodes
(500 agent steps each at action repeat 2; 8 envs). Compile and steady state are reported apart; best of `--repeats`.
Prints a markdown table last (and writes it to --out).
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import tables, xla_flags  # noqa: E402

xla_flags.set_defaults()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from agents.ddpg import DDPGConfig  # noqa: E402
from agents.encoder import CONV_DTYPES, CONV_IMPLS  # noqa: E402
from urlb_jax import replay  # noqa: E402
from urlb_jax.config import PipelineConfig  # noqa: E402
from urlb_jax.pipeline import Pipeline  # noqa: E402

def pipeline(method: str, seeds: int, conv_impl: str, conv_dtype: str, precision: str, batch: int) -> Pipeline:
    return Pipeline(PipelineConfig(
        domain="walker", method=method, obs_type="pixels", action_repeat=2, num_seeds=seeds, num_envs=8,
        ddpg=DDPGConfig(batch_size=batch, action_repeat=2, conv_impl=conv_impl, conv_dtype=conv_dtype,
                        matmul_precision=precision)))


def filled_replay(pipe: Pipeline, key, episodes: int):
    """A replay of `episodes` finished episodes of random uint8 frames, rewards and skills."""
    E = pipe.E
    slots = max(episodes // E, 1) * E + E  # + E slots in progress, as the pipeline keeps
    buf = replay.init(slots, pipe.L, pipe.env.observation_shape, pipe.env.action_size, pipe.skill_dim, E,
                      obs_dtype=jnp.uint8, frame_stack=pipe.env.frame_stack)
    k_obs, k_rew, k_act, k_skill = jax.random.split(key, 4)
    skill = buf.skill  # [slots, T, skill_dim]; empty for methods without skills
    if pipe.skill_dim:
        flat = jax.vmap(pipe.method.sample_skill)(jax.random.split(k_skill, skill.size // pipe.skill_dim))
        skill = flat.reshape(skill.shape).astype(skill.dtype)
    return buf.replace(
        obs=jax.random.randint(k_obs, buf.obs.shape, 0, 256).astype(jnp.uint8),
        action=jax.random.uniform(k_act, buf.action.shape, minval=-1, maxval=1),
        reward=jax.random.uniform(k_rew, buf.reward.shape),
        skill=skill,
        num_valid=jnp.int32(slots - E), cursor=jnp.int32(0))


def build(pipe: Pipeline, steps: int):
    step = pipe._gradient_step(reward_free=pipe.method.name != "none")

    def run(agent, mstate, buf, key):  # one seed: `steps` gradient steps
        (agent, mstate, _), metrics = jax.lax.scan(step, (agent, mstate, buf), jax.random.split(key, steps))
        return agent, mstate, metrics

    # Donated like the pipeline's chunks (urlb_jax/run.py): without it the program holds the input and the output
    # state at once, which for pixel ICM's 1.8 GiB per seed (params + Adam) ran out of memory at 10 seeds on an H100.
    return jax.jit(jax.vmap(run), donate_argnums=(0, 1))


def measure(method, seeds, conv_impl, conv_dtype, precision, batch, steps, repeats, episodes):
    pipe = pipeline(method, seeds, conv_impl, conv_dtype, precision, batch)
    keys = jax.random.split(jax.random.key(0), seeds)
    agent = jax.vmap(pipe.ddpg.init)(keys)
    mstate = jax.vmap(pipe.method.init)(keys)
    buf = jax.vmap(lambda k: filled_replay(pipe, k, episodes))(keys)
    fn = build(pipe, steps)
    t = time.perf_counter()
    compiled = fn.lower(agent, mstate, buf, keys).compile()
    agent, mstate, _ = jax.block_until_ready(compiled(agent, mstate, buf, keys))  # the inputs are donated
    compile_s = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        agent, mstate, _ = jax.block_until_ready(compiled(agent, mstate, buf, keys))
        times.append(time.perf_counter() - t)
    ms = min(times) / steps * 1e3
    row = dict(method=method, seeds=seeds, conv=conv_impl, dtype=conv_dtype, precision=precision,
               compile_s=compile_s, ms_per_step=ms, ms_per_seed_update=ms / seeds)
    print(row, flush=True)
    return row


def table(rows, a) -> str:
    header = ["method", "seeds", "conv", "conv dtype", "precision", "compile s", "ms per vmapped step",
              "ms per seed-update"]
    cells = [[r["method"], str(r["seeds"]), r["conv"], r["dtype"], r["precision"], f"{r['compile_s']:.1f}",
              f"{r['ms_per_step']:.2f}", f"{r['ms_per_seed_update']:.2f}"] for r in rows]
    preamble = (f"device: {jax.devices()[0].device_kind}; walker pixels (9x84x84 uint8); batch {a.batch_size}; "
                f"{a.steps} gradient steps per call, best of {a.repeats}")
    return tables.markdown(header, cells, preamble)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--methods", nargs="+", default=["none"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 10])
    p.add_argument("--conv-impl", nargs="+", default=["lax", "patches"], choices=list(CONV_IMPLS))
    p.add_argument("--conv-dtype", nargs="+", default=["float32"], choices=list(CONV_DTYPES))
    p.add_argument("--precision", nargs="+", default=["default"],
                   choices=["default", "bfloat16", "tensorfloat32", "float32"])
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--replay-episodes", type=int, default=8)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    rows = []
    for method in a.methods:
        for seeds in a.seeds:
            for conv, dtype, prec in itertools.product(a.conv_impl, a.conv_dtype, a.precision):
                rows.append(measure(method, seeds, conv, dtype, prec, a.batch_size, a.steps, a.repeats,
                                    a.replay_episodes))
                tables.save(table(rows, a), a.out)  # after every row: a cut run keeps what it finished
    tables.emit(table(rows, a), a.out)


if __name__ == "__main__":
    main()
