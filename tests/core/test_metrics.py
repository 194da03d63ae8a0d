import numpy as np
import pytest

from moma_ac.core import metrics
from moma_ac.deploy.omega import equally_spaced, sample_simplex, validate
from moma_ac.util.errors import MomaError


def test_pareto_front_drops_dominated_and_duplicates():
    pts = np.array([[1, 5], [2, 2], [1, 5], [0, 6], [1, 4], [3, 0]], float)
    front = metrics.pareto_front(pts)
    assert sorted(map(tuple, front)) == [(0, 6), (1, 5), (2, 2), (3, 0)]


def test_single_point_metrics():
    front = np.array([[3.0, 5.0]])
    assert metrics.expected_utility(front) == pytest.approx(4.0)  # mean of 3t + 5(1-t) over symmetric t
    assert metrics.hypervolume(front) == pytest.approx(1003.0 * 1005.0)
    assert metrics.cardinality(front) == 1
    assert metrics.sparsity(front) == 0.0


def test_hypervolume_two_points_by_hand():
    # boxes from (-1000,-1000): 1000x1000 and 500x1500, overlap 500x1000
    front = np.array([[0.0, 0.0], [-500.0, 500.0]])
    assert metrics.hypervolume(front) == pytest.approx(1.25e6)


def test_hypervolume_ignores_points_beyond_reference():
    assert metrics.hypervolume(np.array([[0.0, -1500.0]])) == 0.0
    assert metrics.hypervolume(np.array([[0.0, 0.0], [5000.0, -1200.0]])) == pytest.approx(1e6)


def test_hypervolume_three_objectives():
    front = np.array([[0.0, 0.0, 0.0], [100.0, -500.0, -500.0]])
    assert metrics.hypervolume(front) == pytest.approx(1e9 + 1100 * 500 * 500 - 1000 * 500 * 500)


def test_eum_takes_best_point_per_weight():
    front = np.array([[10.0, 0.0], [0.0, 10.0]])
    w = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    assert metrics.expected_utility(front, weights=w) == pytest.approx((10 + 5 + 10) / 3)


def test_sparsity_by_hand():
    front = np.array([[0.0, 10.0], [5.0, 5.0], [10.0, 0.0]])
    assert metrics.sparsity(front) == pytest.approx((25 + 25 + 25 + 25) / 2)


def test_all_metrics_on_dominated_input():
    w = equally_spaced(50, 2)
    m = metrics.all_metrics(np.array([[0.0, 0.0], [-1.0, -1.0], [0.0, 0.0]]), w, np.zeros((50, 2)))
    assert m["cardinality"] == 1 and m["hv"] == pytest.approx(1e6)


