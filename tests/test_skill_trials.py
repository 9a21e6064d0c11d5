"""Fine-tuning with the best skill (the fix of DIAYN's and SMM's random fine-tuning skills, SPEC §8.7-8.8):
each skill is tried for one episode, then the best on the task is kept."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.base import make_method
from urlb_jax import config, skill_trials
from urlb_jax.pipeline import Pipeline


def test_choose_draws_untried_skills_without_repeats():
    trials = skill_trials.init(6)._replace(episodes=jnp.array([1.0, 0, 0, 1, 0, 0]))
    seen = set()
    for i in range(50):
        z = np.asarray(skill_trials.choose(jax.random.key(i), trials, 3))
        idx = z.argmax(axis=1)
        assert z.shape == (3, 6) and np.all(z.sum(axis=1) == 1.0)
        assert len(set(idx)) == 3 and set(idx) <= {1, 2, 4, 5}  # distinct, all untried
        seen.add(tuple(idx))
    assert len(seen) > 5  # a random order, not a fixed one
    # fewer untried skills than episodes: the untried ones repeat, the tried ones are not drawn
    one_left = trials._replace(episodes=jnp.array([1.0, 1, 1, 1, 0, 1]))
    assert np.all(np.asarray(skill_trials.choose(jax.random.key(0), one_left, 3)).argmax(axis=1) == 4)


def test_record_and_best_match_numpy():
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 4, size=10)
    ret = rng.normal(size=10).astype(np.float32) * 100
    trials = skill_trials.record(skill_trials.init(4), jax.nn.one_hot(idx, 4), jnp.asarray(ret))
    sums = np.array([ret[idx == k].sum() for k in range(4)])
    counts = np.array([(idx == k).sum() for k in range(4)])
    np.testing.assert_allclose(trials.return_sum, sums, rtol=1e-5)
    np.testing.assert_array_equal(trials.episodes, counts)
    means = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    assert int(np.argmax(skill_trials.best(trials))) == int(np.argmax(means))
    assert bool(skill_trials.all_tried(trials)) == bool(np.all(counts > 0))


@pytest.mark.parametrize("name,flag,ft_every_default", [("diayn", "finetune_random_skills", 50),
                                                         ("smm", "random_z_per_episode", 0)])
def test_flag_selects_best_skill_fine_tuning(name, flag, ft_every_default):
    quirk = make_method(name, 8, 2, hidden_dim=32)
    fix = make_method(name, 8, 2, hidden_dim=32, **{flag: False})
    assert not quirk.finetune_best_skill and quirk.finetune_skill_every == ft_every_default  # URLB default
    assert fix.finetune_best_skill and fix.finetune_skill_every == 0


def test_pipeline_tries_each_skill_for_an_episode_then_keeps_the_best():
    """Smoke walker, E = 2 envs, 4 DIAYN skills: the first two episode rounds (one per 2k-frame block) try
    the four skills once each; then the best trial return is fixed for acting and evaluation. (The blocks run
    without their evaluation episodes, which would double the CPU time; evaluation's skill is checked directly.)"""
    cfg = config.smoke(method="diayn", num_seeds=1,
                       method_hparams=(("hidden_dim", 32), ("skill_dim", 4), ("finetune_random_skills", False)))
    pipe = Pipeline(cfg)
    block = jax.jit(pipe.finetune_train)
    # jitted as urlb_jax/run.py does (op by op, walker's reset and the inits took ~85 s on 2 CPU cores)
    ls = jax.jit(lambda t, k: pipe.init_finetune(None, t, k))(jnp.int32(0), jax.random.key(3))
    assert pipe.L * cfg.num_envs == cfg.eval_every_frames  # one episode round per block
    tried = []
    for b in range(2):
        skills = np.asarray(ls.skill)  # [E, 4] this round's skills, kept for the whole episode
        assert not bool(ls.use_fixed_skill)
        idx = list(skills.argmax(axis=1))
        assert len(set(idx)) == 2 and not set(idx) & set(tried)  # two skills not tried before
        ls, _ = block(ls, jnp.int32(b))
        tried += idx
        # each finished episode's return is recorded under its skill
        np.testing.assert_allclose(np.asarray(ls.skill_trials.return_sum)[idx], ls.last_return, rtol=1e-5)
        np.testing.assert_array_equal(np.asarray(ls.skill_trials.episodes)[idx], [1.0, 1.0])
    assert sorted(tried) == [0, 1, 2, 3]
    assert bool(ls.use_fixed_skill)
    best = int(np.argmax(ls.skill_trials.return_sum))
    np.testing.assert_array_equal(ls.fixed_skill, np.eye(4)[best])
    np.testing.assert_array_equal(ls.skill, np.eye(4)[[best, best]])  # every env now acts with the best
    eval_skill = pipe._skills(ls.fixed_skill, ls.use_fixed_skill, jax.random.key(5), 1)  # as evaluate draws it
    np.testing.assert_array_equal(eval_skill, np.eye(4)[[best]])
    ls, _ = block(ls, jnp.int32(2))
    np.testing.assert_array_equal(ls.skill, np.eye(4)[[best, best]])  # and keeps it
    np.testing.assert_array_equal(ls.skill_trials.episodes, [1.0, 1.0, 1.0, 1.0])  # no more trials


def test_a_snapshot_fine_tunes_with_either_value_of_a_fine_tuning_flag():
    saved = config.smoke(method="diayn", method_hparams=(("skill_dim", 4),))
    fix = config.smoke(method="diayn", method_hparams=(("finetune_random_skills", False), ("skill_dim", 4)))
    config.check_snapshot_compatible(saved, fix)  # fine-tuning-only flag: no error
    other = config.smoke(method="diayn", method_hparams=(("skill_dim", 8),))
    with pytest.raises(ValueError, match="method_hparams"):
        config.check_snapshot_compatible(saved, other)
