"""Tables and plots of a sweep directory in the paper's form: mean (std) per config next to the paper's row,
two-sided Welch t-tests (MOMA-TD3 vs each other method within a decomposition; each method across agent
counts of one robot), rliable IQM and probability of improvement, a verdict per claim of the paper,
learning curves of EUM and HV (mean and 95% band over seeds), every seed's front per method."""
from __future__ import annotations

import csv
import io
import itertools
import json
from pathlib import Path

import numpy as np

from moma_ac.core import metrics
from moma_ac.core.testbed import TASKS
from moma_ac.studies import paper, statistics
from moma_ac.util.errors import MomaError
from moma_ac.studies.overestimation import HYPOTHESIS_WORDS, PAPER_HYPOTHESIS, summarise
from moma_ac.util.io import atomic_write_text, ensure_writable_dir
from moma_ac.util.plotting import axis_label, draw_hv_reference, pyplot, save

METRICS = metrics.NAMES
HEADERS = {k: k for k in METRICS} | {"eum": "eum (the paper's EUM)"}  # the names as stored in metrics.csv
REFERENCE_ALGO = "moma-td3"


welch = statistics.welch  # the paper's test; kept importable from here
ALPHA = 0.05


def load_runs(root: str | Path) -> list[dict]:
    """Every run directory ROOT/<task>/<algo>/seed_<k> with metrics rows."""
    runs = []
    for mfile in sorted(Path(root).glob("*/*/seed_*/metrics.json")):
        rows = json.loads(mfile.read_text())
        if rows:
            seed_dir = mfile.parent
            over = seed_dir / "overestimation.json"
            runs.append({"task": seed_dir.parent.parent.name, "algo": seed_dir.parent.name,
                         "seed": int(seed_dir.name.split("_")[1]), "rows": rows, "done": (seed_dir / "done.json").is_file(),
                         "recovered": _recovered(seed_dir),
                         "overestimation": json.loads(over.read_text()) if over.is_file() else None})
    if not runs:
        raise MomaError(f"no runs with metrics under {str(root)!r} (expected <task>/<algo>/seed_<k>/metrics.json)")
    return runs


def _recovered(seed_dir: Path) -> str | None:
    """What a rebuilt run record says it holds (done.json "recovered"), None for a run written by training."""
    done = seed_dir / "done.json"
    return json.loads(done.read_text()).get("recovered") if done.is_file() else None


def final(run: dict, key: str) -> float:
    """A metric of a run's last evaluation (nan where the run was recorded before the metric existed);
    consistency and consistency_gap from its eum and eu_cs (metrics.derived_metrics: also for older records)."""
    return metrics.derived_metrics(run["rows"][-1]).get(key, float("nan"))


def fmt(mean: float, std: float, key: str) -> str:
    if key in ("hv", "sparsity"):
        return f"{mean:.3g} ({std:.3g})"
    return f"{mean:.3f} ({std:.3f})" if key == "consistency" else f"{mean:.2f} ({std:.2f})"  # nan: eu_cs <= 0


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
            if min(len(g[(task, REFERENCE_ALGO)]), len(g[(task, algo)])) < 2:
                continue  # a t-test needs two seeds on each side
            for k in METRICS:
                rows.append({"comparison": "method", "task": task, "a": REFERENCE_ALGO, "b": algo, "metric": k,
                             **welch(finals[(task, REFERENCE_ALGO)][k], finals[(task, algo)][k])})
    robots = {}
    for task in tasks:
        robots.setdefault(task.split("-")[0], []).append(task)
    for robot, ts in robots.items():  # each method across agent counts of one robot
        for t1, t2 in itertools.combinations(sorted(ts), 2):
            for algo in sorted({a for t, a in g if t == t1} & {a for t, a in g if t == t2}):
                if min(len(g[(t1, algo)]), len(g[(t2, algo)])) < 2:
                    continue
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


def finals_by_method(runs, task: str) -> dict[str, dict[str, list[float]]]:
    return {algo: {k: [final(r, k) for r in rs] for k in METRICS} for (t, algo), rs in group(runs).items() if t == task}


