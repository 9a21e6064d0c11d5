"""Tables and plots from results files: the URLB paper's tables beside ours, rliable aggregates.

    python scripts/report.py RESULTS_DIR [--out DIR] [--obs-type states] [--reps 50000]

Reads every `results.csv` under RESULTS_DIR (any subset of methods, tasks, seeds and budgets) and
writes to --out (default RESULTS_DIR/report_<obs_type>): report.md (every table, with the plots
linked), each table as .md and .csv, and the plots (learning curves per domain, aggregate bars,
score vs budget, performance profile). Cells we have no runs for, or the paper has no number for,
are shown as "—", never filled in.
"""

import argparse
import csv
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run as a script from a checkout without installing
from urlb_jax import evaluate as ev  # noqa: E402

PAPER_DIRS = (REPO / "reference", REPO.parent / "shared" / "reference")
AGG_NAMES = {"iqm": "IQM", "mean": "Mean", "median": "Median", "optimality_gap": "Optimality gap"}
CAT_ORDER = (*ev.CATEGORIES, "all", ev.BASELINE)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "results_dirs",
        type=Path,
        nargs="+",
        metavar="RESULTS_DIR",
        help="folders (or results.csv files) read together, e.g. one task's seed groups from several sessions",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="default RESULTS_DIR/report_<obs_type> (required for several)",
    )
    p.add_argument("--obs-type", default="states", choices=("states", "pixels"))
    p.add_argument("--reps", type=int, default=50_000, help="bootstrap resamples for the CIs")
    p.add_argument("--profile-reps", type=int, default=2000, help="resamples for the profile CIs")
    p.add_argument(
        "--paper",
        type=Path,
        default=None,
        help="the paper's CSV; default reference/paper_scores_<obs_type>.csv",
    )
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.out is None and len(args.results_dirs) > 1:
        p.error(
            f"pass --out: {len(args.results_dirs)} results folders were given, so there is no default"
        )
    return args


# ------------------------------------------------------------------------------------------------
# Small helpers
# ------------------------------------------------------------------------------------------------
def task_order(dt: tuple[str, str]):
    keys = list(ev.EXPERT_SCORES)
    return (keys.index(dt), "") if dt in keys else (len(keys), "_".join(dt))


def budget_label(pf: int) -> str:
    if pf == 0:
        return "scratch"
    return f"{pf // 1_000_000}M" if pf % 1_000_000 == 0 else f"{pf // 1000}k"


def md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        if not rows:
            return
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow(
                {
                    k: "" if v is None or (isinstance(v, float) and np.isnan(v)) else v
                    for k, v in r.items()
                }
            )


def ours_paper(mean, se, p_mean, p_se, digits: int) -> str:
    ours = ev.fmt_mean_se(mean, se, digits)
    return f"{ours} ({ev.fmt_mean_se(p_mean, p_se, digits)})"


def find_paper(args) -> Path | None:
    if args.paper is not None:
        return args.paper
    for d in PAPER_DIRS:
        f = d / f"paper_scores_{args.obs_type}.csv"
        if f.exists():
            return f
    return None


# ------------------------------------------------------------------------------------------------
# Tables
# ------------------------------------------------------------------------------------------------
def per_task_table(cells, ncells, paper):
    """Long CSV rows and a markdown block per pre-training budget (rows tasks, columns methods)."""
    norm = {tuple(c[list(ev.CELL_KEY)].tolist()): c for c in ncells} if ncells is not None else {}
    rows = []
    for c in cells:
        key = tuple(c[list(ev.CELL_KEY)].tolist())
        p = paper.get(key) if paper else None
        nc = norm.get(key)
        rows.append(
            dict(
                obs_type=key[0],
                pretrain_frames=key[1],
                domain=key[2],
                task=key[3],
                method=key[4],
                n_seeds=int(c["n"]),
                mean=float(c["mean"]),
                se=float(c["se"]),
                paper_mean=p[0] if p else None,
                paper_se=p[1] if p else None,
                normalized_mean=float(nc["mean"]) if nc is not None else None,
                normalized_se=float(nc["se"]) if nc is not None else None,
            )
        )
    by_key = {(r["pretrain_frames"], r["domain"], r["task"], r["method"]): r for r in rows}
    budgets = sorted({r["pretrain_frames"] for r in rows} - {0}) or [0]
    md = [
        "Raw episode return after fine-tuning, mean ± s.e. over seeds: **ours (paper)**. "
        "random_init (from scratch) is repeated in every block, as in the paper.\n"
    ]
    for pf in budgets:
        methods = sorted(
            {r["method"] for r in rows if r["pretrain_frames"] in (pf, 0)}, key=ev.method_order
        )
        tasks = sorted(
            {(r["domain"], r["task"]) for r in rows if r["pretrain_frames"] in (pf, 0)},
            key=task_order,
        )
        ns = [r["n_seeds"] for r in rows if r["pretrain_frames"] in (pf, 0)]
        title = "from scratch only" if pf == 0 else f"pre-trained {budget_label(pf)} frames"
        seeds = str(min(ns)) if min(ns) == max(ns) else f"{min(ns)}–{max(ns)}"
        md.append(f"\n**{title}** (seeds per cell: {seeds})\n\n")
        body = []
        for d, t in tasks:
            line = [f"{d} {t}"]
            for m in methods:
                r = by_key.get((0 if m == ev.BASELINE else pf, d, t, m))
                line.append(
                    "—"
                    if r is None
                    else ours_paper(r["mean"], r["se"], r["paper_mean"], r["paper_se"], 0)
                )
            body.append(line)
        md.append(md_table(["task", *methods], body))
    return rows, "".join(md)


