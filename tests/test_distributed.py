"""Learner batches over devices and processes (urlb_jax/distributed.py), and the resumable sweep.

One module fixture runs, one after the other, (c) the single-device reference, (a) the smoke pipeline
with 3 seeds on 4 forced host devices (padded to 4 learners) and (b) the same run as two processes joined
through jax.distributed (CPU collectives, 2 learners per process), killed and resumed from its
per-process checkpoints twice (in pre-training, then in fine-tuning). Each is a separate compile. The device
count is fixed when jax starts, so all three are subprocesses (this file is also their entry point); the
pytest process itself only reads their files (and restores a snapshot).
"""
import csv
import dataclasses
import importlib.util
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# Three full pipeline compiles (sharded, two processes, single device): ~15 min of CPU on 2 cores, so
# outside the default CI run. Run with `pytest -m slow tests/test_distributed.py`.
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
NUM_SEEDS = 3
# The children's XLA:CPU intra-op pool (NPROC; default: the core count). More threads than the LAPACK
# calls an init can have in flight at once (9 orthogonal-init QRs for the smoke agent).
INTRA_OP_THREADS = 16
STAGES = ("killed", "resumed", "done")  # the two-process run's launches (_multi_process_stage)
FT_4000 = "finetune_4000_stand"  # the smoke config's fine-tune folder (checkpoint.finetune_name)


def _cfg():
    from urlb_jax import config

    return config.smoke(num_seeds=NUM_SEEDS)


