"""moma-urdf: the URDF of a task's robot, generated from its MuJoCo model (what the sim publishes on
robot_description): links with inertials and geoms, joints with axes, limits and gear as effort limits; the root
joints are the floating base (TF odom -> base_link), not URDF joints."""
from __future__ import annotations

import argparse
import sys

from moma_ac.cli.common import run_cli


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-urdf", description=__doc__)
    p.add_argument("task", help="task id, e.g. HalfCheetah-2x3")
    p.add_argument("--out", metavar="FILE", help="write the URDF here (atomically); default: standard output")
    args = p.parse_args(argv)
    from moma_ac.core import testbed
    from moma_ac.deploy import robot_model
    from moma_ac.util.io import atomic_write_text

    env = testbed.make(args.task)  # MomaError (exit 2, one line) for an unknown task
    text = robot_model.for_env(env).urdf()
    env.close()
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out} ({len(text)} characters)")
    else:
        sys.stdout.write(text)
    return 0


def cli() -> None:
    run_cli("moma-urdf", main)


if __name__ == "__main__":
    cli()
