"""moma-report SWEEP_DIR: Markdown/CSV tables (mean (std) beside the paper's rows, Welch t-tests, rliable IQM and
probability of improvement, a verdict per paper claim), learning curves with 95% bands, fronts."""
from __future__ import annotations

import argparse

from moma_ac.studies.report import write_report
from moma_ac.studies.statistics import BOOTSTRAP_REPS
from moma_ac.cli.common import run_cli


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-report", description=__doc__)
    p.add_argument("sweep_dir", help="sweep directory: <task>/<algo>/seed_<k>/metrics.json (moma-sweep --out)")
    p.add_argument("--out", default=None, help="default: SWEEP_DIR/report")
    p.add_argument("--bootstrap-reps", type=int, default=BOOTSTRAP_REPS,
                   help=f"rliable's stratified-bootstrap resamples for the IQM and P(a > b) intervals (default "
                        f"{BOOTSTRAP_REPS}; rliable's own default is 50000)")
    a = p.parse_args(argv)
    if a.bootstrap_reps < 1:
        p.error(f"--bootstrap-reps must be >= 1, got {a.bootstrap_reps}")
    rep = write_report(a.sweep_dir, a.out, a.bootstrap_reps)
    print((rep["dir"] / "report.md").read_text())
    print(f"written: {rep['dir']}/report.md, summary.csv, welch.csv, claims.csv and {len(rep['pngs'])} PNGs")
    return 0


def cli() -> None:
    run_cli("moma-report", main)


if __name__ == "__main__":
    cli()
