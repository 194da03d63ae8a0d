"""GPI distillation (moma_ac.studies.distill, moma-distill): which omega's behaviour each omega is taught, the teacher
rebuilt from a bundle, a real (tiny) DAgger run, and the CLI's bundle and card."""
import json

import numpy as np
import pytest
import torch

from conftest import run_cli
from moma_ac.deploy import bundle
from moma_ac.studies.distill import (DistillConfig, TargetMap, actor_fn, actor_from_team, by_source, distill, play,
                             play_by_source)
from moma_ac.util.errors import MomaError
from moma_ac.core.evaluation import EnvPool

# five candidate omegas; the middle one's policy falls (returns (1, 1))
WEIGHTS = np.array([[1, 0], [0.75, 0.25], [0.5, 0.5], [0.25, 0.75], [0, 1]], dtype=np.float64)
VALUES = np.array([[10, 0], [8, 1], [1, 1], [3, 7], [0, 10]], dtype=np.float64)


def test_a_failing_omega_is_taught_the_acceptable_behaviour_nearest_its_own():
    # at (0.5, 0.5): utilities 5, 4.5, 1, 5, 5; tolerance 0.15 accepts >= 4.25: candidates 0, 1, 3, 4, and (1, 1) is
    # nearest (ranges scaled) to candidate 3's (3, 7): the smallest change of behaviour that is good enough
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.15)(np.array([[0.5, 0.5]]))
    assert not kept[0] and np.allclose(target[0], [0.25, 0.75])
    # tolerance 0: only the best under w is acceptable; at (0.6, 0.4) (nearest: the fallen (0.5, 0.5)) that is
    # (1, 0)'s behaviour (utilities 6, 5.2, 1, 4.6, 4)
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.0)(np.array([[0.6, 0.4]]))
    assert not kept[0] and np.allclose(target[0], [1, 0])


def test_an_omega_within_tolerance_keeps_its_own_conditioning():
    w = np.array([[0.74, 0.26]])  # nearest candidate (0.75, 0.25): utility 6.18 against the best 7.4
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.2)(w)  # accepts >= 5.92
    assert kept[0] and np.array_equal(target[0], w[0].astype(np.float32))
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.15)(w)  # accepts >= 6.29: only (1, 0)
    assert not kept[0] and np.allclose(target[0], [1, 0])


def test_an_absolute_tolerance_keeps_own_behaviour_where_a_share_of_the_best_is_too_little():
    # at (0.5, 0.5) the fallen (1, 1) is worth 1 against the best 5: 0.15 * 5 = 0.75 is not enough, 0.75 + 3.5 is
    w = np.array([[0.5, 0.5]])
    _, _, kept = TargetMap(WEIGHTS, VALUES, 0.15, tolerance_abs=3.0)(w)  # accepts >= 1.25
    assert not kept[0]
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.15, tolerance_abs=3.5)(w)  # accepts >= 0.75
    assert kept[0] and np.array_equal(target[0], w[0].astype(np.float32))
    target, _, kept = TargetMap(WEIGHTS, VALUES, 0.0, tolerance_abs=4.0)(w)  # the absolute part alone: >= 1
    assert kept[0]
    with pytest.raises(MomaError, match="tolerance_abs is utility units >= 0"):
        DistillConfig(tolerance_abs=-1.0).check()


def test_every_target_is_acceptable_under_its_omega():
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.ones(2), 500)
    for tol, tol_abs in ((0.0, 0.0), (0.05, 0.0), (0.3, 0.0), (0.0, 2.0), (0.05, 1.0)):
        target, _, kept = TargetMap(WEIGHTS, VALUES, tol, tolerance_abs=tol_abs)(w)
        row = np.argmin(((target[:, None] - WEIGHTS[None]) ** 2).sum(-1), axis=1)  # the candidate taught (or nearest)
        utility, best = (w * VALUES[row]).sum(1), (w @ VALUES.T).max(1)
        assert np.all(utility >= best - tol * np.abs(best) - tol_abs - 1e-9)
        assert np.array_equal(kept, np.all(target == w.astype(np.float32), axis=1))


