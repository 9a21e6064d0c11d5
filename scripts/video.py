"""A video of one policy rollout from a snapshot, rendered by our JAX renderer at a larger size.

  python scripts/video.py runs/states/walker/icm --snapshot 2000000 --task walk --out walker_walk.gif
  python scripts/video.py runs/pixels/walker/icm --snapshot 0 --steps 200 --size 128   # random-init policy

RUN_DIR is a pre-training run directory (config.json + snapshots/, as scripts/pretrain.py writes it).
The policy acts deterministically (eval mode, the actor's mean) from the pre-trained agent of seed
`--seed-index`, with one random skill for the whole episode as URLB's eval draws it (SPEC §6.3); snapshot 0
is a fresh (random) agent. The camera is the domain's URLB camera; `--size` only changes the resolution.
Writes a GIF with Pillow (matplotlib's dependency), or an MP4 when --out ends in .mp4 and imageio with
ffmpeg is installed.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from urlb_jax import xla_flags  # noqa: E402

xla_flags.set_defaults()  # before jax starts (jaco's CPU compile)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs import pixels as pixels_lib  # noqa: E402
from envs.render import make_renderer  # noqa: E402
from urlb_jax import checkpoint  # noqa: E402
from urlb_jax.pipeline import Pipeline, seed_keys  # noqa: E402


def load_agent(run_dir: Path, snapshot_frames: int, seed_index: int, task: str | None):
    """(pipeline, agent state, method state) of one seed; snapshot 0 gives a fresh agent of that seed."""
    cfg = checkpoint.read_config(run_dir)
    if not 0 <= seed_index < cfg.num_seeds:
        raise ValueError(f"--seed-index {seed_index} out of range: the run has {cfg.num_seeds} seeds")
    pipe = Pipeline(cfg, task)
    keys = seed_keys(cfg)
    if snapshot_frames:
        snap = checkpoint.load_snapshot(run_dir, snapshot_frames, pipe.snapshot_like(keys), cfg)
    else:
        snap = jax.vmap(lambda k: pipe.fresh(k, k))(keys)
    snap = jax.tree.map(lambda x: jnp.asarray(x)[seed_index], snap)
    return pipe, snap.agent, snap.method


def rollout(pipe: Pipeline, agent, key, steps: int):
    """Runs the deterministic policy for `steps` agent steps; returns the stacked mjx.Data [steps + 1] and the
    return."""
    env = pipe.env
    k_skill, k_env = jax.random.split(key)
    skill = pipe.method.sample_skill(k_skill)[None]  # one skill for the episode (URLB eval)

    @jax.jit
    def run(key):
        state = env.reset(key, jnp.int32(env.task_id))

        def body(state, _):
            action = pipe.ddpg.act(agent, state.obs[None], skill, key, 0, True)[0]
            state = env.step(state, action)
            return state, (state.data, state.reward)

        _, (datas, rewards) = jax.lax.scan(body, state, None, length=steps)
        first = jax.tree.map(lambda x: x[None], state.data)
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first, datas), rewards.sum()

    return run(k_env)


def render_frames(pipe: Pipeline, datas, size: int, chunk: int = 64) -> np.ndarray:
    """uint8 [T, size, size, 3] from the domain's URLB camera, rendered in chunks of `chunk` frames."""
    base = getattr(pipe.env, "env", pipe.env)  # PixelEnv wraps the state env
    renderer = make_renderer(base.mj_model, pixels_lib.CAMERAS[base.domain], size, size)
    render = jax.jit(jax.vmap(lambda d: renderer(base.mjx_model, d)))
    n = jax.tree.leaves(datas)[0].shape[0]
    frames = [np.asarray(render(jax.tree.map(lambda x: x[i:i + chunk], datas))) for i in range(0, n, chunk)]
    return np.concatenate(frames)


def write_video(frames: np.ndarray, path: Path, fps: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4":
        try:
            import imageio.v2 as imageio

            imageio.mimwrite(path, list(frames), fps=fps)
            return path
        except Exception as e:  # noqa: BLE001 (no imageio or no ffmpeg backend)
            path = path.with_suffix(".gif")
            print(f"mp4 needs imageio with ffmpeg ({e}); writing {path} instead")
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--snapshot", type=int, required=True, help="snapshot frames; 0 = a fresh random agent")
    p.add_argument("--seed-index", type=int, default=0)
    p.add_argument("--task", default=None, help="short task name (default: the domain's primal task)")
    p.add_argument("--steps", type=int, default=None, help="agent steps (default: one episode)")
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--key", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("rollout.gif"))
    a = p.parse_args(argv)
    pipe, agent, _ = load_agent(a.run_dir, a.snapshot, a.seed_index, a.task)
    steps = a.steps or pipe.env.episode_length
    datas, ret = rollout(pipe, agent, jax.random.PRNGKey(a.key), steps)
    frames = render_frames(pipe, datas, a.size)
    path = write_video(frames, a.out, a.fps)
    print(f"{pipe.env.name}: return {float(ret):.1f} over {steps} steps; {len(frames)} frames -> {path}")
    return path, frames, float(ret)


if __name__ == "__main__":
    main()
