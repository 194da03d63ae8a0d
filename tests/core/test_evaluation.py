import numpy as np
import pytest

from moma_ac.core import metrics
from moma_ac.core.evaluation import evaluate
from moma_ac.deploy.omega import equally_spaced


class CountingPolicy:
    """Deterministic numpy policy that records every omega it is asked about."""

    def __init__(self):
        self.calls, self.first_batch = 0, None

    def __call__(self, obs, w):
        self.calls += 1
        if self.first_batch is None:
            self.first_batch = w.copy()
        return np.tanh(obs[:, :, :3] * (w[:, :1, None] - 0.5))


def test_protocol_counts_and_one_call_per_step():
    pol = CountingPolicy()
    cs = evaluate(pol, "HalfCheetah-2x3", n_weights=7, episodes_per_weight=3, max_episode_steps=25, n_utility_weights=0)
    assert cs.weights.shape == (7, 2) and cs.episode_returns.shape == (7, 3, 2) and cs.returns.shape == (7, 2)
    assert len(pol.first_batch) == 21  # all 21 episodes in one batch
    assert len(np.unique(pol.first_batch, axis=0)) == 7
    assert pol.calls == 25  # one batched call per step, not per episode
    np.testing.assert_allclose(cs.returns, cs.episode_returns.mean(1))
    assert len(cs.front) >= 1 and set(map(tuple, cs.front)) <= set(map(tuple, cs.returns))


def test_batched_equals_one_at_a_time():
    a = evaluate(CountingPolicy(), "Hopper-3x1", n_weights=4, episodes_per_weight=2, max_episode_steps=40)
    b = evaluate(CountingPolicy(), "Hopper-3x1", n_weights=4, episodes_per_weight=2, max_episode_steps=40,
                 batch_size=1)
    np.testing.assert_array_equal(a.episode_returns, b.episode_returns)


def test_episodes_use_distinct_start_states():
    cs = evaluate(CountingPolicy(), "HalfCheetah-2x3", n_weights=1, episodes_per_weight=3, max_episode_steps=10)
    assert len(np.unique(cs.episode_returns[0], axis=0)) == 3


def test_parallel_workers_give_the_same_coverage_set(actor_and_bundle):
    import functools

    from moma_ac.core.evaluation import bundle_team_policy
    _, path = actor_and_bundle
    import torch
    kw = dict(n_weights=4, episodes_per_weight=2, max_episode_steps=30)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # workers run 1 thread each
    try:
        one = evaluate(bundle_team_policy(str(path)), "HalfCheetah-2x3", **kw)
    finally:
        torch.set_num_threads(threads)
    factory = functools.partial(bundle_team_policy, str(path))
    two = evaluate(None, "HalfCheetah-2x3", workers=2, policy_factory=factory, **kw)
    again = evaluate(None, "HalfCheetah-2x3", workers=2, policy_factory=factory, **kw)
    np.testing.assert_array_equal(two.episode_returns, again.episode_returns)  # deterministic per setting
    # a different batch split changes float32 round-off only (seen: 1.5e-7 relative after 30 steps)
    np.testing.assert_allclose(two.episode_returns, one.episode_returns, rtol=1e-5)


def test_eum_set_is_the_policy_conditioned_on_each_of_50_omegas():
    """The paper's EUM: the returns at the 50 utility omegas are the policy's own returns when conditioned on
    each (same start states as the coverage set), not front points; eu_cs takes the best front point instead."""
    kw = dict(episodes_per_weight=2, max_episode_steps=20)
    pol = CountingPolicy()
    cs = evaluate(pol, "HalfCheetah-2x3", n_weights=100, **kw)
    np.testing.assert_array_equal(cs.utility_weights, equally_spaced(50, 2))
    alone = evaluate(CountingPolicy(), "HalfCheetah-2x3", n_weights=50, n_utility_weights=0, **kw)
    np.testing.assert_array_equal(cs.utility_returns, alone.returns)  # the policy is row-wise: batching is exact
    # 100 and 50 equally spaced omegas share only the extremes: 48 omegas x 2 episodes are evaluated apart
    assert pol.calls == 2 * 20 and len(np.unique(cs.utility_weights[1:-1, 0])) == 48
    m = cs.metrics()
    w, v = cs.utility_weights, cs.utility_returns
    assert m["eum"] == pytest.approx(np.mean([w[i] @ v[i] for i in range(50)]), rel=1e-12)
    assert m["eu_cs"] == pytest.approx(np.mean([(cs.front @ w[i]).max() for i in range(50)]), rel=1e-12)
    assert m["consistency_gap"] == pytest.approx(m["eu_cs"] - m["eum"], rel=1e-12)
    if m["eu_cs"] > 0:  # the ratio reads as a fraction of eu_cs only over a positive eu_cs
        assert m["consistency"] == pytest.approx(m["eum"] / m["eu_cs"], rel=1e-12)
    else:
        assert np.isnan(m["consistency"])
    assert set(m) == set(metrics.NAMES)