def category_group(c):
    m, pf = str(c["method"]), int(c["pretrain_frames"])
    if m == ev.BASELINE:
        return (0, ev.BASELINE)
    cat = ev.category_of(m)
    return None if cat is None else (pf, cat)


def paper_style_tables(ncells, paper):
    """The paper's aggregates (mean ± s.e. of normalised per-task means): category/domain/budget."""
    out = {}

    def rows_of(aggs, names):
        return [
            dict(
                zip(names, a["key"], strict=True),
                n_cells=a["n_cells"],
                mean=a["mean"],
                se=a["se"],
                paper_mean=a["paper_mean"],
                paper_se=a["paper_se"],
            )
            for a in aggs
        ]

    def pivot(rows, row_keys, title_col):
        budgets = sorted({r["pretrain_frames"] for r in rows})
        index = {}
        for r in rows:
            index.setdefault(tuple(r[k] for k in row_keys), {})[r["pretrain_frames"]] = r
        keys = sorted(
            index,
            key=lambda k: tuple(
                (
                    CAT_ORDER.index(x)
                    if x in CAT_ORDER
                    else ev.DOMAINS.index(x)
                    if x in ev.DOMAINS
                    else 99
                )
                for x in k
            ),
        )
        body = [
            [" ".join(k)]
            + [
                "—"
                if (r := index[k].get(pf)) is None
                else ours_paper(r["mean"], r["se"], r["paper_mean"], r["paper_se"], 2)
                for pf in budgets
            ]
            for k in keys
        ]
        return md_table([title_col, *map(budget_label, budgets)], body)

    note = (
        "Expert-normalised score, mean over the (method, task) cells of each group; "
        "s.e. = sqrt(Σ se²)/n (seed uncertainty of the cells). **ours (paper)**; the paper's "
        "number is over exactly the same cells, '—' where it lacks one.\n\n"
    )
    aggs = ev.paper_aggregates(ncells, category_group, paper)
    rows = rows_of(aggs, ("pretrain_frames", "category"))
    out["aggregate_category"] = (rows, note + pivot(rows, ("category",), "category"))

    def domain_group(c):
        g = category_group(c)
        return None if g is None else (g[0], str(c["domain"]), g[1])

    def domain_all(c):
        m = str(c["method"])
        return (
            (0, str(c["domain"]), m)
            if m == ev.BASELINE
            else (int(c["pretrain_frames"]), str(c["domain"]), "all")
        )

    aggs = ev.paper_aggregates(ncells, domain_group, paper)
    aggs += [a for a in ev.paper_aggregates(ncells, domain_all, paper) if a["key"][2] == "all"]
    rows = rows_of(aggs, ("pretrain_frames", "domain", "category"))
    out["aggregate_domain"] = (
        rows,
        note + pivot(rows, ("domain", "category"), "domain / category"),
    )

    def budget_group(c):
        m = str(c["method"])
        return (0, ev.BASELINE) if m == ev.BASELINE else (int(c["pretrain_frames"]), "all")

    rows = rows_of(
        ev.paper_aggregates(ncells, budget_group, paper), ("pretrain_frames", "category")
    )
    out["aggregate_budget"] = (rows, note + pivot(rows, ("category",), "methods"))
    return out


