"""The compiled pre-train -> fine-tune pipeline, end to end on CPU at the smoke preset.

One smoke run (module fixture) is shared; the other tests reuse its compiled functions (run.compiled
caches them per config), so the suite compiles the pipeline only a few times.
"""
import csv
import dataclasses
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from urlb_jax import checkpoint, config, run
from urlb_jax.pipeline import Pipeline, Snapshot, finetune_learners, seed_keys

ROOT = Path(__file__).resolve().parents[1]


def _read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _leaves_equal(a, b, exact=True):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        if exact:
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_allclose(x, y, rtol=2e-4, atol=2e-5)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cfg = config.smoke(checkpoint_every_chunks=1)
    root = tmp_path_factory.mktemp("runs")
    rows = run.run_pipeline(cfg, str(root), progress=False)
    return cfg, root, rows


def _snapshot_like(cfg):
    pipe = run.compiled(cfg).pipe
    return pipe.snapshot_like(seed_keys(cfg))


def test_smoke_pipeline_writes_snapshots_and_results(smoke):
    cfg, root, rows = smoke
    d = checkpoint.run_dir(root, cfg)
    assert checkpoint.available_snapshots(d) == [2000, 4000]
    assert checkpoint.read_config(d) == cfg
    results = _read_csv(d / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    assert set(results[0]) == set(run.RESULT_COLUMNS)
    frames = sorted({int(r["frame"]) for r in results})
    assert frames == [0, 2000, 4000]  # eval at step 0 and every eval_every_frames
    assert len(results) == len(frames) * cfg.num_seeds * len(cfg.tasks)
    assert all(np.isfinite(float(r["episode_reward"])) for r in results)
    assert {r["method"] for r in results} == {"icm"} and {r["pretrain_frames"] for r in results} == {"4000"}
    # that it learns is tests/test_learning.py's check: 4k frames are too few for a return that rises on every CPU
    metrics = _read_csv(d / "pretrain_metrics.csv")
    assert len(metrics) == 2 * cfg.num_seeds
    # the second chunk trains: intrinsic reward and losses are logged and finite
    assert all(np.isfinite(float(m["intr_reward"])) and float(m["num_updates"]) > 0
               for m in metrics if int(m["frame"]) == 4000)


def test_finetune_from_saved_snapshot_in_new_process(smoke):
    cfg, root, rows = smoke
    d = checkpoint.run_dir(root, cfg)
    before = _read_csv(d / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "finetune.py"), "--preset", "smoke", "--snapshot", "4000",
         "--out", str(root), "--no-progress", "--checkpoint-every-chunks", "0"],
        capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    after = _read_csv(d / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    # same snapshot, same keys: the new process reproduces the in-process fine-tune
    got = [float(r["episode_reward"]) for r in after]
    want = [float(r["episode_reward"]) for r in before]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)


def test_finished_run_sent_again_in_new_process_restores_and_ends(smoke):
    """A finished pre-train + fine-tune started again (a GPU stage is re-sent until it reports rc=0) restores
    both phases' last checkpoints, runs nothing and ends with the same results."""
    cfg, root, _ = smoke
    d = checkpoint.run_dir(root, cfg)
    before = _read_csv(d / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "pretrain.py"), "--preset", "smoke", "--out", str(root),
         "--no-progress", "--checkpoint-every-chunks", str(cfg.checkpoint_every_chunks)],
        capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    after = _read_csv(d / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    assert [r["episode_reward"] for r in after] == [r["episode_reward"] for r in before]


def test_missing_or_mismatched_snapshot_is_a_clear_error(smoke):
    cfg, root, _ = smoke
    d = checkpoint.run_dir(root, cfg)
    with pytest.raises(FileNotFoundError, match="available: \\[2000, 4000\\]"):
        checkpoint.load_snapshot(d, 3000, _snapshot_like(cfg), cfg)
    other = dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, hidden_dim=64))
    with pytest.raises(ValueError, match="hidden_dim"):
        checkpoint.load_snapshot(d, 4000, _snapshot_like(cfg), other)
    with pytest.raises(FileNotFoundError, match="config.json"):
        checkpoint.load_snapshot(root / "nowhere", 4000, _snapshot_like(cfg), cfg)


