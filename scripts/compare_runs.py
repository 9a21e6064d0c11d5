"""Learning curves of several runs of the same tasks side by side: which config learns faster?

    python scripts/compare_runs.py "E=16, URLB rule=runs/urlb16_walker" "E=16, default=runs/scores_walker" \
        --out docs/runs/compare_walker

Each argument is LABEL=RESULTS_DIR (any folder holding results.csv files, or one CSV; the path is what
follows the last "=", so a label may hold "="); a label given twice reads its folders together, e.g. one
config's seed groups run on different days. Writes
`compare.md` (mean ± s.e. over seeds at every frame, one column per run; a run that has no eval at a frame
shows "–") and `compare_<domain>.png` (one panel per task, one line per run). Only the from-scratch /
method cells the runs share are compared: rows are (domain, task, method, pretrain_frames).
"""

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run as a script from a checkout without installing
from urlb_jax import evaluate as ev  # noqa: E402

ROW_KEY = ("domain", "task", "method", "pretrain_frames")


def parse_runs(specs: list[str]) -> list[tuple[str, list[Path]]]:
    """[(label, its folders)] in the order the labels first appear; a label given twice gets both folders."""
    runs: dict[str, list[Path]] = {}
    for spec in specs:
        label, sep, path = spec.rpartition("=")
        if not sep or not label or not path:
            raise SystemExit(f"expected LABEL=RESULTS_DIR, got {spec!r}")
        runs.setdefault(label, []).append(Path(path))
    return list(runs.items())


def curves_by_label(runs: list[tuple[str, list[Path]]]) -> dict[str, dict[tuple, dict[int, tuple]]]:
    """label -> (domain, task, method, pretrain_frames) -> frame -> (mean, se, n)."""
    out = {}
    for label, paths in runs:
        table = {}
        for r in ev.learning_curves(ev.load_results(paths)):
            key = tuple(r[k].item() for k in ROW_KEY)
            table.setdefault(key, {})[int(r["frame"])] = (
                float(r["mean"]),
                float(r["se"]),
                int(r["n"]),
            )
        out[label] = table
    return out


def shared_rows(curves: dict) -> list[tuple]:
    """The (domain, task, method, pretrain_frames) rows every run has, in URLB's task order."""
    common = set.intersection(*(set(t) for t in curves.values()))
    if not common:
        raise SystemExit("the runs share no (domain, task, method, pretrain_frames) cell")
    return sorted(common, key=lambda k: (ev.DOMAINS.index(k[0]) if k[0] in ev.DOMAINS else 99, k))


def cell(stats: tuple | None) -> str:
    if stats is None:
        return "–"
    mean, se, n = stats
    return f"{mean:.0f} ± {se:.0f}" if n > 1 else f"{mean:.0f}"


def markdown(curves: dict, rows: list[tuple]) -> str:
    labels = list(curves)
    lines = [
        "| domain | task | method | frame | " + " | ".join(labels) + " |",
        "|---" * (4 + len(labels)) + "|",
    ]
    for key in rows:
        frames = sorted(set().union(*(curves[lab][key] for lab in labels)))
        for f in frames:
            cells = [cell(curves[lab][key].get(f)) for lab in labels]
            lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(curves: dict, rows: list[tuple], out: Path) -> list[Path]:
    files = []
    for domain in dict.fromkeys(k[0] for k in rows):
        drows = [k for k in rows if k[0] == domain]
        fig, axes = plt.subplots(1, len(drows), squeeze=False, figsize=(3.4 * len(drows), 3.0))
        for ax, key in zip(axes[0], drows, strict=True):
            for label, table in curves.items():
                frames = sorted(table[key])
                mean = np.array([table[key][f][0] for f in frames])
                se = np.nan_to_num(np.array([table[key][f][1] for f in frames]))
                (line,) = ax.plot(frames, mean, lw=1.2, label=label)
                ax.fill_between(frames, mean - se, mean + se, color=line.get_color(), alpha=0.2)
            ax.set_title(f"{key[1]} ({key[2]})", fontsize=9)
            ax.set_xlabel("fine-tune frames", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, 0].set_ylabel("eval return, mean ± s.e.", fontsize=8)
        axes[0, 0].legend(fontsize=7)
        fig.tight_layout()
        f = out / f"compare_{domain}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


def main(argv=None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="LABEL=RESULTS_DIR, two or more")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    runs = parse_runs(args.runs)
    if len(runs) < 2:
        raise SystemExit("give two or more LABEL=RESULTS_DIR runs to compare")
    curves = curves_by_label(runs)
    rows = shared_rows(curves)
    args.out.mkdir(parents=True, exist_ok=True)
    md = args.out / "compare.md"
    md.write_text(markdown(curves, rows))
    for f in plot(curves, rows, args.out):
        print(f"wrote {f}")
    print(f"wrote {md}")
    return md


if __name__ == "__main__":
    main()