def rliable_groups(nfinal):
    """(kind, name, pretrain_frames) -> normalised final rows: methods, categories pooled."""
    groups = {}
    for key in sorted(
        set(zip(nfinal["method"].tolist(), nfinal["pretrain_frames"].tolist(), strict=True)),
        key=lambda k: (ev.method_order(k[0]), k[1]),
    ):
        m, pf = key
        groups[("method", m, pf)] = nfinal[
            (nfinal["method"] == m) & (nfinal["pretrain_frames"] == pf)
        ]
    for cat, methods in ev.CATEGORIES.items():
        for pf in sorted(set(nfinal["pretrain_frames"].tolist()) - {0}):
            sel = np.isin(nfinal["method"], methods) & (nfinal["pretrain_frames"] == pf)
            if sel.any():
                groups[("category", cat, pf)] = nfinal[sel]
    return groups


def rliable_table(groups, reps, seed):
    rows, body, est_all = [], [], {}
    for (kind, name, pf), fin in groups.items():
        scores, tasks = ev.score_matrix(fin)
        est = ev.interval_estimates(scores, reps=reps, seed=seed)
        est_all[(kind, name, pf)] = est
        row = dict(kind=kind, name=name, pretrain_frames=pf, n_tasks=len(tasks), n_runs=len(fin))
        for k, (pt, lo, hi) in est.items():
            row.update({k: float(pt), f"{k}_lo": float(lo), f"{k}_hi": float(hi)})
        rows.append(row)
        label = name if kind == "method" else f"{name} (pooled)"
        body.append(
            [label, budget_label(pf), str(len(tasks)), str(len(fin))]
            + [ev.fmt_ci(*est[k]) for k in AGG_NAMES]
        )
    md = (
        "Expert-normalised final scores over runs × tasks, 95% percentile stratified-bootstrap "
        f"CIs ({reps} resamples, runs resampled within each task). Lower optimality gap is better. "
        "Groups over different task sets are not comparable.\n\n"
        + md_table(["method", "budget", "tasks", "runs", *AGG_NAMES.values()], body)
    )
    return rows, md, est_all


def improvement_table(nfinal, reps, seed):
    base = nfinal[nfinal["method"] == ev.BASELINE]
    rows, body = [], []
    if len(base) == 0:
        return rows, "No random_init runs: nothing to compare against.\n"
    base_tasks = set(zip(base["domain"].tolist(), base["task"].tolist(), strict=True))
    groups = rliable_groups(nfinal)
    for (kind, name, pf), fin in groups.items():
        if kind != "method" or name == ev.BASELINE:
            continue
        tasks = sorted(
            set(zip(fin["domain"].tolist(), fin["task"].tolist(), strict=True)) & base_tasks,
            key=task_order,
        )
        if not tasks:
            continue
        x, _ = ev.score_matrix(
            fin[[t in tasks for t in zip(fin["domain"], fin["task"], strict=True)]], tasks
        )
        y, _ = ev.score_matrix(
            base[[t in tasks for t in zip(base["domain"], base["task"], strict=True)]], tasks
        )
        pt, lo, hi = ev.probability_of_improvement(x, y, reps=reps, seed=seed)
        rows.append(
            dict(method=name, pretrain_frames=pf, n_tasks=len(tasks), p=pt, p_lo=lo, p_hi=hi)
        )
        body.append([name, budget_label(pf), str(len(tasks)), ev.fmt_ci(pt, lo, hi)])
    md = (
        "Probability of improvement P(X > random_init), averaged over the tasks both have, with a "
        "95% stratified-bootstrap CI (each method's runs resampled independently within each "
        "task).\n\n"
        + md_table(["method", "budget", "tasks", "P(X > random_init)"], body)
    )
    return rows, md


# ------------------------------------------------------------------------------------------------
# Plots
# ------------------------------------------------------------------------------------------------
def method_colors(methods):
    """Fixed colours: a method keeps its colour in every plot."""
    cmap = plt.get_cmap("tab10")
    others = sorted(set(methods) - set(ev.METHODS) - {ev.BASELINE})
    index = {m: i for i, m in enumerate((*ev.METHODS, *others))}
    return {m: ("black" if m == ev.BASELINE else cmap(index[m] % 10)) for m in methods}


def budget_colors(budgets):
    cmap = plt.get_cmap("viridis")
    return {pf: cmap(0.15 + 0.7 * i / max(1, len(budgets) - 1)) for i, pf in enumerate(budgets)}