def claim_rows(runs, bootstrap_reps: int = statistics.BOOTSTRAP_REPS) -> list[dict]:
    """Each of the paper's comparison claims (MOMA-TD3 > X on EUM / HV) where both methods have >= 2 seeds:
    Welch two-sided p over the seeds' final values, Hedges' g, and (only where both sides have
    statistics.MIN_SEEDS_FOR_INTERVALS seeds) rliable IQM of both with 95% intervals and P(a > b).
    Verdict: 'holds' = higher mean and p < ALPHA; 'not significant' = higher mean, p >= ALPHA; 'does not hold'
    = lower or equal mean."""
    rows = []
    nan = float("nan")
    for task in sorted({r["task"] for r in runs}):
        finals = finals_by_method(runs, task)
        for a, b, k in paper.COMPARISON_CLAIMS:
            if a not in finals or b not in finals or min(len(finals[a][k]), len(finals[b][k])) < 2:
                continue
            xa, xb = finals[a][k], finals[b][k]
            w = welch(xa, xb)
            intervals = min(len(xa), len(xb)) >= statistics.MIN_SEEDS_FOR_INTERVALS
            if intervals:
                est = statistics.iqm({a: xa, b: xb}, reps=bootstrap_reps)
                poi = statistics.probability_of_improvement(xa, xb, reps=bootstrap_reps)
            else:  # too few seeds to resample: no interval rather than a degenerate one
                est = {m: {"iqm": nan, "low": nan, "high": nan} for m in (a, b)}
                poi = {"p_improve": nan, "low": nan, "high": nan}
            higher = np.mean(xa) > np.mean(xb)
            verdict = ("holds" if w["p"] < ALPHA else "not significant") if higher else "does not hold"
            rows.append({"task": task, "claim": f"{a} > {b} on {k}", "a": a, "b": b, "metric": k, "seeds_a": len(xa),
                         "seeds_b": len(xb), "mean_a": float(np.mean(xa)), "mean_b": float(np.mean(xb)),
                         "welch_t": w["t"], "welch_p": w["p"], "hedges_g": statistics.hedges_g(xa, xb),
                         "iqm_a": est[a]["iqm"], "iqm_a_low": est[a]["low"], "iqm_a_high": est[a]["high"],
                         "iqm_b": est[b]["iqm"], "iqm_b_low": est[b]["low"], "iqm_b_high": est[b]["high"],
                         "p_improve": poi["p_improve"], "p_improve_low": poi["low"], "p_improve_high": poi["high"],
                         "verdict": verdict})
    return rows


def utility_error_rows(runs, bootstrap_reps: int = statistics.BOOTSTRAP_REPS) -> list[dict]:
    """The paper's utility-error claims (MOMA-TD3 conservative, MOMA-DDPG optimistic), tested over seeds: each
    seed's mean error is one sample (its 100 errors share one critic and one policy, so they are not
    independent); one-sided one-sample t-test of the seed means in the paper's direction, a bootstrap-over-seeds
    95% interval of their mean, and how many seeds' own (within-seed) tests agree. The pooled within-seed
    test is kept, labelled as such (`within_seed_p`), for comparison with earlier reports; the verdict is the
    seed-level test's. A named variant (moma-sweep --name, e.g. moma-td3-shipped) is tested in its training
    algorithm's direction."""
    rows = []
    for (task, algo), rs in sorted(group(runs).items()):
        studies = [r["overestimation"] for r in rs if r.get("overestimation")]
        if not studies:  # no samples, no claim
            continue
        base = algo if algo in PAPER_HYPOTHESIS else studies[0].get("algo")
        if base not in PAPER_HYPOTHESIS:
            continue
        seed_means = [float(np.mean(st["errors"])) for st in studies]
        over_seeds = statistics.one_sample_over_seeds(seed_means, PAPER_HYPOTHESIS[base], reps=bootstrap_reps)
        pooled = summarise([e for st in studies for e in st["errors"]], base)
        agree = sum(summarise(st["errors"], base)["p_paper"] < ALPHA for st in studies)
        p = over_seeds["p"]
        verdict = ("holds" if p < ALPHA else "does not hold") if np.isfinite(p) else "too few seeds"
        rows.append({"task": task, "algo": algo, "claim": f"{algo}: utility error {HYPOTHESIS_WORDS[PAPER_HYPOTHESIS[base]]}",
                     "seeds": len(studies), "mean": over_seeds["mean"], "std_over_seeds": over_seeds["std"],
                     "ci_low": over_seeds["low"], "ci_high": over_seeds["high"], "p_over_seeds": p,
                     "n_within_seed": pooled["n"], "within_seed_std": pooled["std"],
                     "within_seed_p": pooled["p_paper"], "seeds_agreeing": agree, "verdict": verdict})
    return rows


