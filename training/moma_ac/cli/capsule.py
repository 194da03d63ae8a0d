"""moma-capsule: pack the checkpoints of unfinished runs into resume capsules small enough to commit
(actions and seeds instead of the replay buffer), and unpack them into run directories `--resume` continues."""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from moma_ac.studies import capsule
from moma_ac.util.errors import MomaError
from moma_ac.util.run_lock import RunInUse


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-capsule", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    pk = sub.add_parser("pack", help="capsule of every unfinished run's checkpoint under RUNS, at the same path under CAPSULES")
    pk.add_argument("runs", type=Path, help="directory of run directories (a sweep's --out); each unfinished run is packed")
    pk.add_argument("capsules", type=Path, help="where the capsules go (one directory per run, the same relative paths)")
    pk.add_argument("--no-verify", action="store_true", help="skip replaying each capsule after packing it")
    up = sub.add_parser("unpack", help="recreate under RUNS the run of every capsule under CAPSULES that RUNS lacks")
    up.add_argument("capsules", type=Path, help="capsules written by moma-capsule pack")
    up.add_argument("runs", type=Path, help="directory to rebuild the runs in (resume each with moma-train --resume)")
    up.add_argument("--allow-inexact", action="store_true",
                    help="where the replay differs from the packed buffer (another machine's MuJoCo), resume on the "
                         "replayed transitions anyway, recorded in the run's state as inexact_resumes")
    args = p.parse_args(argv)
    source = args.runs if args.command == "pack" else args.capsules
    if not source.is_dir():
        raise MomaError(f"{str(source)!r} is not a directory")
    if args.command == "pack":
        runs = capsule.checkpoints_under(args.runs)
        for run_dir in runs:
            rel = run_dir.relative_to(args.runs)
            m = capsule.pack(run_dir, args.capsules / rel, verify=not args.no_verify)
            size = sum(f.stat().st_size for f in (args.capsules / rel).iterdir())
            print(f"packed {rel}: step {m['step']}, {m['episodes']} episodes, {size / 1e6:.1f} MB"
                  f"{'' if args.no_verify else ', replay verified'}")
        for cap in capsule.capsules_under(args.capsules):  # a run that has finished since: its capsule is done
            rel = cap.relative_to(args.capsules)
            if (args.runs / rel / "checkpoint").is_dir() and args.runs / rel not in runs:
                shutil.rmtree(cap)
                print(f"removed the capsule of {rel}: the run has finished")
        print(f"{len(runs)} unfinished run(s) under {args.runs}")
    else:
        caps = capsule.capsules_under(args.capsules)
        for cap in caps:
            rel = cap.relative_to(args.capsules)
            label = cap.name if rel == Path(".") else rel
            if capsule.has_checkpoint(args.runs / rel):
                print(f"kept {label}: {args.runs / rel} already has a checkpoint")
                continue
            try:
                differing = capsule.unpack(cap, args.runs / rel, allow_inexact=args.allow_inexact)
            except RunInUse as e:  # a trainer started it from scratch meanwhile: that run is kept
                print(f"kept {label}: {e}")
                continue
            how = f"inexactly: fields {', '.join(differing)} differ" if differing else "bit for bit"
            print(f"unpacked {label} into {args.runs / rel}, {how} (resume it with --resume)")
        print(f"{len(caps)} capsule(s) under {args.capsules}")
    return 0


def cli() -> None:
    from moma_ac.cli.common import run_cli
    run_cli("moma-capsule", main)


if __name__ == "__main__":
    cli()
