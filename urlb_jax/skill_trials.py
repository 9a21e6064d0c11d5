"""Fine-tuning with the best pre-trained skill: try each one-hot skill for an episode, then keep the best.

This is the fix of two URLB quirks (SPEC §8.7, §8.8): DIAYN fine-tunes with random skills resampled every
50 steps, and SMM's best-z routine (url_benchmark agent/smm.py:update_meta_ft, "the fine-tuning procedure
described in DIAYN") is inverted and never runs, so z stays random per episode. The intended procedure: each
episode tries a skill not tried yet, drawn uniformly; once every skill has had an episode, the one with the
highest extrinsic return is used for acting, evaluation and every later episode.

With E environments per seed the E episodes of a round (they start and end together) try E different
skills at once; when fewer untried skills than E are left, the extra environments repeat untried ones, and a
skill's score is the mean return of its trial episodes.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from urlb_jax.types import Array, PRNGKey


class SkillTrials(NamedTuple):
    return_sum: Array  # [skill_dim] summed extrinsic return of the skill's trial episodes
    episodes: Array  # [skill_dim] trial episodes finished with the skill


def init(skill_dim: int) -> SkillTrials:
    return SkillTrials(jnp.zeros((skill_dim,), jnp.float32), jnp.zeros((skill_dim,), jnp.float32))


def all_tried(trials: SkillTrials) -> Array:
    return jnp.all(trials.episodes > 0)


def choose(key: PRNGKey, trials: SkillTrials, n: int) -> Array:
    """One-hot skills [n, skill_dim] for the next n episodes: untried skills, in a uniformly random order,
    each once while there are at least n of them; then repeats of the untried ones (the order is random)."""
    skill_dim = trials.episodes.shape[0]
    untried = trials.episodes == 0
    # Random priorities; untried skills sort before tried ones.
    priority = jax.random.uniform(key, (skill_dim,)) + jnp.where(untried, 0.0, 2.0)
    order = jnp.argsort(priority)
    n_untried = jnp.maximum(jnp.sum(untried), 1)
    idx = order[jnp.arange(n) % n_untried]
    return jax.nn.one_hot(idx, skill_dim, dtype=jnp.float32)


def record(trials: SkillTrials, skills: Array, returns: Array) -> SkillTrials:
    """Adds the finished episodes' returns [n] under their one-hot skills [n, skill_dim]."""
    return SkillTrials(trials.return_sum + returns @ skills, trials.episodes + jnp.sum(skills, axis=0))


def best(trials: SkillTrials) -> Array:
    """The one-hot skill [skill_dim] with the highest mean trial return (the first of ties)."""
    mean = trials.return_sum / jnp.maximum(trials.episodes, 1.0)
    return jax.nn.one_hot(jnp.argmax(mean), trials.episodes.shape[0], dtype=jnp.float32)
