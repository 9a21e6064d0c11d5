"""Learner batches over devices and hosts: a 1-D mesh, padding, per-process files, the final merge.

The drivers in urlb_jax/run.py vmap a batch of independent learners (seeds in pre-training, seed x task
pairs in fine-tuning). `Layout` lays that batch out over a 1-D mesh `('learners',)` of every device of
every process: the host builds the inputs for all learners, `place` cuts them into per-device shards,
and jit partitions the vmapped computation along the batch axis. Learners never talk to each other, so
the compiled step has no collectives. A batch that does not divide the device count is padded with
phantom learners (copies of the last one) whose outputs are dropped.

Multi-host (docs/DISTRIBUTED.md): `initialize()` joins the processes through `jax.distributed`; every
process runs the same driver; each one writes only its own learners' rows, snapshots and checkpoints
into per-process files (`results.p<k>.csv`, `snapshots/<frames>.p<k>`, `checkpoints/pretrain.p<k>`),
and `finish` (process 0, after a barrier) merges them into the single-process layout.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import re
import shutil
import sys
import zlib
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from urlb_jax import checkpoint

AXIS = "learners"


# ---------------------------------------------------------------------------- joining hosts
def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, local_device_ids: list[int] | None = None) -> bool:
    """Joins this process to a multi-process job; returns whether it did.

    Explicit arguments win (one plain command per host). Otherwise jax's own cluster detection reads
    SLURM (`srun`), Open MPI, Kubernetes or TPU variables; outside any cluster this is a no-op, and
    the drivers then run on this host's devices alone. Must run before any other jax call.
    """
    explicit = coordinator_address is not None or num_processes is not None or process_id is not None
    in_slurm = int(os.environ.get("SLURM_NTASKS", "1")) > 1 and "SLURM_JOB_ID" in os.environ
    in_mpi = int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1")) > 1
    if not (explicit or in_slurm or in_mpi):
        return False
    jax.distributed.initialize(coordinator_address=coordinator_address, num_processes=num_processes,
                               process_id=process_id, local_device_ids=local_device_ids)
    _mjx_models_on_local_device()
    return True


def _mjx_models_on_local_device() -> None:
    """mjx.put_model(m) without a device picks jax.devices()[0], which belongs to process 0, so the
    env's model constants are not addressable on other hosts. Until envs/*.py pass
    `device=jax.local_devices()[0]` themselves, default it here (only in multi-process jobs)."""
    from mujoco import mjx

    if getattr(mjx.put_model, "_urlb_local", False):
        return
    original = mjx.put_model

    def put_model(m, device=None, **kw):
        return original(m, device=device or jax.local_devices()[0], **kw)

    put_model._urlb_local = True
    mjx.put_model = put_model


def add_cli_flags(parser) -> None:
    """--coordinator-address / --num-processes / --process-id (for one plain command per host)."""
    parser.add_argument("--coordinator-address", default=None, help="host:port of process 0")
    parser.add_argument("--num-processes", type=int, default=None)
    parser.add_argument("--process-id", type=int, default=None)


def split_cli(argv: list[str]) -> tuple[dict, list[str]]:
    """Pulls the distributed flags out of argv; returns (initialize kwargs, the rest)."""
    import argparse

    p = argparse.ArgumentParser(add_help=False)
    add_cli_flags(p)
    known, rest = p.parse_known_args(argv)
    return {"coordinator_address": known.coordinator_address,
            "num_processes": known.num_processes, "process_id": known.process_id}, rest


# ---------------------------------------------------------------------------- the learner layout
def learner_sharding(devices=None) -> NamedSharding:
    """Axis 0 (the learners) over a 1-D mesh of `devices` (default: every device of every process), in
    process-major order so that each process owns one contiguous block of the batch."""
    devices = sorted(jax.devices() if devices is None else devices, key=lambda d: (d.process_index, d.id))
    return NamedSharding(Mesh(np.asarray(devices), (AXIS,)), PartitionSpec(AXIS))


@dataclasses.dataclass(frozen=True)
class Layout:
    """`num_learners` learners (padded to `num_padded`) over a 1-D mesh of `devices`."""

    num_learners: int
    num_padded: int
    sharding: NamedSharding
    lo: int  # this process's rows of the padded batch are [lo, hi)
    hi: int

    @classmethod
    def create(cls, num_learners: int, devices=None, log: bool = True) -> Layout:
        sharding = learner_sharding(devices)
        n = sharding.mesh.size
        padded = -(-num_learners // n) * n
        rows = sorted(i for idx in sharding.addressable_devices_indices_map((padded,)).values()
                      for i in range(*idx[0].indices(padded)))
        lo, hi = (rows[0], rows[-1] + 1) if rows else (0, 0)
        assert rows == list(range(lo, hi)), "a process's learners must be contiguous"
        layout = cls(num_learners, padded, sharding, lo, hi)
        if log and (n > 1 or padded != num_learners):
            layout.log(layout.describe())
        return layout

    # -- facts
    @property
    def num_devices(self) -> int:
        return self.sharding.mesh.size

    @property
    def multiprocess(self) -> bool:
        return jax.process_count() > 1

    @property
    def local_ids(self) -> np.ndarray:
        """Global indices of the real learners this process holds."""
        return np.arange(self.lo, min(self.hi, self.num_learners))

    def describe(self) -> str:
        n, p = self.num_devices, self.num_padded
        text = (f"{self.num_learners} learners on {n} {self.sharding.mesh.devices.flat[0].platform} "
                f"device(s) over {jax.process_count()} process(es), {p // n} per device")
        if p != self.num_learners:
            text += f"; padded with {p - self.num_learners} phantom learner(s) whose outputs are dropped"
        return text

    @staticmethod
    def log(text: str) -> None:
        if jax.process_index() == 0:
            print(f"[urlb_jax.distributed] {text}", file=sys.stderr, flush=True)

    # -- host -> devices
    def pad(self, tree: Any) -> Any:
        """[num_learners, ...] host arrays -> [num_padded, ...], phantoms copying the last learner."""
        return jax.tree.map(lambda x: _pad_rows(np.asarray(x), self.num_padded), tree)

    def place(self, tree: Any) -> Any:
        """Full-batch host arrays ([num_learners] or already padded) -> global arrays sharded over
        the mesh. Every process passes the same full batch and keeps only its own shards."""
        def put(x):
            x = _pad_rows(np.asarray(x), self.num_padded)
            return jax.make_array_from_callback(x.shape, self.sharding, lambda idx: x[idx])

        return jax.tree.map(put, tree)

    def from_local(self, tree: Any) -> Any:
        """This process's real learners (as `local` returns them) -> global arrays."""
        def put(x):
            x = _pad_rows(np.asarray(x), self.hi - self.lo)
            return jax.make_array_from_process_local_data(
                self.sharding, x, (self.num_padded,) + x.shape[1:])

        return jax.tree.map(put, tree)

    def gather(self, tree: Any, index) -> Any:
        """Learner i of this layout gets row index[i] of `tree` (e.g. a seed's snapshot for each
        seed x task fine-tune): on the host for host arrays, inside jit for global arrays."""
        index = _pad_rows(np.asarray(index), self.num_padded)
        leaves = jax.tree.leaves(tree)
        if all(isinstance(x, jax.Array) and x.sharding.device_set == self.sharding.device_set
               for x in leaves):  # already on this mesh (e.g. from pre-training): one jitted take
            take = jax.jit(lambda t: jax.tree.map(lambda a: a[index], t), out_shardings=self.sharding)
            return take(tree)
        return self.place(jax.tree.map(lambda x: np.asarray(x)[index], tree))

    # -- devices -> host
    def local(self, tree: Any) -> Any:
        """Global arrays -> numpy of this process's real learners ([len(local_ids), ...])."""
        keep = len(self.local_ids)
        return jax.tree.map(lambda x: _local_block(x)[:keep], tree)

    def local_like(self, tree: Any) -> Any:
        """ShapeDtypeStructs of `local(tree)` (restore targets for per-process checkpoints)."""
        return _rows_like(tree, len(self.local_ids))

    def host(self, tree: Any) -> Any:
        """Global arrays -> full [num_learners] numpy on every process (an all-gather across
        processes: for small outputs such as per-chunk metrics and eval returns)."""
        if self.multiprocess:
            tree = multihost_utils.process_allgather(tree, tiled=True)
        return jax.tree.map(lambda x: np.asarray(x)[: self.num_learners], tree)

    def unpad(self, tree: Any) -> Any:
        return jax.tree.map(lambda x: x[: self.num_learners], tree)

    def local_rows(self, rows: list) -> list:
        """Of one row per learner (in learner order), the rows this process writes."""
        assert len(rows) == self.num_learners, (len(rows), self.num_learners)
        return [rows[i] for i in self.local_ids]

    def file(self, path: Path) -> Path:
        """Per-process file name: `results.csv` -> `results.p3.csv` when several processes run."""
        path = Path(path)
        if not self.multiprocess:
            return path
        return path.with_name(f"{path.stem}.p{jax.process_index()}{path.suffix}")


