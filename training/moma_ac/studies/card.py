"""The training card written next to an exported bundle (TRAINING.md): how to reproduce the run that
produced it, and what it measured along the way. Built from the run's config.json and evaluations."""
from __future__ import annotations

import dataclasses

from moma_ac.core.algos import make_config
from moma_ac.core.metrics import derived_metrics


def training_command(cfg: dict) -> str:
    """The moma-train command of a run's config.json: every setting that differs from the defaults."""
    from moma_ac.core.training import RunConfig

    run = cfg["run"]
    args = [f"--task {run['task']}", f"--algo {run['algo']}", f"--steps {run['steps']}", f"--seed {run['seed']}"]
    for f in dataclasses.fields(RunConfig):
        if f.name not in ("task", "algo", "steps", "seed", "out") and run.get(f.name, f.default) != f.default:
            flag = f.name.replace("_", "-")
            if isinstance(f.default, bool):  # --flag / --no-flag
                args.append(f"--{flag}" if run[f.name] else f"--no-{flag}")
            else:
                args.append(f"--{flag} {run[f.name]}")
    defaults = make_config("moma-td3" if run["algo"] == "outer-td3" else run["algo"]).to_dict()
    as_list = lambda v: list(v) if isinstance(v, (list, tuple)) else v  # config.json holds tuples as lists
    for k, v in cfg["algo_config"].items():
        if k in defaults and as_list(v) != as_list(defaults[k]):
            args.append(f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, (list, tuple)) else v}")
    args.append(f"--out {run['out']}")
    return "moma-train " + " ".join(args)


def training_card(cfg: dict, rows: list[dict], metrics: dict, bundle_out: str, run_dir: str, plots: bool = True) -> str:
    run = cfg["run"]
    lines = [f"# {run['task']} {run['algo']} bundle (seed {run['seed']}, step {metrics.get('step', '?')})", "",
             "Reproduce (from the repository root, after `scripts/setup.sh`):", "",
             f"    {training_command(cfg)}",
             f"    moma-export {run_dir} --out {bundle_out} --evaluate", "",
             "Hyperparameters (the run's config.json):", "",
             "| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in cfg["algo_config"].items()]
    if rows:
        lines += ["", f"Evaluations during training (coverage set: {run['eval_weights']} omegas; EUM: "
                  f"{run.get('utility_weights', 50)} omegas; {run['eval_episodes']} episodes each):", "",
                  "| step | eum | eu_cs | consistency | consistency_gap | hv | cardinality | wall s |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['step']} | {_cell(r, 'eum', '.1f')} | {_cell(r, 'eu_cs', '.1f')} | {_cell(r, 'consistency', '.3f')} "
                  f"| {_cell(r, 'consistency_gap', '.1f')} | {r['hv']:.4g} | {r['cardinality']} | {r.get('wall_s', '')} |"
                  for r in map(derived_metrics, rows)]
        lines += ["", CONSISTENCY_NOTE]
    if metrics:
        lines += ["", bundle_metrics_paragraph(metrics, plots)]
    return "\n".join(lines) + "\n"


def _cell(row: dict, key: str, spec: str) -> str:
    return format(row[key], spec) if key in row else "—"  # evaluations recorded before the metric existed


CONSISTENCY_NOTE = ("consistency = eum / eu_cs where eu_cs > 0 (nan otherwise: over a negative eu_cs the ratio grows as "
                    "the policy gets worse); consistency_gap = eu_cs - eum, the utility given up against the front, for "
                    "any sign.")


BUNDLE_PARAGRAPH = "This bundle ("


def bundle_metrics_paragraph(metrics: dict, plots: bool = True) -> str:
    """The card's last paragraph: the bundle's own metrics (rewritten when `moma-eval --record` re-records them)."""
    metrics = derived_metrics(metrics)
    values = ", ".join(f"{k} {_cell(metrics, k, spec)}" for k, spec in
                       (("eum", ".2f"), ("eu_cs", ".2f"), ("consistency", ".3f"), ("consistency_gap", ".2f"), ("hv", ".4g"),
                        ("cardinality", "d"), ("sparsity", ".4g")))
    if not plots:
        return f"{BUNDLE_PARAGRAPH}the run's last evaluation, `manifest.json` metrics): {values} (eum: the paper's EUM)."
    return (f"{BUNDLE_PARAGRAPH}`metrics.json`, `front.png`, `per_omega.png`; `moma-eval` reproduces them at `--threads "
            f"{metrics.get('eval_threads', 1)}`): {values} (eum: the paper's EUM).\n\n"
            "What each omega gives (return of each objective against omega_0, and the utility omega . V):\n\n"
            "![per-omega returns](per_omega.png)")
