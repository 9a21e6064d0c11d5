"""Checkpoint files without the pipeline: the per-process npz parts (urlb_jax/distributed.py), atomic
replacement after an interrupted write, process-local orbax snapshots, and (in two child processes
joined through jax.distributed, no MJX compile) per-process checkpoints and the snapshot merge.

This file is also the children's entry point.
"""
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import jax
import ml_dtypes
import numpy as np
import pytest

from urlb_jax import checkpoint, config, distributed

ROOT = Path(__file__).resolve().parents[1]


def _tree(n=3, offset=0):
    """Leaves of every dtype a learner state has, n rows each."""
    r = np.arange(n * 4).reshape(n, 4) + offset
    return {"params": {"w": r.astype(np.float32) / 7, "b16": (r / 3).astype(ml_dtypes.bfloat16)},
            "step": r[:, 0].astype(np.int32), "done": r % 2 == 0,
            "obs": (r % 256).astype(np.uint8), "skill": np.zeros((n, 0), np.float32)}


def _like(tree):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), tree)


def _assert_trees_equal(got, want):
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert np.asarray(x).dtype == y.dtype and np.asarray(x).shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), y)


PROGRESS = {"next_chunk": 2, "rows": [{"seed": 1, "frame": 2000, "intr_reward": 0.25}]}


@pytest.fixture
def several_processes(monkeypatch):
    """distributed's multi-process file paths, in this one process."""
    monkeypatch.setattr(distributed.Layout, "multiprocess", property(lambda self: True))
    return distributed.Layout.create(3, log=False)


def test_part_round_trips_every_dtype_and_the_progress(tmp_path):
    tree = _tree()
    distributed._save_part(tmp_path / "pretrain.p0", tree, [0, 1, 2], PROGRESS)
    meta, got = distributed._read_part(tmp_path / "pretrain.p0", _like(tree))
    assert meta == {"learners": [0, 1, 2], "progress": PROGRESS}
    _assert_trees_equal(got, tree)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pretrain.p0"]  # no temp dirs left


def test_snapshot_part_is_read_with_its_own_row_count(tmp_path):
    tree = _tree(n=2)
    distributed._save_part(tmp_path / "2000.p1", tree, [3, 4])
    learners, got = distributed._load_part(tmp_path / "2000.p1", _tree(n=5))  # the full batch's shapes
    assert learners == [3, 4]
    _assert_trees_equal(got, tree)


def test_part_of_another_state_is_a_clear_error(tmp_path):
    distributed._save_part(tmp_path / "p", _tree(), [0, 1, 2])
    with pytest.raises(ValueError, match="holds 6 arrays, this state has 5"):
        distributed._read_part(tmp_path / "p", _like({k: v for k, v in _tree().items() if k != "obs"}))
    with pytest.raises(ValueError, match="shape"):
        distributed._read_part(tmp_path / "p", _like(_tree(n=4)))


def test_distributed_checkpoint_round_trips_as_parts(tmp_path, several_processes):
    layout = several_processes
    path = tmp_path / "checkpoints" / "pretrain.p0"
    assert distributed.load_checkpoint(layout, path, _like(_tree())) is None
    distributed.save_checkpoint(layout, path, _tree(), PROGRESS)
    assert (path / "leaves.npz").exists() and not (path / "tree").exists()  # npz, not orbax
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree())
    assert progress == PROGRESS


def test_part_of_other_learners_is_refused(tmp_path, several_processes):
    path = tmp_path / "pretrain.p0"
    distributed._save_part(path, _tree(), [3, 4, 5], PROGRESS)
    with pytest.raises(ValueError, match="same process and device count"):
        distributed.load_checkpoint(several_processes, path, _like(_tree()))


def test_interrupted_part_write_leaves_a_correct_part(tmp_path, several_processes):
    layout, path = several_processes, tmp_path / "pretrain.p0"
    tmp, old = tmp_path / ".tmp-pretrain.p0", tmp_path / ".old-pretrain.p0"
    prev = tmp_path / ".prev-pretrain.p0"
    # killed while writing the first version: only a half-written temp dir, no checkpoint
    tmp.mkdir()
    (tmp / "leaves.npz").write_bytes(b"truncated")
    assert distributed.load_checkpoint(layout, path, _like(_tree())) is None
    distributed.save_checkpoint(layout, path, _tree(), PROGRESS)  # the next save clears it
    # killed while writing the next version: the complete older part is what a resume reads
    tmp.mkdir()
    (tmp / "leaves.npz").write_bytes(b"truncated")
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree())
    assert progress == PROGRESS
    # an existing older part is replaced by the newer one
    newer = dict(PROGRESS, next_chunk=3)
    distributed.save_checkpoint(layout, path, _tree(offset=100), newer)
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree(offset=100))
    assert progress == newer
    # the part it replaced is kept as .prev- (a resume falls back to it if the processes disagree)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".prev-pretrain.p0", "pretrain.p0"]
    # killed between moving the older part aside and renaming the new one into place
    shutil.rmtree(prev)
    os.replace(path, prev)
    tmp.mkdir()
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree(offset=100))
    # a part written by checkpoint.replace_dir killed between its renames (.old-) is read too
    os.replace(prev, old)
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree(offset=100))
    distributed.save_checkpoint(layout, path, _tree(offset=200), dict(PROGRESS, next_chunk=4))
    state, progress = distributed.load_checkpoint(layout, path, _like(_tree()))
    _assert_trees_equal(state, _tree(offset=200))
    assert progress["next_chunk"] == 4


