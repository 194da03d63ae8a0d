"""moma-report on a synthetic study: the paper's rows next to ours, verdicts per claim, Welch and rliable
statistics equal to their definitions, 95% bands, one front figure per method."""
import csv
import json

import numpy as np
import pytest
from scipy import stats

from conftest import run_cli

TASK = "HalfCheetah-2x3"
# final eum / hv per seed: moma-td3 clearly above ind-td3 on eum, below it on hv; ddpg level on eum
FINAL = {"moma-td3": {"eum": [2000.0, 2100.0, 1900.0, 2050.0, 1950.0], "hv": [2.0e6, 2.1e6, 1.9e6, 2.05e6, 1.95e6]},
         "ind-td3": {"eum": [1100.0, 1200.0, 1000.0, 1150.0, 1050.0], "hv": [3.0e6, 3.1e6, 2.9e6, 3.05e6, 2.95e6]},
         "moma-ddpg": {"eum": [1900.0, 2150.0, 1900.0], "hv": [1.0e6, 1.2e6, 1.1e6]}}


DDPG_SEED_ERRORS = [0.5, 0.2, 20.0]


def write_runs(root, errors_mean):
    for algo, finals in FINAL.items():
        for seed, (eum, hv) in enumerate(zip(finals["eum"], finals["hv"])):
            d = root / TASK / algo / f"seed_{seed}"
            d.mkdir(parents=True)
            rows = [{"step": step, "episode": step // 1000, "eum": eum * step / 2000, "eu_cs": eum * 1.01,
                     "consistency": 0.95, "hv": hv * step / 2000, "cardinality": 10 + seed, "sparsity": 1e4,
                     "wall_s": 1.0, "front": [[eum + 10 * k, 100.0 - 10 * k + seed] for k in range(4)]}
                    for step in (1000, 2000)]
            (d / "metrics.json").write_text(json.dumps(rows))
            (d / "done.json").write_text("{}")
            if algo in errors_mean:
                mean = errors_mean[algo][seed] if isinstance(errors_mean[algo], list) else errors_mean[algo]
                e = np.random.default_rng(seed).normal(mean, 5.0, 100)
                (d / "overestimation.json").write_text(json.dumps({"errors": e.tolist()}))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    # td3 conservative in every seed; ddpg optimistic in pooled samples (one seed far above 0, two near it), which
    # a test of the pooled samples as if independent calls significant and a test over seeds does not
    write_runs(root, {"moma-td3": -3.0, "moma-ddpg": DDPG_SEED_ERRORS})
    for seed in range(3):  # a named variant of moma-td3 (moma-sweep --name): its study records the algorithm
        d = root / TASK / "moma-td3-shipped" / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps([{"step": 2000, "episode": 2, "eum": 1500.0 + seed, "eu_cs": 1600.0,
                                                      "consistency": 0.94, "hv": 3.0e6, "cardinality": 9,
                                                      "sparsity": 1e4, "wall_s": 1.0}]))
        e = np.random.default_rng(10 + seed).normal(-2.0, 5.0, 100)
        (d / "overestimation.json").write_text(json.dumps({"algo": "moma-td3", "errors": e.tolist()}))
    # 1000 resamples, not the default 5000: the bootstrap is nearly all of moma-report's time (35 s of 40)
    res = run_cli("moma-report", root, "--out", root / "report", "--bootstrap-reps", "1000")
    assert res.returncode == 0, res.stderr
    return root / "report"


def claims(report):
    with open(report / "claims.csv") as f:
        return {r["claim"]: r for r in csv.DictReader(f)}


