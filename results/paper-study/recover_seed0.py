"""One-off (session 10): rebuild the seed-0 run records that were measured but never committed.

Sessions 7-9 collected finished runs into results/paper-study/runs/, but `.gitignore` held `runs/`, which also
matched that folder, so only the report derived from them (summary.csv, report.md, figures) reached git. What is
recoverable, exactly as measured: each run's final metrics (summary.csv of commit df846c7, one seed per method),
and for moma-td3 and moma-ddpg the 100k-300k rows with fronts (results/paper-study/partial/). Lost: the 400k
rows, the final fronts and returns, the utility-error samples. Each rebuilt run's done.json says so
("recovered"), and the report marks it. Run from the repository root: python results/paper-study/recover_seed0.py
"""
import csv
import json
import shutil
import subprocess
from pathlib import Path

SOURCE = "df846c7"
KEEP = Path("results/paper-study/runs/HalfCheetah-2x3")
PARTIAL = Path("results/paper-study/partial")
WALL_H = {"moma-td3": 3.09, "moma-ddpg": 3.31, "outer-td3": 1.82}  # STATUS.md of session 9 (outer: members' sum)
METRICS = ("eum", "eu_cs", "consistency", "hv", "cardinality", "sparsity")

summary = subprocess.run(["git", "show", f"{SOURCE}:results/paper-study/summary.csv"], check=True,
                         capture_output=True, text=True).stdout
for row in csv.DictReader(summary.splitlines()):
    algo, steps = row["algo"], int(row["steps"])
    dest = KEEP / algo / "seed_0"
    dest.mkdir(parents=True, exist_ok=True)
    rows = []
    partial = PARTIAL / f"{algo}-seed_0"
    if partial.is_dir():
        rows = json.loads((partial / "metrics.json").read_text())
        shutil.copy(partial / "config.json", dest / "config.json")
    last = {"step": steps, "episode": steps // 1000, **{k: float(row[f"{k}_mean"]) for k in METRICS},
            "wall_s": WALL_H[algo] * 3600}
    last["cardinality"] = int(last["cardinality"])
    rows.append(last)
    (dest / "metrics.json").write_text(json.dumps(rows))
    keys = ["step", "episode", *METRICS, "wall_s"]
    with open(dest / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (dest / "done.json").write_text(json.dumps({
        **{k: last[k] for k in ("step", *METRICS)},
        "recovered": f"final row from {SOURCE}:results/paper-study/summary.csv"
                     + (f"; 100k-300k rows from {partial}" if partial.is_dir() else "")
                     + ("; lost: 400k row" if partial.is_dir() else "; lost: the rows before it")
                     + ", final front and returns, utility-error samples"}, indent=1))
    print(dest, len(rows), "rows")
