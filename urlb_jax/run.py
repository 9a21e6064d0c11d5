"""Host drivers: run the compiled chunks, show progress, write logs, snapshots, checkpoints and results.

`run_pretrain` and `run_finetune` are what scripts/pretrain.py and scripts/finetune.py call.
Results (the contract with urlb_jax.evaluate / scripts/report.py): `results.csv`, one row per evaluation,
columns RESULT_COLUMNS.
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import io
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from urlb_jax import checkpoint, distributed
from urlb_jax.config import PipelineConfig
from urlb_jax.pipeline import Pipeline, Snapshot, finetune_learners, seed_keys

RESULT_COLUMNS = ("obs_type", "domain", "task", "method", "pretrain_frames", "seed", "frame",
                  "episode_reward")


def _csv_text(rows: list[dict], columns) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns))
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _metric_rows(metrics, seeds, **fixed) -> list[dict]:
    """Per-seed rows from a dict of [num_learners] arrays."""
    host = {k: np.asarray(v) for k, v in metrics.items()}
    return [dict(fixed, seed=int(s), **{k: float(v[i]) for k, v in host.items()})
            for i, s in enumerate(seeds)]


def _write_rows(path: Path, rows: list[dict]) -> None:
    if rows:
        columns = list(dict.fromkeys(k for r in rows for k in r))
        checkpoint.write_text_atomic(path, _csv_text(rows, columns))


class CompiledAlone:
    """A jitted entry point, compiled ahead of time on its first call with jax's in-memory caches cleared just
    before it is traced. jax seems to lower a nested jitted function (jnp.where's, inside jnp.remainder, say) once
    per traced jaxpr and number the copies, with which call sites share one set by what earlier traces left in its
    caches (not traced further): jaco's evaluation lowered after its training chunk gave another module than lowered
    first (function names and two duplicated `_where`s; `tests/test_pipeline.py`), so another persistent-cache
    key. A fresh run traces the evaluation first (the step-0 one), a resume the chunk first, so every GPU resume
    compiled both again (jaco, H200, 2026-12-23: 73 + 65 s). Cleared first, each module depends on itself alone.
    One executable per argument signature (shapes, dtypes, shardings). Other jitted functions lose their
    in-memory executables at each clear (the inits, run once, and small helpers; the persistent cache stays).
    Under a jax transformation (eval_shape, vmap) it is the plain jitted function."""

    def __init__(self, jitted):
        self.jitted = jitted
        self._executables: dict = {}

    @property
    def num_compiled(self) -> int:
        return len(self._executables)

    def lower_alone(self, *args):
        jax.clear_caches()
        return self.jitted.lower(*args)

    def lower(self, *args):
        return self.jitted.lower(*args)

    def __call__(self, *args):
        leaves, tree = jax.tree.flatten(args)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self.jitted(*args)
        signature = (tree, tuple((jax.typeof(x), getattr(x, "sharding", None)) for x in leaves))
        if signature not in self._executables:
            self._executables[signature] = self.lower_alone(*args).compile()
        return self._executables[signature](*args)


@functools.lru_cache(maxsize=8)
def compiled(cfg: PipelineConfig) -> SimpleNamespace:
    """The Pipeline and its jitted, vmapped entry points for a config, built once per process (so
    repeated runs of one config, e.g. a resume or the tests, reuse the compiled functions)."""
    pipe = Pipeline(cfg)
    # Every output is a learner batch, laid out as distributed.Layout places and restores one. Left to
    # XLA, init's outputs came out replicated (on one device) and a chunk's partly so, so that a state
    # restored from a checkpoint differed from a fresh one in its shardings: a resume compiled every
    # chunk function again, under keys the persistent cache did not have (GPU, 2026-12-23: ~3 min of
    # a jaco resume), and the chunk after it once more.
    learners = distributed.learner_sharding()
    # Donating the learner state (replay included) saves a copy on accelerators. On XLA:CPU, a
    # donated chunk call was seen to hang (waiting on its outputs, no thread running) after earlier
    # runs in the same process, so CPU does not donate; its state is small there.
    donate = () if jax.default_backend() == "cpu" else 0

    def jit(fn, donate_argnums=()):
        return jax.jit(fn, out_shardings=learners, donate_argnums=donate_argnums)

    # The functions called again and again (and so the ones a resume must find in the persistent cache)
    # are compiled alone; the inits run once per process.
    evaluate = CompiledAlone(jit(jax.vmap(pipe.evaluate)))
    finetune_train = CompiledAlone(jit(jax.vmap(pipe.finetune_train, in_axes=(0, None)), donate))
    return SimpleNamespace(
        pipe=pipe,
        init_pretrain=jit(jax.vmap(pipe.init_pretrain)),
        pretrain_chunk=CompiledAlone(jit(jax.vmap(pipe.pretrain_chunk, in_axes=(0, None)), donate)),
        init_finetune=jit(jax.vmap(pipe.init_finetune)),
        init_scratch=jit(jax.vmap(lambda t, k: pipe.init_finetune(None, t, k))),
        finetune_train=finetune_train,
        finetune_block=_train_then_evaluate(finetune_train, evaluate, jit),
        evaluate=evaluate,
    )


def _train_then_evaluate(train, evaluate, jit):
    """vmap(Pipeline.finetune_block) as two compiled calls, training then evaluation, so that the evaluation
    compiles once for the step-0 evaluation and every block's (one MJX rollout fewer to compile: the smoke
    preset's evaluate takes 21.5 s of XLA:CPU compile on 2 cores). The eval key is split off the learner's
    key as Pipeline.finetune_block does."""
    split = jit(jax.vmap(lambda k: tuple(jax.random.split(k))))

    def block(ls, b):
        ls, metrics = train(ls, b)
        key, k_eval = split(ls.key)
        ls = ls.replace(key=key)
        return ls, metrics, evaluate(ls, k_eval)

    return block


def _restore(cfg: PipelineConfig, layout, ckpt_dir, state_shapes) -> tuple[Any, dict] | None:
    """(learner state on the devices, progress) from the phase's last checkpoint, or None.
    The restore target comes from `state_shapes()` (eval_shape), so no initial state (replay included)
    is computed, held beside the restored one and dropped."""
    if not cfg.checkpoint_every_chunks:
        return None
    restored = distributed.load_checkpoint(layout, ckpt_dir, layout.local_like(state_shapes()))  # distributed
    if restored is None:
        return None
    ls, progress = restored
    return layout.from_local(ls), progress  # distributed


# Fields that do not change what a fine-tune run computes (pre-training's schedule and bookkeeping), and two
# compared by their resolved value (() = the domain's four tasks; None = auto).
_PRETRAIN_ONLY_FIELDS = ("pretrain_frames", "pretrain_chunk_frames", "snapshots", "finetune_snapshots",
                         "checkpoint_every_chunks")
_RESOLVED_FIELDS = {"finetune_tasks": "tasks", "sample_running_episodes": "samples_running_episodes"}


def _refuse_other_finetune(out: Path, cfg: PipelineConfig) -> None:
    """Raises if `out` already holds a fine-tune run made with other settings (another budget, say; other
    tasks get their own folder, `checkpoint.finetune_name`): writing here would overwrite its results and
    could resume its checkpoint into this run. The same settings pass (a resume, or the same command sent
    again)."""
    if not (out / "config.json").exists():
        return
    saved = checkpoint.read_config(out)
    diffs = []
    for f in dataclasses.fields(cfg):
        if f.name in _PRETRAIN_ONLY_FIELDS:
            continue
        name = _RESOLVED_FIELDS.get(f.name, f.name)
        if getattr(saved, name) != getattr(cfg, name):
            diffs.append(f"{name}: {getattr(saved, name)!r} there, {getattr(cfg, name)!r} now")
    if diffs:
        raise ValueError(f"{out} holds a fine-tune run with other settings ({'; '.join(diffs)}); "
                         "rename that folder first to keep it (the snapshot stays where it is)")


class TimeLimitReached(Exception):
    """A driver stopped between chunks because the next one would pass its deadline. The phase's
    checkpoint is saved at `frames`, so the same command (or call) resumes from there."""

    def __init__(self, phase: str, frames: int):
        super().__init__(f"time limit: {phase} stopped at {frames} frames with a checkpoint there; "
                         "run the same command again to resume")
        self.phase, self.frames = phase, frames


def _check_deadline(cfg: PipelineConfig, layout, deadline: float | None) -> None:
    if deadline is None:
        return
    if not cfg.checkpoint_every_chunks:
        raise ValueError("a time limit needs checkpoints to resume from: set --checkpoint-every-chunks K (K >= 1)")
    if layout.multiprocess:  # each process would decide alone, and a barrier would hang
        raise ValueError("a time limit is single-process only (jax.distributed runs would stop unevenly)")


def _next_chunk_misses(deadline: float | None, last_chunk_s: float, save_s: float) -> bool:
    """True when a chunk as long as the last one (the first includes its compile: conservative), followed by a
    checkpoint as long as the last one, would end after `deadline` (a time.monotonic() instant)."""
    return deadline is not None and time.monotonic() + last_chunk_s + save_s > deadline


def _timed_save(layout, ckpt_dir, ls, progress: dict) -> float:
    """Writes the checkpoint; returns its seconds (the device-to-host copy and the write: several GB for 40
    walker learners with their replays)."""
    t = time.monotonic()
    distributed.save_checkpoint(layout, ckpt_dir, layout.local(ls), progress)  # distributed
    return time.monotonic() - t


def _ckpt_postfix(cfg: PipelineConfig, save_s: float) -> dict:
    """The progress bar's ckpt_s: the last checkpoint write's seconds (device-to-host copy included), so that
    device logs show what checkpointing costs a chunk; nothing when checkpoints are off."""
    return {"ckpt_s": f"{save_s:.1f}"} if cfg.checkpoint_every_chunks else {}


def _end_chunk(cfg: PipelineConfig, layout, ckpt_dir, ls, done: int, total: int, chunk_started: float,
               deadline: float | None, progress: dict, last_save_s: float = 0.0) -> tuple[bool, float]:
    """After `done` of `total` chunks (or blocks): checkpoints when one is due, when the next chunk would
    miss `deadline` (so the stop that follows can resume there), and after the last chunk (so that the finished
    run sent again restores and runs nothing, whatever the checkpoint period). Under a deadline, the process's
    first chunk checkpoints too (`last_save_s` 0: none timed yet), so that the verdict knows what a save costs
    before it must make one. Returns the out-of-time verdict and the last checkpoint's seconds (pass it back
    next time).

    The verdict counts the next chunk's checkpoint too: 2026-12-20 (H200), a 40-learner run judged on the chunk
    alone was killed by its backstop timeout (15 s later) in the middle of the save after it. With the first save
    timed, a long period is safe under a deadline: the GPU stages save only after each call's first chunk, to stop
    and at the end, as a save of one pixel seed's replay took ~5 s of a 33 s chunk (2026-12-24, H200) and runs/
    dies with the machine."""
    chunk_s = time.monotonic() - chunk_started
    period = cfg.checkpoint_every_chunks
    untimed = deadline is not None and last_save_s == 0.0
    due = bool(period) and (done % period == 0 or done == total or untimed)
    save_s = _timed_save(layout, ckpt_dir, ls, progress) if due else last_save_s
    out_of_time = done < total and _next_chunk_misses(deadline, chunk_s, save_s)
    if out_of_time and not due and period:
        save_s = _timed_save(layout, ckpt_dir, ls, progress)
    return out_of_time, save_s


def _stop_early(bar, done_here: int, stop_after: int | None, out_of_time: bool, phase: str, frames: int) -> bool:
    """True to end the loop now (`stop_after` chunks run in this process: a simulated kill, for resume tests);
    raises TimeLimitReached (after closing the bar) when out of time."""
    if stop_after is not None and done_here >= stop_after:
        return True
    if out_of_time:
        bar.close()
        raise TimeLimitReached(phase, frames)
    return False


def run_pretrain(cfg: PipelineConfig, out_root: str, progress: bool = True,
                 stop_after_chunks: int | None = None, deadline: float | None = None) -> dict[int, Snapshot]:
    """Reward-free pre-training of cfg.num_seeds seeds at once; returns {frames: Snapshot} and writes
    snapshots to disk. Resumes from the last checkpoint if one exists (and checkpointing is on).
    `stop_after_chunks` ends the process early (as a kill would), for resume tests. `deadline` (a
    time.monotonic() instant) stops between chunks with a checkpoint and raises TimeLimitReached; at least
    one chunk runs."""
    fns = compiled(cfg)
    directory = checkpoint.run_dir(out_root, cfg)
    checkpoint.write_config(directory, cfg)
    seeds = [cfg.seed + i for i in range(cfg.num_seeds)]
    init, chunk_fn = fns.init_pretrain, fns.pretrain_chunk
    n_chunks = cfg.pretrain_frames // cfg.pretrain_chunk_frames

    layout = distributed.Layout.create(cfg.num_seeds)  # distributed: seeds over all devices
    _check_deadline(cfg, layout, deadline)
    keys = layout.place(seed_keys(cfg))
    start, rows = 0, []
    ckpt_dir = layout.file(directory / "checkpoints" / "pretrain")  # distributed: per process
    restored = _restore(cfg, layout, ckpt_dir, lambda: jax.eval_shape(init, keys))
    if restored is not None:
        ls, prog = restored
        start, rows = prog["next_chunk"], prog["rows"]
    else:
        ls = init(keys)
    snapshots = {}
    bar = tqdm(total=cfg.pretrain_frames, initial=start * cfg.pretrain_chunk_frames,
               desc=f"pretrain {cfg.domain}/{cfg.method}", unit="frame", disable=not progress)
    t0, save_s = time.perf_counter(), 0.0
    for c in range(start, n_chunks):
        t_chunk = time.monotonic()
        ls, metrics = chunk_fn(ls, jnp.int32(c))
        metrics = layout.host(metrics)  # distributed: [num_seeds] numpy on every process
        frames = (c + 1) * cfg.pretrain_chunk_frames
        rows += layout.local_rows(_metric_rows(metrics, seeds, frame=frames))
        if frames in cfg.snapshots:
            snap = jax.tree.map(jnp.copy, Snapshot(ls.agent, ls.method))  # ls is donated next
            snapshots[frames] = snap
            distributed.save_snapshot(layout, directory, frames, snap, cfg)
        _write_rows(layout.file(directory / "pretrain_metrics.csv"), rows)
        out_of_time, save_s = _end_chunk(cfg, layout, ckpt_dir, ls, c + 1, n_chunks, t_chunk, deadline,
                                         {"next_chunk": c + 1, "rows": rows}, save_s)
        bar.update(cfg.pretrain_chunk_frames)
        bar.set_postfix(fps=f"{(c + 1 - start) * cfg.pretrain_chunk_frames * cfg.num_seeds / (time.perf_counter() - t0):.0f}",
                        intr=f"{float(np.mean(metrics.get('intr_reward', np.nan))):.3f}", **_ckpt_postfix(cfg, save_s))
        if _stop_early(bar, c + 1 - start, stop_after_chunks, out_of_time, "pre-training", frames):
            break
    bar.close()
    distributed.finish(layout, directory)  # distributed: process 0 merges per-process tables
    return snapshots


def run_finetune(cfg: PipelineConfig, out_root: str, snapshot_frames: int,
                 snapshot: Snapshot | None = None, progress: bool = True,
                 stop_after_blocks: int | None = None, deadline: float | None = None) -> list[dict]:
    """Fine-tunes every (seed, task) pair at once from the snapshot at `snapshot_frames` (0: from
    scratch, the random-init baseline). The snapshot comes from memory or, if None, from disk.
    Returns and writes the result rows (RESULT_COLUMNS). `deadline`: as in run_pretrain (the results so
    far are written before TimeLimitReached)."""
    directory = checkpoint.run_dir(out_root, cfg)
    name = checkpoint.finetune_name(cfg, snapshot_frames)  # finetune_<frames>[_<tasks>]
    _refuse_other_finetune(directory / name, cfg)  # before any compile
    fns = compiled(cfg)
    pipe = fns.pipe
    tasks = cfg.tasks
    seeds, task_ids, keys = finetune_learners(cfg, pipe.task_ids, snapshot_frames)  # learner i = (seed, task)
    layout = distributed.Layout.create(len(seeds))  # distributed: seed x task pairs over devices
    _check_deadline(cfg, layout, deadline)
    task_ids, keys = layout.place((task_ids, keys))

    if snapshot_frames and snapshot is None:
        like = pipe.snapshot_like(seed_keys(cfg))
        snapshot = checkpoint.load_snapshot(directory, snapshot_frames, like, cfg)
    if snapshot_frames:
        per_learner = layout.gather(snapshot, seeds)  # distributed
        init = functools.partial(fns.init_finetune, per_learner)
    else:
        init = fns.init_scratch
    method_name = "random_init" if not snapshot_frames else cfg.method
    fixed = {"obs_type": cfg.obs_type, "domain": cfg.domain, "method": method_name,
             "pretrain_frames": snapshot_frames}
    seed_ids = [cfg.seed + int(s) for s in seeds]
    task_names = [tasks[i % len(tasks)] for i in range(len(seeds))]

    def result_rows(returns, frame):
        r = layout.host(returns)  # distributed: gathered, unpadded; this process's rows only
        return layout.local_rows([dict(fixed, task=task_names[i], seed=seed_ids[i], frame=frame,
                                       episode_reward=float(r[i])) for i in range(len(r))])

    out = directory / name
    checkpoint.write_config(out, cfg)
    ckpt_dir = layout.file(directory / "checkpoints" / name)  # distributed
    n_blocks = cfg.finetune_frames // cfg.eval_every_frames
    block_fn = fns.finetune_block
    start, results, metric_rows = 0, [], []
    restored = _restore(cfg, layout, ckpt_dir, lambda: jax.eval_shape(init, task_ids, keys))
    if restored is not None:
        ls, prog = restored
        start, results, metric_rows = prog["next_block"], prog["results"], prog["metrics"]
    else:
        ls = init(task_ids, keys)
        eval0 = fns.evaluate(ls, jax.vmap(jax.random.fold_in, (0, None))(keys, 99))
        results = result_rows(eval0, 0)  # URLB evaluates at step 0 too
    bar = tqdm(total=cfg.finetune_frames, initial=start * cfg.eval_every_frames,
               desc=f"finetune {cfg.domain}/{method_name}@{snapshot_frames}", unit="frame",
               disable=not progress)
    t0, save_s = time.perf_counter(), 0.0
    for b in range(start, n_blocks):
        t_block = time.monotonic()
        ls, metrics, returns = block_fn(ls, jnp.int32(b))
        metrics, returns = layout.host((metrics, returns))  # distributed
        frame = (b + 1) * cfg.eval_every_frames
        results += result_rows(returns, frame)
        metric_rows += layout.local_rows([dict(r, task=task_names[i]) for i, r in
                                          enumerate(_metric_rows(metrics, seed_ids, frame=frame))])
        _write_rows(layout.file(out / "results.csv"), results)  # distributed: per-process files
        _write_rows(layout.file(out / "metrics.csv"), metric_rows)
        out_of_time, save_s = _end_chunk(cfg, layout, ckpt_dir, ls, b + 1, n_blocks, t_block, deadline,
                                         {"next_block": b + 1, "results": results, "metrics": metric_rows},
                                         save_s)
        bar.update(cfg.eval_every_frames)
        bar.set_postfix(fps=f"{(b + 1 - start) * cfg.eval_every_frames * len(seeds) / (time.perf_counter() - t0):.0f}",
                        eval=f"{float(np.mean(returns)):.1f}", **_ckpt_postfix(cfg, save_s))
        if _stop_early(bar, b + 1 - start, stop_after_blocks, out_of_time, f"fine-tuning {snapshot_frames}", frame):
            break
    bar.close()
    _write_rows(layout.file(out / "results.csv"), results)
    distributed.finish(layout, out)  # distributed: process 0 merges results.p<k>.csv
    return results


def run_pipeline(cfg: PipelineConfig, out_root: str, progress: bool = True,
                 deadline: float | None = None) -> list[dict]:
    """Pre-train, then fine-tune every requested snapshot on every task. method 'none' runs only the
    from-scratch baseline. `deadline` is shared by all the phases (see run_pretrain)."""
    if cfg.method == "none":
        return run_finetune(cfg, out_root, 0, progress=progress, deadline=deadline)
    snapshots = run_pretrain(cfg, out_root, progress=progress, deadline=deadline)
    rows = []
    for frames in cfg.snapshots_to_finetune:
        rows += run_finetune(cfg, out_root, frames, snapshots.get(frames), progress=progress,
                             deadline=deadline)
    return rows
