"""moma-eval: coverage-set evaluation of a run or a bundle; prints EUM, HV, cardinality, sparsity."""
from __future__ import annotations

import argparse
from pathlib import Path

from .. import bundle
from ..errors import MomaError
from ..evaluation import EVAL_SEED, bundle_team_policy, evaluate
from ..io import atomic_write_json
from ..plotting import plot_front
from ..training import actor_policy
from .common import run_cli
from .export import load_run_actor


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-eval", description=__doc__,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("target", help="run directory (moma-train --out) or bundle directory (moma-export --out)")
    p.add_argument("--weights", type=int, default=100, help="equally spaced omegas")
    p.add_argument("--episodes", type=int, default=5, help="deterministic episodes per omega")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="episode e starts from reset(seed + e)")
    p.add_argument("--batch-size", type=int, default=0, help="episodes stepped together (0 = all)")
    p.add_argument("--png", default=None, help="Pareto-front plot (default: TARGET/front.png)")
    p.add_argument("--json", default=None, help="write metrics and front as JSON here")
    p.add_argument("--workers", type=int, default=1, help="processes to split the episodes over (bundles only)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = default); results are bit-stable "
                   "for a fixed thread count")
    args = p.parse_args(argv)
    target = Path(args.target)
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    if (target / bundle.MANIFEST).is_file():
        agents = bundle.load_team(target)
        m = agents[0].manifest
        policy, task, objectives, title = bundle.team_policy(agents), m["task_id"], m["objectives"], f"bundle {target.name}"
    else:
        actor, spec, cfg, _ = load_run_actor(target)
        policy, task, objectives, title = actor_policy(actor), spec.task_id, spec.objectives, f"run {target.name}"
    for name in ("weights", "episodes", "workers"):
        if getattr(args, name) <= 0:
            raise MomaError(f"--{name} must be > 0")
    factory = None
    if args.workers > 1:
        if not (target / bundle.MANIFEST).is_file():
            raise MomaError("--workers > 1 evaluates bundles only (moma-export the run first)")
        import functools
        factory = functools.partial(bundle_team_policy, str(target))
    cs = evaluate(policy, task, args.weights, args.episodes, seed=args.seed, batch_size=args.batch_size or None,
                  workers=args.workers, policy_factory=factory)
    met = cs.metrics()
    print(f"{task}  EUM={met['eum']:.2f}  HV={met['hv']:.4g}  cardinality={met['cardinality']}  "
          f"sparsity={met['sparsity']:.4g}  ({args.weights} omegas x {args.episodes} episodes)")
    png = Path(args.png) if args.png else target / "front.png"
    plot_front(cs.returns, cs.front, objectives, png, title=f"{task} {title}")
    print(f"front plot: {png}")
    if args.json:
        atomic_write_json(args.json, {**met, "task_id": task, "front": cs.front.tolist(), "returns": cs.returns.tolist()})
    return 0


def cli() -> None:
    run_cli("moma-eval", main)


if __name__ == "__main__":
    cli()