def test_finetune_folder_is_named_by_its_tasks_when_not_all_four():
    """Separate fine-tunes of one snapshot on different tasks (URLB runs one process per task) land in
    different folders of the same --out; the domain's four tasks keep the plain name."""
    cfg = config.smoke()
    assert checkpoint.finetune_name(cfg, 4000) == "finetune_4000_stand"
    assert checkpoint.finetune_name(dataclasses.replace(cfg, finetune_tasks=("run", "flip")), 0) == "finetune_0_run-flip"
    assert checkpoint.finetune_name(dataclasses.replace(cfg, finetune_tasks=()), 4000) == "finetune_4000"
    all_four = dataclasses.replace(cfg, finetune_tasks=("stand", "walk", "run", "flip"))
    assert checkpoint.finetune_name(all_four, 4000) == "finetune_4000"
    jaco = dataclasses.replace(cfg, domain="jaco", finetune_tasks=("reach_top_left",))
    assert checkpoint.finetune_name(jaco, 0) == "finetune_0_reach_top_left"


def test_finetune_over_another_runs_results_is_refused(smoke):
    """Fine-tuning the same snapshot on the same tasks with other settings (another budget, say) into the same
    --out would overwrite the first run's results (and could resume its checkpoint into this one): refused
    before any work, naming the difference."""
    cfg, root, _ = smoke
    d = checkpoint.run_dir(root, cfg) / checkpoint.finetune_name(cfg, 4000)
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    longer = dataclasses.replace(cfg, finetune_frames=8000)
    with pytest.raises(ValueError, match=r"finetune_frames: 4000 there, 8000 now.*rename that folder"):
        run.run_finetune(longer, str(root), 4000, progress=False)
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before
    # Settings of the pre-training alone do not count: a later finetune.py call with another schedule resumes.
    run._refuse_other_finetune(d, dataclasses.replace(cfg, pretrain_frames=8000, snapshots=(4000, 8000),
                                                      checkpoint_every_chunks=0))