def test_eum_reuses_coverage_episodes_only_for_identical_omegas():
    pol = CountingPolicy()
    cs = evaluate(pol, "Hopper-3x1", n_weights=50, episodes_per_weight=2, max_episode_steps=15)
    assert pol.calls == 15  # the 50 utility omegas are the coverage omegas: nothing evaluated twice
    np.testing.assert_array_equal(cs.utility_returns, cs.returns)


def test_the_three_protocols_share_no_start_and_no_omega():
    """issue 40: choices on the selection protocol, figures on the report one, later figures on the held-out one:
    no start state (reset seed) and no omega in two of them (d = 2 and 3)."""
    from moma_ac.core.evaluation import HELDOUT, PROTOCOLS, REPORT, SEED_SPAN, SELECT
    assert set(PROTOCOLS) == {"report", "select", "heldout"}
    for a, b in ((REPORT, SELECT), (REPORT, HELDOUT), (SELECT, HELDOUT)):
        assert abs(a.seed - b.seed) >= SEED_SPAN and max(a.episodes, b.episodes) < SEED_SPAN
        assert not set(a.seeds()) & set(b.seeds())
    for d in (2, 3):
        sets = {p.name: np.concatenate([p.coverage_omegas(d), p.utility_omegas(d)]) for p in (REPORT, SELECT, HELDOUT)}
        for a, b in (("report", "select"), ("report", "heldout"), ("select", "heldout")):
            assert np.abs(sets[a][:, None] - sets[b][None]).max(-1).min() > 1e-6, (d, a, b)
    # the held-out protocol: the midpoints of the 50-omega grid, 10 episodes each
    grid = equally_spaced(50, 2)
    np.testing.assert_allclose(HELDOUT.utility_omegas(2), (grid[:-1] + grid[1:]) / 2, atol=1e-15)
    assert HELDOUT.episodes == 10 and len(HELDOUT.utility_omegas(2)) == 49


def test_the_report_protocol_is_todays_evaluation_bit_for_bit():
    from moma_ac.core.evaluation import EVAL_SEED, REPORT, evaluate_protocol
    assert (REPORT.seed, REPORT.episodes, REPORT.weights, REPORT.utility_weights) == (EVAL_SEED, 5, 100, 50)
    np.testing.assert_array_equal(REPORT.coverage_omegas(2), equally_spaced(100, 2))
    np.testing.assert_array_equal(REPORT.utility_omegas(3), equally_spaced(50, 3))
    kw = dict(n_weights=6, n_utility_weights=4, episodes_per_weight=2, max_episode_steps=12)
    a = evaluate(CountingPolicy(), "HalfCheetah-2x3", kw["n_weights"], kw["episodes_per_weight"],
                 n_utility_weights=4, max_episode_steps=12)
    b = evaluate_protocol(CountingPolicy(), "HalfCheetah-2x3", "report", **kw)
    np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
    np.testing.assert_array_equal(a.utility_returns, b.utility_returns)
    np.testing.assert_equal(a.metrics(), b.metrics())  # nan where eu_cs <= 0, compared as nan