def _pad_rows(x: np.ndarray, n: int) -> np.ndarray:
    if x.shape[0] >= n:
        return x[:n]
    if x.shape[0] == 0:  # a process holding only phantoms
        return np.zeros((n,) + x.shape[1:], x.dtype)
    return np.concatenate([x, np.repeat(x[-1:], n - x.shape[0], axis=0)])


def _local_block(x) -> np.ndarray:
    if not isinstance(x, jax.Array):
        return np.asarray(x)
    shards = sorted(x.addressable_shards, key=lambda s: s.index[0].start or 0)
    seen, parts = set(), []
    for s in shards:  # replicated leaves would repeat a block; keep each block once
        start = s.index[0].start or 0
        if start not in seen:
            seen.add(start)
            parts.append(np.asarray(s.data))
    return np.concatenate(parts)


# ---------------------------------------------------------------------------- files
def save_snapshot(layout: Layout, directory: Path, frames: int, snapshot: Any, cfg) -> None:
    """One process: the usual `snapshots/<frames>`. Several: each writes its own learners to
    `snapshots/<frames>.p<k>/` (plain numpy, `leaves.npz`); after a barrier process 0 merges them
    into `snapshots/<frames>` (orbax, as with one process) and removes the parts.

    The parts are not orbax checkpoints: orbax's checkpointer is collective in a multi-process job
    (barriers over every process, the directory made by process 0 only), so process 1's save of its
    own part failed (FileNotFoundError in its temp directory); with process-local options it wrote
    no array data (orbax stores numpy arrays as replicated, written by process 0)."""
    local = layout.local(snapshot)
    if not layout.multiprocess:
        checkpoint.save_snapshot(directory, frames, local, cfg)
        return
    _save_part(Path(directory) / "snapshots" / f"{frames}.p{jax.process_index()}", local,
               layout.local_ids.tolist())
    multihost_utils.sync_global_devices(f"snapshot {directory} {frames}")
    if jax.process_index() == 0:
        parts = sorted((Path(directory) / "snapshots").glob(f"{frames}.p*"),
                       key=lambda p: int(p.name.rsplit(".p", 1)[1]))
        trees, ids = [], []
        for p in parts:
            learners, tree = _load_part(p, snapshot)
            trees.append(tree)
            ids += learners
        assert ids == list(range(layout.num_learners)), ids
        full = jax.tree.map(lambda *xs: np.concatenate(xs), *trees)
        checkpoint.save_snapshot(directory, frames, full, cfg, process_local=True)
        for p in parts:
            shutil.rmtree(p)