def test_stopped_and_resumed_equals_uninterrupted(smoke, tmp_path, monkeypatch):
    """A run stopped after a checkpoint and started again resumes there and ends with the uninterrupted run's
    snapshot (exactly) and results; sent again once finished, it runs nothing. Pre-training stops on a deadline
    already passed (TimeLimitReached after its first chunk, with a checkpoint there although they are due only
    every 5 chunks); fine-tuning is "killed" after its first block (`stop_after_blocks`). Both phases share the
    stop and checkpoint helpers (urlb_jax/run.py), so one phase per mechanism covers them; one test, not two,
    because each re-runs the whole smoke pipeline (~75 s on 2 CPU cores)."""
    cfg, root, _ = smoke
    like = _snapshot_like(cfg)
    every5 = dataclasses.replace(cfg, checkpoint_every_chunks=5)
    compiled = run.compiled  # checkpoint_every_chunks is host-side only: reuse the fixture's compile
    monkeypatch.setattr(run, "compiled", lambda c: compiled(dataclasses.replace(c, checkpoint_every_chunks=1)))
    with pytest.raises(run.TimeLimitReached, match="pre-training stopped at 2000 frames") as stop:
        run.run_pretrain(every5, str(tmp_path), progress=False, deadline=time.monotonic())
    assert stop.value.frames == 2000
    d = checkpoint.run_dir(tmp_path, cfg)
    assert checkpoint.available_snapshots(d) == [2000]
    run.run_pretrain(every5, str(tmp_path), progress=False, deadline=time.monotonic() + 3600)  # resumes
    resumed = checkpoint.load_snapshot(d, 4000, like, cfg)
    reference = checkpoint.load_snapshot(checkpoint.run_dir(root, cfg), 4000, like, cfg)
    _leaves_equal(resumed, reference)

    rows_a = run.run_finetune(cfg, str(tmp_path), 4000, progress=False, stop_after_blocks=1)
    assert max(r["frame"] for r in rows_a) == 2000
    ft = d / checkpoint.finetune_name(cfg, 4000)
    assert {r["frame"] for r in _read_csv(ft / "results.csv")} == {"0", "2000"}  # written before stopping
    rows_b = run.run_finetune(cfg, str(tmp_path), 4000, progress=False)
    ref = _read_csv(checkpoint.run_dir(root, cfg) / checkpoint.finetune_name(cfg, 4000) / "results.csv")
    np.testing.assert_allclose([r["episode_reward"] for r in rows_b],
                               [float(r["episode_reward"]) for r in ref], rtol=1e-5, atol=1e-4)

    # The resumes compiled nothing: a restored state has a fresh one's shapes and shardings, so each chunk
    # function holds the one executable of the fixture's run (run.CompiledAlone keeps one per argument
    # signature; a second was a recompile, and on the GPU a miss of the persistent cache too).
    fns = compiled(cfg)
    for name in ("pretrain_chunk", "finetune_train", "evaluate"):
        assert getattr(fns, name).num_compiled == 1, name

    # Sent again once finished (as a GPU stage is, until it reports rc=0): both phases restore their last
    # checkpoint, run nothing and return the same results.
    assert run.run_pretrain(cfg, str(tmp_path), progress=False) == {}
    assert run.run_finetune(cfg, str(tmp_path), 4000, progress=False) == rows_b
    # Without checkpoints there is nothing to resume from: a time limit is refused before any work.
    with pytest.raises(ValueError, match="--checkpoint-every-chunks"):
        run.run_finetune(dataclasses.replace(cfg, checkpoint_every_chunks=0), str(tmp_path / "x"), 0,
                         progress=False, deadline=time.monotonic())


def test_out_of_time_verdict_counts_the_checkpoint_save(monkeypatch):
    """The stop verdict after a chunk budgets the next chunk and its checkpoint: a 0.2 s save before a deadline
    0.3 s away stops the run (with a quick chunk alone it would go on), and the save's seconds come back so that
    chunks without a checkpoint due are judged with it too."""
    saves = []
    monkeypatch.setattr(run.distributed, "save_checkpoint",
                        lambda layout, d, ls, progress: (saves.append(progress), time.sleep(0.2)))
    layout = types.SimpleNamespace(local=lambda ls: ls)
    now = time.monotonic()
    every1, every5 = (types.SimpleNamespace(checkpoint_every_chunks=k) for k in (1, 5))
    out, save_s = run._end_chunk(every1, layout, None, {}, 1, 10, now, now + 0.3, {"n": 1})
    assert out and 0.2 <= save_s < 1.0 and len(saves) == 1
    far = time.monotonic() + 60
    out, _ = run._end_chunk(every1, layout, None, {}, 2, 10, time.monotonic(), far, {"n": 2})
    assert not out and len(saves) == 2
    # No checkpoint due (every 5 chunks): the last save's seconds still count; out of time, it saves to resume.
    near = time.monotonic() + 0.1
    out, _ = run._end_chunk(every5, layout, None, {}, 3, 10, time.monotonic(), near, {"n": 3}, last_save_s=0.2)
    assert out and [p["n"] for p in saves] == [1, 2, 3]
    out, _ = run._end_chunk(every5, layout, None, {}, 4, 10, time.monotonic(), time.monotonic() + 60, {"n": 4},
                            last_save_s=0.2)
    assert not out and len(saves) == 3
    # A process's first chunk under a deadline (no save timed yet) checkpoints whatever the period, to time it;
    # later chunks only when due or out of time; without a deadline the period alone decides.
    every10 = types.SimpleNamespace(checkpoint_every_chunks=10)
    out, save_s = run._end_chunk(every10, layout, None, {}, 3, 10, time.monotonic(), time.monotonic() + 60, {"n": 5})
    assert not out and save_s >= 0.2 and len(saves) == 4
    out, _ = run._end_chunk(every10, layout, None, {}, 4, 10, time.monotonic(), time.monotonic() + 60, {"n": 6},
                            last_save_s=save_s)
    assert not out and len(saves) == 4
    out, save_s = run._end_chunk(every10, layout, None, {}, 3, 10, time.monotonic(), None, {"n": 7})
    assert not out and save_s == 0.0 and len(saves) == 4


