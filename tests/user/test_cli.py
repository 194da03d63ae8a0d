"""Bad input on the offline CLIs: one clear line on stderr, non-zero exit, no traceback."""
import json

import pytest

from processes import assert_one_line_error
from conftest import run_cli


@pytest.mark.parametrize("args,text", [
    (["--task", "Cheetah-7x7"], "unknown task id 'Cheetah-7x7'"),
    (["--algo", "ppo"], "unknown algorithm 'ppo'"),
    (["--steps", "0"], "--steps must be > 0"),
    (["--steps", "-5"], "--steps must be > 0"),
    (["--out", "/proc/moma/run", "--steps", "10"], "is not writable"),
])
def test_train_bad_input(args, text, tmp_path):
    proc = run_cli("moma-train", *args, cwd=tmp_path)
    assert_one_line_error(proc, text)


def test_eval_and_export_bad_targets(tmp_path, actor_and_bundle):
    _, path = actor_and_bundle
    assert_one_line_error(run_cli("moma-eval", tmp_path / "nothing"), "not a run directory")
    assert_one_line_error(run_cli("moma-export", tmp_path, "--out", tmp_path / "b"), "not a run directory")
    m = json.loads((path / "manifest.json").read_text())
    m["agents"][1]["sha256"] = "f" * 64
    (path / "manifest.json").write_text(json.dumps(m))
    assert_one_line_error(run_cli("moma-eval", path, "--coverage-omegas", "2", "--episodes", "1"), "sha256 does not match")


def test_train_refuses_to_overwrite_a_run(tmp_path):
    args = ["--steps", "30", "--learning-starts", "10", "--batch-size", "8", "--coverage-omegas", "2",
            "--eval-episodes", "1", "--max-episode-steps", "10", "--out", tmp_path / "r", "--no-progress"]
    assert run_cli("moma-train", *args).returncode == 0
    assert_one_line_error(run_cli("moma-train", *args), "pass --resume")
    # the run exports to a bundle with its training card
    out = run_cli("moma-export", tmp_path / "r", "--out", tmp_path / "b")
    assert out.returncode == 0, out.stderr
    card = (tmp_path / "b" / "TRAINING.md").read_text()
    assert "--steps 30 --seed 0" in card and "--batch-size 8 --learning-starts 10" in card and "| 30 |" in card
    # its evaluation (10-step episodes) is not moma-eval's protocol: it is not recorded as the bundle's metrics.json
    assert not (tmp_path / "b" / "metrics.json").exists()


def test_training_card_command_reproduces_the_run_config(tmp_path):
    import dataclasses
    import shlex

    from moma_ac.core.algos import make_config
    from moma_ac.studies.card import training_card, training_command
    from moma_ac.cli.train import build_parser
    from moma_ac.core.training import RunConfig

    cfg = {"run": dataclasses.asdict(RunConfig(task="Hopper-3x1", steps=1234, seed=7, threads=1, out="runs/x")),
           "algo_config": make_config("moma-td3", preference_relabel=0.5, hidden=(64, 32)).to_dict()}
    cmd = training_command(cfg)
    args = vars(build_parser().parse_args(shlex.split(cmd)[1:]))
    assert {k: args[k] for k in cfg["run"]} == cfg["run"]
    assert args["preference_relabel"] == 0.5 and args["hidden"] == [64, 32]
    assert args["learning_rate"] is None  # defaults are left out of the command
    card = training_card(cfg, [{"step": 1000, "eum": 1.0, "hv": 2e6, "cardinality": 3, "wall_s": 9.0}],
                         {"eum": 1.0, "hv": 2e6, "cardinality": 3, "sparsity": 0.5, "step": 1234}, "bundles/x", "runs/x")
    assert cmd in card and "moma-export runs/x --out bundles/x --evaluate" in card and "| 1000 | 1.0 |" in card


def test_train_help_lists_every_algorithm_it_accepts():
    from moma_ac.core.algos import ALGOS, OUTER_LOOP
    out = run_cli("moma-train", "--help")
    assert out.returncode == 0
    text = " ".join(out.stdout.split())  # argparse wraps lines
    for name in (*ALGOS, OUTER_LOOP):
        assert name in text, name
    bad = run_cli("moma-train", "--algo", "nope")
    assert all(name in bad.stderr for name in (*ALGOS, OUTER_LOOP))  # and the error names them too


def test_train_progress_shows_the_evaluation_and_ends_on_the_final_one(tmp_path):
    """moma-train's bar (issue 41 item 6): a second bar counts the evaluation's omegas with an ETA, and the last
    line shows the final evaluation's eum (before: the previous evaluation's, eum -3 against the final -738)."""
    import re

    args = ["--task", "HalfCheetah-2x3", "--steps", "120", "--learning-starts", "20", "--batch-size", "8",
            "--eval-every-episodes", "1", "--coverage-omegas", "3", "--eum-omegas", "2", "--eval-episodes", "1",
            "--max-episode-steps", "40", "--out", tmp_path / "r"]
    proc = run_cli("moma-train", *args)
    assert proc.returncode == 0, proc.stderr
    screen = proc.stderr.replace("\r", "\n")
    assert re.search(r"evaluation at step 40: \d/3 omegas", screen)  # 3 coverage omegas (the 2 EUM's among them)
    assert "evaluation at step 120: 3/3 omegas" in screen
    final = json.loads((tmp_path / "r" / "metrics.json").read_text())[-1]
    last_bar = [line for line in screen.splitlines() if "120/120" in line][-1]
    assert f"eum={final['eum']:.0f}" in last_bar, last_bar
