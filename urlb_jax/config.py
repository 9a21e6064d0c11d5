"""Pipeline configuration: frozen dataclasses with URLB's defaults (pretrain.yaml / finetune.yaml, SPEC §6.1).

Frames are physics control steps of the underlying env; agent steps = frames / action_repeat. With E
environments per seed, one *vector step* advances every env by one agent step (E agent steps in all), and
URLB's update-to-data ratio (one update every `update_every_steps` agent steps) is kept by doing
E / update_every_steps updates per vector step.
"""
from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from agents.ddpg import DDPGConfig
from envs.registry import DOMAINS, OBS_TYPES, PRIMAL_TASKS

SNAPSHOT_FRAMES = (100_000, 500_000, 1_000_000, 2_000_000)


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """One pre-train -> fine-tune experiment: a domain, a method, many seeds."""

    domain: str = "walker"
    method: str = "icm"  # agents.base.METHODS name; "none" = no intrinsic reward (from-scratch DDPG)
    obs_type: str = "states"
    num_seeds: int = 10
    seed: int = 1  # base seed; seed i of the batch uses PRNGKey(seed + i), so seeds 1, 2 then --seed 3
    num_envs: int = 16  # E environments per seed (URLB: 1); see docs/PIPELINE.md for the measured effect
    action_repeat: int = 1  # 1 for states, 2 for pixels
    physics: str = "fast"  # envs.physics_settings.SETTINGS
    pretrain_frames: int = 2_000_000
    snapshots: tuple[int, ...] = SNAPSHOT_FRAMES  # frames at which the pre-trained agent is saved
    finetune_frames: int = 100_000  # the paper's protocol (finetune.yaml says 2M: URLB quirk, SPEC §8.1)
    finetune_tasks: tuple[str, ...] = ()  # short task names; () = the domain's four tasks
    finetune_snapshots: tuple[int, ...] = ()  # which snapshots to fine-tune; () = all of `snapshots`
    eval_every_frames: int = 10_000
    num_eval_episodes: int = 10
    replay_capacity: int = 1_000_000  # transitions per seed (and per fine-tune run)
    # Also sample the running episodes' complete n-step windows (urlb_jax.replay). URLB samples finished
    # episodes only; with E > 1 lockstep envs that makes the newest data a whole episode (L*E/2 updates) old,
    # and walker from scratch at E=16 then scored 43-70% of the paper (docs/RESULTS.md). None = auto: on when
    # num_envs > 1, off at URLB's E=1 (URLB's rule exactly). Use `samples_running_episodes` for the value.
    sample_running_episodes: bool | None = None
    # URLB quirk (SPEC §0.1, §8 item 13): a sampled transition carries the meta of step idx-1, the previous action's
    # skill (off by one where the skill changes). True gives meta[idx], the skill that chose the action.
    replay_skill_offset_fix: bool = False
    checkpoint_every_chunks: int = 0  # full learner-state checkpoint (replay included) every k chunks; 0 = off
    pretrain_chunk_frames: int = 100_000  # frames per compiled chunk between host callbacks
    ddpg: DDPGConfig = DDPGConfig()
    method_hparams: tuple[tuple[str, Any], ...] = ()  # overrides of the method's URLB defaults

    # -------------------------------------------------------------- derived values
    @property
    def primal_task(self) -> str:
        return PRIMAL_TASKS[self.domain].split("_", 1)[1]

    @property
    def tasks(self) -> tuple[str, ...]:
        return self.finetune_tasks or DOMAINS[self.domain]

    @property
    def snapshots_to_finetune(self) -> tuple[int, ...]:
        return self.finetune_snapshots or self.snapshots

    @property
    def samples_running_episodes(self) -> bool:
        """sample_running_episodes with None resolved: on when num_envs > 1."""
        if self.sample_running_episodes is None:
            return self.num_envs > 1
        return self.sample_running_episodes

    @property
    def frames_per_vector_step(self) -> int:
        return self.num_envs * self.action_repeat

    def validate(self, episode_frames: int) -> "PipelineConfig":
        """Raises ValueError naming the bad field and the valid choices."""
        if self.domain not in DOMAINS:
            raise ValueError(f"unknown domain {self.domain!r}; valid: {', '.join(DOMAINS)}")
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"unknown obs_type {self.obs_type!r}; valid: {OBS_TYPES}")
        bad = [t for t in self.tasks if t not in DOMAINS[self.domain]]
        if bad:
            raise ValueError(f"unknown tasks {bad} for {self.domain}; valid: {DOMAINS[self.domain]}")
        if self.num_seeds < 1 or self.num_envs < 1:
            raise ValueError("num_seeds and num_envs must be >= 1")
        if self.num_envs > 1 and self.num_envs % self.ddpg.update_every_steps:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be 1 or a multiple of update_every_steps "
                f"({self.ddpg.update_every_steps}) to keep URLB's update-to-data ratio"
            )
        fpv = self.frames_per_vector_step
        for name in ("pretrain_frames", "finetune_frames", "eval_every_frames", "pretrain_chunk_frames"):
            value = getattr(self, name)
            if value % fpv:
                raise ValueError(f"{name}={value} must be a multiple of num_envs*action_repeat={fpv}")
        if self.finetune_frames % self.eval_every_frames:
            raise ValueError("finetune_frames must be a multiple of eval_every_frames")
        for s in self.snapshots:
            if s % self.pretrain_chunk_frames or not 0 < s <= self.pretrain_frames:
                raise ValueError(
                    f"snapshot frame {s} must be a positive multiple of pretrain_chunk_frames="
                    f"{self.pretrain_chunk_frames} and <= pretrain_frames={self.pretrain_frames}"
                )
        for s in self.snapshots_to_finetune:
            if s not in self.snapshots:
                raise ValueError(f"finetune snapshot {s} not in snapshots {self.snapshots}")
        if episode_frames % self.action_repeat:
            raise ValueError("action_repeat must divide the episode length")
        return self

    def replay_slots(self, episode_len: int, frames: int) -> int:
        """Episode slots per seed: capacity in transitions (at most what the phase produces), rounded up
        to a multiple of num_envs, plus num_envs for the episodes in progress."""
        steps = min(self.replay_capacity, frames // self.action_repeat)
        episodes = max(1, math.ceil(steps / episode_len))
        episodes = math.ceil(episodes / self.num_envs) * self.num_envs
        return episodes + self.num_envs

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True, default=list)


