"""moma-eval: evaluation of a run or a bundle: the coverage set (100 omegas) and the paper's EUM set (the policy
conditioned on each of 50 omegas); prints eum, eu_cs, consistency, consistency_gap, hv, cardinality, sparsity. It
writes nothing into a bundle unless --record (or --record-reproduction); a plot only with --png."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from moma_ac.deploy import bundle
from moma_ac.core.device import cpu_capability
from moma_ac.util.errors import MomaError
from moma_ac.core.evaluation import PROTOCOLS, bundle_team_policy, evaluate_protocol, evaluation_record
from moma_ac.core.metrics import summary_line
from moma_ac.util.io import atomic_write_json, ensure_writable_dir
from moma_ac.util.plotting import plot_front
from moma_ac.core.training import actor_policy
from moma_ac.cli.common import run_cli
from moma_ac.util.cli_args import HelpFormatter, add_option
from moma_ac.core.runs import load_run_actor


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-eval", description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("target", metavar="RUN_OR_BUNDLE", help="run directory (moma-train --out) or bundle directory (moma-export --out)")
    p.add_argument("--protocol", choices=tuple(PROTOCOLS), default="report", help="report: the recorded figures "
                   "(100 + 50 equally spaced omegas, starts 10000+, 5 episodes), never a choice; select: for every "
                   "choice (other starts and omegas); heldout: the 50-omega grid's midpoints, fresh starts, 10 "
                   "episodes (docs/training.md, *Protocols*)")
    add_option(p, "--coverage-omegas", "--weights", dest="weights", type=int, default=None, metavar="N",
               help="omegas of the coverage set (default: the protocol's, 100)")
    add_option(p, "--eum-omegas", "--utility-weights", dest="utility_weights", type=int, default=None, metavar="N",
               help="omegas of the paper's EUM (default: the protocol's, 50)")
    p.add_argument("--episodes", type=int, default=None, help="deterministic episodes per omega (default: the "
                   "protocol's)")
    p.add_argument("--seed", type=int, default=None, help="episode e starts from reset(seed + e) (default: the "
                   "protocol's)")
    p.add_argument("--debiased", action="store_true", help="also eu_cs_debiased and consistency_debiased: each EUM "
                   "omega's front point chosen on the selection protocol's starts, valued on this protocol's (one "
                   "more coverage evaluation)")
    p.add_argument("--batch-size", type=int, default=0, help="episodes stepped together (0 = all)")
    p.add_argument("--png", default=None, help="write the Pareto-front plot here (no plot without it; --record writes "
                   "the bundle's own front.png); not inside a bundle without --record")
    p.add_argument("--json", default=None, help="write metrics and front as JSON here (not inside a bundle without "
                   "--record)")
    p.add_argument("--workers", type=int, default=1, help="processes to split the episodes over (bundles only)")
    p.add_argument("--record", action="store_true", help="bundles: write this evaluation into the bundle (manifest "
                   "metrics, metrics.json, front.png, per_omega.png, TRAINING.md's metrics paragraph); without it "
                   "moma-eval writes nothing into a bundle")
    p.add_argument("--record-reproduction", action="store_true", help="bundles: add this evaluation to the "
                   "bundle's metrics.json under reproductions.<CPU capability> (the figures this kind of CPU "
                   "reproduces exactly; the bundle's own metrics stay as recorded)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = default); results are bit-stable "
                   "for a fixed thread count")
    args = p.parse_args(argv)
    protocol = PROTOCOLS[args.protocol]
    for name, value in (("weights", protocol.weights), ("utility_weights", protocol.utility_weights),
                        ("episodes", protocol.episodes), ("seed", protocol.seed)):
        if getattr(args, name) is None:
            setattr(args, name, value)
    target = Path(args.target)
    check_outputs(target, args)  # before the evaluation: a refusal costs nothing and writes nothing
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    if (target / bundle.MANIFEST).is_file():
        agents = bundle.load_team(target)
        m = agents[0].manifest
        policy, task, objectives, title = bundle_team_policy(str(target)), m["task_id"], m["objectives"], f"bundle {target.name}"
    else:
        actor, spec, cfg, _ = load_run_actor(target)
        policy, task, objectives, title = actor_policy(actor), spec.task_id, spec.objectives, f"run {target.name}"
    for name in ("weights", "utility_weights", "episodes", "workers"):
        if getattr(args, name) <= 0:
            raise MomaError(f"--{name.replace('_', '-')} must be > 0")
    factory = None
    if args.workers > 1:
        if not (target / bundle.MANIFEST).is_file():
            raise MomaError("--workers > 1 evaluates bundles only (moma-export the run first)")
        import functools
        factory = functools.partial(bundle_team_policy, str(target))
    import dataclasses
    protocol = dataclasses.replace(protocol, seed=args.seed)
    cs = evaluate_protocol(policy, task, protocol, debiased=args.debiased, n_weights=args.weights,
                           n_utility_weights=args.utility_weights, episodes_per_weight=args.episodes,
                           batch_size=args.batch_size or None, workers=args.workers, policy_factory=factory)
    met = cs.metrics()
    print(f"{task}  {summary_line(met)}  ({args.protocol} protocol: {args.weights} + {args.utility_weights} omegas x "
          f"{args.episodes} episodes)")
    if args.record:
        record_bundle(target, task, objectives, met, cs, args)
    if args.record_reproduction:
        record_reproduction(target, met, args)
    if args.png:
        ensure_writable_dir(Path(args.png).parent)
        plot_front(cs.returns, cs.front, objectives, Path(args.png), title=f"{task} {title}")
        print(f"front plot: {args.png}")
    if args.json:
        ensure_writable_dir(Path(args.json).parent)
        atomic_write_json(args.json, {**met, "protocol": args.protocol, "task_id": task, **evaluation_record(cs)})
    return 0


def check_outputs(target: Path, args) -> None:
    """What this evaluation would write, refused before it runs where it is not asked for: --record and
    --record-reproduction only into a bundle (the latter at its recorded protocol); --png / --json not into a
    bundle without --record (a bundle's files are what it shipped with)."""
    is_bundle = (target / bundle.MANIFEST).is_file()
    if (args.record or args.record_reproduction) and not is_bundle:
        raise MomaError("--record and --record-reproduction write into a bundle (moma-export the run first)")
    if is_bundle and not args.record:
        for flag in ("png", "json"):
            path = getattr(args, flag)
            if path is not None and Path(path).resolve().is_relative_to(target.resolve()):
                raise MomaError(f"--{flag} {path!r} is inside the bundle {str(target)!r}: moma-eval writes into a bundle "
                                "only with --record; choose a path outside it")
    if args.record_reproduction:
        recorded = target / "metrics.json"
        if not recorded.is_file():
            raise MomaError(f"--record-reproduction: {str(recorded)!r} is missing (record the bundle's metrics first: "
                            "moma-eval BUNDLE --record)")
        protocol_of(json.loads(recorded.read_text()), args)


def protocol_of(recorded: dict, args) -> None:
    """MomaError unless this evaluation's protocol is the one `recorded` was measured at."""
    want = (recorded.get("eval_weights"), recorded.get("eval_utility_weights"), recorded.get("eval_episodes"))
    if (args.weights, args.utility_weights, args.episodes) != want:
        raise MomaError("--record-reproduction: use the recorded protocol (--weights, --utility-weights, --episodes "
                        f"{want[0]}, {want[1]}, {want[2]})")
    steps = recorded.get("eval_max_episode_steps", 1000)  # records before the field: moma-eval's 1000 steps
    if steps != 1000:
        raise MomaError(f"--record-reproduction: the recorded metrics were measured on episodes of {steps} steps, "
                        "moma-eval's are 1000 steps (record the bundle's own first: moma-eval BUNDLE --record)")
    if args.protocol != recorded.get("protocol", "report"):  # records before the field: the report protocol
        raise MomaError(f"--record-reproduction: use the recorded protocol (--protocol {recorded.get('protocol', 'report')})")


def record_bundle(target: Path, task: str, objectives, met: dict, cs, args) -> None:
    from moma_ac.studies.card import BUNDLE_PARAGRAPH, bundle_metrics_paragraph
    from moma_ac.util.io import atomic_write_text
    from moma_ac.core.runs import write_bundle_evaluation

    manifest = bundle.read_manifest(target)
    metrics = {**met, "protocol": args.protocol, "step": manifest.get("training", {}).get("steps"), "eval_weights": args.weights,
               "eval_utility_weights": args.utility_weights, "eval_episodes": args.episodes, "eval_max_episode_steps": 1000,
               "eval_threads": args.threads or None,
               "eval_cpu": cpu_capability()}
    record = evaluation_record(cs)
    bundle.record_metrics(target, metrics, record["front"])
    write_bundle_evaluation(target, task, objectives, metrics, record,
                            title=f"{task} {manifest['algorithm']} bundle, step {metrics['step']}")
    card = target / "TRAINING.md"
    if card.is_file():  # keep the card's training history; replace only its paragraph on the bundle's own metrics
        text = card.read_text()
        head = text.split(BUNDLE_PARAGRAPH)[0] if BUNDLE_PARAGRAPH in text else text.rstrip("\n") + "\n\n"
        atomic_write_text(card, head + bundle_metrics_paragraph(metrics) + "\n")
    print(f"recorded in {target}")


def record_reproduction(target: Path, met: dict, args) -> None:
    path = target / "metrics.json"
    recorded = json.loads(path.read_text())
    protocol_of(recorded, args)
    cpu = cpu_capability()
    recorded.setdefault("reproductions", {})[cpu] = {**met, "protocol": args.protocol, "eval_threads": args.threads or None}
    atomic_write_json(path, recorded)
    print(f"recorded in {path} as the reproduction on {cpu}")


def cli() -> None:
    run_cli("moma-eval", main)


if __name__ == "__main__":
    cli()
