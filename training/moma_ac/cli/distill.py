"""moma-distill: GPI distillation of a bundle: at every omega the actor is taught the best behaviour its own
coverage set offers there (moma_ac.studies.distill), then the new bundle is evaluated with moma-eval's protocol and
written with the teacher's training card, a distillation section and the per-omega plot of both."""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from moma_ac.deploy import bundle
from moma_ac.core import testbed
from moma_ac.core.device import cpu_capability
from moma_ac.studies.distill import DistillConfig, actor_from_team, distill, settings_record
from moma_ac.util.errors import MomaError
from moma_ac.core.metrics import NAMES, summary_line
from moma_ac.cli.common import add_dataclass_flags, run_cli

PROTOCOL = {"protocol": "report", "eval_weights": 100, "eval_utility_weights": 50, "eval_episodes": 5}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-distill", description=__doc__)
    p.add_argument("bundle", nargs="+", help="teacher bundle (moma-export --out), a shared multi-headed actor; more "
                   "bundles of the same task: their behaviours are candidates too (GPI over the union); the first "
                   "is the one the student starts from and is compared with")
    p.add_argument("--out", required=True, help="bundle directory to write: a new or empty directory or a previous "
                   "bundle (replaced atomically); never a file or a directory of other files")
    p.add_argument("--threads", type=int, default=1, help="torch threads (the evaluation is bit-stable for a fixed count)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_dataclass_flags(p, DistillConfig)
    args = p.parse_args(argv)
    cfg = DistillConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(DistillConfig)})
    cfg.check()
    if Path(args.out).resolve() in {Path(b).resolve() for b in args.bundle}:
        raise MomaError("--out must not be a teacher bundle (the card and the plot compare with it)")
    if (problem := bundle.replaceable(Path(args.out))) is not None:  # before the distillation, not after it
        raise MomaError(f"--out {problem}: moma-distill replaces only a previous bundle; choose a new directory")
    import torch

    from moma_ac.core.evaluation import evaluate_protocol, evaluation_record
    from moma_ac.util.io import atomic_write_json, atomic_write_text, ensure_writable_dir
    from moma_ac.core.training import actor_policy
    from moma_ac.core.runs import write_bundle_evaluation
    torch.set_num_threads(args.threads)
    teams = [bundle.load_team(b) for b in args.bundle]
    manifest = teams[0][0].manifest
    task_id = manifest["task_id"]
    for path, team in zip(args.bundle[1:], teams[1:]):
        if team[0].manifest["task_id"] != task_id:
            raise MomaError(f"{path} is a {team[0].manifest['task_id']} bundle, the first teacher a {task_id} one")
    spec = testbed.task_spec(task_id)
    ensure_writable_dir(Path(args.out).resolve().parent)
    teachers = [actor_from_team(team).eval() for team in teams]
    student, targets, log = distill(teachers, task_id, cfg, progress=not args.no_progress)

    def evaluated(actor):
        # the figures (report protocol); every choice was made on the selection protocol's (studies.distill)
        cs = evaluate_protocol(actor_policy(actor), task_id, "report", max_episode_steps=cfg.max_episode_steps)
        return {**cs.metrics(), **PROTOCOL, "eval_threads": args.threads, "eval_max_episode_steps": cfg.max_episode_steps,
                "eval_cpu": cpu_capability()}, cs

    # the teachers again, here: their recorded figures may come from another kind of CPU (docs/training.md)
    (before, cs), *others = [evaluated(t) for t in teachers]
    before_record = evaluation_record(cs)
    others = [m for m, _ in others]
    metrics, cs = evaluated(student)
    metrics["step"] = manifest.get("training", {}).get("steps")
    record = evaluation_record(cs)
    training = manifest.get("training", {})
    config = {**training.get("config", {}), "distillation": {**settings_record(cfg), "teacher": args.bundle[0],
                                                             "other_teachers": args.bundle[1:]}}
    out = bundle.export(student, spec, args.out, algorithm=manifest["algorithm"], steps=training.get("steps", 0),
                        seed=training.get("seed", 0), config=config, metrics=metrics, front=record["front"])
    write_bundle_evaluation(out, task_id, spec.objectives, metrics, record,
                            title=f"{task_id} {manifest['algorithm']} bundle, GPI-distilled",
                            before=before_record["utility_returns"], before_label="teacher")
    atomic_write_text(out / "TRAINING.md", card([Path(b) for b in args.bundle], args, cfg, log, [before, *others], metrics))
    target_w, source, kept = targets(cs.utility_weights)
    atomic_write_json(out / "distillation.json", {  # what was taught: the candidates and each EUM omega's target
        "settings": settings_record(cfg), "teachers": args.bundle, "rounds": log, "teacher_metrics": before,
        "other_teachers_metrics": others, "candidate_weights": targets.weights.tolist(),
        "candidate_returns": targets.values.tolist(), "candidate_teachers": targets.sources.tolist(),
        "utility_weights": cs.utility_weights.tolist(), "utility_targets": target_w.tolist(),
        "utility_target_teachers": source.tolist(), "utility_kept": kept.tolist()})
    print(f"teacher:   {summary_line(before)}")
    for path, m in zip(args.bundle[1:], others):
        print(f"teacher {path}: {summary_line(m)}")
    print(f"distilled: {summary_line(metrics)}")
    print(f"bundle written: {out}")
    return 0