def test_verdicts_follow_the_data(report):
    c = claims(report)
    assert c["moma-td3 > ind-td3 on eum"]["verdict"] == "holds"
    assert c["moma-td3 > ind-td3 on hv"]["verdict"] == "does not hold"
    assert c["moma-td3 > moma-ddpg on eum"]["verdict"] == "not significant"
    assert c["moma-td3 > moma-ddpg on hv"]["verdict"] == "holds"
    assert not any("outer-td3" in k for k in c)  # no runs of it: no claim tested
    assert c["moma-td3: utility error conservative (mean error < 0)"]["verdict"] == "holds"
    ddpg = c["moma-ddpg: utility error optimistic (mean error > 0)"]
    assert ddpg["verdict"] == "does not hold" and float(ddpg["within_seed_p"]) < 1e-6  # pooled: "significant"
    shipped = c["moma-td3-shipped: utility error conservative (mean error < 0)"]  # in moma-td3's direction
    assert shipped["verdict"] == "holds" and shipped["seeds"] == "3" and shipped["n_within_seed"] == "300"


def test_utility_error_is_tested_over_seeds(report):
    """Each seed's mean error is one sample: the t-test and the bootstrap interval are over the seed means."""
    ddpg = claims(report)["moma-ddpg: utility error optimistic (mean error > 0)"]
    seed_means = [np.random.default_rng(s).normal(m, 5.0, 100).mean() for s, m in enumerate(DDPG_SEED_ERRORS)]
    assert float(ddpg["p_over_seeds"]) == pytest.approx(stats.ttest_1samp(seed_means, 0.0, alternative="greater").pvalue)
    assert float(ddpg["mean"]) == pytest.approx(np.mean(seed_means))
    assert min(seed_means) <= float(ddpg["ci_low"]) < float(ddpg["ci_high"]) <= max(seed_means)
    assert "as if independent" in (report / "report.md").read_text()


def test_statistics_equal_their_definitions(report):
    c = claims(report)["moma-td3 > ind-td3 on eum"]
    a, b = FINAL["moma-td3"]["eum"], FINAL["ind-td3"]["eum"]
    assert float(c["welch_p"]) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    pooled = np.sqrt((4 * np.var(a, ddof=1) + 4 * np.var(b, ddof=1)) / 8)
    assert float(c["hedges_g"]) == pytest.approx((np.mean(a) - np.mean(b)) / pooled * (1 - 3 / (4 * 10 - 9)))
    assert float(c["iqm_a"]) == pytest.approx(stats.trim_mean(a, 0.25))  # 5 seeds: one trimmed each side
    assert float(c["iqm_b"]) == pytest.approx(stats.trim_mean(b, 0.25))
    assert float(c["iqm_a_low"]) <= float(c["iqm_a"]) <= float(c["iqm_a_high"])
    assert float(c["p_improve"]) == 1.0  # every td3 seed above every ind seed
    d = claims(report)["moma-td3 > moma-ddpg on eum"]  # 5 vs 3 seeds: too few to resample, no interval
    assert (d["seeds_a"], d["seeds_b"]) == ("5", "3")
    assert all(np.isnan(float(d[k])) for k in ("p_improve", "p_improve_low", "iqm_b_low", "iqm_a_high"))
    assert "| 5 vs 3 |" in (report / "report.md").read_text() and "— (3 seeds)" in (report / "report.md").read_text()


def test_recovered_records_are_reported_with_and_without(tmp_path):
    write_runs(tmp_path, {})
    (tmp_path / TASK / "ind-td3" / "seed_0" / "done.json").write_text(json.dumps({"recovered": "final row only"}))
    res = run_cli("moma-report", tmp_path, "--out", tmp_path / "report", "--bootstrap-reps", "200")
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "report" / "claims.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["claim"] == "moma-td3 > ind-td3 on eum"]
    assert {r["records"]: r["seeds_b"] for r in rows} == {"all": "5", "without recovered": "4"}
    md = (tmp_path / "report" / "report.md").read_text()
    assert "# Without the recovered records" in md and "ind-td3 seed 0: final row only" in md


