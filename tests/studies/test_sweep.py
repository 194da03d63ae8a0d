"""Baseline drivers, statistics, and a real Ray sweep (killed mid-way, resumed) with its report."""
import csv
import json
import shutil
import subprocess
import time

import numpy as np
import pytest
from scipy import stats

from processes import kill_session
from conftest import BIN, run_cli
from moma_ac.core import metrics
from moma_ac.core.algos import make_config
from moma_ac.util.errors import MomaError
from moma_ac.studies.outer_loop import budgets, train_outer_loop
from moma_ac.studies.report import welch
from moma_ac.studies.sweep import Job, steps_done
from moma_ac.core.training import RunConfig


def test_welch_equals_scipy_and_hand_dof():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0, 10.0]
    res = welch(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert res["t"] == pytest.approx(ref.statistic) and res["p"] == pytest.approx(ref.pvalue)
    va, vb = np.var(a, ddof=1) / 4, np.var(b, ddof=1) / 5  # 1.6667/4, 10/5
    assert res["df"] == pytest.approx((va + vb) ** 2 / (va ** 2 / 3 + vb ** 2 / 4))


@pytest.mark.parametrize("option", [{"preference_alpha": (2, 4)}, {"target_omegas": 2}])
def test_outer_loop_refuses_options_over_the_preference(tmp_path, option):
    run = RunConfig(task="Hopper-3x1", steps=301, out=str(tmp_path / "outer"))
    with pytest.raises(MomaError, match="fixed omega"):
        train_outer_loop(run, make_config("moma-td3", **option), grid_size=3, progress=False)
    assert not (tmp_path / "outer").exists()  # refused before anything was written


def test_outer_loop_splits_budget_and_covers_with_grid_policies(tmp_path):
    assert budgets(10, 3) == [4, 3, 3] and sum(budgets(500_000, 5)) == 500_000
    run = RunConfig(task="Hopper-3x1", steps=301, out=str(tmp_path / "outer"), eval_episodes=2, max_episode_steps=40)
    row = train_outer_loop(run, make_config("moma-td3", learning_starts=50, batch_size=16, hidden=(16,)),
                           grid_size=3, progress=False)
    members = [json.loads((tmp_path / "outer" / f"omega_{k}" / "metrics.json").read_text())[-1] for k in range(3)]
    assert [m["step"] for m in members] == [101, 100, 100]
    assert len(row["returns"]) == 3 and row["step"] == 301
    rows = json.loads((tmp_path / "outer" / "metrics.json").read_text())
    wall = sum(m["wall_s"] for m in members)  # the outer loop's time: its members'
    assert wall > 0 and rows[-1]["wall_s"] == pytest.approx(wall, abs=0.2)
    assert [r["wall_s"] for r in rows] == sorted(r["wall_s"] for r in rows)
    assert set(map(tuple, row["front"])) <= set(map(tuple, row["returns"]))
    assert json.loads((tmp_path / "outer" / "config.json").read_text())["grid"] == [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    # the sweep's step bar counts the members' progress files (or their checkpoints), then the whole run once done
    job = Job("Hopper-3x1", "outer-td3", 0, 301, str(tmp_path / "outer"))
    assert [json.loads((tmp_path / "outer" / f"omega_{k}" / "progress.json").read_text())["step"]
            for k in range(3)] == [101, 100, 100]
    assert steps_done(job) == 301
    (tmp_path / "outer" / "omega_2" / "progress.json").unlink()
    assert steps_done(job) == 301  # its checkpoint says the same
    shutil.rmtree(tmp_path / "outer" / "omega_2" / "checkpoint")
    assert steps_done(job) == 201
    (tmp_path / "outer" / "done.json").write_text("{}")
    assert steps_done(job) == 301


SWEEP = ["--tasks", "HalfCheetah-2x3,HalfCheetah-6x1", "--algos", "moma-td3,ind-td3", "--seeds", "2", "--steps", "300",
         "--eval-every-episodes", "2", "--coverage-omegas", "3", "--eval-episodes", "1", "--max-episode-steps", "50",
         "--learning-starts", "100", "--batch-size", "16", "--hidden", "16", "--cpus", "2", "--no-progress"]





def test_ray_sweep_resumes_after_kill_and_reports(tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.Popen([str(BIN / "moma-sweep"), *SWEEP, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not list(out.glob("*/*/seed_*/done.json")) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        kill_session(proc.pid)
        proc.wait(timeout=10)
    finished = {p: p.stat().st_mtime_ns for p in out.glob("*/*/seed_*/done.json")}
    assert 1 <= len(finished) < 8, "the sweep was not interrupted mid-way"
    done = run_cli("moma-sweep", *SWEEP, "--out", out, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    results = {p: json.loads(p.read_text()) for p in out.glob("*/*/seed_*/done.json")}
    assert len(results) == 8
    assert all(p.stat().st_mtime_ns == m for p, m in finished.items())  # finished runs were skipped
    rep = run_cli("moma-report", out, "--bootstrap-reps", "200")
    assert rep.returncode == 0, rep.stderr
    with open(out / "report" / "summary.csv") as f:
        summary = list(csv.DictReader(f))
    assert {(r["task"], r["algo"]) for r in summary} == {(t, a) for t in ("HalfCheetah-2x3", "HalfCheetah-6x1")
                                                           for a in ("moma-td3", "ind-td3")}
    for r in summary:
        eums = [v["eum"] for v in results.values() if v["task"] == r["task"] and v["algo"] == r["algo"]]
        assert int(r["seeds"]) == 2 and float(r["eum_mean"]) == pytest.approx(np.mean(eums))
    with open(out / "report" / "welch.csv") as f:
        tests = list(csv.DictReader(f))
    n_metrics = len(metrics.NAMES)  # eum, eu_cs, consistency, consistency_gap, hv, cardinality, sparsity
    assert sum(t["comparison"] == "method" for t in tests) == 2 * n_metrics  # 2 tasks x (td3 vs ind)
    assert sum(t["comparison"] == "agents" for t in tests) == 2 * n_metrics  # 2x3 vs 6x1, per method
    md = (out / "report" / "report.md").read_text()
    assert "| HalfCheetah-6x1 | ind-td3 | 2 | 300 |" in md and "| agents | HalfCheetah-2x3 vs HalfCheetah-6x1 |" in md
    for png in ("curves_HalfCheetah-2x3_eum.png", "curves_HalfCheetah-6x1_hv.png", "fronts_HalfCheetah-6x1.png",
                "fronts_HalfCheetah-2x3_ind-td3.png"):
        data = (out / "report" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_sweep_accepts_every_moma_train_option():
    from moma_ac.cli.sweep import RUN_FLAGS_SET_BY_THE_SWEEP, build_parser as sweep_parser
    from moma_ac.cli.train import build_parser as train_parser

    flags = lambda p: {s for a in p._actions for s in a.option_strings}
    per_run = {"--" + f.replace("_", "-") for f in RUN_FLAGS_SET_BY_THE_SWEEP} | {"--resume"}  # sweeps always resume
    assert flags(train_parser()) - per_run <= flags(sweep_parser())


def test_sweep_applies_train_options_to_its_runs_and_names_them(tmp_path):
    out = tmp_path / "sweep"
    opts = ["--preference-relabel", "0.5", "--preference-alpha", "2", "4", "--objective-norm", "reward-std",
            "--actor-partner-actions", "policy", "--update-precision", "bfloat16", "--eum-omegas", "4",
            "--tensorboard", tmp_path / "tb"]
    res = run_cli("moma-sweep", "--tasks", "HalfCheetah-2x3", "--algos", "moma-td3", "--seeds", "1", "--steps", "120",
                  "--eval-every-episodes", "5", "--coverage-omegas", "3", "--eval-episodes", "1", "--max-episode-steps", "60",
                  "--learning-starts", "50", "--batch-size", "16", "--hidden", "16", "--cpus", "1",
                  "--name", "shipped", *opts, "--out", out, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "120/120" in res.stderr and "runs 1/1 done; last: HalfCheetah-2x3 shipped seed 0" in res.stderr  # the step bar
    cfg = json.loads((out / "HalfCheetah-2x3" / "shipped" / "seed_0" / "config.json").read_text())
    assert cfg["run"]["algo"] == "moma-td3" and cfg["run"]["utility_weights"] == 4 and cfg["run"]["threads"] == 1
    # one TensorBoard dir per run, named like its run directory
    assert cfg["run"]["tensorboard"] == str(tmp_path / "tb" / "HalfCheetah-2x3" / "shipped" / "seed_0")
    assert len(list((tmp_path / "tb" / "HalfCheetah-2x3" / "shipped" / "seed_0").glob("events.out.tfevents.*"))) == 1
    a = cfg["algo_config"]
    assert (a["preference_relabel"], a["preference_alpha"], a["objective_norm"], a["actor_partner_actions"],
            a["update_precision"], a["hidden"]) == (0.5, [2, 4], "reward-std", "policy", "bfloat16", [16])
    over = json.loads((out / "HalfCheetah-2x3" / "shipped" / "seed_0" / "overestimation.json").read_text())
    assert over["n"] == 100 and over["paper_alternative"] == "less" and over["p_paper"] == over["p_less"]
    bad = run_cli("moma-sweep", "--tasks", "HalfCheetah-2x3", "--algos", "moma-td3", "--objective-norm", "nope",
                  "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "objective_norm" in bad.stderr and not (tmp_path / "bad").exists()


def test_a_sweep_of_finished_runs_reports_records_rebuilt_without_their_identity(tmp_path, capsys):
    """The paper study's recovered seed-0 done.json files hold only metrics: the sweep that skips them (run.sh
    step 1, once every run had finished) must still report, not stop on a KeyError."""
    from moma_ac.cli.sweep import main
    from moma_ac.studies.sweep import job_dir
    out = tmp_path / "sweep"
    for seed in range(2):
        run = job_dir(out, "HalfCheetah-2x3", "moma-td3", seed)
        run.mkdir(parents=True)
        (run / "done.json").write_text(json.dumps({"step": 100, "eum": 1.5 + seed, "eu_cs": 2.0, "consistency": 0.75,
                                                   "hv": 3.0, "cardinality": 1, "sparsity": 0.0}))
    assert main(["--tasks", "HalfCheetah-2x3", "--algos", "moma-td3", "--seeds", "2", "--steps", "100", "--out",
                 str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "moma-td3   seed 0: eum=1.50" in printed and "moma-td3   seed 1: eum=2.50" in printed, printed
