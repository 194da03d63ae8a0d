"""Tables and plots of a sweep directory in the paper's form: mean (std) per config, two-sided Welch
t-tests (MOMA-TD3 vs each other method within a decomposition; each method across agent counts of one
robot), learning curves of EUM and HV (mean +- std over seeds), overlaid Pareto fronts."""
from __future__ import annotations

import csv
import io
import itertools
import json
from pathlib import Path

import numpy as np

from . import metrics
from .errors import MomaError
from .io import atomic_write_text, ensure_writable_dir
from .plotting import pyplot, save

METRICS = metrics.NAMES
HEADERS = {k: k for k in METRICS} | {"eum": "eum (the paper's EUM)"}  # the names as stored in metrics.csv
REFERENCE_ALGO = "moma-td3"


def welch(a, b) -> dict[str, float]:
    """Two-sided Welch t-test (unequal variances): t, p and the Welch-Satterthwaite degrees of freedom."""
    from scipy import stats

    import warnings

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    with warnings.catch_warnings():  # identical samples (e.g. cardinality 1 everywhere): p is nan, say so in the table
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.ttest_ind(a, b, equal_var=False)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)) if va + vb > 0 else float("nan")
    return {"t": float(res.statistic), "p": float(res.pvalue), "df": float(df)}


def load_runs(root: str | Path) -> list[dict]:
    """Every run directory ROOT/<task>/<algo>/seed_<k> with metrics rows."""
    runs = []
    for mfile in sorted(Path(root).glob("*/*/seed_*/metrics.json")):
        rows = json.loads(mfile.read_text())
        if rows:
            seed_dir = mfile.parent
            runs.append({"task": seed_dir.parent.parent.name, "algo": seed_dir.parent.name,
                         "seed": int(seed_dir.name.split("_")[1]), "rows": rows, "done": (seed_dir / "done.json").is_file()})
    if not runs:
        raise MomaError(f"no runs with metrics under {str(root)!r} (expected <task>/<algo>/seed_<k>/metrics.json)")
    return runs


def final(run: dict, key: str) -> float:
    """A metric of a run's last evaluation (nan where the run was recorded before the metric existed)."""
    return run["rows"][-1].get(key, float("nan"))


def fmt(mean: float, std: float, key: str) -> str:
    if key in ("hv", "sparsity"):
        return f"{mean:.3g} ({std:.3g})"
    return f"{mean:.3f} ({std:.3f})" if key == "consistency" else f"{mean:.2f} ({std:.2f})"


def group(runs):
    out: dict[tuple[str, str], list[dict]] = {}
    for r in runs:
        out.setdefault((r["task"], r["algo"]), []).append(r)
    return out


def summary_rows(runs) -> list[dict]:
    rows = []
    for (task, algo), rs in sorted(group(runs).items()):
        finals = {k: [final(r, k) for r in rs] for k in METRICS}
        row = {"task": task, "algo": algo, "seeds": len(rs), "steps": min(r["rows"][-1]["step"] for r in rs)}
        for k in METRICS:
            row[f"{k}_mean"], row[f"{k}_std"] = float(np.mean(finals[k])), float(np.std(finals[k], ddof=1)) if len(rs) > 1 else 0.0
        rows.append(row)
    return rows


