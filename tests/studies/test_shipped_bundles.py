"""The bundles shipped in bundles/: moma-eval reproduces the metrics recorded next to them, and the
deployed ROS stack gives each one's offline returns and shows the speed/energy trade-off when omega
changes."""
import json
import subprocess

import numpy as np
import pytest

from moma_ac.core.metrics import NAMES, derived_metrics

from background import SHIPPED, finished, recorded_figures
from conftest import BIN, REPO
from ros_graph import Listener, Processes, fresh_domain_id, policy_cmd, sim_cmd


def test_the_three_bundles_are_shipped_with_their_records():
    assert [p.name for p in SHIPPED] == ["HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"]
    for b in SHIPPED:
        for f in ("metrics.json", "front.png", "per_omega.png", "TRAINING.md"):
            assert (b / f).is_file(), (b, f)
        manifest, recorded = json.loads((b / "manifest.json").read_text()), json.loads((b / "metrics.json").read_text())
        # recorded before consistency_gap existed: derived from their eum and eu_cs (consistency unchanged: eu_cs > 0)
        manifest_metrics, recorded = derived_metrics(manifest["metrics"]), derived_metrics(recorded)
        assert {k: manifest_metrics[k] for k in NAMES} == {k: recorded[k] for k in NAMES}, b
        assert f"eum {recorded['eum']:.2f}" in (b / "TRAINING.md").read_text(), b


def test_the_readme_table_shows_each_bundles_recorded_figures():
    readme = (REPO / "README.md").read_text()
    for b in SHIPPED:
        m = json.loads((b / "metrics.json").read_text())
        row = next(line for line in readme.splitlines() if line.startswith(f"| `{b.name}` |"))
        cells = [c.strip() for c in row.split("|")[1:-1]]
        # report protocol (the bundle's metrics.json) / held-out protocol (results/heldout, issue 40 item 2)
        h = json.loads((REPO / "results" / "heldout" / f"{b.name}.json").read_text())
        assert h["protocol"] == "heldout" and h["task_id"] == b.name
        assert cells[2] == f"{m['eum']:.2f} / {h['eum']:.2f}" and cells[3] == f"{m['eu_cs']:.2f}", b.name
        assert cells[4] == f"{m['consistency']:.3f} / {h['consistency']:.3f} ({h['consistency_debiased']:.3f})", b.name
        report_hv, heldout_hv = (float(x) for x in cells[5].split(" / "))
        assert report_hv == pytest.approx(m["hv"], rel=5e-4) and heldout_hv == pytest.approx(h["hv"], rel=5e-4), b.name


# AVX2 vs AVX512 figures of the shipped bundles: eum, eu_cs, consistency, hv differ by up to 6% (Walker2d eum);
# cardinality and sparsity by more (Hopper: 3 vs 4 points, sparsity 2.25e4 vs 1.82e4), so those are not compared
OTHER_CPU_REL = 0.10
OTHER_CPU_KEYS = ("eum", "eu_cs", "consistency", "hv")


@pytest.mark.parametrize("bundle", [pytest.param(b, marks=pytest.mark.background(f"eval:{b.name}"), id=b.name)
                                    for b in SHIPPED])
def test_moma_eval_reproduces_recorded_metrics(bundle):
    """Exactly (1e-9) on a kind of CPU the figures were recorded on (the bundle's eval_cpu, or a reproduction
    recorded with moma-eval --record-reproduction): torch's kernels round differently per instruction set and the
    episodes then diverge, so on another kind only within OTHER_CPU_REL. moma-eval runs in the background from
    the start of the suite (tests/helpers/background.py), at the thread count the figures were measured at."""
    cpu, recorded, expected = recorded_figures(bundle)
    got = json.loads((finished(f"eval:{bundle.name}") / "result.json").read_text())
    assert set(NAMES) <= set(derived_metrics(recorded))
    if expected is None:
        print(f"{bundle.name}: no figures recorded on {cpu}: {', '.join(OTHER_CPU_KEYS)} within {OTHER_CPU_REL:.0%}")
    for k in NAMES if expected is not None else OTHER_CPU_KEYS:
        want, rel = ((derived_metrics(expected)[k], 1e-9) if expected is not None
                     else (derived_metrics(recorded)[k], OTHER_CPU_REL))
        assert got[k] == pytest.approx(want, rel=rel), (k, cpu)