def _paper_cells(task: str, algo: str) -> list[str] | None:
    ref = paper.PAPER_ROWS.get(task, {}).get(algo)
    return None if ref is None else [fmt(*ref[k], k) if k in ref else "—" for k in METRICS]


def markdown(summary: list[dict], tests: list[dict], claims: list[dict] | None = None,
             errors: list[dict] | None = None, bootstrap_reps: int = statistics.BOOTSTRAP_REPS) -> str:
    names = " | ".join(HEADERS[k] for k in METRICS)
    rule = "|---" * len(METRICS) + "|"
    lines = ["# Sweep report", "", "## Final metrics, mean (std) over seeds", "",
             f"Rows marked *paper* are the paper's published mean (std) over its {paper.PAPER_SEEDS} seeds at 500k steps "
             "(it reports no EU_cs or consistency). consistency = eum / eu_cs where eu_cs > 0 (nan otherwise: a ratio "
             "over a negative eu_cs grows as the policy gets worse); consistency_gap = eu_cs - eum for any sign.", "",
             f"| task | algo | seeds | steps | {names} |", "|---|---|---|---" + rule]
    for r in summary:
        cells = [fmt(r[f"{k}_mean"], r[f"{k}_std"], k) for k in METRICS]
        lines.append(f"| {r['task']} | {r['algo']} | {r['seeds']} | {r['steps']} | " + " | ".join(cells) + " |")
        if (ref := _paper_cells(r["task"], r["algo"])) is not None:
            lines.append(f"| {r['task']} | *paper: {paper.METHOD_NAMES[r['algo']]}* | {paper.PAPER_SEEDS} | 500000 | "
                         + " | ".join(ref) + " |")
    lines += ["", "## Two-sided Welch t-tests (p-values)", "", f"| comparison | task | a | b | {names} |",
              "|---|---|---|---" + rule]
    by = {}
    for t in tests:
        by.setdefault((t["comparison"], t["task"], t["a"], t["b"] if t["comparison"] == "method" else t["algo"]), {})[t["metric"]] = t["p"]
    for (comp, task, a, b), ps in by.items():
        lines.append(f"| {comp} | {task} | {a} | {b} | " + " | ".join(f"{ps.get(k, float('nan')):.3g}" for k in METRICS) + " |")
    if claims:
        lines += ["", "## The paper's claims on this task", "",
                  f"Verdict: *holds* = higher mean and two-sided Welch p < {ALPHA}; *not significant* = higher mean, "
                  f"p >= {ALPHA}; *does not hold* = lower mean. Effect size: Hedges' g. IQM [95% CI] and P(a > b) "
                  f"[95% CI]: rliable, stratified bootstrap ({bootstrap_reps} reps), shown only where both sides have "
                  f">= {statistics.MIN_SEEDS_FOR_INTERVALS} seeds (fewer give degenerate intervals); the seeds "
                  "column gives each side's count.", "",
                  "| task | claim | seeds | mean a | mean b | Welch p | Hedges' g | IQM a [95% CI] | IQM b [95% CI] | "
                  "P(a > b) [95% CI] | verdict |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        g = lambda x: f"{x:.4g}"
        for c in claims:
            few = not np.isfinite(c["p_improve"])
            iqm = lambda m: (f"— ({c['seeds_' + m]} seeds)" if few else
                             f"{g(c['iqm_' + m])} [{g(c['iqm_' + m + '_low'])}, {g(c['iqm_' + m + '_high'])}]")
            poi = "—" if few else f"{c['p_improve']:.2f} [{c['p_improve_low']:.2f}, {c['p_improve_high']:.2f}]"
            lines.append(f"| {c['task']} | {c['claim']} | {c['seeds_a']} vs {c['seeds_b']} | {g(c['mean_a'])} | "
                         f"{g(c['mean_b'])} | {c['welch_p']:.3g} | {c['hedges_g']:.2f} | {iqm('a')} | {iqm('b')} | "
                         f"{poi} | **{c['verdict']}** |")
    if errors:
        lines += ["", "## Utility error (critic's scalarised estimate minus realised discounted utility)", "",
                  "Tested over seeds: each seed's mean error is one sample; one-sided one-sample t-test of the seed "
                  "means in the paper's direction, 95% bootstrap-over-seeds interval of their mean. *Within seed*: "
                  "the pooled test of all seeds' samples as if independent (they are not: a seed's samples share its "
                  "critic), shown for comparison only, and the seeds whose own within-seed test has p < 0.05.", "",
                  "| task | claim | seeds | mean of seed means [95% CI] | std over seeds | p over seeds | "
                  "within seed: n, p | seeds with p < 0.05 | verdict |", "|---|---|---|---|---|---|---|---|---|"]
        for e in errors:
            lines.append(f"| {e['task']} | {e['claim']} | {e['seeds']} | {e['mean']:.2f} [{e['ci_low']:.2f}, "
                         f"{e['ci_high']:.2f}] | {e['std_over_seeds']:.2f} | {e['p_over_seeds']:.3g} | "
                         f"{e['n_within_seed']}, {e['within_seed_p']:.3g} | {e['seeds_agreeing']} | **{e['verdict']}** |")
    return "\n".join(lines) + "\n"


CURVE_METRICS = {"eum": "EUM (the paper's)", "hv": "hypervolume"}


def plot_curves(runs, out: Path) -> list[Path]:
    """One figure per task and metric, every method on it: mean over seeds and its 95% t band."""
    plt = pyplot()
    paths = []
    for task in sorted({r["task"] for r in runs}):
        for key, label in CURVE_METRICS.items():
            fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
            for algo in sorted({r["algo"] for r in runs if r["task"] == task}):
                rs = [r for r in runs if r["task"] == task and r["algo"] == algo]
                steps = sorted(set.intersection(*[{row["step"] for row in r["rows"]} for r in rs]))
                if not steps:
                    continue
                vals = np.array([[next(row[key] for row in r["rows"] if row["step"] == s) for s in steps] for r in rs])
                m, half = statistics.mean_band(vals)
                ax.plot(steps, m, marker="o", ms=3, label=f"{algo} ({len(rs)} seeds)")
                ax.fill_between(steps, m - half, m + half, alpha=0.2)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label)
            ax.set_title(f"{task}: {label}, mean and 95% CI over seeds")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            paths.append(save(fig, out / f"curves_{task}_{key}.png"))
    return paths


