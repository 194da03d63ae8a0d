"""moma-export: turn a training run's checkpoint into a policy bundle, or add ONNX files to a bundle
(`moma-export BUNDLE --onnx`: agent_<i>.onnx written beside its weights and listed in its manifest; the weights
and the recorded figures stay as they are), or sign one (`moma-export BUNDLE --sign KEY`: Ed25519, over the manifest
with every file's sha256; moma-keys sign-key makes KEY)."""
from __future__ import annotations

import argparse
from pathlib import Path

from moma_ac.core.metrics import NAMES, derived_metrics, summary_line
from moma_ac.core.runs import export_target, load_run_actor, write_bundle_evaluation
from moma_ac.deploy import bundle
from moma_ac.util.errors import MomaError


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-export", description=__doc__)
    p.add_argument("run", metavar="RUN_OR_BUNDLE", help="run directory written by moma-train, or a bundle (with "
                   "--onnx and/or --sign only)")
    p.add_argument("--out", help="(runs) ""bundle directory to write: a new or empty directory (RUN/bundle too), "
                   "or with --force a previous bundle, replaced atomically; never a file, a directory of other files, "
                   "a run directory or one holding the run (refused before anything is written)")
    p.add_argument("--force", action="store_true", help="replace the previous bundle at --out (only a bundle: a "
                   "directory whose manifest.json says so)")
    p.add_argument("--evaluate", action="store_true",
                   help="evaluate the exported weights (100 + 50 omegas x 5 episodes, 1 thread) and record those metrics, "
                        "metrics.json, front.png and per_omega.png in the bundle (default: the run's last evaluation; its "
                        "metrics.json and front.png when it used that protocol at the exported step)")
    p.add_argument("--onnx", action="store_true",
                   help="also write agent_<i>.onnx per agent (inputs obs [B, obs_dim], omega [B, d]; output action "
                        "[B, act_dim]), listed in the manifest with their sha256")
    p.add_argument("--sign", metavar="KEY", help="sign the bundle with this Ed25519 private key (mode 0600; "
                   "moma-keys sign-key makes one): the signature in manifest.json covers the task, format, network "
                   "and every agent's index and file sha256; nodes given its .pub as trusted_keys refuse anything else")
    args = p.parse_args(argv)
    if args.sign:
        from moma_ac.deploy import signing
        signing.load_private_key(args.sign)  # a missing or readable-by-others key refused before anything is written
    if bundle.is_bundle(Path(args.run)):
        return add_onnx(args)
    if args.out is None:
        p.error("the following arguments are required: --out (for a run)")
    export_target(Path(args.run), Path(args.out), force=args.force)  # refused before anything is read or written
    actor, spec, cfg, state = load_run_actor(Path(args.run))
    last = derived_metrics(state["rows"][-1]) if state.get("rows") else {}
    metrics = {k: last[k] for k in NAMES if k in last}
    if last:
        metrics.update(step=last["step"], eval_weights=cfg["run"]["eval_weights"],
                       eval_utility_weights=cfg["run"].get("utility_weights", 50), eval_episodes=cfg["run"]["eval_episodes"],
                       eval_max_episode_steps=cfg["run"].get("max_episode_steps", 1000))
    from moma_ac.util.io import ensure_writable_dir
    ensure_writable_dir(Path(args.out).resolve().parent)
    front = last.get("front", [])
    run = cfg["run"]
    full_protocol = ((run["eval_weights"], run.get("utility_weights", 50), run["eval_episodes"], run["max_episode_steps"])
                     == (100, 50, 5, 1000) and "utility_returns" in last)
    # the run's own evaluation stands for the bundle's when it is moma-eval's protocol at the exported step
    record = {k: last[k] for k in ("front", "returns", "utility_weights", "utility_returns")} \
        if full_protocol and last.get("step") == state["step"] else None
    if record is not None:
        metrics["eval_threads"] = run["threads"]  # moma-eval --threads N reproduces it bit for bit
        metrics["protocol"] = "report"  # the run's evaluation is the report protocol's (core.evaluation.PROTOCOLS)
    if args.evaluate:
        import torch

        from moma_ac.core.evaluation import EVAL_SEED, evaluate, evaluation_record
        from moma_ac.core.training import actor_policy
        torch.set_num_threads(1)  # what `moma-eval --threads 1` reproduces bit for bit
        cs = evaluate(actor_policy(actor), spec.task_id, 100, 5, seed=EVAL_SEED)
        metrics = {**cs.metrics(), "protocol": "report", "step": state["step"], "eval_weights": 100, "eval_utility_weights": 50,
                   "eval_episodes": 5, "eval_max_episode_steps": 1000, "eval_threads": 1}
        record = evaluation_record(cs)
        front = record["front"]
    out = bundle.export(actor, spec, args.out, algorithm=cfg["run"]["algo"], steps=state["step"],
                        seed=cfg["run"]["seed"], config=cfg["algo_config"], metrics=metrics, front=front)
    from moma_ac.studies.card import training_card
    from moma_ac.util.io import atomic_write_text
    atomic_write_text(out / "TRAINING.md", training_card(cfg, state.get("rows", []), metrics, args.out, args.run,
                                                          plots=record is not None))
    if record is not None:
        write_bundle_evaluation(out, spec.task_id, spec.objectives, metrics, record,
                                title=f"{spec.task_id} {cfg['run']['algo']} bundle, step {state['step']}")
        print(f"{'evaluated' if args.evaluate else 'recorded the run evaluation at this step'}: {summary_line(metrics)}")
    if args.onnx:
        from moma_ac.core.onnx_export import export_bundle
        files = export_bundle(out)
        print(f"ONNX: {', '.join(e['file'] for e in files)} (opset {files[0]['opset']})")
    if args.sign:
        print(f"signed by key {bundle.sign(out, args.sign)}")
    print(f"bundle written: {out} ({spec.n_agents} agents, task {spec.task_id}, step {state['step']})")
    return 0


def add_onnx(args) -> int:
    """`moma-export BUNDLE --onnx` / `--sign KEY`: the bundle verified, then its ONNX files written into it and/or
    its manifest signed (after the ONNX files: the signature covers their sha256)."""
    if not (args.onnx or args.sign) or args.out or args.evaluate or args.force:
        raise MomaError(f"{args.run} is a bundle: moma-export BUNDLE takes --onnx only (it writes agent_<i>.onnx into "
                        "the bundle), --sign KEY (it signs the bundle) or both; --out, --evaluate and --force are for "
                        "exporting a run")
    manifest = bundle.read_manifest(args.run)
    for i in range(len(manifest["agents"])):
        bundle.load_agent(args.run, i)  # every agent's weights verified before anything is written
    if args.onnx:
        from moma_ac.core.onnx_export import export_bundle
        files = export_bundle(args.run)
        print(f"ONNX: {', '.join(e['file'] for e in files)} (opset {files[0]['opset']}) written into {args.run}")
    if args.sign:
        print(f"signed {args.run} by key {bundle.sign(args.run, args.sign)}")
    elif manifest.get("signature") is not None:
        print(f"warning: {args.run} was signed; its ONNX entries changed the manifest, so the signature no longer "
              "verifies: sign it again (--sign KEY)")
    return 0


def cli() -> None:
    from moma_ac.cli.common import run_cli
    run_cli("moma-export", main)


if __name__ == "__main__":
    cli()