def test_ros_stack_on_shipped_bundle_moves_the_trade_off(tmp_path):
    bundle = REPO / "bundles" / "HalfCheetah-2x3"
    dom = fresh_domain_id()
    procs, lis = Processes(dom, tmp_path), Listener(dom, n_agents=2)
    try:
        returns = {}
        for omega in ((1.0, 0.0), (0.0, 1.0)):
            n = len(lis.episodes)
            # the sim first, and its episode topic seen by the listener before the agents start: once they
            # answer, 2 x 300 lockstep steps can end (and the sim exit) sooner than a late discovery
            sim = procs.start(f"sim_{omega[0]}", sim_cmd(episodes=2, max_episode_steps=300, seed=1, preference=list(omega)))
            lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
            for i in range(2):
                procs.start(f"agent_{i}_{omega[0]}", policy_cmd(bundle, i, initial_preference=list(omega)))
            lis.wait_for(lambda: len(lis.episodes) == n + 2, 120, f"2 episodes with omega {omega}")
            assert sim.wait(timeout=30) == 0
            for i in range(2):
                proc = procs.procs[f"agent_{i}_{omega[0]}"]
                proc.send_signal(2)
                proc.wait(timeout=20)
            returns[omega] = np.mean([e["return"] for e in lis.episodes[n:]], axis=0)
        speed, energy = returns[(1.0, 0.0)], returns[(0.0, 1.0)]
        assert speed[0] > energy[0]  # faster forward with omega (1, 0)
        assert energy[1] > speed[1]  # lower control cost (less negative) with omega (0, 1)
    finally:
        lis.close()
        procs.close()


@pytest.mark.parametrize("bundle", SHIPPED, ids=lambda b: b.name)
def test_ros_stack_on_each_shipped_bundle_returns_the_offline_evaluations_returns(tmp_path, bundle):
    """Every shipped bundle, not only a fixture's: the sim and one policy node per agent (its agent count,
    its task) in lockstep give the offline per-message evaluation's returns, at an omega inside the simplex."""
    from conftest import offline_returns
    manifest = json.loads((bundle / "manifest.json").read_text())
    task, n_agents, d = manifest["task_id"], len(manifest["agents"]), manifest["omega_dim"]
    omega, seed, steps = [1.0 / d] * d, 3, 300
    dom = fresh_domain_id()
    procs, lis = Processes(dom, tmp_path), Listener(dom, n_agents=n_agents)
    try:
        sim = procs.start("sim", sim_cmd(task=task, episodes=1, max_episode_steps=steps, seed=seed, preference=omega))
        lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
        for i in range(n_agents):
            procs.start(f"agent_{i}", policy_cmd(bundle, i, initial_preference=omega))
        lis.wait_for(lambda: len(lis.episodes) == 1, 120, "one episode")
        assert sim.wait(timeout=30) == 0
        episode = lis.episodes[0]
        assert episode["deadline_misses"] == [0] * n_agents and episode["task"] == task
    finally:
        lis.close()
        procs.close()
    np.testing.assert_allclose([episode["return"]], offline_returns(bundle, omega, [seed], steps, task=task),
                               rtol=0, atol=1e-9)