def test_markdown_has_the_papers_rows_and_figures_exist(report):
    md = (report / "report.md").read_text()
    paper_row = next(line for line in md.splitlines() if "| *paper: MOMA-TD3* | 10 | 500000 | 1966.52 (260.62) |" in line)
    assert "| 3.45e+06 (2.12e+05) | 20.50 (6.43) |" in paper_row and "| — |" in paper_row  # no EU_cs in the paper
    assert "*paper: IND MO-TD3*" in md and "*paper: MOMA-DDPG*" in md and "**holds**" in md
    assert "stratified bootstrap (1000 reps)" in md  # --bootstrap-reps, said where the intervals are
    for png in ("curves_HalfCheetah-2x3_eum.png", "curves_HalfCheetah-2x3_hv.png", "fronts_HalfCheetah-2x3.png",
                *(f"fronts_HalfCheetah-2x3_{a}.png" for a in FINAL)):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png


def test_bootstrap_intervals_are_reproducible_and_leave_numpys_global_rng_alone():
    """rliable resamples with np.random.choice whatever random_state it gets: the intervals once changed from one
    moma-report run to the next. Seeded, they depend on the seed only, and the caller's RNG stream goes on."""
    from moma_ac.studies.statistics import iqm, probability_of_improvement
    a, b = [2.53e6, 2.59e6, 2.96e6, 3.28e6, 3.16e6], [2.32e6, 2.68e6, 0.0]
    runs = []
    for global_seed in (1, 2):
        np.random.seed(global_seed)
        runs.append((iqm({"a": a, "b": b}, reps=300), probability_of_improvement(a, b, reps=300)))
        after = np.random.random()
        np.random.seed(global_seed)
        assert after == np.random.random()  # the global stream as if the bootstrap had not run
    assert runs[0] == runs[1]
    assert iqm({"a": a}, reps=300, seed=1) != iqm({"a": a}, reps=300, seed=0)


def test_band_is_the_t_interval_of_the_mean():
    from moma_ac.studies.statistics import mean_band
    vals = np.array([[1.0, 2.0], [3.0, 2.0], [2.0, 5.0]])
    m, half = mean_band(vals)
    assert m == pytest.approx([2.0, 3.0])
    assert half == pytest.approx(stats.t.ppf(0.975, 2) * vals.std(0, ddof=1) / np.sqrt(3))
    assert mean_band(vals[:1])[1] == pytest.approx([0.0, 0.0])


def test_a_recovered_run_record_counts_in_the_statistics_and_is_marked(tmp_path):
    """A record rebuilt from committed results (done.json "recovered", final row without its front, no
    overestimation samples): its final metrics enter the tables and t-tests, the report names it, and the front
    figures are drawn from the other seeds."""
    root = tmp_path / "study"
    write_runs(root, {})
    d = root / TASK / "ind-td3" / "seed_5"
    d.mkdir()
    (d / "metrics.json").write_text(json.dumps([{"step": 2000, "episode": 2, "eum": 900.0, "eu_cs": 950.0,
                                                  "consistency": 0.9, "hv": 2.8e6, "cardinality": 4, "sparsity": 1e4,
                                                  "wall_s": 7.0}]))
    (d / "done.json").write_text(json.dumps({"recovered": "final row from abc123:summary.csv"}))
    res = run_cli("moma-report", root, "--out", root / "report", "--bootstrap-reps", "200")
    assert res.returncode == 0, res.stderr
    with open(root / "report" / "summary.csv") as f:
        ind = next(r for r in csv.DictReader(f) if r["algo"] == "ind-td3")
    assert int(ind["seeds"]) == 6
    assert float(ind["eum_mean"]) == pytest.approx(np.mean(FINAL["ind-td3"]["eum"] + [900.0]))
    md = (root / "report" / "report.md").read_text()
    assert "- HalfCheetah-2x3 ind-td3 seed 5: final row from abc123:summary.csv" in md
    assert (root / "report" / "fronts_HalfCheetah-2x3_ind-td3.png").is_file()
    assert "utility error" not in (root / "report" / "claims.csv").read_text()  # no run has samples: no claim


def test_the_studys_collected_runs_are_not_ignored_by_git():
    """results/paper-study/run.sh collect copies finished runs there for committing (a `runs/` pattern in
    .gitignore once matched it too, and three finished runs' records never reached git)."""
    import subprocess
    from conftest import REPO
    r = subprocess.run(["git", "check-ignore", "-q", "results/paper-study/runs/HalfCheetah-2x3/moma-td3/seed_1/metrics.json"],
                       cwd=REPO, capture_output=True)
    assert r.returncode == 1, "git ignores results/paper-study/runs/"
    assert subprocess.run(["git", "check-ignore", "-q", "runs/paper-study/x"], cwd=REPO).returncode == 0


