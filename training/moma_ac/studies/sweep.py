"""Multi-seed sweeps on Ray: every (task, algo, seed) is one Ray task with 1 CPU, on a local Ray started
here or on an existing cluster (`address`). One directory per run: ROOT/<task>/<algo>/seed_<k>. A finished
run has done.json and is skipped; an interrupted one resumes from its checkpoint."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from moma_ac.core.algos import OUTER_LOOP, make_config
from moma_ac.util.io import atomic_write_json
from moma_ac.core.metrics import NAMES, derived_metrics
from moma_ac.util.errors import MomaError
from moma_ac.util.run_lock import RunInUse, RunLock
from moma_ac.util import stop

IN_USE = "in_use"  # a run_job result: the run is claimed by another process; the message
REFUSED = "refused"  # a run_job result: the run cannot go on (a damaged checkpoint...); the one-line reason
STOP_GRACE_S = 300.0  # an interrupted sweep waits this long for its runs to write their checkpoints


@dataclass(frozen=True)
class Job:
    task: str
    algo: str
    seed: int
    steps: int
    out: str
    run_options: dict = field(default_factory=dict)  # RunConfig fields (eval settings, episode length, threads)
    algo_options: dict = field(default_factory=dict)  # hyperparameter overrides
    grid_size: int = 5
    method: str = ""  # the run directory's method name (default: algo)


def job_dir(root: str | Path, task: str, algo: str, seed: int) -> Path:
    return Path(root) / task / algo / f"seed_{seed}"


def run_job(job: Job) -> dict:
    """Train one run to completion (or resume it) and return its final metrics. Runs in a Ray worker."""
    done = Path(job.out) / "done.json"
    if done.is_file():
        return json.loads(done.read_text())
    Path(job.out).mkdir(parents=True, exist_ok=True)
    try:
        lock = RunLock(job.out).acquire()  # held to done.json: the overestimation study and summary included
    except RunInUse as e:  # another sweep or moma-train has it: left to that one, and said at the end
        return {IN_USE: str(e)}
    try:
        if done.is_file():  # finished by another process between the check above and this claim
            return json.loads(done.read_text())
        try:
            summary = _train(job)
        except MomaError as e:  # this run only: the sweep's other runs go on, and it names this one at the end
            return {REFUSED: f"{job.out}: {e}"}
        atomic_write_json(done, summary)
        return summary
    finally:
        lock.release()


def _train(job: Job) -> dict:
    import torch

    from moma_ac.core.device import on_cpu
    from moma_ac.studies.outer_loop import train_outer_loop
    from moma_ac.studies.overestimation import PAPER_HYPOTHESIS, study
    from moma_ac.core.training import RunConfig, Trainer

    options = {"threads": 1, **job.run_options}  # one CPU per Ray task unless told otherwise
    if options.get("tensorboard"):  # one event-file dir per run, named like its run directory
        options["tensorboard"] = str(job_dir(options["tensorboard"], job.task, job.method or job.algo, job.seed))
    run = RunConfig(task=job.task, algo=job.algo, steps=job.steps, seed=job.seed, out=job.out, **options)
    torch.set_num_threads(run.threads)
    algo_name = "moma-td3" if job.algo == OUTER_LOOP else job.algo
    config = make_config(algo_name, **job.algo_options)
    if job.algo == OUTER_LOOP:
        row = train_outer_loop(run, config, job.grid_size, resume=True, progress=False)
    else:
        trainer = Trainer(run, config, resume=True, progress=False)  # from wherever a kill left its checkpoint
        row = trainer.train()
        if job.algo in PAPER_HYPOTHESIS:  # the paper's utility-overestimation study of every centralised-critic run
            a = trainer.algo
            res = study(on_cpu(a.actor), on_cpu(a.critics), job.task, gamma=a.cfg.gamma, max_episode_steps=run.max_episode_steps,
                        algo=job.algo)
            atomic_write_json(Path(job.out) / "overestimation.json", res)
    return {"task": job.task, "algo": job.algo, "method": job.method or job.algo, "seed": job.seed, "steps": job.steps,
            **{k: derived_metrics(row)[k] for k in NAMES}}


def jobs_for(root, tasks, algos, seeds: int, steps: int, name: str | None = None, **kw) -> list[Job]:
    """One job per (task, algo, seed), seed-major (seed 0 of every method first, so the first runs to finish
    already compare every method); `name` replaces the algorithm in the run directories (one algorithm)."""
    return [Job(t, a, s, steps, str(job_dir(root, t, name or a, s)), method=name or a, **kw)
            for s in range(seeds) for t in tasks for a in algos]


def steps_done(job: Job) -> int:
    """Environment steps the job's run has made: job.steps once done; else, over its Trainer directories (one, or
    the outer loop's members), each one's progress file or last checkpoint, whichever is further."""
    from moma_ac.core.training import PROGRESS_FILE

    root = Path(job.out)
    if (root / "done.json").is_file():
        return job.steps
    total = 0
    for config in root.rglob("config.json"):
        d, step = config.parent, 0
        for record in (d / PROGRESS_FILE, d / "checkpoint" / "state.json"):
            try:
                step = max(step, int(json.loads(record.read_text())["step"]))
            except (OSError, ValueError, KeyError, TypeError):  # absent, or being replaced right now
                pass
        total += step
    return min(total, job.steps)


def identified(job: Job, record: dict) -> dict:
    """A run's final record with its job's task, algo, method and seed where it lacks them (a done.json rebuilt
    from a summary table holds only the metrics: results/paper-study/recover_seed0.py)."""
    return {"task": job.task, "algo": job.algo, "method": job.method or job.algo, "seed": job.seed, **record}


def run_sweep(jobs: list[Job], address: str | None = None, num_cpus: int | None = None, progress: bool = True) -> list[dict]:
    """Run `jobs` as Ray tasks; finished runs are read back without Ray work. A run another process is writing
    is left to it: its record is {IN_USE: why} (with its identity), and the others go on."""
    import ray
    from tqdm import tqdm

    results = {j.out: identified(j, json.loads((Path(j.out) / "done.json").read_text())) for j in jobs
               if (Path(j.out) / "done.json").is_file()}
    todo = [j for j in jobs if j.out not in results]
    if todo:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        stop.install()  # ray.init's SIGTERM handler exits at once (code 15): SIGTERM is SIGINT here too
        try:
            remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
            futures = {remote.remote(j): j for j in todo}
            # in environment steps over all runs (a run takes hours): the ETA means something; runs done beside it
            bar = tqdm(total=sum(j.steps for j in jobs), disable=not progress, unit="step", unit_scale=True,
                       dynamic_ncols=True)
            last = ""
            while futures:
                ready, _ = ray.wait(list(futures), num_returns=1, timeout=10.0)
                for f in ready:
                    j = futures.pop(f)
                    results[j.out] = identified(j, ray.get(f))
                    if IN_USE not in results[j.out] and REFUSED not in results[j.out]:
                        last = f"; last: {j.task} {j.method or j.algo} seed {j.seed} eum {results[j.out]['eum']:.0f}"
                if progress:
                    bar.n = sum(steps_done(j) for j in jobs)
                    bar.set_postfix_str(f"runs {len(results)}/{len(jobs)} done{last}")
            bar.close()
        except KeyboardInterrupt:
            _stop_runs(list(futures))
            raise
        finally:
            ray.shutdown()
    return [results[j.out] for j in jobs]


def _stop_runs(futures: list, grace_s: float = STOP_GRACE_S) -> None:
    """Each run still training writes its checkpoint and stops: a Ray cancel raises KeyboardInterrupt in its
    worker through the worker's SIGINT handler, which is the trainer's GracefulStop there. Waits for them (a
    second SIGINT / SIGTERM stops waiting at once: the runs keep their last checkpoints)."""
    import sys

    import ray

    if not futures:
        return
    print(f"stopping: each of {len(futures)} running run(s) finishes its episode and writes its checkpoint "
          "(send the signal again to stop at once)", file=sys.stderr, flush=True)
    for f in futures:
        ray.cancel(f, force=False)
    ray.wait(futures, num_returns=len(futures), timeout=grace_s)


def describe(jobs: list[Job]) -> dict:
    return {"jobs": [dataclasses.asdict(j) for j in jobs]}