def test_a_second_teachers_candidates_compete_and_own_behaviour_stays_the_first_teachers():
    # teacher 1 = teacher 0 except that its (0.5, 0.5) policy does not fall: (6, 6)
    values_1 = VALUES.copy()
    values_1[2] = [6, 6]
    targets = TargetMap(np.concatenate([WEIGHTS, WEIGHTS]), np.concatenate([VALUES, values_1]), 0.15,
                        np.repeat([0, 1], len(WEIGHTS)))
    # at (0.5, 0.5) the own behaviour is teacher 0's fallen (1, 1); only teacher 1's (6, 6) is acceptable (>= 5.1):
    # the same omega, from the other teacher, so not kept
    target, source, kept = targets(np.array([[0.5, 0.5], [1.0, 0.0]]))
    assert np.allclose(target[0], [0.5, 0.5]) and source[0] == 1 and not kept[0]
    assert kept[1] and source[1] == 0 and np.allclose(target[1], [1, 0])  # both have (10, 0): keep the first's
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(2), 300)
    target, source, kept = targets(w)
    taught = np.array([np.argmin(((targets.weights[targets.sources == k] - t) ** 2).sum(-1)) + k * len(WEIGHTS)
                       for t, k in zip(target, source)])
    utility, best = (w * targets.values[taught]).sum(1), (w @ targets.values.T).max(1)
    assert np.all(utility >= best - 0.15 * np.abs(best) - 1e-9) and set(source) == {0, 1}
    assert np.all(source[kept] == 0)


def test_by_source_and_play_by_source_give_each_row_its_own_teacher(actor_and_bundle, cheetah_spec):
    first, _ = actor_and_bundle
    torch.manual_seed(11)
    from moma_ac.core.networks import MultiHeadActor
    s = cheetah_spec
    second = MultiHeadActor(s.obs_dim, s.act_dims, s.n_objectives, (32,))
    w = np.array([[1, 0], [0.5, 0.5], [0.2, 0.8], [0, 1]], dtype=np.float32)
    source = np.array([1, 0, 1, 0])
    obs, episode, returns = play_by_source([first, second], source, EnvPool(s.task_id, 12).take(4), w, [5, 6, 7, 8])
    for k, actor in enumerate([first, second]):  # each teacher's episodes as it plays them alone, in one batch
        mine = np.flatnonzero(source == k)
        alone_obs, alone_episode, alone_returns = play(actor, EnvPool(s.task_id, 12).take(2), w[mine], [5 + int(b) for b in mine])
        assert np.array_equal(obs[np.isin(episode, mine)], alone_obs)
        assert np.array_equal(episode[np.isin(episode, mine)], mine[alone_episode])
        assert np.array_equal(returns[mine], alone_returns)
    src = np.where(np.arange(len(obs)) % 3 == 0, 1, 0)
    label = by_source([lambda o, v: first(torch.from_numpy(o), torch.from_numpy(v)).detach().numpy(),
                       lambda o, v: second(torch.from_numpy(o), torch.from_numpy(v)).detach().numpy()],
                      src, obs, w[episode])
    with torch.no_grad():
        want = np.where(src[:, None, None] == 1, second(torch.from_numpy(obs), torch.from_numpy(w[episode])).numpy(),
                        first(torch.from_numpy(obs), torch.from_numpy(w[episode])).numpy())
    np.testing.assert_allclose(label, want, rtol=0, atol=1e-6)


def test_teacher_rebuilt_from_a_bundle_is_the_exported_actor(actor_and_bundle, cheetah_spec):
    actor, path = actor_and_bundle
    rebuilt = actor_from_team(bundle.load_team(path))
    obs, w = torch.randn(64, cheetah_spec.n_agents, cheetah_spec.obs_dim), torch.distributions.Dirichlet(torch.ones(2)).sample((64,))
    with torch.no_grad():
        assert torch.equal(rebuilt(obs, w), actor(obs, w))


def test_independent_actors_are_refused(tmp_path, cheetah_spec):
    from moma_ac.core.algos.ind_td3 import IndependentActors
    from moma_ac.core.networks import MultiHeadActor
    s = cheetah_spec
    actors = IndependentActors([MultiHeadActor(s.obs_dim, (a,), s.n_objectives, (16,)) for a in s.act_dims])
    path = bundle.export(actors, s, tmp_path / "ind", algorithm="ind-td3", steps=0, seed=0)
    with pytest.raises(MomaError, match="different trunks"):
        actor_from_team(bundle.load_team(path))


