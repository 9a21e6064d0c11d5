"""Snapshots and resumable checkpoints on disk (orbax), each with its config beside it.

Layout of a run directory (`run_dir(cfg)`):
    config.json                      the PipelineConfig that produced everything below
    snapshots/<frames>/              pre-trained agent + method state, all seeds stacked on axis 0
    checkpoints/pretrain/            the whole learner state (replay included) + progress, for resume
    finetune_<snap>[_<tasks>]/       a fine-tune's results.csv, metrics.csv and config.json (`finetune_name`)
    checkpoints/finetune_<snap>[_<tasks>]/  the same as checkpoints/pretrain/ for that fine-tune
Writes are atomic: orbax writes into a temporary directory and renames it when complete, and json files
go through a temporary file and os.replace, so a killed run never leaves a half-written snapshot
(an older version is moved aside to .old-<name> until the new one is in place; loads fall back to it).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from envs.registry import DOMAINS
from urlb_jax.config import PipelineConfig, check_snapshot_compatible, config_from_json


def run_dir(root: str | os.PathLike, cfg: PipelineConfig) -> Path:
    """URLB's snapshot layout: <root>/<obs_type>/<domain>/<method>."""
    return Path(root) / cfg.obs_type / cfg.domain / cfg.method


def finetune_name(cfg: PipelineConfig, snapshot_frames: int) -> str:
    """The folder of one fine-tune of a run: `finetune_<snapshot frames>` for the domain's four tasks (the
    default), `finetune_<snapshot frames>_<task>-<task>...` for a subset, so that separate calls per task
    (URLB runs one process per task) can share one --out without overwriting each other's results."""
    name = f"finetune_{snapshot_frames}"
    return name if cfg.tasks == DOMAINS[cfg.domain] else f"{name}_{'-'.join(cfg.tasks)}"


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_config(directory: Path, cfg: PipelineConfig) -> None:
    write_text_atomic(directory / "config.json", cfg.to_json())


def read_config(directory: Path) -> PipelineConfig:
    path = Path(directory) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"no config.json in {directory}: not a urlb_jax run directory")
    return config_from_json(path.read_text())


def _checkpointer(process_local: bool = False) -> ocp.Checkpointer:
    """A synchronous orbax checkpointer: nothing runs in background threads after a save returns.
    (StandardCheckpointer is asynchronous; on XLA:CPU, processes that had used it were seen to hang
    later in unrelated jax calls, so this code does not use it.)

    `process_local`: in a multi-process job, involve only this process (no barriers over the others,
    this process as primary host), for a file that one process writes while the others go on. Only
    for arrays this process holds in full (numpy): orbax writes no data for a non-primary host's
    replicated arrays, so this is not a way for each process to save its own part."""
    if not process_local:
        return ocp.Checkpointer(ocp.StandardCheckpointHandler())
    me = jax.process_index()
    mp = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    return ocp.Checkpointer(ocp.StandardCheckpointHandler(multiprocessing_options=mp),
                            multiprocessing_options=mp)


def _save_tree(path: Path, tree: Any, extra_json: dict | None = None,
               process_local: bool = False) -> None:
    """Writes `tree` (and optionally progress.json) into a temp dir, then renames it into place."""
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".tmp-{path.name}"
    if tmp.exists():
        shutil.rmtree(tmp)
    _checkpointer(process_local).save(tmp / "tree", args=ocp.args.StandardSave(_flat_payload(tree)))
    if extra_json is not None:
        (tmp / "progress.json").write_text(json.dumps(extra_json))
    replace_dir(tmp, path)


def replace_dir(tmp: Path, path: Path, keep_previous: bool = False) -> None:
    """Renames the complete directory `tmp` to `path`. An older `path` is moved aside first, so a
    kill at any point leaves a complete version: to `.old-<name>`, removed last (`current_dir` picks
    it up if the kill came between the two renames), or with `keep_previous` to `previous_dir(path)`,
    which stays."""
    if path.exists():
        old = previous_dir(path) if keep_previous else path.parent / f".old-{path.name}"
        if old.exists():
            shutil.rmtree(old)
        os.replace(path, old)
        os.replace(tmp, path)
        if not keep_previous:
            shutil.rmtree(old)
    else:
        os.replace(tmp, path)