def test_progress_bar_shows_checkpoint_seconds_only_with_checkpoints():
    """Device logs carry the last checkpoint write's seconds (ckpt_s) beside frames/s, and runs without
    checkpoints show none rather than a misleading 0.0."""
    with_ckpt, without = (types.SimpleNamespace(checkpoint_every_chunks=k) for k in (1, 0))
    assert run._ckpt_postfix(with_ckpt, 3.14159) == {"ckpt_s": "3.1"}
    assert run._ckpt_postfix(without, 3.14159) == {}


@pytest.mark.slow  # a second pipeline compile (~2.5 min on CPU); the learner-level check (tests/test_ddpg.py) runs in CI
def test_seed_in_batch_equals_seed_alone(smoke):
    """Seed i of a vmapped batch is seed i run alone: same initial state and key streams (exactly), same
    random-phase actions, and the same trajectory up to float32 rounding. (Over a whole episode the walker's
    chaotic physics amplifies batch-size-dependent rounding of XLA:CPU, so only the first steps are
    compared tightly; the learner updates themselves are checked under vmap in tests/test_ddpg.py.)"""
    cfg, _, _ = smoke
    # URLB's replay rule: no episode finishes within the first chunk, so it has no updates and the agents must
    # match exactly-ish (with updates, the chaotic trajectories' rounding would reach the learner).
    cfg = dataclasses.replace(cfg, sample_running_episodes=False)
    alone = dataclasses.replace(cfg, num_seeds=1, seed=cfg.seed + 1)
    fb, fa = run.compiled(cfg), run.compiled(alone)
    lb = fb.init_pretrain(seed_keys(cfg))
    la = fa.init_pretrain(seed_keys(alone))
    _leaves_equal(la, jax.tree.map(lambda x: x[1:2], lb), exact=False)
    lb, _ = fb.pretrain_chunk(lb, jnp.int32(0))
    la, _ = fa.pretrain_chunk(la, jnp.int32(0))
    buf_b, buf_a = jax.tree.map(lambda x: np.asarray(x)[1:2], lb.buffer), la.buffer
    n_random = cfg.ddpg.num_seed_frames // cfg.num_envs  # vector steps of uniform random actions
    np.testing.assert_array_equal(np.asarray(buf_a.action)[:, :, 1:n_random + 1],
                                  buf_b.action[:, :, 1:n_random + 1])
    np.testing.assert_allclose(np.asarray(buf_a.obs)[:, :, :6], buf_b.obs[:, :, :6], rtol=1e-3, atol=1e-3)
    _leaves_equal(la.agent, jax.tree.map(lambda x: np.asarray(x)[1:2], lb.agent), exact=False)