def config_from_json(text: str) -> PipelineConfig:
    raw = json.loads(text)
    raw["ddpg"] = DDPGConfig(**raw["ddpg"])
    for k in ("snapshots", "finetune_tasks", "finetune_snapshots"):
        raw[k] = tuple(raw[k])
    raw["method_hparams"] = tuple(tuple(p) for p in raw["method_hparams"])
    return PipelineConfig(**raw)


# Fields that must agree between a snapshot and the config that fine-tunes from it.
SNAPSHOT_KEYS = ("domain", "method", "obs_type", "num_seeds", "method_hparams", "action_repeat")


# Method flags that act in fine-tuning only (the quirk fixes of skill handling and APS's transfer), so one
# snapshot can be fine-tuned with either value.
FINETUNE_ONLY_HPARAMS = frozenset({"finetune_random_skills", "random_z_per_episode", "transfer_sf", "reversed_lstsq"})


def _pretrain_hparams(cfg: PipelineConfig) -> tuple:
    return tuple(kv for kv in cfg.method_hparams if kv[0] not in FINETUNE_ONLY_HPARAMS)


def check_snapshot_compatible(saved: PipelineConfig, cfg: PipelineConfig) -> None:
    get = lambda c, k: _pretrain_hparams(c) if k == "method_hparams" else getattr(c, k)  # noqa: E731
    diffs = [
        f"{k}: snapshot has {get(saved, k)!r}, config has {get(cfg, k)!r}"
        for k in SNAPSHOT_KEYS
        if get(saved, k) != get(cfg, k)
    ]
    for k in ("hidden_dim", "feature_dim"):
        if getattr(saved.ddpg, k) != getattr(cfg.ddpg, k):
            diffs.append(f"ddpg.{k}: snapshot has {getattr(saved.ddpg, k)}, config has {getattr(cfg.ddpg, k)}")
    if diffs:
        raise ValueError("snapshot does not match the config:\n  " + "\n  ".join(diffs))


def smoke(**overrides) -> PipelineConfig:
    """A tiny CPU preset: tiny networks, short phases, few seeds; the whole pipeline in about a minute."""
    base = dict(
        domain="walker", method="icm", num_seeds=2, num_envs=2, pretrain_frames=4_000,
        snapshots=(2_000, 4_000), pretrain_chunk_frames=2_000, finetune_frames=4_000,
        eval_every_frames=2_000, num_eval_episodes=2, finetune_tasks=("stand",),
        finetune_snapshots=(4_000,),
        ddpg=DDPGConfig(hidden_dim=32, batch_size=32, num_seed_frames=1_000),
    )
    base.update(overrides)
    return PipelineConfig(**base)


def paper_pixels(**overrides) -> PipelineConfig:
    """The paper's pixel protocol (SPEC §0.2, §6.5): 84x84 frames stacked 3, action repeat 2, batch 256.

    Replay: 1M transitions of single uint8 frames is ~21 GB per seed (urlb_jax/replay.py); lower
    --replay-capacity to fit many seeds on one GPU.
    """
    # num_envs 8: with action repeat 2 a vector step is 16 frames, which divides the 10k-frame eval period
    # (16 envs would make it 32, which does not)
    base = dict(obs_type="pixels", action_repeat=2, num_envs=8, ddpg=DDPGConfig(batch_size=256, action_repeat=2))
    base.update(overrides)
    return PipelineConfig(**base)


def urlb(**overrides) -> PipelineConfig:
    """URLB's data schedule exactly: one environment per seed, so an update every 2 env steps of one stream, and
    the replay samples finished episodes only (SPEC §6). The default's E = 16 keeps the update-to-data ratio but
    not the stream: at paper scale it scored 1.4-1.6 standard errors above this on quadruped stand and jump
    (docs/RESULTS.md). MJX at one env per seed is latency-bound (wall times in docs/BENCHMARKS.md)."""
    return PipelineConfig(**{"num_envs": 1, **overrides})


def urlb_pixels(**overrides) -> PipelineConfig:
    """paper_pixels at URLB's one environment per seed (see urlb)."""
    return paper_pixels(**{"num_envs": 1, **overrides})


def smoke_pixels(**overrides) -> PipelineConfig:
    """A tiny CPU pixel run: 1 walker seed, 1 env, 2 pre-training episodes (the second with 250 updates), ICM
    with small nets, batch 8. Slow on CPU (the conv encoder's updates and the renderer dominate)."""
    base = dict(
        domain="walker", method="icm", obs_type="pixels", action_repeat=2, num_seeds=1, num_envs=1,
        pretrain_frames=2_000, snapshots=(2_000,), pretrain_chunk_frames=1_000, finetune_frames=2_000,
        eval_every_frames=1_000, num_eval_episodes=1, finetune_tasks=("stand",), method_hparams=(("hidden_dim", 32),),
        ddpg=DDPGConfig(hidden_dim=32, batch_size=8, num_seed_frames=1_000, action_repeat=2),
    )
    base.update(overrides)
    return PipelineConfig(**base)
