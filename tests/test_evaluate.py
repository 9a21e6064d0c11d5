"""urlb_jax.evaluate against rliable (the test-only oracle); scripts/report.py on synthetic data."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from urlb_jax import evaluate as ev

REPO = Path(__file__).resolve().parents[1]
SHAPES = [(10, 12), (3, 5), (7, 1), (1, 4), (33, 7)]


def _rliable():
    pytest.importorskip("rliable", reason="rliable (test-only oracle) is not installed")
    try:
        import arch
        from rliable import library, metrics
    except Exception as e:  # e.g. arch 7 with pandas >= 3
        pytest.skip(f"rliable does not import: {e!r}")
    if int(arch.__version__.split(".")[0]) >= 8:
        pytest.skip("rliable 1.2 passes random_state, removed in arch >= 8: pip install 'arch<8'")
    return library, metrics


def _matrices(seed=0):
    rng = np.random.default_rng(seed)
    for shape in SHAPES:
        yield rng.normal(0.6, 0.35, size=shape)


@pytest.mark.parametrize("name", ["iqm", "mean", "median", "optimality_gap"])
def test_point_estimates_equal_rliable(name):
    _, metrics = _rliable()
    ours = ev.AGGREGATES[name]
    theirs = {
        "iqm": metrics.aggregate_iqm,
        "mean": metrics.aggregate_mean,
        "median": metrics.aggregate_median,
        "optimality_gap": metrics.aggregate_optimality_gap,
    }[name]
    for x in _matrices():
        assert ours(x) == theirs(x)
        assert ours(np.stack([x, x + 1.0]))[0] == theirs(x)  # batched over resamples


def test_probability_of_improvement_equals_rliable():
    _, metrics = _rliable()
    rng = np.random.default_rng(1)
    for n, m in SHAPES:
        x = rng.normal(0.5, 0.3, size=(n, m))
        y = rng.normal(0.4, 0.3, size=(n + 2, m))
        y[0] = x[0]  # ties
        assert ev._improvement(x, y) == metrics.probability_of_improvement(x, y)
        assert ev.probability_of_improvement(x, y, reps=50)[
            0
        ] == metrics.probability_of_improvement(x, y)
    x = np.round(rng.uniform(size=(5, 3)), 1)
    assert ev._improvement(x, x) == metrics.probability_of_improvement(x, x) == 0.5


def _close_ci(ours, theirs, width):
    assert abs(ours[0] - theirs[0]) < 0.1 * width, (ours, theirs)
    assert abs(ours[1] - theirs[1]) < 0.1 * width, (ours, theirs)


def test_bootstrap_cis_match_rliable():
    library, metrics = _rliable()
    rng = np.random.default_rng(2)
    x = rng.normal(0.6, 0.35, size=(10, 6))
    fns = {
        "iqm": metrics.aggregate_iqm,
        "mean": metrics.aggregate_mean,
        "median": metrics.aggregate_median,
        "optimality_gap": metrics.aggregate_optimality_gap,
    }
    ours = ev.interval_estimates(x, reps=20_000, seed=0)
    for name, fn in fns.items():
        np.random.seed(0)  # noqa: NPY002 (rliable draws from the global numpy RNG)
        point, ci = library.get_interval_estimates(
            {"x": x}, lambda s, fn=fn: np.array([fn(s)]), reps=2000
        )
        lo, hi = ci["x"][:, 0]
        assert ours[name][0] == point["x"][0]
        _close_ci(ours[name][1:], (lo, hi), hi - lo)


def test_improvement_ci_matches_rliable():
    library, metrics = _rliable()
    rng = np.random.default_rng(3)
    x, y = rng.normal(0.55, 0.3, size=(8, 3)), rng.normal(0.45, 0.3, size=(6, 3))
    np.random.seed(0)  # noqa: NPY002
    _, ci = (
        library.get_interval_estimates(  # rliable loops over resamples in Python: keep reps small
            {"xy": [x, y]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=600,
        )
    )
    lo, hi = ci["xy"][:, 0]
    ours = ev.probability_of_improvement(x, y, reps=20_000)
    assert abs(ours[1] - lo) < 0.12 * (hi - lo) and abs(ours[2] - hi) < 0.12 * (hi - lo), (
        ours,
        lo,
        hi,
    )


def test_performance_profile_matches_rliable():
    library, _ = _rliable()
    rng = np.random.default_rng(4)
    x = rng.normal(0.6, 0.35, size=(10, 4))
    taus = np.linspace(0, 1.2, 13)
    np.random.seed(0)  # noqa: NPY002
    prof, cis = library.create_performance_profile({"x": x}, taus, reps=1000)
    ours, ours_ci = ev.performance_profile(x, taus, reps=5000)
    np.testing.assert_array_equal(ours, prof["x"])
    width = np.maximum(cis["x"][1] - cis["x"][0], 0.05)
    assert np.all(np.abs(ours_ci - cis["x"]) < 0.15 * width + 1e-9)


def test_ragged_runs():
    """A task with fewer runs: NaN rows are ignored and resamples keep each task's run count."""
    rng = np.random.default_rng(5)
    full = rng.normal(size=(6, 3))
    x = full.copy()
    x[4:, 1] = np.nan
    flat = np.concatenate([full[:, 0], full[:4, 1], full[:, 2]])
    assert np.isclose(
        ev.aggregate_mean(x), np.mean([full[:, 0].mean(), full[:4, 1].mean(), full[:, 2].mean()])
    )
    assert np.isclose(ev.aggregate_optimality_gap(x), 1 - np.mean(np.minimum(flat, 1)))
    k = len(flat) // 4
    assert np.isclose(ev.aggregate_iqm(x), np.sort(flat)[k : len(flat) - k].mean())
    for chunk in ev.stratified_bootstrap(x, 100, rng):
        assert np.all(np.sum(~np.isnan(chunk), axis=1) == [6, 4, 6])
        assert set(chunk[:, :4, 1].ravel()) <= set(full[:4, 1])
    pt, lo, hi = ev.probability_of_improvement(x, full, reps=500)
    assert lo <= pt <= hi