def card(teachers: list[Path], args, cfg: DistillConfig, log: list[dict], before: list[dict], after: dict) -> str:
    """The first teacher's TRAINING.md (up to its paragraph on its own metrics), then how this bundle was distilled."""
    from moma_ac.studies.card import BUNDLE_PARAGRAPH, bundle_metrics_paragraph

    teacher = teachers[0]
    path = teacher / "TRAINING.md"
    head = path.read_text().split(BUNDLE_PARAGRAPH)[0].rstrip("\n") if path.is_file() else f"# {teacher.name}"
    flags = [f"--{f.name.replace('_', '-')} {getattr(cfg, f.name)}" for f in dataclasses.fields(DistillConfig)
             if getattr(cfg, f.name) != f.default]
    lines = [head, "", "## GPI distillation (moma-distill)", "",
             "The trained actor above is the teacher. At every omega the bundle's actor was taught the best behaviour "
             + ("the teacher's own coverage set offers there" if len(teachers) == 1 else
                "the coverage sets of the teacher and of " + ", ".join(f"`{t}`" for t in teachers[1:])
                + " offer there (GPI over their union; the student starts from the teacher)")
             + " (docs/training.md, *GPI distillation*):", "",
             f"    moma-distill {' '.join(map(str, teachers))} --out {args.out}{' ' + ' '.join(flags) if flags else ''}", "",
             "| setting | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in settings_record(cfg).items()]
    lines += ["", "DAgger rounds (omegas drawn on the simplex; utility: omega . return of the played episodes):", "",
              "| round | played by | kept share | mean utility | samples | loss |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['round']} | {r['played_by']} | {r['kept_share']:.2f} | {r['mean_utility']:.1f} | {r['samples']} "
              f"| {r['loss']:.2e} |" for r in log]
    lines += ["", f"Before and after, evaluated side by side (moma-eval's protocol: 100 + 50 omegas x 5 episodes, "
              f"{after['eval_threads']} thread, {after['eval_cpu']}):", "",
              "| metric | teacher |" + "".join(f" `{t}` |" for t in teachers[1:]) + " distilled |",
              "|---|" + "---|" * (len(teachers) + 1)]
    lines += [f"| {k} | " + " | ".join(f"{m[k]:.4g}" for m in before) + f" | {after[k]:.4g} |" for k in NAMES]
    lines += ["", bundle_metrics_paragraph(after).replace("(return of each objective against omega_0, and the "
                                                          "utility omega . V)", "(return of each objective against "
                                                          "omega_0, and the utility omega . V; dashed: the teacher)")]
    return "\n".join(lines) + "\n"


def cli() -> None:
    run_cli("moma-distill", main)


if __name__ == "__main__":
    cli()
