"""Outer-loop MA-TD3 baseline: a grid of fixed omegas, one scalar MA-TD3 (reward omega.r, centralised
critic) per omega, the step budget split across the grid. Its coverage set is the grid policies'
mean vector returns, under the same evaluation protocol and metrics as the other methods.

EUM (the utility of the policy conditioned on omega_i): the outer loop's policy for omega_i is the grid
member trained for the grid omega nearest to omega_i (what a user deploying it would run); EU_cs takes
the best member for each omega instead."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from moma_ac.core import metrics
from moma_ac.core.algos import make_config
from moma_ac.util.io import atomic_write_json, ensure_writable_dir
from moma_ac.util.errors import MomaError
from moma_ac.deploy.omega import equally_spaced
from moma_ac.util.run_lock import RunLock
from moma_ac.core.testbed import check_task_id
from moma_ac.core.tracking import tracker_for
from moma_ac.core.training import RunConfig, Trainer, write_metrics


def budgets(total_steps: int, grid_size: int) -> list[int]:
    """Split the step budget over the grid; the remainder goes to the first members."""
    base, extra = divmod(total_steps, grid_size)
    return [base + (1 if k < extra else 0) for k in range(grid_size)]


def conditioned_returns(grid: np.ndarray, points: list, utility_weights: np.ndarray) -> np.ndarray:
    """[U, d]: for each utility omega, the return of the member whose grid omega is nearest (first on ties)."""
    grid = np.asarray(grid)[: len(points)]
    nearest = np.linalg.norm(utility_weights[:, None, :] - grid[None, :, :], axis=-1).argmin(axis=1)
    return np.asarray(points, dtype=np.float64)[nearest]


def train_outer_loop(run: RunConfig, algo_config=None, grid_size: int = 5, resume: bool = False,
                     progress: bool = True) -> dict:
    if algo_config is not None and (algo_config.preference_alpha or algo_config.preference_uniform
                                    or algo_config.target_omegas > 1):
        raise MomaError("outer-td3 trains one fixed omega per grid point (--grid-size): --preference-alpha, "
                        "--preference-uniform and --target-omegas do not apply")
    out = ensure_writable_dir(run.out)
    with RunLock(out):  # its members claim their own omega_k directories
        return _train_members(run, out, algo_config, grid_size, resume, progress)


def _train_members(run: RunConfig, out: Path, algo_config, grid_size: int, resume: bool, progress: bool) -> dict:
    d = len(check_task_id(run.task).objectives)
    grid = equally_spaced(grid_size, d)
    u_weights = equally_spaced(run.utility_weights, d)
    algo_config = algo_config or make_config("moma-td3")
    config = {"run": dataclasses.asdict(run), "algo_config": algo_config.to_dict(), "grid": grid.tolist()}
    atomic_write_json(out / "config.json", config)
    # the outer loop's coverage set after each member (eval/*) in DIR, each member's training in DIR/omega_k
    tracker = tracker_for(run, check_task_id(run.task).objectives, config)
    points, rows, spent, wall = [], [], 0, 0.0
    for k, (w, steps) in enumerate(zip(grid, budgets(run.steps, grid_size))):
        sub = dataclasses.replace(run, algo="moma-td3", steps=steps, out=str(Path(run.out) / f"omega_{k}"),
                                  seed=run.seed * 1000 + k, eval_every_episodes=10 ** 9,
                                  tensorboard=str(Path(run.tensorboard) / f"omega_{k}") if run.tensorboard else "")
        # resume: a member's checkpoint from wherever a kill left it; one that never started starts
        trainer = Trainer(sub, algo_config, resume=resume, progress=progress, fixed_omega=w)
        row = trainer.train()
        spent += steps
        wall += trainer.state["wall_s"]  # the members' training time so far, as a Trainer's row counts it
        points.append(row["returns"][0])
        front = metrics.pareto_front(np.array(points))
        u_returns = conditioned_returns(grid, points, u_weights)
        rows.append({"step": spent, "episode": k + 1, **metrics.all_metrics(front, u_weights, u_returns), "wall_s": round(wall, 1),
                     "front": front.tolist(), "returns": points.copy(), "grid": grid[: k + 1].tolist(),
                     "utility_weights": u_weights.tolist(), "utility_returns": u_returns.tolist()})
        write_metrics(out, rows)
        if tracker:
            tracker.evaluation(rows[-1])
    if tracker:
        tracker.close()
    return rows[-1]