@pytest.mark.slow  # two fine-tune compiles (~2 min on CPU)
def test_learner_in_a_batch_of_tasks_equals_it_in_a_batch_of_its_task():
    """Learner (seed, run) of a fine-tune batch over two tasks is the learner of a batch of run alone: the
    same key and initial state, the same random-phase actions (exactly) and the same first steps up to
    float32 rounding. So a batch's other tasks change a learner only through rounding (docs/RESULTS.md,
    walker run: the 40-learner run of four tasks against 10-learner runs of one)."""
    # URLB's replay rule: no episode finishes within the first block, so it has no updates (as above)
    both = config.smoke(finetune_tasks=("stand", "run"), sample_running_episodes=False)
    alone = dataclasses.replace(both, finetune_tasks=("run",))
    fns_b, fns_a = run.compiled(both), run.compiled(alone)
    pipe_b, pipe_a = fns_b.pipe, fns_a.pipe
    _, tasks_b, keys_b = finetune_learners(both, pipe_b.task_ids, 0)
    _, tasks_a, keys_a = finetune_learners(alone, pipe_a.task_ids, 0)
    is_run = np.asarray(tasks_b) == pipe_a.task_ids[0]  # learners 1 and 3: (seed 0, run), (seed 1, run)
    np.testing.assert_array_equal(np.flatnonzero(is_run), [1, 3])
    np.testing.assert_array_equal(np.asarray(keys_b)[is_run], np.asarray(keys_a))
    take_run = lambda tree: jax.tree.map(lambda x: np.asarray(x)[is_run], tree)  # noqa: E731
    lb, la = fns_b.init_scratch(tasks_b, keys_b), fns_a.init_scratch(tasks_a, keys_a)
    _leaves_equal(la, take_run(lb), exact=False)
    lb, _ = jax.jit(jax.vmap(pipe_b.finetune_train, in_axes=(0, None)))(lb, jnp.int32(0))
    la, _ = jax.jit(jax.vmap(pipe_a.finetune_train, in_axes=(0, None)))(la, jnp.int32(0))
    buf_b, buf_a = take_run(lb.buffer), la.buffer
    n_random = both.ddpg.num_seed_frames // both.num_envs  # vector steps of uniform random actions
    np.testing.assert_array_equal(np.asarray(buf_a.action)[:, :, 1:n_random + 1],
                                  buf_b.action[:, :, 1:n_random + 1])
    np.testing.assert_allclose(np.asarray(buf_a.obs)[:, :, :6], buf_b.obs[:, :, :6], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(np.asarray(buf_a.reward)[:, :, :6], buf_b.reward[:, :, :6], rtol=1e-3, atol=1e-3)
    _leaves_equal(la.agent, take_run(lb.agent), exact=False)


@pytest.mark.slow  # traces the whole pipeline (~40 s on CPU)
@pytest.mark.parametrize("method", ["aps"])
def test_chunks_keep_the_learner_state_type(method):
    """A chunk returns a state of exactly the input's avals, so the next chunk never recompiles."""
    hp = () if method == "none" else (("hidden_dim", 32),)
    cfg = config.smoke(num_seeds=1, method=method, method_hparams=hp)
    pipe = Pipeline(cfg)
    ls = jax.eval_shape(jax.vmap(pipe.init_pretrain), seed_keys(cfg))
    out = jax.eval_shape(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), ls, jnp.int32(0))[0]
    ft = jax.eval_shape(jax.vmap(pipe.init_finetune), Snapshot(ls.agent, ls.method),
                        jnp.zeros((1,), jnp.int32), seed_keys(cfg))
    ft_out = jax.eval_shape(jax.vmap(pipe.finetune_block, in_axes=(0, None)), ft, jnp.int32(0))[0]
    aval = lambda t: [(x.shape, x.dtype, x.weak_type) for x in jax.tree.leaves(t)]  # noqa: E731
    assert aval(ls) == aval(out)
    assert aval(ft) == aval(ft_out)


def test_bad_config_names_the_valid_choices():
    with pytest.raises(ValueError, match="valid: walker, quadruped, jaco"):
        config.smoke(domain="cheetah").validate(1000)
    with pytest.raises(ValueError, match="valid methods: .*icm"):
        Pipeline(config.smoke(method="curiosity"))
    with pytest.raises(ValueError, match="update_every_steps"):
        config.smoke(num_envs=3).validate(1000)