def previous_dir(path: Path) -> Path:
    """Where `replace_dir(..., keep_previous=True)` keeps the version it replaced."""
    path = Path(path)
    return path.parent / f".prev-{path.name}"


def current_dir(path: Path) -> Path:
    """`path`, or the older version `replace_dir` had moved aside when it was killed mid-way."""
    path = Path(path)
    old = path.parent / f".old-{path.name}"
    return old if not path.exists() and old.exists() else path


def _flat_payload(tree: Any) -> dict:
    """Leaves by flat index, zero-size leaves left out (orbax cannot store them; e.g. skill_dim 0)."""
    leaves = jax.tree.leaves(tree)
    payload = {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}
    payload["num_leaves"] = np.asarray(len(leaves))
    return payload


def _restore_tree(path: Path, like: Any, process_local: bool = False) -> Any:
    """Restores into the structure of `like` (arrays or ShapeDtypeStructs)."""
    leaves, treedef = jax.tree.flatten(like)
    def spec(x):
        return jax.ShapeDtypeStruct(np.shape(x), x.dtype)
    abstract = {f"leaf_{i:05d}": spec(x) for i, x in enumerate(leaves) if np.prod(np.shape(x)) > 0}
    abstract["num_leaves"] = jax.ShapeDtypeStruct((), np.asarray(0).dtype)
    payload = _checkpointer(process_local).restore(Path(path).absolute() / "tree",
                                                   args=ocp.args.StandardRestore(abstract))
    if int(payload["num_leaves"]) != len(leaves):
        raise ValueError(f"{path} holds {int(payload['num_leaves'])} arrays, this config's state has "
                         f"{len(leaves)}: it was written by a different method or network")
    # Host copies: the caller may donate these to a jitted chunk, so no buffer stays shared with orbax.
    out = [np.array(payload[f"leaf_{i:05d}"]) if f"leaf_{i:05d}" in payload
           else np.zeros(np.shape(x), x.dtype) for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def save_snapshot(directory: Path, frames: int, snapshot: Any, cfg: PipelineConfig,
                  process_local: bool = False) -> Path:
    write_config(directory, cfg)
    path = Path(directory) / "snapshots" / str(frames)
    _save_tree(path, snapshot, process_local=process_local)
    return path


def available_snapshots(directory: Path) -> list[int]:
    d = Path(directory) / "snapshots"
    return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit()) if d.exists() else []


def load_snapshot(directory: Path, frames: int, like: Any, cfg: PipelineConfig,
                  process_local: bool = False) -> Any:
    """Restores the snapshot at `frames` shaped like `like`; a missing or mismatched one raises."""
    directory = Path(directory)
    saved_cfg = read_config(directory)
    check_snapshot_compatible(saved_cfg, cfg)
    path = directory / "snapshots" / str(frames)
    if not path.exists():
        raise FileNotFoundError(
            f"no snapshot at {frames} frames in {directory}; available: {available_snapshots(directory)}")
    try:
        return _restore_tree(path, like, process_local)
    except Exception as e:  # shapes or structure differ from this config's agent
        raise ValueError(f"snapshot {path} does not match this config's agent: {e}") from e


def save_checkpoint(path: Path, state: Any, progress: dict) -> None:
    """The whole learner state and the host-side progress (next chunk, logs so far), in one atomic
    directory rename so the two always agree. (Several processes: distributed.save_checkpoint.)"""
    _save_tree(Path(path), state, extra_json=progress)


def load_checkpoint(path: Path, like: Any) -> tuple[Any, dict] | None:
    """(state, progress) of the checkpoint at `path`, or None if there is none."""
    path = current_dir(path)
    if not (path / "progress.json").exists():
        return None
    progress = json.loads((path / "progress.json").read_text())
    return _restore_tree(path, like), progress