def test_distilled_student_acts_as_the_teacher_at_its_target_omegas(actor_and_bundle, cheetah_spec):
    actor, _ = actor_and_bundle
    cfg = DistillConfig(tolerance=0.0, candidates=5, candidate_episodes=1, iterations=3, episodes=6, epochs=30,
                        max_episode_steps=25, learning_rate=1e-3)
    before = [p.detach().clone() for p in actor.parameters()]
    student, targets, log = distill(actor, cheetah_spec.task_id, cfg, progress=False)
    assert all(torch.equal(a, b) for a, b in zip(before, actor.parameters()))  # the teacher is not changed
    assert [r["played_by"] for r in log] == ["teacher at the target omegas", "student", "student"]
    assert log[-1]["samples"] > log[0]["samples"] > 0
    # fresh omegas and start states: the student at w against the teacher at target(w), on the teacher's states
    w = np.array([[1, 0], [0.6, 0.4], [0.3, 0.7], [0, 1]], dtype=np.float32)
    target_w, _, kept = targets(w)
    assert not kept.all()  # something to learn (tolerance 0 keeps only omegas whose own behaviour is the best)
    obs, episode, _ = play(actor, EnvPool(cheetah_spec.task_id, 25).take(4), target_w, [777, 778, 779, 780])
    o = torch.from_numpy(obs)
    with torch.no_grad():
        label = actor(o, torch.from_numpy(target_w[episode]))
        err_student = ((student(o, torch.from_numpy(w[episode])) - label) ** 2).mean().item()
        err_teacher = ((actor(o, torch.from_numpy(w[episode])) - label) ** 2).mean().item()
    assert err_student < 0.5 * err_teacher, (err_student, err_teacher)


def test_moma_distill_writes_an_evaluated_bundle_with_its_card(actor_and_bundle, tmp_path):
    _, path = actor_and_bundle
    out = tmp_path / "distilled"
    tiny = ["--candidates", "4", "--candidate-episodes", "1", "--iterations", "2", "--episodes", "3",
            "--max-episode-steps", "15", "--no-progress"]
    r = run_cli("moma-distill", path, "--out", out, "--tolerance", "0.05", "--tolerance-abs", "1.5", *tiny)
    assert r.returncode == 0, r.stderr
    assert "teacher:   eum=" in r.stdout and "distilled: eum=" in r.stdout
    m = bundle.read_manifest(out)
    assert m["training"]["config"]["distillation"]["tolerance"] == 0.05
    assert m["training"]["config"]["distillation"]["tolerance_abs"] == 1.5
    assert m["metrics"]["eval_max_episode_steps"] == 15 and len(bundle.load_team(out)) == 2
    recorded = json.loads((out / "metrics.json").read_text())
    assert len(recorded["utility_returns"]) == 50 and recorded["eum"] == m["metrics"]["eum"]
    card = (out / "TRAINING.md").read_text()
    assert "## GPI distillation (moma-distill)" in card and f"moma-distill {path} --out {out}" in card
    assert "| eum |" in card and (out / "per_omega.png").stat().st_size > 10_000
    taught = json.loads((out / "distillation.json").read_text())
    assert len(taught["candidate_returns"]) == 4 and len(taught["utility_targets"]) == 50 and len(taught["rounds"]) == 2
    for bad, msg in ((["--tolerance", "1.5"], "tolerance is a share in [0, 1)"),
                     (["--iterations", "0"], "iterations must be >= 1")):
        r = run_cli("moma-distill", path, "--out", tmp_path / "x", *bad)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = run_cli("moma-distill", path, "--out", path)
    assert r.returncode == 2 and "must not be a teacher bundle" in r.stderr


