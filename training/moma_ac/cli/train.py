"""moma-train: train MOMA-TD3 / MOMA-DDPG (or the IND MO-TD3 / outer-loop MA-TD3 baselines) on a MOMA-MuJoCo task."""
from __future__ import annotations

import argparse
import dataclasses

from moma_ac.core.algos import ALGOS, OUTER_LOOP, check_algo, make_config
from moma_ac.studies.outer_loop import train_outer_loop
from moma_ac.core.metrics import summary_line
from moma_ac.core.training import RunConfig, Trainer
from moma_ac.cli.common import add_dataclass_flags, algo_overrides, run_cli


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="moma-train", description=__doc__)
    add_dataclass_flags(p, RunConfig)
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--grid-size", type=int, default=5, help="outer-td3: number of fixed omegas (budget split)")
    hp = p.add_argument_group("algorithm hyperparameters (defaults: TD3 canon; DDPG: 1 critic, policy_frequency 1)")
    add_dataclass_flags(hp, ALGOS["moma-td3"][1], defaults_none=True)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    run_fields = {f.name for f in dataclasses.fields(RunConfig)}
    run = RunConfig(**{k: v for k, v in vars(args).items() if k in run_fields})
    _, algo_cls = check_algo(run.algo)
    overrides = algo_overrides(args, algo_cls)
    config = make_config("moma-td3" if run.algo == OUTER_LOOP else run.algo, **overrides)
    if run.algo == OUTER_LOOP:
        row = train_outer_loop(run, config, args.grid_size, resume=args.resume, progress=not args.no_progress)
    else:
        row = Trainer(run, config, resume=args.resume, progress=not args.no_progress).train()
    if row:
        print(f"final step={row['step']} {summary_line(row)}  ({run.out})")
    return 0


def cli() -> None:
    run_cli("moma-train", main)


if __name__ == "__main__":
    cli()
