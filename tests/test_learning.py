"""DDPG learns an easy task through the whole compiled pipeline: walker stand from scratch, on CPU.

The smoke preset's 4k frames are too few for this: whether its return rises depends on the CPU's float
rounding (its ICM fine-tune's seed 2 fell from 214 to 92 on an AVX-512 host and ended at 193 on an AVX2 host;
docs/BENCHMARKS.md, seventy-second session). Here, 16k frames at E = 16 with a 64-wide learner, the eval return
went from 83 / 126 to 180 / 236 (seeds 1 / 2; the same with XLA held to AVX2) and from 108 / 112 to 174 / 177
(seeds 3 / 4), in ~140 s on a 2-core host, most of it compiling.
"""
import numpy as np

from agents.ddpg import DDPGConfig
from urlb_jax import config, run


def test_ddpg_from_scratch_learns_walker_stand(tmp_path):
    cfg = config.smoke(method="none", num_envs=16, finetune_frames=16_000, eval_every_frames=8_000,
                       ddpg=DDPGConfig(hidden_dim=64, batch_size=64, num_seed_frames=1_000))
    rows = run.run_finetune(cfg, str(tmp_path), 0, progress=False)  # snapshot 0: the random-init baseline

    def returns(frame):  # one eval return per seed (2 episodes each)
        return np.array([float(r["episode_reward"]) for r in rows if int(r["frame"]) == frame])

    start, end = returns(0), returns(16_000)
    assert start.shape == end.shape == (cfg.num_seeds,)
    assert np.all(end > start), (start, end)  # every seed improves on its untrained policy
    assert end.mean() > 1.4 * start.mean(), (start, end)  # and by a margin (measured: about 2x)