def _front_figure(plt, title: str, point_sets, ms: int, fontsize: int, path: Path, objectives=None) -> Path:
    """One figure: the Pareto front of each (points, label(n_points)) pair, sorted along objective 1, with the
    HV reference point the report's HV figures use."""
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    for pts, label in point_sets:
        front = metrics.pareto_front(pts)
        front = front[np.argsort(front[:, 0])]
        ax.plot(front[:, 0], front[:, 1], "o-", ms=ms, label=label(len(front)))
    draw_hv_reference(ax, metrics.HV_REFERENCE)
    names = objectives or ("objective 1", "objective 2")
    ax.set_xlabel(axis_label(names[0]))
    ax.set_ylabel(axis_label(names[1]))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=fontsize)
    return save(fig, path)


def plot_fronts(runs, out: Path) -> list[Path]:
    """Per task: each method's front of all seeds together; per method: every seed's own final front."""
    plt = pyplot()
    paths = []
    runs = [r for r in runs if "front" in r["rows"][-1]]  # a recovered record may have lost its final front
    for task in sorted({r["task"] for r in runs}):
        algos = sorted({r["algo"] for r in runs if r["task"] == task})
        overall = [(np.array([p for r in runs if r["task"] == task and r["algo"] == algo for p in r["rows"][-1]["front"]]),
                    lambda n, algo=algo: f"{algo} ({n} points, all seeds)") for algo in algos]
        objectives = TASKS[task].objectives if task in TASKS else None
        paths.append(_front_figure(plt, f"{task}: final Pareto fronts", overall, 4, 8, out / f"fronts_{task}.png",
                                   objectives))
        for algo in algos:
            seeds = [(np.array(r["rows"][-1]["front"]),
                      lambda n, r=r: f"seed {r['seed']} ({n} points, step {r['rows'][-1]['step']})")
                     for r in sorted((r for r in runs if r["task"] == task and r["algo"] == algo), key=lambda r: r["seed"])]
            paths.append(_front_figure(plt, f"{task}, {algo}: final front of every seed", seeds, 3, 7,
                                       out / f"fronts_{task}_{algo}.png", objectives))
    return paths


