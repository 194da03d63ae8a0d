"""moma-sweep: every (task, algo, seed) as a Ray task (1 CPU each); finished runs are skipped on rerun."""
from __future__ import annotations

import argparse
import dataclasses

from moma_ac.core.algos import ALGOS, OUTER_LOOP, check_algo, make_config
from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json, ensure_writable_dir
from moma_ac.core.metrics import summary_line
from moma_ac.studies.sweep import IN_USE, REFUSED, describe, jobs_for, run_sweep
from moma_ac.core.testbed import check_task_id
from moma_ac.core.training import RunConfig
from moma_ac.cli.common import add_dataclass_flags, algo_overrides, run_cli


RUN_FLAGS_SET_BY_THE_SWEEP = ("task", "algo", "seed", "out")  # one per run: from --tasks, --algos, --seeds, --out


def build_parser() -> argparse.ArgumentParser:
    """Every moma-train option (same names, same defaults), applied to every run the sweep launches."""
    p = argparse.ArgumentParser(prog="moma-sweep", description=__doc__)
    p.add_argument("--tasks", required=True, help="comma-separated task ids")
    p.add_argument("--algos", required=True, help="comma-separated: moma-td3, moma-ddpg, ind-td3, outer-td3")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    p.add_argument("--out", default="runs/sweep", help="sweep directory (one sub-directory per run)")
    p.add_argument("--name", default=None, help="method name of the run directories <task>/<name>/seed_<k> "
                   "(default: the algorithm; one algorithm only): tells two configurations of one algorithm apart")
    p.add_argument("--address", default=None, help="existing Ray cluster (default: start a local one)")
    p.add_argument("--cpus", type=int, default=None, help="CPUs of the local Ray, i.e. runs at a time (default: all)")
    p.add_argument("--grid-size", type=int, default=5, help="outer-td3: fixed omegas in the grid")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    run = p.add_argument_group("run options (moma-train's; --threads 0 means 1 here: one CPU per Ray task)")
    add_dataclass_flags(run, RunConfig, skip=RUN_FLAGS_SET_BY_THE_SWEEP)
    hp = p.add_argument_group("algorithm hyperparameters (moma-train's; defaults: TD3 canon; DDPG: 1 critic, "
                              "policy_frequency 1)")
    add_dataclass_flags(hp, ALGOS["moma-td3"][1], defaults_none=True)
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    tasks, algos = a.tasks.split(","), a.algos.split(",")
    for t in tasks:
        check_task_id(t)
    for al in algos:
        check_algo(al)
    if a.seeds <= 0 or a.steps <= 0 or a.grid_size <= 0:
        raise MomaError("--seeds, --steps and --grid-size must be > 0")
    if a.name is not None and (len(algos) != 1 or not a.name or "/" in a.name):
        raise MomaError("--name names one algorithm's runs: give one --algos and a name without '/'")
    run_fields = {f.name for f in dataclasses.fields(RunConfig)} - set(RUN_FLAGS_SET_BY_THE_SWEEP) - {"steps"}
    run_options = {k: getattr(a, k) for k in sorted(run_fields)}
    run_options["threads"] = run_options["threads"] or 1
    algo_options = algo_overrides(a, ALGOS["moma-td3"][1])
    for al in algos:  # a bad option fails here, once, not in every Ray task
        RunConfig(task=tasks[0], algo=al, steps=a.steps, **run_options)
        make_config("moma-td3" if al == OUTER_LOOP else al, **algo_options)
    ensure_writable_dir(a.out)
    jobs = jobs_for(a.out, tasks, algos, a.seeds, a.steps, run_options=run_options, algo_options=algo_options,
                    grid_size=a.grid_size, name=a.name)
    atomic_write_json(f"{a.out}/sweep{'-' + a.name if a.name else ''}.json", describe(jobs))
    results = run_sweep(jobs, address=a.address, num_cpus=a.cpus, progress=not a.no_progress)
    finished = [r for r in results if IN_USE not in r and REFUSED not in r]
    for r in finished:
        print(f"{r['task']:18s} {r.get('method', r['algo']):10s} seed {r['seed']}: {summary_line(r)}")
    print(f"{len(finished)} runs in {a.out}; tables and plots: moma-report {a.out}")
    not_run = ["left to the other process, not run: " + "; ".join(r[IN_USE] for r in results if IN_USE in r)] \
        if any(IN_USE in r for r in results) else []
    not_run += [f"refused: {r[REFUSED]}" for r in results if REFUSED in r]
    if not_run:
        raise MomaError("; ".join(not_run))
    return 0


def cli() -> None:
    run_cli("moma-sweep", main)


if __name__ == "__main__":
    cli()