def welch_rows(runs) -> list[dict]:
    g = group(runs)
    finals = {key: {k: [final(r, k) for r in rs] for k in METRICS} for key, rs in g.items()}
    rows = []
    tasks = sorted({t for t, _ in g})
    for task in tasks:  # MOMA-TD3 vs each other method within a decomposition
        if (task, REFERENCE_ALGO) not in finals:
            continue
        for algo in sorted(a for t, a in g if t == task and a != REFERENCE_ALGO):
            for k in METRICS:
                rows.append({"comparison": "method", "task": task, "a": REFERENCE_ALGO, "b": algo, "metric": k,
                             **welch(finals[(task, REFERENCE_ALGO)][k], finals[(task, algo)][k])})
    robots = {}
    for task in tasks:
        robots.setdefault(task.split("-")[0], []).append(task)
    for robot, ts in robots.items():  # each method across agent counts of one robot
        for t1, t2 in itertools.combinations(sorted(ts), 2):
            for algo in sorted({a for t, a in g if t == t1} & {a for t, a in g if t == t2}):
                for k in METRICS:
                    rows.append({"comparison": "agents", "task": f"{t1} vs {t2}", "a": t1, "b": t2, "algo": algo,
                                 "metric": k, **welch(finals[(t1, algo)][k], finals[(t2, algo)][k])})
    return rows


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    keys = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def markdown(summary: list[dict], tests: list[dict]) -> str:
    names = " | ".join(HEADERS[k] for k in METRICS)
    rule = "|---" * len(METRICS) + "|"
    lines = ["# Sweep report", "", "## Final metrics, mean (std) over seeds", "",
             f"| task | algo | seeds | steps | {names} |", "|---|---|---|---" + rule]
    for r in summary:
        cells = [fmt(r[f"{k}_mean"], r[f"{k}_std"], k) for k in METRICS]
        lines.append(f"| {r['task']} | {r['algo']} | {r['seeds']} | {r['steps']} | " + " | ".join(cells) + " |")
    lines += ["", "## Two-sided Welch t-tests (p-values)", "", f"| comparison | task | a | b | {names} |",
              "|---|---|---|---" + rule]
    by = {}
    for t in tests:
        by.setdefault((t["comparison"], t["task"], t["a"], t["b"] if t["comparison"] == "method" else t["algo"]), {})[t["metric"]] = t["p"]
    for (comp, task, a, b), ps in by.items():
        lines.append(f"| {comp} | {task} | {a} | {b} | " + " | ".join(f"{ps.get(k, float('nan')):.3g}" for k in METRICS) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(runs, out: Path) -> list[Path]:
    plt = pyplot()
    paths = []
    for task in sorted({r["task"] for r in runs}):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
        for algo in sorted({r["algo"] for r in runs if r["task"] == task}):
            rs = [r for r in runs if r["task"] == task and r["algo"] == algo]
            steps = sorted(set.intersection(*[{row["step"] for row in r["rows"]} for r in rs]))
            if not steps:
                continue
            for ax, key in zip(axes, ("eum", "hv")):
                vals = np.array([[next(row[key] for row in r["rows"] if row["step"] == s) for s in steps] for r in rs])
                m, sd = vals.mean(0), vals.std(0)
                ax.plot(steps, m, marker="o", ms=3, label=f"{algo} ({len(rs)} seeds)")
                ax.fill_between(steps, m - sd, m + sd, alpha=0.2)
        for ax, key in zip(axes, ("EUM", "HV")):
            ax.set_xlabel("environment steps")
            ax.set_ylabel(key)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(task)
        paths.append(save(fig, out / f"curves_{task}.png"))
    return paths


def plot_fronts(runs, out: Path) -> list[Path]:
    plt = pyplot()
    paths = []
    for task in sorted({r["task"] for r in runs}):
        fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
        for algo in sorted({r["algo"] for r in runs if r["task"] == task}):
            pts = np.array([p for r in runs if r["task"] == task and r["algo"] == algo for p in r["rows"][-1]["front"]])
            front = metrics.pareto_front(pts)
            front = front[np.argsort(front[:, 0])]
            ax.plot(front[:, 0], front[:, 1], "o-", ms=4, label=f"{algo} ({len(front)} points, all seeds)")
        ax.set_xlabel("objective 1")
        ax.set_ylabel("objective 2")
        ax.set_title(f"{task}: final Pareto fronts")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(save(fig, out / f"fronts_{task}.png"))
    return paths


def write_report(root: str | Path, out: str | Path | None = None) -> dict:
    runs = load_runs(root)
    out = ensure_writable_dir(out or Path(root) / "report")
    summary, tests = summary_rows(runs), welch_rows(runs)
    atomic_write_text(out / "summary.csv", to_csv(summary))
    atomic_write_text(out / "welch.csv", to_csv(tests) if tests else "comparison\n")
    atomic_write_text(out / "report.md", markdown(summary, tests))
    pngs = plot_curves(runs, out) + plot_fronts(runs, out)
    return {"summary": summary, "welch": tests, "pngs": pngs, "dir": out}