def test_paper_eum_is_the_conditioned_policys_own_utility_not_the_best_front_point():
    """A team that gives (10, 0) at every omega except omega = (0, 1), where it gives (0, 10): its front offers
    every omega its best point (EU_cs), but the paper's EUM scores what each omega actually got."""
    w = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    got = np.array([[10.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    assert metrics.eum(w, got) == pytest.approx((10 + 5 + 10) / 3)
    ignores_omega = np.array([[10.0, 0.0]] * 3)  # same point whatever omega says
    assert metrics.eum(w, ignores_omega) == pytest.approx((10 + 5 + 0) / 3)
    front = np.array([[10.0, 0.0], [0.0, 10.0]])
    m = metrics.all_metrics(front, w, ignores_omega)
    assert m["eu_cs"] == pytest.approx((10 + 5 + 10) / 3) and m["eum"] == pytest.approx(5.0)
    assert m["consistency"] == pytest.approx(5.0 / (25 / 3))
    with pytest.raises(ValueError, match="same shape"):
        metrics.eum(w, got[:2])


def test_consistency_of_zero_eu_cs_is_nan():
    assert np.isnan(metrics.consistency(1.0, 0.0))


@pytest.mark.parametrize("eum,eu_cs,ratio,gap", [
    (90.0, 100.0, 0.9, 10.0),        # positive: the share of its front the policy delivers
    (100.0, 100.0, 1.0, 0.0),        # as good as its front
    (105.0, 100.0, 1.05, -5.0),      # EUM above EU_cs (its own omegas' returns beat the front there)
    (-10.0, 100.0, -0.1, 110.0),     # mixed: eum < 0 < eu_cs, a negative share, still read "higher is better"
    (-9.48, -1.0, None, 8.48),       # both negative: eum / eu_cs = 9.48 would read as a great policy
    (-1.0, -9.48, None, -8.48),      # ... and this better one 0.105: the ratio turns over, so none
    (5.0, -1.0, None, -6.0),         # mixed: eu_cs < 0 < eum
    (0.0, 0.0, None, 0.0),           # zero: the ratio says nothing
    (-3.0, 0.0, None, 3.0),
    (0.0, 50.0, 0.0, 50.0),
])
def test_consistency_reads_the_same_way_for_any_sign(eum, eu_cs, ratio, gap):
    """consistency = eum / eu_cs only where eu_cs > 0 (1 = as good as the front, less = worse, for any sign of
    eum); elsewhere nan. consistency_gap = eu_cs - eum everywhere: 0 = as good as the front, more = worse."""
    c = metrics.consistency(eum, eu_cs)
    assert np.isnan(c) if ratio is None else c == pytest.approx(ratio)
    assert metrics.consistency_gap(eum, eu_cs) == pytest.approx(gap)
    m = metrics.derived_metrics({"eum": eum, "eu_cs": eu_cs, "consistency": eum / eu_cs if eu_cs else 0.0})
    assert np.isnan(m["consistency"]) if ratio is None else m["consistency"] == pytest.approx(ratio)
    assert m["consistency_gap"] == pytest.approx(gap)


def test_a_worse_policy_never_reads_as_more_consistent():
    """Over every sign: lowering eum at a fixed eu_cs never raises consistency and always raises the gap."""
    for eu_cs in (-100.0, -1.0, 0.0, 1.0, 100.0):
        eums = np.linspace(-200, 200, 41)
        gaps = [metrics.consistency_gap(u, eu_cs) for u in eums]
        ratios = np.array([metrics.consistency(u, eu_cs) for u in eums])
        assert np.all(np.diff(gaps) < 0)
        assert np.all(np.isnan(ratios)) if eu_cs <= 0 else np.all(np.diff(ratios) > 0)


def test_all_metrics_gives_the_gap_beside_the_ratio_and_none_for_negative_utilities():
    w = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    front = np.array([[-10.0, -1.0], [-1.0, -10.0]])  # a short run: every utility negative
    m = metrics.all_metrics(front, w, np.array([[-50.0, -50.0]] * 3))
    assert m["eu_cs"] == pytest.approx((-1 - 5.5 - 1) / 3) and m["eum"] == pytest.approx(-50.0)
    assert np.isnan(m["consistency"]) and m["consistency_gap"] == pytest.approx(m["eu_cs"] + 50.0)
    assert set(m) == set(metrics.NAMES)
    line = metrics.summary_line(m)
    assert "consistency=nan" in line and f"consistency_gap={m['eu_cs'] + 50:.2f}" in line
    # a record of the former definition (eum / eu_cs = 6.667 here, no gap) prints as the new one
    old = {k: v for k, v in m.items() if k != "consistency_gap"} | {"consistency": m["eum"] / m["eu_cs"]}
    assert metrics.summary_line(old) == line


def test_a_positive_recorded_consistency_is_unchanged():
    """The shipped bundles' and committed results' figures (eu_cs > 0): the same float as recorded."""
    import json
    from conftest import REPO
    for b in ("HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"):
        rec = json.loads((REPO / "bundles" / b / "metrics.json").read_text())
        m = metrics.derived_metrics(rec)
        assert m["consistency"] == rec["consistency"] and m["consistency_gap"] == rec["eu_cs"] - rec["eum"]


def test_summary_line_names_every_metric():
    line = metrics.summary_line({k: 1.0 for k in metrics.NAMES} | {"cardinality": 3})
    assert [part.split("=")[0] for part in line.split()] == list(metrics.NAMES)


def test_equally_spaced_weights():
    w = equally_spaced(100, 2)
    assert w.shape == (100, 2) and np.allclose(w.sum(1), 1)
    assert tuple(w[0]) == (1.0, 0.0) and tuple(w[-1]) == (0.0, 1.0)
    assert np.allclose(np.diff(w[:, 0]), -1 / 99)
    w3 = equally_spaced(100, 3)
    assert w3.shape == (100, 3) and np.allclose(w3.sum(1), 1) and (w3 >= 0).all()
    assert len(np.unique(np.round(w3, 6), axis=0)) == 100


def test_sample_simplex_uniform():
    w = sample_simplex(np.random.default_rng(0), 3, size=20000)
    assert np.allclose(w.sum(1), 1, atol=1e-5) and (w >= 0).all()
    assert np.allclose(w.mean(0), 1 / 3, atol=0.01)  # Dirichlet(1): each component mean 1/d


@pytest.mark.parametrize("bad,msg", [([1.0], "expected 2"), ([np.nan, 1], "NaN"), ([np.inf, 1], "inf"),
                                     ([-0.1, 1.1], "negative"), ([0, 0], "zero")])
def test_preference_validation(bad, msg):
    with pytest.raises(MomaError, match=msg):
        validate(bad, 2)


def test_preference_off_the_simplex_is_refused_not_normalised():
    """The one omega rule (issue 38): a point of the simplex, used as given; [2, 6] or [0.8, 0.8] is refused."""
    for bad in ([2, 6], [0.8, 0.8], [0.3, 0.6]):
        with pytest.raises(MomaError, match=r"not 1 \(omega is a point of the simplex"):
            validate(bad, 2)
    w32 = np.float32([0.3, 0.7])  # float32 round-off of a simplex point is accepted, and kept bit for bit
    assert validate(w32, 2).astype(np.float32).tobytes() == w32.tobytes()
    assert validate([[0.25, 0.75], [1, 0]], 2).shape == (2, 2)
    with pytest.raises(MomaError, match=r"^row 1: preference \[0.5, 0.6\] sums to 1.1"):
        validate([[0.25, 0.75], [0.5, 0.6]], 2)


def test_debiased_eu_cs_removes_the_max_over_noisy_means_bias():
    """A synthetic noisy evaluation (issue 40, item 5): 100 coverage policies on a 2-objective task whose true
    mean returns lie on a line (every one equally good under every omega), each measured as a five-episode mean with
    large per-episode noise. eu_cs, the best of 100 noisy means on the evaluation's own episodes, is biased upwards
    against the true means; eu_cs_debiased (chosen on independent selection episodes, valued on the evaluation's)
    is unbiased for the true utility of the point it chose, and so never above the true best."""
    rng = np.random.default_rng(0)
    W, E, sd = 100, 5, 200.0
    t = np.linspace(0, 1, W)
    true = np.stack([1000 * t, 1000 * (1 - t)], axis=1)  # w . v = 1000 * (w0 t + w1 (1 - t))
    u = equally_spaced(50, 2)
    true_best = float((u @ true.T).max(axis=1).mean())
    biased, debiased, true_of_chosen = [], [], []
    for _ in range(200):
        measured = true + rng.normal(0, sd, (W, E, 2)).mean(1)
        chosen_on = true + rng.normal(0, sd, (W, E, 2)).mean(1)
        biased.append(metrics.expected_utility(metrics.pareto_front(measured), weights=u))
        d = metrics.debiased(500.0, u, chosen_on, measured)
        debiased.append(d["eu_cs_debiased"])
        true_of_chosen.append(metrics.chosen_utility(u, chosen_on, true))
        assert d["consistency_debiased"] == metrics.consistency(500.0, d["eu_cs_debiased"])
    se = sd / np.sqrt(E) / np.sqrt(200)  # standard error of one omega's mean over the trials (an upper bound)
    assert np.mean(biased) - true_best > 100  # the winner's curse: far above the true front
    assert abs(np.mean(debiased) - np.mean(true_of_chosen)) < 4 * se  # unbiased for what it chose
    assert np.mean(debiased) <= true_best + 4 * se
    # the same returns for choosing and measuring give eu_cs back (over all rows, as the front's max)
    measured = true + rng.normal(0, sd, (W, E, 2)).mean(1)
    assert metrics.chosen_utility(u, measured, measured) == pytest.approx(
        metrics.expected_utility(metrics.pareto_front(measured), weights=u), abs=1e-9)


def test_debiased_consistency_follows_consistencys_sign_rule():
    u = np.array([[1.0, 0.0], [0.0, 1.0]])
    neg = metrics.debiased(-5.0, u, np.array([[1.0, -3.0], [-3.0, 1.0]]), np.array([[-1.0, -3.0], [-3.0, -1.0]]))
    assert neg["eu_cs_debiased"] == -1.0 and np.isnan(neg["consistency_debiased"])
    pos = metrics.debiased(1.0, u, np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[2.0, 0.0], [0.0, 2.0]]))
    assert pos == {"eu_cs_debiased": 2.0, "consistency_debiased": 0.5}