@pytest.mark.slow  # compiles the walker step and the renderer once more (~1 min on 2 CPU cores)
def test_video_of_a_saved_snapshot(smoke, tmp_path):
    """scripts/video.py: a deterministic rollout of a pre-trained seed, rendered larger, written as a GIF."""
    import importlib.util

    from PIL import Image

    cfg, root, _ = smoke
    spec = importlib.util.spec_from_file_location("video", Path(__file__).parents[1] / "scripts" / "video.py")
    video = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(video)
    run_dir = checkpoint.run_dir(root, cfg)
    path, frames, ret = video.main([str(run_dir), "--snapshot", "4000", "--seed-index", "1", "--steps", "6",
                                    "--size", "32", "--out", str(tmp_path / "walker.gif")])
    assert frames.shape == (7, 32, 32, 3) and frames.dtype == np.uint8 and np.isfinite(ret)
    assert frames.std() > 0  # not a blank image
    with Image.open(path) as im:
        assert im.n_frames == 7 and im.size == (32, 32)
    with pytest.raises(ValueError, match="out of range"):
        video.main([str(run_dir), "--snapshot", "4000", "--seed-index", "5"])


def test_updates_wait_for_sampleable_data():
    """URLB's rule waits for the first finished episodes (vector step L); sample_running_episodes lets the
    updates start as soon as n steps of the running episodes are written."""
    from urlb_jax import replay

    cfg = config.smoke()
    assert cfg.num_envs > 1 and cfg.samples_running_episodes  # auto: on for E > 1 ...
    assert not dataclasses.replace(cfg, num_envs=1).samples_running_episodes  # ... URLB's rule at E = 1
    urlb = Pipeline(dataclasses.replace(cfg, sample_running_episodes=False))
    fresh = Pipeline(dataclasses.replace(cfg, sample_running_episodes=True))
    n, L = cfg.ddpg.nstep, urlb.L
    # vector step g = n - 1 has written n steps of the running episodes (the buffer started empty)
    assert not bool(urlb._has_data(jnp.int32(n - 1), jnp.int32(n)))
    assert bool(urlb._has_data(jnp.int32(L), jnp.int32(L + 1)))
    assert bool(fresh._has_data(jnp.int32(n - 1), jnp.int32(n)))
    assert not bool(fresh._has_data(jnp.int32(n - 2), jnp.int32(n - 1)))
    # the gate is the buffer's own rule (tests/test_replay.py checks it at every step)
    buf = replay.init(2 * cfg.num_envs, L, 3, 2, 0, cfg.num_envs).replace(written=jnp.int32(n))
    assert bool(replay.sampleable(buf, n, include_running=True)) == bool(fresh._has_data(jnp.int32(n - 1), n))


def test_pipeline_samples_under_the_configs_replay_rules():
    """The replay quirk flags reach the learner's batches: the skill off-by-one (URLB's meta[idx-1] by
    default, meta[idx] with replay_skill_offset_fix) and sample_running_episodes."""
    from urlb_jax import replay

    cfg = config.smoke(method="diayn")
    E, L, K = cfg.num_envs, 5, 3
    buf = replay.init(2 * E, L, 2, 1, K, E)
    meta = jnp.arange(2 * E * (L + 1) * K, dtype=jnp.float32).reshape(2 * E, L + 1, K)
    buf = buf.replace(skill=meta, num_valid=jnp.int32(E), cursor=jnp.int32(E), written=jnp.int32(L))
    key = jax.random.key(0)
    for fix in (False, True):
        for running in (False, True):
            c = dataclasses.replace(cfg, replay_skill_offset_fix=fix, sample_running_episodes=running)
            got = Pipeline(c)._sample(buf, key)
            want = replay.sample(buf, key, c.ddpg.batch_size, c.ddpg.nstep, c.ddpg.discount,
                                 skill_offset_fix=fix, include_running=running)
            jax.tree.map(np.testing.assert_array_equal, got, want)
            slot, idx = replay.sample_indices(buf, key, c.ddpg.batch_size, c.ddpg.nstep, running)
            np.testing.assert_array_equal(got.skill, meta[slot, idx if fix else idx - 1])
            assert running == bool((np.asarray(slot) >= E).any())  # the running slots are E..2E-1