def _read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _row_key(row):
    """A results row's identity: (task, seed, frame)."""
    return (row["task"], row["seed"], row["frame"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _spawn(out, *args, devices=1):
    from urlb_jax import xla_flags

    flags = xla_flags.default_flags()  # the CPU fusion flag where this jaxlib knows it
    if devices > 1:
        flags = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    # Each child compiles into its own cache (no concurrent writers to one cache directory).
    # NPROC / OPENBLAS_NUM_THREADS: without them a batched init (several learners vmapped on a device)
    # deadlocks on XLA:CPU with jaxlib 0.10.2 on this 2-core host; see KNOWN ISSUE in `runs`.
    env = dict(os.environ, PYTHONPATH=str(ROOT), XLA_FLAGS=flags, JAX_PLATFORMS="cpu",
               JAX_COMPILATION_CACHE_DIR=str(Path(out) / "xla_cache"),
               NPROC=str(INTRA_OP_THREADS), OPENBLAS_NUM_THREADS="1")
    log = open(Path(out) / f"log{'_'.join(args)}.txt", "w")  # noqa: SIM115 (the child's stdout)
    proc = subprocess.Popen([sys.executable, __file__, str(out), *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    return proc, log.name


def _wait(proc, log, timeout=1800):  # the two-process run took 10.3 min on 2 idle cores
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = "timeout"
    text = Path(log).read_text()
    assert rc == 0, f"subprocess failed ({rc}):\n{text[-4000:]}"
    return text


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from urlb_jax import checkpoint

    sharded, multi, single = (tmp_path_factory.mktemp(n) for n in ("sharded", "multi", "single"))
    cfg = _cfg()
    # One run at a time (the two processes of the multi-process run together, necessarily).
    # KNOWN ISSUE (jaxlib 0.10.2, XLA:CPU): a batched init deadlocks. The orthogonal inits (LAPACK
    # geqrf/orgqr custom calls, vmapped over learners) split their batch over XLA's intra-op pool
    # (jax::ParallelBatchMap) and block until the pieces are done; when the calls themselves run on
    # pool threads and fill the pool (2 threads on 2 cores), nothing is left to run the pieces: gdb
    # shows every tf_XLAEigen thread in BlockingCounter::Wait, 0% CPU, the host in Layout.host's
    # np.asarray. Not pytest's doing: the reference hung so in the pytest process (3 of 3, an earlier
    # session) and as a plain child process, and init_pretrain of this config (3 seeds, one device)
    # hung in 4 of 4 plain `python` runs. NPROC=16 (a bigger pool) with OPENBLAS_NUM_THREADS=1 ran 240
    # such calls without a hang; NPROC=16 alone was 80x slower per call (OpenBLAS threads contending).
    # The pool size is read when jax starts (conftest.py has started it in this process), so every
    # run, the reference included, is a child process started with both (see _spawn).
    _wait(*_spawn(single, "single"))  # the single-device reference
    logs = [_wait(*_spawn(sharded, "sharded", devices=4))]
    for stage in STAGES:  # each stage two fresh processes, resuming the stage before
        port = _free_port()
        procs = [_spawn(multi, "process", str(k), "2", str(port), stage) for k in range(2)]
        logs += [_wait(p, log) for p, log in procs]
    return cfg, {n: checkpoint.run_dir(d, cfg) for n, d in
                 (("sharded", sharded), ("multi", multi), ("single", single))}, logs


def _snapshot(d, cfg):

    from urlb_jax import checkpoint, run
    from urlb_jax.pipeline import seed_keys

    pipe = run.compiled(cfg).pipe
    like = pipe.snapshot_like(seed_keys(cfg))
    return checkpoint.load_snapshot(d, 4000, like, cfg)


def first_chunk_arrays(cfg, out):
    """Seed-major arrays of the initial learner state and of the first pre-training chunk (uniform random
    actions only), computed under the current device layout, saved to out/first_chunk.npz."""
    import jax
    import jax.numpy as jnp

    from urlb_jax import distributed, run
    from urlb_jax.pipeline import seed_keys

    fns = run.compiled(cfg)
    layout = distributed.Layout.create(cfg.num_seeds)
    ls = fns.init_pretrain(layout.place(seed_keys(cfg)))
    init_params = layout.host(ls.agent.actor_params)
    ls, _ = fns.pretrain_chunk(ls, jnp.int32(0))
    buf = layout.host({"action": ls.buffer.action, "obs": ls.buffer.obs})
    arrays = {"action": buf["action"], "obs": buf["obs"],
              **{f"actor{i}": x for i, x in enumerate(jax.tree.leaves(init_params))}}
    np.savez(Path(out) / "first_chunk.npz", **arrays)
    return arrays


def test_sharded_run_equals_single_device(runs):
    """Per seed, the sharded run is the single-device run: the same initial state and key streams, the same
    random-phase actions (exactly) and the same trajectory up to float32 rounding. Later values are not
    compared: the walker's chaotic physics amplifies rounding that depends on the per-device batch shape
    (1 learner per device here, 3 on one device), as tests/test_pipeline.py notes for seed-in-batch."""
    cfg, dirs, logs = runs
    assert "3 learners on 4 cpu device(s)" in logs[0] and "1 phantom learner" in logs[0]
    single = _read_csv(dirs["single"] / FT_4000 / "results.csv")
    sharded = _read_csv(dirs["sharded"] / FT_4000 / "results.csv")
    assert len(single) == 3 * NUM_SEEDS * len(cfg.tasks)  # frames 0, 2000, 4000; phantoms dropped
    assert [_row_key(r) for r in sharded] == [_row_key(r) for r in single]
    assert all(np.isfinite(float(r["episode_reward"])) for r in sharded)
    a = _read_csv(dirs["sharded"] / "pretrain_metrics.csv")
    b = _read_csv(dirs["single"] / "pretrain_metrics.csv")
    assert [(r["seed"], r["frame"]) for r in a] == [(r["seed"], r["frame"]) for r in b]
    for x in _snapshot(dirs["sharded"], cfg).agent.actor_params["trunk"]["Dense_0"].values():
        assert x.shape[0] == NUM_SEEDS and np.all(np.isfinite(np.asarray(x)))

    ref = dict(np.load(dirs["single"].parents[2] / "first_chunk.npz"))
    got = dict(np.load(dirs["sharded"].parents[2] / "first_chunk.npz"))
    assert ref.keys() == got.keys() and any(k.startswith("actor") for k in ref)
    assert got["action"].shape[0] == NUM_SEEDS  # the phantom learner is dropped
    for k, want in ref.items():
        if k.startswith("actor"):
            np.testing.assert_allclose(got[k], want, rtol=1e-6, atol=1e-6, err_msg=k)
    n_random = cfg.ddpg.num_seed_frames // cfg.num_envs  # vector steps of uniform random actions
    np.testing.assert_array_equal(got["action"][:, :, 1:n_random + 1], ref["action"][:, :, 1:n_random + 1])
    np.testing.assert_allclose(got["obs"][:, :, :6], ref["obs"][:, :, :6], rtol=1e-3, atol=1e-3)


def test_two_processes_write_their_own_rows_and_merge(runs):
    cfg, dirs, _ = runs
    d = dirs["multi"]
    ft = d / FT_4000
    parts = [_read_csv(ft / f"results.p{k}.csv") for k in range(2)]
    # 3 seeds padded to 4 over 2 processes: process 0 holds seeds 1, 2; process 1 seed 3 (+ a phantom)
    assert {r["seed"] for r in parts[0]} == {"1", "2"} and {r["seed"] for r in parts[1]} == {"3"}
    merged = _read_csv(ft / "results.csv")
    single = _read_csv(dirs["single"] / FT_4000 / "results.csv")
    assert sorted(map(_row_key, merged)) == sorted(map(_row_key, single))  # (values: see the sharded test)
    assert sorted(map(_row_key, merged)) == sorted(map(_row_key, parts[0] + parts[1]))
    assert len(_read_csv(d / "pretrain_metrics.csv")) == 2 * NUM_SEEDS
    assert not list((d / "snapshots").glob("*.p*"))  # parts merged into the usual snapshot layout
    from urlb_jax import checkpoint

    assert checkpoint.available_snapshots(d) == [2000, 4000]
    assert _snapshot(d, cfg).agent is not None


def test_two_processes_resume_from_their_checkpoints(runs):
    """Killed after pre-training chunk 1, then after fine-tuning block 1: each restart resumed from
    both processes' checkpoint parts (the merged tables are checked above)."""
    _, dirs, logs = runs
    text = "\n".join(logs)
    for k in range(2):
        assert f"[test killed] checkpoint pretrain.p{k}: None" in text  # a fresh start
        assert f"[test resumed] checkpoint pretrain.p{k}: 1" in text
        assert f"[test resumed] checkpoint {FT_4000}.p{k}: None" in text
        assert f"[test done] checkpoint pretrain.p{k}: 2" in text  # pre-training is complete
        assert f"[test done] checkpoint {FT_4000}.p{k}: 1" in text
    ckpts = dirs["multi"] / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir() if not p.name.startswith(".")) == [
        f"{FT_4000}.p0", f"{FT_4000}.p1", "pretrain.p0", "pretrain.p1"]
    for k in range(2):  # each save keeps the part it replaced (chunk 1's, here)
        prev = json.loads((ckpts / f".prev-pretrain.p{k}" / "progress.json").read_text())
        assert prev["progress"]["next_chunk"] == 1
    assert not list(ckpts.glob(".tmp-*")) and not list(ckpts.glob(".old-*"))
    meta = json.loads((ckpts / "pretrain.p1" / "progress.json").read_text())
    assert meta["learners"] == [2] and meta["progress"]["next_chunk"] == 2
    assert {r["seed"] for r in meta["progress"]["rows"]} == {3}


def _sweep_module():
    spec = importlib.util.spec_from_file_location("sweep", ROOT / "scripts" / "sweep.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sweep_skips_finished_runs_and_resumes_the_rest(runs, tmp_path, monkeypatch):
    from urlb_jax import checkpoint, run

    sweep = _sweep_module()
    cfg, dirs, _ = runs
    root = dirs["single"].parents[2]  # <root>/states/walker/icm
    assert sweep.plan_run(cfg, root) == {"pretrain": False, "finetune": []}  # a real finished run

    base = dataclasses.replace(cfg, finetune_snapshots=(2000, 4000))
    rnd = dataclasses.replace(base, method="rnd")
    for c in (base, rnd):  # icm: all done; rnd: snapshots on disk, 4000 fine-tune stopped early
        d = checkpoint.run_dir(tmp_path, c)
        for f in (2000, 4000):
            (d / "snapshots" / str(f)).mkdir(parents=True)
            last = c.finetune_frames if (c.method, f) != ("rnd", 4000) else 2000
            rows = [{"task": t, "seed": c.seed + s, "frame": fr, "episode_reward": 1.0}
                    for fr in (0, 2000, last) for t in c.tasks for s in range(c.num_seeds)]
            path = d / checkpoint.finetune_name(c, f) / "results.csv"
            path.parent.mkdir(parents=True)
            with open(path, "w") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    calls = []
    monkeypatch.setattr(run, "run_pretrain", lambda c, out, **kw: calls.append(("pre", c.method)) or {})
    monkeypatch.setattr(run, "run_finetune",
                        lambda c, out, f, snap=None, **kw: calls.append(("ft", c.method, f)))
    cfgs = sweep.sweep_configs(base, ["icm", "rnd", "aps"], ["walker"])
    plans = sweep.run_sweep(cfgs, tmp_path, progress=False, log=lambda *a: None)
    assert [p for _, p in plans] == [{"pretrain": False, "finetune": []},
                                     {"pretrain": False, "finetune": [4000]},
                                     {"pretrain": True, "finetune": [2000, 4000]}]
    assert calls == [("ft", "rnd", 4000), ("pre", "aps"), ("ft", "aps", 2000), ("ft", "aps", 4000)]
    assert sweep.sweep_configs(base, ["icm", "rnd", "aps"], ["walker"], (1, 2)) == [rnd]


def _worker(out, mode, *args):
    if mode == "process":
        k, n, port = (int(a) for a in args[:3])
        from urlb_jax import distributed

        assert distributed.initialize(f"localhost:{port}", n, k)
        _multi_process_stage(out, args[3])
        return
    import jax

    from urlb_jax import run

    if mode == "single":
        assert jax.process_count() == 1 and jax.device_count() == 1
    elif mode == "sharded":
        assert jax.device_count() == 4
    else:
        assert jax.process_count() == 2 and jax.device_count() == 2
    run.run_pipeline(_cfg(), out, progress=False)
    if mode in ("single", "sharded"):
        first_chunk_arrays(_cfg(), out)


def _multi_process_stage(out, stage):
    """One launch of the two-process run (checkpoints every chunk): `killed` stops after pre-training
    chunk 1, `resumed` finishes pre-training and stops after fine-tuning block 1, `done` finishes
    (pre-training has nothing left; the fine-tune loads the snapshot from disk). Prints what each
    checkpoint load returned."""
    import jax

    from urlb_jax import distributed, run

    assert jax.process_count() == 2 and jax.device_count() == 2
    load = distributed.load_checkpoint

    def logged_load(layout, path, like):
        restored = load(layout, path, like)
        step = None if restored is None else restored[1].get("next_chunk", restored[1].get("next_block"))
        print(f"[test {stage}] checkpoint {path.name}: {step}", flush=True)
        return restored

    distributed.load_checkpoint = logged_load
    cfg = dataclasses.replace(_cfg(), checkpoint_every_chunks=1)
    if stage == "killed":
        run.run_pretrain(cfg, out, progress=False, stop_after_chunks=1)
    elif stage == "resumed":
        snapshots = run.run_pretrain(cfg, out, progress=False)
        run.run_finetune(cfg, out, 4000, snapshots[4000], progress=False, stop_after_blocks=1)
    else:
        run.run_pipeline(cfg, out, progress=False)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                          os.path.join(os.path.expanduser("~"), ".cache", "urlb_jax_xla"))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")
    _worker(*sys.argv[1:])