def test_normalize_uses_expert_table():
    assert ev.normalize(971.0, "walker", "walk") == 1.0
    assert ev.normalize(95.5, "jaco", "reach_top_left") == 0.5
    np.testing.assert_allclose(
        ev.normalize(np.array([0.0, 444.0]), "quadruped", "jump"), [0.0, 0.5]
    )
    assert (
        ev.EXPERT_SCORES[("walker", "flip")] == 799
        and ev.EXPERT_SCORES[("quadruped", "run")] == 888
    )
    assert len(ev.EXPERT_SCORES) == 12
    with pytest.raises(KeyError, match="walker_dance"):
        ev.normalize(1.0, "walker", "dance")


def test_paper_style_aggregate():
    mean, se = ev.aggregate_cells([0.2, 0.4], [0.03, 0.04])
    assert np.isclose(mean, 0.3) and np.isclose(se, 0.025)


# ------------------------------------------------------------------------------------------------
# The report on a small synthetic results directory
# ------------------------------------------------------------------------------------------------
FIELDS = [
    "obs_type",
    "domain",
    "task",
    "method",
    "pretrain_frames",
    "seed",
    "frame",
    "episode_reward",
]
TASKS = [("walker", "walk"), ("jaco", "reach_top_left")]


@pytest.fixture
def results_dir(tmp_path):
    rng = np.random.default_rng(0)
    runs = [("random_init", 0), ("icm", 100_000), ("icm", 2_000_000), ("diayn", 100_000)]
    for i, (method, pf) in enumerate(
        runs
    ):  # one results.csv per run group, nested, as a sweep would
        d = tmp_path / "results" / f"sweep{i % 2}" / f"{method}_{pf}"
        d.mkdir(parents=True)
        with open(d / "results.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(FIELDS)
            for domain, task in TASKS:
                top = ev.EXPERT_SCORES[(domain, task)]
                for seed in range(3):
                    for frame in (0, 50_000, 100_000):
                        r = top * rng.uniform(0.2, 0.9) * frame / 100_000
                        w.writerow(["states", domain, task, method, pf, seed, frame, r])
    return tmp_path / "results"


def _report():
    spec = importlib.util.spec_from_file_location("report", REPO / "scripts" / "report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_load_and_final_scores(results_dir):
    res = ev.load_results(results_dir)
    assert len(res) == 4 * 2 * 3 * 3
    final = ev.final_scores(res)
    assert len(final) == 4 * 2 * 3 and np.all(final["frame"] == 100_000)
    last = res[res["frame"] == 100_000]
    assert np.isclose(final["score"].sum(), last["episode_reward"].sum())
    cells = ev.per_task(final)
    assert len(cells) == 4 * 2 and np.all(cells["n"] == 3)


def test_an_evaluation_in_two_folders_is_refused(results_dir, tmp_path):
    """The same seed, task, budget and frame in two results.csv (a task fine-tuned twice, in two folders)
    would be counted twice: refused, naming both files."""
    import shutil

    first = sorted(results_dir.rglob("results.csv"))[0]
    copy = tmp_path / "both" / "again" / "results.csv"
    shutil.copytree(results_dir, tmp_path / "both" / "runs")
    copy.parent.mkdir(parents=True)
    shutil.copy(first, copy)
    with pytest.raises(ValueError, match=r"'seed': 0.*is in both ") as err:
        ev.load_results(tmp_path / "both")
    assert str(copy) in str(err.value) and str(tmp_path / "both" / "runs") in str(err.value)


def test_report_writes_every_table_and_plot(results_dir, tmp_path):
    out = tmp_path / "report"
    paper = REPO.parent / "shared" / "reference" / "paper_scores_states.csv"
    argv = [str(results_dir), "--out", str(out), "--reps", "200", "--profile-reps", "100"]
    if paper.exists():
        argv += ["--paper", str(paper)]
    text = _report().main(argv)
    tables = [
        "per_task",
        "aggregate_category",
        "aggregate_domain",
        "aggregate_budget",
        "rliable",
        "improvement",
    ]
    plots = [
        "curves_states_walker",
        "curves_states_jaco",
        "aggregate_bars",
        "score_vs_budget",
        "performance_profile",
    ]
    for f in (
        [f"{t}.md" for t in tables]
        + [f"{t}.csv" for t in tables]
        + [f"{p}.png" for p in plots]
        + ["report.md", "performance_profile.csv"]
    ):
        assert (out / f).stat().st_size > 0, f
    with open(out / "rliable.csv") as fh:
        rows = list(csv.DictReader(fh))
    icm = next(r for r in rows if r["name"] == "icm" and r["pretrain_frames"] == "100000")
    assert icm["n_tasks"] == "2" and icm["n_runs"] == "6"
    assert float(icm["iqm_lo"]) <= float(icm["iqm"]) <= float(icm["iqm_hi"])
    with open(out / "per_task.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    diayn = next(r for r in rows if r["method"] == "diayn" and r["task"] == "walk")
    assert diayn["n_seeds"] == "3"
    if paper.exists():  # the paper has this cell: DIAYN, 100k, walker walk
        assert diayn["paper_mean"] == "584.0"
        assert "(584 ± 25)" in text
    assert "—" in text  # cells we have no runs for are shown as missing (diayn at 2M)


def _write_run(path, rows):
    path.mkdir(parents=True)
    with open(path / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FIELDS)
        w.writerows(rows)


def test_seed_groups_in_several_folders_make_one_cell(tmp_path, capsys):
    """One task's seeds run as groups in different sessions' folders are read together: report.py takes several
    folders (one cell of all their seeds); a folder given with a folder inside it is read once; the same seed in
    two of the folders is refused; several folders and no --out is a clear error."""
    cell = ["pixels", "walker", "stand", "random_init", 0]
    _write_run(tmp_path / "day1" / "seeds_1_2", [cell + [s, 100_000, 100.0 * s] for s in (1, 2)])
    _write_run(tmp_path / "day2" / "seed_3", [cell + [3, 100_000, 600.0]])
    folders = [tmp_path / "day1", tmp_path / "day2", tmp_path / "day1" / "seeds_1_2"]
    res = ev.load_results(folders)
    assert sorted(res["seed"].tolist()) == [1, 2, 3]
    out = tmp_path / "report"
    _report().main([*map(str, folders), "--out", str(out), "--obs-type", "pixels", "--reps", "50"])
    with open(out / "per_task.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["n_seeds"] == "3" and float(row["mean"]) == pytest.approx(300.0)
    with pytest.raises(SystemExit):
        _report().parse_args([str(tmp_path / "day1"), str(tmp_path / "day2")])
    assert "pass --out: 2 results folders" in capsys.readouterr().err
    _write_run(tmp_path / "day3" / "seed_2_again", [cell + [2, 100_000, 50.0]])
    with pytest.raises(ValueError, match="'seed': 2.*is in both "):
        ev.load_results([tmp_path / "day1", tmp_path / "day3"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no results.csv under .*empty"):
        ev.load_results([tmp_path / "day1", tmp_path / "empty"])


def test_compare_runs_table(tmp_path):
    """scripts/compare_runs.py: mean ± s.e. per run at every frame, "–" where a run has no eval."""
    spec = importlib.util.spec_from_file_location(
        "compare_runs", REPO / "scripts" / "compare_runs.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cell = ["states", "walker", "stand", "random_init", 0]
    _write_run(
        tmp_path / "a",
        [cell + [s, f, r] for s, f, r in [(1, 0, 10), (2, 0, 20), (1, 10, 30), (2, 10, 50)]],
    )
    _write_run(
        tmp_path / "b",
        [cell + [s, 0, r] for s, r in [(1, 100), (2, 104)]]
        + [["states", "walker", "run", "random_init", 0, 1, 0, 5.0]],
    )  # a cell only b has
    # A label may hold "=" (the path is what follows the last one).
    md = mod.main(
        [f"E=1={tmp_path / 'a'}", f"E=16={tmp_path / 'b'}", "--out", str(tmp_path / "out")]
    )
    lines = md.read_text().splitlines()
    assert lines[0] == "| domain | task | method | frame | E=1 | E=16 |"
    assert lines[2:] == [
        "| walker | stand | random_init | 0 | 15 ± 5 | 102 ± 2 |",  # std(ddof=1)/sqrt(2)
        "| walker | stand | random_init | 10 | 40 ± 10 | – |",
    ]
    assert (tmp_path / "out" / "compare_walker.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="LABEL=RESULTS_DIR"):
        mod.parse_runs(["no-label"])
    # A label given twice is one run read from both folders (seed groups of one config): seeds 1-2 and 3.
    _write_run(tmp_path / "b3", [cell + [3, 0, 96.0]])
    runs = [f"E=1={tmp_path / 'a'}", f"E=16={tmp_path / 'b'}", f"E=16={tmp_path / 'b3'}"]
    lines = mod.main([*runs, "--out", str(tmp_path / "o2")]).read_text().splitlines()
    assert lines[0] == "| domain | task | method | frame | E=1 | E=16 |"
    # E=16: the mean of 100, 104 and 96, s.e. 4 / sqrt(3)
    assert lines[2] == "| walker | stand | random_init | 0 | 15 ± 5 | 100 ± 2 |"