def test_moma_distill_with_two_teachers_records_both(actor_and_bundle, second_bundle, tmp_path):
    from moma_ac.core import testbed
    from moma_ac.core.networks import MultiHeadActor
    _, path = actor_and_bundle
    out = tmp_path / "union"
    tiny = ["--candidates", "3", "--candidate-episodes", "1", "--iterations", "1", "--episodes", "4", "--tolerance",
            "0", "--max-episode-steps", "12", "--no-progress"]
    r = run_cli("moma-distill", path, second_bundle, "--out", out, *tiny)
    assert r.returncode == 0, r.stderr
    assert f"teacher {second_bundle}: eum=" in r.stdout
    taught = json.loads((out / "distillation.json").read_text())
    assert taught["teachers"] == [str(path), str(second_bundle)] and taught["candidate_teachers"] == [0, 0, 0, 1, 1, 1]
    assert set(taught["utility_target_teachers"]) <= {0, 1} and len(taught["other_teachers_metrics"]) == 1
    assert bundle.read_manifest(out)["training"]["config"]["distillation"]["other_teachers"] == [str(second_bundle)]
    card = (out / "TRAINING.md").read_text()
    assert f"moma-distill {path} {second_bundle} --out {out}" in card and f"| metric | teacher | `{second_bundle}` | distilled |" in card
    walker = testbed.task_spec("Walker2d-2x3")
    other = bundle.export(MultiHeadActor(walker.obs_dim, walker.act_dims, walker.n_objectives, (16,)), walker,
                          tmp_path / "walker", algorithm="moma-td3", steps=0, seed=0)
    r = run_cli("moma-distill", path, other, "--out", tmp_path / "x", *tiny)
    assert r.returncode == 2 and "is a Walker2d-2x3 bundle, the first teacher a HalfCheetah-2x3 one" in r.stderr, r.stderr
    r = run_cli("moma-distill", path, second_bundle, "--out", second_bundle)
    assert r.returncode == 2 and "must not be a teacher bundle" in r.stderr


def test_omega_relabel_adds_labelled_omegas_per_visited_state(actor_and_bundle, cheetah_spec):
    actor, _ = actor_and_bundle
    base = dict(candidates=3, candidate_episodes=1, iterations=1, episodes=2, epochs=1, max_episode_steps=10)
    _, _, plain = distill(actor, cheetah_spec.task_id, DistillConfig(**base), progress=False)
    _, _, dense = distill(actor, cheetah_spec.task_id, DistillConfig(**base, omega_relabel=2), progress=False)
    assert dense[0]["samples"] == 3 * plain[0]["samples"] == 3 * 20  # the same episodes (2 x 10 steps), 3 omegas each
    assert dense[0]["mean_utility"] == plain[0]["mean_utility"]
    with pytest.raises(MomaError, match="omega_relabel must be >= 0"):
        DistillConfig(omega_relabel=-1).check()


def test_play_noise_perturbs_the_played_actions_only(actor_and_bundle, cheetah_spec):
    """DART: the played actions get N(0, std) noise from the given generator, so episodes from the same starts
    leave the noiseless ones after their first step; the candidates (the target map) are measured noiselessly."""
    actor, _ = actor_and_bundle
    s = cheetah_spec
    obs = np.random.default_rng(0).standard_normal((6, s.n_agents, s.obs_dim)).astype(np.float32)
    w = np.full((6, 2), 0.5, dtype=np.float32)
    clean = actor_fn(actor)(obs, w)
    noisy = actor_fn(actor, (0.1, np.random.default_rng(3)))(obs, w)
    np.testing.assert_allclose(noisy - clean, np.random.default_rng(3).normal(0.0, 0.1, clean.shape), rtol=0, atol=1e-6)
    seeds, play_w = [5, 6], np.array([[1, 0], [0.3, 0.7]], dtype=np.float32)
    plain_obs, plain_episode, _ = play(actor, EnvPool(s.task_id, 12).take(2), play_w, seeds)
    noisy_obs, noisy_episode, _ = play(actor, EnvPool(s.task_id, 12).take(2), play_w, seeds, (0.1, np.random.default_rng(3)))
    assert np.array_equal(plain_episode, noisy_episode)  # HalfCheetah cannot fall: the same 12 steps each
    assert np.array_equal(plain_obs[:2], noisy_obs[:2]) and not np.allclose(plain_obs[2:], noisy_obs[2:])
    base = dict(candidates=3, candidate_episodes=1, iterations=2, episodes=2, epochs=1, max_episode_steps=10)
    _, plain_targets, plain = distill(actor, s.task_id, DistillConfig(**base), progress=False)
    _, noisy_targets, noisy_log = distill(actor, s.task_id, DistillConfig(**base, play_noise=0.2), progress=False)
    assert np.array_equal(plain_targets.values, noisy_targets.values)
    assert [r["samples"] for r in noisy_log] == [r["samples"] for r in plain] == [20, 40]
    assert all(a["mean_utility"] != b["mean_utility"] for a, b in zip(noisy_log, plain))
    with pytest.raises(MomaError, match="play_noise is an action std >= 0"):
        DistillConfig(play_noise=-0.1).check()