def test_compiled_alone_clears_before_lowering_and_keeps_one_executable_per_signature(monkeypatch):
    """run.CompiledAlone's mechanics on a tiny function (the jaco order hazard itself: the slow test below)."""
    clears = []
    real_clear = jax.clear_caches
    monkeypatch.setattr(jax, "clear_caches", lambda: (clears.append(1), real_clear()))
    f = run.CompiledAlone(jax.jit(lambda x: x * 2.0))
    np.testing.assert_array_equal(f(jnp.ones(3)), 2.0 * np.ones(3))
    f(jnp.zeros(3))  # same signature: the kept executable
    assert (f.num_compiled, len(clears)) == (1, 1)
    f(jnp.ones(4))  # another shape: compiled alone again
    assert (f.num_compiled, len(clears)) == (2, 2)
    assert jax.eval_shape(f, jnp.ones(5)).shape == (5,)  # under a transformation: the plain jit
    assert (f.num_compiled, len(clears)) == (2, 2)


@pytest.mark.slow  # traces jaco's evaluation three times and its training block once (~2.5 min on 2 CPU cores)
def test_entry_points_compile_to_one_module_whatever_was_traced_first():
    """run.CompiledAlone: jaco's evaluation lowered after its training chunk is another module (so another
    persistent-cache key) than lowered first, as a fresh run and a resume order them; lowered alone it is the
    same module either way. (Walker's modules do not depend on the order; jaco's, likely its mesh collisions, do.)"""
    cfg = config.smoke(domain="jaco", method="none", finetune_tasks=("reach_top_left",))
    fns = run.compiled(cfg)
    keys = seed_keys(cfg)
    state = jax.eval_shape(fns.init_scratch, jnp.zeros((cfg.num_seeds,), jnp.int32), keys)
    first = fns.evaluate.lower_alone(state, keys).as_text()
    fns.finetune_train.lower_alone(state, jnp.int32(0))  # a resume's first trace (after the init's)
    after_the_chunk = fns.evaluate.lower(state, keys).as_text()  # then its evaluation's, not cleared
    assert after_the_chunk != first, "jax no longer lowers by trace history: run.CompiledAlone can go"
    assert fns.evaluate.lower_alone(state, keys).as_text() == first


def test_tasks_of_a_domain_share_one_compiled_program():
    """The downstream task is data (the learner state's env.task_id), not part of the program: fine-tuning walker
    walk lowers to the same modules as walker stand, so one persistent-cache entry (and one carried GPU cache tar,
    docs/BENCHMARKS.md) serves every task of a domain at the same seed count."""
    modules = []
    for task in ("stand", "walk"):
        cfg = config.smoke(method="none", finetune_tasks=(task,))
        fns = run.compiled(cfg)
        keys = seed_keys(cfg)
        task_ids = jnp.full((cfg.num_seeds,), fns.pipe.task_ids[0], jnp.int32)
        state = jax.eval_shape(fns.init_scratch, task_ids, keys)
        modules.append((fns.pipe.task_ids, fns.finetune_train.lower_alone(state, jnp.int32(0)).as_text(),
                        fns.evaluate.lower_alone(state, keys).as_text()))
    (stand_ids, stand_train, stand_eval), (walk_ids, walk_train, walk_eval) = modules
    assert stand_ids != walk_ids  # the configs do differ in their task
    assert walk_train == stand_train
    assert walk_eval == stand_eval