def test_episodes_per_omega_script_reports_each_omegas_episode_lengths(tmp_path):
    script = [str(BIN / "python"), str(REPO / "scripts" / "episodes_per_omega.py")]
    r = subprocess.run([*script, str(REPO / "bundles" / "Hopper-3x1"), "--omegas", "3", "--seeds", "10000",
                        "--max-steps", "20"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if "omega_0" in line]
    assert [line.split(":")[0].strip() for line in rows] == ["omega_0 1.00", "omega_0 0.50", "omega_0 0.00"]
    assert all("steps [20]" in line for line in rows), rows  # no fall in 20 steps: the cap ends each one
    assert "playing alone" in r.stderr and "3/3" in r.stderr, r.stderr  # progress over the omegas, on stderr
    bad = subprocess.run([*script, str(tmp_path / "missing")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "is not a directory" in bad.stderr and "Traceback" not in bad.stderr


def test_episodes_per_omega_scores_each_omegas_policy_against_the_best_under_each_discount(tmp_path):
    script = [str(BIN / "python"), str(REPO / "scripts" / "episodes_per_omega.py")]
    r = subprocess.run([*script, str(REPO / "bundles" / "Walker2d-2x3"), "--omegas", "3", "--seeds", "10000",
                        "--max-steps", "30", "--gammas", "0.9", "1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    table = r.stdout[r.stdout.index("1 - regret"):].splitlines()
    rows = [line.split() for line in table if line.strip().startswith(("1.00", "0.50", "0.00"))]
    assert [row[0] for row in rows] == ["1.00", "0.50", "0.00"], r.stdout
    scores = [float(row[i]) for row in rows for i in (1, 3)]  # "0.50  0.97 (1.0)  1.00 (0.5)"
    assert all(s <= 1.0 for s in scores) and any(s == 1.0 for s in scores), r.stdout  # the best scores 1
    cheetah = subprocess.run([*script, str(REPO / "bundles" / "HalfCheetah-2x3"), "--omegas", "2", "--max-steps", "5",
                             "--gammas", "1"], capture_output=True, text=True, timeout=120)
    assert cheetah.returncode == 0 and "1 - regret" in cheetah.stdout, cheetah.stderr


def test_episodes_per_omega_at_given_omegas_counts_the_falls(tmp_path):
    script = [str(BIN / "python"), str(REPO / "scripts" / "episodes_per_omega.py")]
    r = subprocess.run([*script, str(REPO / "bundles" / "Walker2d-2x3"), "--omega0", "0.727", "0.9", "--seeds-from",
                        "10000", "--episodes", "3", "--max-steps", "300"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "seeds [10000, 10001, 10002]" in r.stdout
    rows = [line for line in r.stdout.splitlines() if "omega_0" in line]
    assert [line.split(":")[0].strip() for line in rows] == ["omega_0 0.727", "omega_0 0.900"]
    for line in rows:  # the falls are the episodes that ended before the cap
        steps = json.loads(line[line.index("steps ") + 6:line.index("]") + 1])
        assert len(steps) == 3 and line.endswith(f"falls {sum(s < 300 for s in steps)}/3"), line
    for bad, message in ((["--omega0", "1.5"], "in [0, 1]"), (["--seeds-from", "5"], "go together")):
        out = subprocess.run([*script, str(REPO / "bundles" / "Walker2d-2x3"), *bad], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_episodes_per_omega_batched_plays_as_the_evaluation_does():
    """--batched steps every episode together, as moma-eval does: the same returns as evaluate() for those seeds
    (one at a time is a policy node's way; on a chaotic gait the two can part)."""
    from moma_ac.core.evaluation import bundle_team_policy, evaluate
    script = [str(BIN / "python"), str(REPO / "scripts" / "episodes_per_omega.py")]
    walker = str(REPO / "bundles" / "Walker2d-2x3")
    r = subprocess.run([*script, walker, "--omegas", "3", "--seeds-from", "10000", "--episodes", "3", "--max-steps",
                        "300", "--batched"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if "omega_0" in line]
    printed = [json.loads(line[line.index("returns ") + 8:line.index("], falls") + 1]) for line in rows]
    cs = evaluate(bundle_team_policy(walker), "Walker2d-2x3", n_weights=3, episodes_per_weight=3, seed=10000,
                  max_episode_steps=300, n_utility_weights=0)
    np.testing.assert_allclose(printed, np.round(cs.returns, 1), rtol=0, atol=0.051)
    for line in rows:
        steps = json.loads(line[line.index("steps ") + 6:line.index("]") + 1])
        assert len(steps) == 3 and line.endswith(f"falls {sum(s < 300 for s in steps)}/3"), line
    both = subprocess.run([*script, walker, "--omegas", "3", "--seeds-from", "10000", "--episodes", "3", "--max-steps",
                           "300", "--compare"], capture_output=True, text=True, timeout=120)
    assert both.returncode == 0, both.stderr
    pairs = [line.split(" | batched: ") for line in both.stdout.splitlines() if "omega_0" in line]
    batched_run = [f"steps {row[row.index('steps ') + 6:row.index(']') + 1]}, {row[row.index('falls '):]}" for row in rows]
    assert [batched for _, batched in pairs] == batched_run  # its batched half is the --batched run
    alone = [json.loads(a[a.index("steps ") + 6:a.index("]") + 1]) for a, _ in pairs]
    together = [json.loads(b[6:b.index("]") + 1]) for _, b in pairs]
    fell, fell_batched = np.array(alone) < 300, np.array(together) < 300
    assert both.stdout.splitlines()[-1] == (f"falls one at a time {fell.sum()}, batched {fell_batched.sum()}, of 9 "
                                            f"episodes; the fall differs in {(fell != fell_batched).sum()}, the length "
                                            f"in {(np.array(alone) != np.array(together)).sum()}")
    for flags in (["--gammas", "1"], ["--compare"]):
        bad = subprocess.run([*script, walker, "--batched", *flags], capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and "not with --batched" in bad.stderr and "Traceback" not in bad.stderr


def _heldout_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location("heldout_coverage", REPO / "scripts" / "heldout_coverage.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_heldout_coverage_scores_the_recorded_choice_on_other_episodes():
    from moma_ac.core.metrics import expected_utility
    chosen_value = _heldout_module().chosen_value
    uw = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    # point 1 looked best at (1, 0) on the recorded episodes (a lucky draw); measured again it is not
    recorded = np.array([[10.0, 0.0], [12.0, 0.0], [0.0, 10.0]])
    again = np.array([[10.0, 0.0], [4.0, 0.0], [0.0, 10.0]])
    assert chosen_value(uw, recorded, again) == pytest.approx((4.0 + 2.0 + 10.0) / 3)  # point 1 at (1, 0), (.5, .5)
    assert expected_utility(again, weights=uw) == pytest.approx((10.0 + 5.0 + 10.0) / 3)
    rng = np.random.default_rng(0)  # chosen and measured on the same episodes: EU_cs itself
    returns, weights = rng.normal(size=(20, 2)), rng.dirichlet([1, 1], size=7)
    assert chosen_value(weights, returns, returns) == pytest.approx(expected_utility(returns, weights=weights))


def test_heldout_coverage_script_runs_on_a_bundle_and_refuses_moma_evals_own_starts(tmp_path):
    script = [str(BIN / "python"), str(REPO / "scripts" / "heldout_coverage.py")]
    bundle = str(REPO / "bundles" / "HalfCheetah-2x3")
    r = subprocess.run([*script, bundle, "--episodes", "1", "--max-steps", "5"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    recorded = json.loads((REPO / "bundles" / "HalfCheetah-2x3" / "metrics.json").read_text())
    assert f"eum {recorded['eum']:.2f}" in r.stdout and "held-out starts: eum" in r.stdout
    assert "the recorded choice of front points, held-out starts: eu_cs" in r.stdout
    for bad, message in ((["--seed", "10000"], "moma-eval's own"), (["--episodes", "0"], ">= 1")):
        out = subprocess.run([*script, bundle, *bad], capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr
    missing = subprocess.run([*script, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "metrics.json is missing" in missing.stderr