def test_selection_protocol_starts_and_omegas_and_the_refused_counts():
    from moma_ac.core.evaluation import SELECT, evaluate_protocol, omega_set, selection_omegas
    from moma_ac.util.errors import MomaError
    cs = evaluate_protocol(CountingPolicy(), "HalfCheetah-2x3", "select", n_weights=4, n_utility_weights=2,
                           episodes_per_weight=1, max_episode_steps=5)
    np.testing.assert_allclose(cs.weights[:, 0], [0.9375, 0.6875, 0.4375, 0.1875])  # quarter points of 4 cells
    np.testing.assert_allclose(cs.utility_weights[:, 0], [0.875, 0.375])
    assert len(selection_omegas(100, 2)) == 100 and SELECT.seed not in range(10_000, 10_005)
    for n in range(1, 201):  # any count of candidates (moma-distill --candidates) misses the other protocols' omegas
        selection_omegas(n, 2)
    with pytest.raises(MomaError, match="unknown omega grid"):
        omega_set("cells", 3, 2)
    with pytest.raises(MomaError, match="debiased"):
        evaluate_protocol(CountingPolicy(), "HalfCheetah-2x3", "select", debiased=True, n_weights=2)


def test_debiased_chooses_on_the_selection_starts_and_measures_on_the_evaluations():
    from moma_ac.core.evaluation import SELECT, evaluate_protocol
    kw = dict(n_weights=5, n_utility_weights=3, episodes_per_weight=2, max_episode_steps=20)
    cs = evaluate_protocol(CountingPolicy(), "HalfCheetah-2x3", "report", debiased=True, **kw)
    plain = evaluate_protocol(CountingPolicy(), "HalfCheetah-2x3", "report", **kw)
    np.testing.assert_array_equal(cs.returns, plain.returns)  # the report figures are untouched
    m, p = cs.metrics(), plain.metrics()
    np.testing.assert_equal({k: m[k] for k in p}, p)
    assert "eu_cs_debiased" not in p
    chosen = evaluate(CountingPolicy(), "HalfCheetah-2x3", 5, SELECT.episodes, seed=SELECT.seed, n_utility_weights=0,
                      max_episode_steps=20)
    np.testing.assert_array_equal(cs.selection_returns, chosen.returns)
    best = np.argmax(cs.utility_weights @ chosen.returns.T, axis=1)
    want = float(np.mean([u @ cs.returns[k] for u, k in zip(cs.utility_weights, best)]))
    assert m["eu_cs_debiased"] == pytest.approx(want, abs=1e-9)
    np.testing.assert_equal(m["consistency_debiased"], metrics.consistency(m["eum"], want))
    assert m["eu_cs_debiased"] <= m["eu_cs"] + 1e-9  # never above the max over the same returns


def test_on_progress_counts_every_omega_of_the_evaluation_once_in_order():
    """The feed of moma-train's evaluation bar (issue 41 item 6): rises monotonically, in omegas, to the number the
    evaluation runs (coverage omegas + the EUM omegas not among them + the debiased pass's), and ends there."""
    from moma_ac.core import evaluation

    def policy(obs, w):
        return np.zeros((obs.shape[0], obs.shape[1], 3), dtype=np.float32)

    seen = []
    cs = evaluation.evaluate(policy, "HalfCheetah-2x3", 4, 2, n_utility_weights=3, max_episode_steps=20,
                             on_progress=lambda done, total: seen.append((done, total)))
    n_eum_new = sum(not (cs.weights == w).all(axis=1).any() for w in cs.utility_weights)
    assert n_eum_new > 0  # 3 EUM omegas on a grid of 4: some are new
    totals = {t for _, t in seen}
    assert totals == {4 + n_eum_new}
    dones = [d for d, _ in seen]
    assert dones == sorted(dones) and dones[-1] == 4 + n_eum_new and 4.0 in dones
    assert len(seen) > 2 * (4 + n_eum_new)  # it moves during the episodes, not only at their ends
    seen.clear()
    evaluation.evaluate(policy, "HalfCheetah-2x3", 4, 2, n_utility_weights=3, max_episode_steps=20,
                        debiased=evaluation.SELECT, on_progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (8 + n_eum_new, 8 + n_eum_new)