def plot_curves(curves, out: Path, obs_type: str) -> list[Path]:
    """One figure per domain: rows tasks, columns budgets; random_init dashed in every column."""
    files = []
    colors = method_colors(set(curves["method"].tolist()))
    budgets = sorted(set(curves["pretrain_frames"].tolist()) - {0}) or [0]
    for domain in [d for d in ev.DOMAINS if d in curves["domain"]] + sorted(
        set(curves["domain"].tolist()) - set(ev.DOMAINS)
    ):
        cd = curves[curves["domain"] == domain]
        tasks = sorted({(domain, t) for t in cd["task"].tolist()}, key=task_order)
        fig, axes = plt.subplots(
            len(tasks),
            len(budgets),
            squeeze=False,
            sharex=True,
            figsize=(max(3.2 * len(budgets), 5.0), 2.4 * len(tasks)),  # wide enough for the title
        )
        for i, (_, task) in enumerate(tasks):
            for j, pf in enumerate(budgets):
                ax = axes[i, j]
                sel = (cd["task"] == task) & (
                    (cd["pretrain_frames"] == pf) | (cd["method"] == ev.BASELINE)
                )
                for m in sorted(set(cd["method"][sel].tolist()), key=ev.method_order):
                    c = cd[sel & (cd["method"] == m)]
                    c = c[np.argsort(c["frame"])]
                    se = np.nan_to_num(c["se"])
                    ax.plot(
                        c["frame"],
                        c["mean"],
                        color=colors[m],
                        label=m,
                        ls="--" if m == ev.BASELINE else "-",
                        lw=1.2,
                    )
                    ax.fill_between(
                        c["frame"], c["mean"] - se, c["mean"] + se, color=colors[m], alpha=0.2
                    )
                if i == 0:
                    ax.set_title(
                        f"pre-trained {budget_label(pf)}" if pf else "from scratch", fontsize=9
                    )
                if j == 0:
                    ax.set_ylabel(f"{task}\nreturn", fontsize=8)
                if i == len(tasks) - 1:
                    ax.set_xlabel("fine-tune frames", fontsize=8)
                ax.tick_params(labelsize=7)
        handles, labels = {}, {}
        for ax in axes.flat:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(lab, h)
        labels = sorted(handles, key=ev.method_order)
        fig.legend(
            [handles[k] for k in labels],
            labels,
            loc="lower center",
            ncol=min(len(labels), 6),
            fontsize=8,
            bbox_to_anchor=(0.5, 0.0),
        )
        fig.suptitle(
            f"{domain} ({obs_type}): fine-tuning curves, mean ± s.e. over seeds", fontsize=10
        )
        fig.tight_layout(rect=(0, 0.06, 1, 0.97))
        f = out / f"curves_{obs_type}_{domain}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


def _baseline_line(ax, value, label):
    if value is not None:
        ax.axhline(value, color="black", ls="--", lw=1, label=label)


def plot_aggregate_bars(cat_rows, est_all, out: Path) -> Path:
    """The paper's Figure 3 layout: categories on x, one bar per budget.

    Left: paper-style mean ± s.e. (crosses: the paper's number over the same cells). Right: IQM of
    the category's runs pooled, 95% bootstrap CIs. Dashed: random_init.
    """
    budgets = sorted({r["pretrain_frames"] for r in cat_rows} - {0})
    cats = [c for c in ev.CATEGORIES if any(r["category"] == c for r in cat_rows)]
    colors = budget_colors(budgets)
    base = next((r for r in cat_rows if r["category"] == ev.BASELINE), None)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    width = 0.8 / max(1, len(budgets))
    for j, pf in enumerate(budgets):
        xs = np.arange(len(cats)) + (j - (len(budgets) - 1) / 2) * width
        rows = [
            next((r for r in cat_rows if r["category"] == c and r["pretrain_frames"] == pf), None)
            for c in cats
        ]
        mean = [r["mean"] if r else np.nan for r in rows]
        se = [r["se"] if r else np.nan for r in rows]
        axes[0].bar(
            xs,
            mean,
            width,
            yerr=np.nan_to_num(se),
            color=colors[pf],
            capsize=2,
            label=budget_label(pf),
        )
        pm = [r["paper_mean"] if r and r["paper_mean"] is not None else np.nan for r in rows]
        axes[0].plot(xs, pm, "kx", ms=5, label="paper" if j == 0 else None)
        est = [est_all.get(("category", c, pf), {}).get("iqm") for c in cats]
        pt = np.array([e[0] if e else np.nan for e in est])
        err = np.array([[e[0] - e[1], e[2] - e[0]] if e else [0, 0] for e in est]).T
        axes[1].bar(xs, pt, width, yerr=err, color=colors[pf], capsize=2, label=budget_label(pf))
    _baseline_line(axes[0], base["mean"] if base else None, "random_init")
    b = est_all.get(("method", ev.BASELINE, 0))
    _baseline_line(axes[1], b["iqm"][0] if b else None, "random_init")
    for ax, title in zip(
        axes,
        ("mean ± s.e. (paper's aggregate)", "IQM, 95% bootstrap CI (runs pooled)"),
        strict=True,
    ):
        ax.set_xticks(np.arange(len(cats)), cats)
        ax.set_ylabel("expert-normalised score")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7, title="pre-training", title_fontsize=7)
    fig.tight_layout()
    f = out / "aggregate_bars.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