def test_gpi_bound_script_scores_the_teacher_and_the_teacher_at_the_targets(actor_and_bundle, tmp_path):
    import subprocess

    from conftest import BIN, REPO
    _, path = actor_and_bundle
    script = [str(BIN / "python"), str(REPO / "scripts" / "gpi_bound.py")]
    r = subprocess.run([*script, str(path), "--candidates", "3", "--candidate-episodes", "1", "--max-episode-steps", "10"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    *lines, shares = r.stdout.splitlines()
    assert [line.split(":")[0].strip() for line in lines] == ["teacher", "teacher at the targets"]
    assert all("eum=" in line and "consistency=" in line for line in lines)
    assert shares.startswith(f"the 50 EUM omegas' targets by teacher: {path}: 50 (")  # one teacher plays them all
    bad = subprocess.run([*script, str(path), "--tolerance", "2"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "gpi_bound: error: tolerance is a share" in bad.stderr
    bad = subprocess.run([*script, str(path), "--tolerance-abs", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "gpi_bound: error: tolerance_abs is utility units >= 0" in bad.stderr


def report_protocol_starts_and_omegas(d: int):
    """Every reset seed and every omega the report protocol (the recorded figures) uses, at its defaults."""
    from moma_ac.core.evaluation import REPORT
    omegas = np.concatenate([REPORT.coverage_omegas(d), REPORT.utility_omegas(d)])
    return set(REPORT.seeds()), omegas


def test_distillation_never_scores_on_the_report_protocols_starts_or_omegas(actor_and_bundle, cheetah_spec,
                                                                             monkeypatch):
    """The rule of issue 40: every choice the distillation makes (its candidates' scores, the teacher and omega each
    target is taught) comes from the selection protocol. Instrumented: every env reset's seed during distill() and
    every omega its scoring evaluates (core.evaluation.run_episodes, which evaluate() steps; DAgger play goes through
    studies.distill's own binding) must miss the report protocol's starts and omegas."""
    from moma_ac.core import evaluation, testbed
    actor, _ = actor_and_bundle
    seeds, scored = [], []
    reset = testbed.MomaEnv.reset_arrays

    def recording_reset(self, seed=None):
        seeds.append(seed)
        return reset(self, seed=seed)

    episodes = evaluation.run_episodes

    def recording_episodes(policy, envs, weights, seeds_, visit=None):
        scored.append(np.asarray(weights, dtype=np.float64))
        return episodes(policy, envs, weights, seeds_, visit)

    monkeypatch.setattr(testbed.MomaEnv, "reset_arrays", recording_reset)
    monkeypatch.setattr(evaluation, "run_episodes", recording_episodes)
    cfg = DistillConfig(candidates=100, candidate_episodes=2, iterations=2, episodes=3, epochs=1, max_episode_steps=3)
    distill(actor, cheetah_spec.task_id, cfg, progress=False)
    report_seeds, report_omegas = report_protocol_starts_and_omegas(cheetah_spec.n_objectives)
    assert seeds and None not in seeds
    assert not set(seeds) & report_seeds, sorted(set(seeds) & report_seeds)
    scored = np.concatenate(scored)
    assert len(scored) == 100 * 2  # the candidates' episodes, all of them seen
    nearest = np.abs(scored[:, None] - report_omegas[None]).max(-1).min()
    assert nearest > 1e-6, f"a scored omega is a report omega ({nearest})"