def save_checkpoint(layout: Layout, path: Path, state: Any, progress: dict) -> None:
    """This process's learners (`layout.local(...)` of the learner state) and the progress dict:
    one process, `checkpoint.save_checkpoint`; several, a part (as for snapshots) at `path`, which
    `layout.file` has made per-process, and the part it replaces kept as `.prev-<name>` (so that
    after a kill between two processes' saves they can agree on the older step)."""
    if not layout.multiprocess:
        checkpoint.save_checkpoint(path, state, progress)
        return
    _save_part(Path(path), state, layout.local_ids.tolist(), progress, keep_previous=True)


def load_checkpoint(layout: Layout, path: Path, like: Any) -> tuple[Any, dict] | None:
    """(state, progress) as `save_checkpoint` wrote them, shaped like `like`
    (`layout.local_like(...)`), or None. With several processes, the newest step that every process
    has (its latest or its previous part): a kill between two processes' saves resumes from the
    step before; None on every process if they share none."""
    if not layout.multiprocess:
        return checkpoint.load_checkpoint(path, like)
    path = Path(path)
    candidates = [checkpoint.current_dir(path), checkpoint.previous_dir(path)]
    metas = [json.loads((c / "progress.json").read_text()) if (c / "progress.json").exists() else None
             for c in candidates]
    ids = np.asarray([_step_id(m) for m in metas], np.int32)
    everyone = np.asarray(multihost_utils.process_allgather(ids)).reshape(-1, len(ids))  # [process, 2]
    common = [i for i, s in enumerate(ids) if s >= 0 and all(s in row for row in everyone)]
    if not common:
        if (everyone >= 0).any():
            layout.log(f"the processes' checkpoints {path.name} share no step: restarting the phase")
        return None
    meta, state = _read_part(candidates[common[0]], like)
    if meta["learners"] != layout.local_ids.tolist():
        raise ValueError(f"{path} holds learners {meta['learners']}, this process has "
                         f"{layout.local_ids.tolist()}: resume with the same process and device count")
    if common[0] > 0:
        layout.log(f"resuming {path.name} from the previous step: another process's latest is missing")
    return state, meta["progress"]


