"""Evaluation: expert-normalised scores, the URLB paper's aggregates and rliable-style statistics.

URLB ships no evaluation code (url_benchmark issue #1). This module follows the paper's protocol
(SPEC §7): the score of a run is its eval return after 100k fine-tuning frames, divided by the
states expert score of the task; the paper averages these over tasks and methods of a category
(mean ± s.e.). Later work (CIC onward) reports rliable's IQM and optimality gap with
stratified-bootstrap CIs; `interval_estimates`, `probability_of_improvement` and
`performance_profile` re-implement rliable 1.2 (`rliable/metrics.py`, `library.py`) in vectorised
numpy.

Score matrices are [N, M] (runs x tasks). A task with fewer runs than N holds NaN in its unused
rows, so runs need not be balanced over tasks; a bootstrap resample keeps each task's run count
(stratified over tasks). Every metric also takes a leading batch of resamples, [..., N, M].
"""

import csv
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

# Expert (asymptotic) states scores, SPEC §7 (url_benchmark issue #1). No pixel table was ever
# published.
EXPERT_SCORES: dict[tuple[str, str], float] = {
    ("walker", "stand"): 984.0,
    ("walker", "walk"): 971.0,
    ("walker", "run"): 796.0,
    ("walker", "flip"): 799.0,
    ("quadruped", "stand"): 920.0,
    ("quadruped", "walk"): 866.0,
    ("quadruped", "run"): 888.0,
    ("quadruped", "jump"): 888.0,
    ("jaco", "reach_top_left"): 191.0,
    ("jaco", "reach_top_right"): 223.0,
    ("jaco", "reach_bottom_left"): 193.0,
    ("jaco", "reach_bottom_right"): 203.0,
}
DOMAINS = ("walker", "quadruped", "jaco")
CATEGORIES: dict[str, tuple[str, ...]] = {
    "knowledge": ("icm", "disagreement", "rnd"),
    "data": ("apt", "proto"),
    "competence": ("smm", "diayn", "aps"),
}
METHODS = ("icm", "disagreement", "rnd", "apt", "apt_ind", "proto", "smm", "diayn", "aps")
BASELINE = "random_init"
PRETRAIN_FRAMES = (100_000, 500_000, 1_000_000, 2_000_000)

RESULT_DTYPE = np.dtype(
    [
        ("obs_type", "U8"),
        ("domain", "U16"),
        ("task", "U32"),
        ("method", "U24"),
        ("pretrain_frames", "i8"),
        ("seed", "i8"),
        ("frame", "i8"),
        ("episode_reward", "f8"),
    ]
)
RUN_KEY = ("obs_type", "domain", "task", "method", "pretrain_frames", "seed")
CELL_KEY = ("obs_type", "pretrain_frames", "domain", "task", "method")


# ------------------------------------------------------------------------------------------------
# Results files
# ------------------------------------------------------------------------------------------------
def load_results(path: str | Path | Sequence[str | Path]) -> np.ndarray:
    """Reads every `results.csv` under `path` (recursively; `path` may also be one CSV file, or a list of folders
    and files, e.g. the seed groups of one task run in different sessions).

    Returns:
        A structured array of dtype `RESULT_DTYPE`, one row per evaluation. Extra columns are
        ignored.

    Raises ValueError when one evaluation (run key and frame) appears twice, e.g. the same seed fine-tuned
    on the same task in two folders: counted twice it would shrink the error bars.
    """
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    files, seen = [], set()
    for p in paths:
        found = [p] if p.is_file() else sorted(p.rglob("results.csv"))
        if not found:
            raise FileNotFoundError(f"no results.csv under {p}")
        for f in found:  # a folder and a folder inside it: read each file once
            if f.resolve() not in seen:
                seen.add(f.resolve())
                files.append(f)
    rows, first_file = [], {}
    for f in files:
        with open(f, newline="") as fh:
            reader = csv.DictReader(fh)
            missing = set(RESULT_DTYPE.names) - set(reader.fieldnames or ())
            if missing:
                raise ValueError(f"{f}: missing columns {sorted(missing)}")
            for r in reader:
                rows.append(
                    (
                        r["obs_type"],
                        r["domain"],
                        r["task"],
                        r["method"],
                        int(float(r["pretrain_frames"])),
                        int(float(r["seed"])),
                        int(float(r["frame"])),
                        float(r["episode_reward"]),
                    )
                )
                key = rows[-1][:-1]  # RUN_KEY + frame
                if key in first_file:
                    raise ValueError(
                        f"the evaluation {dict(zip(RUN_KEY + ('frame',), key, strict=True))} is in both "
                        f"{first_file[key]} and {f}: keep one of the runs (move the other out of what is read)"
                    )
                first_file[key] = f
    return np.array(rows, dtype=RESULT_DTYPE)