def test_orbax_checkpoint_falls_back_to_the_version_moved_aside(tmp_path):
    path = tmp_path / "pretrain"
    checkpoint.save_checkpoint(path, _tree(), PROGRESS)
    (tmp_path / ".tmp-pretrain").mkdir()  # a later save was killed before its rename
    checkpoint.save_checkpoint(path, _tree(offset=5), dict(PROGRESS, next_chunk=3))
    os.replace(path, tmp_path / ".old-pretrain")  # ... or between its two renames
    state, progress = checkpoint.load_checkpoint(path, _like(_tree()))
    _assert_trees_equal(state, _tree(offset=5))
    assert progress["next_chunk"] == 3


def test_process_local_snapshot_round_trips(tmp_path):
    cfg = config.smoke()
    tree = _tree()
    checkpoint.save_snapshot(tmp_path, 2000, tree, cfg, process_local=True)
    assert checkpoint.available_snapshots(tmp_path) == [2000]
    _assert_trees_equal(checkpoint.load_snapshot(tmp_path, 2000, _like(tree), cfg,
                                                 process_local=True), tree)
    _assert_trees_equal(checkpoint.load_snapshot(tmp_path, 2000, _like(tree), cfg), tree)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_checkpoint_their_own_learners(tmp_path):
    """Per-process checkpoints and the snapshot merge, in two real processes (each one CPU device)."""
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", XLA_FLAGS="",
               NPROC="16", OPENBLAS_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, __file__, str(tmp_path), str(k), str(port)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for k in range(2)]
    for p in procs:
        try:
            out, _ = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
        assert p.returncode == 0, out[-4000:]
    assert json.loads((tmp_path / "checkpoints" / "pretrain.p1" / "progress.json").read_text()) == {
        "learners": [2], "progress": {"next_chunk": 1, "rows": [{"seed": 3}]}}
    assert not list((tmp_path / "snapshots").glob("*.p*"))  # merged into snapshots/2000
    assert (tmp_path / "done.p0").exists() and (tmp_path / "done.p1").exists()


def _child(out, k, port):
    out, k = Path(out), int(k)
    assert distributed.initialize(f"localhost:{port}", 2, k)
    from jax.experimental import multihost_utils

    layout = distributed.Layout.create(3)  # 3 learners padded to 4: [0, 1] on process 0, [2] on 1
    assert layout.local_ids.tolist() == ([0, 1] if k == 0 else [2])
    full = _tree()
    state = layout.place(full)
    path = layout.file(out / "checkpoints" / "pretrain")
    assert path.name == f"pretrain.p{k}"
    assert distributed.load_checkpoint(layout, path, layout.local_like(state)) is None
    progress = {"next_chunk": 1, "rows": [{"seed": 1 + int(i)} for i in layout.local_ids]}
    distributed.save_checkpoint(layout, path, layout.local(state), progress)
    restored, got = distributed.load_checkpoint(layout, path, layout.local_like(state))
    assert got == progress
    mine = jax.tree.map(lambda x: x[layout.local_ids], full)
    _assert_trees_equal(layout.local(layout.from_local(restored)), mine)

    # a kill between the two processes' saves (process 1 saved step 2, process 0 did not): both
    # resume from step 1, process 1 from its previous part
    distributed.save_checkpoint(layout, path, layout.local(state), dict(progress, next_chunk=1 + k))
    restored, got = distributed.load_checkpoint(layout, path, layout.local_like(state))
    assert got == progress
    _assert_trees_equal(layout.local(layout.from_local(restored)), mine)
    # no step in common (latest and previous differ on every process): both restart the phase
    for step in (10 + k, 20 + k):
        distributed.save_checkpoint(layout, path, layout.local(state), dict(progress, next_chunk=step))
    assert distributed.load_checkpoint(layout, path, layout.local_like(state)) is None
    distributed.save_checkpoint(layout, path, layout.local(state), progress)

    cfg = config.smoke(num_seeds=3)
    distributed.save_snapshot(layout, out, 2000, state, cfg)  # process 0 merges, orbax process-local
    multihost_utils.sync_global_devices("merged")
    _assert_trees_equal(checkpoint.load_snapshot(out, 2000, _like(full), cfg, process_local=True), full)
    _assert_trees_equal(checkpoint.load_snapshot(out, 2000, _like(full), cfg), full)  # collective
    (out / f"done.p{k}").write_text("ok")
    multihost_utils.sync_global_devices("done")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    _child(*sys.argv[1:])