def write_report(root: str | Path, out: str | Path | None = None,
                 bootstrap_reps: int = statistics.BOOTSTRAP_REPS) -> dict:
    """summary.csv, welch.csv, claims.csv and report.md (+ curves and fronts) of a sweep directory. Where some
    records were recovered (rebuilt without front and returns), every table is given twice, with and without
    them (the `records` column of the CSVs: 'all' or 'without recovered')."""
    runs = load_runs(root)
    out = ensure_writable_dir(out or Path(root) / "report")
    summary, tests = summary_rows(runs), welch_rows(runs)
    claims, errors = claim_rows(runs, bootstrap_reps), utility_error_rows(runs, bootstrap_reps)
    recovered = [r for r in runs if r["recovered"]]
    text = markdown(summary, tests, claims, errors, bootstrap_reps)
    tagged = lambda rows, records: [{"records": records, **r} for r in rows]
    summary_csv, tests_csv, claims_csv = tagged(summary, "all"), tagged(tests, "all"), tagged(claims + errors, "all")
    if recovered:
        kept = [r for r in runs if not r["recovered"]]
        summary2, tests2, claims2, errors2 = (summary_rows(kept), welch_rows(kept), claim_rows(kept, bootstrap_reps),
                                               utility_error_rows(kept, bootstrap_reps))
        summary_csv += tagged(summary2, "without recovered")
        tests_csv += tagged(tests2, "without recovered")
        claims_csv += tagged(claims2 + errors2, "without recovered")
        listed = "\n".join(f"- {r['task']} {r['algo']} seed {r['seed']}: {r['recovered']}" for r in recovered)
        text += ("\n## Recovered run records\n\nRebuilt from committed results after their own files were lost "
                 "(final metrics exact; no final front or returns, so they are missing from the front figures and "
                 "cannot be checked):\n\n" + listed + "\n\n# Without the recovered records\n\nEvery table above, "
                 "computed again without those records (their reruns replace them once they finish):\n\n"
                 + markdown(summary2, tests2, claims2, errors2, bootstrap_reps).split("\n", 1)[1].replace("\n## ", "\n### "))
    atomic_write_text(out / "summary.csv", to_csv(summary_csv))
    atomic_write_text(out / "welch.csv", to_csv(tests_csv) if tests_csv else "comparison\n")
    atomic_write_text(out / "claims.csv", to_csv(claims_csv) if claims_csv else "claim\n")
    atomic_write_text(out / "report.md", text)
    pngs = plot_curves(runs, out) + plot_fronts(runs, out)
    return {"summary": summary, "welch": tests, "claims": claims, "utility_errors": errors, "pngs": pngs, "dir": out}
