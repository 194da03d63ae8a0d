"""moma-sweep: every (task, algo, seed) as a Ray task (1 CPU each); finished runs are skipped on rerun."""
from __future__ import annotations

import argparse

from ..algos import check_algo
from ..errors import MomaError
from ..io import atomic_write_json, ensure_writable_dir
from ..sweep import describe, jobs_for, run_sweep
from ..testbed import check_task_id
from .common import run_cli


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-sweep", description=__doc__)
    p.add_argument("--tasks", required=True, help="comma-separated task ids")
    p.add_argument("--algos", required=True, help="comma-separated: moma-td3, moma-ddpg, ind-td3, outer-td3")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--out", default="runs/sweep", help="sweep directory (one sub-directory per run)")
    p.add_argument("--address", default=None, help="existing Ray cluster (default: start a local one)")
    p.add_argument("--cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--eval-every-episodes", type=int, default=100)
    p.add_argument("--eval-weights", type=int, default=100)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--max-episode-steps", type=int, default=1000)
    p.add_argument("--learning-starts", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--hidden", type=int, nargs="+", default=None)
    p.add_argument("--grid-size", type=int, default=5, help="outer-td3: fixed omegas in the grid")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    tasks, algos = a.tasks.split(","), a.algos.split(",")
    for t in tasks:
        check_task_id(t)
    for al in algos:
        check_algo(al)
    if a.seeds <= 0 or a.steps <= 0 or a.grid_size <= 0:
        raise MomaError("--seeds, --steps and --grid-size must be > 0")
    ensure_writable_dir(a.out)
    algo_options = {k: (tuple(v) if isinstance(v, list) else v) for k, v in
                    (("learning_starts", a.learning_starts), ("batch_size", a.batch_size), ("hidden", a.hidden)) if v is not None}
    run_options = {"eval_every_episodes": a.eval_every_episodes, "eval_weights": a.eval_weights,
                   "eval_episodes": a.eval_episodes, "max_episode_steps": a.max_episode_steps}
    jobs = jobs_for(a.out, tasks, algos, a.seeds, a.steps, run_options=run_options, algo_options=algo_options,
                    grid_size=a.grid_size)
    atomic_write_json(f"{a.out}/sweep.json", describe(jobs))
    results = run_sweep(jobs, address=a.address, num_cpus=a.cpus, progress=not a.no_progress)
    for r in results:
        print(f"{r['task']:18s} {r['algo']:10s} seed {r['seed']}: EUM {r['eum']:.2f}  HV {r['hv']:.4g}  "
              f"cardinality {r['cardinality']}  sparsity {r['sparsity']:.4g}")
    print(f"{len(results)} runs in {a.out}; tables and plots: moma-report {a.out}")
    return 0


def cli() -> None:
    run_cli("moma-sweep", main)


if __name__ == "__main__":
    cli()