def _group(arr: np.ndarray, fields: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Unique keys over `fields` (sorted) and each row's group index."""
    keys, inv = np.unique(arr[list(fields)], return_inverse=True)
    return keys, inv.reshape(-1)


def _mean_se(values: np.ndarray, inv: np.ndarray, n_groups: int):
    """Per-group count, mean and standard error (std ddof=1 / sqrt(n); NaN for n = 1)."""
    n = np.bincount(inv, minlength=n_groups).astype(np.float64)
    mean = np.bincount(inv, values, minlength=n_groups) / n
    ss = np.bincount(inv, (values - mean[inv]) ** 2, minlength=n_groups)
    with np.errstate(invalid="ignore", divide="ignore"):
        se = np.where(n > 1, np.sqrt(ss / np.maximum(n - 1, 1) / n), np.nan)
    return n.astype(np.int64), mean, se


def _with_fields(keys: np.ndarray, **cols) -> np.ndarray:
    dtype = [(k, keys.dtype[k]) for k in keys.dtype.names] + [
        (k, np.asarray(v).dtype) for k, v in cols.items()
    ]
    out = np.empty(len(keys), dtype=dtype)
    for name in keys.dtype.names:
        out[name] = keys[name]
    for k, v in cols.items():
        out[k] = v
    return out


def final_scores(results: np.ndarray) -> np.ndarray:
    """One row per run (`RUN_KEY`): its score is the eval at the run's largest frame.

    Rows repeated at that frame (the same run written twice) are averaged.

    Returns:
        A structured array with the `RUN_KEY` fields, `frame` and `score`.
    """
    keys, inv = _group(results, RUN_KEY)
    last = np.full(len(keys), np.iinfo(np.int64).min)
    np.maximum.at(last, inv, results["frame"])
    at_last = results["frame"] == last[inv]
    n = np.bincount(inv[at_last], minlength=len(keys))
    score = np.bincount(inv[at_last], results["episode_reward"][at_last], minlength=len(keys)) / n
    return _with_fields(keys, frame=last, score=score)


def learning_curves(results: np.ndarray) -> np.ndarray:
    """Mean ± s.e. over seeds of the eval return at each fine-tuning frame.

    Returns:
        A structured array with the `CELL_KEY` fields, `frame`, `n`, `mean` and `se`.
    """
    keys, inv = _group(results, CELL_KEY + ("frame",))
    n, mean, se = _mean_se(results["episode_reward"], inv, len(keys))
    return _with_fields(keys, n=n, mean=mean, se=se)


def per_task(final: np.ndarray, value: str = "score") -> np.ndarray:
    """Mean ± s.e. over seeds of each (obs_type, pretrain_frames, domain, task, method) cell.

    Returns:
        A structured array with the `CELL_KEY` fields, `n`, `mean` and `se`.
    """
    keys, inv = _group(final, CELL_KEY)
    n, mean, se = _mean_se(final[value].astype(np.float64), inv, len(keys))
    return _with_fields(keys, n=n, mean=mean, se=se)


def load_paper(path: str | Path) -> dict[tuple, tuple[float, float]]:
    """The paper's per-task table (`reference/paper_scores_*.csv`).

    Returns:
        {(obs_type, pretrain_frames, domain, task, method): (mean, stderr)}. The random-init
        baseline, which the paper repeats in every pre-training block, is also keyed under
        pretrain_frames 0, as in our results.
    """
    table = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            cell = (float(r["mean"]), float(r["stderr"]))
            key = (r["obs_type"], int(r["pretrain_frames"]), r["domain"], r["task"], r["method"])
            table[key] = cell
            if r["method"] == BASELINE:
                table.setdefault((key[0], 0, *key[2:]), cell)
    return table


def normalize(score, domain: str, task: str):
    """Divides a raw (states) return by the task's expert score (SPEC §7). Works on arrays.

    Raises:
        KeyError: if the task has no expert score.
    """
    try:
        expert = EXPERT_SCORES[(domain, task)]
    except KeyError:
        known = ", ".join(f"{d}_{t}" for d, t in EXPERT_SCORES)
        raise KeyError(f"no expert score for task {domain}_{task!s}; known: {known}") from None
    return np.asarray(score, dtype=np.float64) / expert


def normalize_final(final: np.ndarray) -> np.ndarray:
    """`final` with `score` replaced by its expert-normalised value (states only)."""
    out = final.copy()
    for domain, task in set(zip(final["domain"].tolist(), final["task"].tolist(), strict=True)):
        sel = (final["domain"] == domain) & (final["task"] == task)
        out["score"][sel] = normalize(final["score"][sel], domain, task)
    return out


def category_of(method: str) -> str | None:
    """'knowledge' | 'data' | 'competence', or None (the baseline, apt_ind and unknown methods)."""
    for cat, methods in CATEGORIES.items():
        if method in methods:
            return cat
    return None


def method_order(method: str) -> tuple[int, str]:
    """Sort key: the baseline first, then URLB's method order, then any other name."""
    order = (BASELINE, *METHODS)
    return (order.index(method), "") if method in order else (len(order), method)


# ------------------------------------------------------------------------------------------------
# The paper's aggregates: mean over (method, task) cells of the normalised per-task means
# ------------------------------------------------------------------------------------------------
def aggregate_cells(means: Sequence[float], ses: Sequence[float]) -> tuple[float, float]:
    """Mean of independent cell means and its standard error, sqrt(sum se_i^2) / n.

    The s.e. propagates the seed uncertainty of each cell (the cells themselves are fixed); it is
    NaN if a cell has a single seed. The same formula applied to the paper's (mean, stderr) cells
    gives the paper's aggregate.
    """
    means, ses = np.asarray(means, np.float64), np.asarray(ses, np.float64)
    return float(means.mean()), float(np.sqrt(np.sum(ses**2)) / len(means))


def paper_aggregates(
    cells: np.ndarray, group: Callable[[np.void], tuple | None], paper: dict | None = None
) -> list[dict]:
    """Groups normalised per-task cells and averages each group (`aggregate_cells`).

    Args:
        cells: `per_task(normalize_final(final))` rows.
        group: maps a cell row to its group key, or None to leave the cell out.
        paper: `load_paper` table (raw returns). The paper's aggregate is taken over exactly
            the same (pretrain_frames, domain, task, method) cells, and left out (None) if the
            paper lacks any of them.

    Returns:
        One dict per group, sorted by key: key, n_cells, mean, se, paper_mean, paper_se.
    """
    groups: dict[tuple, list] = {}
    for c in cells:
        k = group(c)
        if k is not None:
            groups.setdefault(k, []).append(c)
    out = []
    for k in sorted(groups):
        rows = groups[k]
        mean, se = aggregate_cells([r["mean"] for r in rows], [r["se"] for r in rows])
        p_mean = p_se = None
        if paper is not None:
            pk = [
                (
                    str(r["obs_type"]),
                    int(r["pretrain_frames"]),
                    str(r["domain"]),
                    str(r["task"]),
                    str(r["method"]),
                )
                for r in rows
            ]
            if all(p in paper for p in pk):
                p_mean, p_se = aggregate_cells(
                    [normalize(paper[p][0], p[2], p[3]) for p in pk],
                    [normalize(paper[p][1], p[2], p[3]) for p in pk],
                )
        out.append(
            dict(key=k, n_cells=len(rows), mean=mean, se=se, paper_mean=p_mean, paper_se=p_se)
        )
    return out


# ------------------------------------------------------------------------------------------------
# rliable-style aggregates over [..., N, M] score matrices (NaN = no run)
# ------------------------------------------------------------------------------------------------
def score_matrix(final: np.ndarray, tasks: Sequence[tuple[str, str]] | None = None):
    """[N, M] matrix of `final["score"]`, runs x tasks, NaN-padded where a task has fewer runs.

    Args:
        final: the runs to use (e.g. one method and budget, or all methods of a category pooled).
        tasks: (domain, task) columns; default all tasks present, sorted.

    Returns:
        (scores [N, M], tasks).
    """
    dt = list(zip(final["domain"].tolist(), final["task"].tolist(), strict=True))
    tasks = sorted(set(dt)) if tasks is None else list(tasks)
    cols = [final["score"][[x == t for x in dt]] for t in tasks]
    if any(len(c) == 0 for c in cols):
        raise ValueError("every task needs at least one run")
    n = max(len(c) for c in cols)
    scores = np.full((n, len(tasks)), np.nan)
    for m, c in enumerate(cols):
        scores[: len(c), m] = c
    return scores, tasks


def _valid_count(flat: np.ndarray) -> int:
    k = np.count_nonzero(~np.isnan(flat), axis=-1)
    if k.size and not np.all(k == k.flat[0]):
        raise ValueError("every matrix of a batch must hold the same number of runs")
    return int(k.flat[0]) if k.size else 0


def aggregate_iqm(scores: np.ndarray) -> np.ndarray:
    """Interquartile mean over all runs and tasks (scipy `trim_mean(.., 0.25)`, as rliable)."""
    flat = scores.reshape(*scores.shape[:-2], -1)
    k = _valid_count(flat)
    lo = int(0.25 * k)
    hi = k - lo
    part = np.partition(flat, (lo, hi - 1), axis=-1)  # NaN sorts last
    return np.mean(part[..., lo:hi], axis=-1)


def _task_means(scores: np.ndarray) -> np.ndarray:
    valid = ~np.isnan(scores)
    return np.sum(np.where(valid, scores, 0.0), axis=-2) / np.sum(valid, axis=-2)


def aggregate_mean(scores: np.ndarray) -> np.ndarray:
    """Mean over tasks of the per-task mean."""
    return np.mean(_task_means(scores), axis=-1)


def aggregate_median(scores: np.ndarray) -> np.ndarray:
    """Median over tasks of the per-task mean."""
    return np.median(_task_means(scores), axis=-1)


def aggregate_optimality_gap(scores: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """gamma - mean over all runs and tasks of min(score, gamma)."""
    flat = scores.reshape(*scores.shape[:-2], -1)
    clipped = np.where(np.isnan(flat), 0.0, np.minimum(flat, gamma))
    return gamma - np.sum(clipped, axis=-1) / _valid_count(flat)


AGGREGATES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "iqm": aggregate_iqm,
    "mean": aggregate_mean,
    "median": aggregate_median,
    "optimality_gap": aggregate_optimality_gap,
}


def _compact(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moves each task's runs to its first rows; returns (scores, runs per task [M])."""
    order = np.argsort(np.isnan(scores), axis=0, kind="stable")
    scores = np.take_along_axis(scores, order, axis=0)
    counts = np.sum(~np.isnan(scores), axis=0)
    if np.any(counts == 0):
        raise ValueError("every task needs at least one run")
    return scores, counts


def _bootstrap_indices(
    counts: np.ndarray, n: int, reps: int, rng: np.random.Generator, chunk_elems: int
) -> Iterator[np.ndarray]:
    """Chunks [c, N, M] of run indices; column m draws from [0, counts[m]) (lower rows: junk)."""
    m = len(counts)
    c = max(1, chunk_elems // max(1, n * m))
    for start in range(0, reps, c):
        size = (min(c, reps - start), n, m)
        if np.all(counts == counts[0]):
            yield rng.integers(0, counts[0], size=size, dtype=np.int32)
        else:
            yield (rng.random(size) * counts).astype(np.int32)


def stratified_bootstrap(
    scores: np.ndarray, reps: int, rng: np.random.Generator, chunk_elems: int = 1 << 22
) -> Iterator[np.ndarray]:
    """Resamples runs with replacement within each task (rliable `StratifiedBootstrap`).

    Yields:
        Chunks [c, N, M] of resampled matrices (`reps` in all); task m keeps its n_m runs (NaN
        below).
    """
    scores, counts = _compact(scores)
    n, m = scores.shape
    pad = np.arange(n)[:, None] >= counts[None, :]  # [N, M]
    flat = scores.ravel()
    for idx in _bootstrap_indices(counts, n, reps, rng, chunk_elems):
        out = np.take(flat, idx * np.int32(m) + np.arange(m, dtype=np.int32))
        if pad.any():
            out[:, pad] = np.nan
        yield out


def interval_estimates(
    scores: np.ndarray,
    metrics: dict[str, Callable] | None = None,
    reps: int = 50_000,
    size: float = 0.95,
    seed: int = 0,
) -> dict[str, tuple]:
    """Point estimates and percentile stratified-bootstrap CIs (rliable `get_interval_estimates`).

    All metrics are evaluated on the same resamples.

    Args:
        scores: [N, M] runs x tasks (NaN = no run).
        metrics: name -> fn([..., N, M]) -> [...]; default `AGGREGATES`.

    Returns:
        name -> (point, lower, upper).
    """
    metrics = AGGREGATES if metrics is None else metrics
    rng = np.random.default_rng(seed)
    boot = {k: [] for k in metrics}
    for chunk in stratified_bootstrap(scores, reps, rng):
        for k, fn in metrics.items():
            boot[k].append(fn(chunk))
    alpha = 100 * (1 - size) / 2
    out = {}
    for k, fn in metrics.items():
        lo, hi = np.percentile(np.concatenate(boot[k]), [alpha, 100 - alpha], axis=0)
        out[k] = (fn(scores[None])[0], lo, hi)
    return out


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y)/2 per task, averaged over tasks; x [..., Nx, M], y [..., Ny, M]."""
    xv, yv = x[..., :, None, :], y[..., None, :, :]  # [..., Nx, Ny, M]
    wins = np.sum((xv > yv) + 0.5 * (xv == yv), axis=(-3, -2))  # NaN compares False
    pairs = np.sum(~np.isnan(x), axis=-2) * np.sum(~np.isnan(y), axis=-2)
    return np.mean(wins / pairs, axis=-1)


def _run_counts(idx: np.ndarray, counts: np.ndarray, n: int) -> np.ndarray:
    """How often each run was drawn: idx [c, N, M] -> [M, c, N] (rows >= counts[m] ignored)."""
    c, _, m = idx.shape
    valid = np.arange(n)[:, None] < counts[None, :]  # [N, M]
    bins = (np.arange(m)[None, None, :] * c + np.arange(c)[:, None, None]) * n + idx
    w = np.bincount(
        bins.ravel(),
        np.broadcast_to(valid, idx.shape).ravel().astype(np.float64),
        minlength=m * c * n,
    )
    return w.reshape(m, c, n)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 50_000, size: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """Average over tasks of P(X > Y) (the Mann-Whitney U statistic / (n_x n_y), as rliable).

    The CI resamples the runs of X and of Y independently within each task (rliable
    `StratifiedIndependentBootstrap`). A resample's statistic is w_x^T C w_y / (n_x n_y) per task,
    with C_ij = [x_i > y_j] + [x_i = y_j]/2 and w the times each run was drawn.

    Args:
        x, y: [Nx, M], [Ny, M] scores of two methods on the same M tasks (NaN = no run).

    Returns:
        (point, lower, upper).
    """
    if x.shape[1] != y.shape[1]:
        raise ValueError("x and y need the same tasks")
    point = float(_improvement(x, y))
    (x, cx), (y, cy) = _compact(x), _compact(y)
    nx, ny, m = x.shape[0], y.shape[0], x.shape[1]
    xv, yv = x.T[:, :, None], y.T[:, None, :]  # [M, Nx, 1], [M, 1, Ny]
    cmp = (xv > yv) + 0.5 * (xv == yv)  # [M, Nx, Ny]
    rng = np.random.default_rng(seed)
    chunk = 1 << 20
    boot = []
    for ix, iy in zip(
        _bootstrap_indices(cx, nx, reps, rng, chunk * nx * m // max(nx, ny)),
        _bootstrap_indices(cy, ny, reps, rng, chunk * ny * m // max(nx, ny)),
        strict=True,
    ):
        wx, wy = _run_counts(ix, cx, nx), _run_counts(iy, cy, ny)  # [M, c, Nx], [M, c, Ny]
        wins = np.sum((wx @ cmp) * wy, axis=-1)  # [M, c]
        boot.append(np.mean(wins / (cx * cy)[:, None], axis=0))
    alpha = 100 * (1 - size) / 2
    lo, hi = np.percentile(np.concatenate(boot), [alpha, 100 - alpha])
    return point, float(lo), float(hi)


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of runs (over all tasks) with score > tau; [..., N, M] -> [..., T]."""
    flat = scores.reshape(*scores.shape[:-2], -1)
    k = _valid_count(flat)
    return np.sum(flat[..., None] > np.asarray(taus), axis=-2) / k


def performance_profile(
    scores: np.ndarray, taus: Iterable[float], reps: int = 2000, size: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Score distribution with stratified-bootstrap CIs (rliable `create_performance_profile`).

    Returns:
        (profile [T], ci [2, T]).
    """
    taus = np.asarray(list(taus), np.float64)
    est = interval_estimates(scores, {"p": lambda s: score_distribution(s, taus)}, reps, size, seed)
    point, lo, hi = est["p"]
    return point, np.stack([lo, hi])


def fmt_mean_se(mean, se, digits: int = 0) -> str:
    """'612 ± 21'; '—' for a missing mean; the s.e. is '—' when undefined (one seed)."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "—"
    s = "—" if se is None or math.isnan(se) else f"{se:.{digits}f}"
    return f"{mean:.{digits}f} ± {s}"


def fmt_ci(point, lo, hi, digits: int = 2) -> str:
    return f"{point:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