def test_the_studys_collect_keeps_records_and_each_moma_runs_final_actor(tmp_path):
    """results/paper-study/run.sh collect: a finished run's records (not its checkpoint) are copied, and a MOMA
    run's final actor is exported as a bundle (a moma-distill teacher in later sessions); rerunning is a no-op."""
    import os
    import subprocess
    from conftest import REPO
    from moma_ac.deploy import bundle
    runs, keep = tmp_path / "runs", tmp_path / "keep"
    for algo in ("moma-td3", "ind-td3"):
        run = runs / "HalfCheetah-2x3" / algo / "seed_0"
        r = run_cli("moma-train", "--task", "HalfCheetah-2x3", "--algo", algo, "--steps", "200", "--seed", "0",
                    "--out", run, "--checkpoint-every", "200", "--max-episode-steps", "100", "--coverage-omegas", "3",
                    "--eval-episodes", "1", "--no-progress")
        assert r.returncode == 0, r.stderr
        (run / "done.json").write_text("{}")
    env = {**os.environ, "RUNS": str(runs), "KEEP": str(keep)}
    group = open("/proc/self/autogroup").read() if os.path.exists("/proc/self/autogroup") else None
    for _ in range(2):
        r = subprocess.run([str(REPO / "results/paper-study/run.sh"), "collect"], env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    if group is not None:  # only training lowers the session's scheduling group: collect ran in ours
        assert open("/proc/self/autogroup").read() == group
    moma, ind = keep / "HalfCheetah-2x3" / "moma-td3" / "seed_0", keep / "HalfCheetah-2x3" / "ind-td3" / "seed_0"
    for d in (moma, ind):
        assert {"config.json", "metrics.csv", "metrics.json", "done.json"} <= {p.name for p in d.iterdir()}
        assert not (d / "checkpoint").exists()
    assert len(bundle.load_team(moma / "bundle")) == 2 and not (ind / "bundle").exists()


def test_report_refuses_a_bootstrap_of_no_resamples(tmp_path):
    res = run_cli("moma-report", tmp_path, "--bootstrap-reps", "0")
    assert res.returncode == 2 and "--bootstrap-reps must be >= 1, got 0" in res.stderr, res.stderr


def test_the_readmes_comparison_table_is_the_studys_summary():
    """The README's table of the paper's comparison says what results/paper-study/summary.csv says: seeds per
    method, EUM mean (std) and HV; a method without finished runs shows a dash."""
    from conftest import REPO
    names = {"moma-td3": "MOMA-TD3", "moma-ddpg": "MOMA-DDPG", "outer-td3": "Outer-loop MA-TD3 (grid 5)",
             "ind-td3": "IND MO-TD3", "moma-td3-shipped": "MOMA-TD3, shipped options"}
    readme = (REPO / "README.md").read_text()
    with open(REPO / "results" / "paper-study" / "summary.csv") as f:
        summary = {r["algo"]: r for r in csv.DictReader(f)
                   if r["task"] == TASK and r["algo"] in names and r.get("records", "all") == "all"}
    for algo, name in names.items():
        row = next(line for line in readme.splitlines() if line.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        r = summary.get(algo)
        if r is None:
            assert cells[1:4] == ["0", "—", "—"], row
            continue
        n, eum, hv = int(r["seeds"]), float(r["eum_mean"]), float(r["hv_mean"])
        mant, exp = f"{hv:.2e}".split("e+")
        want_hv = f"{mant}e{int(exp)}"
        if n == 1:
            assert cells[1:4] == ["1", f"{eum:.2f}", want_hv], row
        else:
            assert cells[1] == str(n) and cells[2] == f"{eum:.2f} ({float(r['eum_std']):.2f})", row
            assert cells[3].startswith(want_hv + " ("), row
