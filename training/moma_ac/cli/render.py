"""moma-render: a GIF of a bundle's team at fixed preferences, side by side (MuJoCo offscreen rendering)."""
from __future__ import annotations

import argparse

from moma_ac.util.errors import MomaError
from moma_ac.cli.common import run_cli
from moma_ac.util.cli_args import HelpFormatter, add_omega


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-render", description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("bundle", help="bundle directory (moma-export --out)")
    add_omega(p, "a preference, repeatable: --omega 1 0 --omega 0 1 (default: the two extremes)", repeat=True)
    p.add_argument("--steps", type=int, default=200, help="control steps per panel")
    p.add_argument("--width", type=int, default=320, help="panel width in pixels")
    p.add_argument("--height", type=int, default=240, help="panel height in pixels")
    p.add_argument("--fps", type=int, default=20, help="GIF frame rate (HalfCheetah's control rate is 20 Hz)")
    p.add_argument("--out", required=True, help="GIF path")
    args = p.parse_args(argv)
    for name in ("steps", "width", "height", "fps"):
        if getattr(args, name) <= 0:
            raise MomaError(f"--{name} must be > 0")
    from moma_ac.deploy.omega import validate
    from moma_ac.studies.render import bundle_policy, rollout_frames, side_by_side_gif

    manifest, policy = bundle_policy(args.bundle)
    task_id, objectives = manifest["task_id"], tuple(manifest["objectives"])
    d = len(objectives)
    omegas = args.omega or [[1.0] + [0.0] * (d - 1), [0.0] * (d - 1) + [1.0]]
    panels = []
    for omega in omegas:
        w = validate(omega, d)
        frames, rewards = rollout_frames(task_id, policy, w, args.steps, args.width, args.height)
        title = "omega=(" + ", ".join(f"{x:.2g}" for x in w) + ")"
        panels.append((title, frames, rewards))
        print(f"{title}: {len(frames)} frames, return over them " + ", ".join(
            f"{o} {v:.1f}" for o, v in zip(objectives, rewards.sum(0))))
    out = side_by_side_gif(panels, objectives, args.out, fps=args.fps)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


def cli() -> None:
    run_cli("moma-render", main)


if __name__ == "__main__":
    cli()