def plot_score_vs_budget(cat_rows, est_all, out: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    cmap = plt.get_cmap("tab10")
    base = next((r for r in cat_rows if r["category"] == ev.BASELINE), None)
    for i, cat in enumerate(ev.CATEGORIES):
        rows = sorted(
            (r for r in cat_rows if r["category"] == cat), key=lambda r: r["pretrain_frames"]
        )
        if not rows:
            continue
        x = [r["pretrain_frames"] for r in rows]
        m, s = np.array([r["mean"] for r in rows]), np.nan_to_num([r["se"] for r in rows])
        axes[0].errorbar(x, m, yerr=s, color=cmap(i), marker="o", capsize=2, label=cat)
        pm = [r["paper_mean"] if r["paper_mean"] is not None else np.nan for r in rows]
        axes[0].plot(x, pm, color=cmap(i), ls=":", marker="x", label=f"{cat} (paper)")
    _baseline_line(axes[0], base["mean"] if base else None, "random_init")
    methods = sorted(
        {k[1] for k in est_all if k[0] == "method" and k[1] != ev.BASELINE}, key=ev.method_order
    )
    colors = method_colors(methods)
    for m in methods:
        keys = sorted((k for k in est_all if k[:2] == ("method", m)), key=lambda k: k[2])
        x = [k[2] for k in keys]
        e = np.array([est_all[k]["iqm"] for k in keys])  # [B, 3]
        axes[1].plot(x, e[:, 0], marker="o", color=colors[m], label=m)
        axes[1].fill_between(x, e[:, 1], e[:, 2], color=colors[m], alpha=0.15)
    b = est_all.get(("method", ev.BASELINE, 0))
    _baseline_line(axes[1], b["iqm"][0] if b else None, "random_init")
    for ax, title in zip(
        axes, ("by category: mean ± s.e. (dotted: paper)", "by method: IQM, 95% CI"), strict=True
    ):
        ax.set_xscale("log")
        ax.set_xticks(ev.PRETRAIN_FRAMES, [budget_label(p) for p in ev.PRETRAIN_FRAMES])
        ax.minorticks_off()
        ax.set_xlabel("pre-training frames")
        ax.set_ylabel("expert-normalised score")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    f = out / "score_vs_budget.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


def plot_profiles(groups, out: Path, reps: int, seed: int) -> tuple[Path, list[dict]]:
    """Fraction of runs with normalised score > tau, one panel per budget, 95% bootstrap bands."""
    budgets = sorted({k[2] for k in groups} - {0}) or [0]
    top = max(1.0, max(float(np.max(g["score"])) for g in groups.values()))
    taus = np.linspace(0.0, 1.05 * top, 101)
    colors = method_colors({k[1] for k in groups if k[0] == "method"})
    fig, axes = plt.subplots(
        1, len(budgets), figsize=(3.6 * len(budgets), 3.2), squeeze=False, sharey=True
    )
    profiles = {}
    for key, fin in groups.items():
        if key[0] == "method":
            scores, _ = ev.score_matrix(fin)
            profiles[key] = ev.performance_profile(scores, taus, reps=reps, seed=seed)
    rows = []
    for j, pf in enumerate(budgets):
        ax = axes[0, j]
        for key, (p, ci) in profiles.items():
            if key[2] != pf and key[1] != ev.BASELINE:
                continue
            m = key[1]
            ax.plot(taus, p, color=colors[m], ls="--" if m == ev.BASELINE else "-", label=m)
            ax.fill_between(taus, ci[0], ci[1], color=colors[m], alpha=0.15)
        ax.set_title(f"pre-trained {budget_label(pf)}" if pf else "from scratch", fontsize=10)
        ax.set_xlabel("normalised score τ")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("fraction of runs with score > τ")
    for key, (p, ci) in profiles.items():
        rows += [
            dict(
                method=key[1],
                pretrain_frames=key[2],
                tau=float(t),
                fraction=float(a),
                lo=float(lo),
                hi=float(hi),
            )
            for t, a, lo, hi in zip(taus, p, ci[0], ci[1], strict=True)
        ]
    fig.tight_layout()
    f = out / "performance_profile.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f, rows


# ------------------------------------------------------------------------------------------------
def main(argv=None) -> str:
    args = parse_args(argv)
    t0 = time.time()
    out = args.out or args.results_dirs[0] / f"report_{args.obs_type}"
    out.mkdir(parents=True, exist_ok=True)
    where = ", ".join(f"`{d}`" for d in args.results_dirs)
    results = ev.load_results(args.results_dirs)
    results = results[results["obs_type"] == args.obs_type]
    if len(results) == 0:
        raise SystemExit(f"no {args.obs_type} rows under {where}")
    final = ev.final_scores(results)
    cells = ev.per_task(final)
    paper_path = find_paper(args)
    paper = ev.load_paper(paper_path) if paper_path and paper_path.exists() else None

    notes = []
    short = final[final["frame"] < 100_000]
    if len(short):
        notes.append(
            f"{len(short)} of {len(final)} runs have no eval at 100k fine-tune frames; "
            "their score is their last eval."
        )
    if paper is None:
        notes.append("The paper's table was not found (pass --paper): paper cells are '—'.")
    known = np.array(
        [(d, t) in ev.EXPERT_SCORES for d, t in zip(final["domain"], final["task"], strict=True)],
        dtype=bool,
    )
    if args.obs_type != "states":
        known[:] = False
        notes.append(
            "No expert scores exist for pixels (SPEC §7): normalised tables and plots are skipped."
        )
    elif not known.all():
        bad = sorted(
            {
                f"{d}_{t}"
                for d, t in zip(final["domain"][~known], final["task"][~known], strict=True)
            }
        )
        notes.append(f"No expert score for {', '.join(bad)}: left out of the normalised tables.")

    tables: dict[str, tuple[list[dict], str]] = {}
    nfinal = ev.normalize_final(final[known]) if known.any() else None
    ncells = ev.per_task(nfinal) if nfinal is not None else None
    rows, md = per_task_table(cells, ncells, paper)
    tables["per_task"] = (rows, md)
    plots = plot_curves(ev.learning_curves(results), out, args.obs_type)
    if nfinal is not None:
        tables.update(paper_style_tables(ncells, paper))
        groups = rliable_groups(nfinal)
        rows, md, est_all = rliable_table(groups, args.reps, args.seed)
        tables["rliable"] = (rows, md)
        tables["improvement"] = improvement_table(nfinal, args.reps, args.seed)
        cat_rows = tables["aggregate_category"][0]
        plots.append(plot_aggregate_bars(cat_rows, est_all, out))
        plots.append(plot_score_vs_budget(cat_rows, est_all, out))
        f, prof_rows = plot_profiles(groups, out, args.profile_reps, args.seed)
        plots.append(f)
        write_csv(out / "performance_profile.csv", prof_rows)

    titles = dict(
        per_task="Per-task scores",
        aggregate_category="Aggregate by category",
        aggregate_domain="Aggregate by domain",
        aggregate_budget="Aggregate by pre-training budget",
        rliable="IQM, mean, median, optimality gap",
        improvement="Probability of improvement",
    )
    n_runs = len(final)
    report = [
        f"# URLB report ({args.obs_type})\n\n",
        f"{n_runs} runs from {where}: methods "
        f"{', '.join(sorted(set(final['method'].tolist()), key=ev.method_order))}; "
        f"{len(set(zip(final['domain'].tolist(), final['task'].tolist(), strict=True)))} tasks. "
        "The score of a run is its eval at its last fine-tuning frame (normally 100k).\n\n",
    ]
    report += [f"- {n}\n" for n in notes]
    for name, (rows, md) in tables.items():
        write_csv(out / f"{name}.csv", rows)
        (out / f"{name}.md").write_text(f"## {titles[name]}\n\n{md}")
        report.append(f"\n## {titles[name]}\n\n{md}")
    report.append("\n## Plots\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in plots))
    text = "".join(report)
    (out / "report.md").write_text(text)
    print(text)
    print(f"wrote {out} in {time.time() - t0:.1f}s", file=sys.stderr)
    return text


if __name__ == "__main__":
    main()