def _step_id(meta: dict | None) -> int:
    """A number for the step of a part (its integer progress entries), -1 for none."""
    if meta is None:
        return -1
    ints = {k: v for k, v in meta["progress"].items() if isinstance(v, int)}
    return zlib.crc32(json.dumps(ints, sort_keys=True).encode()) & 0x7FFFFFFF


def _save_part(path: Path, tree: Any, learners: list[int], progress: dict | None = None,
               keep_previous: bool = False) -> None:
    """A tree of numpy-compatible leaves as `leaves.npz`, with `progress.json` (the learners and
    `progress`), written into a temp dir and renamed into place (`checkpoint.replace_dir`; with
    `keep_previous` the part it replaces is kept)."""
    path = Path(path).absolute()
    tmp = path.parent / f".tmp-{path.name}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    np.savez(tmp / "leaves.npz", **{f"leaf_{i:05d}": np.asarray(x)
                                    for i, x in enumerate(jax.tree.leaves(tree))})
    meta = {"learners": learners} if progress is None else {"learners": learners, "progress": progress}
    (tmp / "progress.json").write_text(json.dumps(meta))
    checkpoint.replace_dir(tmp, path, keep_previous)


def _load_part(path: Path, like: Any) -> tuple[list[int], Any]:
    """(learners, tree) of a snapshot part, shaped like `like` with len(learners) rows."""
    learners = json.loads((path / "progress.json").read_text())["learners"]
    return learners, _read_part(path, _rows_like(like, len(learners)))[1]


def _read_part(path: Path, like: Any) -> tuple[dict, Any]:
    """(progress.json, tree) of a part, the tree shaped exactly like `like`."""
    meta = json.loads((path / "progress.json").read_text())
    leaves, treedef = jax.tree.flatten(like)
    with np.load(path / "leaves.npz") as data:
        if len(data.files) != len(leaves):
            raise ValueError(f"{path} holds {len(data.files)} arrays, this state has {len(leaves)}: "
                             "it was written by a different method or network")
        out = [data[f"leaf_{i:05d}"] for i in range(len(leaves))]
    # npz keeps numpy dtypes only; others (e.g. bfloat16) come back as raw bytes of the same size
    out = [x if x.dtype == s.dtype else x.view(s.dtype) for x, s in zip(out, leaves, strict=True)]
    for i, (x, s) in enumerate(zip(out, leaves, strict=True)):
        if x.shape != s.shape:
            raise ValueError(f"{path}: array {i} has shape {x.shape}, this state's is {s.shape}")
    return meta, jax.tree.unflatten(treedef, out)


def _rows_like(tree: Any, n: int) -> Any:
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct((n,) + x.shape[1:], x.dtype), tree)


_PART = re.compile(r"^(?P<stem>.+)\.p(?P<k>\d+)\.csv$")


def merge_csv_parts(directory: Path) -> list[Path]:
    """Merges every `<name>.p<k>.csv` under `directory` into `<name>.csv` (rows of all processes,
    stably ordered by frame, so the table reads as a single-process run's); returns the merged
    files. Usable on its own after a job whose processes did not reach `finish`."""
    groups: dict[Path, list[Path]] = {}
    for p in Path(directory).rglob("*.p*.csv"):
        m = _PART.match(p.name)
        if m:
            groups.setdefault(p.with_name(m["stem"] + ".csv"), []).append(p)
    for target, parts in groups.items():
        parts.sort(key=lambda p: int(_PART.match(p.name)["k"]))
        rows, columns = [], {}
        for p in parts:
            with open(p) as f:
                reader = csv.DictReader(f)
                columns.update(dict.fromkeys(reader.fieldnames or []))
                rows += list(reader)
        rows.sort(key=lambda r: int(float(r.get("frame") or 0)))
        text = _csv(rows, list(columns))
        checkpoint.write_text_atomic(target, text)
    return sorted(groups)


def _csv(rows, columns) -> str:
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def finish(layout: Layout, directory: Path) -> None:
    """End of a driver: with several processes, a barrier, then process 0 merges the per-process
    tables under `directory` (results.csv, metrics.csv, pretrain_metrics.csv)."""
    if not layout.multiprocess:
        return
    multihost_utils.sync_global_devices(f"finish {directory}")
    if jax.process_index() == 0:
        merge_csv_parts(directory)
    multihost_utils.sync_global_devices(f"merged {directory}")
